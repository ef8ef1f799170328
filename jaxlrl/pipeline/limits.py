"""Input limits and the resource plan every planning run passes before any work.

The limits (README, "Input limits") keep what a user can type from exhausting memory or
Python's recursion limit; past each one the run stops at once with a one-line
:class:`~jaxlrl.errors.JaxlrlError` naming the value, the limit and what to change.

:func:`plan_resources` estimates the peak memory of a plan from its sizes alone (tasks ×
seeds × grid states × actions, the greedy path length, episodes) and
:func:`check_plan_resources` refuses a run whose estimate exceeds the memory available
(``MemAvailable`` of ``/proc/meminfo``, else ``os.sysconf``) before the run folder is made.
:func:`fit_restart_resources` / :func:`check_fit_restarts` do the same for the loop states
of a fit's ``--restarts`` (every restart's parameters, optimiser history and objective
trace live at once); the GP matrices of one restart are :func:`jaxlrl.latent.check_memory`'s.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from jaxlrl.errors import JaxlrlError

__all__ = [
    "MAX_FIGURE_TASKS",
    "MAX_GRID_SIDE",
    "MAX_GRID_STATES",
    "MAX_PATH_LEN",
    "MAX_SEEDS",
    "MAX_TASKS",
    "FitRestartResources",
    "PlanResources",
    "check_finite_in",
    "check_fit_restarts",
    "check_grid_shape",
    "check_plan_resources",
    "fit_restart_resources",
    "memory_available",
    "plan_resources",
    "restarts_of",
]

#: Most cells along one side of the latent grid (``--grid NX NY``).
MAX_GRID_SIDE = 4096
#: Most grid states ``NX × NY``.
MAX_GRID_STATES = 1_000_000
#: Most learners per task (``seeds``).
MAX_SEEDS = 100_000
#: Most tasks in one task file.
MAX_TASKS = 10_000
#: Tasks drawn one panel (strip, GIF) each; past it the first ones are drawn and a summary
#: figure covers every task (``figures/task_summary.png``).
MAX_FIGURE_TASKS = 16
#: Longest greedy path a learner records (``[learner] path_len``).
MAX_PATH_LEN = 1_000_000
#: The estimate covers the learner state this many times (XLA's working copies of the
#: batch state inside the compiled block and the host copy of the result).
WORKING_COPIES = 3


def check_grid_shape(shape: Any, *, field: str = "--grid") -> tuple[int, int]:
    """Two integer grid sizes, each in ``[2, MAX_GRID_SIDE]``, ``NX × NY <= MAX_GRID_STATES``."""
    try:
        nx, ny = (int(n) for n in shape)
    except (TypeError, ValueError):
        raise JaxlrlError(f"expected two grid sizes, got {shape!r}", field=field) from None
    for n in (nx, ny):
        if not 2 <= n <= MAX_GRID_SIDE:
            raise JaxlrlError(
                f"grid size {n} is outside [2, {MAX_GRID_SIDE}]; choose a smaller grid",
                field=field,
            )
    if nx * ny > MAX_GRID_STATES:
        raise JaxlrlError(
            f"grid {nx} x {ny} has {nx * ny} states, more than {MAX_GRID_STATES}; "
            "choose a smaller grid",
            field=field,
        )
    return nx, ny


def check_finite_in(
    settings: Mapping[str, Any], dtype: str, *, what: str, file: str | None = None
) -> None:
    """Every number of ``settings`` must be finite once cast to ``dtype`` (``1e308`` is a
    finite float64 but ``inf`` in float32, where rewards and Q-values live).

    Raises:
      JaxlrlError: naming the field, the value and the dtype.
    """
    info = np.finfo(np.dtype(dtype))
    for key, v in settings.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            continue
        if not math.isfinite(float(v)) or abs(float(v)) > float(info.max):
            raise JaxlrlError(
                f"{v!r} is not a finite {dtype} (largest {float(info.max):.3g})",
                file=file,
                field=f"{what}.{key}",
            )


def memory_available() -> int:
    """Bytes of memory available to a new allocation: ``MemAvailable`` of
    ``/proc/meminfo`` (Linux), else free pages × page size (``os.sysconf``)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 2**63 - 1


@dataclasses.dataclass(frozen=True)
class PlanResources:
    """The sizes of a plan and its estimated peak memory (bytes).

    Attributes:
      tasks, seeds, states, actions: ``T``, ``K``, ``S``, ``A`` (``B = T × K`` learners).
      path_len: greedy path length ``L`` recorded per learner.
      learner_bytes: Q-tables, traces, paths and curves of all ``B`` learners.
      grid_bytes: grid points, variances, poses and FK joints (``S`` states).
      total_bytes: the estimate checked against the memory available.
    """

    tasks: int
    seeds: int
    states: int
    actions: int
    path_len: int
    learner_bytes: int
    grid_bytes: int
    total_bytes: int

    @property
    def learners(self) -> int:
        return self.tasks * self.seeds


def plan_resources(
    *,
    tasks: int,
    seeds: int,
    grid_shape: tuple[int, int],
    learner,
    channels: int,
    joints: int,
    frames: int,
) -> PlanResources:
    """Estimated peak memory of a plan, from its sizes alone.

    Args:
      tasks, seeds: ``T`` and ``K``.
      grid_shape: ``(nx, ny)``.
      learner: the :class:`jaxlrl.rl.LearnerConfig` of the run.
      channels, joints, frames: the data's ``D``, ``J`` and ``N`` (grid poses ``[S, D]``,
        FK joints ``[S, J, 3]``, the GP cross-kernel ``[S, N]``).
    """
    from jaxlrl.rl import ACTIONS

    b = int(tasks) * int(seeds)
    s = int(grid_shape[0]) * int(grid_shape[1])
    a = len(ACTIONS)
    item = np.dtype(learner.dtype).itemsize
    trace = s * a * item if learner.impl == "dense" else learner.sparse_len * (4 + 4 + item)
    curves = (learner.episodes + learner.episodes // learner.eval_every + 2) * 4
    per_learner = s * a * item + trace + learner.greedy_len * 4 + curves + 64
    # rewards, flags and optimum of each task ([S] arrays), and value iteration's
    # Q [S, A] per task in float64 (the optimum every task is scored against)
    per_task = s * (6 * 4) + WORKING_COPIES * s * a * 8
    learner_bytes = WORKING_COPIES * b * per_learner + int(tasks) * per_task
    # points, variance, poses, FK joints and the GP cross-kernel [S, N] of the grid, with
    # the predictive temporaries (working copies) of the same sizes
    grid_bytes = WORKING_COPIES * s * 8 * (2 + 1 + channels + 3 * joints + frames) + s * a * 4
    return PlanResources(
        tasks=int(tasks),
        seeds=int(seeds),
        states=s,
        actions=a,
        path_len=int(learner.greedy_len),
        learner_bytes=int(learner_bytes),
        grid_bytes=int(grid_bytes),
        total_bytes=int(learner_bytes + grid_bytes),
    )


def _gib(n: int) -> str:
    return f"{n / 2**30:.2f} GiB" if n >= 2**28 else f"{n / 2**20:.1f} MiB"


def check_plan_resources(
    res: PlanResources, *, available: int | None = None, file: str | None = None
) -> PlanResources:
    """Refuses a plan past the size limits or whose estimate exceeds the memory available.

    Raises:
      JaxlrlError: naming the sizes, the memory needed and available, and what to change.
    """
    if res.seeds > MAX_SEEDS:
        raise JaxlrlError(
            f"{res.seeds} seeds per task is more than {MAX_SEEDS}; use fewer seeds",
            file=file,
            field="seeds",
        )
    if res.tasks > MAX_TASKS:
        raise JaxlrlError(
            f"{res.tasks} tasks is more than {MAX_TASKS}; split the task file",
            file=file,
            field="task",
        )
    if res.path_len > MAX_PATH_LEN:
        raise JaxlrlError(
            f"path_len {res.path_len} is more than {MAX_PATH_LEN}; use a shorter path_len "
            "(default max_steps + 1)",
            file=file,
            field="learner.path_len",
        )
    available = memory_available() if available is None else int(available)
    if res.total_bytes > available:
        raise JaxlrlError(
            f"the plan needs about {_gib(res.total_bytes)} of memory ({res.tasks} tasks x "
            f"{res.seeds} seeds = {res.learners} learners on {res.states} grid states x "
            f"{res.actions} actions, greedy paths of {res.path_len} steps: learners "
            f"{_gib(res.learner_bytes)}, grid {_gib(res.grid_bytes)}) but {_gib(available)} "
            "is available; use fewer seeds or tasks, a smaller --grid or a shorter path_len",
            file=file,
            field="resources",
        )
    return res


@dataclasses.dataclass(frozen=True)
class FitRestartResources:
    """The sizes of a fit's restarts and the estimated memory of their loop states (bytes).

    Attributes:
      restarts: ``R``.
      params: ``P`` optimised numbers of one restart (latents ``N × Q``, inducing points
        ``M × Q``, kernel hyperparameters and channel weights ``D``).
      per_restart_bytes: one restart's loop state: parameters and the last good ones,
        optimiser state (L-BFGS: ``2 × memory_size`` vectors of ``P`` and its working
        vectors; Adam: two moments) and the objective trace ``[iters]``.
      total_bytes: ``R`` states × :data:`WORKING_COPIES` (the compiled chunk's input and
        output and the host copy a checkpoint saves).
    """

    restarts: int
    params: int
    per_restart_bytes: int
    total_bytes: int


def fit_restart_resources(
    *,
    restarts: int,
    frames: int,
    channels: int,
    latent_dim: int,
    iters: int,
    optimizer: str = "lbfgs",
    memory_size: int = 10,
    inducing: int = 0,
) -> FitRestartResources:
    """Estimated memory of the loop states of ``restarts`` restarts, from the sizes alone.

    Args:
      restarts: ``R``.
      frames, channels, latent_dim: the data's ``N`` and ``D`` and the latent ``Q``.
      iters: the iteration cap (length of each restart's objective trace).
      optimizer: ``'lbfgs'`` or ``'adam'``.
      memory_size: the L-BFGS history.
      inducing: ``M`` inducing points (0: the exact GP).
    """
    q = int(latent_dim)
    params = (int(frames) + int(inducing)) * q + int(channels) + 16
    vectors = 2 * int(memory_size) + 6 if optimizer == "lbfgs" else 4
    per_restart = (2 + vectors) * params * 8 + int(iters) * 8 + 64
    r = int(restarts)
    return FitRestartResources(
        restarts=r,
        params=int(params),
        per_restart_bytes=int(per_restart),
        total_bytes=int(WORKING_COPIES * r * per_restart),
    )


def restarts_of(cfg, frames: int, channels: int, *, inducing: int = 0) -> FitRestartResources:
    """:func:`fit_restart_resources` of a :class:`jaxlrl.latent.FitConfig` on ``frames × channels``
    data with ``inducing`` points."""
    return fit_restart_resources(
        restarts=cfg.restarts,
        frames=frames,
        channels=channels,
        latent_dim=cfg.latent_dim,
        iters=cfg.iters,
        optimizer=cfg.optimizer,
        memory_size=cfg.memory_size,
        inducing=inducing,
    )


def check_fit_restarts(
    res: FitRestartResources, *, available: int | None = None
) -> FitRestartResources:
    """Refuses restarts whose loop states exceed the memory available, before any is made.

    Raises:
      JaxlrlError: naming ``--restarts``, the sizes, the memory needed and available, and
        the most restarts that fit.
    """
    available = memory_available() if available is None else int(available)
    if res.total_bytes > available:
        most = max(available // max(WORKING_COPIES * res.per_restart_bytes, 1), 0)
        raise JaxlrlError(
            f"{res.restarts} restarts need about {_gib(res.total_bytes)} of memory for their "
            f"loop states ({res.params} parameters each: {_gib(res.per_restart_bytes)} per "
            f"restart, x{WORKING_COPIES} working copies) but {_gib(available)} is available; "
            f"use at most {most} restarts",
            field="--restarts",
        )
    return res
