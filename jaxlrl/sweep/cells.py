"""What one Ray task runs (or the serial runner, one after another in this process): a fit,
a plan, a plan slice or a merge, each into its own folder under the sweep folder,
continuing whatever an earlier attempt left there (the run folders' resume machinery), and
recording the cell's outcome.

Sweep folder layout::

    sweep_spec.json        the expanded spec (cells, settings; checked on --resume)
    fits/<key>/            one fit folder per distinct data + fit settings (jaxlrl fit's)
    cells/<id>/            one plan run folder per cell (jaxlrl plan's: summary.json, ...)
    slices/<id>/<k>/       the task slices of a split plan (merged into cells/<id>/)
    status/<id>.json       the cell's outcome: done (its metrics) or failed (its error)
    attempts.jsonl         one line per attempt started: session, kind, id, node, PID, cores
    sessions.json          one entry per driver session (started, resumed)
    xla-cache/             JAX's compilation cache, shared by the workers (0700)
    .lock, .jaxlrl-run.json   the driver's lock and the folder's marker (a RunDir's)
    sweep.json, sweep.csv, sweep.png, report.html     the results (jaxlrl.sweep.results)

Bad input (a :class:`~jaxlrl.errors.JaxlrlError`) and any other exception of a task are
caught and returned as a failure, never raised into Ray: Ray retries only lost workers and
nodes (``max_retries``), and the retried task continues from the folder's checkpoints (once
the lost worker, which may outlive its node for a while, has let go of the folder's lock).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from jaxlrl.errors import JaxlrlError
from jaxlrl.sweep.spec import Cell, FitJob

__all__ = [
    "SPEC_FILE",
    "attempts",
    "cell_dir",
    "fit_dir",
    "fit_task",
    "merge_task",
    "plan_task",
    "read_status",
    "setup_worker",
    "slice_dir",
    "status_path",
    "write_status",
]

SPEC_FILE = "sweep_spec.json"
ATTEMPTS_FILE = "attempts.jsonl"


def fit_dir(out: Path, key: str) -> Path:
    return Path(out) / "fits" / key


def cell_dir(out: Path, cell_id: str) -> Path:
    return Path(out) / "cells" / cell_id


def slice_dir(out: Path, cell_id: str, k: int) -> Path:
    return Path(out) / "slices" / cell_id / f"{k:03d}"


def status_path(out: Path, cell_id: str) -> Path:
    return Path(out) / "status" / f"{cell_id}.json"


def atomic_json(path: Path, content: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(content, indent=2, default=str))
    os.replace(tmp, path)


def write_status(out: Path, cell: Cell, status: str, **info) -> dict:
    """Writes ``status/<id>.json`` (``status``: ``"done"`` or ``"failed"``) and returns it."""
    content = {"id": cell.id, "status": status, "axes": dict(cell.axes), **info}
    atomic_json(status_path(out, cell.id), content)
    return content


def read_status(out: Path, cell_id: str) -> dict | None:
    """The cell's recorded outcome (``None``: not finished, or the file is damaged)."""
    try:
        data = json.loads(status_path(out, cell_id).read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) and data.get("status") in ("done", "failed") else None


def attempts(out: Path) -> list[dict]:
    """Every attempt started in the sweep folder (``attempts.jsonl``), in order."""
    path = Path(out) / ATTEMPTS_FILE
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:  # a line cut by a kill
            continue
    return rows


def _log_attempt(out: Path, ctx: dict, kind: str, ident: str) -> None:
    row = {
        "session": ctx.get("session"),
        "kind": kind,
        "id": ident,
        "node": ctx.get("node"),
        "pid": os.getpid(),
        "cores": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "t": time.time(),
    }
    fd = os.open(Path(out) / ATTEMPTS_FILE, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, (json.dumps(row) + "\n").encode())
    finally:
        os.close(fd)


def setup_worker(cpus: int) -> None:
    """Process set-up of a worker before its first computation: ``$JAXLRL_CPUS`` (the CPUs
    the task requested: XLA devices and BLAS threads follow it), the XLA flags
    (:func:`jaxlrl.runtime.configure`), float64, figures to files; with
    ``$JAXLRL_PIN_CORES=1``, the process pinned to ``cpus`` cores no other worker on this
    machine holds (:func:`jaxlrl.runtime.claim_cores`: a task then uses the CPUs it
    requested, not an idle core beside them)."""
    os.environ.setdefault("JAXLRL_CPUS", str(int(cpus)))
    os.environ.setdefault("MPLBACKEND", "Agg")
    import logging

    from jaxlrl import runtime

    runtime.claim_cores(int(cpus))
    runtime.configure()
    logging.getLogger("absl").setLevel(logging.ERROR)
    import jax

    jax.config.update("jax_enable_x64", True)


#: How long a task waits for its folder's lock held by another process (seconds).
LOCK_WAIT_S = 120.0
#: What :class:`~jaxlrl.pipeline.RunDir` says when another process holds a folder's lock.
_IN_USE = "in use by another jaxlrl process"


def when_unlocked(fn, *args, **kw):
    """``fn(*args, **kw)``, tried again (every half second, up to :data:`LOCK_WAIT_S`) while
    its folder is locked by another process: a task retried after its node was lost can
    start before the lost node's worker has exited, and that worker's lock goes only with
    it. A lock still held after the wait is the error it was."""
    end = time.monotonic() + LOCK_WAIT_S
    while True:
        try:
            return fn(*args, **kw)
        except JaxlrlError as err:
            if _IN_USE not in str(err) or time.monotonic() >= end:
                raise
        time.sleep(0.5)


def _check_visible(out: Path) -> None:
    if not (Path(out) / SPEC_FILE).is_file():
        raise JaxlrlError(
            f"the sweep folder is not visible on this node ({os.uname().nodename}): --out "
            "must be on storage every node shares, at the same path",
            file=out,
            field="--out",
        )


def _error(err: BaseException) -> str:
    if isinstance(err, JaxlrlError):
        return str(err)
    return f"{type(err).__name__}: {err}"


def fit_task(job: FitJob, out: Path, ctx: dict) -> dict:
    """The fit ``job`` into ``fits/<key>``: ``{"ok": True, "dir", "fit"}`` (``fit.json``) or
    ``{"ok": False, "error"}``."""
    try:
        _check_visible(out)
        _log_attempt(out, ctx, "fit", job.key)
        from jaxlrl.sweep import boundary

        d = fit_dir(out, job.key)
        fit = when_unlocked(boundary.run_fit, job, d)
        return {"ok": True, "dir": str(d), "fit": fit}
    except Exception as err:  # recorded with the cells, never raised into Ray
        return {"ok": False, "error": f"fit {job.key}: {_error(err)}"}


def _finish(out: Path, cell: Cell, summary: dict, fit: dict, ctx: dict, t0: float) -> dict:
    from jaxlrl.sweep import boundary

    metrics = boundary.cell_metrics(summary, fit.get("fit"))
    return write_status(
        out,
        cell,
        "done",
        metrics=metrics,
        node=ctx.get("node"),
        session=ctx.get("session"),
        seconds=time.perf_counter() - t0,
    )


def plan_task(cell: Cell, fit: dict, out: Path, ctx: dict, slice_index: int | None = None) -> dict:
    """The cell's plan into ``cells/<id>`` (its ``status`` written), or, with
    ``slice_index``, that task slice into ``slices/<id>/<k>`` (``{"ok", "dir"}``)."""
    t0 = time.perf_counter()
    what = cell.id if slice_index is None else f"{cell.id}/{slice_index}"
    try:
        _check_visible(out)
        _log_attempt(out, ctx, "plan" if slice_index is None else "slice", what)
        if not fit.get("ok"):
            raise JaxlrlError(fit.get("error", "the fit failed"))
        from jaxlrl.sweep import boundary

        model = Path(fit["dir"])
        if slice_index is None:
            summary = when_unlocked(boundary.run_plan, cell, model, cell_dir(out, cell.id))
            return _finish(out, cell, summary, fit, ctx, t0)
        n = boundary.cell_task_count(cell)
        part = boundary.slice_bounds(n, cell.slices)[slice_index]
        d = slice_dir(out, cell.id, slice_index)
        when_unlocked(boundary.run_plan, cell, model, d, tasks=part)
        return {"ok": True, "dir": str(d)}
    except Exception as err:  # recorded, never raised into Ray
        if slice_index is not None:
            return {"ok": False, "error": f"slice {what}: {_error(err)}"}
        return write_status(
            out, cell, "failed", error=_error(err), node=ctx.get("node"), session=ctx.get("session")
        )


def merge_task(cell: Cell, fit: dict, slices: list[dict], out: Path, ctx: dict) -> dict:
    """The cell's slices merged into ``cells/<id>`` (its ``status`` written)."""
    t0 = time.perf_counter()
    try:
        _check_visible(out)
        _log_attempt(out, ctx, "merge", cell.id)
        bad = [s["error"] for s in slices if not s.get("ok")]
        if not fit.get("ok"):
            bad.insert(0, fit.get("error", "the fit failed"))
        if bad:
            raise JaxlrlError("; ".join(bad))
        from jaxlrl.sweep import boundary

        parts = [Path(s["dir"]) for s in slices]
        summary = when_unlocked(
            boundary.merge_slices, cell, Path(fit["dir"]), parts, cell_dir(out, cell.id)
        )
        return _finish(out, cell, summary, fit, ctx, t0)
    except Exception as err:  # recorded, never raised into Ray
        return write_status(
            out, cell, "failed", error=_error(err), node=ctx.get("node"), session=ctx.get("session")
        )
