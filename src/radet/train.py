"""``python -m radet.train [overrides]``: train, validate and test a detector (Hydra, ``conf/train.yaml``).

Thin entry point in the lightning-hydra-template way: everything is built from the config with
``hydra.utils.instantiate``; the run folder (``logs/train/runs/<date>_<time>``, or one folder per job
of a multirun) receives the checkpoints, the logger files and ``metrics.json`` (final val and test
metrics, parameter count, FPS on the val split). ``main`` returns ``cfg.optimized_metric`` for sweepers.

User errors (missing dataset root, wrong version folder, bad radar file, checkpoint of another
model, NaN loss) end the run with one line on stderr; ``RADET_TRACEBACK=1`` shows the traceback. In a
multirun they fail that job only (Hydra runs the other jobs, then exits with status 1).
"""

from __future__ import annotations

import json
import logging
import os
import sys
from pathlib import Path
from typing import Any

import hydra
import lightning as L
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.errors import InstantiationException
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from radet.data.dataset import EmptySampleError
from radet.data.radar import RadarFileError
from radet.errors import ConfigError
from radet.lit.detector import CheckpointMismatchError, NonFiniteLossError, RadarDetector
from radet.lit.fps import measure_fps
from radet.paths import config_dir

log = logging.getLogger(__name__)

#: Exceptions that are the user's to fix: reported in one line, no traceback.
USER_ERRORS = (
    ConfigError,
    FileNotFoundError,
    RadarFileError,
    EmptySampleError,
    NonFiniteLossError,
    CheckpointMismatchError,
)


def _instantiate_all(config: DictConfig | None) -> list[Any]:
    """Instantiate every ``_target_`` entry of a group such as ``callbacks`` or ``logger``."""
    if not config:
        return []
    return [
        hydra.utils.instantiate(c) for c in config.values() if isinstance(c, DictConfig) and "_target_" in c
    ]


def _scalars(metrics: dict[str, Any], prefix: str) -> dict[str, float]:
    return {k: float(v) for k, v in metrics.items() if k.startswith(prefix)}


def write_metrics(path: Path, content: dict[str, Any]) -> None:
    """Write ``metrics.json`` atomically (NaN written as null, as JSON has no NaN)."""

    def clean(value: Any) -> Any:
        if isinstance(value, float) and value != value:
            return None
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        return value

    temporary = path.with_suffix(".json.partial")
    temporary.write_text(json.dumps(clean(content), indent=2, sort_keys=True))
    os.replace(temporary, path)


def train(cfg: DictConfig) -> dict[str, Any]:
    """Fit (and test) one model; returns the content written to ``metrics.json``."""
    if cfg.get("seed") is not None:
        L.seed_everything(cfg.seed, workers=True)
    datamodule = hydra.utils.instantiate(cfg.data)
    module: RadarDetector = hydra.utils.instantiate(cfg.module)
    # Not an instantiate kwarg: Hydra would instantiate the dict (it has a _target_) into a second network.
    module.model_config = OmegaConf.to_container(cfg.model, resolve=True)
    callbacks = _instantiate_all(cfg.get("callbacks"))
    loggers = _instantiate_all(cfg.get("logger"))
    trainer: L.Trainer = hydra.utils.instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False)
    if loggers:
        for logger in loggers:
            logger.log_hyperparams(OmegaConf.to_container(cfg, resolve=True))

    trainer.fit(module, datamodule=datamodule, ckpt_path=cfg.get("ckpt_path"))
    content: dict[str, Any] = {
        "model": cfg.model.name,
        "seed": cfg.get("seed"),
        "epochs": trainer.current_epoch,
        "global_step": trainer.global_step,
        "parameters": sum(p.numel() for p in module.net.parameters()),
        "val": _scalars(trainer.callback_metrics, "val/"),
    }
    if cfg.get("test"):
        checkpoint = getattr(trainer.checkpoint_callback, "best_model_path", "") or None
        trainer.test(module, datamodule=datamodule, ckpt_path=checkpoint, weights_only=False)
        content["test"] = _scalars(trainer.callback_metrics, "test/")
        content["test_checkpoint"] = checkpoint
    if trainer.is_global_zero and cfg.get("fps_frames", 0) > 0:
        fps = measure_fps(module.net, datamodule.datasets["val"], device=module.device, frames=cfg.fps_frames)
        content["fps"] = fps.as_dict()
    if trainer.is_global_zero:
        write_metrics(Path(cfg.paths.output_dir) / "metrics.json", content)
    return content


def _user_error(error: BaseException) -> BaseException | None:
    """The user error behind ``error`` (Hydra wraps errors raised while instantiating), if any."""
    while isinstance(error, InstantiationException) and error.__cause__ is not None:
        error = error.__cause__
    return error if isinstance(error, USER_ERRORS) else None


def _in_multirun() -> bool:
    """Whether this run is a job of a multirun (``-m``): there an error must fail the job, not the sweep."""
    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


@hydra.main(config_path=str(config_dir()), config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> float | None:
    try:
        content = train(cfg)
    except Exception as error:  # noqa: BLE001 - only user errors are shortened, the rest re-raised
        cause = _user_error(error)
        # SystemExit is no Exception to Hydra's job runner: it would end the whole multirun. There, raise,
        # so that Hydra marks only this job failed and runs the others (JobStatusCallback records it).
        if cause is None or os.environ.get("RADET_TRACEBACK") or _in_multirun():
            raise
        sys.exit(f"error: {cause}")  # one line, no traceback: SystemExit passes through Hydra
    metric = cfg.get("optimized_metric")
    if not metric:
        return None
    split, _, name = metric.partition("/")
    value = content.get(split, {}).get(metric)
    return None if value is None else float(value)


if __name__ == "__main__":
    torch.set_float32_matmul_precision("high")
    main()
