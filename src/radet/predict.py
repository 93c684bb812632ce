"""``python -m radet.predict ckpt_path=... input=...``: a trained model on a user's frames.

Config: ``conf/predict.yaml``.

``input`` is one of:

- a dataset root (nuScenes or TruckScenes format: it holds ``<version>/sample.json``; the registered
  dataset whose frames class recognises it, :func:`radet.data.registry.dataset_frames`) with ``split=``,
  ``scenes=[...]`` or ``samples=[...]``: each sample aggregated exactly as in training and evaluation (the
  checkpoint's columns, sweeps, filters and minimum distance), boxes in the sample's reference frame (the
  JSON names it and gives its pose in the global frame);
- a frame file or a folder of them, one frame per file: ``.npy`` ``[N, F]``, ``.bin`` float32 rows of
  ``columns``, ``.pcd`` (:func:`radet.data.frames.read_frame_file`); boxes in the file's own frame;
- a ROS 2 recording (an ``.mcap`` file or a rosbag2 folder of MCAP storage) with ``radar_topics=``,
  ``fields=``, ``odom_frame=`` / ``base_frame=`` or ``odometry_topic=``, and ``frame_times=``, ``rate_hz=`` or
  ``reference_radar=`` (:class:`radet.data.ros.frames.RecordingFrames`): each frame the radars' last sweeps
  re-anchored to the ego pose at its time, as the training data aggregates them; boxes in ``base_frame`` at
  that time (docs/predict.md).

Writes into the run folder (``logs/predict/runs/<date>_<time>``): ``predictions/<frame>.json`` per frame
(boxes: center, size w/l/h, yaw, velocity, score, label, class_name), ``plots/<frame>.png`` with
``plot=true``, ``detections.mcap`` (Foxglove) / ``detections.rrd`` (rerun) with ``output=mcap`` / ``rerun``
(:mod:`radet.viewer_outputs`), and ``summary.json`` (frames, boxes, skips, frames/s). Each file is written
whole or not at all, and the run's outputs only when the run succeeds (they are staged in
``.predict-partial/`` and moved into place at the end). A progress bar runs on stderr; frames/s are printed
at the end (end to end, and the model alone).

Bad input (an unreadable file, a column count that does not match ``columns``, an empty or non-finite
frame, an unreadable radar file of a sample) ends the run with one line naming the file, or with
``on_bad_file=skip`` is skipped, logged and counted in ``summary.json``. A frame without detections gets a
JSON with no boxes.
"""

from __future__ import annotations

import logging
import os
import shutil
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from radet.cli import check_command_line, run_entry, write_metrics
from radet.data.frames import FRAME_SUFFIXES, Frame, FrameError, read_frame_file
from radet.data.pcd import RadarFileError
from radet.data.registry import dataset_frames
from radet.data.ros.recording import is_recording
from radet.errors import ConfigError
from radet.inference import Detector, FrameDetections
from radet.paths import config_dir
from radet.viewer_outputs import FRAME_SPACING_NS, OUTPUT_FILES, OUTPUT_FORMATS, ViewedFrame, viewer_recording

log = logging.getLogger(__name__)

__all__ = ["FrameSource", "main", "open_input", "predict"]

#: The reference frame of a file's boxes (written into every JSON; a dataset sample's: its frames class's).
FILE_FRAME = "the input file's own frame (its x, y, z axes; m, rad, m/s)"


@dataclass
class FrameSource:
    """The frames of an ``input``: names (unique; the output file names), loaders, and what they are."""

    names: list[str]
    loaders: list[Callable[[], Frame]]
    sources: list[str]
    frame_of_reference: str
    description: str
    #: Skips counted by the source itself (a recording's bad messages), merged into the summary's.
    skipped: Mapping[str, int] = field(default_factory=dict)
    #: The name of the boxes' frame in a viewer's recording (output=mcap).
    frame_id: str = "frame"
    #: Each frame's time (ns) where the input has a timeline (a recording), else None.
    times: list[int] | None = None

    def __len__(self) -> int:
        return len(self.names)


def _listed(value: Any, key: str) -> list[str] | None:
    if value is None:
        return None
    if isinstance(value, str):  # samples=abc: one token
        return [value]
    values = [str(v) for v in value]
    if not values:
        raise ConfigError(f"{key}=[] is empty: give at least one, or leave it unset")
    return values


def open_input(cfg: DictConfig, detector: Detector) -> FrameSource:
    """The frames ``cfg.input`` names (see the module docstring).

    Raises:
        FileNotFoundError: no such input. ConfigError: selectors that do not fit the input, declared
        columns without one the model reads, a folder without frame files, two files of one name.
        FrameError: an unknown split, scene or sample token.
    """
    root = Path(str(cfg.input)).expanduser()
    if not root.exists():
        raise FileNotFoundError(f"input not found: {root}")
    split, scenes = cfg.get("split"), _listed(cfg.get("scenes"), "scenes")
    samples = _listed(cfg.get("samples"), "samples")
    if is_recording(root):
        given = [k for k in ("split", "scenes", "samples", "columns") if cfg.get(k) is not None]
        if given:
            raise ConfigError(
                f"{given[0]}= does not apply to a recording (input={root}): see radar_topics=, fields="
            )
        return _recording_source(cfg, root, detector)
    frames_class, version = dataset_frames(root, cfg.get("version")) if root.is_dir() else (None, None)
    if frames_class is not None:
        frames = frames_class(root, version, detector.settings, split=split, scenes=scenes, samples=samples)
        names = [frames.token(k) for k in range(len(frames))]
        return FrameSource(
            names=names,
            loaders=[lambda k=k: frames[k] for k in range(len(frames))],
            sources=[f"{root}/{version}:{name}" for name in names],
            frame_of_reference=frames.frame_of_reference,
            description=f"{len(frames)} samples of {root} ({version})",
            frame_id="ego",
        )
    selectors = [k for k, v in (("split", split), ("scenes", scenes), ("samples", samples)) if v]
    if selectors:
        raise ConfigError(
            f"{selectors[0]}= selects a dataset's samples, but input={root} is no dataset root "
            "(no <version>/sample.json)"
        )
    columns = [str(c) for c in cfg.columns] if cfg.get("columns") is not None else None
    if columns is not None:
        missing = [c for c in detector.point_features if c not in columns]
        if missing:
            raise ConfigError(
                f"columns={columns} lacks {missing[0]!r}, which the checkpoint's model reads "
                f"({list(detector.point_features)})"
            )
    if root.is_dir():
        files = sorted(p for p in root.iterdir() if p.is_file() and p.suffix.lower() in FRAME_SUFFIXES)
        others = sum(1 for p in root.iterdir() if p.is_file() and p.suffix.lower() not in FRAME_SUFFIXES)
        if not files:
            raise ConfigError(f"input={root}: no frame files ({', '.join(FRAME_SUFFIXES)}) in the folder")
        if others:
            log.info("input=%s: %d files of other types ignored", root, others)
    else:
        files = [root]
    seen: dict[str, Path] = {}
    for path in files:
        if path.stem in seen:
            raise ConfigError(
                f"{seen[path.stem]} and {path} would write the same {path.stem}.json: rename one"
            )
        seen[path.stem] = path
    settings = detector.settings
    return FrameSource(
        names=[p.stem for p in files],
        loaders=[lambda p=p: read_frame_file(p, columns, settings) for p in files],
        sources=[str(p) for p in files],
        frame_of_reference=FILE_FRAME,
        description=f"{len(files)} frame file(s) of {root}",
    )


def _recording_source(cfg: DictConfig, root: Path, detector: Detector) -> FrameSource:
    """The frames of a ROS 2 recording (:class:`~radet.data.ros.frames.RecordingFrames`), read in order."""
    from radet.data.ros.frames import RecordingFrames

    fields = cfg.get("fields")
    if fields is None:
        raise ConfigError("fields= is not set: the radar messages' field layout (a preset or a mapping)")
    frames = RecordingFrames(
        root,
        detector.settings,
        fields if isinstance(fields, str) else OmegaConf.to_container(fields),
        radar_topics=_listed(cfg.get("radar_topics"), "radar_topics"),
        odom_frame=str(cfg.get("odom_frame", "odom")),
        base_frame=str(cfg.get("base_frame", "base_link")),
        odometry_topic=cfg.get("odometry_topic"),
        frame_times=cfg.get("frame_times"),
        rate_hz=cfg.get("rate_hz"),
        reference_radar=cfg.get("reference_radar"),
        max_wait=float(cfg.get("max_wait", 0.05)),
        on_bad_file=str(cfg.on_bad_file),
    )
    return FrameSource(
        names=frames.names,
        loaders=[frames.next_frame] * len(frames),  # in order: each call builds the next frame
        sources=[f"{root}@{name}" for name in frames.names],
        frame_of_reference=(
            f"{frames.base_frame} at the frame's time (the ego frame; its pose in {frames.odom_frame} is "
            "reference_to_global; m, rad, m/s)"
        ),
        description=f"{len(frames)} frames of {root} ({len(frames.radar_topics)} radars)",
        frame_id=frames.base_frame,
        times=frames.times,
        skipped=frames.skipped,
    )


def _check(cfg: DictConfig) -> None:
    for key in ("ckpt_path", "input"):
        if OmegaConf.is_missing(cfg, key) or not cfg.get(key):
            raise ConfigError(
                f"{key} is not set: python -m radet.predict ckpt_path=<checkpoint> input=<data>"
            )
    if not Path(str(cfg.input)).expanduser().exists():  # before the checkpoint is read: fail fast
        raise FileNotFoundError(f"input not found: {Path(str(cfg.input)).expanduser()}")
    if cfg.on_bad_file not in ("error", "skip"):
        raise ConfigError(f"on_bad_file={cfg.on_bad_file} is not one of [error, skip]")
    if int(cfg.batch_size) < 1:
        raise ConfigError(f"batch_size={cfg.batch_size} must be >= 1")
    unknown = [o for o in _outputs(cfg) if o not in OUTPUT_FORMATS]
    if unknown:
        raise ConfigError(f"output={unknown[0]} is not one of {list(OUTPUT_FORMATS)}")


def _outputs(cfg: DictConfig) -> list[str]:
    value = cfg.get("output", "json")
    return [str(value)] if isinstance(value, str) else [str(v) for v in value]


def _record(frame: Frame, detections: FrameDetections, source: FrameSource, k: int, det: Detector) -> dict:
    pose = frame.reference_to_global
    return {
        "frame": source.names[k],
        "source": source.sources[k],
        "frame_of_reference": source.frame_of_reference,
        "reference_to_global": None if pose is None else np.asarray(pose, dtype=np.float64).tolist(),
        "model": det.name,
        "points": len(frame),
        "class_names": list(det.class_names),
        "boxes": detections.records(),
    }


def _plot(frame: Frame, detections: FrameDetections, path: Path, det: Detector, threshold: float) -> None:
    from radet.lit.plots import plot_bev

    x_min, y_min, x_max, y_max = det.settings.point_range
    plot_bev(
        frame.points,
        frame.columns,
        frame.gt_boxes,
        detections.boxes,
        detections.scores,
        detections.labels,
        frame.gt_labels,
        det.class_names,
        path=path,
        score_threshold=threshold,
        extent=max(abs(x_min), abs(y_min), abs(x_max), abs(y_max)),
        title=f"{det.name}: {frame.name}",
    )


def predict(cfg: DictConfig) -> dict[str, Any]:
    """Run ``cfg.ckpt_path`` on ``cfg.input``; returns the content of ``summary.json``."""
    _check(cfg)
    overrides = [str(o) for o in cfg.get("model_overrides") or ()]
    if cfg.get("score_threshold") is not None:
        overrides.append(f"model.head.score_threshold={float(cfg.score_threshold)}")
    detector = Detector.from_checkpoint(
        cfg.ckpt_path, device=cfg.device, overrides=overrides, batch_size=int(cfg.batch_size)
    )
    source = open_input(cfg, detector)
    run_dir = Path(cfg.paths.output_dir)
    # The outputs go into a staging folder moved into place when every frame is done: a run that fails
    # part-way leaves no predictions (only its log), never the first frames' as if they were the run's.
    staging = run_dir / ".predict-partial"
    shutil.rmtree(staging, ignore_errors=True)
    (staging / "predictions").mkdir(parents=True)
    if cfg.plot:
        (staging / "plots").mkdir(parents=True)
    try:
        summary = _predict_frames(cfg, detector, source, staging)
        for name in ("predictions", "plots"):
            if (staging / name).is_dir():
                shutil.rmtree(run_dir / name, ignore_errors=True)  # an earlier run's, in a reused folder
                os.replace(staging / name, run_dir / name)
        for kind, name in OUTPUT_FILES.items():
            if (staging / name).is_file():
                os.replace(staging / name, run_dir / name)
                summary[f"{kind}_recording"] = str(run_dir / name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    write_metrics(run_dir / "summary.json", summary)
    skipped = summary["skipped"]
    skips = f", skipped {sum(skipped.values())} ({skipped})" if skipped else ""
    rates = f"{summary['frames_per_second'] or 0:.1f} frames/s end to end, "
    rates += f"{summary['model_frames_per_second'] or 0:.1f} frames/s model and decoding"
    print(
        f"{summary['frames']} frames, {summary['boxes']} boxes in {summary['seconds']:.2f} s: {rates} "
        f"({detector.device}, {torch.get_num_threads()} threads){skips}; outputs in {run_dir}"
    )
    return summary


def _predict_frames(cfg: DictConfig, detector: Detector, source: FrameSource, out: Path) -> dict[str, Any]:
    """Every frame of ``source`` through ``detector``, the outputs into ``out``; returns the summary."""
    skipped: dict[str, int] = {}
    boxes = frames_done = 0
    model_seconds = 0.0
    started = time.perf_counter()

    def flush(batch: list[tuple[int, Frame]]) -> None:
        nonlocal boxes, frames_done, model_seconds
        if not batch:
            return
        inputs = [
            Frame(
                f.select(detector.point_features, strict=False),
                detector.point_features,
                f.name,
                f.reference_to_global,
            )
            for _, f in batch
        ]
        tic = time.perf_counter()
        results = detector(inputs)
        model_seconds += time.perf_counter() - tic
        for (k, frame), detections in zip(batch, results, strict=True):
            write_metrics(
                out / "predictions" / f"{source.names[k]}.json",
                _record(frame, detections, source, k, detector),
            )
            if cfg.plot:
                _plot(
                    frame,
                    detections,
                    out / "plots" / f"{source.names[k]}.png",
                    detector,
                    float(cfg.plot_score_threshold),
                )
            for viewer in viewers:
                viewer.add(
                    ViewedFrame(
                        source.times[k] if source.times is not None else k * FRAME_SPACING_NS,
                        source.frame_id,
                        frame.select(detector.point_features, strict=False),
                        detector.point_features,
                        detections,
                        frame.reference_to_global,
                    )
                )
            boxes += len(detections)
            frames_done += 1
        batch.clear()

    viewers = [
        viewer_recording(kind, out / OUTPUT_FILES[kind], detector.class_names)
        for kind in _outputs(cfg)
        if kind in OUTPUT_FILES
    ]
    pending: list[tuple[int, Frame]] = []
    with _progress(bool(cfg.progress), len(source), source.description) as advance:
        for k, load in enumerate(source.loaders):
            try:
                frame = load()
                if frame is not None:  # None: the source skipped it and counted why
                    pending.append((k, frame))
            except (FileNotFoundError, RadarFileError) as error:
                if cfg.on_bad_file == "error":
                    raise
                kind = "bad_file" if not isinstance(error, FrameError) else "bad_frame"
                skipped[kind] = skipped.get(kind, 0) + 1
                where = "" if str(error).startswith(source.sources[k]) else f"{source.sources[k]}: "
                log.warning("skipped (on_bad_file=skip): %s%s", where, error)
            if len(pending) >= detector.batch_size:
                flush(pending)
            advance()
        flush(pending)
    for viewer in viewers:
        viewer.close()
    seconds = time.perf_counter() - started
    for kind, count in source.skipped.items():
        skipped[kind] = skipped.get(kind, 0) + count
    summary = {
        "checkpoint": str(cfg.ckpt_path),
        "model": detector.name,
        "input": str(cfg.input),
        "frames": frames_done,
        "frames_listed": len(source),
        "skipped": skipped,
        "boxes": boxes,
        "seconds": seconds,
        "frames_per_second": frames_done / seconds if seconds > 0 else None,
        "model_frames_per_second": frames_done / model_seconds if model_seconds > 0 else None,
        "device": str(detector.device),
        "threads": torch.get_num_threads(),
    }
    return summary


class _progress:
    """A rich progress bar on stderr (a no-op when disabled); ``with _progress(...) as advance``."""

    def __init__(self, enabled: bool, total: int, description: str) -> None:
        self.enabled, self.total, self.description = enabled, total, description
        self.bar = None

    def __enter__(self) -> Callable[[], None]:
        if not self.enabled:
            return lambda: None
        from rich.console import Console
        from rich.progress import Progress

        self.bar = Progress(console=Console(stderr=True))
        self.bar.start()
        task = self.bar.add_task(self.description, total=self.total)
        return lambda: self.bar.advance(task)

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.stop()


def run(cfg: DictConfig) -> dict[str, Any]:
    """:func:`predict` with user errors as a one-line exit (as the command line does)."""
    return run_entry(predict, cfg)


@hydra.main(config_path=str(config_dir()), config_name="predict", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    check_command_line("predict")  # a config choice that does not exist: one line, before Hydra runs anything
    torch.set_float32_matmul_precision("high")
    main()
