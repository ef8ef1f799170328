"""Segment–box intersection (the slab test), batched over grid states and arm segments.

An obstacle is hit when any part of the arm passes through it, not only a joint: each arm
segment ``p0 → p1`` (clavicle–shoulder–elbow–wrist–hand–fist) is clipped against the box's
three slabs ``lo_k ≤ p0_k + t (p1_k − p0_k) ≤ hi_k``; the segment meets the box iff the
intersection of the three parameter intervals with ``[0, 1]`` is non-empty.

References:
  Kay & Kajiya (1986), "Ray tracing complex scenes" (the slab method); Williams et al. (2005),
  "An efficient and robust ray-box intersection algorithm".
"""

from __future__ import annotations

import numpy as np

__all__ = ["segments_hit_box", "chain_hits_box"]


def segments_hit_box(p0, p1, lo, hi) -> np.ndarray:
    """Whether each segment ``p0 → p1`` meets the closed box ``[lo, hi]``.

    Args:
      p0, p1: ``[..., 3]`` segment end points.
      lo, hi: ``[3]`` box corners (``lo <= hi``).

    Returns:
      ``[...]`` bool; a segment touching the box surface counts as a hit, and a degenerate
      segment (``p0 == p1``) is a point test.
    """
    p0 = np.asarray(p0, np.float64)
    d = np.asarray(p1, np.float64) - p0
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    flat = d == 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - p0) / d
        t2 = (hi - p0) / d
    t_near = np.where(flat, -np.inf, np.minimum(t1, t2))
    t_far = np.where(flat, np.inf, np.maximum(t1, t2))
    # a segment parallel to a slab is inside it for all t, or for none
    outside = flat & ((p0 < lo) | (p0 > hi))
    t_enter = np.maximum(t_near.max(axis=-1), 0.0)
    t_exit = np.minimum(t_far.min(axis=-1), 1.0)
    return (t_enter <= t_exit) & ~outside.any(axis=-1)


def chain_hits_box(points, lo, hi) -> np.ndarray:
    """Whether a chain of points (e.g. the arm's joints) passes through a box.

    Args:
      points: ``[S, K, 3]`` chain per state (``K >= 1``; consecutive points are segments).
      lo, hi: ``[3]`` box corners.

    Returns:
      ``[S]`` bool: any segment (or, for ``K = 1``, the point) meets the box.
    """
    points = np.asarray(points, np.float64)
    if points.shape[1] == 1:
        return segments_hit_box(points[:, 0], points[:, 0], lo, hi)
    return segments_hit_box(points[:, :-1], points[:, 1:], lo, hi).any(axis=1)
