"""The sweep's one door into the pipeline: every call a sweep makes into
:mod:`jaxlrl.pipeline` (and the data loaders of :mod:`jaxlrl.motion`) is in this module, so a
change of the pipeline's entry points is adapted here alone.

A cell's fit is :func:`jaxlrl.pipeline.fit_run` into its fit folder and its plan
:func:`jaxlrl.pipeline.plan_run` into its run folder (both with their ``--resume``
machinery); a plan split into task slices runs :func:`plan_run` per slice and
:func:`merge_slices` puts the slices' learners back into one run folder, written the way
:func:`plan_run` writes one. Results are read from the folders' ``summary.json`` /
``fit.json`` (:func:`cell_metrics`), never from in-memory objects.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.sweep.spec import Cell, FitJob, SweepSpec

__all__ = [
    "METRICS",
    "cell_metrics",
    "cell_task_count",
    "cell_task_file",
    "check_spec",
    "data_source",
    "fit_config",
    "load_data",
    "merge_slices",
    "run_fit",
    "run_plan",
    "slice_bounds",
]

#: The per-cell numbers of ``sweep.json`` / ``sweep.csv`` (means over the cell's tasks).
METRICS: tuple[str, ...] = (
    "success_rate",
    "return_ratio",
    "optimal_fraction",
    "path_length",
    "converged_episode",
    "path_variance_quantile",
    "max_pose_step",
    "diverged_fraction",
    "n_tasks",
    "fit_objective",
    "fit_seconds",
    "plan_wall_s",
)


def fit_config(model: dict):
    """The :class:`~jaxlrl.latent.FitConfig` of a model entry (``kind`` + FitConfig fields).

    Raises:
      JaxlrlError: an unknown field or a bad value (named).
    """
    from jaxlrl.latent import FitConfig

    fields = {k: v for k, v in model.items() if k not in ("name", "kind")}
    try:
        return FitConfig(model=model["kind"], **fields)
    except TypeError as err:
        names = {f.name for f in dataclasses.fields(FitConfig)}
        unknown = sorted(set(fields) - names)
        what = f"unknown fit setting(s) {unknown}" if unknown else f"bad fit settings: {err}"
        raise JaxlrlError(what, field="model") from None


def data_source(data: dict):
    """The :class:`~jaxlrl.motion.DataSource` of a data entry (``source = "cmu"``: an ASF/AMC
    source with the loader's defaults).

    Raises:
      JaxlrlError: a bad setting (its ``data.<field>`` named).
    """
    from jaxlrl import motion

    fields = {k: v for k, v in data.items() if k not in ("name", "source")}
    kind = {"cmu": "asf_amc"}.get(data["source"], data["source"])
    return motion.DataSource.from_dict({"kind": kind, **fields})


def load_data(data: dict):
    """The :class:`~jaxlrl.motion.Dataset` of a data entry (:func:`jaxlrl.motion.load_dataset`
    of its :func:`data_source`, as ``jaxlrl fit`` reads a task file's ``[data]``)."""
    from jaxlrl import motion

    return motion.load_dataset(data_source(data))


def _sampled_tasks(name: str, s: dict) -> dict:
    """A task-file dict of ``n`` target boxes of ``size`` whose centres are drawn uniformly in
    ``[min, max]`` (NumPy ``default_rng(seed)``; the task file's reading: inches from the
    pelvis)."""
    rng = np.random.default_rng(s["seed"])
    lo, hi, half = np.asarray(s["min"]), np.asarray(s["max"]), np.asarray(s["size"]) / 2
    centres = rng.uniform(lo, hi, size=(s["n"], 3))
    tasks = [
        {"name": f"t{i:03d}", "target": {"min": (c - half).tolist(), "max": (c + half).tolist()}}
        for i, c in enumerate(centres)
    ]
    return {"task": tasks}


def cell_task_count(cell: Cell) -> int:
    """How many tasks the cell plans, known before its fit (a reachable sample's boxes are
    drawn on the fit)."""
    t = cell.tasks
    if "sample" in t:
        return int(t["sample"]["n"]) + 4 * bool(t.get("paper"))
    return len(cell_task_file(cell).tasks)


def _reachable_tasks(cell: Cell, model_dir: Path | None) -> list[dict]:
    """The cell's reachable sample (:func:`jaxlrl.pipeline.sample_tasks`) on the fit in
    ``model_dir`` and the grid the cell plans on (its grid entry, ``plan_run``'s defaults),
    the paper's four boxes first when the entry says ``paper = true``."""
    from jaxlrl import pipeline as P
    from jaxlrl.pipeline.fitting import load_model_and_dataset

    t, s = cell.tasks, cell.tasks["sample"]
    if model_dir is None:
        raise JaxlrlError(
            f"the reachable sample of tasks {t['name']!r} is drawn on a fit: none given",
            field="sample",
        )
    source = load_model_and_dataset(model_dir)
    cfg, _ = _merge_config(cell, source.model, P.paper_task_file())
    grid = P.build_grid(source.model, source.dataset, cfg)
    drawn = P.sample_tasks(
        source.model,
        source.dataset,
        grid,
        cfg,
        n=s["n"],
        seed=s["seed"],
        size=s["size"],
        obstacles=s["obstacles"],
    )
    return _paper_first(t) + drawn


def _paper_first(tasks: dict) -> list[dict]:
    """The paper's four boxes when a sampled tasks entry says ``paper = true``, else none."""
    from jaxlrl.pipeline.config import PAPER_TASKS

    return [dict(p) for p in PAPER_TASKS] if tasks.get("paper") else []


def cell_task_file(cell: Cell, *, tasks: slice | None = None, model_dir: Path | None = None):
    """The cell's :class:`~jaxlrl.pipeline.TaskFile`: the tasks entry's file, the paper's
    boxes or the sampled targets (a reachable sample: drawn on the fit in ``model_dir``),
    with the cell's learner and reward overrides on top of the file's ``[learner]`` /
    ``[reward]`` tables; ``tasks``: only those tasks (a slice)."""
    from jaxlrl import pipeline as P
    from jaxlrl.pipeline.taskfile import parse_task_dict

    t = cell.tasks
    if "file" in t:
        tf = P.load_task_file(t["file"])
    elif "sample" in t and t["sample"].get("reachable"):
        drawn = _reachable_tasks(cell, model_dir)
        tf = parse_task_dict({"task": drawn}, file=f"<{t['name']}>")
    elif "sample" in t:
        drawn = _sampled_tasks(t["name"], t["sample"])["task"]
        tf = parse_task_dict({"task": _paper_first(t) + drawn}, file=f"<{t['name']}>")
    else:
        tf = P.paper_task_file()
    tf = dataclasses.replace(
        tf, learner={**tf.learner, **cell.learner}, reward={**tf.reward, **cell.reward}
    )
    if tasks is not None:
        tf = dataclasses.replace(tf, tasks=tf.tasks[tasks], starts=tf.starts[tasks])
    return tf


def slice_bounds(n_tasks: int, slices: int) -> list[slice]:
    """``slices`` contiguous task ranges covering ``range(n_tasks)`` (task-major order)."""
    k = min(slices, n_tasks)
    edges = [round(i * n_tasks / k) for i in range(k + 1)]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]


def check_spec(spec: SweepSpec) -> None:
    """Every setting of the spec checked before any cell runs: model kinds and fit fields,
    learner and reward fields, task files (parsed), grids.

    Raises:
      JaxlrlError: the first bad entry, naming the spec file, the line of its table and the
        field.
    """
    from jaxlrl.pipeline.config import learner_config, reward_config

    for i, d in enumerate(spec.axes["data"]):
        try:
            data_source(d)
        except JaxlrlError as err:
            field = (err.field or "data").removeprefix("data.")
            raise spec.error(err.message, "data", i, field) from None
    for i, m in enumerate(spec.axes["model"]):
        try:
            fit_config(m)
        except JaxlrlError as err:
            raise spec.error(err.message, "model", i, "kind") from None
    for axis, make in (("learner", learner_config), ("reward", reward_config)):
        for i, e in enumerate(spec.axes[axis]):
            try:
                make({k: v for k, v in e.items() if k != "name"})
            except JaxlrlError as err:
                raise spec.error(err.message, axis, i, err.field or axis) from None
    seen = set()
    for cell in spec.cells:
        key = (cell.tasks["name"], json.dumps(cell.learner, sort_keys=True))
        if key in seen:
            continue
        seen.add(key)
        i = next(j for j, e in enumerate(spec.axes["tasks"]) if e["name"] == cell.tasks["name"])
        try:
            n = cell_task_count(cell)
            reachable = cell.tasks.get("sample", {}).get("reachable", False)
            tf = None if reachable else cell_task_file(cell)  # a reachable one needs the fit
            learner_config(tf.learner if tf else cell.learner)
        except JaxlrlError as err:
            where = f" ({err})" if err.file else ""
            raise spec.error(err.message + where, "tasks", i, err.field or "file") from None
        if cell.slices > n:
            raise spec.error(
                f"{cell.slices} slices but the task file has {n} tasks",
                "tasks",
                i,
                "slices",
            )


def _resume_mode(path: Path, marker: str) -> dict:
    """``resume`` / ``overwrite`` flags that continue whatever an earlier attempt left in
    ``path``: its checkpoints (``marker`` present), or a fresh start over leftovers."""
    if (path / marker).exists():
        return {"resume": True, "overwrite": False}
    leftovers = path.is_dir() and any(p.name != ".lock" for p in path.iterdir())
    return {"resume": False, "overwrite": leftovers}


def run_fit(job: FitJob, out: Path) -> dict:
    """Fits ``job`` into ``out`` (continuing an interrupted fit there); returns ``fit.json``.

    A finished fit (``fit.json`` present) is read, not run again."""
    from jaxlrl import latent
    from jaxlrl import pipeline as P

    if (out / "fit.json").is_file():
        return json.loads((out / "fit.json").read_text())
    dataset = load_data(job.data)
    cfg = fit_config(job.model)
    m, _ = latent.choose_sparse(dataset.Y.shape[0], dataset.Y.shape[1], cfg)
    latent.check_memory(dataset.Y.shape[0], dataset.Y.shape[1], m, cfg)
    resume = out.is_dir()  # fit_run resumes from fit_state/, or starts an empty folder afresh
    return P.fit_run(dataset, cfg, out=out, resume=resume)


def _plan_kwargs(cell: Cell) -> dict:
    g = cell.grid
    kw: dict = {"seeds": cell.tasks.get("seeds"), "animate": False}
    if "shape" in g:
        kw["grid_shape"] = tuple(g["shape"])
    for key in ("max_move_step", "move_limit_rule"):
        if key in g:
            kw[key] = g[key]
    if "solver" in g:
        kw["solver"] = g["solver"]
    return kw


def run_plan(
    cell: Cell,
    model_dir: Path,
    out: Path,
    *,
    tasks: slice | None = None,
    episodes: int | None = None,
) -> dict:
    """Plans the cell's tasks (or the slice ``tasks`` of them) on the fit in ``model_dir``
    into the run folder ``out`` (continuing an interrupted plan there); returns its
    ``summary.json``. A finished plan is read, not run again. ``episodes``: a fixed budget
    of that many episodes in place of the cell's (a split plan's joint stop,
    :func:`merge_slices`)."""
    from jaxlrl import pipeline as P

    if (out / "summary.json").is_file():
        return json.loads((out / "summary.json").read_text())
    tf = cell_task_file(cell, tasks=tasks, model_dir=model_dir)
    if episodes is not None:
        tf = dataclasses.replace(
            tf, learner={**tf.learner, "budget": "fixed", "episodes": int(episodes)}
        )
    _, summary = P.plan_run(
        model_dir, tf, out=out, **_resume_mode(out, "config.json"), **_plan_kwargs(cell)
    )
    return summary


def _merge_config(cell: Cell, model, tf):
    """The :class:`~jaxlrl.pipeline.PlanConfig` and task file :func:`run_plan` uses for the
    whole cell (``plan_run``'s defaults, the cell's seeds)."""
    from jaxlrl.pipeline.config import plan_config

    kw = _plan_kwargs(cell)
    kw.pop("animate")
    return plan_config(tf, model=model.spec.model, **kw)


def _slice_run(d: Path):
    """``(learner batch, tasks, plan seconds)`` of the slice folder ``d``."""
    from jaxlrl import pipeline as P
    from jaxlrl.pipeline.policy import load_policy

    run = P.RunDir.open(d)
    n = len(run.read_config()[1].tasks)
    return load_policy(run), n, float(json.loads(run.summary_path.read_text())["plan_wall_s"])


def _merged_batch(slice_dirs: list[Path], n_tasks: int, out: Path):
    """The slices' learner batches concatenated in task order (task indices shifted), and
    the sum of their plan times."""
    from jaxlrl import rl

    batches, offset, wall = [], 0, 0.0
    for d in slice_dirs:
        b, n, w = _slice_run(d)
        batches.append(b._replace(task_index=np.asarray(b.task_index) + offset))
        offset += n
        wall += w
    if offset != n_tasks:
        raise JaxlrlError(f"the slices hold {offset} tasks, the cell has {n_tasks}", file=out)

    def field(f: str):
        if f == "eval_episodes":
            return np.asarray(batches[0].eval_episodes)
        return np.concatenate([np.asarray(getattr(b, f)) for b in batches])

    return rl.BatchResult(**{f: field(f) for f in rl.BatchResult._fields}), wall


def merge_slices(cell: Cell, model_dir: Path, slice_dirs: list[Path], out: Path) -> dict:
    """One run folder ``out`` from the cell's task slices: the slices' learners (each slice
    planned by :func:`run_plan` with the same seeds: learner ``(t, k)`` uses seed ``k``
    whichever slice holds task ``t``) concatenated in task order into one batch, and the
    outcomes, figures, exports, policy checkpoint and ``summary.json`` written by
    :func:`jaxlrl.pipeline.write_run`, as :func:`jaxlrl.pipeline.plan_run` writes them for
    the whole task file. The slices' plan times add up to ``plan_wall_s``; ``slices.json``
    lists the slice folders.

    Returns:
      The merged ``summary.json``.
    """
    from jaxlrl import pipeline as P
    from jaxlrl.pipeline.compare import compare_models
    from jaxlrl.pipeline.fitting import load_model_and_dataset
    from jaxlrl.pipeline.plan import plan_result, prepare_tasks
    from jaxlrl.pipeline.runs import preflight, write_run

    if (out / "summary.json").is_file():
        return json.loads((out / "summary.json").read_text())
    t0 = time.perf_counter()
    source = load_model_and_dataset(model_dir)
    model, dataset = source.model, source.dataset
    cfg, tf = _merge_config(cell, model, cell_task_file(cell, model_dir=model_dir))
    preflight(cfg, tf, dataset, model)
    grid = P.build_grid(model, dataset, cfg)
    prep = prepare_tasks(model, dataset, grid, tf, cfg)
    slice_dirs, extra_wall, stop = _joint_stop(cell, model_dir, slice_dirs, prep, out)
    merged, wall = _merged_batch(slice_dirs, len(tf.tasks), out)
    wall += extra_wall
    run_dir = P.RunDir.create(out, default_name="plan", **_resume_mode(out, "config.json"))
    run_dir.write_config(cfg, tf, model=source.path)
    result = plan_result(prep, merged, tf, dataset, grid, wall)
    compare = compare_models(source.path.parent, dataset, model, cfg.fit_config(), fit=False)
    extra = {"model_dir": str(source.path)}
    summary = write_run(
        run_dir, dataset, model, grid, result, cfg=cfg, extra=extra, animate=False, compare=compare
    )
    run_dir.write_json("slices.json", {"slices": [str(d) for d in slice_dirs], **stop})
    summary["wall_s"] = wall + time.perf_counter() - t0
    run_dir.write_summary(summary)
    return summary


def _joint_stop(cell: Cell, model_dir: Path, slice_dirs: list[Path], prep, out: Path):
    """The slice folders to merge, the plan seconds of slices planned again, and what
    ``slices.json`` records of the stop.

    Under the adaptive budget each slice stops at the first block where its own tasks have
    settled, while the whole plan stops at the first block where every task has (tasks
    other than those no move leaves the start of). Learners of different tasks never
    interact and an adaptive run that stops at episode ``E`` is the fixed run of ``E``
    episodes, so a slice that stopped before the whole plan would is planned again with a
    fixed budget of ``E`` episodes (into ``<slice>.to<E>``), starting from ``E`` = the
    latest slice's stop and going on block by block until the merged learners meet the
    stopping rule (or the cap): the merge equals the single-process plan's learners.
    """
    from jaxlrl import rl

    lc = prep.learner_config
    runs = [_slice_run(d) for d in slice_dirs]
    if prep.solver == "dp" or lc.budget != "adaptive":
        return slice_dirs, 0.0, {}
    parts = slice_bounds(cell_task_count(cell), cell.slices)
    stops = [int(np.shape(b.steps)[1]) for b, _, _ in runs]
    walls = [w for _, _, w in runs]
    stop, dirs, extra = max(stops), list(slice_dirs), 0.0  # extra: the replaced runs' seconds
    active = ~prep.idle
    while True:
        for k, d in enumerate(slice_dirs):
            if stops[k] != stop:
                dirs[k], extra = d.with_name(f"{d.name}.to{stop}"), extra + walls[k]
                summary = run_plan(cell, model_dir, dirs[k], tasks=parts[k], episodes=stop)
                stops[k], walls[k] = stop, float(summary["plan_wall_s"])
        merged, _ = _merged_batch(dirs, len(prep.compiled), out)
        done = rl.tasks_settled(merged.greedy_returns, merged.task_index, lc, merged.success)
        if done[active].all() or stop >= lc.episodes:
            replanned = [str(d) for d, s in zip(dirs, slice_dirs) if d != s]
            return dirs, extra, {"stop_episodes": stop, "replanned": replanned}
        stop += lc.eval_every


def _mean(values) -> float | None:
    vals = [float(v) for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def cell_metrics(summary: dict, fit: dict | None) -> dict:
    """The cell's row of numbers (:data:`METRICS`) from its ``summary.json`` and its fit's
    ``fit.json``: means over the tasks (``None`` where no task has the number)."""
    rows = summary.get("tasks", [])
    out = {k: _mean(r.get(k) for r in rows) for k in METRICS[:8]}
    out["n_tasks"] = len(rows)
    out["fit_objective"] = None if fit is None else fit.get("objective")
    out["fit_seconds"] = None if fit is None else fit.get("fit_seconds")
    out["plan_wall_s"] = summary.get("plan_wall_s")
    return out
