"""Sampled targets: boxes around effector positions the planner can reach, for studies of
many tasks (the generality benchmark, a sweep's ``sample`` tasks).

:func:`sample_tasks` draws grid states that are confident (grid variance at most the
:data:`~jaxlrl.pipeline.config.CONFIDENT_QUANTILE` of the variance at the training data,
:func:`~jaxlrl.pipeline.space.confidence_reference`) and reachable from the start in the
move graph the plan itself uses (the grid MDP with the run's move limit,
``PlanConfig.max_move_step``: the MDP of :func:`~jaxlrl.pipeline.plan.prepare_tasks`), and
puts a box of the given size around each state's effector position (the task file's
reading). A fraction of them get one obstacle cube between the start and the target.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from jaxlrl import rl
from jaxlrl.errors import JaxlrlError
from jaxlrl.latent import LatentModel
from jaxlrl.motion import Dataset
from jaxlrl.pipeline.config import PlanConfig, paper_task_file
from jaxlrl.pipeline.metrics import DataKinematics
from jaxlrl.pipeline.plan import prepare_tasks
from jaxlrl.pipeline.space import LatentGrid, confidence_bound

__all__ = ["PAPER_BOX_SIZE", "obstacle_flags", "reachable_pool", "sample_tasks"]

#: The paper's box size (task (a)'s target, inches): the default size of a sampled box.
PAPER_BOX_SIZE: tuple[float, float, float] = (4.0, 3.0, 5.0)


def obstacle_flags(n: int, fraction: float) -> list[bool]:
    """Which of ``n`` sampled tasks get an obstacle: spread evenly, ``floor(n * fraction)``
    of them (``0.5``: every second one, starting with the second)."""
    return [math.floor((i + 1) * fraction) > math.floor(i * fraction) for i in range(n)]


def reachable_pool(
    model: LatentModel,
    dataset: Dataset,
    grid: LatentGrid,
    cfg: PlanConfig,
    *,
    kinematics: DataKinematics | None = None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """The plan's own move graph from its guard start (the paper's reading, left fist).

    Returns:
      ``(pool, effector [S, 3], start)``: the confident grid states the start reaches
      (itself excluded) in the MDP :func:`~jaxlrl.pipeline.plan.prepare_tasks` builds for
      ``cfg`` (its move limit applied), every state's effector position in the task file's
      reading, and the start state.
    """
    tf = paper_task_file()
    one = dataclasses.replace(tf, tasks=tf.tasks[:1], starts=tf.starts[:1])
    prep = prepare_tasks(model, dataset, grid, one, cfg, kinematics=kinematics)
    start = int(prep.starts[0])
    ref = confidence_bound(grid, model.x)
    dist = np.asarray(rl.move_counts(prep.mdp.next_state, start))
    pool = np.flatnonzero((dist > 0) & (np.asarray(grid.variance) <= ref))
    return pool, np.asarray(prep.mdp.effector), start


def sample_tasks(
    model: LatentModel,
    dataset: Dataset,
    grid: LatentGrid,
    cfg: PlanConfig,
    *,
    n: int,
    seed: int | np.random.Generator = 0,
    size=PAPER_BOX_SIZE,
    obstacles: float = 0.5,
    prefix: str = "s",
    kinematics: DataKinematics | None = None,
) -> list[dict]:
    """``n`` task tables (a task file's ``[[task]]`` entries, the paper's reading: inches
    from the pelvis) whose boxes of ``size`` are centred on the effector positions of
    states of :func:`reachable_pool`, drawn with ``numpy.random.default_rng(seed)`` (or the
    generator given) among the states farther from the start than the box's diagonal
    (when fewer than ``n`` are: among every state whose box leaves the start's effector
    position outside, with replacement). The tasks
    :func:`obstacle_flags` picks get an obstacle cube (a quarter of the start–target
    distance wide) 60 % of the way from the start's effector position to the target's.

    Raises:
      JaxlrlError: a bad count, size or fraction (named), or no confident state reachable.
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise JaxlrlError(f"expected an integer >= 1, got {n!r:.80}", field="n")
    half = np.asarray(size, dtype=np.float64) / 2
    if half.shape != (3,) or not (np.isfinite(half).all() and (half > 0).all()):
        raise JaxlrlError(f"expected 3 sizes > 0, got {size!r:.80}", field="size")
    if not (isinstance(obstacles, (int, float)) and 0.0 <= obstacles <= 1.0):
        raise JaxlrlError(
            f"expected a fraction in [0, 1], got {obstacles!r:.80}", field="obstacles"
        )
    pool, eff, start = reachable_pool(model, dataset, grid, cfg, kinematics=kinematics)
    if pool.size == 0:
        raise JaxlrlError("no confident grid state is reachable from the start", field="sample")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    p0 = eff[start]
    # a box around the start's own effector position is no task: the plan refuses it
    pool = pool[(np.abs(eff[pool] - p0) > half).any(axis=1)]
    if pool.size == 0:
        raise JaxlrlError(
            "every confident grid state the start reaches is within a box's size of the "
            "start's effector position",
            field="sample",
        )
    far = pool[np.linalg.norm(eff[pool] - p0, axis=1) > np.linalg.norm(2 * half)]
    pick = rng.choice(far if far.size >= n else pool, size=n, replace=far.size < n)
    tasks = []
    for i, (s, blocked) in enumerate(zip(pick, obstacle_flags(n, obstacles))):
        c = eff[s]
        t = {
            "name": f"{prefix}{i:02d}",
            "target": {"min": (c - half).tolist(), "max": (c + half).tolist()},
        }
        if blocked:
            mid = p0 + 0.6 * (c - p0)
            w = 0.125 * np.linalg.norm(c - p0)
            t["obstacles"] = [{"min": (mid - w).tolist(), "max": (mid + w).tolist()}]
        tasks.append(t)
    return tasks
