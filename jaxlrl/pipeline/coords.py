"""Coordinate readings of task boxes: which origin and which unit a task file's numbers mean.

The paper gives its boxes — (a) target (-2,12,18)–(2,15,23) with obstacle (-2,12,18)–(0,15,23),
(b) (-2,12,18)–(0,15,23), (c) (-2,15,18)–(2,16,23), (d) (-2,18,18)–(0,20,23) — and the
Figure 6 threshold "z > 15", but states neither units nor origin. A *reading* fixes both:

* ``frame``: ``"ground"`` — the body frame as the data is stored (origin on the ground below
  the sequence's first root position, y up, +z the facing direction); ``"root"`` — the same
  axes with the origin at each pose's root (pelvis) joint, so a box sits at a height above
  the pelvis and a distance in front of it whatever the stance (a crouch lowers the pelvis).
* ``units``: ``"data"`` (the skeleton's own length unit), ``"inch"``, ``"cm"`` or ``"m"``,
  converted with the skeleton's :attr:`~jaxlrl.motion.Skeleton.length_unit`, its data units
  per inch, which every rig knows: an ASF's ``:units length`` (CMU: ``length 0.45``, so
  inches = data / 0.45), a BVH's declared or inferred unit (cm: 2.54, m: 0.0254, inch: 1;
  :func:`jaxlrl.motion.load_bvh_rig`). The body frame is y up, +z facing on every rig (a
  BVH rig's facing and up axis are detected or declared when it is read).

Points are mapped into the task's reading, and the boxes are tested there, so a task file's
numbers are used exactly as written.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxlrl.errors import JaxlrlError

__all__ = [
    "FRAMES",
    "UNITS",
    "Reading",
    "PAPER_READING",
    "DATA_READING",
    "READINGS",
    "unit_scale",
    "to_reading",
]

#: Task-box origins (see the module docstring).
FRAMES = ("ground", "root")
#: Task-box length units.
UNITS = ("data", "inch", "cm", "m")
_INCH_M = 0.0254


@dataclasses.dataclass(frozen=True)
class Reading:
    """An origin and a unit for task boxes.

    Attributes:
      frame: ``"ground"`` or ``"root"``.
      units: ``"data"``, ``"inch"``, ``"cm"`` or ``"m"``.
    """

    frame: str = "root"
    units: str = "inch"

    def __post_init__(self):
        if self.frame not in FRAMES:
            raise JaxlrlError(f"expected one of {list(FRAMES)}, got {self.frame!r}", field="frame")
        if self.units not in UNITS:
            raise JaxlrlError(f"expected one of {list(UNITS)}, got {self.units!r}", field="units")

    @property
    def name(self) -> str:
        return f"{self.units} from the {self.frame}"

    def to_dict(self) -> dict:
        return {"frame": self.frame, "units": self.units}


#: The reading task files use by default: inches from the pelvis (see the README's table).
PAPER_READING = Reading("root", "inch")
#: The data's own units and origin (the reading used before task files had ``frame``/``units``).
DATA_READING = Reading("ground", "data")
#: Every reading evaluated for the paper's boxes.
READINGS = (DATA_READING, Reading("root", "data"), PAPER_READING, Reading("ground", "inch"))


def unit_scale(units: str, length_unit: float) -> float:
    """Factor taking skeleton data units to ``units`` (data = inches × ``length_unit``; any
    rig: ASF ``length 0.45``, BVH cm ``2.54``, m ``0.0254``)."""
    if not (np.isfinite(length_unit) and length_unit > 0):
        raise JaxlrlError(
            f"expected a positive skeleton length unit, got {length_unit!r}", field="length_unit"
        )
    inches = 1.0 / length_unit
    return {"data": 1.0, "inch": inches, "cm": inches * _INCH_M * 100.0, "m": inches * _INCH_M}[
        Reading("root", units).units
    ]


def to_reading(points, root, reading: Reading, length_unit: float) -> np.ndarray:
    """Body-frame points (data units) in a reading's origin and unit.

    Args:
      points: ``[S, ..., 3]`` points per state (e.g. the fist ``[S, 3]`` or the arm
        ``[S, K, 3]``), body frame, data units.
      root: ``[S, 3]`` root (pelvis) joint of each state's pose.
      reading: the reading.
      length_unit: the skeleton's ASF ``:units length``.

    Returns:
      ``points`` in the reading, float64, same shape.
    """
    points = np.asarray(points, np.float64)
    if reading.frame == "root":
        root = np.asarray(root, np.float64)
        if root.shape != (points.shape[0], 3):
            raise JaxlrlError(
                f"expected root positions of shape [{points.shape[0]}, 3], got {root.shape}",
                field="root",
            )
        points = points - root.reshape((points.shape[0],) + (1,) * (points.ndim - 2) + (3,))
    return points * unit_scale(reading.units, length_unit)


def box_counts(
    joints: np.ndarray,
    variance: np.ndarray,
    confident_below: float,
    boxes: dict[str, tuple],
    reading: Reading,
    *,
    effector: int,
    length_unit: float,
    data_joints: np.ndarray | None = None,
) -> dict[str, dict[str, int]]:
    """How many grid states (all, and confident ones) put the effector inside each box.

    Args:
      joints: ``[S, J, 3]`` FK joints of the grid poses (body frame, data units; joint 0 is
        the root).
      variance: ``[S]`` GP variance of the grid poses.
      confident_below: a state is confident when its variance is at most this (e.g. the 95th
        percentile of the variance at the training data's latent points).
      boxes: name → ``(lo [3], hi [3])`` in the reading.
      reading: the boxes' origin and units.
      effector: joint index of the effector (e.g. the left fist).
      length_unit: the skeleton's ASF length unit.
      data_joints: ``[N, J, 3]`` FK joints of the training frames, to count them too.

    Returns:
      name → ``{"states", "confident_states"[, "data_frames"]}``.
    """
    eff = to_reading(joints[:, effector], joints[:, 0], reading, length_unit)
    confident = np.asarray(variance) <= confident_below
    data = None
    if data_joints is not None:
        data = to_reading(data_joints[:, effector], data_joints[:, 0], reading, length_unit)
    out = {}
    for name, (lo, hi) in boxes.items():
        lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
        inside = np.all((eff >= lo) & (eff <= hi), axis=-1)
        row = {"states": int(inside.sum()), "confident_states": int((inside & confident).sum())}
        if data is not None:
            row["data_frames"] = int(np.all((data >= lo) & (data <= hi), axis=-1).sum())
        out[name] = row
    return out
