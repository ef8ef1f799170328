"""Array types of :mod:`jaxlrl.rl` (NamedTuple pytrees; sizes come from the shapes).

One module holds them so that grid, tasks, learners, batch and io share them without
importing each other. Shape legend: ``B`` learners (tasks × seeds), ``E`` episodes, ``S``
grid states, ``A`` actions, ``K`` ring-buffer slots or body points, ``L`` greedy path
length, ``Q`` latent dims.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np

from jaxlrl.settings import config_from_dict

__all__ = [
    "BatchResult",
    "BatchState",
    "BlockEvent",
    "DenseTrace",
    "GridMDP",
    "LearnerState",
    "SparseTrace",
    "TaskArrays",
    "config_from_dict",
]


class GridMDP(NamedTuple):
    """Arrays of the deterministic grid MDP (a pytree; sizes come from the shapes).

    Attributes:
      next_state: ``[S, A]`` int32 successor of each state/action (border: stay).
      coords: ``[S, 2]`` int32 grid indices ``(ix, iy)`` of each state.
      points: ``[S, Q]`` latent coordinates of each state (Q = 2 usually).
      variance: ``[S]`` predictive variance of the latent model at each state.
      effector: ``[S, 3]`` effector (e.g. left fist) position, body frame, data units.
      body_points: ``[S, K, 3]`` a chain of body points checked against obstacles:
        consecutive points are segments (e.g. the arm, thorax end → shoulder → elbow →
        wrist → hand → fist); :func:`jaxlrl.rl.compile_task` appends the effector as the
        chain's last point and flags a state when any segment meets an obstacle box
        (``K = 1`` and the effector alone: a point test).
    """

    next_state: jax.Array  # [S, A] int32
    coords: jax.Array  # [S, 2] int32
    points: jax.Array  # [S, Q]
    variance: jax.Array  # [S]
    effector: jax.Array  # [S, 3]
    body_points: jax.Array  # [S, K, 3]

    @property
    def num_states(self) -> int:
        return int(np.shape(self.next_state)[0])

    @property
    def num_actions(self) -> int:
        return int(np.shape(self.next_state)[1])


class TaskArrays(NamedTuple):
    """One task as per-state arrays (stack along a leading ``[T]`` axis for batches).

    Attributes:
      reward: ``[S]`` reward of entering each state.
      terminal: ``[S]`` bool, entering ends the episode.
      blocked: ``[S]`` bool, moves into the state are refused (``"block"`` mode).
      penalty: ``[S]`` extra reward (<= 0) paid when a move into the state is refused.
      target: ``[S]`` bool, the effector is inside the target (and no obstacle is hit).
      obstacle: ``[S]`` bool, a body point is inside an obstacle.
    """

    reward: jax.Array  # [S] float
    terminal: jax.Array  # [S] bool
    blocked: jax.Array  # [S] bool
    penalty: jax.Array  # [S] float
    target: jax.Array  # [S] bool
    obstacle: jax.Array  # [S] bool


class DenseTrace(NamedTuple):
    """Eligibility trace of every state/action pair."""

    e: jax.Array  # [S, A]


class SparseTrace(NamedTuple):
    """Eligibility traces of the last ``K`` visited pairs (a ring buffer)."""

    s: jax.Array  # [K] int32 states of the last K visited pairs
    a: jax.Array  # [K] int32 actions
    e: jax.Array  # [K] trace values
    ptr: jax.Array  # [] int32 next slot


class LearnerState(NamedTuple):
    """State of one learner (batch it with a leading ``B`` axis).

    Attributes:
      q: ``[S, A]`` action values.
      trace: :class:`DenseTrace` or :class:`SparseTrace`.
      s, a: current state and chosen action (int32 scalars).
      t: steps taken in the current episode.
      ep: episodes completed.
      ret: undiscounted return of the current episode so far.
      steps: ``[E]`` int32 length of each completed episode.
      returns: ``[E]`` undiscounted return of each completed episode.
    """

    q: jax.Array  # [S, A]
    trace: DenseTrace | SparseTrace
    s: jax.Array  # [] int32
    a: jax.Array  # [] int32
    t: jax.Array  # [] int32
    ep: jax.Array  # [] int32
    ret: jax.Array  # []
    steps: jax.Array  # [E] int32
    returns: jax.Array  # [E]


class BatchState(NamedTuple):
    """Everything a run carries between blocks (all leaves have a leading ``B`` axis).

    Attributes:
      learner: the batched :class:`LearnerState`.
      path: ``[B, L]`` int32 greedy path at the last evaluation (``-1`` padded; ``-2``
        before the first evaluation).
      converged: ``[B]`` int32 episodes completed at the first evaluation whose greedy path
        equals every later one (so far).
      greedy_return: ``[B, n_evals]`` discounted return (learner's γ and dtype) of the
        greedy path at each evaluation of the run (``jaxlrl.rl.batch.eval_episodes``);
        NaN where not yet evaluated.
    """

    learner: LearnerState
    path: jax.Array  # [B, L] int32
    converged: jax.Array  # [B] int32
    greedy_return: jax.Array  # [B, n_evals]


class BatchResult(NamedTuple):
    """Outputs of :func:`jaxlrl.rl.run_batch` (numpy arrays).

    Attributes:
      q: ``[B, S, A]`` final action values.
      steps: ``[B, E]`` steps per episode.
      returns: ``[B, E]`` undiscounted return per episode.
      path: ``[B, L]`` greedy path from the start (state ids, ``-1`` padded).
      path_len: ``[B]`` number of states in ``path``.
      success: ``[B]`` bool, the greedy path ends in a target state.
      converged_episode: ``[B]`` episodes after which the greedy path stopped changing
        (resolution ``eval_every``).
      task_index: ``[B]`` task of each learner.
      seed: ``[B]`` index into ``seeds`` of each learner.
      greedy_returns: ``[B, n_evals]`` discounted return (γ of the config, its dtype) of
        the greedy path at each evaluation: the rewards of :func:`jaxlrl.rl.env_step` along
        it (a refused move pays ``reward[s] + penalty[s2]``), up to its terminal state.
      eval_episodes: ``[n_evals]`` int32 episodes completed at each evaluation
        (``eval_every, 2 * eval_every, …, episodes``).
      converged_return_episode: ``[B]`` int32 first evaluation episode after which the
        greedy return stays within 1 % of its final value
        (:func:`jaxlrl.rl.batch.return_convergence`).
    """

    q: np.ndarray
    steps: np.ndarray
    returns: np.ndarray
    path: np.ndarray
    path_len: np.ndarray
    success: np.ndarray
    converged_episode: np.ndarray
    task_index: np.ndarray
    seed: np.ndarray
    greedy_returns: np.ndarray
    eval_episodes: np.ndarray
    converged_return_episode: np.ndarray


class BlockEvent(NamedTuple):
    """What :func:`jaxlrl.rl.run_batch` hands its ``on_block`` hook after each evaluation.

    Attributes:
      state: the :class:`BatchState` after the block, with a leading axis ``Bp >= B``
        (rows ``B:`` pad the batch to a multiple of the device count; they repeat learner 0
        and are dropped from the result).
      episodes_done: episodes every learner has completed (the block's end).
      episodes_before: episodes completed before this block.
      episodes_total: episodes of the whole run (``cfg.episodes``; an adaptive budget's cap).
      num_learners: ``B`` (tasks × seeds).
      batch_sizes: working-batch sizes the block ran in lockstep (more than one when the
        batch was compacted).
      final: the run ends after this block (its cap, or an adaptive budget that settled).
    """

    state: BatchState
    episodes_done: int
    episodes_before: int
    episodes_total: int
    num_learners: int
    batch_sizes: tuple[int, ...]
    final: bool = False
