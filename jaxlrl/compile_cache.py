"""JAX's persistent compilation cache for the commands (``jaxlrl demo``, ``jaxlrl fit``).

Where it lives: ``<jaxlrl cache dir>/xla`` — ``$JAXLRL_CACHE_DIR/xla``, else
``$XDG_CACHE_HOME/jaxlrl/xla``, else ``~/.cache/jaxlrl/xla`` (the folder the native kernels
are built into, :func:`jaxlrl.nativebuild.cache_dir`). ``JAXLRL_COMPILE_CACHE=0`` turns it
off.

How it is invalidated: never by hand. JAX keys every entry by a hash of the compiled
program (its HLO), the compile options and XLA flags, the backend and the jax/jaxlib
versions, so a changed program, flag or version compiles afresh under a new key; an old
entry is simply not used again. Deleting the folder is always safe (the next run compiles
and refills it). Native-kernel calls are stored by their registered target name and bound
to the library loaded in the running process.

Enabled on the host at the entry points, never at library import (routes are arguments,
process-wide settings are set by the caller).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

from jaxlrl.nativebuild import cache_dir, trust_problem

__all__ = ["CACHE_SUBDIR", "DISABLE_ENV", "compile_cache_dir", "enable_compile_cache"]

#: Subfolder of the jaxlrl cache dir holding the compiled programs.
CACHE_SUBDIR = "xla"
#: Environment variable that switches the cache off (``0``, ``false``, ``no``, ``off``).
DISABLE_ENV = "JAXLRL_COMPILE_CACHE"
#: Programs that compile faster than this are not stored (tiny helpers; the store would
#: cost more than it saves).
MIN_COMPILE_S = 0.2


def compile_cache_dir() -> Path:
    """The folder of the persistent compilation cache (see the module docstring)."""
    return cache_dir() / CACHE_SUBDIR


def enable_compile_cache() -> Path | None:
    """Points JAX's persistent compilation cache at :func:`compile_cache_dir` (created if
    needed, mode 0700); returns the folder, or ``None`` when it is off
    (``$JAXLRL_COMPILE_CACHE``), cannot be created (a read-only home: the run compiles as
    before) or is not trusted. A cached program is executable code, so the folder and the
    cache folder above it must be this user's and not writable by group or others (the rule
    of :func:`jaxlrl.nativebuild.trust_problem`); otherwise one warning says why and the run
    compiles without the cache."""
    if os.environ.get(DISABLE_ENV, "1").strip().lower() in ("0", "false", "no", "off"):
        return None
    path = compile_cache_dir()
    try:
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError:
        return None
    why = trust_problem(path.parent, folder=True) or trust_problem(path, folder=True)
    if why:
        warnings.warn(f"jaxlrl: compilation cache not used: {why}", RuntimeWarning, stacklevel=2)
        return None
    import jax

    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path
