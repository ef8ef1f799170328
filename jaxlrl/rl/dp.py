"""The exact optimum of a grid task: value iteration on the known, deterministic MDP.

The planner's MDP is fully known (``next_state``, per-state rewards, terminal and blocked
maps), so the optimal action values on the same rewards the learners see are one fixed-point
iteration away. They serve as an oracle for SARSA(λ) (the return of a learner's greedy path
over the optimal return) and as an instant planner (the greedy path under ``Q*``).

Transitions follow the learner's environment step exactly (``jaxlrl.rl.learners``): a move
``a`` from ``s`` leads to ``s' = next_state[s, a]``; if ``s'`` is blocked the agent stays
(``s' = s``) and receives ``reward[s] + penalty[next_state[s, a]]``, else ``reward[s']``; the
episode ends when ``s'`` is terminal (no bootstrap):

    Q*(s, a) = r(s, a) + γ · [s' not terminal] · max_a' Q*(s', a').

References:
  Bellman (1957); Sutton & Barto (2018), Sec. 4.4 (value iteration).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

if TYPE_CHECKING:  # types only: dp reads the arrays' fields, nothing else
    from jaxlrl.rl.grid import GridMDP
    from jaxlrl.rl.tasks import TaskArrays

__all__ = ["DPResult", "bellman_backup", "value_iteration", "optimal_return"]


class DPResult(NamedTuple):
    """Value iteration's output for ``T`` tasks (stacked along the leading axis).

    Attributes:
      q: ``[T, S, A]`` optimal action values.
      v: ``[T, S]`` optimal state values ``max_a q``.
      iters: ``[T]`` sweeps run.
      residual: ``[T]`` last sup-norm change of ``v`` (0 for an exact fixed point).
    """

    q: jax.Array  # [T, S, A]
    v: jax.Array  # [T, S]
    iters: jax.Array  # [T] int32
    residual: jax.Array  # [T]


def _transitions(next_state, reward, terminal, blocked, penalty):
    """Per ``(s, a)``: the reward, the state reached and whether it ends the episode."""
    s = jnp.arange(next_state.shape[0])[:, None]
    s2 = next_state
    blk = blocked[s2]
    r = jnp.where(blk, reward[s] + penalty[s2], reward[s2])
    s2 = jnp.where(blk, s, s2)
    return r, s2, terminal[s2]


def bellman_backup(
    v: jax.Array, r: jax.Array, s2: jax.Array, term: jax.Array, gamma: float
) -> jax.Array:
    """One Bellman optimality backup ``Q(s, a) = r + γ [¬term] v(s')``.

    Args:
      v: ``[S]`` state values.
      r: ``[S, A]`` rewards of each move.
      s2: ``[S, A]`` states reached.
      term: ``[S, A]`` bool, the move ends the episode.
      gamma: discount.

    Returns:
      ``[S, A]`` action values.
    """
    return r + jnp.where(term, 0.0, gamma * v[s2])


def solve_one(next_state, task, gamma, tol, max_iters):
    r, s2, term = _transitions(next_state, task.reward, task.terminal, task.blocked, task.penalty)
    S, A = next_state.shape

    def cond(carry):
        _, _, it, res = carry
        return (it < max_iters) & (res > tol)

    def body(carry):
        v, _, it, _ = carry
        q = bellman_backup(v, r, s2, term, gamma)
        v_new = jnp.max(q, axis=1)
        return v_new, q, it + 1, jnp.max(jnp.abs(v_new - v))

    init = (
        jnp.zeros(S, r.dtype),
        jnp.zeros((S, A), r.dtype),
        jnp.zeros((), jnp.int32),
        jnp.asarray(jnp.inf, r.dtype),
    )
    v, q, it, res = jax.lax.while_loop(cond, body, init)
    return q, v, it, res


@jax.jit
def solve_batch(next_state, tasks, gamma, tol, max_iters):
    return jax.vmap(solve_one, in_axes=(None, 0, None, None, None))(
        next_state, tasks, gamma, tol, max_iters
    )


def value_iteration(
    mdp: GridMDP, tasks: TaskArrays, gamma: float, *, tol: float = 1e-10, max_iters: int = 10_000
) -> DPResult:
    """Optimal action values of ``T`` tasks on one MDP, in one jit (vmapped over tasks).

    Starting from ``V = 0``, sweeps ``V ← max_a Q(V)`` until the sup-norm change is at most
    ``tol`` or ``max_iters`` sweeps ran (``max_iters = H`` with ``tol = 0`` gives the optimal
    ``H``-step values).

    Args:
      mdp: the grid MDP (``next_state [S, A]``).
      tasks: stacked task arrays (``[T, S]`` fields; see ``rl.stack_tasks``).
      gamma: discount, ``0 <= gamma < 1`` (or ``gamma = 1`` with a finite ``max_iters``).
      tol: stopping tolerance on the sup-norm change of ``V``.
      max_iters: sweep limit.

    Returns:
      :class:`DPResult` (float64 when x64 is enabled).
    """
    next_state = jnp.asarray(mdp.next_state, jnp.int32)
    chex.assert_rank(next_state, 2)
    dt = jnp.result_type(float)
    arrays = type(tasks)(*(jnp.asarray(f) for f in tasks))
    chex.assert_rank(arrays.reward, 2)
    arrays = arrays._replace(reward=arrays.reward.astype(dt), penalty=arrays.penalty.astype(dt))
    q, v, it, res = solve_batch(
        next_state,
        arrays,
        jnp.asarray(gamma, dt),
        jnp.asarray(tol, dt),
        jnp.asarray(max_iters, jnp.int32),
    )
    return DPResult(q=q, v=v, iters=it, residual=res)


def optimal_return(result: DPResult, starts) -> np.ndarray:
    """``[T]`` optimal discounted return ``V*(start_t)`` of each task from its start state."""
    starts = np.asarray(starts, np.int64)
    return np.asarray(result.v)[np.arange(len(starts)), starts]
