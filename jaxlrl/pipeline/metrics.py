"""Numbers a plan is judged by: novelty of a pose, joint steps, path return and smoothness.

All functions take and return numpy (host) values; joints are FK positions in the body frame
(data units).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxlrl.motion import Dataset, fk_numpy
from jaxlrl.rl import Box, TaskArrays, box_distance

#: A retraction is a move away from the target by more than this fraction of the straight
#: distance from the start to where the effector enters the target (see
#: :func:`strike_quality`).
RETRACTION_FRACTION = 0.1

__all__ = [
    "RETRACTION_FRACTION",
    "DataKinematics",
    "data_kinematics",
    "joint_step",
    "move_steps",
    "novelty",
    "path_return",
    "path_smoothness",
    "pose_steps",
    "strike_quality",
    "terminal_novelty",
]


def pose_steps(joints: np.ndarray) -> np.ndarray:
    """RMS joint displacement between consecutive frames.

    Args:
      joints: ``[N, J, 3]`` joint positions.

    Returns:
      ``[N - 1]`` RMS over joints of each frame-to-frame displacement.
    """
    return np.sqrt(np.mean(np.sum(np.diff(joints, axis=0) ** 2, -1), -1))


def move_steps(joints: np.ndarray, next_state: np.ndarray) -> np.ndarray:
    """RMS joint displacement of every grid move (the unit of :func:`pose_steps`).

    Args:
      joints: ``[S, J, 3]`` joint positions of the grid poses.
      next_state: ``[S, A]`` successor of each state and action.

    Returns:
      ``[S, A]`` RMS over joints of the displacement from ``s`` to ``next_state[s, a]``.
    """
    joints = np.asarray(joints, dtype=np.float64)
    nxt = np.asarray(next_state)
    return np.sqrt(np.mean(np.sum((joints[nxt] - joints[:, None]) ** 2, -1), -1))


def joint_step(joints: np.ndarray, seq_starts: np.ndarray) -> float:
    """Median RMS joint displacement between consecutive frames of the same sequence.

    Args:
      joints: ``[N, J, 3]`` joint positions of all frames.
      seq_starts: ``[P]`` first frame of each sequence.

    Returns:
      The median of the non-zero steps (1.0 when no frame moves).
    """
    ends = np.r_[seq_starts[1:], len(joints)]
    steps = [pose_steps(joints[s:e]) for s, e in zip(seq_starts, ends) if e - s > 1]
    steps = np.concatenate(steps) if steps else np.zeros(1)
    return float(np.median(steps[steps > 0])) if np.any(steps > 0) else 1.0


class DataKinematics(NamedTuple):
    """The training data's forward kinematics, computed once per run
    (:func:`data_kinematics`) and handed to everything that measures against the data: the
    move limit, terminal novelty, path smoothness, the punches' frame spacing (and, through
    :attr:`jaxlrl.pipeline.plan.PlanResult.kinematics`, the figures)."""

    joints: np.ndarray  # [N, J, 3] FK of every training frame (body frame, data units)
    step: float  # the data's median frame step (:func:`joint_step`)


def data_kinematics(dataset: Dataset) -> DataKinematics:
    """FK of every frame of ``dataset`` and its median frame step within sequences."""
    joints = fk_numpy(dataset.skeleton, dataset.Y)
    return DataKinematics(joints, joint_step(joints, np.asarray(dataset.seq_starts)))


def novelty(joints: np.ndarray, data_joints: np.ndarray, step: float) -> float:
    """Nearest-frame RMS joint distance of one pose, in units of ``step``.

    Args:
      joints: ``[J, 3]`` joint positions of the pose.
      data_joints: ``[N, J, 3]`` joint positions of the training frames.
      step: the distance unit (:func:`joint_step` of the training data).

    Returns:
      ``min_n RMS(joints - data_joints[n]) / step``.
    """
    d = np.sqrt(np.mean(np.sum((data_joints - joints[None]) ** 2, -1), -1))
    return float(d.min()) / step


def terminal_novelty(
    pose: np.ndarray, dataset: Dataset, data_joints: np.ndarray | None = None
) -> float:
    """How new a pose is: RMS joint distance (FK, body frame) to the nearest training frame
    divided by the median RMS joint step between consecutive training frames.

    A value above 1 means the pose is farther from every training frame than the data moves
    in one frame: it was synthesised by the latent model, not replayed.

    Args:
      pose: ``[D]`` pose (data units).
      dataset: the training data.
      data_joints: ``[N, J, 3]`` FK of ``dataset.Y`` if already computed.

    Returns:
      The novelty (>= 0).
    """
    if data_joints is None:
        data_joints = fk_numpy(dataset.skeleton, dataset.Y)
    j = fk_numpy(dataset.skeleton, np.asarray(pose)[None])[0]
    return novelty(j, data_joints, joint_step(data_joints, np.asarray(dataset.seq_starts)))


def path_return(path: np.ndarray, length: int, task_arrays: TaskArrays, gamma: float) -> float:
    """Discounted return of a greedy path (reward of each entered state).

    Args:
      path: ``[L]`` grid states (``-1`` padding).
      length: number of valid entries of ``path``.
      task_arrays: the task's arrays (``reward [S]``).
      gamma: discount.

    Returns:
      ``sum_t gamma^t reward[path[t + 1]]``.
    """
    reward = np.asarray(task_arrays.reward)
    states = np.asarray(path)[1 : int(length)]
    states = states[states >= 0]
    return float(np.sum(reward[states] * gamma ** np.arange(len(states))))


def path_smoothness(joints: np.ndarray, ref_step: float) -> dict[str, float]:
    """RMS joint steps along a planned path in units of the data's median frame step.

    Args:
      joints: ``[T, J, 3]`` joint positions along the path.
      ref_step: the unit (:func:`joint_step` of the training data).

    Returns:
      ``{"mean_pose_step": ..., "max_pose_step": ...}``.
    """
    steps = pose_steps(joints) if len(joints) > 1 else np.zeros(1)
    return {
        "mean_pose_step": float(steps.mean() / ref_step),
        "max_pose_step": float(steps.max() / ref_step),
    }


def strike_quality(
    effector: np.ndarray,
    in_target: np.ndarray,
    target: Box,
    *,
    fraction: float = RETRACTION_FRACTION,
) -> tuple[float | None, int | None]:
    """How direct a planned strike is, up to where the effector enters the target.

    Args:
      effector: ``[T, 3]`` effector positions along the path (the task's units).
      in_target: ``[T]`` bool, the path's state is a target state.
      target: the target box.
      fraction: the retraction threshold as a fraction of the straight distance.

    Returns:
      ``(directness, retractions)``: the straight distance from the start to the entry
      point over the effector's path length between them (1 for a straight strike, 1 when
      it does not move), and the number of times the effector's distance to the target rose
      more than ``fraction`` × that straight distance above its smallest value so far (one
      count per excursion: a new smallest value ends it). ``(None, None)`` when the path
      never enters the target.
    """
    eff = np.asarray(effector, np.float64)
    hit = np.flatnonzero(np.asarray(in_target, bool))
    if hit.size == 0:
        return None, None
    seg = eff[: int(hit[0]) + 1]
    straight = float(np.linalg.norm(seg[-1] - seg[0]))
    length = float(np.sum(np.linalg.norm(np.diff(seg, axis=0), axis=-1)))
    directness = straight / length if length > 0 else 1.0
    dist = box_distance(seg, target)
    thr = fraction * straight
    best, away, count = np.inf, False, 0
    for d in dist:
        if d < best:
            best, away = d, False
        elif d > best + thr and not away:
            away, count = True, count + 1
    return directness, count
