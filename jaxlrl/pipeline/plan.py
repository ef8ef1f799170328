"""Tasks → grid MDP → batched learners → the best trace per task → poses and FK.

:func:`prepare_tasks` builds the MDP on a :class:`~jaxlrl.pipeline.space.LatentGrid`
(``rl.mdp_from_latent_grid``), compiles every task (``rl.compile_task``) and resolves the
start states (``rl.nearest_state``); :func:`plan` runs all tasks × seeds learners in one
``rl.run_batch`` call (the only one in the pipeline) and :func:`outcomes_from_batch` picks
each task's best learner and measures its path (:mod:`jaxlrl.pipeline.metrics`).
"""

from __future__ import annotations

import dataclasses
import time
import warnings

import numpy as np

from jaxlrl import rl
from jaxlrl.errors import JaxlrlError
from jaxlrl.latent import LatentModel
from jaxlrl.motion import Dataset, Skeleton, arm_chain, effector_index
from jaxlrl.pipeline.config import CONFIDENT_QUANTILE, MOVE_LIMIT_KEEP, PlanConfig, run_settings
from jaxlrl.pipeline.coords import Reading, to_reading
from jaxlrl.pipeline.metrics import (
    DataKinematics,
    data_kinematics,
    move_steps,
    novelty,
    path_return,
    path_smoothness,
    strike_quality,
)
from jaxlrl.pipeline.rundir import RunDir
from jaxlrl.pipeline.space import LatentGrid, confidence_bound, confidence_reference
from jaxlrl.pipeline.taskfile import Start, TaskFile

#: The statuses a planned task can end with (``TaskOutcome.status``).
STATUSES = ("solved", "unreachable", "not_settled", "no_confident_route")

__all__ = [
    "STATUSES",
    "PlanResult",
    "dp_batch",
    "PreparedTasks",
    "TaskOutcome",
    "outcomes_from_batch",
    "plan",
    "plan_result",
    "planned_move_limit",
    "prepare_tasks",
    "resolve_start",
    "task_mdp",
]


@dataclasses.dataclass(frozen=True)
class TaskOutcome:
    """What one task produced (the best learner over seeds, plus batch statistics).

    Attributes:
      name: task name.
      best: batch index of the best learner (highest-return greedy path among successes).
      path: grid states of the best greedy path [T].
      latent_path: latent points of that path [T, Q].
      poses: synthesised poses along the path [T, D] (data units).
      joints: FK joint positions along the path [T, J, 3].
      success: the best learner's greedy path reaches the target.
      success_rate: fraction of seeds whose greedy path reaches the target.
      episodes_to_converge: median over successful seeds of the episode after which the
        greedy path stopped changing (``None`` if no seed succeeded).
      path_length: moves in the best path (``None`` if no seed succeeded).
      terminal_novelty: RMS joint distance from the terminal pose to the nearest training
        frame over the median consecutive-frame joint step (see
        :func:`jaxlrl.pipeline.metrics.terminal_novelty`).
      terminal_is_new: ``terminal_novelty > 1`` — the terminal pose is farther from every
        training frame than a typical frame step, i.e. synthesised, not replayed.
      converged_episode: median over seeds of the episode after which the greedy path's
        return stays within 1 % of its final value.
      converged_episode_p95: the same episode's 95th percentile over seeds (≤ 100: 95 % of
        the seeds settled within 100 episodes).
      optimal_return: the task's exact optimum from its start (value iteration, ``rl.dp``).
      return_ratio: the best learner's greedy-path return over ``optimal_return`` (NaN, and
        ``None`` in the summary, when the optimum does not pay: ``optimal_return <= 0``).
      optimal_fraction: fraction of seeds whose greedy path attains the optimum.
      max_pose_step: largest RMS joint step along the best path over the data's median
        frame step (1 = as smooth as the capture).
      path_variance_quantile: where the path's least confident state falls among the grid
        variances at the training data (each training latent's nearest grid state; ≤ 0.95:
        within the data's 95th percentile).
      diverged_fraction: fraction of seeds whose final Q-table holds inf or NaN (the
        learner's updates overflowed: a step size too large for its traces; such a run is
        reported, never silently used — :func:`plan` warns).
      status: one of :data:`STATUSES`: ``"unreachable"`` (no grid pose the start can reach
        puts the effector in the target; the numbers of the row then describe the plan for
        ``nearest_reachable["reachable_box"]``), ``"not_settled"`` (the best learner does
        not reach the target, or fewer than ``settle_fraction`` of the learners settled
        within the episode cap), ``"no_confident_route"`` (reached, but every route to the
        target crosses poses less confident than the data's reference; or refused), else
        ``"solved"``.
      reason: why, in words (empty when solved).
      nearest_reachable: for an unreachable task, ``{point, distance, state,
        reachable_box}`` (:class:`jaxlrl.rl.NearestReachable`), else ``None``.
      episodes_run: episodes each learner ran (an adaptive budget stops when settled).
      settled_fraction: fraction of seeds whose greedy return stayed put over the settling
        window at the end (:func:`jaxlrl.rl.settled_learners`; 1 for ``solver="dp"``).
      directness: straight distance ÷ the effector's path length from the start to entering
        the target, on the best path (``None`` if it does not enter).
      retractions: times the effector moved away from the target by more than
        :data:`~jaxlrl.pipeline.metrics.RETRACTION_FRACTION` of that straight distance
        before entering it (``None`` if it does not enter).
      unconfident_states: states of the best path less confident than the reference.
      penalty_scale: factor the task's penalties were scaled by so that reaching beats not
        reaching (1 unless the task's optimum under the configured rewards was never to
        reach; ``c`` is the same optimum as a target reward raised by ``R (1/c − 1)``).
    """

    name: str
    best: int
    path: np.ndarray
    latent_path: np.ndarray
    poses: np.ndarray
    joints: np.ndarray
    success: bool
    success_rate: float
    episodes_to_converge: float | None
    path_length: int | None
    terminal_novelty: float
    terminal_is_new: bool
    converged_episode: float
    converged_episode_p95: float
    optimal_return: float
    return_ratio: float
    optimal_fraction: float
    max_pose_step: float
    path_variance_quantile: float
    diverged_fraction: float = 0.0
    status: str = "solved"
    reason: str = ""
    nearest_reachable: dict | None = None
    episodes_run: int = 0
    settled_fraction: float = 1.0
    directness: float | None = None
    retractions: int | None = None
    unconfident_states: int = 0
    penalty_scale: float = 1.0

    def summary(self) -> dict:
        """The task's row of ``summary.json``."""
        return {
            "name": self.name,
            "status": self.status,
            "reason": self.reason,
            "nearest_reachable": self.nearest_reachable,
            "episodes_run": int(self.episodes_run),
            "settled_fraction": float(self.settled_fraction),
            "directness": None if self.directness is None else float(self.directness),
            "retractions": self.retractions,
            "unconfident_states": int(self.unconfident_states),
            "penalty_scale": float(self.penalty_scale),
            "success_rate": float(self.success_rate),
            "episodes_to_converge": self.episodes_to_converge,
            "path_length": self.path_length,
            "terminal_is_new": bool(self.terminal_is_new),
            "terminal_novelty": float(self.terminal_novelty),
            "best_learner": int(self.best),
            "converged_episode": float(self.converged_episode),
            "converged_episode_p95": float(self.converged_episode_p95),
            "optimal_return": float(self.optimal_return),
            "return_ratio": None if np.isnan(self.return_ratio) else float(self.return_ratio),
            "optimal_fraction": float(self.optimal_fraction),
            "max_pose_step": float(self.max_pose_step),
            "path_variance_quantile": float(self.path_variance_quantile),
            "diverged_fraction": float(self.diverged_fraction),
        }


@dataclasses.dataclass(frozen=True, eq=False)
class PreparedTasks:
    """Tasks compiled onto a grid: what the learners need (and what rendering re-derives).

    Attributes:
      mdp: the grid MDP.
      compiled: per-task arrays (``[S]`` fields), one per task.
      starts: ``[T]`` start state per task.
      seeds: learners per task (K).
      learner_config, reward_config: the settings after the task file's overrides.
      optimal_returns: ``[T]`` each task's exact optimal return from its start state.
      optimum: the value-iteration result those returns come from (its ``q [T, S, A]`` is
        what ``solver="dp"`` plans with).
      data_variance: ``[N]`` sorted grid variance at the training data (the variance of each
        training latent's nearest grid state, :func:`~jaxlrl.pipeline.space.confidence_reference`).
      limited_moves: fraction of the grid's in-grid moves turned into stays by the move
        limit (0 without a limit).
      move_limit: the move limit planned with, in frame steps (``PlanConfig.max_move_step``,
        raised by its ``move_limit_rule``; ``None``: no limit).
      reach: per task, how its target can be reached (:class:`jaxlrl.rl.Reach`).
      planned: per task, what the learners plan for (the task, or for an unreachable target
        the reachable box of the same size).
      penalty_scale: per task, the factor its rewards other than the target reward were
        scaled by so that reaching beats not reaching (1: unchanged).
      solver: the config's solver.
      kinematics: the training data's FK and frame step (:func:`~jaxlrl.pipeline.metrics.
        data_kinematics`), computed once per run.
    """

    mdp: rl.GridMDP
    compiled: tuple[rl.TaskArrays, ...]
    starts: np.ndarray
    seeds: int
    learner_config: rl.LearnerConfig
    reward_config: rl.RewardConfig
    optimal_returns: np.ndarray
    optimum: rl.DPResult
    data_variance: np.ndarray
    limited_moves: float = 0.0
    move_limit: float | None = None
    reach: tuple[rl.Reach, ...] = ()
    planned: tuple[rl.Task, ...] = ()
    penalty_scale: tuple[float, ...] = ()
    solver: str = "sarsa"
    kinematics: DataKinematics | None = None

    @property
    def seed_array(self) -> np.ndarray:
        """``[K]`` the learners' seeds, ``0 .. K-1`` (where the pipeline's count becomes the
        array :func:`jaxlrl.rl.run_batch` takes)."""
        return np.arange(self.seeds)

    @property
    def idle(self) -> np.ndarray:
        """``[T]`` bool: tasks no box can be planned for (no move leaves their start, or
        every box of the target's size a reachable pose enters holds the start): nothing
        for their learners to learn, so :func:`plan` runs the others."""
        return np.array([_no_box_to_plan(r) for r in self.reach], bool).reshape(-1)


def _no_box_to_plan(reach: rl.Reach) -> bool:
    """The task is unreachable and no box of its target's size can be planned instead (no
    move leaves the start, or every such box a reachable pose enters holds the start)."""
    return reach.nearest is not None and reach.nearest.box is None


@dataclasses.dataclass(frozen=True, eq=False)
class PlanResult:
    """Everything :func:`plan` computed (numpy arrays).

    Attributes:
      tasks: the tasks (boxes already shifted by the file's offset).
      task_file: the parsed task file.
      start_states: grid start state per task [T].
      batch: the learners' :class:`jaxlrl.rl.BatchResult` (B = T × seeds).
      outcomes: one :class:`TaskOutcome` per task.
      learner_config, reward_config: what the learners ran with.
      mdp: the :class:`jaxlrl.rl.GridMDP` built from the grid.
      compiled: the per-task :class:`jaxlrl.rl.TaskArrays`.
      wall_s: seconds spent in :func:`plan`.
      limited_moves: fraction of in-grid moves the move limit turned into stays.
      move_limit: the move limit in frame steps (``None``: no limit).
      kinematics: the training data's FK and frame step the outcomes were measured with
        (:func:`~jaxlrl.pipeline.metrics.data_kinematics`; for the punches and figures).
    """

    tasks: tuple[rl.Task, ...]
    task_file: TaskFile
    start_states: np.ndarray
    batch: rl.BatchResult
    outcomes: tuple[TaskOutcome, ...]
    learner_config: rl.LearnerConfig
    reward_config: rl.RewardConfig
    mdp: rl.GridMDP
    compiled: tuple[rl.TaskArrays, ...]
    wall_s: float
    limited_moves: float = 0.0
    move_limit: float | None = None
    kinematics: DataKinematics | None = None

    def summary(self) -> dict:
        """``tasks`` rows, ``plan_wall_s``, ``limited_moves``, ``move_limit``, ``offset`` and
        (tasks a and b) ``a_differs_from_b``."""
        rows = [o.summary() for o in self.outcomes]
        out = {
            "tasks": rows,
            "plan_wall_s": self.wall_s,
            "limited_moves": float(self.limited_moves),
            "move_limit": self.move_limit,
            "offset": list(self.task_file.offset),
            **self.task_file.reading.to_dict(),
        }
        by_name = {o.name: o for o in self.outcomes}
        if "a" in by_name and "b" in by_name:
            a, b = by_name["a"], by_name["b"]
            out["a_differs_from_b"] = bool(
                a.path.shape != b.path.shape or not np.array_equal(a.path, b.path)
            )
        return out


def resolve_start(start: Start, model: LatentModel, dataset: Dataset, mdp: rl.GridMDP) -> int:
    """Grid state for a task's ``start``.

    Args:
      start: ``"guard"`` (the latent point of the dataset's guard frame), a state index, or
        a latent point (its first ``Q`` numbers are used).
      model: the fitted latent model.
      dataset: its training data.
      mdp: the grid MDP (``points [S, Q]``).

    Returns:
      The state index (nearest grid point, ``rl.nearest_state``).

    Raises:
      JaxlrlError: a state index past the grid, or a latent point outside its extent.
    """
    points = np.asarray(mdp.points)
    n_states, q = points.shape
    if isinstance(start, str):
        return rl.nearest_state(mdp, np.asarray(model.x)[dataset.guard_frame][:q])
    if isinstance(start, int):
        if start >= n_states:
            raise JaxlrlError(
                f"start state {start} is outside the grid (S = {n_states})", field="start"
            )
        return start
    point = np.asarray(start, float)[:q]
    lo, hi = points.min(axis=0), points.max(axis=0)
    if not np.all((point >= lo) & (point <= hi)):
        raise JaxlrlError(
            f"start point {point.tolist()} lies outside the grid's extent "
            f"{lo.tolist()}–{hi.tolist()}; expected a latent point on the grid",
            field="start",
        )
    return rl.nearest_state(mdp, point)


def _start(start: Start, task, model, dataset, mdp, task_file: TaskFile) -> int:
    """:func:`resolve_start`, its error naming the task file and the task."""
    try:
        return resolve_start(start, model, dataset, mdp)
    except JaxlrlError as err:
        raise JaxlrlError(err.message, file=task_file.source, field=f"task {task.name}") from None


def _effector(task_file: TaskFile) -> str:
    effectors = {t.effector for t in task_file.tasks}
    if len(effectors) != 1:
        raise JaxlrlError(
            f"all tasks of one plan must use the same effector, got {sorted(effectors)}",
            file=task_file.source,
            field="effector",
        )
    return effectors.pop()


def task_mdp(grid: LatentGrid, skeleton: Skeleton, effector: str, reading: Reading) -> rl.GridMDP:
    """The grid MDP with its geometry in a task reading: the effector and the arm chain
    (thorax → shoulder → elbow → wrist → hand → fist, checked segment by segment against
    obstacles) of every grid pose, moved to the reading's origin and units.

    Args:
      grid: the planning grid (``joints [S, J, 3]`` by FK, body frame, data units).
      skeleton: the skeleton (its joint indices and ASF length unit).
      effector: ``"left_fist"`` or ``"right_fist"``.
      reading: the task boxes' origin and units.
    """
    side = "left" if effector == "left_fist" else "right"
    joints = np.asarray(grid.joints)
    root = joints[:, 0]
    unit = skeleton.length_unit
    eff = to_reading(joints[:, effector_index(skeleton, effector)], root, reading, unit)
    chain = to_reading(joints[:, list(arm_chain(skeleton, side))], root, reading, unit)
    shape = tuple(len(a) for a in grid.axes)
    return rl.make_grid_mdp(
        shape, np.asarray(grid.variance), eff, chain, points=np.asarray(grid.points)
    )


def _limit_moves(
    mdp: rl.GridMDP,
    grid: LatentGrid,
    cfg: PlanConfig,
    kin: DataKinematics,
    confident: np.ndarray,
) -> tuple[rl.GridMDP, float, float | None]:
    """The MDP with every move longer than the run's move limit made a stay, the fraction of
    the in-grid moves that turned into stays (0 without a limit) and the limit in frame
    steps (``cfg.max_move_step``, raised by ``cfg.move_limit_rule="connected"`` where it
    would split the ``confident`` states: :func:`jaxlrl.rl.connected_move_limit`)."""
    if cfg.max_move_step is None:
        return mdp, 0.0, None
    nxt = np.asarray(mdp.next_state)
    moves = nxt != np.arange(nxt.shape[0])[:, None]
    steps = move_steps(grid.joints, nxt) / kin.step
    limit = cfg.max_move_step
    if cfg.move_limit_rule == "connected":
        limit = rl.connected_move_limit(nxt, steps, confident, limit, MOVE_LIMIT_KEEP)
    mdp = rl.limit_moves(mdp, steps, limit)
    return mdp, float(np.mean(np.asarray(mdp.next_state)[moves] != nxt[moves])), limit


def planned_move_limit(
    model: LatentModel,
    dataset: Dataset,
    grid: LatentGrid,
    cfg: PlanConfig,
    *,
    kinematics: DataKinematics | None = None,
) -> float | None:
    """The move limit (frame steps) :func:`prepare_tasks` plans with under ``cfg``: its
    ``max_move_step``, raised by ``move_limit_rule="connected"`` where that would leave no
    piece of the confident grid states with half of them (``None``: no limit)."""
    if cfg.max_move_step is None:
        return None
    kin = kinematics if kinematics is not None else data_kinematics(dataset)
    mdp = rl.mdp_from_latent_grid(grid)
    confident = np.asarray(grid.variance) <= confidence_bound(grid, model.x)
    return _limit_moves(mdp, grid, cfg, kin, confident)[2]


def _assess(
    mdp: rl.GridMDP,
    task_file: TaskFile,
    starts: list[int],
    reward_cfg: rl.RewardConfig,
    confident: np.ndarray,
    hint: str,
) -> tuple[list, list, list]:
    """``(reach, planned, compiled)`` of every task (:func:`jaxlrl.rl.assess_task`)."""
    reach, planned, compiled = [], [], []
    for task, start in zip(task_file.tasks, starts):
        try:
            r, p, arrays = rl.assess_task(mdp, task, start, reward_cfg, confident)
        except JaxlrlError as err:
            raise JaxlrlError(
                err.message, file=task_file.source, field=f"task {task.name}"
            ) from None
        reach.append(r if r.reachable else dataclasses.replace(r, reason=r.reason + hint))
        planned.append(p)
        compiled.append(arrays)
    return reach, planned, compiled


def _reaching_worth_it(
    mdp: rl.GridMDP,
    compiled: list,
    reach: list,
    starts: np.ndarray,
    learner_cfg: rl.LearnerConfig,
    reward_cfg: rl.RewardConfig,
) -> tuple[rl.DPResult, np.ndarray, list[float]]:
    """The exact optimum of every task, after scaling the penalties of a task whose optimum
    never reaches its target (``compiled`` is updated in place); returns ``(optimum,
    optimal returns [T], penalty scale per task)``."""
    optimum = rl.value_iteration(mdp, rl.stack_tasks(compiled), learner_cfg.gamma)
    opt = rl.optimal_return(optimum, starts)
    scale = [1.0] * len(compiled)
    if reward_cfg.unconfident_route != "reach":
        return optimum, opt, scale
    for t, r in enumerate(reach):
        if opt[t] <= 0 and not _no_box_to_plan(r):  # the optimum never reaches (rewards ≤ 0
            # everywhere but the target), while a route does: the start has a move out
            # the box the learners plan for: the target, or the reachable box in its place
            bonus = rl.reaching_bonus(compiled[t], max(r.planned_moves, 1), learner_cfg.gamma)
            scale[t] = reward_cfg.target_reward / (reward_cfg.target_reward + bonus)
            compiled[t] = rl.scale_penalties(compiled[t], scale[t], reward_cfg.target_reward)
    if any(c < 1 for c in scale):
        optimum = rl.value_iteration(mdp, rl.stack_tasks(compiled), learner_cfg.gamma)
        opt = rl.optimal_return(optimum, starts)
    return optimum, opt, scale


def prepare_tasks(
    model: LatentModel,
    dataset: Dataset,
    grid: LatentGrid,
    task_file: TaskFile,
    cfg: PlanConfig,
    *,
    kinematics: DataKinematics | None = None,
) -> PreparedTasks:
    """Grid MDP, per-task reward arrays and start states (validated, before any jit).

    Each task is assessed on its own (:func:`jaxlrl.rl.assess_task`): a target no reachable
    grid pose enters is planned as the reachable box of the same size at the nearest
    reachable effector position, and reported (``status="unreachable"``), never an abort. A
    reachable target whose exact optimum under the configured rewards is never to reach it
    gets its penalties scaled down (:func:`jaxlrl.rl.scale_penalties`) as far as raising
    the target reward by :func:`jaxlrl.rl.reaching_bonus` would (the same optimal policy,
    with returns that stay below the optimistic initial ``Q``), unless
    ``reward.unconfident_route="refuse"``.

    Args:
      kinematics: the training data's FK and frame step
        (:func:`~jaxlrl.pipeline.metrics.data_kinematics`; ``None``: computed here).

    Raises:
      JaxlrlError: bad learner/reward settings, mixed effectors or a start outside the grid
        (naming the task file and the task).
    """
    kin = kinematics if kinematics is not None else data_kinematics(dataset)
    settings = run_settings(cfg, task_file)
    learner_cfg, reward_cfg = settings.learner, settings.reward
    data_var = confidence_reference(grid, model.x)
    ref = float(np.quantile(data_var, CONFIDENT_QUANTILE))
    if reward_cfg.variance_scale == "excess" and reward_cfg.variance_ref is None:
        reward_cfg = dataclasses.replace(reward_cfg, variance_ref=ref)
    confident = np.asarray(grid.variance) <= (reward_cfg.variance_ref or ref)
    mdp = task_mdp(grid, dataset.skeleton, _effector(task_file), task_file.reading)
    mdp, limited, limit = _limit_moves(mdp, grid, cfg, kin, np.asarray(grid.variance) <= ref)
    hint = (
        f"; the move limit ({limit:.3g} frame steps per move) turned "
        f"{limited:.0%} of the grid's moves into stays: plan on a finer grid (--grid) "
        "or raise the limit (--max-move-step X, or none)"
        if limited > 0
        else ""
    )
    starts = [
        _start(s, t, model, dataset, mdp, task_file)
        for s, t in zip(task_file.starts, task_file.tasks)
    ]
    reach, planned, compiled = _assess(mdp, task_file, starts, reward_cfg, confident, hint)
    starts = np.asarray(starts, np.int32)
    optimum, opt, scale = _reaching_worth_it(mdp, compiled, reach, starts, learner_cfg, reward_cfg)
    return PreparedTasks(
        mdp=mdp,
        compiled=tuple(compiled),
        starts=starts,
        seeds=1 if cfg.solver == "dp" else settings.seeds,
        learner_config=learner_cfg,
        reward_config=reward_cfg,
        optimal_returns=opt,
        optimum=optimum,
        data_variance=data_var,
        limited_moves=limited,
        move_limit=limit,
        reach=tuple(reach),
        planned=tuple(planned),
        penalty_scale=tuple(scale),
        solver=cfg.solver,
        kinematics=kin,
    )


def _best_learner(t: int, batch: rl.BatchResult, prep: PreparedTasks):
    """Task ``t``'s learners: batch indices, success, greedy-path returns and the best one."""
    seeds, gamma = prep.seeds, prep.learner_config.gamma
    idx = np.arange(t * seeds, (t + 1) * seeds)
    success = np.asarray(batch.success)[idx].astype(bool)
    path_ret = np.array(
        [path_return(batch.path[b], batch.path_len[b], prep.compiled[t], gamma) for b in idx]
    )
    score = np.where(success, path_ret, -np.inf) if success.any() else path_ret
    return idx, success, path_ret, int(idx[np.argmax(score)])


def _oracle(path_ret: np.ndarray, optimum: float) -> tuple[float, float]:
    """``(best return / optimum, fraction of seeds at the optimum)`` (returns are positive
    for reachable targets: +target reward against bounded costs)."""
    tol = 1e-6 * max(abs(optimum), 1.0)
    ratio = float(path_ret.max() / optimum) if optimum > 0 else float("nan")
    return ratio, float(np.mean(path_ret >= optimum - tol))


def _settled(t_idx: np.ndarray, batch: rl.BatchResult, prep: PreparedTasks) -> float:
    """Fraction of the task's learners whose greedy return settled (1 for ``solver="dp"``)."""
    if prep.solver == "dp":
        return 1.0
    return float(np.mean(rl.settled_learners(batch.greedy_returns[t_idx], prep.learner_config)))


def _path_numbers(t: int, path: np.ndarray, prep: PreparedTasks, grid: LatentGrid) -> dict:
    """The best path's confidence and strike numbers (:class:`TaskOutcome` fields)."""
    var = np.asarray(grid.variance)
    worst = float(var[path].max())
    directness, retractions = strike_quality(
        np.asarray(prep.mdp.effector)[path],
        np.asarray(prep.compiled[t].target)[path],
        prep.planned[t].target,
    )
    ref = prep.reward_config.variance_ref or float(np.quantile(prep.data_variance, 0.95))
    return {
        "worst": worst,
        "path_variance_quantile": float(
            np.searchsorted(prep.data_variance, worst, side="right") / prep.data_variance.size
        ),
        "directness": directness,
        "retractions": retractions,
        "unconfident_states": int(np.sum(var[path] > ref)),
    }


def _outcome(
    t: int, name: str, batch: rl.BatchResult, prep: PreparedTasks, grid: LatentGrid
) -> TaskOutcome:
    kin = prep.kinematics
    idx, success, path_ret, best = _best_learner(t, batch, prep)
    path = np.asarray(batch.path[best])[: int(batch.path_len[best])]
    path = path[path >= 0]
    conv = np.asarray(batch.converged_episode)[idx][success]
    conv_ret = np.asarray(batch.converged_return_episode)
    joints = np.asarray(grid.joints)[path]  # FK of every grid pose, already computed
    nov = novelty(joints[-1], kin.joints, kin.step)
    ratio, at_optimum = _oracle(path_ret, float(prep.optimal_returns[t]))
    numbers = _path_numbers(t, path, prep, grid)
    worst = numbers.pop("worst")
    idle = bool(prep.reach) and _no_box_to_plan(prep.reach[t])
    settled = 0.0 if idle else _settled(idx, batch, prep)
    run = 0 if idle else int(np.shape(batch.steps)[1])
    reached = bool(success[best - idx[0]])
    status, reason = _status(prep, t, reached, settled, numbers["unconfident_states"], worst, run)
    reach = prep.reach[t] if prep.reach else None
    return TaskOutcome(
        name=name,
        best=best,
        path=path,
        latent_path=np.asarray(grid.points)[path],
        poses=np.asarray(grid.mean_pose)[path],
        joints=joints,
        success=reached,
        success_rate=float(success.mean()),
        episodes_to_converge=float(np.median(conv)) if conv.size else None,
        path_length=int(len(path) - 1) if success.any() else None,
        terminal_novelty=nov,
        terminal_is_new=bool(nov > 1.0),
        converged_episode=float(np.median(conv_ret[idx])),
        converged_episode_p95=float(np.quantile(conv_ret[idx], 0.95)),
        optimal_return=float(prep.optimal_returns[t]),
        return_ratio=ratio,
        optimal_fraction=at_optimum,
        max_pose_step=path_smoothness(joints, kin.step)["max_pose_step"],
        diverged_fraction=float(np.mean(~np.isfinite(np.asarray(batch.q)[idx]).all(axis=(1, 2)))),
        status=status,
        reason=reason,
        nearest_reachable=(
            reach.nearest.to_dict() if reach is not None and reach.nearest is not None else None
        ),
        episodes_run=0 if prep.solver == "dp" else run,
        settled_fraction=settled,
        penalty_scale=float(prep.penalty_scale[t]) if prep.penalty_scale else 1.0,
        **numbers,
    )


def _unreachable_reason(prep: PreparedTasks, t: int, reach: rl.Reach) -> str:
    """Why task ``t`` is unreachable, its nearest reachable point and what was planned."""
    near, eff = reach.nearest, prep.planned[t].effector
    if near.box is None and near.state == int(prep.starts[t]):
        return (
            f"{reach.reason}; the {eff} stays at {_fmt(near.point)}, {near.distance:.3g} "
            "units from the box: nothing was planned for this task"
        )
    where = (
        f"{reach.reason}; nearest reachable {eff} position {_fmt(near.point)} is "
        f"{near.distance:.3g} units from the box (grid state {near.state})"
    )
    if near.box is None:
        return f"{where}: nothing was planned for this task"
    box = near.box
    return (
        f"{where}; the box {_fmt(box.lo)}–{_fmt(box.hi)} of the same size is reachable and "
        "was planned instead"
    )


def _status(
    prep: PreparedTasks,
    t: int,
    success: bool,
    settled: float,
    unconfident: int,
    worst: float,
    run: int,
) -> tuple[str, str]:
    """``(status, reason)`` of task ``t`` (see :attr:`TaskOutcome.status`)."""
    reach = prep.reach[t] if prep.reach else None
    if reach is not None and not reach.reachable:
        return "unreachable", _unreachable_reason(prep, t, reach)
    lc = prep.learner_config
    refused = prep.reward_config.unconfident_route == "refuse"
    no_route = reach is not None and not reach.confident_route
    if no_route and refused and not success:
        return "no_confident_route", (
            "every route from the start to the target crosses poses less confident than the "
            f"data's {CONFIDENT_QUANTILE:.0%} reference; refused (unconfident_route='refuse')"
        )
    if not success:
        return "not_settled", (
            f"no learner's greedy path reaches the target after {run} episodes"
            if prep.solver != "dp"
            else "the exact optimum does not reach the target"
        )
    need = lc.settle_window + lc.eval_every  # the settle test's first chance
    if settled < lc.settle_fraction and run < need:
        return "not_settled", (
            f"{run} episodes are too few to tell whether the learners settled (greedy "
            f"return steady over {lc.settle_window} episodes needs at least {need}): give "
            f"--episodes {need} or more, or leave the budget adaptive (the default)"
        )
    if settled < lc.settle_fraction:
        return "not_settled", (
            f"{settled:.0%} of the learners settled (greedy return within "
            f"{lc.settle_rtol:g} over {lc.settle_window} episodes) in {run} episodes "
            f"(cap {lc.episodes}); expected {lc.settle_fraction:.0%}"
        )
    if no_route:
        return "no_confident_route", (
            "every route from the start to the target crosses poses less confident than the "
            f"data's {CONFIDENT_QUANTILE:.0%} reference; the plan reaches through "
            f"{unconfident} of them (least confident variance {worst:.3g})"
        )
    return "solved", ""


def _fmt(v) -> str:
    return "(" + ", ".join(f"{x:.3g}" for x in v) + ")"


def outcomes_from_batch(
    batch: rl.BatchResult,
    prep: PreparedTasks,
    task_file: TaskFile,
    dataset: Dataset,
    grid: LatentGrid,
) -> tuple[TaskOutcome, ...]:
    """Best learner per task (highest-return successful greedy path) and its poses/FK,
    measured against the data's FK that ``prep`` carries (computed from ``dataset`` when it
    carries none)."""
    if prep.kinematics is None:
        prep = dataclasses.replace(prep, kinematics=data_kinematics(dataset))
    return tuple(
        _outcome(t, task.name, batch, prep, grid) for t, task in enumerate(task_file.tasks)
    )


def plan_result(
    prep: PreparedTasks,
    batch: rl.BatchResult,
    task_file: TaskFile,
    dataset: Dataset,
    grid: LatentGrid,
    wall_s: float = 0.0,
) -> PlanResult:
    """A :class:`PlanResult` from prepared tasks and the learners' batch (also restored).

    Warns (``RuntimeWarning``) when a task's learners ended with non-finite Q-tables.
    """
    if prep.kinematics is None:
        prep = dataclasses.replace(prep, kinematics=data_kinematics(dataset))
    result = PlanResult(
        tasks=task_file.tasks,
        task_file=task_file,
        start_states=prep.starts,
        batch=batch,
        outcomes=outcomes_from_batch(batch, prep, task_file, dataset, grid),
        learner_config=prep.learner_config,
        reward_config=prep.reward_config,
        mdp=prep.mdp,
        compiled=prep.compiled,
        wall_s=wall_s,
        limited_moves=prep.limited_moves,
        move_limit=prep.move_limit,
        kinematics=prep.kinematics,
    )
    for o in result.outcomes:
        if o.diverged_fraction > 0:
            k = round(o.diverged_fraction * prep.seeds)
            cfg = prep.learner_config
            warnings.warn(
                f"task {o.name!r}: {k} of {prep.seeds} learners' Q-tables overflowed to inf/NaN "
                f"(alpha={cfg.alpha:g}, lam={cfg.lam:g}, {cfg.trace} traces: the updates "
                "diverge; lower alpha or lam, or use replacing traces)",
                RuntimeWarning,
                stacklevel=2,
            )
    return result


def plan(
    model: LatentModel,
    dataset: Dataset,
    grid: LatentGrid,
    task_file: TaskFile,
    cfg: PlanConfig,
    *,
    progress: bool = False,
    run: RunDir | None = None,
    kinematics: DataKinematics | None = None,
) -> PlanResult:
    """Runs every task × seed learner in one batched call and extracts the best traces.

    Args:
      model: fitted latent model (its latents locate the guard start state).
      dataset: the training data (novelty of terminal poses is measured against it).
      grid: the planning grid (:func:`jaxlrl.pipeline.build_grid`).
      task_file: tasks (boxes in the body frame, already offset).
      cfg: run config (seeds, learner and reward settings; the task file's learner/reward
        tables override the config's).
      progress: tqdm bar over episodes.
      run: checkpoint the learners into ``run.policies_dir`` about every sixth of the run
        (orbax); with ``run.resume`` continue from the last complete chunk (same final
        Q-tables).
      kinematics: the training data's FK and frame step
        (:func:`~jaxlrl.pipeline.metrics.data_kinematics`; ``None``: computed here, once).

    Returns:
      A :class:`PlanResult`.
    """
    t0 = time.perf_counter()
    prep = prepare_tasks(model, dataset, grid, task_file, cfg, kinematics=kinematics)
    if cfg.solver == "dp":
        batch = dp_batch(prep)
        return plan_result(prep, batch, task_file, dataset, grid, time.perf_counter() - t0)
    lc = prep.learner_config
    keep = np.flatnonzero(~prep.idle) if prep.reach else np.arange(len(prep.compiled))
    if keep.size == 0:  # no task's start has a move out of it: nothing to learn
        return plan_result(
            prep, _idle_batch(prep, keep, None), task_file, dataset, grid, time.perf_counter() - t0
        )
    tasks, seeds = rl.stack_tasks([prep.compiled[t] for t in keep]), prep.seed_array
    starts = prep.starts[keep]
    names = [task_file.tasks[t] for t in keep]
    initial, save = None, None
    if run is not None:
        horizon = lc.episodes if lc.budget == "fixed" else min(lc.episodes, 300)
        chunk = max(lc.eval_every, (horizon // 6) // lc.eval_every * lc.eval_every)
        if run.resume:
            initial = rl.restore_run_state(run.policies_dir, lc, prep.mdp, tasks, starts, seeds)
        save = rl.run_checkpointer(run.policies_dir, lc, tasks, starts, seeds, names, every=chunk)
    batch = rl.run_batch(
        prep.mdp,
        tasks,
        starts,
        seeds,
        lc,
        initial=initial,
        on_block=rl.chain_hooks(rl.progress_bar() if progress else None, save),
    )
    batch = rl.BatchResult(*[np.asarray(x) for x in batch])
    if keep.size < len(prep.compiled):
        batch = _idle_batch(prep, keep, batch)
    return plan_result(prep, batch, task_file, dataset, grid, time.perf_counter() - t0)


def _idle_batch(prep: PreparedTasks, keep: np.ndarray, run: rl.BatchResult | None):
    """The learner batch of every task: ``run``'s rows for the tasks ``keep`` (in order),
    and for the others (:attr:`PreparedTasks.idle`: no move leaves their start) learners
    that never moved: zero values, a greedy path of the start alone, no success, converged
    at episode 0."""
    K, T = prep.seeds, len(prep.compiled)
    S, A = np.shape(prep.mdp.next_state)
    lc = prep.learner_config
    dtype = lc.dtype
    # with no learner run at all: a fixed budget's episodes and evaluations (so a slice of
    # such tasks merges with the others), else one "episode" at 0, as solver="dp" records
    fixed = run is None and lc.budget == "fixed"
    evals = rl.eval_episodes(lc) if fixed else np.zeros(1, np.int32)
    E = (lc.episodes if fixed else 1) if run is None else np.shape(run.steps)[1]
    n = evals.size if run is None else np.shape(run.greedy_returns)[1]
    L = lc.greedy_len if run is None else np.shape(run.path)[1]
    B = T * K
    out = rl.BatchResult(
        q=np.zeros((B, S, A), dtype),
        steps=np.zeros((B, E), np.int32 if run is None else run.steps.dtype),
        returns=np.zeros((B, E), dtype if run is None else run.returns.dtype),
        path=np.full((B, L), -1, np.int32),
        path_len=np.ones(B, np.int32),
        success=np.zeros(B, bool),
        converged_episode=np.zeros(B, np.int32),
        task_index=np.repeat(np.arange(T, dtype=np.int32), K),
        seed=np.tile(np.arange(K, dtype=np.int32), T),
        greedy_returns=np.zeros((B, n), dtype if run is None else run.greedy_returns.dtype),
        eval_episodes=evals if run is None else run.eval_episodes,
        converged_return_episode=np.zeros(B, np.int32),
    )
    out.path[:, 0] = np.repeat(prep.starts, K)
    for j, t in enumerate(keep):
        rows, src = slice(t * K, (t + 1) * K), slice(j * K, (j + 1) * K)
        for name in rl.BatchResult._fields:
            if name not in ("task_index", "eval_episodes"):
                getattr(out, name)[rows] = getattr(run, name)[src]
    return out


def dp_batch(prep: PreparedTasks) -> rl.BatchResult:
    """The exact optimum as a one-learner-per-task :class:`~jaxlrl.rl.BatchResult`.

    The value iteration :func:`prepare_tasks` ran (all tasks in one jit, on the tasks'
    rewards); row ``t`` holds task ``t``'s optimal ``Q``, its greedy path from the start and
    that path's return, as one "episode" (``steps``/``returns`` ``[T, 1]``) converged at
    episode 0, so every consumer of a learner batch (outcomes, figures, exports,
    checkpoints) reads it unchanged.
    """
    lc = prep.learner_config
    q = np.asarray(prep.optimum.q)
    T, L = len(prep.compiled), lc.greedy_len
    paths = np.full((T, L), -1, np.int32)
    lens, ok, rets, undisc = (np.zeros(T, np.int32), np.zeros(T, bool), np.zeros(T), np.zeros(T))
    for t, task in enumerate(prep.compiled):
        path, n, success = rl.greedy_path(prep.mdp, task, q[t], int(prep.starts[t]), L)
        paths[t], lens[t], ok[t] = np.asarray(path), int(n), bool(success)
        rets[t] = path_return(paths[t], int(n), task, lc.gamma)
        undisc[t] = path_return(paths[t], int(n), task, 1.0)
    zero = np.zeros(T, np.int32)
    return rl.BatchResult(
        q=q.astype(lc.dtype),
        steps=np.maximum(lens - 1, 0)[:, None],
        returns=undisc[:, None].astype(lc.dtype),
        path=paths,
        path_len=lens,
        success=ok,
        converged_episode=zero,
        task_index=np.arange(T, dtype=np.int32),
        seed=zero,
        greedy_returns=rets[:, None].astype(lc.dtype),
        eval_episodes=np.zeros(1, np.int32),
        converged_return_episode=zero,
    )
