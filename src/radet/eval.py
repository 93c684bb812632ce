"""``python -m radet.eval ckpt_path=... [experiment=...] [model=...] [data=...] [split=val|test]``.

Evaluates a trained checkpoint with the official nuScenes devkit (Hydra main, ``conf/eval.yaml``, which
composes ``conf/train.yaml``: pass the same ``model=`` / ``experiment=`` / model overrides as in training).

1. The model is rebuilt from the config the checkpoint stores (the training run's, resolved), with the
   command line's ``model.*`` overrides on top (each one logged with the value it replaces); a
   ``model=...`` group choice on the command line builds that config instead, as does a checkpoint that
   stores none. The checkpoint's weights are loaded into it: a checkpoint of another variant, or of the
   same variant configured differently (other channels, ...), fails with one line that names the
   ``model=`` to pass, or the differing ``model.*`` keys.
2. One Lightning pass over the whole split (``trainer.validate`` for ``split=val``, ``trainer.test`` for
   ``split=test``): Lightning places the model and the batches on the configured device, precision and
   strategy (``trainer=gpu|ddp`` work), and the module's own metric
   (:class:`~radet.lit.metrics.NuScenesDetectionMetric`) evaluates the pass as in training. At the end of
   the epoch, a callback takes that metric's float64 values and the detections it collected (gathered
   over ranks), before the module resets it, so the exported file holds exactly the predictions the
   in-training metric saw.
3. ``results_nusc.json`` (every sample of the split; :func:`~radet.lit.export.write_submission`), then the
   devkit's ``DetectionEval(..., config_factory('detection_cvpr_2019'), eval_set=<official split>)``
   ``.main(plot_examples=0, render_curves=True)`` writes ``metrics_summary.json``,
   ``metrics_details.json`` and ``plots/`` (PR / TP curves as PDFs, Agg backend; about 25 figures that take
   10-20 s on a CPU core: ``render_curves=false`` skips them) into the run folder
   (``logs/eval/runs/<date>_<time>``); the devkit's own printout goes to ``devkit_summary.txt``.
4. ``metrics.json``: the devkit's numbers under ``<split>/<name>`` with the names of training
   (``val/car_AP_4.0``, ``val/car_AOE_deg``, ``val/mAP``, ``val/NDS``, ...), the module metric's values of
   the same pass (``module_metric``) and their largest difference, sample counts, model, checkpoint.
   A short summary (car AP@0.5/1/2/4, car mAP, car ATE / ASE / AOE (deg) / AVE, mAP, NDS) is printed.

User errors (missing or unreadable checkpoint, checkpoint of another model, missing ``ckpt_path``, a
split other than val / test, a partial pass) end the run with one line on stderr; ``RADET_TRACEBACK=1``
shows the traceback.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import hydra
import lightning as L
import matplotlib
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf, open_dict

from radet.errors import ConfigError
from radet.lit.detector import CheckpointMismatchError, RadarDetector
from radet.lit.export import prediction_records, write_submission
from radet.lit.metrics import TP_ERROR_NAMES
from radet.paths import config_dir
from radet.train import _instantiate_all, _user_error, write_metrics

log = logging.getLogger(__name__)

__all__ = ["EVAL_CONFIG", "evaluate", "load_weights", "main", "run", "summary_to_metrics"]

#: The devkit's detection config (the official one of the nuScenes detection benchmark).
EVAL_CONFIG = "detection_cvpr_2019"
SPLITS = ("val", "test")


class _MetricSnapshot(L.Callback):
    """Takes the module metric's values and detections at the end of the evaluation epoch.

    Lightning calls the callbacks' ``on_*_epoch_end`` before the module's, which computes, logs and
    resets the metric; ``compute`` caches its result, so the module logs the same (float64) values.
    """

    def __init__(self, split: str) -> None:
        self.split = split
        self.values: dict[str, float] | None = None
        self.samples: dict[int, np.ndarray] | None = None

    def _take(self, pl_module: L.LightningModule) -> None:
        metric = pl_module.metrics[self.split]
        if metric.update_count == 0:
            raise RuntimeError(f"the {self.split} metric saw no batch (was the epoch empty?)")
        self.values = {name: float(value) for name, value in metric.compute().items()}
        with metric.sync_context():  # the detections of every rank (a no-op in one process)
            self.samples = metric.samples()

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self.split == "val":
            self._take(pl_module)

    def on_test_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self.split == "test":
            self._take(pl_module)


def _flatten(tree: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(tree, Mapping):
        out: dict[str, Any] = {}
        for key, value in tree.items():
            out.update(_flatten(value, f"{prefix}{key}."))
        return out
    return {prefix[:-1]: tree}


def _config_differences(stored: Mapping, current: Mapping, limit: int = 3) -> str:
    """``model.k=v (here w)`` for the first ``limit`` differing leaves of two model configs."""
    a, b = _flatten(stored), _flatten(current)
    keys = [k for k in sorted(set(a) | set(b)) if a.get(k, "<absent>") != b.get(k, "<absent>")]
    shown = [f"model.{k}={a.get(k, '<absent>')} (here {b.get(k, '<absent>')})" for k in keys[:limit]]
    more = f" and {len(keys) - limit} more" if len(keys) > limit else ""
    return ", ".join(shown) + more


def read_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """A Lightning checkpoint as a dict (on the CPU); FileNotFoundError / ConfigError in one line."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as error:  # noqa: BLE001 - any unreadable file is the same user error
        first = str(error).strip().splitlines()[0] if str(error).strip() else ""
        raise ConfigError(f"cannot read checkpoint {path}: {type(error).__name__}: {first}") from error
    if not isinstance(checkpoint, dict) or "state_dict" not in checkpoint:
        raise ConfigError(f"{path} is not a Lightning checkpoint (no state_dict)")
    return checkpoint


def checkpoint_model_config(
    checkpoint: Mapping[str, Any], overrides: Sequence[str] = ()
) -> tuple[DictConfig | None, list[str]]:
    """The model config a training checkpoint stores (``radet_model.config``), with the ``model.*``
    command-line overrides applied on top.

    Returns:
        (the config, or None when the checkpoint stores none; one line per override applied, saying
        what it changed).
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    stored = (checkpoint.get("radet_model") or {}).get("config")
    if not isinstance(stored, Mapping) or "_target_" not in stored:
        return None, []
    config = OmegaConf.create(dict(stored))
    applied = []
    for override in OverridesParser.create().parse_overrides(list(overrides)):
        key = override.key_or_group
        if not key.startswith("model."):
            continue
        inner = key[len("model.") :]
        before = OmegaConf.select(config, inner, default="<unset>")
        if override.is_delete():
            parent, _, leaf = inner.rpartition(".")
            node = OmegaConf.select(config, parent) if parent else config
            if isinstance(node, DictConfig) and leaf in node:
                del node[leaf]
            applied.append(f"{key} removed (the checkpoint's: {before})")
            continue
        value = override.value()
        OmegaConf.update(config, inner, value, merge=False, force_add=True)
        applied.append(f"{key}={value} (the checkpoint's: {before})")
    return config, applied


def _match_point_features(cfg: DictConfig, overrides: Sequence[str]) -> None:
    """The data must feed the point columns the checkpoint's renderer was trained on (e.g. with
    ``dt``): take them from the checkpoint unless the command line sets ``data.point_features``."""
    found = [n.point_features for n in _nodes_with(cfg.model, "point_features")]
    if not found or list(found[0]) == list(cfg.data.point_features):
        return
    wanted = [str(c) for c in found[0]]
    if any(o.lstrip("+").startswith("data.point_features=") for o in overrides):
        raise ConfigError(
            f"data.point_features={list(cfg.data.point_features)} on the command line, but the checkpoint's "
            f"model reads {wanted}: pass data.point_features=[{','.join(wanted)}] or drop the override"
        )
    with open_dict(cfg):
        cfg.data.point_features = wanted
    log.info("data.point_features=%s: the point columns the checkpoint's model was trained on", wanted)


def _nodes_with(node: Any, key: str) -> list[DictConfig]:
    found = []
    if isinstance(node, DictConfig):
        if key in node:
            found.append(node)
        for value in node.values():
            found += _nodes_with(value, key)
    return found


def cli_model_choice(overrides: Sequence[str]) -> bool:
    """Whether command-line overrides choose a model config group (``model=...``, ``model/renderer=...``)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    return any(
        o.key_or_group == "model" or o.key_or_group.startswith("model/")
        for o in OverridesParser.create().parse_overrides(list(overrides))
    )


def load_weights(
    module: RadarDetector, path: str | os.PathLike, checkpoint: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Load a training checkpoint's weights into ``module``; returns the checkpoint.

    ``checkpoint``: the file's content when the caller has read it already (:func:`read_checkpoint`).

    Raises (one-line messages):
        FileNotFoundError: no file at ``path``.
        ConfigError: the file is not a readable Lightning checkpoint.
        CheckpointMismatchError: the checkpoint holds another variant (the message says which ``model=``
            to pass), or tensors of other names / shapes (the message names the first one and the
            differing keys of the stored model config).
    """
    checkpoint = read_checkpoint(path) if checkpoint is None else checkpoint
    try:
        module.on_load_checkpoint(checkpoint)  # another variant: names the model= to pass
    except CheckpointMismatchError as error:
        raise CheckpointMismatchError(f"{path}: {error}") from error
    expected = module.state_dict()
    stored = checkpoint["state_dict"]
    missing = [k for k in expected if k not in stored]
    unexpected = [k for k in stored if k not in expected]
    reshaped = [k for k in expected if k in stored and tuple(stored[k].shape) != tuple(expected[k].shape)]
    if missing or unexpected or reshaped:
        if reshaped:
            k = reshaped[0]
            example = f"{k}: {list(stored[k].shape)} in the checkpoint, {list(expected[k].shape)} here"
        else:
            example = f"{'missing' if missing else 'unexpected'} {(missing or unexpected)[0]}"
        stored_config = checkpoint.get("radet_model", {}).get("config")
        differences = ""
        if isinstance(stored_config, Mapping) and isinstance(module.model_config, Mapping):
            differences = _config_differences(stored_config, module.model_config)
        hint = f"the checkpoint was trained with {differences}" if differences else "the model configs differ"
        raise CheckpointMismatchError(
            f"{path} does not fit model={module.net.name} as configured ({len(reshaped)} tensors of another "
            f"shape, {len(missing)} missing, {len(unexpected)} unexpected; e.g. {example}): {hint}; pass the "
            "model overrides / experiment= of the training run"
        )
    module.load_state_dict(stored, strict=True)
    return checkpoint


def summary_to_metrics(summary: Mapping[str, Any]) -> dict[str, float]:
    """The devkit's ``metrics_summary`` as the flat names of :class:`NuScenesDetectionMetric`.

    ``<c>_AP_<th>`` (th as float: 0.5, 1.0, 2.0, 4.0), ``<c>_mAP``, ``<c>_ATE|ASE|AOE|AVE|AAE``,
    ``<c>_AOE_deg``, ``mAP``, ``NDS``, ``mATE``, ..., ``mAOE_deg``; NaN where the devkit has none.
    """
    out: dict[str, float] = {}
    for name, aps in summary["label_aps"].items():
        for threshold, ap in aps.items():
            out[f"{name}_AP_{float(threshold)}"] = float(ap)
        out[f"{name}_mAP"] = float(summary["mean_dist_aps"][name])
        for metric_name, short in TP_ERROR_NAMES.items():
            out[f"{name}_{short}"] = float(summary["label_tp_errors"][name][metric_name])
        out[f"{name}_AOE_deg"] = math.degrees(out[f"{name}_AOE"])
    out["mAP"] = float(summary["mean_ap"])
    out["NDS"] = float(summary["nd_score"])
    for metric_name, short in TP_ERROR_NAMES.items():
        out[f"m{short}"] = float(summary["tp_errors"][metric_name])
    out["mAOE_deg"] = math.degrees(out["mAOE"])
    return out


def _max_difference(a: Mapping[str, float], b: Mapping[str, float]) -> float:
    """Largest |a - b| over the shared keys; NaN on both sides counts as equal, on one side as inf."""
    worst = 0.0
    for key in a.keys() & b.keys():
        x, y = a[key], b[key]
        if math.isnan(x) and math.isnan(y):
            continue
        worst = max(worst, abs(x - y) if not (math.isnan(x) or math.isnan(y)) else math.inf)
    return worst


def _summary_lines(content: Mapping[str, Any]) -> list[str]:
    split = content["split"]
    m = content[split]

    def get(name: str) -> float:
        return float(m.get(f"{split}/{name}", math.nan))

    aps = " / ".join(f"{get(f'car_AP_{t}'):.4f}" for t in ("0.5", "1.0", "2.0", "4.0"))
    return [
        f"{content['model']} on {content['eval_set']} ({content['samples']} samples)",
        f"checkpoint {content['checkpoint']}",
        f"car AP@0.5/1/2/4 m: {aps}   car mAP: {get('car_mAP'):.4f}",
        f"car ATE {get('car_ATE'):.3f} m   ASE {get('car_ASE'):.3f}   AOE {get('car_AOE_deg'):.2f} deg   "
        f"AVE {get('car_AVE'):.3f} m/s",
        f"all classes: mAP {get('mAP'):.4f}   NDS {get('NDS'):.4f}",
    ]


def evaluate(cfg: DictConfig, overrides: Sequence[str] | None = None) -> dict[str, Any]:
    """Evaluate ``cfg.ckpt_path`` on ``cfg.split``; returns the content written to ``metrics.json``.

    ``overrides``: the command line's Hydra overrides (``python -m radet.eval`` passes them). Given,
    and choosing no model group (``model=...``), the model is rebuilt from the config the checkpoint
    stores, with the command line's ``model.*`` overrides on top (each reported); None: ``cfg.model``
    as composed (library use).
    """
    if OmegaConf.is_missing(cfg, "ckpt_path") or not cfg.get("ckpt_path"):
        raise ConfigError("ckpt_path is not set: pass ckpt_path=/path/to/checkpoints/last.ckpt")
    split = cfg.get("split", "val")
    if split not in SPLITS:
        raise ConfigError(f"split={split} is not one of {list(SPLITS)}")
    if cfg.get("seed") is not None:
        L.seed_everything(cfg.seed, workers=True, verbose=False)  # keeps a CLI error on one line
    run_dir = Path(cfg.paths.output_dir)
    checkpoint_path = Path(cfg.ckpt_path).expanduser()

    checkpoint = read_checkpoint(checkpoint_path)  # once: for its model config and its weights
    if overrides is not None and not cli_model_choice(overrides):
        stored, applied = checkpoint_model_config(checkpoint, overrides)
        if stored is not None:
            with open_dict(cfg):
                cfg.model = stored
            log.info("model rebuilt from the config stored in %s", checkpoint_path)
            for line in applied:
                log.info("command line overrides the checkpoint's model config: %s", line)
            _match_point_features(cfg, overrides)
    datamodule = hydra.utils.instantiate(cfg.data)
    module: RadarDetector = hydra.utils.instantiate(cfg.module)
    # Set after instantiation: a kwarg of instantiate would itself be instantiated (it has a _target_).
    module.model_config = OmegaConf.to_container(cfg.model, resolve=True)
    load_weights(
        module, checkpoint_path, checkpoint
    )  # before any data work: a wrong checkpoint fails at once
    snapshot = _MetricSnapshot(split)
    callbacks = [*_instantiate_all(cfg.get("callbacks")), snapshot]
    loggers = _instantiate_all(cfg.get("logger"))
    trainer: L.Trainer = hydra.utils.instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False)
    for logger in loggers:
        logger.log_hyperparams(OmegaConf.to_container(cfg, resolve=True))
    # No ckpt_path here: the weights are loaded (and checked) above.
    if split == "val":
        trainer.validate(module, datamodule=datamodule, verbose=False)
    else:
        trainer.test(module, datamodule=datamodule, verbose=False)
    if not trainer.is_global_zero:
        return {}

    dataset = datamodule.datasets[split]
    index, eval_set = dataset.index, datamodule.splits[split]
    tokens = [str(t) for t in index.tokens]
    seen = snapshot.samples or {}
    if len(seen) < len(tokens):
        limit = trainer.limit_val_batches if split == "val" else trainer.limit_test_batches
        if limit != 1.0:
            raise ConfigError(
                f"the {split} pass saw {len(seen)} of the {len(tokens)} samples of {eval_set} "
                f"(trainer.limit_{split}_batches={limit}): the evaluation needs the whole split"
            )
        log.warning(
            "%d of %d samples of %s were skipped by the dataset (data.on_bad_file / on_empty): written "
            "without detections; DetectionEval counts their ground truth, module_metric does not",
            len(tokens) - len(seen),
            len(tokens),
            eval_set,
        )
    class_names = module.metrics[split].class_names
    records: dict[str, list[dict[str, Any]]] = {}
    for i, token in enumerate(tokens):  # index order, as the module metric evaluates (score ties)
        dets = seen.get(i)
        if dets is None:
            records[token] = []  # skipped by the dataset: no prediction
            continue
        labels, pose = dets[:, 10].astype(np.int64), index.reference_to_global[i]
        records[token] = prediction_records(token, dets[:, :9], dets[:, 9], labels, pose, class_names)
    results = write_submission(run_dir / "results_nusc.json", records, sample_tokens=tokens)

    matplotlib.use("Agg")  # before the devkit imports pyplot: curves are rendered without a display
    from nuscenes import NuScenes
    from nuscenes.eval.common.config import config_factory
    from nuscenes.eval.detection.evaluate import DetectionEval

    nusc = NuScenes(version=datamodule.version, dataroot=str(datamodule.root), verbose=False)
    devkit = DetectionEval(
        nusc,
        config_factory(EVAL_CONFIG),
        str(results),
        eval_set=eval_set,
        output_dir=str(run_dir),
        verbose=False,
    )
    printout = io.StringIO()
    # main() prints its own table even with verbose=False, and the ground-truth loading a progress bar.
    with contextlib.redirect_stdout(printout), contextlib.redirect_stderr(printout):
        summary = devkit.main(plot_examples=0, render_curves=bool(cfg.get("render_curves", True)))
    (run_dir / "devkit_summary.txt").write_text(printout.getvalue())

    official = summary_to_metrics(summary)
    module_values = snapshot.values or {}
    difference = _max_difference(official, module_values)
    if len(seen) == len(tokens) and difference > 1e-6:
        log.warning(
            "module metric and DetectionEval differ by up to %.3g on the same predictions", difference
        )
    content: dict[str, Any] = {
        "model": cfg.model.name,
        "checkpoint": str(checkpoint_path),
        "split": split,
        "eval_set": eval_set,
        "eval_config": EVAL_CONFIG,
        "samples": len(tokens),
        "samples_predicted": len(seen),
        "boxes": sum(len(r) for r in records.values()),
        split: {f"{split}/{k}": v for k, v in official.items()},
        "module_metric": {f"{split}/{k}": v for k, v in module_values.items()},
        "module_metric_max_difference": difference,
    }
    loss = trainer.callback_metrics.get(f"{split}/loss")
    if loss is not None:
        content[split][f"{split}/loss"] = float(loss)
    write_metrics(run_dir / "metrics.json", content)
    print("\n".join(_summary_lines(content)))
    log.info("devkit results, curves and metrics.json in %s", run_dir)
    return content


def run(cfg: DictConfig, overrides: Sequence[str] | None = None) -> dict[str, Any]:
    """:func:`evaluate`, with user errors turned into a one-line ``SystemExit`` (as the CLI does)."""
    try:
        return evaluate(cfg, overrides)
    except Exception as error:  # noqa: BLE001 - only user errors are shortened, the rest re-raised
        cause = _user_error(error)
        if cause is None or os.environ.get("RADET_TRACEBACK"):
            raise
        sys.exit(f"error: {cause}")  # one line, no traceback: SystemExit passes through Hydra


@hydra.main(config_path=str(config_dir()), config_name="eval", version_base="1.3")
def main(cfg: DictConfig) -> float | None:
    from hydra.core.hydra_config import HydraConfig

    content = run(cfg, list(HydraConfig.get().overrides.task))
    value = content.get(cfg.get("split", "val"), {}).get(f"{cfg.get('split', 'val')}/NDS")
    return None if value is None else float(value)


if __name__ == "__main__":
    torch.set_float32_matmul_precision("high")
    main()
