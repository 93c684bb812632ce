// radet_detect: one radar frame through an AOTInductor package of a radet detector, with no Python.
//
//   radet_detect <package.pt2> <frame.bin> [--repeat N] [--threads N] [--ops <library.so>]
//
// <package.pt2>: written by `python -m radet.export format=aoti`. Its metadata holds the description
//   (radet.json: point columns, class names, box layout) and the number of point columns.
// <frame.bin>: the frame's points as float32 rows (native byte order), the columns of the package's
//   description in that order (e.g. x, y, v_r, rcs: metres, m/s, dBsm), N rows, no header.
// --ops: radet's op library, which a package with radet's native ops calls (`radet.export` copies it beside
//   the package as <stem>.radet_ops.so; that file is loaded when it is there and --ops is not given).
// --repeat N: run the frame N times (after one untimed run) and add the latency of each run in ms,
//   loading excluded. --threads N: intra-op threads (default: libtorch's).
//
// Prints one JSON object: {"boxes": [[x, y, z, w, l, h, yaw, vx, vy], ...] (metres, radians, m/s, in the
// frame's reference frame, best score first), "scores": [...], "labels": [...] (indices into the
// description's class_names), "latency_ms": [...] (with --repeat)}. Errors: one line on stderr, status 1.

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <c10/core/InferenceMode.h>
#include <dlfcn.h>
#include <torch/csrc/inductor/aoti_package/model_package_loader.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <stdexcept>
#include <string>
#include <vector>

namespace {

struct Options {
  std::string package, frame, ops;
  int repeat = 0, threads = 0;
};

int positive(const std::string& flag, const std::string& value) {
  size_t used = 0;
  int number = 0;
  try {
    number = std::stoi(value, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != value.size() || number < 1) throw std::runtime_error(flag + " " + value + ": expected an integer >= 1");
  return number;
}

Options parse(int argc, char** argv) {
  Options options;
  std::vector<std::string> positional;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--repeat" || arg == "--threads" || arg == "--ops") {
      if (i + 1 >= argc) throw std::runtime_error(arg + " needs a value");
      const std::string value = argv[++i];
      if (arg == "--repeat") options.repeat = positive(arg, value);
      if (arg == "--threads") options.threads = positive(arg, value);
      if (arg == "--ops") options.ops = value;
    } else if (arg.rfind("--", 0) == 0) {
      throw std::runtime_error("unknown option " + arg);
    } else {
      positional.push_back(arg);
    }
  }
  if (positional.size() != 2)
    throw std::runtime_error("usage: radet_detect <package.pt2> <frame.bin> [--repeat N] [--threads N] [--ops lib.so]");
  options.package = positional[0];
  options.frame = positional[1];
  return options;
}

bool is_file(const std::string& path) { return std::ifstream(path).good(); }

// The op library: --ops, else <package stem>.radet_ops.so beside the package when it is there.
void load_ops(const Options& options) {
  std::string library = options.ops;
  if (library.empty()) {
    std::string stem = options.package;
    if (stem.size() > 4 && stem.compare(stem.size() - 4, 4, ".pt2") == 0) stem.resize(stem.size() - 4);
    if (is_file(stem + ".radet_ops.so")) library = stem + ".radet_ops.so";
  }
  if (library.empty()) return;
  if (!is_file(library)) throw std::runtime_error("--ops " + library + ": no such file");
  // RTLD_GLOBAL: the library registers its ops with libtorch's dispatcher as it loads.
  if (dlopen(library.c_str(), RTLD_NOW | RTLD_GLOBAL) == nullptr)
    throw std::runtime_error(library + ": " + dlerror());
}

at::Tensor read_frame(const std::string& path, int64_t columns) {
  std::ifstream file(path, std::ios::binary | std::ios::ate);
  if (!file) throw std::runtime_error(path + ": cannot open the frame file");
  const std::streamsize bytes = file.tellg();
  const int64_t row = columns * static_cast<int64_t>(sizeof(float));
  if (bytes % row != 0)
    throw std::runtime_error(path + ": " + std::to_string(bytes) + " bytes is not a whole number of rows of " +
                             std::to_string(columns) + " float32 columns");
  auto points = at::empty({static_cast<int64_t>(bytes) / row, columns}, at::kFloat);
  file.seekg(0);
  if (bytes && !file.read(reinterpret_cast<char*>(points.data_ptr<float>()), bytes))
    throw std::runtime_error(path + ": read failed");
  return points;
}

void print_floats(const float* values, int64_t count) {
  for (int64_t i = 0; i < count; ++i) std::printf(i ? ", %.9g" : "%.9g", values[i]);
}

void print_json(const std::vector<at::Tensor>& outputs, const std::vector<double>& latency_ms) {
  if (outputs.size() < 3) throw std::runtime_error("the package returned fewer than 3 outputs");
  const auto boxes = outputs[0].to(at::kFloat).contiguous();
  const auto scores = outputs[1].to(at::kFloat).contiguous();
  const auto labels = outputs[2].to(at::kLong).contiguous();
  const int64_t count = boxes.size(0), width = boxes.size(1);
  std::printf("{\"boxes\": [");
  for (int64_t k = 0; k < count; ++k) {
    std::printf(k ? ", [" : "[");
    print_floats(boxes.data_ptr<float>() + k * width, width);
    std::printf("]");
  }
  std::printf("], \"scores\": [");
  print_floats(scores.data_ptr<float>(), count);
  std::printf("], \"labels\": [");
  for (int64_t k = 0; k < count; ++k) std::printf(k ? ", %lld" : "%lld", static_cast<long long>(labels.data_ptr<int64_t>()[k]));
  std::printf("]");
  if (!latency_ms.empty()) {
    std::printf(", \"latency_ms\": [");
    for (size_t i = 0; i < latency_ms.size(); ++i) std::printf(i ? ", %.4f" : "%.4f", latency_ms[i]);
    std::printf("]");
  }
  std::printf("}\n");
}

}  // namespace

int main(int argc, char** argv) {
  try {
    const Options options = parse(argc, argv);
    if (!is_file(options.package)) throw std::runtime_error(options.package + ": no such package");
    if (options.threads) at::set_num_threads(options.threads);
    load_ops(options);
    torch::inductor::AOTIModelPackageLoader loader(options.package);
    const auto metadata = loader.get_metadata();
    const auto columns = metadata.find("radet.num_point_features");
    if (columns == metadata.end())
      throw std::runtime_error(options.package + ": not a radet package (no radet.num_point_features metadata)");
    const at::Tensor points = read_frame(options.frame, std::stoll(columns->second));
    c10::InferenceMode inference;
    std::vector<at::Tensor> outputs = loader.run({points});
    std::vector<double> latency_ms;
    for (int i = 0; i < options.repeat; ++i) {
      const auto start = std::chrono::steady_clock::now();
      outputs = loader.run({points});
      latency_ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count());
    }
    print_json(outputs, latency_ms);
  } catch (const std::exception& error) {
    std::string message = error.what();
    message = message.substr(0, message.find('\n'));  // one line (libtorch appends a C++ trace)
    std::fprintf(stderr, "radet_detect: %s\n", message.c_str());
    return 1;
  }
  return 0;
}
