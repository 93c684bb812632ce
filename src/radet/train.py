"""``python -m radet.train [overrides]``: train a detector (Hydra main, ``conf/train.yaml``).

Until the training loop lands, the entry point composes the configuration (so overrides such
as ``model=...`` are checked) and then stops with a clear message.
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from radet.paths import config_dir


class NotYetAvailable(RuntimeError):
    """A part of radet that later work will deliver."""


def train(cfg: DictConfig) -> float | None:
    """Train, validate and test one model described by ``cfg``; returns the optimised metric."""
    raise NotYetAvailable(
        f"radet.train: model '{cfg.model.name}' on {cfg.data.version} composed fine, but the training "
        "loop is not implemented yet (LightningModule and metrics are the next milestones)"
    )


@hydra.main(config_path=str(config_dir()), config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> float | None:
    try:
        return train(cfg)
    except NotYetAvailable as error:
        sys.exit(f"error: {error}")  # one line, no traceback: SystemExit passes through Hydra


if __name__ == "__main__":
    main()
