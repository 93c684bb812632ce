"""``python -m radet.export ckpt_path=...``: a trained model as an artifact that runs without radet.

Config: ``conf/export.yaml``. Writes ``<variant>.pt2`` into the run folder
(``logs/export/runs/<date>_<time>``, or ``out=<path>``): a ``torch.export`` ExportedProgram of
:class:`~radet.modules.exportable.ExportableDetector`
(one frame of ``[N, F]`` float32 points in, with N dynamic from 0 to ``max_points``; its detections after
NMS and the raw head outputs out), traced in graph mode (:mod:`radet.modules.graph_mode`). The artifact
carries its own description as the extra file ``radet.json`` (point columns, class names, output names,
the grid, how frames were built in training). radet's sparse ops and NMS are nodes of the graph
(``torch.ops.radet.*``, :mod:`radet.modules.native`): the artifact runs with torch and radet's small op
library, copied beside it as ``<stem>.radet_ops.so`` and named in the description (``native_ops=false``
traces the torch forms instead: torch alone runs that artifact, slower; docs/export.md)::

    import json, zipfile, torch
    with zipfile.ZipFile("skpp_dpvcn.pt2") as archive:   # the description, before the program
        name = next(n for n in archive.namelist() if n.endswith("/extra/radet.json"))
        meta = json.loads(archive.read(name))
    if "op_library" in meta:
        torch.ops.load_library(meta["op_library"]["file"])  # beside the artifact
    module = torch.export.load("skpp_dpvcn.pt2").module()
    boxes, scores, labels, *raw = module(points)   # points: float32 [N, len(meta["point_features"])]

Before the file is kept, the artifact is loaded back and run on probe frames (``check=true``): its raw head
outputs must equal the eager detector's (:func:`compare_outputs`) and its detections must be the same
boxes; otherwise the run fails and no artifact is left. ``export.json`` in the run folder records the
check and the file. ``format=aoti`` compiles the same program into an AOTInductor package instead (its
description in the package's metadata), which examples/cpp runs with no Python (docs/export.md). ONNX does
not work yet (docs/export.md, "Formats"): the torch forms use ``searchsorted``, the native ops have no ONNX
kernels.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import time
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

import radet
from radet.cli import check_command_line, run_entry, write_metrics
from radet.errors import ConfigError
from radet.inference import Detector
from radet.modules import native
from radet.modules.exportable import DETECTION_OUTPUTS, ExportableDetector, flat_outputs
from radet.paths import config_dir

log = logging.getLogger(__name__)

__all__ = [
    "ARTIFACT_FORMATS",
    "compare_outputs",
    "eager_outputs",
    "export",
    "export_detector",
    "load_artifact",
    "load_op_library",
    "native_ops_in",
    "probe_frames",
    "read_meta",
    "unexplained_detections",
]

#: Artifact formats ``format=`` takes (docs/export.md: what blocks AOTInductor and ONNX).
ARTIFACT_FORMATS = ("pt2", "aoti")
#: The AOTInductor package's metadata keys (``AOTIModelPackageLoader::get_metadata`` in C++): the whole
#: description, and the number of point columns a frame file has (examples/cpp reads it).
AOTI_META_KEY, AOTI_COLUMNS_KEY = "radet.json", "radet.num_point_features"
#: Format version of the ``radet.json`` description an artifact carries.
META_VERSION = 2  # 2: ``op_library`` (the native ops' library the artifact needs, or absent)
#: Tolerance of the parity check: |artifact - eager| <= RTOL * (|eager| + max |eager| of the output).
RTOL = 1e-5


def probe_frames(detector: Detector, sizes: Sequence[int] = (0, 1, 300), seed: int = 0) -> list[np.ndarray]:
    """Frames of ``sizes`` points in the detector's columns: x, y uniform over its grid, the other columns
    standard normal (deterministic for ``seed``). For tracing and the parity check only."""
    x_min, y_min, x_max, y_max = detector.settings.point_range
    rng = np.random.default_rng(seed)
    frames = []
    for n in sizes:
        frame = rng.standard_normal((n, len(detector.point_features))).astype(np.float32)
        for name, low, high in (("x", x_min, x_max), ("y", y_min, y_max)):
            column = detector.point_features.index(name)
            frame[:, column] = rng.uniform(low, high, n)
        frames.append(frame)
    return frames


def compare_outputs(
    artifact: Sequence[torch.Tensor],
    eager: Sequence[torch.Tensor],
    names: Sequence[str],
    score_threshold: float | None = None,
) -> list[str]:
    """The differences between an artifact's outputs and eager's (empty: they agree).

    Raw head outputs: integer ones equal, floating ones within :data:`RTOL` relative (of each value plus
    the output's largest magnitude). Detections, with ``score_threshold`` None: the same boxes in the same
    order (labels equal, boxes and scores within :data:`RTOL` as above). With a ``score_threshold``, as
    sets, where a box on one side only is explained by a near tie (:func:`unexplained_detections`): the
    two sum in another order, so scores that differ by ~1e-7 may cross the threshold or swap places.
    """
    problems = []
    pairs = list(zip(names, artifact, eager, strict=True))
    if score_threshold is not None:
        problems += unexplained_detections(artifact[:3], eager[:3], score_threshold)
        pairs = pairs[3:]
    for name, a, e in pairs:
        a, e = a.detach().cpu(), e.detach().cpu()
        if a.shape != e.shape:
            problems.append(f"{name}: shape {tuple(a.shape)} != eager {tuple(e.shape)}")
        elif not a.is_floating_point():
            if not torch.equal(a, e.to(a.dtype)):
                problems.append(f"{name}: {int((a != e).sum())} of {a.numel()} values differ")
        elif a.numel():
            a64, e64 = a.double(), e.double()
            bound = RTOL * (e64.abs() + e64.abs().max())
            excess = ((a64 - e64).abs() - bound).max()
            if not bool(excess <= 0):
                problems.append(
                    f"{name}: max |difference| {float((a64 - e64).abs().max()):.3g} over {RTOL:g} relative"
                )
    return problems


def unexplained_detections(
    artifact: Sequence[torch.Tensor],
    eager: Sequence[torch.Tensor],
    score_threshold: float,
    tolerance: float = 1e-5,
) -> list[str]:
    """Detections (boxes, scores, labels) of one side that the other lacks and no near tie explains.

    Each eager box is matched to an unmatched artifact box of its label whose box and score agree (within
    ``tolerance`` relative, plus ``tolerance`` m / rad / m/s). A box left over is explained when its score
    lies within ``tolerance`` of the score threshold or of a score on the other side (a near tie that can
    change which of two overlapping boxes NMS keeps, or which candidates make the top-K).
    """
    (a_boxes, a_scores, a_labels), (e_boxes, e_scores, e_labels) = (
        [t.detach().cpu().double() for t in side] for side in (artifact, eager)
    )
    unmatched = list(range(len(a_scores)))
    left_eager = []
    for k in range(len(e_scores)):
        close = [
            j for j in unmatched
            if a_labels[j] == e_labels[k] and abs(float(a_scores[j] - e_scores[k])) <= tolerance
            and bool(((a_boxes[j] - e_boxes[k]).abs() <= tolerance * (1 + e_boxes[k].abs())).all())
        ]  # fmt: skip
        if close:
            unmatched.remove(close[0])
        else:
            left_eager.append(k)

    def explained(score: float, other: torch.Tensor) -> bool:
        near_other = bool(((other - score).abs() <= tolerance).any()) if len(other) else False
        return abs(score - score_threshold) <= tolerance or near_other

    problems = [
        f"eager box {k} (label {int(e_labels[k])}, score {float(e_scores[k]):.6f}) is not in the artifact"
        for k in left_eager
        if not explained(float(e_scores[k]), a_scores)
    ]
    problems += [
        f"artifact box {j} (label {int(a_labels[j])}, score {float(a_scores[j]):.6f}) is not in eager"
        for j in unmatched
        if not explained(float(a_scores[j]), e_scores)
    ]
    return problems


def eager_outputs(detector: Detector, points: np.ndarray) -> list[torch.Tensor]:
    """The eager detector's outputs on one frame, in :class:`ExportableDetector`'s order (eager forms)."""
    net = detector.net
    tensor = torch.from_numpy(points).to(detector.device)
    batch_index = torch.zeros(len(points), dtype=torch.int64, device=detector.device)
    with torch.inference_mode():
        outputs = net(tensor, batch_index, 1)
        (detections,) = net.decode(outputs, 1)
    return list(flat_outputs(net, outputs, detections))


def _meta(detector: Detector, module: ExportableDetector, max_points: int, fmt: str) -> dict[str, Any]:
    head = detector.net.head
    grid = head.geometry
    return {
        "meta_version": META_VERSION,
        "format": fmt,
        "variant": detector.name,
        "point_features": list(detector.point_features),
        "class_names": list(detector.class_names),
        "output_names": list(module.output_names),
        "branches": {name: {"stride": s, "classes": [head.class_names[c] for c in ids]}
                     for name, (s, ids) in head.branch_specs.items()},
        "grid": {"x_min": grid.x_min, "x_max": grid.x_max, "y_min": grid.y_min, "y_max": grid.y_max,
                 "cell_size": grid.cell_size},
        "box_layout": ["x", "y", "z", "w", "l", "h", "yaw", "vx", "vy"],
        "frame_settings": detector.settings.as_dict(),
        "max_points": max_points,
        "decoding": {"score_threshold": head.score_threshold, "top_k": head.top_k, "nms_iou": head.nms_iou,
                     "max_detections": head.max_detections},
        "radet_version": radet.__version__,
        "torch_version": torch.__version__,
    }  # fmt: skip


def read_meta(path: str | os.PathLike) -> dict[str, Any]:
    """An artifact's ``radet.json`` description, read from the archive without loading the program (which
    needs the op library first, when the description names one): the ``extra/radet.json`` of a ``pt2``
    ExportedProgram, or the metadata of an ``aoti`` package."""
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
        extra = [n for n in names if n.endswith("/extra/radet.json")]
        if extra:
            return json.loads(archive.read(extra[0]))
        for name in names:
            if name.endswith("_metadata.json") and "/aotinductor/" in name:
                metadata = json.loads(archive.read(name))
                if AOTI_META_KEY in metadata:
                    return json.loads(metadata[AOTI_META_KEY])
    raise ConfigError(f"{path}: not a radet artifact (no radet.json description in the archive)")


def load_op_library(path: str | os.PathLike, meta: dict[str, Any]) -> None:
    """Loads the op library an artifact's description names (the file beside it), unless its ops are
    already registered in this process (radet's own build, or a library loaded before)."""
    library = meta.get("op_library")
    if not library:
        return
    if all(hasattr(torch.ops.radet, op.split("::")[-1]) for op in library["ops"]):
        return
    file = Path(path).parent / library["file"]
    if not file.is_file():
        raise ConfigError(f"{path}: its op library {library['file']} is not beside it ({file} is missing)")
    torch.ops.load_library(str(file))


def load_artifact(path: str | os.PathLike) -> Callable[..., Sequence[torch.Tensor]]:
    """The callable of an artifact (``points -> outputs``), as a user without radet loads it: the op library
    its description names (:func:`load_op_library`), then ``torch.export.load(path).module()`` (``pt2``)
    or ``torch._inductor.aoti_load_package(path)`` (``aoti``)."""
    meta = read_meta(path)
    load_op_library(path, meta)
    if meta.get("format") == "aoti":
        return torch._inductor.aoti_load_package(str(path))
    return torch.export.load(path).module()


def native_ops_in(program: torch.export.ExportedProgram) -> list[str]:
    """The radet ops (``radet::<name>``) the program's graph calls, sorted."""
    found = set()
    for module in program.graph_module.modules():
        for node in getattr(module, "graph", torch.fx.Graph()).nodes:
            target = node.target
            if isinstance(target, torch._ops.OpOverload) and target.namespace == "radet":
                found.add(f"radet::{target._opname}")
    return sorted(found)


def export_detector(
    detector: Detector,
    path: str | os.PathLike,
    fmt: str = "pt2",
    max_points: int = 100_000,
    check: bool = True,
    native_ops: bool | None = None,
) -> dict[str, Any]:
    """Write ``detector`` as an artifact at ``path`` (see the module docstring); returns what ``export.json``
    records: the file, its size, the trace time, the check's frames and problems.

    Args:
        native_ops: trace radet's native ops as nodes of the graph (True; the artifact then needs the op
            library, copied beside it as ``<stem>.radet_ops.so`` and named in its description), the torch
            forms only (False: torch alone runs it, slower), or the process's choice (None: the native ops
            when they are built and ``RADET_NATIVE`` allows, :mod:`radet.modules.native`).

    Raises:
        ConfigError: an unknown format, a ``max_points`` < 1, or a model whose settings graph mode does
            not take (a KPConv ``max_neighbors`` cap). RuntimeError: the artifact does not match eager (the
            file is not written).
    """
    if fmt not in ARTIFACT_FORMATS:
        raise ConfigError(f"format={fmt} is not one of {list(ARTIFACT_FORMATS)}")
    if max_points < 1:
        raise ConfigError(f"max_points={max_points} must be >= 1")
    if native_ops and not native.available():
        raise ConfigError(
            "native_ops=true: radet's native ops are not built here (python -m radet.modules.native)"
        )
    if detector.device.type != "cpu":
        log.info("exporting on %s: the program's constants and ops are for that device", detector.device)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    module = ExportableDetector(detector.net).eval()
    trace_frame = probe_frames(detector, (256,), seed=1)[0]
    example = (torch.from_numpy(trace_frame).to(detector.device),)
    points = torch.export.Dim("points", min=0, max=max_points)
    started = time.perf_counter()
    try:
        with torch.no_grad(), native.use_native(native_ops):
            program = torch.export.export(module, example, dynamic_shapes=({0: points},), strict=False)
    except ValueError as error:  # a setting graph mode refuses (named by the layer)
        raise ConfigError(f"cannot export {detector.name}: {error}") from error
    trace_seconds = time.perf_counter() - started
    meta = _meta(detector, module, max_points, fmt)
    ops = native_ops_in(program)
    partial = path.with_name(f"{path.stem}.partial{path.suffix or '.pt2'}")  # torch wants a .pt2 name
    library = path.with_name(f"{path.stem}.radet_ops.so")
    partial_library = path.with_name(f"{path.stem}.partial.radet_ops.so")
    if ops:
        shutil.copyfile(native.library_path(), partial_library)
        meta["op_library"] = {
            "file": library.name,
            "ops": ops,
            "sha256": hashlib.sha256(partial_library.read_bytes()).hexdigest(),
            "torch_version": torch.__version__,
        }
    if fmt == "aoti":  # compiled to C++ (minutes); the description as the package's metadata
        metadata = {AOTI_META_KEY: json.dumps(meta), AOTI_COLUMNS_KEY: str(len(meta["point_features"]))}
        partial.unlink(missing_ok=True)
        torch._inductor.aoti_compile_and_package(
            program, package_path=str(partial), inductor_configs={"aot_inductor.metadata": metadata}
        )
    else:
        torch.export.save(program, partial, extra_files={"radet.json": json.dumps(meta)})
    save_seconds = time.perf_counter() - started - trace_seconds
    report: dict[str, Any] = {"trace_s": trace_seconds, "save_s": save_seconds, "checked_frames": [],
                              "native_ops": ops}  # fmt: skip
    if check:
        try:
            # radet's own build already registers the ops in this process: the library copy is not loaded
            loaded = load_artifact(partial)
            problems = []
            for frame in probe_frames(detector):
                eager = eager_outputs(detector, frame)
                with torch.no_grad():
                    produced = loaded(torch.from_numpy(frame).to(detector.device))
                found = compare_outputs(
                    produced, eager, module.output_names, detector.net.head.score_threshold
                )
                problems += [f"frame of {len(frame)} points: {p}" for p in found]
                report["checked_frames"].append({"points": len(frame), "detections": int(eager[0].shape[0])})
            if problems:
                raise RuntimeError(
                    f"the exported {detector.name} does not match eager: " + "; ".join(problems[:5])
                )
        except BaseException:  # a mismatch or a failed load: leave no file
            partial.unlink(missing_ok=True)
            partial_library.unlink(missing_ok=True)
            raise
    if ops:
        os.replace(partial_library, library)
    else:
        library.unlink(missing_ok=True)  # an earlier export's, which this artifact does not use
    os.replace(partial, path)
    report.update(
        {"artifact": str(path), "bytes": path.stat().st_size, "format": fmt, "variant": detector.name,
         "outputs": list(module.output_names), "detection_outputs": list(DETECTION_OUTPUTS),
         "op_library": str(library) if ops else None}
    )  # fmt: skip
    return report


def export(cfg: DictConfig) -> dict[str, Any]:
    """Export ``cfg.ckpt_path`` (see the module docstring); returns the content of ``export.json``."""
    if OmegaConf.is_missing(cfg, "ckpt_path") or not cfg.get("ckpt_path"):
        raise ConfigError("ckpt_path is not set: python -m radet.export ckpt_path=<checkpoint>")
    overrides = [str(o) for o in cfg.get("model_overrides") or ()]
    detector = Detector.from_checkpoint(cfg.ckpt_path, device=cfg.device, overrides=overrides)
    run_dir = Path(cfg.paths.output_dir)
    out = Path(str(cfg.out)) if cfg.get("out") else run_dir / f"{detector.name}.pt2"
    native_ops = cfg.get("native_ops")
    report = export_detector(
        detector, out, str(cfg.format), int(cfg.max_points), bool(cfg.check),
        None if native_ops is None else bool(native_ops),
    )  # fmt: skip
    report["checkpoint"] = str(cfg.ckpt_path)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_metrics(run_dir / "export.json", report)
    log.info(
        "%s -> %s (%.1f MB; traced in %.1f s%s)",
        cfg.ckpt_path,
        out,
        report["bytes"] / 1e6,
        report["trace_s"],
        f", checked on {len(report['checked_frames'])} frames" if cfg.check else "",
    )
    return report


def run(cfg: DictConfig) -> dict[str, Any]:
    """:func:`export` with user errors as a one-line exit (as the command line does)."""
    return run_entry(export, cfg)


@hydra.main(config_path=str(config_dir()), config_name="export", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    check_command_line("export")
    main()
