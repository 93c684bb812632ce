"""Roofline accounting of a detector's forward: multiply-adds and time per layer, against ``torch.mm``.

For every compute layer (sparse and dense convolutions, KPConvs, linear layers) a forward hook
records the multiply-adds (MACs) the layer's arithmetic needs and its wall time:

- ``SubMConv2d`` / ``SparseConv2d``: rule-book pairs x C_in x C_out (pairs = (input, output, offset)
  triples with both sites active: the useful work; the "table" algorithm also multiplies the empty
  slots, which shows as a lower fraction). On a full grid (dense backbone): B H W k^2 C_in C_out.
- ``SparseKPConv`` (:meth:`~radet.modules.kpconv.SparseKPConv.macs`): pairs over the disc x C_in x C_out,
  plus building W'_d = sum_k h_dk W_k (O' x K x C_in x C_out).
- ``KPConv`` on points: pairs x K x C_in (the influence-weighted sums) + queries x K C_in x C_out.
- ``nn.Linear``: rows x in x out; ``nn.Conv2d``: output elements x C_in x k^2 / groups.

The time of a layer includes the index building it triggers (rule books, neighbour searches: a
structure's first layer builds what the later ones reuse), measured separately by timing the
builds of :class:`~radet.modules.rulebook.RuleBookCache` while the layer runs ("index ms").

The machine's reference: for each layer, ``torch.mm`` of the same GEMM shape, [MACs / (C_in C_out),
C_in] x [C_in, C_out], timed in the same run; fraction = GEMM time / layer time (= achieved GFLOP/s /
GEMM GFLOP/s). A forward's fraction is the sum of its layers' GEMM times over the forward's time
(the layers without MACs -- batch norm, ReLU, pooling, padding, decoding -- count as time only).
"""

from __future__ import annotations

import math
import statistics
import time
from collections import defaultdict
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

import torch
from torch import nn

from radet.bench._timing import synchronizer
from radet.modules import rulebook as rulebook_module
from radet.modules.kpconv import KPConv, SparseKPConv
from radet.modules.sparse_conv import SparseConv2d, SubMConv2d

GIGA = 1e9


@dataclass(frozen=True)
class Work:
    """What one call of a layer computed: ``macs`` multiply-adds as ``rows`` x [C_in -> C_out] GEMMs,
    ``moved`` bytes gathered and scattered (sparse layers: pairs x (C_in + C_out) x element size)."""

    macs: int
    rows: int
    c_in: int
    c_out: int
    moved: int = 0


def _grid_argument(args: tuple, kwargs: dict, position: int, name: str):
    if name in kwargs:
        return kwargs[name]
    return args[position] if len(args) > position else None


def layer_work(module: nn.Module, args: tuple, kwargs: dict, output: object) -> Work | None:
    """The :class:`Work` of one forward call of ``module``; None for a module without MACs."""
    if isinstance(module, SubMConv2d):
        grid, into = args[0], _grid_argument(args, kwargs, 1, "into")
        c_in, c_out = module.in_channels, module.out_channels
        if into is None and grid.is_full:
            rows = grid.num_sites * module.kernel_size**2
            return Work(rows * c_in * c_out, rows, c_in, c_out)
        pairs = module.rulebook(grid, into).num_pairs
        size = grid.features.element_size()
        return Work(pairs * c_in * c_out, pairs, c_in, c_out, pairs * (c_in + c_out) * size)
    if isinstance(module, SparseConv2d):
        grid = args[0]
        pairs = module.structure(grid)[1].num_pairs
        c_in, c_out = module.in_channels, module.out_channels
        return Work(pairs * c_in * c_out, pairs, c_in, c_out, pairs * (c_in + c_out) * 4)
    if isinstance(module, SparseKPConv):
        grid, geometry = args[0], _grid_argument(args, kwargs, 1, "geometry")
        into = _grid_argument(args, kwargs, 2, "into")
        c_in, c_out = module.in_channels, module.out_channels
        size = grid.features.element_size()
        macs = module.macs(grid, geometry, into)
        pairs = module.rulebook(grid, geometry, into)[0].num_pairs
        return Work(macs, pairs, c_in, c_out, pairs * (c_in + c_out) * size)
    if isinstance(module, KPConv):
        counts = module.last_neighborhood
        if counts is None:
            return None
        pairs, queries = int(counts.used.sum()), counts.used.numel()
        k, c_in, c_out = module.num_kernel_points, module.in_channels, module.out_channels
        macs = pairs * k * c_in + queries * k * c_in * c_out
        return Work(macs, max(macs // (c_in * c_out), 1), c_in, c_out, pairs * c_in * 4)
    if isinstance(module, nn.Linear):
        rows = output.numel() // module.out_features if isinstance(output, torch.Tensor) else 0
        return Work(
            rows * module.in_features * module.out_features, rows, module.in_features, module.out_features
        )
    if isinstance(module, nn.Conv2d) and isinstance(output, torch.Tensor):
        kh, kw = module.kernel_size
        c_in = module.in_channels // module.groups
        rows = output.numel() // module.out_channels * kh * kw
        return Work(rows * c_in * module.out_channels, rows, c_in, module.out_channels)
    return None


COMPUTE_LAYERS = (SubMConv2d, SparseConv2d, KPConv, nn.Linear, nn.Conv2d)


@dataclass
class LayerTotals:
    """A layer's sums over the frames of a pass."""

    kind: str
    calls: int = 0
    macs: int = 0
    seconds: float = 0.0
    index_seconds: float = 0.0
    moved: int = 0
    shapes: dict[tuple[int, int, int], int] = field(default_factory=dict)  # (rows, c_in, c_out) -> calls


class WorkCounter:
    """Forward hooks on every compute layer of ``model``: MACs, wall time and index-building time."""

    def __init__(self, model: nn.Module, sync: Callable[[], None]) -> None:
        self.sync = sync
        self.layers: dict[str, LayerTotals] = {}
        self._active: list[str] = []
        self._building = False
        self._start: dict[str, float] = {}
        self._handles = []
        for name, module in model.named_modules():
            if isinstance(module, COMPUTE_LAYERS):
                self.layers[name] = LayerTotals(type(module).__name__)
                self._handles.append(module.register_forward_pre_hook(self._pre(name)))
                self._handles.append(module.register_forward_hook(self._post(name), with_kwargs=True))

    def _pre(self, name: str) -> Callable:
        def hook(module: nn.Module, args: tuple) -> None:
            self.sync()
            self._active.append(name)
            self._start[name] = time.perf_counter()

        return hook

    def _post(self, name: str) -> Callable:
        def hook(module: nn.Module, args: tuple, kwargs: dict, output: object) -> None:
            self.sync()
            elapsed = time.perf_counter() - self._start[name]
            self._active.pop()
            work = layer_work(module, args, kwargs, output)
            totals = self.layers[name]
            totals.calls += 1
            totals.seconds += elapsed
            if work is not None:
                totals.macs += work.macs
                totals.moved += work.moved
                shape = (work.rows, work.c_in, work.c_out)
                totals.shapes[shape] = totals.shapes.get(shape, 0) + 1

        return hook

    @contextmanager
    def timing_index_builds(self) -> Iterator[None]:
        """Inside: the builds of every :class:`RuleBookCache` count as index time of the running layer."""
        original = rulebook_module.RuleBookCache.get
        counter = self

        def get(cache, coords, key, build):  # noqa: ANN001 - the patched method's own signature
            if not counter._active or counter._building:  # outside layers; or nested in a timed build
                return original(cache, coords, key, build)
            owner = counter._active[-1]

            def timed():  # runs only on a miss
                counter._building = True
                counter.sync()
                t0 = time.perf_counter()
                try:
                    return build()
                finally:
                    counter.sync()
                    counter.layers[owner].index_seconds += time.perf_counter() - t0
                    counter._building = False

            return original(cache, coords, key, timed)

        rulebook_module.RuleBookCache.get = get
        try:
            yield
        finally:
            rulebook_module.RuleBookCache.get = original

    def remove(self) -> None:
        for handle in self._handles:
            handle.remove()


def gemm_seconds(rows: int, c_in: int, c_out: int, device: torch.device, repeats: int = 5) -> float:
    """Median seconds of ``torch.mm`` [rows, c_in] x [c_in, c_out] (float32) on ``device``."""
    if rows == 0:
        return 0.0
    a = torch.randn(rows, c_in, device=device)
    b = torch.randn(c_in, c_out, device=device)
    sync = synchronizer(device)
    torch.mm(a, b)
    times = []
    for _ in range(repeats):
        sync()
        t0 = time.perf_counter()
        torch.mm(a, b)
        sync()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


@dataclass
class Roofline:
    """Per-layer totals of one pass and the same-shape GEMM time of each layer (seconds, per pass)."""

    layers: dict[str, LayerTotals]
    gemm: dict[str, float]
    frames: int
    forward_seconds: float

    @property
    def macs(self) -> int:
        return sum(t.macs for t in self.layers.values())

    @property
    def layer_seconds(self) -> float:
        return sum(t.seconds for t in self.layers.values())

    @property
    def index_seconds(self) -> float:
        return sum(t.index_seconds for t in self.layers.values())

    def fraction(self) -> float:
        """Sum of the layers' GEMM times over the forward time: the forward's share of GEMM throughput."""
        return sum(self.gemm.values()) / self.forward_seconds if self.forward_seconds > 0 else float("nan")

    def gflops(self) -> float:
        return 2 * self.macs / self.forward_seconds / GIGA if self.forward_seconds > 0 else float("nan")

    def gemm_gflops(self) -> float:
        total = sum(self.gemm.values())
        return 2 * self.macs / total / GIGA if total > 0 else float("nan")


def measure_roofline(
    model: nn.Module, frames: Sequence, device: torch.device, forward: Callable[[nn.Module, object], None]
) -> Roofline:
    """One pass of ``forward(model, frame)`` over the frames with the counters on, then the GEMMs."""
    sync = synchronizer(device)
    counter = WorkCounter(model, sync)
    try:
        with counter.timing_index_builds(), torch.no_grad():
            sync()
            t0 = time.perf_counter()
            for frame in frames:
                forward(model, frame)
            sync()
            elapsed = time.perf_counter() - t0
    finally:
        counter.remove()
    shape_times: dict[tuple[int, int, int], float] = defaultdict(float)
    gemm = {}
    for name, totals in counter.layers.items():
        seconds = 0.0
        for shape, calls in totals.shapes.items():
            if shape not in shape_times:
                shape_times[shape] = gemm_seconds(*shape, device)
            seconds += shape_times[shape] * calls
        gemm[name] = seconds
    return Roofline(counter.layers, gemm, len(frames), elapsed)


# ------------------------------------------------------------------------------------------- printing
#: Targets of issue 13 on CPU at one thread (fractions of the same-shape GEMM throughput).
LAYER_TARGET, FORWARD_TARGET, DPVCN_OVER_SSCN_TARGET = 0.5, 0.3, 1.5
SPARSE_KINDS = ("SubMConv2d", "SparseConv2d", "SparseKPConv", "KPConv")


def _verdict(ok: bool) -> str:
    return "MET" if ok else "NOT MET"


def _why(totals: LayerTotals, gemm: float) -> str:
    """Why a layer is below its GEMM: index building, data movement, small GEMMs."""
    if totals.seconds <= 0 or gemm >= LAYER_TARGET * totals.seconds:
        return ""
    reasons = []
    if totals.index_seconds > 0.2 * totals.seconds:
        reasons.append(f"index building {totals.index_seconds / totals.seconds:.0%}")
    if totals.macs and totals.moved / totals.macs > 0.05:
        reasons.append(f"gather/scatter {totals.moved / totals.macs:.2f} B/MAC")
    rows = max((shape[0] for shape in totals.shapes), default=0)
    if rows and rows < 2048:
        reasons.append(f"small GEMMs ({rows} rows)")
    return ", ".join(reasons) or "overhead outside the GEMM (copies, small ops)"


def print_layers(name: str, roofline: Roofline) -> None:
    """Per-layer table of one variant (per frame: MMAC, ms, index ms; GFLOP/s and the GEMM's)."""
    frames = max(roofline.frames, 1)
    print(f"\nroofline of {name} (per frame; GEMM = torch.mm of the layer's shape, this run):")
    print(
        f"  {'layer':<44}{'kind':<14}{'MMAC':>9}{'ms':>9}{'index':>8}{'GFLOP/s':>9}{'GEMM':>8}"
        f"{'frac':>7}  why short"
    )
    for layer, totals in roofline.layers.items():
        if totals.calls == 0:
            continue
        gemm = roofline.gemm[layer]
        achieved = 2 * totals.macs / totals.seconds / GIGA if totals.seconds else math.nan
        reference = 2 * totals.macs / gemm / GIGA if gemm else math.nan
        fraction = gemm / totals.seconds if totals.seconds else math.nan
        print(
            f"  {layer[-44:]:<44}{totals.kind:<14}{totals.macs / frames / 1e6:>9.1f}"
            f"{totals.seconds / frames * 1e3:>9.2f}{totals.index_seconds / frames * 1e3:>8.2f}"
            f"{achieved:>9.1f}{reference:>8.1f}{fraction:>7.0%}  {_why(totals, gemm)}"
        )
    other = roofline.forward_seconds - roofline.layer_seconds
    print(
        f"  {'(no MACs: batch norm, ReLU, pooling, padding, structure)':<58}{other / frames * 1e3:>9.2f} ms"
    )


def sparse_fraction(roofline: Roofline) -> float:
    """GEMM time over layer time of the sparse conv and KPConv layers together."""
    names = [n for n, t in roofline.layers.items() if t.kind in SPARSE_KINDS and t.calls]
    seconds = sum(roofline.layers[n].seconds for n in names)
    return sum(roofline.gemm[n] for n in names) / seconds if seconds else math.nan


def print_summary(rooflines: dict[str, Roofline]) -> None:
    """Per variant: GMAC, forward ms, achieved GFLOP/s, same-shape GEMM GFLOP/s, fractions; targets."""
    print("\nroofline per variant (forward without decode, per frame; fractions of same-shape torch.mm):")
    print(
        f"  {'variant':<22}{'GMAC':>8}{'fwd ms':>9}{'index ms':>10}{'GFLOP/s':>9}{'GEMM':>8}{'fwd frac':>10}"
        f"{'sparse frac':>13}"
    )
    for name, r in rooflines.items():
        frames = max(r.frames, 1)
        print(
            f"  {name:<22}{r.macs / frames / 1e9:>8.3f}{r.forward_seconds / frames * 1e3:>9.2f}"
            f"{r.index_seconds / frames * 1e3:>10.2f}{r.gflops():>9.1f}{r.gemm_gflops():>8.1f}"
            f"{r.fraction():>10.0%}{sparse_fraction(r):>13.0%}"
        )
    for name, r in rooflines.items():
        sparse = sparse_fraction(r)
        print(
            f"target {name}: sparse conv + KPConv layers >= {LAYER_TARGET:.0%} of GEMM: {sparse:.0%} "
            f"{_verdict(sparse >= LAYER_TARGET)}; forward >= {FORWARD_TARGET:.0%}: {r.fraction():.0%} "
            f"{_verdict(r.fraction() >= FORWARD_TARGET)}"
        )
    for name, r in rooflines.items():
        if name.endswith("_dpvcn") and name.replace("_dpvcn", "_sscn") in rooflines:
            sscn = rooflines[name.replace("_dpvcn", "_sscn")]
            ratio = sscn.gflops() / r.gflops() if r.gflops() else math.nan
            print(
                f"target {name}: achieved GFLOP/s within {DPVCN_OVER_SSCN_TARGET}x of "
                f"{name.replace('_dpvcn', '_sscn')}'s ({r.gflops():.1f} vs {sscn.gflops():.1f}: "
                f"SSCN / DPVCN = {ratio:.2f}): {_verdict(ratio <= DPVCN_OVER_SSCN_TARGET)}"
            )
