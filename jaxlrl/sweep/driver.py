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

import json
import os
import time
from collections.abc import Callable
from pathlib import Path

from jaxlrl import runtime
from jaxlrl.errors import JaxlrlError
from jaxlrl.sweep import cells as C
from jaxlrl.sweep.spec import Cell, SweepSpec

__all__ = ["INSTALL_HINT", "import_ray", "run_serial", "run_sweep", "worker_env"]

INSTALL_HINT = "pip install 'jaxlrl[cluster]' (or: pip install 'ray[default]>=2.40')"
SESSIONS_FILE = "sessions.json"
#: The sweep's compilation cache (JAX's persistent cache, shared by every worker).
XLA_CACHE = "xla-cache"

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


def worker_env(cpus: int, *, xla_cache: str | os.PathLike | None = None) -> dict:
    """Environment of a worker running ``cpus``-CPU tasks: XLA's CPU devices, Eigen, OpenBLAS,
    OpenMP and MKL threads, and ``$JAXLRL_CPUS`` (:func:`jaxlrl.runtime.cpu_cores`) all at
    ``cpus``; figures to files; ``$JAXLRL_CMU_DIR`` and ``$JAXLRL_PIN_CORES``
    (:func:`jaxlrl.runtime.claim_cores`) passed on; with ``xla_cache``, JAX's
    persistent compilation cache in that folder (every worker of the sweep compiles a
    program once for all of them: a cell's learner settings are static arguments of its
    jitted blocks, so each distinct setting is a program of its own)."""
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
    for name in ("JAXLRL_CMU_DIR", "JAXLRL_PIN_CORES"):
        if os.environ.get(name):
            env[name] = os.environ[name]
    if xla_cache is not None:
        from jaxlrl.compile_cache import MIN_COMPILE_S

        env.update(
            JAX_COMPILATION_CACHE_DIR=str(xla_cache),
            JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=str(MIN_COMPILE_S),
            JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0",
        )
    return env


def _run_in_worker(kind: str, cpus: int, args: tuple, kw: dict, ctx: dict) -> dict:
    """The body of every Ray task: worker set-up, then one of :mod:`jaxlrl.sweep.cells`."""
    import ray

    C.setup_worker(cpus)
    runtime.release_compiled_programs()  # Ray reuses workers: their programs add up
    ctx = {**ctx, "node": ray.get_runtime_context().get_node_id()}
    fn = {"fit": C.fit_task, "plan": C.plan_task, "slice": C.plan_task, "merge": C.merge_task}
    return fn[kind](*args, ctx=ctx, **kw)


# ---- the sweep folder


def _open_folder(spec: SweepSpec, out: Path, resume: bool) -> tuple[object, int]:
    """Creates (or, resuming, checks) the sweep folder; returns ``(its RunDir, session)``.

    The folder is a :class:`~jaxlrl.pipeline.RunDir` (marker ``sweep_spec.json``): one owner
    at a time (its lock, held until this process ends), nothing followed through a link,
    an existing folder refused unless resumed."""
    from jaxlrl.pipeline.rundir import RunDir

    if not resume and out.is_dir() and any(out.iterdir()):
        raise JaxlrlError(
            "sweep folder exists and is not empty; pass --resume to continue its sweep or "
            "choose another --out",
            file=out,
            field="--out",
        )
    folder = RunDir.create(out, default_name="sweep", resume=resume, marker=C.SPEC_FILE)
    saved = folder.entry(C.SPEC_FILE)
    want = json.loads(json.dumps(spec.to_dict(), default=str))
    if resume:
        try:
            have = json.loads(saved.read_text())
        except json.JSONDecodeError as err:
            raise JaxlrlError(f"invalid JSON: {err.msg}", file=saved, line=err.lineno) from None
        if have != want:
            raise JaxlrlError(
                "the spec differs from the interrupted sweep's (cells or settings); resume "
                "with the same spec",
                file=saved,
                field="--resume",
            )
    else:
        C.atomic_json(saved, want)
    sessions_path = folder.entry(SESSIONS_FILE)
    sessions = json.loads(sessions_path.read_text()) if sessions_path.is_file() else []
    session = len(sessions) + 1
    sessions.append({"session": session, "started": time.time(), "resume": bool(resume)})
    C.atomic_json(sessions_path, sessions)  # a list: written whole
    return folder, session


def _xla_cache(out: Path) -> Path:
    """The sweep folder's compilation cache, made 0700 (a cached program is executable code:
    :func:`jaxlrl.compile_cache.enable_compile_cache`'s rule)."""
    path = Path(out) / XLA_CACHE
    path.mkdir(mode=0o700, exist_ok=True)
    os.chmod(path, 0o700)
    return path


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
    _, session = _open_folder(spec, out, resume)
    started = False
    try:
        if not ray.is_initialized():
            try:
                if address:
                    ray.init(address=address, log_to_driver=False, logging_level="ERROR")
                else:
                    ray.init(  # "local": a new instance, never one found running here
                        address="local",
                        include_dashboard=False,
                        log_to_driver=False,
                        logging_level="ERROR",
                    )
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
    return results.write_results(spec, out)


def _schedule(ray, spec, out, todo, session, max_parallel, progress) -> None:
    """Submits the work as its inputs become ready and collects it (one event loop)."""
    sched = _Scheduler(ray, spec, out, session, max_parallel, progress)
    sched.seed(todo)
    sched.submit()
    progress.show(force=True)
    while sched.in_flight:
        finished, _ = ray.wait(list(sched.in_flight), num_returns=1, timeout=1.0)
        for ref in finished:
            sched.collect(ref)
        sched.submit()
        progress.show()


def _cost(cell: Cell) -> int:
    """A cell's plan size (grid states x learners): the larger ones are submitted first."""
    shape = cell.grid.get("shape") or (60, 48)
    return int(shape[0]) * int(shape[1]) * int(cell.tasks.get("seeds") or 32)


class _Scheduler:
    """The work of :func:`_schedule`: what is ready to submit, what is in flight, the fits'
    results and the slices collected so far.

    Order: every fit first (a fit holds up all of its cells), then the plans, the largest
    first among those ready at once (the longest cells do not end the sweep alone on one
    node while the other idles)."""

    def __init__(self, ray, spec: SweepSpec, out: Path, session: int, max_parallel, progress):
        self.ray, self.out, self.max_parallel, self.progress = ray, out, max_parallel, progress
        self.cpus = spec.cpus_per_cell
        self.remote = ray.remote(_run_in_worker)
        self.options = {
            "num_cpus": self.cpus,
            "max_retries": spec.max_retries,
            "retry_exceptions": False,
            "runtime_env": {"env_vars": worker_env(self.cpus, xla_cache=_xla_cache(out))},
        }
        self.ctx = {"session": session}
        self.fits: dict[str, dict] = {}
        self.waiting: dict[str, list[Cell]] = {}
        self.ready: list[tuple[str, tuple, dict]] = []  # (kind, args, keywords) to submit
        self.slices: dict[str, dict[int, dict]] = {}
        self.in_flight: dict = {}
        # tasks the cluster runs at once (the rest of those in flight wait in Ray's queue)
        self.slots = max(1, int(ray.cluster_resources().get("CPU", 1)) // self.cpus)

    def seed(self, todo: list[Cell]) -> None:
        """The fits not yet done, then the plans of cells whose fit is."""
        fits, plans = [], []
        for cell in sorted(todo, key=_cost, reverse=True):
            key = cell.fit.key
            if key not in self.fits:
                known = _known_fit(self.out, key)
                if known is not None:
                    self.fits[key] = known
            if key in self.fits:
                plans.extend(_after_fit(cell, self.fits[key], self.out))
                continue
            if key not in self.waiting:
                fits.append(("fit", (cell.fit, self.out), {}))
            self.waiting.setdefault(key, []).append(cell)
        self.ready = fits + plans

    def submit(self) -> None:
        while self.ready and (self.max_parallel is None or len(self.in_flight) < self.max_parallel):
            kind, args, kw = self.ready.pop(0)
            # a split plan's slices go to different nodes where there are several
            spread = {"scheduling_strategy": "SPREAD"} if kind == "slice" else {}
            ref = self.remote.options(**self.options, **spread).remote(
                kind, self.cpus, args, kw, self.ctx
            )
            self.in_flight[ref] = (kind, args, kw)
        self.progress.running = min(len(self.in_flight), self.slots)
        self.progress.queued = len(self.in_flight) - self.progress.running + len(self.ready)

    def collect(self, ref) -> None:
        """One finished task's result: what it makes ready, or the cell it finishes."""
        kind, args, kw = self.in_flight.pop(ref)
        try:
            res = self.ray.get(ref)
        except self.ray.exceptions.RayError as err:  # lost after every retry, or a Ray bug
            res = {"ok": False, "status": "failed", "error": f"{type(err).__name__}: {err}"}
        if kind == "fit":
            job = args[0]
            self.fits[job.key] = res
            for cell in self.waiting.pop(job.key, []):
                self.ready.extend(_after_fit(cell, res, self.out))
        elif kind == "slice":
            cell, fit, _ = args
            got = self.slices.setdefault(cell.id, {})
            got[kw["slice_index"]] = res
            if len(got) == cell.slices:
                parts = [got[i] for i in range(cell.slices)]
                self.ready.append(("merge", (cell, fit, parts, self.out), {}))
        else:  # plan / merge: the cell is finished
            self._finished(args[0], res)

    def _finished(self, cell: Cell, res: dict) -> None:
        if res.get("status") not in ("done", "failed"):  # lost: record it
            res = C.write_status(
                self.out, cell, "failed", error=res.get("error"), session=self.ctx["session"]
            )
        if res["status"] == "done":
            self.progress.done += 1
        else:
            self.progress.failed += 1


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
    _, session = _open_folder(spec, out, False)
    ctx = {"session": session, "node": "serial"}
    fits: dict[str, dict] = {}
    for cell in spec.cells:
        runtime.release_compiled_programs()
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
    return results.write_results(spec, out)
