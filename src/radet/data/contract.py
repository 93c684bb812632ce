"""What a dataset supplies to radet: the contract each dataset folder (``radet/data/<name>/``) implements.

A dataset is a plug-in, seen by the rest of radet only through two things:

1. Its :class:`DatasetInfo`, the package's ``DATASET`` (``radet/data/<name>/__init__.py``), listed once in
   :data:`radet.data.registry.DATASETS`: its name, its class list (the label order a model's head lists),
   the data configs that read it, its embedded generator, the metric to optimise and its report tables.
2. Its datamodule (``conf/data/<name>.yaml``'s ``_target_``), a
   :class:`~radet.data.datamodule.RadarDataModule` implementing the hooks below: where its files are,
   how to write its embedded set, how to index and open a split (points in the sample's reference frame
   with named columns, ground-truth boxes in that frame), and its official evaluation as a torchmetrics
   ``Metric`` with stable key names, which also writes the submission file its devkit reads.

The training loop, eval, predict, bench and report call these and never ask which dataset they hold.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable


@dataclass(frozen=True)
class DatasetInfo:
    """A dataset's declaration of itself (its package's ``DATASET``).

    Args:
        name: the registered name (``conf/data/<name>.yaml``).
        title: how messages and docs call it ("nuScenes").
        class_names: the label order: ``gt_labels`` index it, a model's head lists it.
        label_order: what to call ``class_names`` in an error ("the devkit's DETECTION_NAMES").
        data_configs: the ``data=`` choices that read it (the real copy and the embedded set).
        generator: ``"module:function"`` writing the embedded set: ``function(root, overwrite=..., **kwargs)``
            (``python -m radet.data.synthetic --dataset <name>``).
        generator_defaults: the embedded set's default generator kwargs (its data config's ``generate``).
        optimized_metric: the logged metric the sweepers and the best checkpoint optimise (``val/...``).
        summary_metrics: the logged metrics a run summary and ``radet.eval`` print first, in order.
        report_tables: ``"module:attribute"`` of each :class:`~radet.data.tables.TableSpec` it owns
            (``python -m radet.report --table <key>``).
        headline: ``"module:function"`` of its headline numbers: ``function(values, split) -> lines``
            (``values``: ``<split>/<name>`` metrics), printed by the run summaries.
        pcd_sweep: ``"module:function"`` reading one of its radar PCD sweeps as a frame's points:
            ``function(records, path, settings) -> [N, F] | None`` (None: not its PCD layout); "" for none.
        benchmarks: ``python -m radet.bench <name>`` benchmarks of its own (its reader against its devkit):
            name -> ``"module:main"``, ``main(argv) -> exit status``.
        recording_fields: ``"module:attribute"`` of its radar's field layout in a ROS 2 recording (a
            mapping radet record field -> message field, :mod:`radet.data.ros.fields`; ``fields=<name>``);
            "" for none.
        frames: ``"module:class"`` of its samples as frames, ``class(root, settings, split=, scenes=,
            samples=, **options)`` (``radet.predict`` on a dataset root); "" for none.
    """

    name: str
    title: str
    class_names: tuple[str, ...]
    label_order: str
    data_configs: tuple[str, ...]
    generator: str
    optimized_metric: str
    summary_metrics: tuple[str, ...] = ()
    generator_defaults: Mapping[str, Any] = field(default_factory=dict)
    report_tables: tuple[str, ...] = ()
    headline: str = ""
    pcd_sweep: str = ""
    recording_fields: str = ""
    frames: str = ""
    benchmarks: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class DevkitResult:
    """The dataset's devkit run on a submission (what ``radet.eval`` writes to ``metrics.json``).

    Args:
        config: what scored it (the devkit's config name or class), ``eval_config`` in metrics.json.
        values: the metrics by the names the in-training metric logs (without the ``<split>/`` prefix).
        files: other paths worth recording (``label_dir``, ``prediction_dir``), by key.
    """

    config: str
    values: Mapping[str, float]
    files: Mapping[str, str] = field(default_factory=dict)


@runtime_checkable
class DatasetEvaluation(Protocol):
    """A dataset's official evaluation of one split (a torchmetrics ``Metric``).

    ``update(indices [B], boxes: B x [K, 9], scores: B x [K], labels: B x [K])`` takes a batch's dataset
    indices and per sample the model-frame boxes (x, y, z, w, l, h, yaw, vx, vy; m, rad, m/s), confidences
    and labels into the model's classes; ``compute()`` returns the metrics by stable names (logged as
    ``<split>/<name>``); ``samples()`` the de-duplicated detections by sample index ([K, 11]: box 9, score,
    label); ``write_submission(folder)`` writes what the dataset's devkit reads for the detections seen (every
    sample of the split, those not seen without detections) and returns its path; ``devkit_metrics(path,
    folder, render_curves)`` runs the devkit on it, writing the devkit's own outputs into ``folder``, and
    returns the same names (a :class:`DevkitResult`), so that ``radet.eval`` reports the devkit's numbers;
    ``reset()`` (torchmetrics') empties it, to score other detections of the same split (``radet.eval``'s
    velocity references).
    """

    def update(
        self, indices: Any, boxes: Sequence[Any], scores: Sequence[Any], labels: Sequence[Any]
    ) -> None: ...

    def compute(self) -> dict[str, Any]: ...

    def samples(self) -> dict[int, Any]: ...

    def write_submission(self, folder: Path) -> Path: ...

    def devkit_metrics(self, submission: Path, folder: Path, render_curves: bool = True) -> DevkitResult: ...

    def reset(self) -> None: ...


#: ``function(root, overwrite=..., **kwargs) -> Path``: a dataset's embedded generator.
Generator = Callable[..., Path]
