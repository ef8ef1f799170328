"""The grid environment step, written for one learner (gymnax style: arrays in, arrays out).

``env_step(mdp, task, s, a)`` moves deterministically along ``mdp.next_state``; a move into a
blocked state is refused (the agent stays, and is paid the reward of its current state plus
the blocked state's penalty); otherwise the reward is that of the state entered. ``done`` is
``True`` on entering a terminal state (time-limit truncation is the learner's business).

References:
  Reinforcement Learning in Latent Space, Sec. 4 (states, moves and reward of entering).
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from jaxlrl.rl.types import GridMDP, TaskArrays

__all__ = ["env_step"]


def env_step(
    mdp: GridMDP, task: TaskArrays, s: jax.typing.ArrayLike, a: jax.typing.ArrayLike
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """One deterministic move of the grid MDP.

    Args:
      mdp: the grid MDP (only ``next_state [S, A]`` int32 is read).
      task: one task (``[S]`` fields; ``reward``, ``terminal``, ``blocked``, ``penalty``).
      s: int32 scalar current state.
      a: int32 scalar action.

    Returns:
      ``(s2, r, done)``: the next state (int32 scalar), the reward (dtype of
      ``task.reward``) and whether ``s2`` is terminal (bool scalar).
    """
    chex.assert_rank([mdp.next_state, task.reward], [2, 1])
    s2 = mdp.next_state[s, a]
    blk = task.blocked[s2]
    r = jnp.where(blk, task.reward[s] + task.penalty[s2], task.reward[s2])
    s2 = jnp.where(blk, s, s2)
    return s2, r, task.terminal[s2]
