"""Optimistic initial action values bounded by what a task can pay (host, numpy).

Every reward of the planner's tasks is ``<= 0`` except entering a target state, so a route
of ``n`` moves from ``(s, a)`` that enters a target pays at most ``γ^(n−1)`` times its
undiscounted sum (each cost is discounted less than the target reward). Two relaxations of
the task bound that sum from above: the fewest moves ``d(s')`` from the state ``s'`` the
move leads to (costs ignored), and the best undiscounted sum ``g(s, a)`` (the target's
reward less the least total cost of any route, moves ignored). With ``r(s, a)`` the move's
own reward::

    U(s, a) = r(s, a)                   s' terminal (a target or an obstacle: exact)
            = γ^d(s') · max(0, g(s, a))  otherwise (0 where no target is reachable)
    g(s, a) = r(s, a) + max_a' g(s', a'),   g = r on entering a target

plus ``r⁺ / (1 − γ)`` where a non-target state pays ``r⁺ > 0`` (rewards above 0 are cut to
0 in ``g``). ``U >= Q*`` everywhere (an admissible heuristic, max-combined from two
relaxed problems), so an untried move toward the target looks better than wandering among
confident poses, and a move into a barrier of unconfident poses that every route must cross
is valued at what crossing it can at best be worth, not at the full target reward: the
learner's greedy path heads for the target from its first episode, and what is left to
learn is how far to detour. Starting Q from a potential is the same learner as shaping its
rewards with that potential (Wiewiora 2003): the optimum is unchanged.

References:
  Hart, Nilsson & Raphael (1968) and Pearl (1984): admissible heuristics from relaxed
  problems, their maximum admissible too;
  Korf (1990), Real-time heuristic search (LRTA*: admissible values, greedy moves);
  Wiewiora (2003), Potential-based shaping and Q-value initialization are equivalent;
  Sutton & Barto (2018), Sec. 2.6 (optimistic initial values).
"""

from __future__ import annotations

import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.rl.types import TaskArrays

__all__ = ["moves_to_target", "reach_bound"]


def _successors(next_state: np.ndarray, blocked: np.ndarray) -> np.ndarray:
    """``[T, S, A]`` state each move leads to (a refused move into a blocked state stays)."""
    nxt = np.asarray(next_state, np.int64)
    s = np.arange(nxt.shape[0])[:, None]
    return np.where(blocked[:, nxt], s[None], nxt[None])


def _distances(next_state: np.ndarray, tasks: TaskArrays) -> np.ndarray:
    """``[T, S]`` fewest moves to a target from every state, blocked ones included (as if
    left like any other), ``-1`` where none is reachable."""
    target = np.asarray(tasks.target, bool) & np.asarray(tasks.terminal, bool)
    terminal = np.asarray(tasks.terminal, bool)
    s2 = _successors(next_state, np.asarray(tasks.blocked, bool))
    big = np.iinfo(np.int64).max // 2
    d = np.where(target, 0, big)
    for _ in range(s2.shape[1]):
        via = np.take_along_axis(d, s2.reshape(d.shape[0], -1), axis=1).reshape(s2.shape)
        new = np.where(terminal, d, np.minimum(d, via.min(axis=2) + 1))
        if np.array_equal(new, d):
            break
        d = new
    return np.where(d >= big, -1, d)


def moves_to_target(next_state: np.ndarray, tasks: TaskArrays) -> np.ndarray:
    """Fewest moves from every state to a target state, per task (``-1``: none).

    Terminal states are not left; blocked states are never entered.

    Args:
      next_state: ``[S, A]`` successors.
      tasks: stacked task arrays (``[T, S]`` fields).

    Returns:
      ``[T, S]`` int64 move counts (``0`` at target states, ``-1`` at blocked ones).
    """
    return np.where(np.asarray(tasks.blocked, bool), -1, _distances(next_state, tasks))


def _gather(x: np.ndarray, s2: np.ndarray) -> np.ndarray:
    """``x [T, S]`` at the successors ``s2 [T, S, A]``."""
    T = x.shape[0]
    return np.take_along_axis(x, s2.reshape(T, -1), axis=1).reshape(s2.shape)


def _move_rewards(next_state, tasks) -> tuple[np.ndarray, np.ndarray]:
    """``(r [T, S, A], s2 [T, S, A])``: each move's reward and the state it leads to, as
    :func:`jaxlrl.rl.env_step` pays them."""
    nxt = np.asarray(next_state, np.int64)
    reward = np.asarray(tasks.reward, np.float64)
    blocked = np.asarray(tasks.blocked, bool)
    s2 = _successors(nxt, blocked)
    stay = reward[:, :, None] + np.asarray(tasks.penalty, np.float64)[:, nxt]
    return np.where(blocked[:, nxt], stay, _gather(reward, s2)), s2


def _best_sum(r: np.ndarray, s2: np.ndarray, tasks) -> np.ndarray:
    """``g [T, S, A]``: the best undiscounted reward sum of a route from each move that
    enters a target (``-inf``: none), non-target rewards cut to ``<= 0``."""
    target = np.asarray(tasks.target, bool) & np.asarray(tasks.terminal, bool)
    terminal = np.asarray(tasks.terminal, bool)
    hit, end = _gather(target, s2), _gather(terminal, s2)
    cost = np.minimum(r, 0.0)
    v = np.full(target.shape, -np.inf)  # best sum from each state
    for _ in range(s2.shape[1] + 1):
        g = np.where(hit, r, np.where(end, -np.inf, cost + _gather(v, s2)))
        new = np.where(terminal, -np.inf, g.max(axis=2))
        if np.array_equal(new, v):
            break
        v = new
    return g


def reach_bound(next_state: np.ndarray, tasks: TaskArrays, gamma: float) -> np.ndarray:
    """``[T, S, A]`` upper bound of each task's optimal action values (module docstring).

    Args:
      next_state: ``[S, A]`` successors.
      tasks: stacked task arrays (``[T, S]`` fields).
      gamma: the learners' discount in ``[0, 1]``.

    Returns:
      ``[T, S, A]`` float64 ``U >= Q*``.

    Raises:
      JaxlrlError: ``gamma = 1`` while a non-target state pays a positive reward (no finite
        bound).
    """
    r, s2 = _move_rewards(next_state, tasks)
    target = np.asarray(tasks.target, bool) & np.asarray(tasks.terminal, bool)
    reward = np.asarray(tasks.reward, np.float64)
    extra = np.maximum(np.where(target, -np.inf, reward).max(axis=1, initial=0.0), 0.0)
    if np.any(extra > 0) and gamma >= 1.0:
        raise JaxlrlError(
            "a non-target state pays a positive reward and gamma = 1: no finite bound",
            field="gamma",
        )
    extra = np.where(extra > 0, extra / max(1.0 - gamma, 1e-300), 0.0)[:, None, None]
    d2 = _gather(_distances(next_state, tasks), s2)
    g = _best_sum(r, s2, tasks)
    end = _gather(np.asarray(tasks.terminal, bool), s2)
    far = float(gamma) ** np.maximum(d2, 0).astype(np.float64) * np.maximum(g, 0.0)
    return np.where(end, r, np.where(d2 < 0, 0.0, far)) + extra
