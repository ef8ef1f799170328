"""A run's figures and animations (drawn by :mod:`jaxlrl.viz`): latent map, reach, the
Figure-7 path panels, learning curves, punch strips and GIFs.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from jaxlrl import rl
from jaxlrl.latent import LatentModel
from jaxlrl.motion import Dataset, effector_index, fk_numpy
from jaxlrl.pipeline.plan import PlanResult
from jaxlrl.pipeline.rundir import RunDir
from jaxlrl.pipeline.space import LatentGrid
from jaxlrl.viz import latent as vlat
from jaxlrl.viz import motion as vmot
from jaxlrl.viz import plan as vplan
from jaxlrl.viz import rl as vrl

__all__ = ["task_boxes", "write_figures", "write_latent_map"]


def task_boxes(task: rl.Task) -> list[tuple]:
    """``(lo, hi, colour)`` of a task's target (green) and obstacles (red), for drawing."""
    return [(task.target.lo, task.target.hi, "tab:green")] + [
        (b.lo, b.hi, "tab:red") for b in task.obstacles
    ]


def _save(fig: Figure, path: Path, written: list[str], *, dpi: int = 90) -> None:
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    written.append(str(path))


def write_latent_map(
    path: Path, model: LatentModel, dataset: Dataset, var_grid: tuple | None, title: str
) -> str:
    """The latent trajectories (patterns coloured) over ``var_grid = (gx, gy, var [S])``."""
    fig = vlat.plot_latent_map(
        np.asarray(model.x),
        np.asarray(dataset.seq_starts),
        groups=vlat.pattern_groups(dataset),
        var_grid=var_grid,
        title=title,
    )
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return str(path)


def _reach(
    figs: Path, dataset: Dataset, grid: LatentGrid, result: PlanResult | None, written: list[str]
) -> None:
    fist_data = np.asarray(fk_numpy(dataset.skeleton, dataset.Y))[
        :, effector_index(dataset.skeleton, "left_fist")
    ]
    boxes = []
    for task in result.tasks if result is not None else ():
        boxes += [
            (b[0], b[1], b[2], f"{task.name} {'target' if k == 0 else 'obstacle'}")
            for k, b in enumerate(task_boxes(task))
        ]
    _save(
        vplan.plot_reach(
            np.asarray(grid.fist),
            np.asarray(grid.variance),
            boxes=boxes,
            data_fist=fist_data,
            forward_min=float(np.quantile(fist_data[:, 2], 0.5)),
        ),
        figs / "reach.png",
        written,
    )


def _paths_and_curves(figs: Path, grid: LatentGrid, result: PlanResult, written: list[str]) -> None:
    gx, gy = (np.asarray(a) for a in grid.axes)
    var = np.asarray(grid.variance)
    T = len(result.tasks)
    ncol = min(T, 4)
    nrow = -(-T // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5 * ncol, 4.2 * nrow), squeeze=False)
    for t, (task, o) in enumerate(zip(result.tasks, result.outcomes)):
        ta = result.compiled[t]
        vrl.plot_greedy_path(
            gx,
            gy,
            var,
            o.path,
            target=np.asarray(ta.target),
            obstacle=np.asarray(ta.obstacle),
            ax=axes.flat[t],
            title=f"({task.name}) success {o.success_rate:.0%}, {len(o.path) - 1} moves",
        )
    for ax in list(axes.flat)[T:]:
        ax.set_visible(False)
    fig.tight_layout()
    _save(fig, figs / "paths.png", written)
    b = result.batch
    fig = vrl.plot_learning_curves(
        b.steps, b.returns, groups=b.task_index, labels=[t.name for t in result.tasks]
    )
    _save(fig, figs / "curves.png", written)


def _hold(poses: np.ndarray, n: int = 4) -> np.ndarray:
    """Repeats the last pose so the strike is visible at the end of a GIF loop."""
    return np.concatenate([poses, np.repeat(poses[-1:], n, axis=0)])


def _punches(run: RunDir, dataset: Dataset, result: PlanResult, written: list[str]) -> None:
    anim = run.animations_dir
    anim.mkdir(exist_ok=True)
    for task, o in zip(result.tasks, result.outcomes):
        boxes = task_boxes(task)
        fig = vmot.plot_stick_figures(
            dataset.skeleton,
            o.poses,
            n=min(8, len(o.poses)),
            boxes=boxes,
            title=f"task {task.name}: planned punch",
        )
        _save(fig, run.figures_dir / f"punch_{task.name}.png", written)
        path = anim / f"punch_{task.name}.gif"
        vmot.animate_stick(
            dataset.skeleton, _hold(o.poses), path, boxes=boxes, fps=10.0, title=f"task {task.name}"
        )
        written.append(str(path))


def write_figures(
    run: RunDir,
    dataset: Dataset,
    model: LatentModel,
    grid: LatentGrid,
    result: PlanResult | None,
    *,
    animate: bool = True,
) -> list[str]:
    """Latent map, reach, Figure-7 panels, curves, punch strips and GIFs into ``run``.

    Returns:
      The paths written.
    """
    figs = run.figures_dir
    figs.mkdir(parents=True, exist_ok=True)
    written: list[str] = []
    gx, gy = (np.asarray(a) for a in grid.axes)
    fig = vlat.plot_latent_map(
        np.asarray(model.x),
        np.asarray(dataset.seq_starts),
        groups=vlat.pattern_groups(dataset),
        var_grid=(gx, gy, np.asarray(grid.variance)),
        title=f"{model.spec.model} latent space (patterns coloured)",
    )
    _save(fig, figs / "latent_map.png", written)
    _reach(figs, dataset, grid, result, written)
    if result is None:
        return written
    _paths_and_curves(figs, grid, result, written)
    if animate:
        _punches(run, dataset, result, written)
    return written
