"""Exports of a pose sequence in the source's own units and frame rate.

A sequence of a dataset lives at the dataset's frame rate (punches are resampled to 30 fps)
and in the rig's data units. An export goes back to what the capture was:

- frame rate: the capture's own (:attr:`~jaxlrl.motion.Dataset.capture_fps`: 120 fps for
  CMU, the ``Frame Time`` of a BVH), by linear resampling of the channels;
- an ASF rig: the AMC in the ASF's data units (what the ASF file reads back), and a BVH in
  **inches**, the real unit the ASF ``:units length`` scales (CMU: value / 0.45 inches), so
  any BVH reader (and ``jaxlrl fit --bvh``, which infers inches from the standing height)
  gets real lengths;
- a BVH rig: a BVH in its own hierarchy, channel order, up axis and length unit.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion.amc import save_amc
from jaxlrl.motion.bvh import save_bvh
from jaxlrl.motion.segment import resample
from jaxlrl.motion.skeleton import Skeleton

__all__ = ["bvh_export_scale", "bvh_export_unit", "export_poses"]


def bvh_export_scale(skeleton: Skeleton) -> float:
    """Factor from data units to the unit an exported BVH is written in: 1 for a BVH rig
    (its own unit), ``1 / length_unit`` for an ASF rig (inches)."""
    return 1.0 if skeleton.source_format == "bvh" else 1.0 / float(skeleton.length_unit)


def bvh_export_unit(skeleton: Skeleton) -> str:
    """The length unit of an exported BVH, in words (``"inch"``, ``"cm"``, ...)."""
    if skeleton.source_format == "bvh":
        return skeleton.unit or "the file's unit"
    return "inch"


def export_poses(
    stem: str | os.PathLike,
    skeleton: Skeleton,
    poses,
    *,
    fps: float,
    source_fps: float | None = None,
) -> list[Path]:
    """Write poses ``[F, D]`` (at ``fps``) as ``<stem>.bvh`` (and ``<stem>.amc`` for an ASF
    rig) at the capture's frame rate ``source_fps`` (``None``: ``fps``).

    Args:
      stem: output path without its suffix.
      skeleton: the rig the poses belong to.
      poses: [F, D] channel values (data units, degrees; root angles unwrapped).
      fps: the poses' frame rate.
      source_fps: the rate to write at (the capture's own).

    Returns:
      the paths written (AMC first when there is one).

    Raises:
      JaxlrlError: a bad shape, non-finite poses, or a non-positive frame rate.
    """
    poses = np.asarray(poses, np.float64)
    if poses.ndim != 2 or poses.shape[1] != skeleton.n_channels or len(poses) == 0:
        raise JaxlrlError(
            f"expected poses of shape [F, {skeleton.n_channels}], got {poses.shape}",
            field="poses",
        )
    rate = float(fps if source_fps is None else source_fps)
    for name, v in (("fps", fps), ("source_fps", rate)):
        if not (np.isfinite(v) and v > 0):
            raise JaxlrlError(f"expected a positive frame rate, got {v!r}", field=name)
    out = resample(poses, float(fps), rate)
    stem = Path(stem)
    written = []
    if skeleton.source_format != "bvh":
        amc = stem.with_suffix(".amc")
        save_amc(amc, skeleton, out)
        written.append(amc)
    bvh = stem.with_suffix(".bvh")
    save_bvh(bvh, skeleton, out, fps=rate, scale=bvh_export_scale(skeleton))
    written.append(bvh)
    return written
