"""Test configuration: float64 on (entry point), CMU data location, shared fixtures."""

from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")

from jaxlrl import runtime  # noqa: E402

runtime.configure()  # XLA flags (Eigen-pool deadlock guard) before any computation

import jax

jax.config.update("jax_enable_x64", True)

import pytest  # noqa: E402

from jaxlrl.paths import cmu_dir  # noqa: E402


@pytest.fixture(scope="session")
def cmu_path():
    """Folder with the CMU subject-13 files; tests that need it fail loudly if missing."""
    path = cmu_dir()
    if not (path / "13.asf").exists():
        raise FileNotFoundError(
            f"CMU data not found at {path}; set JAXLRL_CMU_DIR to the folder holding 13.asf"
        )
    return path
