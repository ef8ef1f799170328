"""Test configuration: float64 on (entry point), CMU data location, shared fixtures.

Tests write only under temporary folders: before anything is imported or built, the native
kernels' build cache (``JAXLRL_CACHE_DIR``), Numba's cache, matplotlib's font cache, the
notebook kernel's runtime and IPython folders and any other ``$XDG_CACHE_HOME`` user point
into one session-scoped temporary folder, which subprocess CLI tests inherit through the
environment, and Hypothesis keeps no example database (no ``.hypothesis/`` in the working
directory).
"""

from __future__ import annotations

import os
import shutil
import tempfile

_SESSION_TMP = tempfile.mkdtemp(prefix="jaxlrl-tests-")
for _var, _sub in (
    ("JAXLRL_CACHE_DIR", "native-cache"),
    ("NUMBA_CACHE_DIR", "numba-cache"),
    ("MPLCONFIGDIR", "matplotlib"),
    ("XDG_CACHE_HOME", "cache"),
    ("JUPYTER_RUNTIME_DIR", "jupyter-runtime"),
    ("IPYTHONDIR", "ipython"),
    ("HYPOTHESIS_STORAGE_DIRECTORY", "hypothesis"),  # its constants cache, read lazily
):
    os.environ[_var] = os.path.join(_SESSION_TMP, _sub)
os.environ.setdefault("MPLBACKEND", "Agg")

from hypothesis import settings  # noqa: E402

settings.register_profile("jaxlrl-tests", database=None)
settings.load_profile("jaxlrl-tests")

from jaxlrl import runtime  # noqa: E402

runtime.configure()  # XLA flags (Eigen-pool deadlock guard) before any computation

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import pytest  # noqa: E402

from jaxlrl.paths import cmu_dir  # noqa: E402


@pytest.fixture(autouse=True)
def _bounded_compiled_programs():
    """Drops JAX's compiled programs after a test once the process holds half the kernel's
    limit of memory mappings (:func:`jaxlrl.runtime.release_compiled_programs`): without it
    the suite's thousands of programs, compiled in one process, reached
    ``vm.max_map_count`` and XLA aborted or crashed at 79–89 % of the suite."""
    yield
    runtime.release_compiled_programs()


def pytest_unconfigure(config):
    """Removes the session's temporary folder (the native builds and the other caches)."""
    shutil.rmtree(_SESSION_TMP, ignore_errors=True)


@pytest.fixture(scope="session")
def cmu_path():
    """Folder with the CMU subject-13 files; tests that need it fail loudly if missing."""
    path = cmu_dir()
    if not (path / "13.asf").exists():
        raise FileNotFoundError(
            f"CMU data not found at {path}; set JAXLRL_CMU_DIR to the folder holding 13.asf"
        )
    return path
