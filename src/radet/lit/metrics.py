"""The official nuScenes detection metrics as a torchmetrics ``Metric``.

:class:`NuScenesDetectionMetric` collects model-frame detections per sample, and at ``compute`` runs the
devkit's own ``accumulate`` / ``calc_ap`` / ``calc_tp`` and ``DetectionMetrics`` aggregation on
``DetectionBox`` objects, after the official filters (``add_center_dist`` + ``filter_eval_boxes``,
re-implemented on arrays with the same semantics). Its numbers equal ``DetectionEval`` run on the
``results_nusc.json`` that :mod:`radet.lit.export` writes for the same predictions, over the samples the
metric has seen (``DetectionEval`` evaluates the whole split).

Names of the values ``compute`` returns (float64 scalars; the caller adds a prefix such as ``val/``),
``<c>`` being each class of the config (all 10 nuScenes detection classes):

- ``<c>_AP_0.5``, ``<c>_AP_1.0``, ``<c>_AP_2.0``, ``<c>_AP_4.0``: AP at each centre-distance threshold (m);
- ``<c>_mAP``: mean of those four (the devkit's ``mean_dist_aps``);
- ``<c>_ATE`` (m), ``<c>_ASE`` (1 - IoU), ``<c>_AOE`` (rad), ``<c>_AOE_deg`` (degrees), ``<c>_AVE`` (m/s),
  ``<c>_AAE`` (1 - accuracy): TP errors at the 2 m threshold; NaN where the devkit defines none
  (traffic_cone: AOE, AVE, AAE; barrier: AVE, AAE); 1.0 when the class reaches no recall above 10 %;
- ``mAP``, ``NDS``; ``mATE``, ``mASE``, ``mAOE``, ``mAOE_deg``, ``mAVE``, ``mAAE``: nan-mean of the
  class TP errors (the devkit's ``tp_errors``).

Ground truth. The devkit reads it from the tables in the global frame (float64). The sample index stores
it in the reference frame as float32, which, moved back to the global frame, is off by up to ~3e-6 m in
translation and ~3e-6 m/s in velocity (measured on the synthetic set; float32 spacing at 60 m is 4e-6 m),
and the index's velocity drops the vertical component in the reference frame (exact only for poses
without roll/pitch) — enough to move ATE / AVE in the 6th decimal. Hence :class:`GroundTruth` has two
sources: :meth:`GroundTruth.from_index` (the default; AP exact except for matches within ~3e-6 m of a
threshold, TP errors to ~1e-5) and :meth:`GroundTruth.from_tables` (float64 from the tables, the devkit's
arithmetic: equal to ``DetectionEval`` to rounding).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from nuscenes.eval.common.config import config_factory
from nuscenes.eval.common.data_classes import EvalBoxes
from nuscenes.eval.detection.algo import accumulate, calc_ap, calc_tp
from nuscenes.eval.detection.constants import DETECTION_NAMES, TP_METRICS
from nuscenes.eval.detection.data_classes import DetectionBox, DetectionConfig, DetectionMetrics
from nuscenes.eval.detection.utils import category_to_detection_name
from nuscenes.utils.data_classes import Box
from nuscenes.utils.geometry_utils import points_in_box
from pyquaternion import Quaternion
from torch import Tensor
from torchmetrics import Metric

from radet.data.index import ATTRIBUTES, CLASS_NAMES, SampleIndex, TableError, load_table
from radet.lit.export import boxes_to_global, prediction_records

__all__ = ["TP_ERROR_NAMES", "GroundTruth", "NuScenesDetectionMetric", "devkit_box_velocity", "keep_mask"]

#: Devkit TP metric -> the short name used in the returned keys.
TP_ERROR_NAMES: dict[str, str] = {
    "trans_err": "ATE",
    "scale_err": "ASE",
    "orient_err": "AOE",
    "vel_err": "AVE",
    "attr_err": "AAE",
}
_RACK_CATEGORY = "static_object.bicycle_rack"
_RACK_FILTERED = ("bicycle", "motorcycle")
# Classes whose TP errors the official evaluation leaves undefined (DetectionEval.evaluate).
_UNDEFINED_TP = {"traffic_cone": ("attr_err", "vel_err", "orient_err"), "barrier": ("attr_err", "vel_err")}
_BOX_COLUMNS = 9
_PACKED = _BOX_COLUMNS + 2  # box, score, label


def devkit_box_velocity(
    annotations: dict[str, dict], sample_times: dict[str, int], token: str, max_time_diff: float = 1.5
) -> np.ndarray:
    """Global velocity [3] (m/s) of an annotation, with the arithmetic of the devkit's ``box_velocity``.

    Central difference over the neighbouring annotations of the track (one-sided at its ends), NaN for a
    single-annotation track or when the time span exceeds ``max_time_diff`` (twice that for a central
    difference). The time span is ``1e-6 * t_last - 1e-6 * t_first`` (seconds from microseconds, as the
    devkit computes it: this differs from ``1e-6 * (t_last - t_first)`` by ~1e-7 s at nuScenes timestamps).
    """
    current = annotations[token]
    has_prev, has_next = current["prev"] != "", current["next"] != ""
    if not has_prev and not has_next:
        return np.full(3, np.nan)
    first = annotations[current["prev"]] if has_prev else current
    last = annotations[current["next"]] if has_next else current
    time_diff = 1e-6 * sample_times[last["sample_token"]] - 1e-6 * sample_times[first["sample_token"]]
    if time_diff > (2 * max_time_diff if has_prev and has_next else max_time_diff):
        return np.full(3, np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):  # the devkit divides a zero span too
        return (np.asarray(last["translation"]) - np.asarray(first["translation"])) / time_diff


@dataclass(frozen=True)
class GroundTruth:
    """Ground-truth boxes and bicycle racks of S samples in the global frame, float64.

    Attributes:
        tokens: [S] sample tokens. box_offsets, rack_offsets: [S + 1] int64 per-sample slices.
        translation: [B, 3] m. size: [B, 3] (w, l, h) m. rotation: [B, 4] quaternions (w, x, y, z).
        velocity: [B, 2] m/s (NaN where the devkit has none). num_pts: [B] lidar + radar points.
        names: [B] detection names. attributes: [B] attribute names ('' for none).
        rack_translation: [R, 3], rack_size: [R, 3], rack_rotation: [R, 4]: bicycle racks, same frame.
    Boxes of a sample are in table order (the devkit's ``sample['anns']`` order).
    """

    tokens: np.ndarray
    box_offsets: np.ndarray
    translation: np.ndarray
    size: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray
    num_pts: np.ndarray
    names: np.ndarray
    attributes: np.ndarray
    rack_offsets: np.ndarray
    rack_translation: np.ndarray
    rack_size: np.ndarray
    rack_rotation: np.ndarray

    def __repr__(self) -> str:  # the arrays are long
        return (
            f"GroundTruth({len(self.tokens)} samples, {len(self.translation)} boxes, "
            f"{len(self.rack_translation)} racks)"
        )

    @classmethod
    def from_index(cls, index: SampleIndex) -> GroundTruth:
        """The index's reference-frame ground truth moved to the global frame (float32-limited, see above).

        Translation ``R c + t``, rotation ``q_pose * q_z(yaw)``, velocity xy of ``R (vx, vy, 0)`` with the
        reference pose ``(R, t)`` of each sample; racks likewise.
        """
        poses = index.reference_to_global
        moved = [boxes_to_global(index.boxes[index.box_slice(i)], pose) for i, pose in enumerate(poses)]
        racks = [boxes_to_global(index.racks[index.rack_slice(i)], pose) for i, pose in enumerate(poses)]
        attribute_table = np.asarray([*ATTRIBUTES, ""], dtype=object)  # -1 -> ''
        return cls(
            tokens=np.asarray(index.tokens),
            box_offsets=np.asarray(index.box_offsets, dtype=np.int64),
            translation=np.concatenate([np.zeros((0, 3)), *(m[0] for m in moved)]),
            size=index.boxes[:, 3:6].astype(np.float64),
            rotation=np.concatenate([np.zeros((0, 4)), *(m[1] for m in moved)]),
            velocity=np.concatenate([np.zeros((0, 2)), *(m[2] for m in moved)]),
            num_pts=index.num_lidar_pts.astype(np.int64) + index.num_radar_pts.astype(np.int64),
            names=np.asarray(CLASS_NAMES, dtype=object)[index.labels],
            attributes=attribute_table[index.attributes.astype(np.int64)],
            rack_offsets=np.asarray(index.rack_offsets, dtype=np.int64),
            rack_translation=np.concatenate([np.zeros((0, 3)), *(r[0] for r in racks)]),
            rack_size=index.racks[:, 3:6].astype(np.float64),
            rack_rotation=np.concatenate([np.zeros((0, 4)), *(r[1] for r in racks)]),
        )

    @classmethod
    def from_tables(cls, root: str | Path, version: str, tokens: Sequence[str]) -> GroundTruth:
        """The ground truth of samples ``tokens`` read from ``root/version`` as the devkit's ``load_gt`` does.

        Values are the tables' own float64 numbers (translation, size, rotation), the velocity is
        :func:`devkit_box_velocity`, ``num_pts = num_lidar_pts + num_radar_pts``; annotations of other
        categories than the 10 detection classes are skipped, bicycle racks kept apart.

        Raises:
            TableError: a table is missing or invalid, a token is not a sample, an annotation has more
                than one attribute.
        """
        table_root = Path(root) / version
        tables = {
            name: load_table(table_root, name)
            for name in ("sample", "sample_annotation", "instance", "category", "attribute")
        }
        sample_times = {row["token"]: row["timestamp"] for row in tables["sample"]}
        missing = [t for t in tokens if t not in sample_times]
        if missing:
            raise TableError(f"{table_root}/sample.json has no sample {missing[0]} ({len(missing)} missing)")
        category = {row["token"]: row["name"] for row in tables["category"]}
        category_of_instance = {row["token"]: category[row["category_token"]] for row in tables["instance"]}
        attribute_name = {row["token"]: row["name"] for row in tables["attribute"]}
        annotations = {row["token"]: row for row in tables["sample_annotation"]}
        by_sample: dict[str, list[dict]] = {}
        for row in tables["sample_annotation"]:  # table order = the devkit's sample['anns'] order
            by_sample.setdefault(row["sample_token"], []).append(row)
        columns: dict[str, list] = {
            k: [] for k in ("t", "s", "r", "v", "n", "name", "attr", "rt", "rs", "rr")
        }
        box_offsets, rack_offsets = [0], [0]
        for token in tokens:
            for row in by_sample.get(token, []):
                category_name = category_of_instance[row["instance_token"]]
                if category_name == _RACK_CATEGORY:
                    columns["rt"].append(row["translation"])
                    columns["rs"].append(row["size"])
                    columns["rr"].append(row["rotation"])
                name = category_to_detection_name(category_name)
                if name is None:
                    continue
                if len(row["attribute_tokens"]) > 1:
                    raise TableError(
                        f"{table_root}/sample_annotation.json: annotation {row['token']} has "
                        f"{len(row['attribute_tokens'])} attributes (the evaluation allows one)"
                    )
                columns["t"].append(row["translation"])
                columns["s"].append(row["size"])
                columns["r"].append(row["rotation"])
                columns["v"].append(devkit_box_velocity(annotations, sample_times, row["token"])[:2])
                columns["n"].append(row["num_lidar_pts"] + row["num_radar_pts"])
                columns["name"].append(name)
                columns["attr"].append(
                    attribute_name[row["attribute_tokens"][0]] if row["attribute_tokens"] else ""
                )
            box_offsets.append(len(columns["t"]))
            rack_offsets.append(len(columns["rt"]))

        def rows(key: str, width: int) -> np.ndarray:
            return np.asarray(columns[key], dtype=np.float64).reshape(-1, width)

        return cls(
            tokens=np.asarray(list(tokens)),
            box_offsets=np.asarray(box_offsets, dtype=np.int64),
            translation=rows("t", 3),
            size=rows("s", 3),
            rotation=rows("r", 4),
            velocity=rows("v", 2),
            num_pts=np.asarray(columns["n"], dtype=np.int64),
            names=np.asarray(columns["name"], dtype=object),
            attributes=np.asarray(columns["attr"], dtype=object),
            rack_offsets=np.asarray(rack_offsets, dtype=np.int64),
            rack_translation=rows("rt", 3),
            rack_size=rows("rs", 3),
            rack_rotation=rows("rr", 4),
        )


def keep_mask(
    translation: np.ndarray,
    names: Sequence[str],
    ego_xy: np.ndarray,
    class_range: dict[str, float],
    racks: list[Box],
) -> np.ndarray:
    """Boxes the official filter keeps: ``add_center_dist`` + ``filter_eval_boxes`` without its points rule.

    Distance: ``ego_dist < class_range[name]``, ego_dist the xy distance of the global translation to the
    ego (``add_center_dist``). Bicycle racks: bicycles and motorcycles whose centre lies in any rack box
    (the devkit's ``points_in_box``, called per centre as the devkit does) are removed. The points rule
    (GT with ``num_pts == 0`` removed) is the caller's, as predictions have no points.

    Args:
        translation: [K, 3] global box centres (m). names: [K] detection names.
        ego_xy: [2] global xy of the ego pose of the sample's LIDAR_TOP keyframe (m).
        class_range: detection name -> maximum ego distance (m), the config's ``class_range``.
        racks: the sample's bicycle racks as devkit ``Box`` objects in the global frame.

    Returns:
        [K] bool, True for the boxes the evaluation keeps (order preserved).
    """
    if len(translation) == 0:
        return np.zeros(0, dtype=bool)
    offset = translation[:, :2] - ego_xy
    ego_dist = np.sqrt(np.sum(offset**2, axis=1))
    keep = ego_dist < np.asarray([class_range[n] for n in names], dtype=np.float64)
    if racks:
        for k in np.flatnonzero(keep):
            if names[k] in _RACK_FILTERED:
                centre = translation[k][:, None]
                if any(np.sum(points_in_box(rack, centre)) > 0 for rack in racks):
                    keep[k] = False
    return keep


class NuScenesDetectionMetric(Metric):
    """nuScenes detection metrics (mAP, NDS, TP errors per class) of model-frame detections.

    Args:
        index: the sample index of the evaluated split; ``update``'s ``indices`` point into it, its
            reference poses move predictions to the global frame.
        config_name: the devkit's detection config (``config_factory``), e.g. ``detection_cvpr_2019``.
        class_names: label -> detection name of the model's classes (the devkit's names).
        ground_truth: the ground-truth source; default :meth:`GroundTruth.from_index` (float32-limited),
            :meth:`GroundTruth.from_tables` for values equal to ``DetectionEval``'s. Must cover the index.
        kwargs: passed to ``torchmetrics.Metric`` (``compute_on_cpu``, ``process_group`` ...).

    States are lists concatenated across processes (``dist_reduce_fx="cat"``), flat 1-D so that every
    rank gathers tensors of the same rank: ``seen`` holds (sample index, box count) per sample and
    update, ``detections`` the packed boxes (9), score and label of each box in the same order. A sample
    seen more than once (``DistributedSampler`` pads by repeating samples) counts once, with the boxes of
    its first occurrence. Samples are evaluated in index order (ties of equal scores are then broken as
    ``DetectionEval`` breaks them on a submission written in index order).

    Use ``update`` per batch and ``compute`` per epoch; ``forward`` (``metric(...)``) would run the whole
    evaluation on every batch.
    """

    is_differentiable = False
    higher_is_better = None  # mixed: AP / NDS up, TP errors down
    full_state_update = False

    seen: list[Tensor]
    detections: list[Tensor]

    def __init__(
        self,
        index: SampleIndex,
        config_name: str = "detection_cvpr_2019",
        class_names: Sequence[str] = CLASS_NAMES,
        ground_truth: GroundTruth | None = None,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        unknown = [n for n in class_names if n not in DETECTION_NAMES]
        if unknown:
            raise ValueError(
                f"class_names {unknown} are not nuScenes detection names {list(DETECTION_NAMES)}"
            )
        self.index = index
        self.config: DetectionConfig = config_factory(config_name)
        self.class_names = tuple(class_names)
        self.ground_truth = GroundTruth.from_index(index) if ground_truth is None else ground_truth
        # Row of each index sample in the ground truth.
        rows = {str(t): k for k, t in enumerate(self.ground_truth.tokens)}
        missing = [str(t) for t in index.tokens if str(t) not in rows]
        if missing:
            raise ValueError(
                f"ground_truth lacks {len(missing)} of the index's {len(index)} samples, e.g. {missing[0]}"
            )
        self._gt_row = np.asarray([rows[str(t)] for t in index.tokens], dtype=np.int64)
        self.add_state("seen", default=[], dist_reduce_fx="cat")
        self.add_state("detections", default=[], dist_reduce_fx="cat")

    def update(
        self, indices: Tensor, boxes: Sequence[Tensor], scores: Sequence[Tensor], labels: Sequence[Tensor]
    ) -> None:
        """Add the detections of a batch.

        Args:
            indices: [B] sample indices into ``index``.
            boxes: B tensors [K_b, 9] (x, y, z, w, l, h, yaw, vx, vy), reference frame of each sample.
            scores: B tensors [K_b] confidences. labels: B tensors [K_b] class indices into ``class_names``.
        """
        indices = torch.as_tensor(indices).reshape(-1)
        if not (len(indices) == len(boxes) == len(scores) == len(labels)):
            raise ValueError(
                f"update: {len(indices)} indices but {len(boxes)} boxes, {len(scores)} scores, "
                f"{len(labels)} labels lists"
            )
        if len(indices) and (int(indices.min()) < 0 or int(indices.max()) >= len(self.index)):
            raise ValueError(
                f"update: sample indices must be in [0, {len(self.index)}), got {indices.tolist()}"
            )
        counts, packed = [], []
        for b, (box, score, label) in enumerate(zip(boxes, scores, labels, strict=True)):
            box = torch.as_tensor(box).detach().reshape(-1, _BOX_COLUMNS)  # [0] and [0, 9] alike
            score, label = (
                torch.as_tensor(score).detach().reshape(-1),
                torch.as_tensor(label).detach().reshape(-1),
            )
            if not (len(box) == len(score) == len(label)):
                raise ValueError(
                    f"update: sample {int(indices[b])} has {len(box)} boxes, {len(score)} scores, "
                    f"{len(label)} labels"
                )
            if len(label) and (int(label.min()) < 0 or int(label.max()) >= len(self.class_names)):
                raise ValueError(
                    f"update: labels must be in [0, {len(self.class_names)}), got {label.tolist()}"
                )
            counts.append(len(box))
            # float64 holds float32 boxes / scores and integer labels exactly.
            packed.append(torch.cat([box.double(), score.double()[:, None], label.double()[:, None]], dim=1))
        device = self.device
        pairs = torch.stack(
            [indices.to(torch.float64).cpu(), torch.tensor(counts, dtype=torch.float64)], dim=1
        )
        self.seen.append(pairs.reshape(-1).to(device))
        if packed:
            self.detections.append(torch.cat(packed).reshape(-1).to(device))

    def _gathered(self) -> tuple[np.ndarray, np.ndarray]:
        def flat(state: list[Tensor] | Tensor) -> np.ndarray:
            if isinstance(state, list):
                state = torch.cat(state) if state else torch.zeros(0)
            return state.detach().cpu().double().numpy().reshape(-1)

        seen = flat(self.seen).reshape(-1, 2).astype(np.int64)
        detections = flat(self.detections).reshape(-1, _PACKED)
        if seen[:, 1].sum() != len(detections):
            raise RuntimeError(
                f"metric states disagree: {seen[:, 1].sum()} boxes announced, {len(detections)} gathered"
            )
        return seen, detections

    def samples(self) -> dict[int, np.ndarray]:
        """De-duplicated detections per seen sample index (index order): [K, 11] (box 9, score, label)."""
        seen, detections = self._gathered()
        ends = np.cumsum(seen[:, 1])
        out: dict[int, np.ndarray] = {}
        for (sample, count), end in zip(seen, ends, strict=True):
            if sample not in out:  # first occurrence wins; repeats are DistributedSampler padding
                out[int(sample)] = detections[end - count : end]
        return dict(sorted(out.items()))

    def eval_boxes(self) -> tuple[EvalBoxes, EvalBoxes]:
        """Filtered ground truth and predictions of the seen samples as the devkit's ``EvalBoxes``."""
        cfg, gt = self.config, self.ground_truth
        gt_boxes, pred_boxes = EvalBoxes(), EvalBoxes()
        for i, dets in self.samples().items():
            token = str(self.index.tokens[i])
            pose = self.index.reference_to_global[i]
            ego = pose[:3, 3]
            row = self._gt_row[i]
            racks = [
                Box(gt.rack_translation[r], gt.rack_size[r], Quaternion(gt.rack_rotation[r]))
                for r in range(gt.rack_offsets[row], gt.rack_offsets[row + 1])
            ]
            if len(dets) > cfg.max_boxes_per_sample:
                raise ValueError(
                    f"sample {token} (index {i}) has {len(dets)} detections; the evaluation allows at most "
                    f"{cfg.max_boxes_per_sample}"
                )
            # Through the submission records, so the metric sees the numbers DetectionEval reads back.
            records = prediction_records(
                token, dets[:, :9], dets[:, 9], dets[:, 10].astype(np.int64), pose, self.class_names
            )
            translation = np.asarray([r["translation"] for r in records], dtype=np.float64).reshape(-1, 3)
            names = [r["detection_name"] for r in records]
            keep = keep_mask(translation, names, ego[:2], cfg.class_range, racks)
            pred_boxes.add_boxes(
                token,
                [
                    _with_ego(DetectionBox.deserialize(r), ego)
                    for r, k in zip(records, keep, strict=True)
                    if k
                ],
            )
            rows = range(gt.box_offsets[row], gt.box_offsets[row + 1])
            names = [gt.names[r] for r in rows]
            keep = keep_mask(gt.translation[rows.start : rows.stop], names, ego[:2], cfg.class_range, racks)
            keep &= gt.num_pts[rows.start : rows.stop] != 0
            gt_boxes.add_boxes(
                token,
                [
                    DetectionBox(
                        sample_token=token,
                        translation=tuple(gt.translation[r].tolist()),
                        size=tuple(gt.size[r].tolist()),
                        rotation=tuple(gt.rotation[r].tolist()),
                        velocity=tuple(gt.velocity[r].tolist()),
                        ego_translation=tuple((gt.translation[r] - ego).tolist()),
                        num_pts=int(gt.num_pts[r]),
                        detection_name=str(gt.names[r]),
                        detection_score=-1.0,
                        attribute_name=str(gt.attributes[r]),
                    )
                    for r, k in zip(rows, keep, strict=True)
                    if k
                ],
            )
        return gt_boxes, pred_boxes

    def detection_metrics(self) -> DetectionMetrics:
        """The devkit's ``DetectionMetrics`` of the seen samples (what ``DetectionEval.evaluate`` returns)."""
        cfg = self.config
        gt_boxes, pred_boxes = self.eval_boxes()
        if len(gt_boxes.sample_tokens) == 0:
            raise RuntimeError("NuScenesDetectionMetric.compute: no samples were seen (update never called)")
        metrics = DetectionMetrics(cfg)
        for class_name in cfg.class_names:
            data = {
                th: accumulate(gt_boxes, pred_boxes, class_name, cfg.dist_fcn_callable, th)
                for th in cfg.dist_ths
            }
            for th in cfg.dist_ths:
                metrics.add_label_ap(class_name, th, calc_ap(data[th], cfg.min_recall, cfg.min_precision))
            for metric_name in TP_METRICS:
                if metric_name in _UNDEFINED_TP.get(class_name, ()):
                    tp = np.nan
                else:
                    tp = calc_tp(data[cfg.dist_th_tp], cfg.min_recall, metric_name)
                metrics.add_label_tp(class_name, metric_name, tp)
        return metrics

    def compute(self) -> dict[str, Tensor]:
        """Flat dict of float64 scalar tensors; the names are listed in the module docstring."""
        metrics = self.detection_metrics()
        out: dict[str, float] = {}
        mean_dist_aps = metrics.mean_dist_aps
        for class_name in self.config.class_names:
            for th in self.config.dist_ths:
                out[f"{class_name}_AP_{float(th)}"] = metrics.get_label_ap(class_name, th)
            out[f"{class_name}_mAP"] = mean_dist_aps[class_name]
            for metric_name, short in TP_ERROR_NAMES.items():
                out[f"{class_name}_{short}"] = metrics.get_label_tp(class_name, metric_name)
            out[f"{class_name}_AOE_deg"] = math.degrees(out[f"{class_name}_AOE"])
        out["mAP"] = metrics.mean_ap
        out["NDS"] = metrics.nd_score
        for metric_name, error in metrics.tp_errors.items():
            out[f"m{TP_ERROR_NAMES[metric_name]}"] = error
        out["mAOE_deg"] = math.degrees(out["mAOE"])
        return {name: torch.tensor(float(value), dtype=torch.float64) for name, value in out.items()}


def _with_ego(box: DetectionBox, ego: np.ndarray) -> DetectionBox:
    """Set ``ego_translation`` as ``add_center_dist`` does (box translation minus ego translation)."""
    box.ego_translation = tuple((np.asarray(box.translation) - ego).tolist())
    return box
