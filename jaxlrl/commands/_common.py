"""Helpers shared by the run-producing commands (demo, plan): output folders, progress."""
from __future__ import annotations

import shutil
import time
from pathlib import Path

from jaxlrl.errors import JaxlrlError


def prepare_out(out: str | None, *, default_name: str, resume: bool, overwrite: bool,
                marker: str) -> Path:
    """Resolves the run folder; never silently overwrites one that exists.

    Args:
      out: ``--out`` (``None``: ``checkpoints/<default_name>-<timestamp>``).
      default_name: run name prefix for the default folder.
      resume: continue the run in ``out`` (which must hold ``marker``).
      overwrite: delete an existing ``out`` first.
      marker: file written at the start of every run (``config.json``).
    """
    from jaxlrl.paths import default_runs_dir

    if out is None:
        if resume:
            raise JaxlrlError("--resume needs the run folder: pass --out DIR", field="--resume")
        stamp = time.strftime("%Y%m%d-%H%M%S")
        path = default_runs_dir() / f"{default_name}-{stamp}"
        k = 1
        while path.exists():
            path = default_runs_dir() / f"{default_name}-{stamp}-{k}"
            k += 1
    else:
        path = Path(out).expanduser().resolve()
    if path.exists() and not path.is_dir():
        raise JaxlrlError("--out exists and is not a folder", file=path, field="--out")
    nonempty = path.is_dir() and any(path.iterdir())
    if resume:
        if not (path / marker).is_file():
            raise JaxlrlError(f"nothing to resume: {marker} not found in the run folder",
                              file=path, field="--resume")
    elif nonempty:
        if not overwrite:
            raise JaxlrlError("run folder exists and is not empty; pass --resume to continue "
                              "it or --overwrite to replace it", file=path, field="--out")
        shutil.rmtree(path)
    path.mkdir(parents=True, exist_ok=True)
    return path
