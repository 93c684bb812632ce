"""Eager radet against its exported artifacts: ``python -m radet.bench export [--variants V ...]
[--ckpt PATH ...] [--formats pt2 aoti] [--no-cpp] [--samples N] [--repeats R] [--threads 1] [--root DIR]
[--json FILE]``.

Per model, in one run: the eager detector (forward + decoding, as ``radet.eval`` and ``Detector`` run it)
in its torch form (``RADET_NATIVE=0``'s) and its native form (:mod:`radet.modules.native`, the baseline
of the ratios when it is built), and each artifact written by :func:`radet.export.export_detector` and
loaded back (``pt2``: ``torch.export.load(...).module()``; ``aoti``: ``torch._inductor.aoti_load_package``),
and with ``aoti`` the C++ program of examples/cpp running that package (:mod:`radet.cpp_program`; built
with CMake first). The Python forms run on the same frames at batch 1, interleaved frame by frame over
``--repeats`` passes after a warm-up; the C++ program runs each frame ``--repeats`` times in one process
(its package loaded once, load excluded), at the same thread count. The table gives the median latency per
frame and each form's ratio to eager, the export time (trace, and for ``aoti`` the compile), and the frames
whose outputs disagree with eager (:func:`radet.export.compare_outputs` with the near-tie rule; the C++
program prints the detections only, so its check is theirs).

``--variants`` build seeded random weights (the heat-maps spread, as the export tests do, so decoding has
boxes); ``--ckpt`` loads checkpoints. Without ``--root`` a small synthetic set is generated.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from radet.bench._frames import add_frame_options, dataset_root, load_frames
from radet.export import ARTIFACT_FORMATS
from radet.inference import Detector
from radet.modules.exportable import ExportableDetector

#: The row of each artifact format.
FORM_LABELS = {"pt2": "artifact .pt2", "aoti": "AOTInductor"}


def spread_scores(net: torch.nn.Module, seed: int) -> None:
    """Heat-map weights that spread an untrained head's scores over (0, 1): many boxes above the threshold,
    few ties (so NMS has boxes to keep and suppress, and its order is well defined)."""
    generator = torch.Generator().manual_seed(seed)
    for branch in net.head.branches.values():
        with torch.no_grad():
            branch.heatmap.weight.copy_(torch.randn(branch.heatmap.weight.shape, generator=generator) * 0.5)
            branch.heatmap.bias.zero_()


def random_detector(variant: str, seed: int = 0):
    """A :class:`~radet.inference.Detector` of the variant's paper config with random weights and
    :func:`spread_scores` (both seeded with ``seed``), its frames the grid's crop of the model's columns."""
    from radet.bench._build import build_model
    from radet.data.frames import FrameSettings

    net = build_model(variant, [], torch.device("cpu"), seed)
    spread_scores(net, seed)
    grid = net.head.geometry
    settings = FrameSettings(
        tuple(net.renderer.point_features), point_range=(grid.x_min, grid.y_min, grid.x_max, grid.y_max)
    )
    return Detector(net, settings)


def bench_model(
    detector,
    name: str,
    frames: Sequence[torch.Tensor],
    formats: Sequence[str],
    repeats: int,
    warmup: int,
    work: Path,
    cpp_program: Path | None = None,
) -> dict[str, Any]:
    """Latencies (s, medians over frames x repeats) of eager radet in its torch and native forms and of each
    artifact on ``frames``; with an ``aoti`` package and ``cpp_program``, the C++ program too."""
    from radet.cpp_program import run_program
    from radet.export import compare_outputs, eager_outputs, export_detector, load_artifact
    from radet.modules import native

    def eager_torch(points: torch.Tensor) -> Any:
        with native.use_native(False):
            return eager_outputs(detector, points.numpy())

    runners: dict[str, Callable[[torch.Tensor], Any]] = {"eager torch": eager_torch}
    if native.available():
        runners["eager native"] = lambda points: eager_outputs(detector, points.numpy())
    export_s, packages = {}, {}
    for fmt in formats:
        path = work / f"{name}-{fmt}.pt2"
        report = export_detector(detector, path, fmt, check=False)
        export_s[FORM_LABELS[fmt]] = report["trace_s"] + report["save_s"]
        runners[FORM_LABELS[fmt]] = load_artifact(path)
        packages[fmt] = path
    baseline = "eager native" if "eager native" in runners else "eager torch"
    cpp = "aoti" in packages and cpp_program is not None
    checked = [label for label in runners if label in export_s] + (["C++"] if cpp else [])
    times: dict[str, list[float]] = {label: [] for label in [*runners, *(["C++"] if cpp else [])]}
    mismatches = dict.fromkeys(checked, 0)
    names = ExportableDetector(detector.net).output_names
    threshold = detector.net.head.score_threshold
    with torch.no_grad():
        for frame in frames[:warmup]:
            for run in runners.values():
                run(frame)
        for frame in frames:  # parity on every frame, once
            eager = eager_outputs(detector, frame.numpy())
            for label in runners:
                if label in export_s:
                    mismatches[label] += bool(compare_outputs(runners[label](frame), eager, names, threshold))
            if cpp:
                found = run_program(
                    cpp_program, packages["aoti"], frame.numpy(), repeats, torch.get_num_threads()
                )
                produced = [found["boxes"], found["scores"], found["labels"]]
                mismatches["C++"] += bool(compare_outputs(produced, eager[:3], names[:3], threshold))
                times["C++"] += [ms / 1e3 for ms in found["latency_ms"]]
        for _ in range(repeats):
            for frame in frames:
                for label, run in runners.items():
                    started = time.perf_counter()
                    run(frame)
                    times[label].append(time.perf_counter() - started)
    latency = {label: statistics.median(values) for label, values in times.items()}
    return {"model": name, "latency_s": latency, "baseline": baseline, "export_s": export_s,
            "mismatched_frames": mismatches, "frames": len(frames), "repeats": repeats}  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m radet.bench export", description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="*", default=["skpp_dpvcn", "pointpillars"])
    parser.add_argument(
        "--ckpt", nargs="*", type=Path, default=[], help="checkpoints (instead of --variants)"
    )
    parser.add_argument("--formats", nargs="+", default=["pt2"], choices=list(ARTIFACT_FORMATS))
    parser.add_argument("--json", type=Path, default=None, help="write the results as JSON")
    parser.add_argument(
        "--no-cpp", action="store_true", help="with --formats aoti, leave out the C++ program (examples/cpp)"
    )
    add_frame_options(parser)
    args = parser.parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    models = [(None, c) for c in args.ckpt] or [(v, None) for v in args.variants]
    program = None
    if "aoti" in args.formats and not args.no_cpp:
        from radet.cpp_program import build_program

        program = build_program()
    results = []
    with dataset_root(args) as (root, work):
        frames = [f.points.cpu() for f in load_frames(root, args.version, args.split, args.samples,
                                                       torch.device("cpu"), work)]  # fmt: skip
        points = float(np.mean([len(f) for f in frames]))
        with tempfile.TemporaryDirectory(prefix="radet-bench-export-") as artifacts:
            for variant, ckpt in models:
                detector = Detector.from_checkpoint(ckpt) if ckpt else random_detector(variant, args.seed)
                name = variant or detector.name
                results.append(
                    bench_model(
                        detector,
                        name,
                        frames,
                        args.formats,
                        args.repeats,
                        args.warmup,
                        Path(artifacts),
                        program,
                    )
                )
    print(
        f"eager radet against its exported artifacts: batch 1, {torch.get_num_threads()} thread(s), cpu, "
        f"{len(frames)} frames x {args.repeats} (mean {points:.0f} points), medians; "
        f"{time.strftime('%Y-%m-%d')}"
    )
    print(f"{'model':<16}{'form':<16}{'latency ms':>12}{'x eager':>10}{'export s':>10}{'mismatched':>12}")
    for result in results:
        eager = result["latency_s"][result["baseline"]]
        for label, seconds in result["latency_s"].items():
            exported = result["export_s"].get(label)
            exported = "" if exported is None else f"{exported:.1f}"
            mismatched = result["mismatched_frames"].get(label, "")
            print(
                f"{result['model']:<16}{label:<16}{seconds * 1e3:>12.1f}{seconds / eager:>10.2f}"
                f"{exported:>10}{mismatched:>12}"
            )
    print(
        f"x eager: against {results[0]['baseline'] if results else 'eager'}; C++: each frame's runs in one "
        "process"
    )
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2))
    return 1 if any(any(r["mismatched_frames"].values()) for r in results) else 0
