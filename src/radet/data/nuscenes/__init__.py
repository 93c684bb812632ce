"""nuScenes (``data=nuscenes``; the embedded set in its format: ``data=synthetic``, the default).

One concept a module: :mod:`~radet.data.nuscenes.index` (the tables -> the cached sample index),
:mod:`~radet.data.ars408` (the ARS 408 PCD layout), :mod:`~radet.data.nuscenes.radar` (state filters,
sweep aggregation with ego-motion compensation), :mod:`~radet.data.nuscenes.dataset` and
:mod:`~radet.data.nuscenes.datamodule`, :mod:`~radet.data.nuscenes.evaluation` (the devkit's detection
metrics) with :mod:`~radet.data.nuscenes.ground_truth` and :mod:`~radet.data.nuscenes.submission`
(``results_nusc.json``), :mod:`~radet.data.nuscenes.frames` (samples as frames for predict),
:mod:`~radet.data.nuscenes.generator` (the embedded set) and :mod:`~radet.data.nuscenes.report` (Tables I
and II of the paper).
"""

from __future__ import annotations

from nuscenes.eval.detection.constants import DETECTION_NAMES

from radet.data.contract import DatasetInfo

DATASET = DatasetInfo(
    name="nuscenes",
    title="nuScenes",
    class_names=tuple(DETECTION_NAMES),
    label_order="the nuScenes devkit's DETECTION_NAMES",
    data_configs=("nuscenes", "synthetic"),
    generator="radet.data.nuscenes.generator:generate",
    optimized_metric="val/car_AP_4.0",
    summary_metrics=("car_AP_4.0", "car_mAP", "mAP", "NDS"),
    pcd_sweep="radet.data.nuscenes.frames:pcd_sweep",
    recording_fields="radet.data.nuscenes.recording:FIELDS",
    frames="radet.data.nuscenes.frames:NuScenesFrames",
    benchmarks={"data": "radet.data.nuscenes.loading_bench:main"},
    headline="radet.data.nuscenes.report:headline_lines",
    report_tables=("radet.data.nuscenes.report:TABLE_1", "radet.data.nuscenes.report:TABLE_2"),
)
