"""Detector inference benchmark: ``python -m radet.bench model [--root DIR] [--samples N] [--repeats R]
[--device cpu|cuda] [--variants ...] [--threads T]``.

For each paper variant (``conf/model/<variant>.yaml`` as composed by Hydra, paper channels, eval
mode, ``torch.no_grad()``, random weights seeded with 0) it runs ``--samples`` validation frames at
batch 1 and measures, per frame:

- latency = renderer + backbone + head forward + ``decode`` (top-K, threshold, rotated NMS), wall
  clock; the median over frames x ``--repeats`` after ``--warmup`` warm-up frames per variant, its
  best, and FPS = 1 / median. Variants are interleaved pass by pass (each repeat runs every
  variant over all frames), so a change of load on a shared machine hits them alike. The split
  renderer / backbone / head / decode comes from the same runs (on CUDA each boundary is
  synchronised; the sparse code synchronises many times per frame anyway, e.g. ``.tolist()``);
  "fwd" is latency minus decode;
- peak memory: the peak of the tensor memory allocated during one frame over what was live before
  it (weights and inputs excluded), on the ``--memory-frames`` frames with the most points:
  ``torch.cuda.max_memory_allocated`` on CUDA; on CPU the running sum, in time order, of the
  allocations and frees that ``torch.profiler`` (``profile_memory=True``) records (tensor bytes
  only, no allocator slack; :func:`radet.bench.sparse.peak_memory_mib`); ``--memory-frames 0``
  skips it (nan in the table);
- points / frame, active cells / frame (the renderer's output sites), detections and NMS
  candidates / frame (random weights: every heat-map logit sits near the 0.1 prior, so decode
  handles about ``top_k`` candidates per branch -- the worst case, not a trained model's), and
  parameter counts.

It prints the table, the device, and the latency ratios measured in the same run next to the
paper's (Table I FPS) and the targets: SKPP/SPP (skpp_* / spp_*) <= 1.10, DPVCN/SSCN
(*_dpvcn / *_sscn) <= 1.6, with MET / NOT MET. Then a module profile of the ``--profile``
variants (forward hooks with wall clocks: renderer, each encoder block -- for DPVC blocks the voxel
branch, the KPConv branch and its two KPConvs, the first of which also builds the neighbour table
and influences, and the rest = voxel padding + sum --, the pooling, the FPN neck, the head and
decode), and with ``--top-ops K`` the K ops with the most self CPU time (``torch.profiler``).

Neighbourhoods: for every KPConv of the variants (SKPBEV's, and the two of each DPVC block), the
supports each query aggregates over all frames -- mean, max, the mean number within the radius
and the share of truncated neighbourhoods (0 unless ``max_neighbors`` is set). The first KPConv of
a DPVC block reads only the sites active before voxel padding, so its counts are those.

``--baseline-overrides O [O ...]`` (label ``--baseline-label``) also builds every variant with
those Hydra overrides and times both in the same interleaved passes: the table gets a row
``<variant> [<label>]`` each, and the after / before latency ratio is printed per variant. E.g.
the settings before the whole-radius KPConv: ``++model.backbone.block_options.max_neighbors=16
++model.backbone.block_options.skip_padding_zeros=false model.backbone.fpn_layers=1``.

Without ``--root`` a synthetic dataset (``--generate-scenes`` x ``--generate-duration`` s) is
generated into a temporary folder and removed at the end; the index cache always goes to a
temporary folder, so a real dataset root may be read-only.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import Tensor, nn

from radet.bench._host import cpu_model
from radet.variants import VARIANTS

#: The six paper variants, in Table I order.
#: Table I of the paper, FPS [Hz]. (The text, Sec. IV, gives 31.48 Hz for SPP-DPVCN too; the table's
#: 31.48 is SKPP-DPVCN's, SPP-DPVCN's is 31.98.)
PAPER_FPS: dict[str, float] = {
    "spp_sscn": 61.92,
    "skpbev_sscn": 60.16,
    "skpp_sscn": 57.97,
    "spp_dpvcn": 31.98,
    "skpbev_dpvcn": 30.21,
    "skpp_dpvcn": 31.48,
}


@dataclass(frozen=True)
class RatioSpec:
    """A latency ratio ``numerator / denominator`` (a cost ratio: > 1 means the numerator is slower)."""

    label: str
    numerator: str
    denominator: str
    target: float

    def paper(self) -> float:
        """The paper's ratio of latencies, from Table I's FPS."""
        return PAPER_FPS[self.denominator] / PAPER_FPS[self.numerator]


RATIOS: tuple[RatioSpec, ...] = (
    RatioSpec("SKPP/SPP (SSCN)", "skpp_sscn", "spp_sscn", 1.10),
    RatioSpec("SKPP/SPP (DPVCN)", "skpp_dpvcn", "spp_dpvcn", 1.10),
    RatioSpec("DPVCN/SSCN (SPP)", "spp_dpvcn", "spp_sscn", 1.6),
    RatioSpec("DPVCN/SSCN (SKPP)", "skpp_dpvcn", "skpp_sscn", 1.6),
)
MIB = 2**20


# ------------------------------------------------------------------------------------------------ setup
def describe_device(device: torch.device) -> str:
    """One line: the accelerator or the CPU, thread count and torch version."""
    if device.type == "cuda":
        what = f"CUDA {torch.cuda.get_device_name(device)} (CUDA {torch.version.cuda})"
    else:
        what = "CPU"
    return (
        f"device: {what}; host CPU {cpu_model()}, {os.cpu_count()} logical CPUs, "
        f"torch threads {torch.get_num_threads()}; torch {torch.__version__}"
    )


def compose_config(variant: str, overrides: Sequence[str] = ()):
    """The Hydra ``train`` config with ``model=<variant>`` (as ``tests/test_models.py`` builds it)."""
    from hydra import compose, initialize_config_dir

    from radet.paths import config_dir

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return compose(
            config_name="train", overrides=[f"model={variant}", "paths.data_dir=/nonexistent", *overrides]
        )


def build_model(variant: str, overrides: Sequence[str], device: torch.device, seed: int = 0) -> nn.Module:
    """The variant's ``SparseRadarDetector`` (seeded random weights), in eval mode on ``device``."""
    from hydra.utils import instantiate

    torch.manual_seed(seed)
    model = instantiate(compose_config(variant, overrides).model)
    return model.eval().to(device)


@dataclass
class Frame:
    """One sample at batch 1, on the benchmark's device."""

    points: Tensor
    batch_index: Tensor

    @property
    def num_points(self) -> int:
        return self.points.shape[0]


def choose_samples(total: int, wanted: int) -> list[int]:
    """``wanted`` indices spread evenly over ``total`` (all when wanted <= 0 or >= total)."""
    if wanted <= 0 or wanted >= total:
        return list(range(total))
    if wanted == 1:
        return [0]
    return sorted({round(i * (total - 1) / (wanted - 1)) for i in range(wanted)})


def load_frames(
    root: Path,
    version: str,
    split: str,
    samples: int,
    device: torch.device,
    cache_dir: Path,
    overrides: Sequence[str] = (),
) -> list[Frame]:
    """``samples`` frames of the split, with the data config's sweeps and point features."""
    from radet.data.collate import collate_samples
    from radet.data.dataset import NuScenesRadarDataset

    data = compose_config(VARIANTS[0], overrides).data
    dataset = NuScenesRadarDataset(
        root,
        version,
        split,
        nsweeps=int(data.nsweeps),
        point_features=list(data.point_features),
        cache_dir=cache_dir,
    )
    if len(dataset) == 0:
        raise SystemExit(f"error: split {split} of {root}/{version} has no samples")
    frames = []
    for i in choose_samples(len(dataset), samples):
        batch = collate_samples([dataset[i]])
        frames.append(Frame(batch.points.to(device), batch.batch_index.to(device)))
    return frames


# ------------------------------------------------------------------------------------------------ timing
def synchronizer(device: torch.device) -> Callable[[], None]:
    """A function that waits for the device's queued work (a no-op on CPU)."""
    if device.type == "cuda":
        return lambda: torch.cuda.synchronize(device)
    return lambda: None


@dataclass
class FrameResult:
    """Seconds per stage of one frame and what the frame held."""

    renderer: float
    backbone: float
    head: float
    decode: float
    cells: int
    detections: int
    candidates: int

    @property
    def total(self) -> float:
        return self.renderer + self.backbone + self.head + self.decode


def nms_candidates(model: nn.Module, outputs: dict) -> int:
    """Boxes that enter NMS in a batch-1 frame: per branch min(top_k, cells x classes >= threshold)."""
    head = model.head
    return sum(
        min(head.top_k, int((torch.sigmoid(out.heatmap.float()) >= head.score_threshold).sum()))
        for out in outputs.values()
    )


@torch.no_grad()
def run_frame(model: nn.Module, frame: Frame, sync: Callable[[], None]) -> FrameResult:
    """One frame through renderer, backbone, head and decode, timing each stage (what ``forward``
    followed by ``decode`` does)."""
    sync()
    t0 = time.perf_counter()
    grid = model.renderer(frame.points, frame.batch_index, 1)
    sync()
    t1 = time.perf_counter()
    features = model.backbone(grid)
    sync()
    t2 = time.perf_counter()
    outputs = model.head(features)
    sync()
    t3 = time.perf_counter()
    detections = model.decode(outputs, 1)
    sync()
    t4 = time.perf_counter()
    return FrameResult(
        t1 - t0,
        t2 - t1,
        t3 - t2,
        t4 - t3,
        grid.num_sites,
        len(detections[0].scores),
        nms_candidates(model, outputs),
    )


def check_stages(model: nn.Module, frame: Frame) -> bool:
    """Whether :func:`run_frame`'s stages give ``model.forward``'s outputs (they time its parts)."""
    with torch.no_grad():
        whole = model(frame.points, frame.batch_index, 1)
        staged = model.head(model.backbone(model.renderer(frame.points, frame.batch_index, 1)))
    return whole.keys() == staged.keys() and all(
        torch.allclose(whole[k].heatmap, staged[k].heatmap, rtol=1e-4, atol=1e-5)
        and torch.allclose(whole[k].regression, staged[k].regression, rtol=1e-4, atol=1e-5)
        for k in whole
    )


@dataclass
class VariantStats:
    """Everything measured for one variant."""

    name: str
    parameters: int
    parameter_mib: float
    results: list[FrameResult] = field(default_factory=list)
    peak_mib: float = float("nan")

    def median(self, attribute: str) -> float:
        return statistics.median(getattr(r, attribute) for r in self.results)

    def mean(self, attribute: str) -> float:
        return statistics.fmean(getattr(r, attribute) for r in self.results)

    @property
    def latency(self) -> float:
        """Median seconds per frame, forward + decode."""
        return self.median("total")

    @property
    def forward(self) -> float:
        """Median seconds per frame without decode."""
        return statistics.median(r.total - r.decode for r in self.results)


def peak_frame_memory_mib(
    model: nn.Module, frames: Sequence[Frame], device: torch.device, count: int
) -> float:
    """Max over the ``count`` frames with the most points of the peak tensor memory of one frame (MiB)."""
    from radet.bench.sparse import peak_memory_mib

    sync = synchronizer(device)
    largest = sorted(frames, key=lambda f: f.num_points, reverse=True)[: max(count, 1)]
    return max(peak_memory_mib(lambda f=f: run_frame(model, f, sync), device) for f in largest)


# ------------------------------------------------------------------------------------------------ profile
class ModuleTimer:
    """Wall time of chosen submodules' forward calls (forward hooks, synchronised), summed per frame."""

    def __init__(self, modules: dict[str, nn.Module], sync: Callable[[], None]) -> None:
        self.sync = sync
        self.frame: dict[str, float] = defaultdict(float)
        self.sites: dict[str, int] = {}
        self._start: dict[str, float] = {}
        self._handles = []
        for name, module in modules.items():
            self._handles.append(module.register_forward_pre_hook(self._pre(name)))
            self._handles.append(module.register_forward_hook(self._post(name)))

    def _pre(self, name: str) -> Callable:
        def hook(module: nn.Module, inputs: object) -> None:
            self.sync()
            self._start[name] = time.perf_counter()

        return hook

    def _post(self, name: str) -> Callable:
        def hook(module: nn.Module, inputs: object, output: object) -> None:
            self.sync()
            self.frame[name] += time.perf_counter() - self._start[name]
            num_sites = getattr(output, "num_sites", None)
            if isinstance(num_sites, int):
                self.sites[name] = num_sites

        return hook

    def remove(self) -> None:
        for handle in self._handles:
            handle.remove()


def profiled_modules(model: nn.Module) -> dict[str, nn.Module]:
    """The submodules the profile times: renderer, encoder blocks (and DPVC branches), pool, head."""
    modules: dict[str, nn.Module] = {
        "renderer": model.renderer,
        "backbone": model.backbone,
        "head": model.head,
    }
    for name, module in model.renderer.named_modules():
        if name.endswith("kpconv"):
            modules[f"renderer.{name}"] = module
    backbone = model.backbone
    for k, block in enumerate(backbone.blocks):
        modules[f"block{k}"] = block
        if hasattr(block, "point_branch"):
            modules[f"block{k}.voxel"] = block.voxel_branch
            modules[f"block{k}.kpconv"] = block.point_branch
            for j, conv in enumerate(block.point_branch.convs):
                modules[f"block{k}.kpconv{j}"] = conv
    modules["pool"] = backbone.pool
    return modules


def module_profile(
    model: nn.Module, frames: Sequence[Frame], device: torch.device, repeats: int = 1
) -> list[tuple[str, float, str]]:
    """``repeats`` profiled passes over the frames: rows (label, median ms per frame, note)."""
    sync = synchronizer(device)
    modules = profiled_modules(model)
    timer = ModuleTimer(modules, sync)
    per_frame: list[dict[str, float]] = []
    try:
        for frame in [f for _ in range(repeats) for f in frames]:
            timer.frame = defaultdict(float)
            result = run_frame(model, frame, sync)
            timer.frame["decode"] = result.decode
            timer.frame["total"] = result.total
            per_frame.append(dict(timer.frame))
    finally:
        timer.remove()

    def med(name: str) -> float:
        return statistics.median(f.get(name, 0.0) for f in per_frame) * 1e3

    backbone = model.backbone
    rows = [("renderer", med("renderer"), f"{timer.sites.get('renderer', 0)} sites")]
    rows += [(f"  {name}", med(name), "") for name in modules if name.startswith("renderer.")]
    for k, block in enumerate(backbone.blocks):
        stride = backbone.strides[k]
        note = f"stride {stride}, {timer.sites.get(f'block{k}', 0)} sites out"
        rows.append((f"block {k} ({type(block).__name__})", med(f"block{k}"), note))
        if f"block{k}.kpconv" in modules:
            rest = med(f"block{k}") - med(f"block{k}.voxel") - med(f"block{k}.kpconv")
            rows += [
                ("  voxel branch (2 x SubMConv)", med(f"block{k}.voxel"), ""),
                ("  KPConv branch", med(f"block{k}.kpconv"), ""),
                ("    KPConv 1 (unpadded sites; + rule book)", med(f"block{k}.kpconv0"), ""),
                ("    KPConv 2", med(f"block{k}.kpconv1"), ""),
                ("  voxel padding + sum", rest, ""),
            ]
    blocks = sum(med(f"block{k}") for k in range(len(backbone.blocks)))
    rows.append(("max-pool (all levels)", med("pool"), ""))
    rows.append(("FPN neck (laterals, unpool, smooth)", med("backbone") - blocks - med("pool"), ""))
    rows.append(("head (2 branches)", med("head"), ""))
    rows.append(("decode (top-K, NMS)", med("decode"), ""))
    rows.append(("total", med("total"), ""))
    return rows


def top_ops(model: nn.Module, frames: Sequence[Frame], device: torch.device, k: int) -> str:
    """``torch.profiler`` table of the ``k`` ops with the most self CPU time over one pass."""
    sync = synchronizer(device)
    activities = [torch.profiler.ProfilerActivity.CPU]
    if device.type == "cuda":
        activities.append(torch.profiler.ProfilerActivity.CUDA)
    with torch.profiler.profile(activities=activities) as prof:
        for frame in frames:
            run_frame(model, frame, sync)
    sort = "self_cuda_time_total" if device.type == "cuda" else "self_cpu_time_total"
    return prof.key_averages().table(sort_by=sort, row_limit=k)


# -------------------------------------------------------------------------------------------- neighbourhoods
def kpconv_layers(model: nn.Module) -> dict[str, tuple[nn.Module, int]]:
    """The KPConvs of a detector by label, with the stride of the grid they work on: SKPBEV's
    (stride 1), then those of each DPVC block (the block's stride)."""
    from radet.modules.kpconv import KPConv

    layers: dict[str, tuple[nn.Module, int]] = {}
    renderer_kpconvs = [m for m in model.renderer.modules() if isinstance(m, KPConv)]
    for j, module in enumerate(renderer_kpconvs):
        layers["renderer KPConv" + (f" {j + 1}" if len(renderer_kpconvs) > 1 else "")] = (module, 1)
    backbone = model.backbone
    for k, block in enumerate(getattr(backbone, "blocks", [])):
        branch = getattr(block, "point_branch", None)
        if branch is not None:
            for j, conv in enumerate(branch.convs):
                layers[f"block {k} KPConv {j + 1}"] = (conv, backbone.strides[k])
    return layers


@dataclass
class NeighborhoodStats:
    """Neighbour counts of one KPConv layer summed over frames."""

    queries: int = 0
    used: int = 0
    within: int = 0
    largest: int = 0
    truncated: int = 0

    def add(self, counts) -> None:
        self.queries += counts.used.numel()
        self.used += int(counts.used.sum())
        self.within += int(counts.within_radius.sum())
        self.largest = max(self.largest, int(counts.used.max()) if counts.used.numel() else 0)
        self.truncated += int((counts.within_radius > counts.used).sum())


@torch.no_grad()
def neighborhood_stats(model: nn.Module, frames: Sequence[Frame]) -> dict[str, NeighborhoodStats]:
    """One pass over the frames, reading each KPConv's ``last_neighborhood`` after every frame."""
    layers = kpconv_layers(model)
    stats = {name: NeighborhoodStats() for name in layers}
    for frame in frames:
        model(frame.points, frame.batch_index, 1)
        for name, (layer, _) in layers.items():
            if layer.last_neighborhood is not None:
                stats[name].add(layer.last_neighborhood)
    return stats


def print_neighborhoods(name: str, model: nn.Module, stats: dict[str, NeighborhoodStats], geometry) -> None:
    """The neighbour table of one variant."""
    from radet.modules.kpconv import SparseKPConv
    from radet.modules.rulebook import disc_offsets

    layers = kpconv_layers(model)
    print(
        f"\nneighbourhoods of {name}'s KPConvs (per query, all frames; cap = max_neighbors, none = every"
        " support within the radius):"
    )
    print(
        f"  {'layer':<26}{'radius m':>9}{'cell m':>8}{'disc':>6}{'cap':>6}{'mean':>8}{'max':>6}"
        f"{'within r':>10}{'truncated':>11}"
    )
    for label, st in stats.items():
        layer, stride = layers[label]
        lattice = isinstance(layer, SparseKPConv)
        cell = geometry.cell_size * stride if lattice else math.nan
        disc = len(disc_offsets(layer.radius, cell)) if lattice else math.nan
        cap = layer.max_neighbors if layer.max_neighbors is not None else "none"
        mean = st.used / st.queries if st.queries else math.nan
        within = st.within / st.queries if st.queries else math.nan
        share = st.truncated / st.queries if st.queries else math.nan
        print(
            f"  {label:<26}{layer.radius:>9.2f}{cell:>8.2f}{disc:>6.0f}{cap!s:>6}{mean:>8.1f}{st.largest:>6d}"
            f"{within:>10.1f}{share:>11.1%}"
        )
    print(
        "  (disc = lattice offsets within the radius; KPConv 1 of a DPVC block reads the unpadded sites only;"
        " renderer: raw points within the radius of each cell centre)"
    )


# ------------------------------------------------------------------------------------------------ report
def verdict(value: float, target: float) -> str:
    return "MET" if math.isfinite(value) and value <= target else "NOT MET"


#: Table columns: (header, width, format).
COLUMNS: tuple[tuple[str, int, str], ...] = (
    ("params", 10, ",.0f"), ("wMiB", 6, ".1f"), ("points", 8, ".1f"), ("cells", 8, ".1f"),
    ("latency", 9, ".2f"), ("best", 9, ".2f"), ("FPS", 8, ".2f"), ("paper", 7, ".2f"), ("fwd", 9, ".2f"),
    ("render", 8, ".2f"), ("backb", 9, ".2f"), ("head", 7, ".2f"), ("decode", 8, ".2f"), ("dets", 6, ".0f"),
    ("cand", 6, ".0f"), ("peak MiB", 10, ".1f"),
)  # fmt: skip


def table_row(s: VariantStats, points: float) -> list[float]:
    """The values of one variant's row, in :data:`COLUMNS` order (times in ms)."""
    ms = 1e3
    return [
        s.parameters, s.parameter_mib, points, s.mean("cells"), s.latency * ms,
        min(r.total for r in s.results) * ms, 1 / s.latency, PAPER_FPS.get(s.name, math.nan), s.forward * ms,
        s.median("renderer") * ms, s.median("backbone") * ms, s.median("head") * ms, s.median("decode") * ms,
        s.mean("detections"), s.mean("candidates"), s.peak_mib,
    ]  # fmt: skip


def print_table(stats: dict[str, VariantStats], frames: Sequence[Frame]) -> None:
    """The per-variant table (times in ms: medians over frames x repeats)."""
    width = max(13, *(len(name) + 1 for name in stats))
    print(f"{'variant':<{width}}" + "".join(f"{h:>{w}}" for h, w, _ in COLUMNS))
    points = statistics.fmean(f.num_points for f in frames)
    for name, s in stats.items():
        values = table_row(s, points)
        print(
            f"{name:<{width}}"
            + "".join(f"{v:>{w}{fmt}}" for v, (_, w, fmt) in zip(values, COLUMNS, strict=True))
        )
    print(
        "(wMiB = weights; ms per frame, medians over frames x repeats; latency = fwd + decode, fwd ="
        " render + backb + head; best = fastest frame; FPS = 1 / latency; paper = Table I FPS; points,"
        " cells (renderer output sites), dets and cand (NMS candidates) are means per frame; peak = tensor"
        " memory of one frame over what was live before, see the module docstring)"
    )


def print_baseline_ratios(stats: dict[str, VariantStats], label: str) -> None:
    """Per variant: latency with the configs / with the baseline overrides, same run."""
    print(f"\nagainst [{label}] (this run, medians; < 1: faster than the baseline):")
    for name, s in stats.items():
        base = stats.get(f"{name} [{label}]")
        if base is None or name.endswith("]"):
            continue
        print(
            f"ratio {name} / {name} [{label}]: latency {s.latency / base.latency:.3f}, "
            f"fwd {s.forward / base.forward:.3f}"
        )


def print_ratios(stats: dict[str, VariantStats]) -> None:
    """Latency ratios of this run against the paper's and the targets."""
    print("\nlatency ratios (this run, medians; fwd = without decode):")
    for spec in RATIOS:
        num, den = stats.get(spec.numerator), stats.get(spec.denominator)
        if num is None or den is None:
            print(f"ratio {spec.label}: n/a ({spec.numerator} and {spec.denominator} not both run)")
            continue
        value = num.latency / den.latency
        print(
            f"ratio {spec.label} = {spec.numerator} / {spec.denominator}: {value:.3f} "
            f"(fwd {num.forward / den.forward:.3f}); paper {spec.paper():.3f}; "
            f"target <= {spec.target:.2f}: {verdict(value, spec.target)}"
        )


@contextmanager
def dataset_root(args: argparse.Namespace) -> Iterator[tuple[Path, Path]]:
    """(dataset root, work folder): ``--root`` or a generated synthetic set, removed afterwards."""
    with tempfile.TemporaryDirectory(prefix="radet-bench-model-") as work:
        work_path = Path(work)
        if args.root is not None:
            yield Path(args.root), work_path
            return
        from radet.data.synthetic import generate

        t0 = time.perf_counter()
        root = generate(
            work_path / "nuscenes",
            seed=args.seed,
            scenes=args.generate_scenes,
            duration=args.generate_duration,
        )
        print(
            f"generated a synthetic dataset ({args.generate_scenes} scenes x {args.generate_duration:g} s)"
            f" in {time.perf_counter() - t0:.1f} s (removed at the end)"
        )
        yield root, work_path


def profile_wanted(variant: str, wanted: Sequence[str]) -> bool:
    """Whether ``--profile`` (names, "dpvcn", "all" or "none") selects the variant."""
    return "all" in wanted or variant in wanted or ("dpvcn" in wanted and variant.endswith("_dpvcn"))


def run(args: argparse.Namespace) -> dict[str, VariantStats]:
    """The benchmark; returns the statistics per variant."""
    device = torch.device(args.device)
    print(describe_device(device))
    with dataset_root(args) as (root, work):
        frames = load_frames(
            root, args.version, args.split, args.samples, device, work / "cache", args.overrides
        )
    models = {v: build_model(v, args.overrides, device, args.seed) for v in args.variants}
    if args.baseline_overrides:
        for v in args.variants:
            overrides = [*args.overrides, *args.baseline_overrides]
            models[f"{v} [{args.baseline_label}]"] = build_model(v, overrides, device, args.seed)
    print(
        f"dataset: {args.root or 'synthetic'} ({args.version}, split {args.split}), {len(frames)} frames at "
        f"batch 1, {statistics.fmean(f.num_points for f in frames):.1f} points/frame; {args.warmup} warm-up "
        f"frames per variant, {args.repeats} repeats (variants interleaved per pass); paper configs"
        + (f" with overrides {list(args.overrides)}" if args.overrides else "")
        + "; eval, no_grad, random weights (seed 0)"
    )
    sync = synchronizer(device)
    stats = {}
    for name, model in models.items():
        n_params = sum(p.numel() for p in model.parameters())
        n_bytes = sum(p.numel() * p.element_size() for p in model.parameters())
        stats[name] = VariantStats(name, n_params, n_bytes / MIB)
        if not check_stages(model, frames[0]):
            print(f"WARNING: {name}: renderer -> backbone -> head differs from model.forward; times are off")
        for i in range(args.warmup):
            run_frame(model, frames[i % len(frames)], sync)
    for _ in range(args.repeats):
        for name, model in models.items():
            stats[name].results += [run_frame(model, frame, sync) for frame in frames]
    for name, model in models.items():
        if args.memory_frames > 0:
            stats[name].peak_mib = peak_frame_memory_mib(model, frames, device, args.memory_frames)
    print()
    print_table(stats, frames)
    print_ratios(stats)
    if args.baseline_overrides:
        print_baseline_ratios(stats, args.baseline_label)
    if args.neighbors:
        from hydra.utils import instantiate

        geometry = instantiate(compose_config(args.variants[0], args.overrides).grid)
        for name, model in models.items():
            layers = kpconv_layers(model)
            if layers:
                print_neighborhoods(name, model, neighborhood_stats(model, frames), geometry)
    profiled = [v for v in args.variants if profile_wanted(v, args.profile)]
    for name in profiled:
        print(
            f"\nmodule profile of {name} (median ms per frame over {args.repeats} passes, forward hooks with"
            " wall clocks):"
        )
        rows = module_profile(models[name], frames, device, args.repeats)
        total = rows[-1][1]
        for label, ms, note in rows:
            share = ms / total if total > 0 else math.nan
            print(f"  {label:<40}{ms:9.2f} ms {share:6.1%}  {note}")
        if args.top_ops > 0:
            print(f"\ntop {args.top_ops} ops of {name} by self time (torch.profiler, one pass):")
            print(top_ops(models[name], frames, device, args.top_ops))
    return stats


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """Command-line options (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="python -m radet.bench model", description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=None, help="dataset root (default: generate one)")
    parser.add_argument("--version", default="v1.0-mini")
    parser.add_argument("--split", default="mini_val")
    parser.add_argument("--samples", type=int, default=10, help="frames, spread over the split (<= 0: all)")
    parser.add_argument("--repeats", type=int, default=3, help="timed passes over the frames")
    parser.add_argument("--warmup", type=int, default=2, help="warm-up frames per variant")
    parser.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS, metavar="VARIANT")
    parser.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: leave)")
    parser.add_argument(
        "--memory-frames",
        type=int,
        default=1,
        help="largest frames for the peak memory (0: skip it; on CPU the profiler takes seconds a frame)",
    )
    parser.add_argument(
        "--profile",
        nargs="+",
        default=["dpvcn"],
        metavar="WHAT",
        help="variants to profile by module: names, 'dpvcn' (the DPVCN ones), 'all' or 'none'",
    )
    parser.add_argument("--top-ops", type=int, default=0, help="print the K ops with most self time")
    parser.add_argument(
        "--no-neighbors", dest="neighbors", action="store_false", help="skip the KPConv neighbour tables"
    )
    parser.add_argument(
        "--baseline-overrides",
        nargs="*",
        default=[],
        metavar="OVERRIDE",
        help="also time every variant with these Hydra overrides, in the same passes",
    )
    parser.add_argument("--baseline-label", default="baseline", help="label of the baseline rows")
    parser.add_argument(
        "--overrides", nargs="*", default=[], help="extra Hydra overrides (not paper configs)"
    )
    parser.add_argument("--generate-scenes", type=int, default=2)
    parser.add_argument("--generate-duration", type=float, default=20.0)
    parser.add_argument("--seed", type=int, default=0, help="seed of the generated data and the weights")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    unknown = sorted(set(args.profile) - {*VARIANTS, "dpvcn", "all", "none"})
    if unknown:
        parser.error(f"--profile: unknown {unknown}; give variant names, 'dpvcn', 'all' or 'none'")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m radet.bench model``; returns 0."""
    args = parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    run(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
