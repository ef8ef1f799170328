"""Helpers shared by the run-producing commands (demo, plan, fit, render): flags, output
folders, report."""
from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path

from jaxlrl.errors import JaxlrlError


def prepare_out(out: str | None, *, default_name: str, resume: bool, overwrite: bool,
                marker: str, resume_empty: bool = False) -> Path:
    """Resolves the run folder; never silently overwrites one that exists.

    Args:
      out: ``--out`` (``None``: ``checkpoints/<default_name>-<timestamp>``).
      default_name: run name prefix for the default folder.
      resume: continue the run in ``out`` (which must hold ``marker``).
      overwrite: delete an existing ``out`` first.
      marker: file or folder written at the start of every run (``config.json``).
      resume_empty: ``--resume`` also accepts an existing empty folder (a run killed before
        it wrote ``marker``; it starts afresh).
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
        if not ((path / marker).exists() or (resume_empty and path.is_dir() and not nonempty)):
            raise JaxlrlError(f"nothing to resume: {marker} not found in the run folder",
                              file=path, field="--resume")
    elif nonempty:
        if not overwrite:
            raise JaxlrlError("run folder exists and is not empty; pass --resume to continue "
                              "it or --overwrite to replace it", file=path, field="--out")
        shutil.rmtree(path)
    path.mkdir(parents=True, exist_ok=True)
    return path


def add_run_flags(p, what: str, *, animate: bool = True) -> None:
    """``--resume``, ``--overwrite``, ``--json`` (and ``--no-animate``) of a run command."""
    p.add_argument("--resume", action="store_true", help=f"continue an interrupted {what} in --out")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    if animate:
        p.add_argument("--no-animate", action="store_true", help="skip GIFs and punch strips")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def report(out: Path, summary: dict, t0: float, *, as_json: bool, note: str | None = None) -> int:
    """Adds the wall time, rewrites ``summary.json`` and prints the table (or the JSON)."""
    from jaxlrl.plan import summary_table

    summary["wall_s"] = time.perf_counter() - t0
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    if as_json:
        print(json.dumps(summary))
    else:
        print(summary_table(summary))
        if note:
            print(note)
        print(f"wall time {summary['wall_s']:.1f} s; wrote {out}")
    sys.stdout.flush()
    return 0
