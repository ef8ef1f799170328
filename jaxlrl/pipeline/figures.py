"""A run's figures and animations (drawn by :mod:`jaxlrl.viz` in its one visual language),
named after the paper's figures:

* ``figures/fig2_3.png`` — GPLVM vs GPDM latent maps, 3 sequences and all sequences, with
  the continuity numbers (when the run holds the comparison models, :func:`compare_models`);
* ``figures/fig5.png`` — the GPDM map with its patterns and poses synthesised at grid points
  chosen to span the confident region;
* ``figures/fig6.png`` — the reachable punching area: fist positions of the confident grid
  states past ``z > 15`` (the task reading) as a 3-D surface beside the data's end-points;
* ``figures/fig7.png`` — one panel group per task: path on the confidence map, steps and
  return per episode;
* ``figures/punch_<task>.png`` and ``animations/punch_<task>.gif`` — each best punch at the
  capture's speed (:mod:`jaxlrl.pipeline.punch`), front and side views.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from jaxlrl import rl
from jaxlrl.errors import JaxlrlError
from jaxlrl.latent import LatentModel, predict
from jaxlrl.motion import Dataset, effector_index, fk_numpy
from jaxlrl.pipeline.coords import PAPER_READING, Reading, to_reading
from jaxlrl.pipeline.plan import PlanResult
from jaxlrl.pipeline.punch import PunchFrames
from jaxlrl.pipeline.rundir import RunDir
from jaxlrl.pipeline.space import LatentGrid, confidence_bound, grid_state
from jaxlrl.viz import latent as vlat
from jaxlrl.viz import motion as vmot
from jaxlrl.viz import plan as vplan
from jaxlrl.viz import rl as vrl
from jaxlrl.viz.style import confidence_norm, pattern_phrase

__all__ = [
    "FIG6_THRESHOLD",
    "FINE",
    "data_fist",
    "dispatch_fine_variance",
    "fig5_figure",
    "fig6_figure",
    "fig7_figure",
    "fine_variance",
    "reach_stats",
    "spread_states",
    "task_boxes",
    "write_figures",
    "write_latent_map",
]

#: The paper's Figure 6 threshold: forward reach ``z > 15`` in the task reading.
FIG6_THRESHOLD = 15.0
#: Confidence images are evaluated this many times finer than the planning grid per axis.
FINE = 4
#: Poses shown in Figure 5.
FIG5_POSES = 6


def task_boxes(task: rl.Task) -> list[tuple]:
    """``(lo, hi, kind)`` of a task's target (``"target"``) and obstacles (``"obstacle"``),
    in the task's reading; the target first so obstacles are drawn above it."""
    return [(task.target.lo, task.target.hi, "target")] + [
        (b.lo, b.hi, "obstacle") for b in task.obstacles
    ]


def _save(fig: Figure, path: Path, written: list[str], *, dpi: int = 100) -> None:
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    written.append(str(path))


def _fine_points(gx, gy, factor: int) -> tuple:
    gx, gy = np.asarray(gx), np.asarray(gy)
    fgx = np.linspace(gx[0], gx[-1], factor * (len(gx) - 1) + 1)
    fgy = np.linspace(gy[0], gy[-1], factor * (len(gy) - 1) + 1)
    return fgx, fgy, np.stack(np.meshgrid(fgx, fgy, indexing="ij"), -1).reshape(-1, 2)


def dispatch_fine_variance(model: LatentModel, gx, gy, factor: int = FINE) -> tuple:
    """:func:`fine_variance` with its prediction dispatched and not awaited: ``var`` is the
    JAX array being computed (``np.asarray`` waits), so the caller can draw meanwhile."""
    fgx, fgy, pts = _fine_points(gx, gy, factor)
    _, var = predict(model, np.asarray(pts, np.asarray(model.x).dtype))
    return fgx, fgy, var


def fine_variance(model: LatentModel, gx, gy, factor: int = FINE) -> tuple:
    """``(fgx, fgy, var [S'])``: the GP variance on a grid ``factor`` times finer over the
    same extent as ``(gx, gy)`` (state order ``ix * ny + iy``), for smooth images."""
    fgx, fgy, var = dispatch_fine_variance(model, gx, gy, factor)
    return fgx, fgy, np.asarray(var, np.float64).reshape(-1)


def _awaited(fine: tuple) -> tuple:
    fgx, fgy, var = fine
    return fgx, fgy, np.asarray(var, np.float64).reshape(-1)


def data_fist(dataset: Dataset, reading: Reading, data_joints=None) -> np.ndarray:
    """``[N, 3]`` the left fist of every training frame in ``reading``.

    Args:
      dataset: the training data.
      reading: the task reading.
      data_joints: ``[N, J, 3]`` the body-frame joints of ``dataset.Y``
        (``fk_numpy(dataset.skeleton, dataset.Y)``) when the caller has them; ``None``:
        computed here.
    """
    if data_joints is None:
        data_joints = fk_numpy(dataset.skeleton, dataset.Y)
    joints = np.asarray(data_joints)
    if joints.shape[:1] != (dataset.n_frames,) or joints.ndim != 3:
        raise JaxlrlError(
            f"data_joints must be [N={dataset.n_frames}, J, 3] joints of the dataset's frames, "
            f"got shape {joints.shape}",
            field="data_joints",
        )
    eff = effector_index(dataset.skeleton, "left_fist")
    return _in_reading(joints, reading, dataset.skeleton.length_unit)[:, eff]


def _labels(dataset: Dataset) -> dict:
    return {
        "patterns": vlat.sequence_labels(dataset, "pattern"),
        "hands": vlat.sequence_labels(dataset, "hand", "left"),
    }


def write_latent_map(
    path: Path, model: LatentModel, dataset: Dataset, var_grid: tuple | None, title: str
) -> str:
    """The latent trajectories (patterns coloured) over the confidence of ``var_grid = (gx,
    gy, var [S])`` (drawn finer when the model is 2-D)."""
    if var_grid is not None:
        var_grid = fine_variance(model, var_grid[0], var_grid[1])
    fig = vlat.plot_latent_map(
        np.asarray(model.x),
        np.asarray(dataset.seq_starts),
        var_grid=var_grid,
        title=title,
        **_labels(dataset),
    )
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return str(path)


def _in_reading(joints: np.ndarray, reading: Reading, unit: float) -> np.ndarray:
    """``[N, J, 3]`` body-frame joints (data units) in a reading."""
    joints = np.asarray(joints, np.float64)
    return to_reading(joints, joints[:, 0], reading, unit)


def reach_stats(
    dataset: Dataset,
    model: LatentModel,
    grid: LatentGrid,
    reading: Reading = PAPER_READING,
    *,
    data_joints=None,
) -> dict:
    """The numbers behind Figure 6: confident grid states whose fist is past
    ``z > FIG6_THRESHOLD`` in ``reading``, and the training frames and sequence end-points
    past it (``data_joints``: the dataset's FK when the caller has it, :func:`data_fist`)."""
    unit = dataset.skeleton.length_unit
    eff = effector_index(dataset.skeleton, "left_fist")
    fist = _in_reading(np.asarray(grid.joints), reading, unit)[:, eff]
    confident = np.asarray(grid.variance) <= confidence_bound(grid, model.x)
    data = data_fist(dataset, reading, data_joints)
    ends = _data_end_points(data, np.asarray(dataset.seq_starts))
    past = fist[:, 2] > FIG6_THRESHOLD
    return {
        "threshold_z": FIG6_THRESHOLD,
        **reading.to_dict(),
        "grid_states": int(fist.shape[0]),
        "confident_states": int(confident.sum()),
        "confident_states_past": int((confident & past).sum()),
        "data_frames": int(data.shape[0]),
        "data_frames_past": int((data[:, 2] > FIG6_THRESHOLD).sum()),
        "data_end_points_past": int((ends[:, 2] > FIG6_THRESHOLD).sum()),
        "data_end_points": int(ends.shape[0]),
    }


def _data_end_points(fist: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """The fist at each sequence's farthest forward reach (``[P, 3]``)."""
    ends = np.r_[starts[1:], len(fist)]
    return np.stack([fist[s + int(np.argmax(fist[s:e, 2]))] for s, e in zip(starts, ends)])


def fig6_figure(
    dataset: Dataset,
    model: LatentModel,
    grid: LatentGrid,
    *,
    reading: Reading = PAPER_READING,
    tasks: tuple = (),
    data_joints=None,
) -> Figure:
    """The paper's Figure 6: the fist positions of the confident grid states past ``z > 15``
    in ``reading`` as a 3-D surface beside the data's end-points, with the tasks' boxes
    (``data_joints``: the dataset's FK when the caller has it, :func:`data_fist`)."""
    unit = dataset.skeleton.length_unit
    eff = effector_index(dataset.skeleton, "left_fist")
    nx, ny = (len(a) for a in grid.axes)
    fist = _in_reading(np.asarray(grid.joints), reading, unit)[:, eff]
    var = np.asarray(grid.variance)
    keep = (var <= confidence_bound(grid, model.x)) & (fist[:, 2] > FIG6_THRESHOLD)
    data = data_fist(dataset, reading, data_joints)
    ends = _data_end_points(data, np.asarray(dataset.seq_starts))
    boxes = []
    for task in tasks:
        boxes += [(lo, hi, kind, f"({task.name}) {kind}") for lo, hi, kind in task_boxes(task)]
    fig = vplan.plot_reach(
        fist.reshape(nx, ny, 3),
        var.reshape(nx, ny),
        keep.reshape(nx, ny),
        threshold=FIG6_THRESHOLD,
        units=reading.name,
        data_ends=ends,
        data_fist=data,
        boxes=_distinct_boxes(boxes),
    )
    return fig


def _distinct_boxes(boxes: list) -> list:
    """Drops a box equal to one already listed as the same kind (the paper's (b) target is
    (a)'s obstacle: drawn once each, the obstacle hatched above)."""
    out, seen = [], set()
    for lo, hi, kind, label in boxes:
        key = (tuple(np.round(lo, 6)), tuple(np.round(hi, 6)), kind)
        if key not in seen:
            seen.add(key)
            out.append((lo, hi, kind, label))
    return out


def spread_states(joints: np.ndarray, candidates: np.ndarray, start: int, k: int) -> np.ndarray:
    """``k`` of the ``candidates`` (state ids) spanning the poses they offer: ``start`` (or
    the first candidate when ``start`` is not one), then each next the candidate farthest
    (RMS joint distance, the minimum over those already chosen) from the chosen ones.

    Args:
      joints: ``[S, J, 3]`` joint positions per state.
      candidates: ``[C]`` state ids to choose from.
      start: the first state.
      k: how many (at most ``C``).

    Returns:
      ``[min(k, C)]`` state ids in the order chosen.
    """
    flat = np.asarray(joints, np.float64).reshape(len(joints), -1)
    cand = np.asarray(candidates, np.int64)
    chosen = [int(start) if int(start) in set(cand.tolist()) else int(cand[0])]
    d = np.full(cand.size, np.inf)
    while len(chosen) < min(k, cand.size):
        d = np.minimum(d, np.sqrt(np.mean((flat[cand] - flat[chosen[-1]]) ** 2, -1)))
        chosen.append(int(cand[int(np.argmax(d))]))
    return np.asarray(chosen)


def _fig5_states(grid: LatentGrid, model: LatentModel, start: int, k: int) -> np.ndarray:
    """:func:`spread_states` over the confident grid states, ordered by latent x₁."""
    conf = np.flatnonzero(np.asarray(grid.variance) <= confidence_bound(grid, model.x))
    if conf.size == 0:
        conf = np.argsort(np.asarray(grid.variance))[: max(k, 1)]
    chosen = spread_states(np.asarray(grid.joints), conf, start, k)
    return chosen[np.argsort(np.asarray(grid.points)[chosen, 0])]


def fig5_figure(
    dataset: Dataset,
    model: LatentModel,
    grid: LatentGrid,
    *,
    reading: Reading = PAPER_READING,
    start: int | None = None,
    fine: tuple | None = None,
) -> Figure:
    """The paper's Figure 5: the latent map with its patterns and poses synthesised at
    confident grid points spanning the space (from the ``start`` state, default the guard
    frame's, each next the farthest in pose space from those chosen)."""
    if start is None:
        start = grid_state(grid, np.asarray(model.x)[dataset.guard_frame])
    if fine is None:
        fine = fine_variance(model, *grid.axes)
    states = _fig5_states(grid, model, start, FIG5_POSES)
    unit = dataset.skeleton.length_unit
    joints = _in_reading(np.asarray(grid.joints)[states], reading, unit)
    eff = effector_index(dataset.skeleton, "left_fist")
    caps = [f"fist z {j[eff, 2]:.0f}, y {j[eff, 1]:.0f}" for j in joints]
    fig = vlat.plot_latent_poses(
        np.asarray(model.x),
        np.asarray(dataset.seq_starts),
        fine,
        np.asarray(grid.points)[states],
        joints,
        dataset.skeleton.parents,
        dataset.skeleton.joint_names,
        title=f"{model.spec.model} latent space: "
        f"{pattern_phrase(vlat.sequence_labels(dataset, 'pattern'))}, and poses synthesised "
        "at confident grid points chosen to span the space (farthest apart in pose space)",
        units=reading.name,
        point_labels=caps,
        **_labels(dataset),
    )
    return fig


def _return_limits(result: PlanResult, t: int) -> tuple[float, float]:
    """The feasible range of an episode's return: no more than the target reward (every
    other reward is <= 0), no less than ``max_steps`` of the worst state reward plus the
    obstacle penalty."""
    rc, lc = result.reward_config, result.learner_config
    worst = float(np.min(np.asarray(result.compiled[t].reward)))
    lo = min(0.0, worst) * lc.max_steps - float(rc.obstacle_penalty)
    return lo, float(rc.target_reward)


def fig7_figure(grid: LatentGrid, result: PlanResult, fine: tuple) -> Figure:
    """The paper's Figure 7: per task the best path on the confidence map (``fine``:
    :func:`fine_variance`), steps and return per episode over seeds."""
    gx, gy = (np.asarray(a) for a in grid.axes)
    var = np.asarray(grid.variance)
    b = result.batch
    seeds = len(b.task_index) // len(result.tasks)
    steps, rets = np.asarray(b.steps, float), np.asarray(b.returns, float)
    panels = []
    for t, (task, o) in enumerate(zip(result.tasks, result.outcomes)):
        idx = np.arange(t * seeds, (t + 1) * seeds)
        ta = result.compiled[t]
        moves = "-" if o.path_length is None else str(o.path_length)
        panels.append(
            {
                "title": f"({task.name}) success {o.success_rate:.0%} of {seeds} seeds, "
                f"{moves} moves"
                if steps.shape[1] > 1
                else f"({task.name}) exact optimum (value iteration), {moves} moves",
                "gx": gx,
                "gy": gy,
                "variance": var,
                "path": o.path,
                "target": np.asarray(ta.target),
                "obstacle": np.asarray(ta.obstacle),
                "steps": steps[idx],
                "returns": rets[idx],
                "best": int(o.best - idx[0]),
                "step_limits": (0.0, float(result.learner_config.max_steps)),
                "return_limits": _return_limits(result, t),
            }
        )
    # one "episode" is the exact optimum of value iteration (``--solver dp``): no curves
    return vrl.plot_task_panels(
        panels, fine=fine, norm=confidence_norm(fine[2]), curves=steps.shape[1] > 1
    )


def _punches(run, dataset, result, punches, reading, written, animate) -> None:
    sk = dataset.skeleton
    eff = effector_index(sk, "left_fist")
    anim = run.animations_dir
    if animate:
        anim.mkdir(exist_ok=True)
    for task, frames in zip(result.tasks, punches):
        joints = _in_reading(frames.joints, reading, sk.length_unit)
        boxes = task_boxes(task)
        seconds = len(joints) / frames.fps
        fig = vmot.plot_punch_strip(
            joints,
            sk.parents,
            sk.joint_names,
            boxes=boxes,
            hold=frames.hold,
            units=reading.name,
            title=f"task {task.name}: planned punch, {len(joints)} frames at {frames.fps:g} fps "
            f"({seconds:.1f} s)",
        )
        _save(fig, run.figures_dir / f"punch_{task.name}.png", written)
        if animate:
            path = anim / f"punch_{task.name}.gif"
            vmot.animate_punch(
                joints,
                sk.parents,
                sk.joint_names,
                path,
                effector=eff,
                boxes=boxes,
                fps=frames.fps,
                title=f"task {task.name}",
                units=reading.name,
            )
            written.append(str(path))


def write_figures(
    run: RunDir,
    dataset: Dataset,
    model: LatentModel,
    grid: LatentGrid,
    result: PlanResult | None,
    *,
    punches: tuple[PunchFrames, ...] = (),
    compare: dict | Callable[[], dict] | None = None,
    animate: bool = True,
    data_joints=None,
) -> list[str]:
    """The paper's figures 2/3, 5, 6 and 7, punch strips and GIFs into ``run``.

    The GP prediction behind this model's finer confidence image is dispatched first and
    computed by JAX while Figure 6, the punch strips and GIFs are drawn; Figure 2/3 is drawn
    last (its models may still be fitting in a background thread: ``compare`` a callable
    that waits for them). The paths come back in the same order whatever was drawn first:
    ``fig2_3``, ``fig5``, ``fig6``, ``fig7``, then each task's strip and GIF.

    Args:
      run: the run folder.
      dataset, model, grid: the run's data, latent model and planning grid.
      result: the plan (``None``: only the latent-space figures).
      punches: each task's frames at the capture's speed (:func:`~jaxlrl.pipeline.punch.
        plan_punches`), for the strips and GIFs.
      compare: the Figure 2/3 models (:func:`compare_models`), or a callable returning
        them; ``None``: no ``fig2_3.png``.
      animate: write the GIFs.
      data_joints: ``[N, J, 3]`` body-frame FK of ``dataset.Y`` when the caller has it
        (``None``: computed once here).

    Returns:
      The paths written.
    """
    figs = run.figures_dir
    figs.mkdir(parents=True, exist_ok=True)
    reading = result.task_file.reading if result is not None else PAPER_READING
    gx, gy = (np.asarray(a) for a in grid.axes)
    fine = dispatch_fine_variance(model, gx, gy)
    if data_joints is None:
        data_joints = fk_numpy(dataset.skeleton, dataset.Y)
    tasks = result.tasks if result is not None else ()
    fig6: list[str] = []
    fig = fig6_figure(dataset, model, grid, reading=reading, tasks=tasks, data_joints=data_joints)
    _save(fig, figs / "fig6.png", fig6)
    later: list[str] = []
    if result is not None:
        _punches(run, dataset, result, punches, reading, later, animate)
    fine = _awaited(fine)
    start = int(result.start_states[0]) if result is not None else None
    fig5: list[str] = []
    fig = fig5_figure(dataset, model, grid, reading=reading, start=start, fine=fine)
    _save(fig, figs / "fig5.png", fig5)
    fig7: list[str] = []
    if result is not None:
        _save(fig7_figure(grid, result, fine), figs / "fig7.png", fig7)
    fig2_3 = _fig2_3(figs / "fig2_3.png", compare() if callable(compare) else compare)
    return fig2_3 + fig5 + fig6 + fig7 + later


def _fig2_3(path: Path, compare: dict | None) -> list[str]:
    """``fig2_3.png`` when ``compare`` holds both kinds (the comparison), else nothing."""
    from jaxlrl.pipeline.compare import dispatch_var_grids, draw_fig2_3

    if len({kind for _, kind in compare or {}}) < 2:
        return []
    written: list[str] = []
    _save(draw_fig2_3(compare, dispatch_var_grids(compare)), path, written)
    return written
