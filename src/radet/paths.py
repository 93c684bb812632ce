"""Where radet finds its Hydra configs.

The configs live in ``conf/`` at the repository root (the layout of DESIGN.md). radet is meant
to be installed editable (``make install`` does ``pip install -e .``), so the folder is found
relative to this file; ``RADET_CONFIG_DIR`` points elsewhere.
"""

from __future__ import annotations

import os
from pathlib import Path


def config_dir() -> Path:
    """Absolute path of the Hydra config folder; a clear error if it is missing."""
    path = Path(os.environ.get("RADET_CONFIG_DIR", Path(__file__).resolve().parents[2] / "conf"))
    if not (path / "train.yaml").is_file():
        raise FileNotFoundError(
            f"radet config folder not found at {path} (no train.yaml): install radet editable from its "
            "repository (`make install`) or set RADET_CONFIG_DIR"
        )
    return path
