"""Where the library finds the CMU data and writes runs (configurable by environment)."""

from __future__ import annotations

import os
from pathlib import Path

#: Environment variable naming the folder holding ``13.asf``, ``13_17.amc``, ``13_18.amc``.
CMU_DIR_ENV = "JAXLRL_CMU_DIR"

_REPO_ROOT = Path(__file__).resolve().parent.parent


def cmu_dir() -> Path:
    """Folder of the CMU subject-13 files: ``$JAXLRL_CMU_DIR`` or ``../shared/data/cmu``."""
    env = os.environ.get(CMU_DIR_ENV)
    if env:
        return Path(env).expanduser().resolve()
    return (_REPO_ROOT / ".." / "shared" / "data" / "cmu").resolve()


def default_runs_dir() -> Path:
    """``checkpoints/`` in the checkout (git-ignored)."""
    return _REPO_ROOT / "checkpoints"
