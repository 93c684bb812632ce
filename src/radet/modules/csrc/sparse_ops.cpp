// radet's native CPU ops (radet.modules.native builds this file with torch.utils.cpp_extension; the torch
// code they replace stays the reference, and tests/modules/test_native.py holds them equal to it and to
// brute-force oracles):
// - pairs_conv_forward / pairs_conv_backward: gather-GEMM-scatter over a rule book's pairs, one offset
//   after another, in one call (radet.modules.sparse_conv._PairsConv; float32 / float64, CPU).
// - offset_rulebook: the rule book of "output o reads input o + d_k" (radet.modules.rulebook), by a
//   galloping walk through the sorted input keys per offset.
//
// Why: a small sparse layer (10^3 sites, 9 offsets, 32-64 channels) spends as much time in the
// per-offset torch calls of the Python loop (index_select, mm, index_add_, slicing; ~5 us each) as
// in its GEMMs, and its rule book, built by vectorised searches, costs a third of the layer. Here each
// offset costs one GEMM call (at::mm_out into buffers allocated once per call, as spconv does) and two
// plain row loops.
//
// Rule book layout (radet.modules.rulebook.RuleBook): in_index / out_index [P] int64, pairs grouped
// by offset, counts[k] pairs for offset k (counts: an int64 CPU tensor [K], not a list of ints, so that an
// exported graph can pass the rule book op's output on without reading it: a traced program holds these
// ops whole, their fake kernels in radet.modules.native giving the sizes); `centre` is the identity offset
// (pairs (m, m) for every site, no gather or scatter) or -1.

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <ATen/core/LegacyTypeDispatch.h>
#include <torch/library.h>

#include <algorithm>
#include <cstring>
#include <tuple>
#include <vector>

namespace {

constexpr int64_t kGrainRows = 256;

// The per-offset pair counts as host ints (a CPU tensor's values: no device read).
std::vector<int64_t> host_counts(const at::Tensor& counts) {
  TORCH_CHECK(counts.device().is_cpu() && counts.scalar_type() == at::kLong && counts.dim() == 1,
              "radet pairs_conv: counts must be an int64 CPU tensor [K]");
  const auto contiguous = counts.contiguous();
  const int64_t* ptr = contiguous.data_ptr<int64_t>();
  return std::vector<int64_t>(ptr, ptr + contiguous.numel());
}

void check_inputs(const at::Tensor& features, const at::Tensor& weight, const at::Tensor& in_index,
                  const at::Tensor& out_index, const std::vector<int64_t>& counts, int64_t centre) {
  TORCH_CHECK(features.device().is_cpu() && weight.device().is_cpu(), "radet pairs_conv: CPU tensors only");
  TORCH_CHECK(features.dim() == 2 && weight.dim() == 3, "radet pairs_conv: features [M, C_in], weight [K, C_in, C_out]");
  TORCH_CHECK(features.size(1) == weight.size(1), "radet pairs_conv: features have ", features.size(1),
              " channels, the weight expects ", weight.size(1));
  TORCH_CHECK(static_cast<int64_t>(counts.size()) == weight.size(0), "radet pairs_conv: ", counts.size(),
              " offset counts for a weight of ", weight.size(0), " offsets");
  TORCH_CHECK(features.scalar_type() == weight.scalar_type(), "radet pairs_conv: features and weight dtypes differ");
  TORCH_CHECK(in_index.scalar_type() == at::kLong && out_index.scalar_type() == at::kLong,
              "radet pairs_conv: int64 indices");
  TORCH_CHECK(centre >= -1 && centre < weight.size(0), "radet pairs_conv: centre offset ", centre, " of ",
              weight.size(0));
  int64_t total = 0;
  for (int64_t n : counts) {
    TORCH_CHECK(n >= 0, "radet pairs_conv: a negative pair count (", n, ")");
    total += n;
  }
  TORCH_CHECK(in_index.numel() == total && out_index.numel() == total, "radet pairs_conv: ", total,
              " pairs counted, ", in_index.numel(), " / ", out_index.numel(), " indices given");
}

// Every index inside [0, size): the loops below read and write rows by these indices unchecked.
void check_range(const at::Tensor& index, int64_t size, const char* what) {
  if (index.numel() == 0) return;
  const auto [low, high] = at::aminmax(index);
  TORCH_CHECK(low.item<int64_t>() >= 0 && high.item<int64_t>() < size, "radet pairs_conv: ", what,
              " index outside [0, ", size, "): ", low.item<int64_t>(), " .. ", high.item<int64_t>());
}

int64_t largest_count(const std::vector<int64_t>& counts, int64_t centre) {
  int64_t largest = 0;
  for (int64_t k = 0; k < static_cast<int64_t>(counts.size()); ++k)
    if (k != centre) largest = std::max(largest, counts[k]);
  return largest;
}

// dst[p, :] = src[index[p], :] for p < n (rows of `width` values).
template <typename scalar_t>
void gather_rows(scalar_t* dst, const scalar_t* src, const int64_t* index, int64_t n, int64_t width) {
  at::parallel_for(0, n, kGrainRows, [&](int64_t begin, int64_t end) {
    for (int64_t p = begin; p < end; ++p)
      std::memcpy(dst + p * width, src + index[p] * width, sizeof(scalar_t) * width);
  });
}

// dst[index[p], :] += src[p, :] for p < n. Serial: the op's contract does not promise distinct indices
// within an offset (an offset rule book has them, a hand-made one need not).
template <typename scalar_t>
void scatter_add_rows(scalar_t* dst, const scalar_t* src, const int64_t* index, int64_t n, int64_t width) {
  for (int64_t p = 0; p < n; ++p) {
    scalar_t* row = dst + index[p] * width;
    const scalar_t* add = src + p * width;
    for (int64_t c = 0; c < width; ++c) row[c] += add[c];
  }
}

at::Tensor pairs_conv_forward(const at::Tensor& features_in, const at::Tensor& weight_in,
                              const at::Tensor& in_index_in, const at::Tensor& out_index_in,
                              const at::Tensor& counts_in, int64_t num_outputs, int64_t centre,
                              const c10::optional<at::Tensor>& bias) {
  // The at:: calls below are this kernel's own arithmetic, not autograd's: an exported program calls the op
  // with its parameters (which require grad) outside no_grad, and at::mm_out refuses those under autograd.
  at::AutoDispatchBelowADInplaceOrView below_autograd;
  const auto counts = host_counts(counts_in);
  check_inputs(features_in, weight_in, in_index_in, out_index_in, counts, centre);
  const auto features = features_in.contiguous();
  const auto weight = weight_in.contiguous();
  const auto in_index = in_index_in.contiguous();
  const auto out_index = out_index_in.contiguous();
  const int64_t c_in = weight.size(1), c_out = weight.size(2);
  check_range(in_index, features.size(0), "input");
  check_range(out_index, num_outputs, "output");
  at::Tensor out;
  if (centre >= 0) {
    TORCH_CHECK(features.size(0) == num_outputs, "radet pairs_conv: an identity offset needs M_in == M_out");
    out = bias.has_value() && bias->defined() ? at::addmm(*bias, features, weight[centre])
                                              : at::mm(features, weight[centre]);
  } else {
    out = at::zeros({num_outputs, c_out}, features.options());
    if (bias.has_value() && bias->defined()) out += *bias;
  }
  const int64_t largest = largest_count(counts, centre);
  if (largest == 0) return out;
  auto gathered = at::empty({largest, c_in}, features.options());
  auto products = at::empty({largest, c_out}, features.options());
  AT_DISPATCH_FLOATING_TYPES(features.scalar_type(), "radet_pairs_conv_forward", [&] {
    const int64_t* in_ptr = in_index.data_ptr<int64_t>();
    const int64_t* out_ptr = out_index.data_ptr<int64_t>();
    int64_t start = 0;
    for (int64_t k = 0; k < static_cast<int64_t>(counts.size()); ++k) {
      const int64_t n = counts[k];
      if (n && k != centre) {
        gather_rows(gathered.data_ptr<scalar_t>(), features.data_ptr<scalar_t>(), in_ptr + start, n, c_in);
        auto product = products.narrow(0, 0, n);
        at::mm_out(product, gathered.narrow(0, 0, n), weight[k]);
        scatter_add_rows(out.data_ptr<scalar_t>(), products.data_ptr<scalar_t>(), out_ptr + start, n, c_out);
      }
      start += n;
    }
  });
  return out;
}

// (grad_features [M_in, C_in] or an empty tensor, grad_weight [K, C_in, C_out] or an empty tensor).
std::tuple<at::Tensor, at::Tensor> pairs_conv_backward(const at::Tensor& grad_out_in, const at::Tensor& features_in,
                                                       const at::Tensor& weight_in, const at::Tensor& in_index_in,
                                                       const at::Tensor& out_index_in, const at::Tensor& counts_in,
                                                       int64_t centre, bool need_features, bool need_weight) {
  at::AutoDispatchBelowADInplaceOrView below_autograd;  // as in pairs_conv_forward
  const auto counts = host_counts(counts_in);
  check_inputs(features_in, weight_in, in_index_in, out_index_in, counts, centre);
  const auto grad_out = grad_out_in.contiguous();
  const auto features = features_in.contiguous();
  const auto weight = weight_in.contiguous();
  const auto in_index = in_index_in.contiguous();
  const auto out_index = out_index_in.contiguous();
  const int64_t c_in = weight.size(1), c_out = weight.size(2);
  TORCH_CHECK(grad_out.dim() == 2 && grad_out.size(1) == c_out, "radet pairs_conv: grad_out [M_out, ", c_out, "]");
  check_range(in_index, features.size(0), "input");
  check_range(out_index, grad_out.size(0), "output");
  at::Tensor grad_features, grad_weight;
  if (need_features)
    grad_features = centre >= 0 ? at::mm(grad_out, weight[centre].t()) : at::zeros_like(features);
  if (need_weight) grad_weight = at::empty_like(weight);
  const int64_t largest = largest_count(counts, centre);
  at::Tensor grads, inputs, products;
  if (largest) {
    grads = at::empty({largest, c_out}, features.options());
    if (need_weight) inputs = at::empty({largest, c_in}, features.options());
    if (need_features) products = at::empty({largest, c_in}, features.options());
  }
  AT_DISPATCH_FLOATING_TYPES(features.scalar_type(), "radet_pairs_conv_backward", [&] {
    const int64_t* in_ptr = in_index.data_ptr<int64_t>();
    const int64_t* out_ptr = out_index.data_ptr<int64_t>();
    int64_t start = 0;
    for (int64_t k = 0; k < static_cast<int64_t>(counts.size()); ++k) {
      const int64_t n = counts[k];
      if (n == 0) {
        if (need_weight) grad_weight[k].zero_();
      } else if (k == centre) {
        if (need_weight) {
          auto slot = grad_weight[k];
          at::mm_out(slot, features.t(), grad_out);
        }
      } else {
        gather_rows(grads.data_ptr<scalar_t>(), grad_out.data_ptr<scalar_t>(), out_ptr + start, n, c_out);
        auto g = grads.narrow(0, 0, n);
        if (need_weight) {
          gather_rows(inputs.data_ptr<scalar_t>(), features.data_ptr<scalar_t>(), in_ptr + start, n, c_in);
          auto slot = grad_weight[k];
          at::mm_out(slot, inputs.narrow(0, 0, n).t(), g);
        }
        if (need_features) {
          auto product = products.narrow(0, 0, n);
          at::mm_out(product, g, weight[k].t());
          scatter_add_rows(grad_features.data_ptr<scalar_t>(), products.data_ptr<scalar_t>(), in_ptr + start, n,
                           c_in);
        }
      }
      start += n;
    }
  });
  return {need_features ? grad_features : at::empty({0}, features.options()),
          need_weight ? grad_weight : at::empty({0}, features.options())};
}

// First position p >= start with keys[p] >= target (n if none): a galloping search from `start`, for
// targets that grow from call to call (the outputs in key order, one offset): O(log gap) each.
int64_t gallop(const int64_t* keys, int64_t n, int64_t start, int64_t target) {
  if (start >= n || keys[start] >= target) return start;
  int64_t low = start, step = 1;  // keys[low] < target
  while (low + step < n && keys[low + step] < target) {
    low += step;
    step *= 2;
  }
  const int64_t high = std::min(low + step, n);
  return std::lower_bound(keys + low + 1, keys + high, target) - keys;
}

// The rule book of "output o reads input o + d_k" (radet.modules.rulebook.offset_rulebook): for each
// offset in the given order, for each output in key order, the input at (b, i + di, j + dj) if it is
// inside the grid and active. Pairs grouped by offset, in output order within one. With a cap
// (max_per_output >= 1) an output keeps the inputs of its first max_per_output offsets that have one,
// and `candidates` [M_out] counts them all; otherwise `candidates` is empty.
// Returns (in_index [P], out_index [P], counts [K], candidates), int64 CPU tensors.
std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor> offset_rulebook(
    const at::Tensor& in_coords_in, const at::Tensor& out_coords_in, int64_t height, int64_t width,
    const at::Tensor& offsets_in, int64_t max_per_output) {
  TORCH_CHECK(in_coords_in.device().is_cpu() && out_coords_in.device().is_cpu() && offsets_in.device().is_cpu(),
              "radet offset_rulebook: CPU tensors only");
  TORCH_CHECK(in_coords_in.dim() == 2 && in_coords_in.size(1) == 3 && out_coords_in.dim() == 2 &&
                  out_coords_in.size(1) == 3,
              "radet offset_rulebook: coords [M, 3] (batch, i, j)");
  TORCH_CHECK(offsets_in.dim() == 2 && offsets_in.size(1) == 2, "radet offset_rulebook: offsets [K, 2]");
  const auto in_coords = in_coords_in.to(at::kLong).contiguous();
  const auto out_coords = out_coords_in.to(at::kLong).contiguous();
  const auto offsets = offsets_in.to(at::kLong).contiguous();
  const int64_t m_in = in_coords.size(0), m_out = out_coords.size(0), k_count = offsets.size(0);
  const int64_t* ic = in_coords.data_ptr<int64_t>();
  const int64_t* oc = out_coords.data_ptr<int64_t>();
  const int64_t* off = offsets.data_ptr<int64_t>();
  std::vector<int64_t> in_keys(m_in);
  for (int64_t s = 0; s < m_in; ++s) in_keys[s] = (ic[3 * s] * height + ic[3 * s + 1]) * width + ic[3 * s + 2];
  for (int64_t s = 1; s < m_in; ++s)
    TORCH_CHECK(in_keys[s - 1] < in_keys[s], "radet offset_rulebook: input coords not sorted by key at row ", s);
  std::vector<int64_t> out_keys(m_out);
  for (int64_t o = 0; o < m_out; ++o) out_keys[o] = (oc[3 * o] * height + oc[3 * o + 1]) * width + oc[3 * o + 2];
  for (int64_t o = 1; o < m_out; ++o)
    TORCH_CHECK(out_keys[o - 1] < out_keys[o], "radet offset_rulebook: output coords not sorted by key at row ", o);
  const bool capped = max_per_output >= 1;
  std::vector<int64_t> seen(capped ? m_out : 0, 0);
  std::vector<int64_t> ins, outs;
  ins.reserve(static_cast<size_t>(m_out) * 4);
  outs.reserve(static_cast<size_t>(m_out) * 4);
  auto counts = at::zeros({k_count}, at::kLong);
  int64_t* count_ptr = counts.data_ptr<int64_t>();
  for (int64_t k = 0; k < k_count; ++k) {
    const int64_t di = off[2 * k], dj = off[2 * k + 1], shift = di * width + dj;
    int64_t p = 0;  // input position; the targets grow with o
    const size_t before = ins.size();
    for (int64_t o = 0; o < m_out; ++o) {
      const int64_t qi = oc[3 * o + 1] + di, qj = oc[3 * o + 2] + dj;
      if (qi < 0 || qi >= height || qj < 0 || qj >= width) continue;
      const int64_t target = out_keys[o] + shift;
      p = gallop(in_keys.data(), m_in, p, target);
      if (p == m_in) break;
      if (in_keys[p] != target) continue;
      if (capped && ++seen[o] > max_per_output) continue;
      ins.push_back(p);
      outs.push_back(o);
    }
    count_ptr[k] = static_cast<int64_t>(ins.size() - before);
  }
  auto as_tensor = [](const std::vector<int64_t>& values) {
    auto t = at::empty({static_cast<int64_t>(values.size())}, at::kLong);
    if (!values.empty()) std::memcpy(t.data_ptr<int64_t>(), values.data(), sizeof(int64_t) * values.size());
    return t;
  };
  return {as_tensor(ins), as_tensor(outs), counts, capped ? as_tensor(seen) : at::empty({0}, at::kLong)};
}

}  // namespace

TORCH_LIBRARY(radet, m) {
  m.def(
      "pairs_conv_forward(Tensor features, Tensor weight, Tensor in_index, Tensor out_index, Tensor counts, "
      "SymInt num_outputs, int centre, Tensor? bias) -> Tensor");
  m.def(
      "pairs_conv_backward(Tensor grad_out, Tensor features, Tensor weight, Tensor in_index, Tensor out_index, "
      "Tensor counts, int centre, bool need_features, bool need_weight) -> (Tensor, Tensor)");
  m.def(
      "offset_rulebook(Tensor in_coords, Tensor out_coords, int height, int width, Tensor offsets, "
      "int max_per_output) -> (Tensor, Tensor, Tensor, Tensor)");
}

TORCH_LIBRARY_IMPL(radet, CPU, m) {
  m.impl("pairs_conv_forward", &pairs_conv_forward);
  m.impl("pairs_conv_backward", &pairs_conv_backward);
  m.impl("offset_rulebook", &offset_rulebook);
}
