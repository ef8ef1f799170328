"""The sweep driver: the cells of a spec as Ray Core tasks, on a local Ray instance (the
default) or an existing cluster (``address``), with resume and progress.

Every fit runs once (cells that share data and fit settings wait for the same fit task);
each plan starts when its fit is done; a plan split into ``slices`` runs one task per slice
and a merge task after them. Each task requests ``cpus_per_cell`` CPUs and its worker's
XLA devices, BLAS and OpenMP threads are set to that many (:func:`worker_env`), so cells
never oversubscribe a node. A worker or node lost mid-task: Ray runs the task again
(``max_retries``) on any node, and it continues from the checkpoints its folder holds. The
driver interrupted: :func:`run_sweep` with ``resume=True`` runs only the cells without a
``done`` status (failed cells run again). :func:`run_serial` runs the same cells one after
another in this process (no Ray: the reference the benchmark measures the overhead against).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import time
from collections.abc import Callable
from pathlib import Path

from jaxlrl.errors import JaxlrlError
from jaxlrl.sweep import cells as C
from jaxlrl.sweep.spec import Cell, SweepSpec

__all__ = ["INSTALL_HINT", "import_ray", "run_serial", "run_sweep", "worker_env"]

INSTALL_HINT = "pip install 'jaxlrl[cluster]' (or: pip install 'ray[default]>=2.40')"
LOCK_FILE = ".sweep.lock"
SESSIONS_FILE = "sessions.json"

Log = Callable[[str], None]


def _quiet(_: str) -> None:
    return None


def import_ray():
    """The ``ray`` module.

    Raises:
      JaxlrlError: Ray is not installed (with the command that installs it).
    """
    try:
        import ray
    except ImportError:
        raise JaxlrlError(
            f"jaxlrl sweep runs its cells on Ray, which is not installed: {INSTALL_HINT}",
            field="sweep",
        ) from None
    return ray


def worker_env(cpus: int) -> dict:
    """Environment of a worker running ``cpus``-CPU tasks: XLA's CPU devices, Eigen, OpenBLAS,
    OpenMP and MKL threads, and ``$JAXLRL_CPUS`` (:func:`jaxlrl.runtime.cpu_cores`) all at
    ``cpus``; figures to files; ``$JAXLRL_CMU_DIR`` passed on."""
    n = str(int(cpus))
    env = {
        "JAXLRL_CPUS": n,
        "OMP_NUM_THREADS": n,
        "OPENBLAS_NUM_THREADS": n,
        "MKL_NUM_THREADS": n,
        "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false "
        f"--xla_force_host_platform_device_count={n}",
        "MPLBACKEND": "Agg",
    }
    if os.environ.get("JAXLRL_CMU_DIR"):
        env["JAXLRL_CMU_DIR"] = os.environ["JAXLRL_CMU_DIR"]
    return env


def _run_in_worker(kind: str, cpus: int, args: tuple, kw: dict, ctx: dict) -> dict:
    """The body of every Ray task: worker set-up, then one of :mod:`jaxlrl.sweep.cells`."""
    import ray

    C.setup_worker(cpus)
    ctx = {**ctx, "node": ray.get_runtime_context().get_node_id()}
    fn = {"fit": C.fit_task, "plan": C.plan_task, "slice": C.plan_task, "merge": C.merge_task}
    return fn[kind](*args, ctx=ctx, **kw)


# ---- the sweep folder


def _lock(out: Path) -> int:
    fd = os.open(out / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as err:
        os.close(fd)
        if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            raise JaxlrlError(
                "the sweep folder is in use by another jaxlrl sweep", file=out, field="--out"
            ) from None
        raise
    return fd


def _open_folder(spec: SweepSpec, out: Path, resume: bool) -> tuple[int, int]:
    """Creates (or, resuming, checks) the sweep folder; returns ``(lock fd, session)``."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise JaxlrlError("--out exists and is not a folder", file=out, field="--out")
    saved = out / C.SPEC_FILE
    if resume and not saved.is_file():
        raise JaxlrlError(
            f"nothing to resume: {C.SPEC_FILE} not found in the sweep folder",
            file=out,
            field="--resume",
        )
    if not resume and out.is_dir() and any(out.iterdir()):
        raise JaxlrlError(
            "sweep folder exists and is not empty; pass --resume to continue its sweep or "
            "choose another --out",
            file=out,
            field="--out",
        )
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise JaxlrlError(
            f"cannot create the sweep folder: {err.strerror}", file=out, field="--out"
        ) from None
    fd = _lock(out)
    want = json.loads(json.dumps(spec.to_dict(), default=str))
    if resume:
        try:
            have = json.loads(saved.read_text())
        except json.JSONDecodeError as err:
            os.close(fd)
            raise JaxlrlError(f"invalid JSON: {err.msg}", file=saved, line=err.lineno) from None
        if have != want:
            os.close(fd)
            raise JaxlrlError(
                "the spec differs from the interrupted sweep's (cells or settings); resume "
                "with the same spec",
                file=saved,
                field="--resume",
            )
    else:
        C._atomic_json(saved, want)
    sessions_path = out / SESSIONS_FILE
    sessions = json.loads(sessions_path.read_text()) if sessions_path.is_file() else []
    session = len(sessions) + 1
    sessions.append({"session": session, "started": time.time(), "resume": bool(resume)})
    C._atomic_json(sessions_path, sessions)  # a list: written whole
    return fd, session


def _known_fit(out: Path, key: str) -> dict | None:
    """A finished fit's result (``fit.json`` present), without running anything."""
    d = C.fit_dir(out, key)
    try:
        return {"ok": True, "dir": str(d), "fit": json.loads((d / "fit.json").read_text())}
    except (OSError, json.JSONDecodeError):
        return None


class _Progress:
    """Cells done / running / failed and the time left, printed when they change."""

    def __init__(self, total: int, done: int, log: Log, every: float = 30.0):
        self.total, self.done0, self.log, self.every = total, done, log, every
        self.done, self.failed, self.running, self.queued = done, 0, 0, 0
        self.t0 = time.perf_counter()
        self._last = ("", 0.0)

    def line(self) -> str:
        finished = self.done + self.failed - self.done0
        left = self.total - self.done - self.failed
        elapsed = time.perf_counter() - self.t0
        eta = "?" if finished == 0 else f"{elapsed / finished * left / 60:.1f} min"
        return (
            f"sweep: {self.done}/{self.total} done, {self.running} running, "
            f"{self.queued} queued, {self.failed} failed, time left {eta if left else '0 min'}"
        )

    def show(self, force: bool = False) -> None:
        text = self.line()
        now = time.perf_counter()
        counts = text.split(", time left")[0]
        if force or counts != self._last[0] or now - self._last[1] >= self.every:
            self.log(text)
            self._last = (counts, now)


def _todo(spec: SweepSpec, out: Path) -> tuple[list[Cell], int]:
    done = 0
    todo = []
    for cell in spec.cells:
        st = C.read_status(out, cell.id)
        if st is not None and st["status"] == "done":
            done += 1
        else:
            todo.append(cell)
    return todo, done


def run_sweep(
    spec: SweepSpec,
    out: str | os.PathLike,
    *,
    address: str | None = None,
    max_parallel: int | None = None,
    resume: bool = False,
    log: Log = _quiet,
) -> dict:
    """Runs the spec's cells as Ray tasks and writes the results (:mod:`jaxlrl.sweep.results`).

    Args:
      spec: the parsed spec (:func:`jaxlrl.sweep.load_sweep_spec`; checked here).
      out: the sweep folder (on storage every node shares, at the same path).
      address: a running cluster's address (``ray start --head`` prints it); ``None``: a
        Ray instance already initialised in this process, else a local one started here
        (and stopped at the end).
      max_parallel: most tasks in flight at once (``None``: as many as the cluster's CPUs
        admit; Ray queues the rest).
      resume: continue the sweep in ``out``: only cells without a ``done`` status run.
      log: progress lines.

    Returns:
      The content of ``sweep.json``.

    Raises:
      JaxlrlError: a bad spec, an unusable ``out``, Ray missing, a cluster that cannot be
        reached. A cell that fails is recorded with its error and the sweep goes on.
    """
    from jaxlrl.sweep import boundary, results

    if max_parallel is not None and max_parallel < 1:
        raise JaxlrlError(
            f"expected a positive integer, got {max_parallel}", field="--max-parallel"
        )
    boundary.check_spec(spec)
    ray = import_ray()
    out = Path(os.path.abspath(Path(out).expanduser()))
    fd, session = _open_folder(spec, out, resume)
    started = False
    try:
        if not ray.is_initialized():
            try:
                if address:
                    ray.init(address=address, log_to_driver=False, logging_level="ERROR")
                else:
                    ray.init(include_dashboard=False, log_to_driver=False, logging_level="ERROR")
            except (ConnectionError, RuntimeError, ValueError) as err:
                raise JaxlrlError(
                    f"cannot reach the Ray cluster: {err}", field="--address"
                ) from None
            started = True
        todo, done = _todo(spec, out)
        progress = _Progress(len(spec.cells), done, log)
        log(
            f"sweep {spec.name}: {len(spec.cells)} cells ({len(spec.fits)} fits), "
            f"{done} already done, {len(todo)} to run; folder {out}"
        )
        _schedule(ray, spec, out, todo, session, max_parallel, progress)
        progress.show(force=True)
    finally:
        if started:
            ray.shutdown()
        os.close(fd)
    return results.write_results(spec, out)


def _schedule(ray, spec, out, todo, session, max_parallel, progress) -> None:
    """Submits the work as its inputs become ready and collects it (one event loop)."""
    cpus = spec.cpus_per_cell
    remote = ray.remote(_run_in_worker)
    options = {
        "num_cpus": cpus,
        "max_retries": spec.max_retries,
        "retry_exceptions": False,
        "runtime_env": {"env_vars": worker_env(cpus)},
    }
    ctx = {"session": session}
    fits: dict[str, dict] = {}
    waiting: dict[str, list[Cell]] = {}
    ready: list[tuple[str, tuple, dict]] = []  # (kind, args, keywords) ready to submit
    for cell in todo:
        key = cell.fit.key
        if key not in fits:
            known = _known_fit(out, key)
            if known is not None:
                fits[key] = known
        if key in fits:
            ready.extend(_after_fit(cell, fits[key], out))
        else:
            if key not in waiting:
                ready.append(("fit", (cell.fit, out), {}))
            waiting.setdefault(key, []).append(cell)
    slices: dict[str, dict[int, dict]] = {}
    in_flight: dict = {}

    # tasks the cluster runs at once (the rest of those in flight wait in Ray's queue)
    slots = max(1, int(ray.cluster_resources().get("CPU", 1)) // cpus)

    def submit() -> None:
        while ready and (max_parallel is None or len(in_flight) < max_parallel):
            kind, args, kw = ready.pop(0)
            # a split plan's slices go to different nodes where there are several
            spread = {"scheduling_strategy": "SPREAD"} if kind == "slice" else {}
            ref = remote.options(**options, **spread).remote(kind, cpus, args, kw, ctx)
            in_flight[ref] = (kind, args, kw)
        progress.running = min(len(in_flight), slots)
        progress.queued = len(in_flight) - progress.running + len(ready)

    submit()
    progress.show(force=True)
    while in_flight:
        finished, _ = ray.wait(list(in_flight), num_returns=1, timeout=1.0)
        for ref in finished:
            kind, args, kw = in_flight.pop(ref)
            try:
                res = ray.get(ref)
            except ray.exceptions.RayError as err:  # lost after every retry, or a Ray bug
                res = {"ok": False, "status": "failed", "error": f"{type(err).__name__}: {err}"}
            if kind == "fit":
                job = args[0]
                fits[job.key] = res
                for cell in waiting.pop(job.key, []):
                    ready.extend(_after_fit(cell, res, out))
            elif kind == "slice":
                cell, fit, _ = args
                got = slices.setdefault(cell.id, {})
                got[kw["slice_index"]] = res
                if len(got) == cell.slices:
                    parts = [got[i] for i in range(cell.slices)]
                    ready.append(("merge", (cell, fit, parts, out), {}))
            else:  # plan / merge: the cell is finished
                cell = args[0]
                if res.get("status") not in ("done", "failed"):  # lost: record it
                    res = C.write_status(
                        out, cell, "failed", error=res.get("error"), session=ctx["session"]
                    )
                if res["status"] == "done":
                    progress.done += 1
                else:
                    progress.failed += 1
        submit()
        progress.show()


def _after_fit(cell: Cell, fit: dict, out: Path) -> list[tuple[str, tuple, dict]]:
    """The cell's plan (or slice) tasks once its fit's result is in."""
    if cell.slices == 1:
        return [("plan", (cell, fit, out), {})]
    return [("slice", (cell, fit, out), {"slice_index": k}) for k in range(cell.slices)]


def run_serial(spec: SweepSpec, out: str | os.PathLike, *, log: Log = _quiet) -> dict:
    """The spec's cells one after another in this process (no Ray), into the same folder
    layout, and the results (the reference of ``experiments/bench_sweep.py``). The process
    must be set up as a worker is (:func:`jaxlrl.sweep.cells.setup_worker`)."""
    from jaxlrl.sweep import boundary, results

    boundary.check_spec(spec)
    out = Path(os.path.abspath(Path(out).expanduser()))
    fd, session = _open_folder(spec, out, False)
    ctx = {"session": session, "node": "serial"}
    try:
        fits: dict[str, dict] = {}
        for cell in spec.cells:
            key = cell.fit.key
            if key not in fits:
                fits[key] = C.fit_task(cell.fit, out, ctx)
            if cell.slices == 1:
                st = C.plan_task(cell, fits[key], out, ctx=ctx)
            else:
                parts = [
                    C.plan_task(cell, fits[key], out, ctx=ctx, slice_index=k)
                    for k in range(cell.slices)
                ]
                st = C.merge_task(cell, fits[key], parts, out, ctx=ctx)
            log(f"cell {cell.id}: {st['status']}")
    finally:
        with contextlib.suppress(OSError):
            os.close(fd)
    return results.write_results(spec, out)
