"""Whole runs: the in-memory chain (:func:`run`), and the jobs behind the commands, each
owning its folder through a :class:`~jaxlrl.pipeline.rundir.RunDir`: :func:`demo_run`,
:func:`plan_run`, :func:`fit_run`, :func:`render_run`; :func:`write_run` puts a planned run
on disk (:func:`jaxlrl.pipeline.load_run` restores it).
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.latent import FitConfig, FitInfo, LatentModel, choose_sparse, grid_points
from jaxlrl.latent import native as gp_native
from jaxlrl.motion import Dataset
from jaxlrl.pipeline.compare import compare_models
from jaxlrl.pipeline.config import (
    DEFAULT_GRID_MARGIN,
    DEFAULT_GRID_SHAPE,
    PAPER_READING_NOTE,
    PlanConfig,
    plan_config,
    run_settings,
)
from jaxlrl.pipeline.figures import reach_stats, write_figures, write_latent_map
from jaxlrl.pipeline.fitting import (
    fit_into,
    fit_latent,
    fit_metrics,
    load_dataset,
    load_model_and_dataset,
)
from jaxlrl.pipeline.limits import (
    MAX_FIGURE_TASKS,
    check_finite_in,
    check_grid_shape,
    check_plan_resources,
    plan_resources,
)
from jaxlrl.pipeline.metrics import data_kinematics
from jaxlrl.pipeline.plan import PlanResult, plan
from jaxlrl.pipeline.policy import save_policy
from jaxlrl.pipeline.present import task_summary_figure
from jaxlrl.pipeline.punch import plan_punches, punch_summary, write_exports
from jaxlrl.pipeline.report import write_fit_report
from jaxlrl.pipeline.restore import load_run
from jaxlrl.pipeline.rundir import RunDir, check_out_path, data_fingerprint
from jaxlrl.pipeline.space import LatentGrid, build_grid, variance_grid
from jaxlrl.pipeline.taskfile import TaskFile
from jaxlrl.rl import native as rl_native

__all__ = ["demo_run", "fit_run", "plan_run", "preflight", "render_run", "run", "write_run"]

Log = Callable[[str], None]


def _quiet(_: str) -> None:
    return None


def run(
    cfg: PlanConfig, task_file: TaskFile, *, progress: bool = False
) -> tuple[Dataset, LatentModel, FitInfo, LatentGrid, PlanResult]:
    """data → model → grid → plan in memory; returns ``(dataset, model, fit_info, grid,
    result)``."""
    dataset = load_dataset(cfg)
    model, info = fit_latent(dataset, cfg, progress=progress)
    grid = build_grid(model, dataset, cfg)
    kin = data_kinematics(dataset)
    result = plan(model, dataset, grid, task_file, cfg, progress=progress, kinematics=kin)
    return dataset, model, info, grid, result


def write_run(
    run_dir: RunDir,
    dataset: Dataset,
    model: LatentModel,
    grid: LatentGrid,
    result: PlanResult,
    *,
    cfg: PlanConfig,
    extra: dict | None = None,
    animate: bool = True,
    compare: dict | Callable[[], dict] | None = None,
    clock: _StageClock | None = None,
) -> dict:
    """Figures, animations, AMC/BVH exports and the policy checkpoint of a planned run.

    The punches are resampled to the capture's speed once (:func:`plan_punches`); the AMC,
    the BVH and the GIF of each task use those frames.

    Args:
      compare: the Figure 2/3 models (:func:`~jaxlrl.pipeline.compare.compare_models`), or
        a callable that returns them (called once the other figures are drawn: the fits
        may still run in a background thread); ``None``: no ``fig2_3.png``.
      clock: times the stages (punches, figures, exports, summary) for ``timings``.

    Returns:
      The run's summary (written to ``summary.json``, and ``report.html`` beside it, by
      :meth:`RunDir.write_summary`, once, when the caller has added its last numbers).
    """
    lap = clock.lap if clock is not None else _quiet
    punches = plan_punches(model, dataset, result)
    lap("punches")
    figures = _figures(
        run_dir, dataset, model, grid, result, punches=punches, compare=compare, animate=animate
    )
    lap("figures")
    exports = write_exports(run_dir, dataset, result, punches)
    save_policy(run_dir, result)
    lap("exports")
    summary = dict(result.summary())
    summary.update(extra or {})
    summary["config"] = cfg.to_dict()
    summary["learner"] = result.learner_config.to_dict()
    summary["reach"] = reach_stats(
        dataset, model, grid, result.task_file.reading, data_joints=_data_joints(result)
    )
    summary["punches"] = punch_summary(result, punches)
    summary["figures"] = run_dir.relative(figures)
    summary["exports"] = run_dir.relative(exports)
    lap("summary")
    return summary


def preflight(
    cfg: PlanConfig, task_file: TaskFile, dataset: Dataset, model: LatentModel | None = None
) -> None:
    """Every check a plan can fail from its inputs alone, before the run folder is made:
    the learner/reward settings with the task file's tables on top, every number finite in
    the dtype it is used in (float32 rewards), the grid limits and the memory estimate
    (:mod:`jaxlrl.pipeline.limits`); with the ``model``, the tasks' start states and latent
    points against the grid it spans.

    Raises:
      JaxlrlError: the first check that fails.
    """
    check_grid_shape(cfg.grid_shape)
    settings = run_settings(cfg, task_file)
    learner_cfg, reward_cfg = settings.learner, settings.reward
    src = task_file.source
    check_finite_in(reward_cfg.to_dict(), learner_cfg.dtype, what="reward", file=src)
    check_finite_in(learner_cfg.to_dict(), learner_cfg.dtype, what="learner", file=src)
    res = plan_resources(
        tasks=len(task_file.tasks),
        seeds=settings.seeds,
        grid_shape=cfg.grid_shape,
        learner=learner_cfg,
        channels=int(dataset.Y.shape[1]),
        joints=dataset.skeleton.n_joints,
        frames=int(dataset.Y.shape[0]),
    )
    check_plan_resources(res, file=src)
    if model is not None and int(model.latent_dim) == 2:
        gx, gy, _ = grid_points(np.asarray(model.x), shape=cfg.grid_shape, margin=cfg.grid_margin)
        lo, hi, n_states = (gx[0], gy[0]), (gx[-1], gy[-1]), len(gx) * len(gy)
        for task, start in zip(task_file.tasks, task_file.starts):
            field = f"task {task.name}.start"
            if isinstance(start, int) and start >= n_states:
                raise JaxlrlError(
                    f"start state {start} is outside the grid (S = {n_states})",
                    file=src,
                    field=field,
                )
            if isinstance(start, tuple) and not all(
                a <= v <= b for v, a, b in zip(start[:2], lo, hi)
            ):
                raise JaxlrlError(
                    f"start point {list(start)} lies outside the grid's extent "
                    f"[{lo[0]:.3g}, {hi[0]:.3g}] x [{lo[1]:.3g}, {hi[1]:.3g}]",
                    file=src,
                    field=field,
                )


def figure_view(result: PlanResult, limit: int = MAX_FIGURE_TASKS) -> PlanResult:
    """The first ``limit`` tasks of ``result`` (all of it when it has no more): what the
    per-task figures draw (one panel, strip and GIF per task)."""
    if len(result.tasks) <= limit:
        return result
    b = result.batch
    keep = np.asarray(b.task_index) < limit
    batch = type(b)(
        **{f: (v if f == "eval_episodes" else np.asarray(v)[keep]) for f, v in b._asdict().items()}
    )
    return dataclasses.replace(
        result,
        tasks=result.tasks[:limit],
        outcomes=result.outcomes[:limit],
        compiled=result.compiled[:limit],
        start_states=np.asarray(result.start_states)[:limit],
        batch=batch,
    )


def _data_joints(result: PlanResult):
    """The training data's forward kinematics the plan computed once, or ``None``."""
    return None if result.kinematics is None else result.kinematics.joints


def _figures(
    run_dir: RunDir, dataset, model, grid, result: PlanResult, *, punches, compare, animate: bool
) -> list:
    """:func:`write_figures` on at most :data:`MAX_FIGURE_TASKS` tasks; past that limit the
    first ones get their panels and every task is in ``figures/task_summary.png``."""
    written = write_figures(
        run_dir,
        dataset,
        model,
        grid,
        figure_view(result),
        punches=tuple(punches)[:MAX_FIGURE_TASKS],
        compare=compare,
        animate=animate,
        data_joints=_data_joints(result),
    )
    if len(result.tasks) > MAX_FIGURE_TASKS:
        written.append(task_summary_figure(run_dir.figures_dir / "task_summary.png", result))
    return written


def _finish(run_dir: RunDir, summary: dict, t0: float) -> dict:
    summary["wall_s"] = time.perf_counter() - t0
    run_dir.write_summary(summary)
    return summary


def _data_line(dataset: Dataset, source) -> str:
    what = "embedded punching set" if source.kind == "embedded" else f"{source.kind} takes"
    return (
        f"data: {what}, {dataset.n_sequences} sequences, "
        f"{dataset.n_frames} frames × {dataset.Y.shape[1]} channels"
    )


def _fit_and_plan(
    cfg: PlanConfig,
    task_file: TaskFile,
    *,
    kind: str,
    out: str | os.PathLike | None,
    resume: bool,
    overwrite: bool,
    progress: bool,
    animate: bool,
    compare: bool,
    log: Log,
) -> tuple[RunDir, dict]:
    """The data ``cfg`` names → fit (or resume) → grid → plan → outputs, in a run folder of
    ``kind`` (``demo`` / ``plan``); ``compare``: also the Figure 2/3 comparison fits.

    What does not feed the plan runs beside it: the native kernels are built (first run)
    in background threads while the data loads and the model fits, and the comparison fits
    run in a background thread while the punches and figures are drawn (after the plan, so
    the plan's numbers are those of a run without them; ``timings`` holds each stage's own
    wall time, so with ``compare`` the stages add up to more than ``wall_s``)."""
    t0 = time.perf_counter()
    clock = _StageClock()
    kernels = _prebuild_kernels(cfg, task_file)
    dataset = load_dataset(cfg)
    preflight(cfg, task_file, dataset)
    run_dir = RunDir.create(out, default_name=kind, resume=resume, overwrite=overwrite)
    run_dir.write_config(cfg, task_file)
    log(f"jaxlrl {kind} → {run_dir.path}")
    log(_data_line(dataset, cfg.source))
    kin = data_kinematics(dataset)
    clock.lap("data")
    kernels["gp"].result()  # built once per process: the fit must not start a second build
    fitted = fit_into(run_dir, dataset, cfg.fit_config(), progress=progress)
    log(f"fit: {cfg.model} objective {fitted.info['objective']:.1f} ({fitted.seconds:.1f} s)")
    clock.lap("fit")
    grid = build_grid(fitted.model, dataset, cfg)
    clock.lap("grid")
    kernels["rl"].result()
    result = plan(
        fitted.model, dataset, grid, task_file, cfg, progress=progress, run=run_dir, kinematics=kin
    )
    per_task = len(result.batch.seed) // len(task_file.tasks)
    log(f"plan: {len(task_file.tasks)} tasks × {per_task} seeds in {result.wall_s:.1f} s")
    clock.lap("plan")
    models = None
    if compare:
        job = _background(compare_models, run_dir.path, dataset, fitted.model, cfg.fit_config())
        models = _Joined(job, clock)
    extra = {"fit": fitted.info, "fit_s": fitted.seconds}
    if kind == "demo":
        extra["task_offset_note"] = PAPER_READING_NOTE
    summary = write_run(
        run_dir,
        dataset,
        fitted.model,
        grid,
        result,
        cfg=cfg,
        extra=extra,
        animate=animate,
        compare=models,
        clock=clock,
    )
    summary["timings"] = clock.timings()
    return run_dir, _finish(run_dir, summary, t0)


def _timed(fn: Callable, *args) -> tuple:
    t = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t


def _background(fn: Callable, *args) -> Future:
    """``fn(*args)`` in a background thread; the future's result is ``(value, seconds)``."""
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="jaxlrl-run")
    try:
        return pool.submit(_timed, fn, *args)
    finally:
        pool.shutdown(wait=False)


def _done(value=None) -> Future:
    fut: Future = Future()
    fut.set_result((value, 0.0))
    return fut


def _prebuild_kernels(cfg: PlanConfig, task_file: TaskFile) -> dict[str, Future]:
    """The native kernels the run will load, built (or found) in background threads:
    ``{"gp": …, "rl": …}`` (a done future where the run uses none on this backend). Each
    ``load`` is cached per process, so the run's own calls find the library once the future
    is done; a kernel that cannot be had says so when the run asks for it, as before."""
    import jax

    out = {"gp": _done(), "rl": _done()}
    if jax.default_backend() != "cpu":
        return out
    if cfg.fit_config().likelihood in ("auto", "native"):
        out["gp"] = _background(gp_native.load)
    learner = run_settings(cfg, task_file).learner
    if learner.kernel != "xla" and (learner.algorithm, learner.impl) == ("sarsa", "sparse"):
        out["rl"] = _background(rl_native.load)
    return out


class _Joined:
    """The comparison models of a background :func:`compare_models`: calling it closes the
    ``figures`` stage so far, waits for them (the ``compare_wait`` stage) and records the
    fits' own wall time (``compare_fits``, which ran beside punches and figures)."""

    def __init__(self, job: Future, clock: _StageClock) -> None:
        self._job, self._clock = job, clock

    def __call__(self) -> dict:
        self._clock.lap("figures")
        models, seconds = self._job.result()
        self._clock.lap("compare_wait")
        self._clock.add("compare_fits", seconds)
        return models


def demo_run(
    cfg: PlanConfig,
    task_file: TaskFile,
    *,
    out: str | os.PathLike | None = None,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = False,
    animate: bool = True,
    log: Log = _quiet,
) -> tuple[RunDir, dict]:
    """``jaxlrl demo``: the data ``cfg`` names (the embedded set by default) → fit (or
    resume) → grid → plan → outputs, with the Figure 2/3 comparison fits.

    Args:
      cfg: the run config (:func:`~jaxlrl.pipeline.config.plan_config`).
      task_file: the tasks (:func:`~jaxlrl.pipeline.demo_task_file`).
      out: run folder (``None``: ``checkpoints/demo-<time>``).
      resume: continue the interrupted run in ``out`` (same config and tasks).
      overwrite: replace an existing ``out``.
      progress: tqdm bars.
      animate: write GIFs and punch strips.
      log: progress lines.

    Returns:
      ``(run folder, the summary written to summary.json)``.
    """
    return _fit_and_plan(
        cfg,
        task_file,
        kind="demo",
        out=out,
        resume=resume,
        overwrite=overwrite,
        progress=progress,
        animate=animate,
        compare=True,
        log=log,
    )


class _StageClock:
    """Wall seconds per stage of a run (``summary.json`` ``timings``): :meth:`lap` closes
    the stage that ran since the last lap."""

    def __init__(self) -> None:
        self._last = time.perf_counter()
        self._laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self._laps[name] = self._laps.get(name, 0.0) + now - self._last
        self._last = now

    def add(self, name: str, seconds: float) -> None:
        """Records a stage that ran beside the others (its own wall time)."""
        self._laps[name] = self._laps.get(name, 0.0) + seconds

    def timings(self) -> dict[str, float]:
        return {k: round(v, 3) for k, v in self._laps.items()}


def plan_run(
    model_path: str | os.PathLike | None,
    task_file: TaskFile,
    cfg: PlanConfig | None = None,
    *,
    out: str | os.PathLike,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = False,
    animate: bool = True,
    log: Log = _quiet,
    **options,
) -> tuple[RunDir, dict]:
    """``jaxlrl plan``: a latent-model checkpoint (or the task file's ``[data]``, fitted
    first) + tasks → policies, figures, exports.

    The model is loaded and every input checked (:func:`preflight`) before the run folder
    is touched.

    Args:
      model_path: a fit / run folder or the model checkpoint; ``None``: fit a model on the
        task file's ``[data]`` source first (its fit settings are ``cfg``'s).
      task_file: the tasks.
      cfg: the run config (:func:`~jaxlrl.pipeline.config.plan_config`); with a checkpoint
        its ``model`` is the checkpoint's kind. ``None``: ``plan_config(task_file,
        **options)``.
      out: the run folder.
      resume: continue the interrupted run in ``out`` (same config and tasks).
      overwrite: replace an existing ``out``.
      progress: tqdm bars.
      animate: write GIFs and punch strips.
      log: progress lines (a run that fits).
      options: :class:`PlanConfig` fields (``seeds``, ``grid_shape``, ``learner``,
        ``solver``, ``max_move_step``, …) when ``cfg`` is ``None``.

    Returns:
      ``(run folder, the summary written to summary.json)``.

    Raises:
      JaxlrlError: neither or both of a checkpoint and a ``[data]`` table; any refusal of
        :func:`preflight` or :meth:`RunDir.create`.
    """
    if cfg is None:
        cfg, task_file = plan_config(task_file, **options)
    elif options:
        raise JaxlrlError(f"give cfg or options, not both ({sorted(options)})", field="cfg")
    if model_path is None:
        if task_file.data is None:
            raise JaxlrlError(
                "nothing to plan on: pass --model DIR (a fitted model) or name the data in the "
                "task file's [data] table",
                file=task_file.source,
                field="--model",
            )
        return _fit_and_plan(
            cfg,
            task_file,
            kind="plan",
            out=out,
            resume=resume,
            overwrite=overwrite,
            progress=progress,
            animate=animate,
            compare=False,
            log=log,
        )
    if task_file.data is not None:
        raise JaxlrlError(
            "the task file names its data ([data]) and --model names a fitted model, which "
            "carries its own: give one of them",
            file=task_file.source,
            field="data",
        )
    if cfg.fit_iters is not None:
        raise JaxlrlError(
            "--fit-iters applies to a plan that fits its model (a task file's [data], no "
            "--model); this model is fitted already",
            field="--fit-iters",
        )
    return _plan_on_checkpoint(
        model_path,
        task_file,
        cfg,
        out=out,
        resume=resume,
        overwrite=overwrite,
        progress=progress,
        animate=animate,
    )


def _plan_on_checkpoint(
    model_path: str | os.PathLike,
    task_file: TaskFile,
    cfg: PlanConfig,
    *,
    out: str | os.PathLike,
    resume: bool,
    overwrite: bool,
    progress: bool,
    animate: bool,
) -> tuple[RunDir, dict]:
    """``jaxlrl plan`` on a fitted model's checkpoint (its data stored with it)."""
    t0 = time.perf_counter()
    source = load_model_and_dataset(model_path)
    model, dataset = source.model, source.dataset
    cfg = dataclasses.replace(cfg, model=model.spec.model)
    preflight(cfg, task_file, dataset, model)
    run_dir = RunDir.create(out, default_name="plan", resume=resume, overwrite=overwrite)
    run_dir.write_config(cfg, task_file, model=source.path)
    grid = build_grid(model, dataset, cfg)
    kin = data_kinematics(dataset)
    result = plan(
        model, dataset, grid, task_file, cfg, progress=progress, run=run_dir, kinematics=kin
    )
    summary = write_run(
        run_dir,
        dataset,
        model,
        grid,
        result,
        cfg=cfg,
        extra={"model_dir": str(source.path)},
        animate=animate,
        compare=compare_models(source.path.parent, dataset, model, cfg.fit_config(), fit=False),
    )
    return run_dir, _finish(run_dir, summary, t0)


def fit_run(
    dataset: Dataset,
    fit_cfg: FitConfig,
    *,
    out: str | os.PathLike,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = False,
    log: Log = _quiet,
) -> dict:
    """``jaxlrl fit``: fit (or resume) into ``out/model``, metrics, ``latent_map.png`` and
    ``fit.json``.

    Args:
      dataset: the training data.
      fit_cfg: the fit settings.
      out: the fit folder (``--resume`` also accepts an empty one: a fit killed before its
        first checkpoint starts afresh).
      resume: continue the fit in ``out`` from ``fit_state/`` (or its finished model).
      overwrite: replace an existing ``out``.
      progress: tqdm bar.
      log: progress lines (the exact-or-sparse choice and its reason, once the folder is
        this run's).

    Returns:
      The ``fit.json`` content (objective, fit info, continuity metrics, sizes, ``out``).
    """
    run_dir = RunDir.create(
        out,
        default_name="fit",
        resume=resume,
        overwrite=overwrite,
        marker="fit_state",
        resume_empty=True,
        settings={"fit": fit_cfg.to_dict(), "data_sha256": data_fingerprint(dataset)},
    )
    log(f"fit: {choose_sparse(dataset.Y.shape[0], dataset.Y.shape[1], fit_cfg)[1]}")
    fitted = fit_into(run_dir, dataset, fit_cfg, progress=progress)
    model, info = fitted.model, fitted.info
    metrics = fit_metrics(model, dataset)
    x = np.asarray(model.x)
    result = {
        "model": fit_cfg.model,
        "objective": info["objective"],
        **metrics,
        "n_iters": info["n_iters"],
        "iterations": info["n_iters"],
        "converged": info["converged"],
        "stop_reason": info.get("stop_reason"),
        "message": info["message"],
        "n": int(x.shape[0]),
        "d": int(dataset.Y.shape[1]),
        "latent_dim": fit_cfg.latent_dim,
        "sparse": int(model.spec.sparse),
        "approximation": choose_sparse(x.shape[0], dataset.Y.shape[1], fit_cfg)[1],
        "fit_seconds": float(fitted.seconds),
        "out": str(run_dir.path),
    }
    var_grid = None
    if fit_cfg.latent_dim == 2:
        var_grid = variance_grid(model, shape=DEFAULT_GRID_SHAPE, margin=DEFAULT_GRID_MARGIN)
    write_latent_map(
        run_dir.path / "latent_map.png",
        model,
        dataset,
        var_grid,
        f"{fit_cfg.model} latent space (objective {info['objective']:.1f})",
    )
    run_dir.write_json("fit.json", result)
    write_fit_report(run_dir.path, result)
    return result


def render_run(
    path: str | os.PathLike,
    *,
    out: str | os.PathLike | None = None,
    overwrite: bool = False,
    animate: bool = True,
) -> tuple[PlanResult, list[str]]:
    """``jaxlrl render``: the figures, animations, AMC/BVH exports and ``report.html`` of a
    finished run, drawn again from its checkpoints into ``out`` (default ``RUN/render``;
    created after the run is restored), with a ``summary.json`` of the restored run.

    Returns:
      ``(the restored result, paths written)``.
    """
    if out is not None:
        check_out_path(out)  # a bad --out is refused before the restore's work
    loaded = load_run(path)
    src = RunDir.open(path)
    _, _, model_ref = src.read_config()
    out = out or src.path / "render"
    out_dir = RunDir.create(out, default_name="render", overwrite=overwrite, resumable=False)
    compare = compare_models(src.path, loaded.dataset, loaded.model, None, fit=False) or (
        compare_models(model_ref.parent, loaded.dataset, loaded.model, None, fit=False)
        if model_ref is not None
        else {}
    )
    model, dataset, grid, result = loaded.model, loaded.dataset, loaded.grid, loaded.result
    punches = plan_punches(model, dataset, result)
    written = _figures(
        out_dir, dataset, model, grid, result, punches=punches, compare=compare, animate=animate
    )
    written += write_exports(out_dir, dataset, result, punches)
    summary = dict(result.summary())
    if src.summary_path.is_file():  # the numbers the run itself wrote (wall times, config)
        saved = src.read_summary()
        summary.update({k: v for k, v in saved.items() if k not in summary})
    summary["reach"] = reach_stats(
        dataset, model, grid, result.task_file.reading, data_joints=_data_joints(result)
    )
    summary["punches"] = punch_summary(result, punches)
    summary["rendered_from"] = str(src.path)
    summary["figures"] = out_dir.relative(written)
    written += [str(out_dir.write_summary(summary)), str(out_dir.path / "report.html")]
    return result, written
