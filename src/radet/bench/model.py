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
variants (forward hooks with wall clocks: renderer, backbone, head and decode; a
``SparseEncoderFPN`` backbone split into each encoder block -- for DPVC blocks the voxel branch, the
KPConv branch and its two KPConvs, the first of which also builds the neighbour table and
influences, and the rest = voxel padding + sum --, the pooling and the FPN neck; any other backbone
is one row), and with ``--top-ops K`` the K ops with the most self CPU time (``torch.profiler``).

Neighbourhoods: for every KPConv of the variants (SKPBEV's, the two of each DPVC block, those of
any other backbone), the supports each query aggregates over all frames -- mean, max, the mean
number within the radius and the share of truncated neighbourhoods (0 unless ``max_neighbors`` is
set). The first KPConv of a DPVC block reads only the sites active before voxel padding, so its
counts are those.

``--ckpt PATH [PATH ...]`` times checkpoints' models (trained weights, named by their variant) instead of
``--variants``' random ones, e.g. the share of decoding at a trained model's candidates.

``--baseline-overrides O [O ...]`` (label ``--baseline-label``) also builds every variant with
those Hydra overrides and times both in the same interleaved passes: the table gets a row
``<variant> [<label>]`` each, and the after / before latency ratio is printed per variant. E.g.
the settings before the whole-radius KPConv (DPVCN variants: the options of the DPVC block factory):
``model.backbone.block.max_neighbors=16 model.backbone.block.skip_padding_zeros=false
model.backbone.fpn_layers=1``. ``--baseline-form torch`` runs the baseline rows with the sparse
convolutions' torch form, the others with the native one (:mod:`radet.modules.native`): e.g. ``--baseline-form
torch --baseline-label torch`` alone times both forms of every variant. The per-layer roofline of a
variant (``--roofline-layers``) is then printed for its baseline row too.

Without ``--root`` a synthetic dataset (``--generate-scenes`` x ``--generate-duration`` s) is
generated into a temporary folder and removed at the end; the index cache always goes to a
temporary folder, so a real dataset root may be read-only.
"""

from __future__ import annotations

import argparse
import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch

from radet.bench._build import build_model
from radet.bench._frames import add_frame_options, dataset_root, load_frames
from radet.bench._neighbors import print_all_neighborhoods
from radet.bench._profile import module_profile, print_profile, top_ops
from radet.bench._roofline import measure_roofline, print_layers, print_summary
from radet.bench._table import print_table
from radet.bench._timing import VariantStats, check_stages, time_interleaved
from radet.host import describe_device
from radet.modules import native
from radet.variants import TABLE1, model_choices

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


def verdict(value: float, target: float) -> str:
    """MET when the ratio ``value`` is finite and at most ``target``."""
    return "MET" if math.isfinite(value) and value <= target else "NOT MET"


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


def profile_wanted(variant: str, wanted: Sequence[str]) -> bool:
    """Whether ``--profile`` (names, "dpvcn", "all" or "none") selects the variant."""
    return "all" in wanted or variant in wanted or ("dpvcn" in wanted and variant.endswith("_dpvcn"))


def _forward(model: torch.nn.Module, frame) -> None:  # noqa: ANN001 - a Frame
    model(frame.points, frame.batch_index, 1)


def run(args: argparse.Namespace) -> dict[str, VariantStats]:
    """The benchmark; returns the statistics per variant."""
    device = torch.device(args.device)
    print(describe_device(device))
    with dataset_root(args) as (root, work):
        frames = load_frames(
            root, args.version, args.split, args.samples, device, work / "cache", args.overrides
        )
    if args.ckpt:  # trained weights: each checkpoint's model, named by its variant
        from radet.inference import Detector

        nets = [Detector.from_checkpoint(path, device=device).net for path in args.ckpt]
        models = {net.name: net.eval() for net in nets}
        args.variants = list(models)
    else:
        models = {v: build_model(v, args.overrides, device, args.seed) for v in args.variants}
    baseline = bool(args.baseline_overrides) or args.baseline_form is not None
    if baseline:
        for v in args.variants:
            overrides = [*args.overrides, *args.baseline_overrides]
            models[f"{v} [{args.baseline_label}]"] = model = build_model(v, overrides, device, args.seed)
            if args.baseline_form is not None:
                native.pin_form(model, args.baseline_form == "native")
    print(
        f"dataset: {args.root or 'synthetic'} ({args.version or 'default version'}, split "
        f"{args.split or 'default val split'}), {len(frames)} frames at "
        f"batch 1, {statistics.fmean(f.num_points for f in frames):.1f} points/frame; {args.warmup} warm-up "
        f"frames per variant, {args.repeats} repeats (variants interleaved per pass); paper configs"
        + (f" with overrides {list(args.overrides)}" if args.overrides else "")
        + (
            f"; eval, no_grad, the weights of {[str(p) for p in args.ckpt]}"
            if args.ckpt
            else f"; eval, no_grad, random weights (seed {args.seed})"
        )
        + "; pairs convolution in its "
        + ("native" if native.enabled() else "torch")
        + " form"
        + (f" ([{args.baseline_label}]: {args.baseline_form} form)" if args.baseline_form else "")
    )
    stats = {name: VariantStats.of_model(name, model) for name, model in models.items()}
    for name, model in models.items():
        if not check_stages(model, frames[0]):
            print(f"WARNING: {name}: renderer -> backbone -> head differs from model.forward; times are off")
    runs = [(model, frames, stats[name]) for name, model in models.items()]
    time_interleaved(runs, device, args.warmup, args.repeats, args.memory_frames)
    print()
    print_table(stats, frames, PAPER_FPS)
    print_ratios(stats)
    if baseline:
        print_baseline_ratios(stats, args.baseline_label)
    if args.roofline:
        rooflines = {
            name: measure_roofline(model, frames, device, _forward) for name, model in models.items()
        }
        print_summary(rooflines)
        for v in [v for v in args.variants if profile_wanted(v, args.roofline_layers)]:
            print_layers(v, rooflines[v])
            if baseline:  # the same layers with the baseline's settings, beside them
                print_layers(f"{v} [{args.baseline_label}]", rooflines[f"{v} [{args.baseline_label}]"])
    if args.neighbors:
        print_all_neighborhoods(models, frames, args.variants[0], args.overrides)
    for name in [v for v in args.variants if profile_wanted(v, args.profile)]:
        print_profile(name, module_profile(models[name], frames, device, args.repeats), args.repeats)
        if args.top_ops > 0:
            print(f"\ntop {args.top_ops} ops of {name} by self time (torch.profiler, one pass):")
            print(top_ops(models[name], frames, device, args.top_ops))
    return stats


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """Command-line options (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="python -m radet.bench model", description=__doc__.splitlines()[0])
    add_frame_options(parser)
    parser.add_argument(
        "--variants", nargs="+", default=list(TABLE1), choices=model_choices(), metavar="VARIANT"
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
        "--no-roofline", dest="roofline", action="store_false", help="skip the multiply-add accounting"
    )
    parser.add_argument(
        "--roofline-layers",
        nargs="+",
        default=["skpp_sscn", "skpp_dpvcn"],
        metavar="WHAT",
        help="variants whose per-layer roofline is printed: names, 'dpvcn', 'all' or 'none'",
    )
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
    parser.add_argument(
        "--baseline-form",
        choices=["native", "torch"],
        default=None,
        help="also time every variant with the pairs convolution in this form (radet.modules.native), "
        "in the same passes (with --baseline-overrides: both apply to the baseline rows)",
    )
    parser.add_argument("--baseline-label", default="baseline", help="label of the baseline rows")
    parser.add_argument(
        "--ckpt",
        nargs="+",
        type=Path,
        default=[],
        help="time these checkpoints' models instead of --variants",
    )
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    if args.ckpt and (args.baseline_overrides or args.baseline_form or args.overrides):
        parser.error(
            "--ckpt times the checkpoints as trained: no --overrides, --baseline-overrides or --baseline-form"
        )
    missing = [str(p) for p in args.ckpt if not p.is_file()]
    if missing:
        parser.error(f"--ckpt: no such file {missing[0]}")
    unknown = sorted(set(args.profile + args.roofline_layers) - {*model_choices(), "dpvcn", "all", "none"})
    if unknown:
        parser.error(
            f"--profile / --roofline-layers: unknown {unknown}; give variant names, 'dpvcn', 'all' or 'none'"
        )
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
