"""``python -m radet.bench stream --input drive.mcap --fields <preset>``: what a frame costs a streaming
detector against re-aggregating it, on the same recording, in one run.

For every frame of the recording (every sweep of the reference radar, the streaming rate; and, where the
recording has them, at the ``--frame-times`` topic's stamps, e.g. the dataset's 2 Hz keyframes):

- **stream**: the sweeps that arrived since the last frame go through ``SweepBuffer.add`` (their filters,
  compensation and transform, once each), then one re-anchoring of the buffer to the ego pose at ``t``;
- **re-aggregate**: the frame built again from in-memory records, as a node without a buffer would: per
  selected sweep its transform ``sensor -> ego(t_sweep) -> world -> ego(t)`` composed, then the batch path's
  aggregation (:func:`radet.data.radar_returns.aggregate_sweeps`) over all of them.

Both start from decoded, field-mapped records in memory (no file reading, no message decoding, no model), so
the ratio is the aggregation's alone. Each frame is timed ``--repeats`` times, alternating the two; the
table gives medians per frame (ms) and stream / re-aggregate, and checks that both give the same points (to
1e-9 m). ``--scale K`` repeats each sweep's returns K times: a denser radar's sweeps (4D radars return
hundreds per sweep, nuScenes' ARS 408 clusters some 40-120). Target: <= 0.3x at the streaming rate.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from dataclasses import replace
from datetime import date

import numpy as np

from radet.data.frames import FrameSettings
from radet.data.geometry import invert_pose
from radet.data.radar_returns import RETURN_COLUMNS, aggregate_sweeps
from radet.data.ros.frames import RecordingFrames
from radet.data.sweep_buffer import RadarSweep, SweepBuffer


def _settings(args: argparse.Namespace) -> FrameSettings:
    if args.ckpt:
        from radet.inference import Detector

        return Detector.from_checkpoint(args.ckpt).settings
    return FrameSettings(point_features=tuple(args.columns), nsweeps=args.nsweeps)


def _rebuild(
    by_key: dict[tuple[str, int], RadarSweep],
    chosen: dict[str, list[int]],
    time_ns: int,
    world_to_ego: np.ndarray,
    settings: FrameSettings,
) -> np.ndarray:
    """The frame re-aggregated from the in-memory records of its sweeps (``by_key``: (sensor, stamp) ->
    sweep, built once outside the timing)."""
    parts = []
    for sensor, times in chosen.items():
        for stamp in times:
            sweep = by_key[(sensor, stamp)]
            transform = world_to_ego @ sweep.ego_to_world @ sweep.sensor_to_ego
            parts.append((sweep.records, transform, float(np.float32((time_ns - stamp) * 1e-9))))
    return aggregate_sweeps(
        parts, settings.point_features, settings.point_range, settings.state_filter, settings.min_distance
    )


def measure(
    frames: RecordingFrames, times: list[int], settings: FrameSettings, repeats: int, scale: int = 1
) -> dict:
    """Median ms per frame of the stream and of re-aggregating, and the frames whose points disagree."""
    sweeps = list(frames.sweeps())
    if scale > 1:  # denser radars: each sweep's returns repeated
        sweeps = [replace(s, records=np.tile(s.records, scale)) for s in sweeps]
    order = frames.radar_topics
    by_key = {(s.sensor, s.time_ns): s for s in sweeps}
    stream_ms: list[float] = []
    rebuild_ms: list[float] = []
    disagree = 0
    for _ in range(repeats):
        buffer = SweepBuffer(
            settings.nsweeps,
            settings.point_features,
            settings.point_range,
            frames.state_filter,
            settings.min_distance,
            keep=16,
            sensors=order,
        )
        added = 0
        wait = frames.max_wait_ns
        for time_ns in times:
            world_to_ego = invert_pose(frames.ego_pose(time_ns))
            tic = time.perf_counter()
            while added < len(sweeps) and sweeps[added].time_ns <= time_ns + wait:
                buffer.add(sweeps[added])
                added += 1
            streamed = buffer.frame(time_ns, world_to_ego, wait)
            stream_ms.append(1e3 * (time.perf_counter() - tic))
            chosen = buffer.selection(time_ns, wait)
            tic = time.perf_counter()
            rebuilt = _rebuild(by_key, chosen, time_ns, world_to_ego, settings)
            rebuild_ms.append(1e3 * (time.perf_counter() - tic))
            same = rebuilt.shape == streamed.shape and np.allclose(rebuilt, streamed, rtol=0, atol=1e-9)
            disagree += not same
    points = len(streamed) if times else 0
    return {
        "frames": len(times),
        "points": points,
        "stream_ms": statistics.median(stream_ms) if stream_ms else float("nan"),
        "rebuild_ms": statistics.median(rebuild_ms) if rebuild_ms else float("nan"),
        "disagree": disagree // max(repeats, 1),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m radet.bench stream", description=__doc__.splitlines()[0])
    parser.add_argument("--input", required=True, help="an MCAP file or a rosbag2 folder")
    parser.add_argument("--fields", required=True, help="the radar messages' field layout: a preset name")
    parser.add_argument("--frame-times", default="/keyframes", help="a topic of frame times ('' for none)")
    parser.add_argument("--ckpt", default=None, help="take the columns, sweeps and filters of a checkpoint")
    parser.add_argument(
        "--columns", nargs="+", default=["x", "y", "v_r", "rcs", "dt"], choices=RETURN_COLUMNS
    )
    parser.add_argument("--nsweeps", type=int, default=7)
    parser.add_argument("--max-wait", type=float, default=0.05, help="seconds a frame waits for a sweep")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--scale", type=int, nargs="+", default=[1], help="also time sweeps of this many times the returns"
    )
    args = parser.parse_args(argv)
    settings = _settings(args)
    frames = RecordingFrames(args.input, settings, args.fields, max_wait=args.max_wait)
    rows = [("every sweep of " + frames.radar_topics[0], frames.times)]
    if args.frame_times and args.frame_times in frames.recording.topics:
        keyed = RecordingFrames(
            args.input, settings, args.fields, frame_times=args.frame_times, max_wait=args.max_wait
        )
        rows.append((f"at {args.frame_times}", keyed.times))
    print(
        f"radet.bench stream, {date.today()}, {platform.processor() or platform.machine()}, "
        f"{len(frames.radar_topics)} radars x {settings.nsweeps} sweeps, columns "
        f"{list(settings.point_features)}"
    )
    header = f"{'frames':<48} {'n':>5} {'points':>7} {'stream ms':>10} {'re-aggregate ms':>16} {'ratio':>6}"
    print(f"{header} disagree")
    failed = False
    for (label, times), scale in ((row, k) for k in args.scale for row in rows):
        result = measure(frames, times, settings, args.repeats, scale)
        label = label if scale == 1 else f"{label}, {scale}x returns"
        ratio = result["stream_ms"] / result["rebuild_ms"]
        failed |= result["disagree"] > 0
        print(
            f"{label:<48} {result['frames']:>5} {result['points']:>7} {result['stream_ms']:>10.3f} "
            f"{result['rebuild_ms']:>16.3f} {ratio:>5.2f}x {result['disagree']}"
        )
    return 1 if failed else 0
