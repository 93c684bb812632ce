"""The sample index: everything a worker needs to load a sample, built once from the nuScenes tables.

Per sample: token, timestamp, scene, the reference pose (ego at the LIDAR_TOP keyframe), for each
radar the files of its last ``nsweeps`` sweeps with their sensor -> reference transforms and time
lags, and the ground-truth boxes in the reference frame. Ragged data (sweeps, boxes) are flat
arrays with per-sample offsets, so the index is a handful of numpy arrays: cheap to share with
DataLoader workers (no ``NuScenes`` object, no pickled dicts) and to cache as ``.npz``.

The cache lives in ``cache_dir`` (default ``<root>/.radet_cache``), one file per (version, split,
settings); it records the size and mtime of the tables it was built from and is rebuilt when any
changed. A ``cache_dir`` shared by several roots (``data.cache_dir=``) also keys each file by the
resolved root (:func:`shared_cache_root`), so two roots keep two caches instead of rebuilding each
other's. Splits are the official ones by scene name (``create_splits_scenes``).

Fewer than ``nsweeps`` sweeps exist at the start of a scene: the index then holds the sweeps
that exist (``sweep_count`` tells how many) — the devkit's ``from_file_multisweep`` does the same.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Literal

import numpy as np
from nuscenes.eval.detection.constants import ATTRIBUTE_NAMES, DETECTION_NAMES
from nuscenes.eval.detection.utils import category_to_detection_name
from nuscenes.utils.splits import create_splits_scenes

from radet.data.geometry import invert_pose, pose_matrix
from radet.data.index_cache import cached_index, default_cache_dir, shared_cache_root

log = logging.getLogger(__name__)

RADAR_CHANNELS: tuple[str, ...] = (
    "RADAR_FRONT",
    "RADAR_FRONT_LEFT",
    "RADAR_FRONT_RIGHT",
    "RADAR_BACK_LEFT",
    "RADAR_BACK_RIGHT",
)
#: Detection classes in label order (the devkit's order).
CLASS_NAMES: tuple[str, ...] = tuple(DETECTION_NAMES)
#: Attribute names in the order of ``SampleIndex.attributes`` (-1: no attribute).
ATTRIBUTES: tuple[str, ...] = tuple(ATTRIBUTE_NAMES)
INDEX_FORMAT = 4  # bump when the arrays below change meaning (4: float64 sweep transforms)
_TABLES = (
    "scene",
    "sample",
    "sample_data",
    "ego_pose",
    "calibrated_sensor",
    "sensor",
    "sample_annotation",
    "instance",
    "category",
    "attribute",
)


@dataclass
class SampleIndex:
    """Flat arrays describing S samples, W sweeps and B boxes.

    Attributes:
        tokens: [S] sample tokens. timestamps: [S] int64 microseconds. scene_names: [S].
        reference_to_global: [S, 4, 4] float64, pose of the reference frame (ego at the LIDAR_TOP keyframe).
        sweep_offsets: [S + 1] int64; sample i owns sweeps sweep_offsets[i]:sweep_offsets[i + 1].
        sweep_prefixes: [P] bytes, shared starts of file names; sweep_prefix: [W] int32 into them;
        sweep_suffix: [W] bytes, the rest of each file name (relative to the dataset root).
        sweep_channel: [W] int8 index into :data:`RADAR_CHANNELS`.
        sweep_to_reference: [W, 3, 4] float64, rows of the sensor -> reference transform (float64: a
        streaming detector that moves each sweep to the global frame once and re-anchors the buffer then
        gives the same float32 points, :mod:`radet.data.sweep_buffer`).
        sweep_time_lag: [W] float32 seconds, t_ref - t_sweep.
        box_offsets: [S + 1] int64; boxes: [B, 9] float32 (x, y, z, w, l, h, yaw, vx, vy) in the
        reference frame (m, rad, m/s; vx, vy NaN when the track has no neighbour within the devkit's
        time window). labels: [B] int64 into :data:`CLASS_NAMES`. num_lidar_pts, num_radar_pts: [B] int32.
        attributes: [B] int8 into :data:`ATTRIBUTES`, -1 for none.
        ego_distance: [B] float32 BEV distance of the box centre from the ego (m).
        rack_offsets: [S + 1] int64; racks: [R, 7] float32 (x, y, z, w, l, h, yaw) bicycle racks in the
        reference frame (the official evaluation drops bicycles and motorcycles parked in them).
    """

    tokens: np.ndarray
    timestamps: np.ndarray
    scene_names: np.ndarray
    reference_to_global: np.ndarray
    sweep_offsets: np.ndarray
    sweep_prefixes: np.ndarray
    sweep_prefix: np.ndarray
    sweep_suffix: np.ndarray
    sweep_channel: np.ndarray
    sweep_to_reference: np.ndarray
    sweep_time_lag: np.ndarray
    box_offsets: np.ndarray
    boxes: np.ndarray
    labels: np.ndarray
    num_lidar_pts: np.ndarray
    num_radar_pts: np.ndarray
    attributes: np.ndarray
    ego_distance: np.ndarray
    rack_offsets: np.ndarray
    racks: np.ndarray

    def __len__(self) -> int:
        return len(self.tokens)

    def sweeps(self, i: int) -> list[tuple[str, str, np.ndarray, float]]:
        """Sample i's sweeps: (file relative to the root, channel, sensor->reference [4, 4], time lag s)."""
        start, stop = int(self.sweep_offsets[i]), int(self.sweep_offsets[i + 1])
        transforms = np.zeros((stop - start, 4, 4))  # one array; each sweep gets a [4, 4] view of it
        transforms[:, :3] = self.sweep_to_reference[start:stop]
        transforms[:, 3, 3] = 1.0
        prefixes = self.sweep_prefixes
        return [
            ((prefixes[p] + suffix).decode(), RADAR_CHANNELS[c], transform, lag)
            for p, suffix, c, transform, lag in zip(
                self.sweep_prefix[start:stop].tolist(),
                self.sweep_suffix[start:stop].tolist(),
                self.sweep_channel[start:stop].tolist(),
                transforms,
                self.sweep_time_lag[start:stop].tolist(),
                strict=True,
            )
        ]

    def sweep_count(self, i: int) -> dict[str, int]:
        """Number of sweeps of each radar of sample i (fewer than nsweeps at the start of a scene)."""
        channels = self.sweep_channel[self.sweep_offsets[i] : self.sweep_offsets[i + 1]]
        return {c: int((channels == k).sum()) for k, c in enumerate(RADAR_CHANNELS)}

    def box_slice(self, i: int) -> slice:
        return slice(int(self.box_offsets[i]), int(self.box_offsets[i + 1]))

    def rack_slice(self, i: int) -> slice:
        return slice(int(self.rack_offsets[i]), int(self.rack_offsets[i + 1]))

    def nbytes(self) -> int:
        """Memory held by the arrays (bytes)."""
        return sum(getattr(self, f.name).nbytes for f in fields(self))


class TableError(FileNotFoundError):
    """A nuScenes table is missing or unreadable; the message names the file."""


def load_table(table_root: Path, name: str) -> list[dict]:
    """The rows of ``table_root/name.json``; :class:`TableError` naming the file if missing or invalid."""
    path = table_root / f"{name}.json"
    try:
        with open(path) as handle:
            return json.load(handle)
    except FileNotFoundError:
        raise TableError(f"nuScenes table not found: {path}") from None
    except json.JSONDecodeError as error:
        raise TableError(f"nuScenes table {path} is not valid JSON: {error}") from None


def _split_name(filename: str) -> tuple[str, str]:
    """Split a file name into a prefix shared by many files (up to the last '__' or '/') and the rest."""
    cut = filename.rfind("__")
    cut = cut + 2 if cut >= 0 else filename.rfind("/") + 1
    return filename[:cut], filename[cut:]


def _yaw_of(rotation: np.ndarray) -> float:
    return float(np.arctan2(rotation[1, 0], rotation[0, 0]))


def box_velocity(
    annotations: dict[str, dict],
    sample_times: dict[str, int],
    token: str,
    *,
    zero_span: Literal["nan", "divide"],
    max_time_diff: float = 1.5,
) -> np.ndarray:
    """Global velocity [3] (m/s) of an annotation: the devkit's ``NuScenes.box_velocity``, re-implemented.

    Central difference over the previous and next annotation of the track (one-sided at its ends), NaN
    for a single-annotation track or when the time span exceeds ``max_time_diff`` (twice that for a
    central difference). The span is ``1e-6 * t_last - 1e-6 * t_first`` (seconds from microseconds, the
    devkit's arithmetic: it differs from ``1e-6 * (t_last - t_first)`` by ~1e-7 s at nuScenes timestamps).

    Args:
        annotations: ``sample_annotation`` rows by token. sample_times: sample token -> timestamp (us).
        token: the annotation.
        zero_span: what a span ``<= 0`` (two samples of the track with equal or decreasing timestamps)
            gives. ``"divide"``: the devkit's division (+-inf, NaN for no displacement, or a velocity of
            the wrong sign): the evaluation's ground truth (:mod:`radet.data.nuscenes.ground_truth`) must
            be the devkit's, whatever the tables hold, to equal ``DetectionEval``. ``"nan"``: unknown, as
            for a too long span: the index's training targets, where an infinite or reversed velocity would
            be a wrong target (NaN velocities are not trained on).
        max_time_diff: seconds, the devkit's default.

    Raises:
        TableError: the annotation's ``prev`` or ``next`` is no annotation of the table.
        ValueError: ``zero_span`` is neither ``"nan"`` nor ``"divide"``.
    """
    if zero_span not in ("nan", "divide"):
        raise ValueError(f'box_velocity: zero_span must be "nan" or "divide", got {zero_span!r}')
    current = annotations[token]
    has_prev, has_next = current["prev"] != "", current["next"] != ""
    if not has_prev and not has_next:
        return np.full(3, np.nan)
    try:
        first = annotations[current["prev"]] if has_prev else current
        last = annotations[current["next"]] if has_next else current
    except KeyError as error:
        raise TableError(
            f"sample_annotation.json: annotation {token} links to missing annotation {error}"
        ) from None
    time_diff = 1e-6 * sample_times[last["sample_token"]] - 1e-6 * sample_times[first["sample_token"]]
    if time_diff > (2 * max_time_diff if has_prev and has_next else max_time_diff):
        return np.full(3, np.nan)
    if time_diff <= 0 and zero_span == "nan":
        return np.full(3, np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):  # "divide": the devkit divides a zero span too
        return (np.asarray(last["translation"]) - np.asarray(first["translation"])) / time_diff


def build_index(root: str | Path, version: str, split: str, nsweeps: int = 7) -> SampleIndex:
    """Build the index of ``split`` from the tables under ``root/version`` (no cache)."""
    table_root = Path(root) / version
    if not table_root.is_dir():
        raise TableError(
            f"nuScenes version folder not found: {table_root} (check data.root and data.version)"
        )
    splits = create_splits_scenes()
    if split not in splits:
        raise KeyError(f"unknown split '{split}'; official splits: {sorted(splits)}")
    tables = {name: load_table(table_root, name) for name in _TABLES}
    by_token = {name: {row["token"]: row for row in rows} for name, rows in tables.items()}
    channel_of_sensor = {row["token"]: row["channel"] for row in tables["sensor"]}
    channel_of_calibration = {
        row["token"]: channel_of_sensor[row["sensor_token"]] for row in tables["calibrated_sensor"]
    }
    keyframes: dict[str, dict[str, dict]] = {}
    for row in tables["sample_data"]:
        if row["is_key_frame"]:
            keyframes.setdefault(row["sample_token"], {})[
                channel_of_calibration[row["calibrated_sensor_token"]]
            ] = row
    category_name = {row["token"]: row["name"] for row in tables["category"]}
    category_of_instance = {row["token"]: category_name[row["category_token"]] for row in tables["instance"]}
    class_of_instance = {
        token: category_to_detection_name(name) for token, name in category_of_instance.items()
    }
    annotations_of: dict[str, list[dict]] = {}
    for row in tables["sample_annotation"]:
        annotations_of.setdefault(row["sample_token"], []).append(row)
    sample_times = {row["token"]: row["timestamp"] for row in tables["sample"]}
    attribute_name = {row["token"]: row["name"] for row in tables["attribute"]}
    scene_of = by_token["scene"]
    wanted = set(splits[split])

    def pose(record: dict) -> np.ndarray:
        return pose_matrix(record["translation"], record["rotation"])

    samples = sorted(
        (s for s in tables["sample"] if scene_of[s["scene_token"]]["name"] in wanted),
        key=lambda s: (scene_of[s["scene_token"]]["name"], s["timestamp"]),
    )
    columns: dict[str, list] = {f.name: [] for f in fields(SampleIndex)}
    prefixes: dict[str, int] = {}
    sweep_total = box_total = rack_total = 0
    columns["sweep_offsets"].append(0)
    columns["box_offsets"].append(0)
    columns["rack_offsets"].append(0)
    for sample in samples:
        data = keyframes.get(sample["token"], {})
        missing = [c for c in ("LIDAR_TOP", *RADAR_CHANNELS) if c not in data]
        if missing:
            raise TableError(
                f"{table_root}/sample_data.json: sample {sample['token']} has no keyframe for {missing}"
            )
        reference = data["LIDAR_TOP"]
        reference_to_global = pose(by_token["ego_pose"][reference["ego_pose_token"]])
        global_to_reference = invert_pose(reference_to_global)
        columns["tokens"].append(sample["token"])
        columns["timestamps"].append(sample["timestamp"])
        columns["scene_names"].append(scene_of[sample["scene_token"]]["name"])
        columns["reference_to_global"].append(reference_to_global)
        for channel_index, channel in enumerate(RADAR_CHANNELS):
            record = data[channel]
            for _ in range(nsweeps):
                sensor_to_ego = pose(by_token["calibrated_sensor"][record["calibrated_sensor_token"]])
                ego_to_global = pose(by_token["ego_pose"][record["ego_pose_token"]])
                transform = global_to_reference @ ego_to_global @ sensor_to_ego
                prefix, suffix = _split_name(record["filename"])
                columns["sweep_prefix"].append(prefixes.setdefault(prefix, len(prefixes)))
                columns["sweep_suffix"].append(suffix)
                columns["sweep_channel"].append(channel_index)
                columns["sweep_to_reference"].append(transform[:3])
                columns["sweep_time_lag"].append(1e-6 * (reference["timestamp"] - record["timestamp"]))
                sweep_total += 1
                if not record["prev"]:
                    break
                if record["prev"] not in by_token["sample_data"]:
                    raise TableError(
                        f"{table_root}/sample_data.json: {record['token']} links to missing prev "
                        f"{record['prev']}"
                    )
                record = by_token["sample_data"][record["prev"]]
        columns["sweep_offsets"].append(sweep_total)
        rotation_to_reference = global_to_reference[:3, :3]
        for ann in annotations_of.get(sample["token"], []):
            label = class_of_instance[ann["instance_token"]]
            centre = global_to_reference[:3, :3] @ np.asarray(ann["translation"]) + global_to_reference[:3, 3]
            yaw = _yaw_of(rotation_to_reference @ pose_matrix([0, 0, 0], ann["rotation"])[:3, :3])
            if category_of_instance[ann["instance_token"]] == "static_object.bicycle_rack":
                columns["racks"].append([*centre, *ann["size"], yaw])
                rack_total += 1
            if label is None:
                continue  # not one of the 10 detection classes (e.g. animals, bicycle racks)
            names = [attribute_name[t] for t in ann["attribute_tokens"]]
            if len(names) > 1:
                raise TableError(
                    f"sample_annotation.json: annotation {ann['token']} has {len(names)} attributes"
                )
            velocity = rotation_to_reference @ box_velocity(
                by_token["sample_annotation"], sample_times, ann["token"], zero_span="nan"
            )
            width, length, height = ann["size"]
            columns["boxes"].append([*centre, width, length, height, yaw, velocity[0], velocity[1]])
            columns["labels"].append(CLASS_NAMES.index(label))
            columns["num_lidar_pts"].append(ann["num_lidar_pts"])
            columns["num_radar_pts"].append(ann["num_radar_pts"])
            columns["attributes"].append(ATTRIBUTES.index(names[0]) if names else -1)
            columns["ego_distance"].append(float(np.hypot(centre[0], centre[1])))
            box_total += 1
        columns["box_offsets"].append(box_total)
        columns["rack_offsets"].append(rack_total)
    columns["sweep_prefixes"] = list(prefixes)
    return SampleIndex(
        tokens=np.asarray(columns["tokens"], dtype="U32"),
        timestamps=np.asarray(columns["timestamps"], dtype=np.int64),
        scene_names=np.asarray(columns["scene_names"], dtype="U16"),
        reference_to_global=np.asarray(columns["reference_to_global"], dtype=np.float64).reshape(-1, 4, 4),
        sweep_offsets=np.asarray(columns["sweep_offsets"], dtype=np.int64),
        sweep_prefixes=np.asarray([p.encode() for p in columns["sweep_prefixes"]], dtype=bytes),
        sweep_prefix=np.asarray(columns["sweep_prefix"], dtype=np.int32),
        sweep_suffix=np.asarray([s.encode() for s in columns["sweep_suffix"]], dtype=bytes),
        sweep_channel=np.asarray(columns["sweep_channel"], dtype=np.int8),
        sweep_to_reference=np.asarray(columns["sweep_to_reference"], dtype=np.float64).reshape(-1, 3, 4),
        sweep_time_lag=np.asarray(columns["sweep_time_lag"], dtype=np.float32),
        box_offsets=np.asarray(columns["box_offsets"], dtype=np.int64),
        boxes=np.asarray(columns["boxes"], dtype=np.float32).reshape(-1, 9),
        labels=np.asarray(columns["labels"], dtype=np.int64),
        num_lidar_pts=np.asarray(columns["num_lidar_pts"], dtype=np.int32),
        num_radar_pts=np.asarray(columns["num_radar_pts"], dtype=np.int32),
        attributes=np.asarray(columns["attributes"], dtype=np.int8),
        ego_distance=np.asarray(columns["ego_distance"], dtype=np.float32),
        rack_offsets=np.asarray(columns["rack_offsets"], dtype=np.int64),
        racks=np.asarray(columns["racks"], dtype=np.float32).reshape(-1, 7),
    )


def _fingerprint(table_root: Path) -> dict[str, list[int]]:
    out = {}
    for name in _TABLES:
        stat = (table_root / f"{name}.json").stat()
        out[name] = [stat.st_size, stat.st_mtime_ns]
    return out


def cache_path(
    cache_dir: Path, version: str, split: str, nsweeps: int, root: str | Path | None = None
) -> Path:
    """Cache file of one (version, split, settings); the settings hash changes the name.

    Args:
        root: the dataset root, for a shared ``cache_dir`` (:func:`shared_cache_root`): its resolved path
            joins the settings hash; None for a root's own cache folder.
    """
    settings: dict = {"format": INDEX_FORMAT, "nsweeps": nsweeps, "channels": RADAR_CHANNELS}
    if root is not None:
        settings["root"] = str(Path(root).resolve())
    digest = hashlib.sha1(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:10]
    return cache_dir / f"index-{version}-{split}-{digest}.npz"


def load_or_build_index(
    root: str | Path, version: str, split: str, nsweeps: int = 7, cache_dir: str | Path | None = None
) -> SampleIndex:
    """The index of ``split``, read from the cache when it is fresh, else built and cached (atomically)."""
    root = Path(root)
    table_root = root / version
    if not table_root.is_dir():
        raise TableError(
            f"nuScenes version folder not found: {table_root} (check data.root and data.version)"
        )
    shared_root = shared_cache_root(root, cache_dir)
    cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir(root)
    path = cache_path(cache_dir, version, split, nsweeps, shared_root)
    try:
        fingerprint = _fingerprint(table_root)
    except FileNotFoundError as error:
        raise TableError(f"nuScenes table not found: {error.filename}") from None
    return cached_index(
        path,
        json.dumps(fingerprint),
        SampleIndex,
        lambda: build_index(root, version, split, nsweeps),
        f"sample index of {version}/{split}",
    )
