"""Retiming a pose path so it plays at the capture's speed: arc-length resampling in pose space
and guard holds (numpy, no model: the caller evaluates poses at the returned parameters).

Shape legend: ``M`` dense samples of a path, ``F`` output frames, ``J`` joints.
"""

from __future__ import annotations

import numpy as np

from jaxlrl.errors import JaxlrlError

__all__ = ["arc_length", "arc_length_params", "hold_ends"]


def arc_length(joints: np.ndarray) -> np.ndarray:
    """Cumulative pose-space arc length along a dense path.

    The step between two samples is the RMS over joints of their displacement (the metric of
    :func:`jaxlrl.pipeline.pose_steps`, so a frame step of the data and a step along a path
    are measured alike).

    Args:
      joints: ``[M, J, 3]`` joint positions of the dense samples.

    Returns:
      ``[M]`` arc length from the first sample (``0`` first, non-decreasing).
    """
    joints = np.asarray(joints, np.float64)
    if joints.ndim != 3 or joints.shape[-1] != 3 or joints.shape[0] < 1:
        raise JaxlrlError(f"expected joints of shape [M, J, 3], got {joints.shape}", field="joints")
    steps = np.sqrt(np.mean(np.sum(np.diff(joints, axis=0) ** 2, -1), -1))
    return np.concatenate([[0.0], np.cumsum(steps)])


def arc_length_params(joints: np.ndarray, step: float) -> np.ndarray:
    """Fractional sample indices spaced evenly in arc length, no further apart than ``step``.

    With ``L`` the path's arc length, the path is cut into ``n = ceil(L / step)`` equal arcs
    (at least one), so consecutive output frames are ``L / n <= step`` apart along the path
    (and their chord no more than that).

    Args:
      joints: ``[M, J, 3]`` joint positions of a densely sampled path (dense enough that the
        path between two samples is close to straight).
      step: the wanted arc length per frame (e.g. the data's median frame step).

    Returns:
      ``[n + 1]`` fractional indices into the ``M`` samples, ``0`` first and ``M - 1`` last
      (``[0.0]`` for a path that does not move).
    """
    if not (np.isfinite(step) and step > 0):
        raise JaxlrlError(f"expected a positive frame step, got {step!r}", field="step")
    cum = arc_length(joints)
    total = float(cum[-1])
    if total <= 0.0:
        return np.zeros(1)
    n = max(1, int(np.ceil(total / step - 1e-9)))
    targets = np.linspace(0.0, total, n + 1)
    # keep the strictly increasing samples so np.interp's abscissa has no ties
    keep = np.r_[True, np.diff(cum) > 0]
    return np.interp(targets, cum[keep], np.arange(len(cum), dtype=np.float64)[keep])


def hold_ends(frames: np.ndarray, n: int) -> np.ndarray:
    """``frames [F, ...]`` with the first and the last repeated ``n`` more times each."""
    frames = np.asarray(frames)
    if n < 0:
        raise JaxlrlError(f"expected a hold of >= 0 frames, got {n}", field="hold")
    if n == 0 or len(frames) == 0:
        return frames
    return np.concatenate([np.repeat(frames[:1], n, 0), frames, np.repeat(frames[-1:], n, 0)])
