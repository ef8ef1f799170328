"""What a task can reach on the grid: move counts from a start, the nearest reachable effector
position of an unreachable target, and the reward that makes a reachable target worth reaching.

Host-side (numpy) breadth-first search over the deterministic moves: terminal states are
entered but not left, blocked states are never entered. These run once per task before any
learner, so a plan can classify a task (reachable or not, through confident poses or not)
instead of aborting.
"""

from __future__ import annotations

import dataclasses
from collections import deque

import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.rl.geometry import chain_hits_box
from jaxlrl.rl.tasks import Box, RewardConfig, Task, compile_task
from jaxlrl.rl.types import GridMDP, TaskArrays

__all__ = [
    "NearestReachable",
    "Reach",
    "add_line_cost",
    "add_strike_cost",
    "assess_task",
    "box_distance",
    "move_counts",
    "obstacle_mask",
    "reaching_bonus",
    "scale_penalties",
    "segment_distance",
]


def move_counts(
    next_state: np.ndarray,
    start: int,
    *,
    blocked: np.ndarray | None = None,
    terminal: np.ndarray | None = None,
    allowed: np.ndarray | None = None,
) -> np.ndarray:
    """Fewest moves from ``start`` to every state (``-1``: not reachable).

    Args:
      next_state: ``[S, A]`` successors.
      start: the start state.
      blocked: ``[S]`` bool, never entered (default none).
      terminal: ``[S]`` bool, entered but not left (default none).
      allowed: ``[S]`` bool, only these states may be passed through (entering any other
        state is allowed only when it is ``terminal``; default all).

    Returns:
      ``[S]`` int64 move counts (``0`` at the start).
    """
    nxt = np.asarray(next_state)
    S = nxt.shape[0]
    blocked = np.zeros(S, bool) if blocked is None else np.asarray(blocked, bool)
    terminal = np.zeros(S, bool) if terminal is None else np.asarray(terminal, bool)
    allowed = np.ones(S, bool) if allowed is None else np.asarray(allowed, bool)
    dist = np.full(S, -1, np.int64)
    dist[start] = 0
    queue = deque([int(start)])
    while queue:
        s = queue.popleft()
        for s2 in nxt[s]:
            s2 = int(s2)
            if dist[s2] >= 0 or blocked[s2] or not (allowed[s2] or terminal[s2]):
                continue
            dist[s2] = dist[s] + 1
            if not terminal[s2]:
                queue.append(s2)
    return dist


def obstacle_mask(mdp: GridMDP, obstacles: tuple[Box, ...]) -> np.ndarray:
    """``[S]`` bool: the arm chain (``body_points`` + effector) meets one of ``obstacles``."""
    eff = np.asarray(mdp.effector, np.float64)
    chain = np.concatenate([np.asarray(mdp.body_points, np.float64), eff[:, None]], axis=1)
    hit = np.zeros(eff.shape[0], bool)
    for box in obstacles:
        hit |= chain_hits_box(chain, box.lo, box.hi)
    return hit


def box_distance(points: np.ndarray, box: Box) -> np.ndarray:
    """Euclidean distance from ``points [..., 3]`` to the (closed) ``box`` (0 inside)."""
    p = np.asarray(points, np.float64)
    gap = np.maximum(np.asarray(box.lo) - p, 0.0) + np.maximum(p - np.asarray(box.hi), 0.0)
    return np.sqrt(np.sum(gap**2, axis=-1))


@dataclasses.dataclass(frozen=True)
class NearestReachable:
    """The effector position closest to an unreachable target that the start can reach.

    Attributes:
      point: ``(x, y, z)`` effector position (the task's units and origin).
      distance: its distance to the target box (the task's units).
      state: its grid state.
      box: a box of the target's size, moved the least distance that puts ``point`` in it
        (a target this start reaches); ``None`` where no such box leaves the start's
        effector outside, or no move leaves the start (``point`` is then the start's own
        effector position and ``state`` the start).
    """

    point: tuple[float, float, float]
    distance: float
    state: int
    box: Box | None

    def to_dict(self) -> dict:
        box = self.box
        return {
            "point": list(self.point),
            "distance": float(self.distance),
            "state": int(self.state),
            "reachable_box": None if box is None else {"min": list(box.lo), "max": list(box.hi)},
        }


@dataclasses.dataclass(frozen=True)
class Reach:
    """How a task's target can be reached from its start (:func:`assess_task`).

    Attributes:
      reachable: some target state is reachable without passing an obstacle.
      reason: why not (empty when reachable).
      moves: fewest moves to a target state (``-1`` when unreachable).
      confident_route: some target state is reachable through confident states only.
      nearest: for an unreachable target, the nearest reachable effector position.
      planned_moves: fewest moves to a target state of the box planned in the task's place
        (:attr:`NearestReachable.box`; ``moves`` when the target is reachable), what
        :func:`reaching_bonus` needs for it (``-1``: not computed).
    """

    reachable: bool
    reason: str
    moves: int
    confident_route: bool
    nearest: NearestReachable | None = None
    planned_moves: int = -1


def _at(n: int, i: int) -> np.ndarray:
    m = np.zeros(n, bool)
    m[i] = True
    return m


def _nearest(mdp: GridMDP, task: Task, start: int, hit: np.ndarray) -> NearestReachable:
    eff = np.asarray(mdp.effector, np.float64)
    if hit[start]:  # the arm starts inside an obstacle: the box is planned without obstacles
        hit = np.zeros_like(hit)
    dist = move_counts(mdp.next_state, start, blocked=hit & ~_at(hit.shape[0], start))
    free = (dist >= 0) & ~hit
    free[start] = False  # the start must stay outside the box it is given
    cand = np.flatnonzero(free)
    if cand.size == 0:  # a start no move leaves: no box is reachable from it
        p = eff[start]
        return NearestReachable(
            tuple(p.tolist()), float(box_distance(p[None], task.target)[0]), start, None
        )
    lo, hi = np.asarray(task.target.lo), np.asarray(task.target.hi)
    pts = eff[cand]
    d = box_distance(pts, task.target)
    shift = pts - np.clip(pts, lo, hi)  # [C, 3]: the least move putting each point in the box
    lo_c, hi_c = np.minimum(lo + shift, pts), np.maximum(hi + shift, pts)
    s0 = eff[start]
    holds_start = np.all((s0 >= lo_c) & (s0 <= hi_c), axis=-1)
    d_pick = np.where(holds_start, np.inf, d)  # the start must stay outside the box it gets
    if not np.isfinite(d_pick).any():  # every such box holds the start: none can be entered
        i = int(np.argmin(d))
        return NearestReachable(tuple(pts[i].tolist()), float(d[i]), int(cand[i]), None)
    i = int(np.argmin(d_pick))
    best, p = int(cand[i]), pts[i]
    box = Box(tuple(lo_c[i].tolist()), tuple(hi_c[i].tolist()))
    return NearestReachable(tuple(p.tolist()), float(d[i]), best, box)


def assess_task(
    mdp: GridMDP,
    task: Task,
    start: int,
    reward_cfg: RewardConfig,
    confident: np.ndarray,
) -> tuple[Reach, Task, TaskArrays]:
    """Classifies a task and compiles what the learners will plan for it.

    Args:
      mdp: the grid MDP.
      task: the task.
      start: its start state.
      reward_cfg: the reward settings.
      confident: ``[S]`` bool, the confident states.

    A reachable target with no confident route is compiled with
    ``reward_cfg.crossing_penalty`` in place of ``confidence_penalty`` (where it is set) and
    without the line cost (``reward_cfg.line_cost``).

    Returns:
      ``(reach, planned task, its arrays)``: the task itself when its target is reachable;
      otherwise the box of :attr:`NearestReachable.box` under the same obstacles (so every
      consumer of a plan still has a path to show), with ``reach.nearest`` naming it.
    """
    S = mdp.num_states
    if isinstance(start, bool) or int(start) != start or not 0 <= int(start) < S:
        raise JaxlrlError(
            f"task {task.name!r}: start state must be an int in [0, {S}), got {start!r}",
            field="start",
        )
    hit = obstacle_mask(mdp, task.obstacles)
    in_target = task.target.contains(np.asarray(mdp.effector)) & ~hit
    reason = ""
    if hit[start]:
        reason = f"the start state {start} puts the arm inside an obstacle"
    elif not in_target.any():
        reason = (
            f"no grid pose puts the {task.effector} inside the target box"
            if not task.target.contains(np.asarray(mdp.effector)).any()
            else "every grid pose with the effector inside the target box also touches an obstacle"
        )
    if not reason:
        arrays = _compile(mdp, task, reward_cfg, int(start))
        term = np.asarray(arrays.terminal)
        if term[start]:
            reason = (
                f"the start state {start} already puts the {task.effector} inside the "
                "target box (a punch must enter it from outside)"
            )
        else:
            moves, reached = _target_moves(mdp, arrays, start)
            if moves < 0:
                reason = (
                    f"no target state is reachable from the start state {start} "
                    f"without passing an obstacle ({reached} states reachable)"
                )
    if reason:
        nearest = _nearest(mdp, task, int(start), hit)
        if nearest.box is None and nearest.state == int(start):
            reason = f"no move leaves the start state {start}, so no box is reachable from it"
        elif nearest.box is None:
            reason += (
                "; every box of the target's size around a pose the start reaches also "
                f"holds the start's {task.effector}, so no box can be entered from it"
            )
        # a start inside an obstacle would end every episode at once: plan the box without it
        obstacles = () if hit[start] else task.obstacles
        # no box reachable: the task as given (the learners can only stay; nothing reaches)
        target = task.target if nearest.box is None else nearest.box
        planned = dataclasses.replace(task, target=target, obstacles=obstacles)
        arrays = _compile(mdp, planned, reward_cfg, int(start))
        box_moves = _target_moves(mdp, arrays, start)[0]
        return Reach(False, reason, -1, False, nearest, box_moves), planned, arrays
    confident_route = _confident_path_exists(mdp, start, arrays, confident)
    if not confident_route:
        crossing_cfg = _crossing_config(reward_cfg)
        if crossing_cfg != reward_cfg:
            arrays = _compile(mdp, task, crossing_cfg, int(start))
    return Reach(True, "", moves, confident_route, planned_moves=moves), task, arrays


def _crossing_config(reward_cfg: RewardConfig) -> RewardConfig:
    """The reward settings of a task none of whose routes stays on confident states:
    ``crossing_penalty`` (where set) in place of ``confidence_penalty``, and no line cost
    (the route is already a detour to cross where the unconfident band is narrowest; a
    preference for straight fist paths there would trade it for more unconfident poses)."""
    crossing = reward_cfg.crossing_penalty
    if crossing is not None and crossing != reward_cfg.confidence_penalty:
        reward_cfg = dataclasses.replace(reward_cfg, confidence_penalty=crossing)
    if reward_cfg.line_cost:
        reward_cfg = dataclasses.replace(reward_cfg, line_cost=0.0)
    return reward_cfg


def _compile(mdp: GridMDP, task: Task, reward_cfg: RewardConfig, start: int) -> TaskArrays:
    """``compile_task`` plus the direct-strike costs of ``reward_cfg.strike_cost`` and
    ``reward_cfg.line_cost``."""
    arrays = compile_task(mdp, task, reward_cfg)
    arrays = add_strike_cost(arrays, mdp.effector, start, task.target, reward_cfg.strike_cost)
    return add_line_cost(arrays, mdp.effector, start, task.target, reward_cfg.line_cost)


def _target_moves(mdp: GridMDP, arrays: TaskArrays, start: int) -> tuple[int, int]:
    """``(fewest moves from start to a target state or -1, states reachable)``: terminal
    states are not left, blocked ones never entered."""
    term, blk = np.asarray(arrays.terminal), np.asarray(arrays.blocked)
    dist = move_counts(mdp.next_state, start, blocked=blk, terminal=term)
    hits = dist[np.asarray(arrays.target)]
    hits = hits[hits >= 0]
    return (int(hits.min()) if hits.size else -1), int((dist >= 0).sum())


def _confident_path_exists(mdp, start, arrays, confident) -> bool:
    """A target reached with every state entered before it confident (the target state
    itself confident too: the reward pays its variance as well)."""
    term, blk = np.asarray(arrays.terminal), np.asarray(arrays.blocked)
    allowed = np.asarray(confident, bool)
    dist = move_counts(
        mdp.next_state, start, blocked=blk | ~allowed, terminal=term & allowed, allowed=allowed
    )
    return bool((dist[np.asarray(arrays.target)] >= 0).any())


def add_strike_cost(
    arrays: TaskArrays, effector: np.ndarray, start: int, target: Box, weight: float
) -> TaskArrays:
    """A task's arrays with the direct-strike cost on every non-terminal state.

    Entering ``s'`` costs ``weight · min(2, d(s') / d(start))`` more, ``d`` the effector's
    distance to the target box: 0 inside it, ``weight`` as far as the start, capped at twice
    that. Summed over a path it is the effector's distance to the target integrated over
    the moves, so among routes of equal confidence the one that closes on the target
    soonest and never pulls back wins (a retraction pays twice: the moves back and the
    distance lost); ``weight`` far below the confidence penalty keeps confidence first.

    Args:
      arrays: one task's arrays (``[S]`` fields).
      effector: ``[S, 3]`` effector positions (the task's units).
      start: the start state.
      target: the target box.
      weight: the cost's magnitude (>= 0; 0 returns ``arrays``).

    Returns:
      The arrays with ``reward`` lowered on non-terminal states.
    """
    if weight < 0:
        raise JaxlrlError(f"expected a weight >= 0, got {weight!r}", field="strike_cost")
    d = box_distance(np.asarray(effector, np.float64), target)
    d0 = float(d[int(start)])
    if weight == 0 or d0 <= 0:
        return arrays
    cost = weight * np.minimum(d / d0, 2.0) * ~np.asarray(arrays.terminal, bool)
    return arrays._replace(reward=np.asarray(arrays.reward, np.float64) - cost)


def segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distance from ``points [..., 3]`` to the segment from ``a`` to ``b``."""
    p = np.asarray(points, np.float64)
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-300), 0.0, 1.0)
    return np.sqrt(np.sum((p - (a + t[..., None] * ab)) ** 2, axis=-1))


def add_line_cost(
    arrays: TaskArrays, effector: np.ndarray, start: int, target: Box, weight: float
) -> TaskArrays:
    """A task's arrays with the straight-line cost on every non-terminal state.

    Entering ``s'`` costs ``weight · min(1, h(s') / d(start))`` more, ``h`` the effector's
    distance to the straight segment from its start position to the nearest point of the
    target box, ``d(start)`` the start's distance to the box: 0 on the straight strike,
    ``weight`` at most. The strike cost (:func:`add_strike_cost`) rewards closing on the
    target in few moves, whichever way round; this one rewards closing along the line, so
    among routes of equal confidence the one whose fist travels straightest wins. Capped at
    ``weight`` per move; the planner applies it only on tasks with a confident route
    (:func:`assess_task`), and the confidence penalty still prices each unconfident pose
    above the cost of a move off the line (the study in ``experiments/directness.py``
    checks that no optimum passes more unconfident poses with it).

    Args:
      arrays: one task's arrays (``[S]`` fields).
      effector: ``[S, 3]`` effector positions (the task's units).
      start: the start state.
      target: the target box.
      weight: the cost's magnitude (>= 0; 0 returns ``arrays``).

    Returns:
      The arrays with ``reward`` lowered on non-terminal states.
    """
    if weight < 0:
        raise JaxlrlError(f"expected a weight >= 0, got {weight!r}", field="line_cost")
    eff = np.asarray(effector, np.float64)
    p0 = eff[int(start)]
    d0 = float(box_distance(p0, target))
    if weight == 0 or d0 <= 0:
        return arrays
    h = segment_distance(eff, p0, np.clip(p0, target.lo, target.hi))
    cost = weight * np.minimum(h / d0, 1.0) * ~np.asarray(arrays.terminal, bool)
    return arrays._replace(reward=np.asarray(arrays.reward, np.float64) - cost)


def reaching_bonus(arrays: TaskArrays, moves: int, gamma: float, *, margin: float = 2.0) -> float:
    """Target reward that makes reaching beat never reaching on a task's arrays.

    The shortest reaching route (``moves`` moves) pays at least
    ``γ^(moves−1) R − p Σ_{t<moves} γ^t``, ``p`` the largest penalty one move can collect
    (``-min`` over the rewards of the states that are neither target nor obstacle, plus
    the largest refusal penalty); any route that never
    reaches pays at most 0 (every other reward is ≤ 0). ``R = margin · p Σ γ^t / γ^(moves−1)``
    (plus the reward already paid) makes the first positive, so the optimum reaches.

    Returns:
      The extra target reward (>= 0).
    """
    reward, target = np.asarray(arrays.reward, np.float64), np.asarray(arrays.target, bool)
    free = ~target & ~np.asarray(arrays.obstacle, bool)  # an obstacle ends the route unpaid
    worst = -min(0.0, float(reward[free].min()) if free.any() else 0.0)
    worst -= min(0.0, float(np.asarray(arrays.penalty).min()))
    if worst <= 0 or moves <= 0:
        return 0.0
    g = float(gamma)
    collect = sum(g**t for t in range(moves))
    return float(margin * worst * collect / max(g ** (moves - 1), 1e-300))


def scale_penalties(arrays: TaskArrays, scale: float, target_reward: float) -> TaskArrays:
    """A task's arrays with every reward but the target reward ``R`` scaled by ``scale``:
    ``r' = scale · r + (1 − scale) · R · target`` (refusal penalties scaled too).

    With ``scale = R / (R + B)`` this is the task with its target reward raised by ``B``,
    divided by ``(R + B) / R``: the same optimal policy, with returns bounded by ``R`` (so an
    optimistic initial ``Q = R`` stays optimistic).
    """
    if not 0 < scale <= 1:
        raise JaxlrlError(f"expected a scale in (0, 1], got {scale!r}", field="scale")
    reward = np.asarray(arrays.reward, np.float64)
    target = np.asarray(arrays.target, np.float64)
    return arrays._replace(
        reward=scale * reward + (1.0 - scale) * target_reward * target,
        penalty=scale * np.asarray(arrays.penalty, np.float64),
    )
