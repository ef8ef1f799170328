"""Whole runs: the in-memory chain (:func:`run`), and the jobs behind the commands, each
owning its folder through a :class:`~jaxlrl.pipeline.rundir.RunDir`: :func:`demo_run`,
:func:`plan_run`, :func:`fit_run`, :func:`render_run`; :func:`write_run` puts a planned run
on disk (:func:`jaxlrl.pipeline.load_run` restores it).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable

import numpy as np

from jaxlrl.latent import FitConfig, FitInfo, LatentModel, choose_sparse
from jaxlrl.motion import Dataset
from jaxlrl.pipeline.compare import compare_models
from jaxlrl.pipeline.config import (
    DEFAULT_GRID_MARGIN,
    DEFAULT_GRID_SHAPE,
    DEFAULT_SEEDS,
    PAPER_READING_NOTE,
    PlanConfig,
)
from jaxlrl.pipeline.figures import reach_stats, write_figures, write_latent_map
from jaxlrl.pipeline.fitting import (
    fit_into,
    fit_latent,
    fit_metrics,
    load_dataset,
    load_model_and_dataset,
)
from jaxlrl.pipeline.plan import PlanResult, plan
from jaxlrl.pipeline.punch import plan_punches, punch_summary
from jaxlrl.pipeline.report import write_fit_report
from jaxlrl.pipeline.rundir import RunDir, load_run
from jaxlrl.pipeline.space import LatentGrid, build_grid, variance_grid
from jaxlrl.pipeline.taskfile import TaskFile

__all__ = ["demo_run", "fit_run", "plan_run", "render_run", "run", "write_run"]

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
    result = plan(model, dataset, grid, task_file, cfg, progress=progress)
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
    compare: dict | None = None,
) -> dict:
    """Figures, animations, AMC/BVH exports and the policy checkpoint of a planned run.

    The punches are resampled to the capture's speed once (:func:`plan_punches`); the AMC,
    the BVH and the GIF of each task use those frames.

    Args:
      compare: the Figure 2/3 models (:func:`~jaxlrl.pipeline.compare.compare_models`);
        ``None``: no ``fig2_3.png``.

    Returns:
      The run's summary (written to ``summary.json``, and ``report.html`` beside it, by
      :meth:`RunDir.write_summary`, once, when the caller has added its last numbers).
    """
    punches = plan_punches(model, dataset, result)
    figures = write_figures(
        run_dir, dataset, model, grid, result, punches=punches, compare=compare, animate=animate
    )
    exports = run_dir.export_punches(dataset, result, punches)
    run_dir.save_policy(result)
    summary = dict(result.summary())
    summary.update(extra or {})
    summary["config"] = cfg.to_dict()
    summary["learner"] = result.learner_config.to_dict()
    summary["reach"] = reach_stats(dataset, model, grid, result.task_file.reading)
    summary["punches"] = punch_summary(result, punches)
    summary["figures"] = run_dir.relative(figures)
    summary["exports"] = run_dir.relative(exports)
    return summary


def _finish(run_dir: RunDir, summary: dict, t0: float) -> dict:
    summary["wall_s"] = time.perf_counter() - t0
    run_dir.write_summary(summary)
    return summary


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
    """``jaxlrl demo``: embedded data → fit (or resume) → grid → plan → outputs.

    Args:
      cfg: the run config.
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
    t0 = time.perf_counter()
    run_dir = RunDir.create(out, default_name="demo", resume=resume, overwrite=overwrite)
    run_dir.write_config(cfg, task_file)
    log(f"jaxlrl demo → {run_dir.path}")
    dataset = load_dataset(cfg)
    log(
        f"data: embedded punching set, {dataset.n_sequences} sequences, "
        f"{dataset.n_frames} frames × {dataset.Y.shape[1]} channels"
    )
    fitted = fit_into(run_dir, dataset, cfg.fit_config(), progress=progress)
    log(f"fit: {cfg.model} objective {fitted.info['objective']:.1f} ({fitted.seconds:.1f} s)")
    grid = build_grid(fitted.model, dataset, cfg)
    result = plan(fitted.model, dataset, grid, task_file, cfg, progress=progress, run=run_dir)
    log(f"plan: {len(task_file.tasks)} tasks × {task_file.seeds} seeds in {result.wall_s:.1f} s")
    summary = write_run(
        run_dir,
        dataset,
        fitted.model,
        grid,
        result,
        cfg=cfg,
        extra={"fit": fitted.info, "fit_s": fitted.seconds, "task_offset_note": PAPER_READING_NOTE},
        animate=animate,
        compare=compare_models(run_dir.path, dataset, fitted.model, cfg.fit_config()),
    )
    return run_dir, _finish(run_dir, summary, t0)


def plan_run(
    model_path: str | os.PathLike,
    task_file: TaskFile,
    *,
    out: str | os.PathLike,
    resume: bool = False,
    overwrite: bool = False,
    seeds: int | None = None,
    learner: dict | None = None,
    grid_shape: tuple[int, int] | None = None,
    progress: bool = False,
    animate: bool = True,
    solver: str = "sarsa",
) -> tuple[RunDir, dict]:
    """``jaxlrl plan``: a latent-model checkpoint + tasks → policies, figures, exports.

    The model is loaded before the run folder is touched.

    Args:
      model_path: a fit / run folder or the model checkpoint.
      task_file: the tasks.
      out: the run folder.
      resume: continue the interrupted run in ``out`` (same config and tasks).
      overwrite: replace an existing ``out``.
      seeds: learners per task (default: the task file's, else :data:`DEFAULT_SEEDS`).
      learner: overrides of the planner's learner defaults.
      grid_shape: the grid (default :data:`DEFAULT_GRID_SHAPE`).
      progress: tqdm bars.
      animate: write GIFs and punch strips.
      solver: ``"sarsa"`` (learners) or ``"dp"`` (the exact optimum, instantly).

    Returns:
      ``(run folder, the summary written to summary.json)``.
    """
    t0 = time.perf_counter()
    source = load_model_and_dataset(model_path)
    model, dataset = source.model, source.dataset
    run_dir = RunDir.create(out, default_name="plan", resume=resume, overwrite=overwrite)
    cfg = PlanConfig(
        model=model.spec.model,
        seeds=seeds or task_file.seeds or DEFAULT_SEEDS,
        grid_shape=tuple(grid_shape or DEFAULT_GRID_SHAPE),
        learner=learner or {},
        solver=solver,
    )
    if seeds is not None:
        task_file = task_file.with_seeds(seeds)
    run_dir.write_config(cfg, task_file, model=source.path)
    grid = build_grid(model, dataset, cfg)
    result = plan(model, dataset, grid, task_file, cfg, progress=progress, run=run_dir)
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
    )
    fitted = fit_into(run_dir, dataset, fit_cfg, progress=progress)
    model, info = fitted.model, fitted.info
    metrics = fit_metrics(model, dataset)
    x = np.asarray(model.x)
    result = {
        "model": fit_cfg.model,
        "objective": info["objective"],
        **metrics,
        "n_iters": info["n_iters"],
        "converged": info["converged"],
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
    loaded = load_run(path)
    src = RunDir.open(path)
    _, _, model_ref = src.read_config()
    out = out or src.path / "render"
    out_dir = RunDir.create(out, default_name="render", overwrite=overwrite)
    compare = compare_models(src.path, loaded.dataset, loaded.model, None, fit=False) or (
        compare_models(model_ref.parent, loaded.dataset, loaded.model, None, fit=False)
        if model_ref is not None
        else {}
    )
    model, dataset, grid, result = loaded.model, loaded.dataset, loaded.grid, loaded.result
    punches = plan_punches(model, dataset, result)
    written = write_figures(
        out_dir, dataset, model, grid, result, punches=punches, compare=compare, animate=animate
    )
    written += out_dir.export_punches(dataset, result, punches)
    summary = dict(result.summary())
    if src.summary_path.is_file():  # the numbers the run itself wrote (wall times, config)
        saved = json.loads(src.summary_path.read_text())
        summary.update({k: v for k, v in saved.items() if k not in summary})
    summary["reach"] = reach_stats(dataset, model, grid, result.task_file.reading)
    summary["punches"] = punch_summary(result, punches)
    summary["rendered_from"] = str(src.path)
    summary["figures"] = out_dir.relative(written)
    written += [str(out_dir.write_summary(summary)), str(out_dir.path / "report.html")]
    return result, written
