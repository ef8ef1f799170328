"""Rigs: a :class:`~jaxlrl.motion.skeleton.Skeleton` from a BVH hierarchy, joints found by
name across rigs (fists, arm chains, shoulders), facing direction, up axis and length unit.

A BVH joint j with parent p sits at ``X_j = X_p + G_p · OFFSET_j`` and turns its children by
``G_j = G_p · R_j`` (R_j its Euler channels, in the file's channel order). The ASF
semantics of :mod:`jaxlrl.motion.fk` place a bone's END at ``x_p + G_j · offset_j`` after its
own rotation, so each BVH joint becomes two bones: a dof-less bone along its OFFSET
(``"<name>@offset"``, kind ``"offset"``) and a zero-length bone carrying its channels (named
as in the file, kind ``"joint"``); an End Site is a dof-less bone (``"<parent>@end"``). The
root keeps its translation and Euler channels. The pose vector is then exactly the file's
MOTION row (channel names ``<joint>.rz`` ... in the file's order), and one FK serves ASF and
BVH rigs.

References:
  Meredith & Maddock, "Motion capture file formats explained" (2001), BVH section.
"""

from __future__ import annotations

import math

import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion.fk import rest_positions
from jaxlrl.motion.skeleton import Bone, Skeleton

__all__ = [
    "AXES",
    "EFFECTORS",
    "arm_chain",
    "arm_indices",
    "effector_index",
    "BVH_UNITS",
    "EFFECTOR_ALIASES",
    "arm_length",
    "arm_path",
    "axis_name",
    "axis_vector",
    "effector_joint",
    "find_joint",
    "hand_end",
    "infer_unit",
    "joint_choices",
    "rest_axes",
    "shoulder_joint",
    "skeleton_from_bvh",
    "snap",
    "standing_height",
    "upright",
]

#: Declared BVH length units -> data units per inch (``Skeleton.length_unit``).
BVH_UNITS = {"cm": 2.54, "m": 0.0254, "inch": 1.0}

#: Fist joint names tried in turn, per side (CMU, common BVH rigs, Mixamo, Unreal).
EFFECTOR_ALIASES = {
    "left": ("lhand", "lfingers", "LeftHand", "LeftWrist", "mixamorig:LeftHand", "hand_l"),
    "right": ("rhand", "rfingers", "RightHand", "RightWrist", "mixamorig:RightHand", "hand_r"),
}
#: Finger-base joint names: on a BVH rig whose hand joint (at the wrist) has no End Site,
#: the child joint of one of these names marks the hand's end (the knuckles; CMU's
#: ``lhand`` end).
FINGER_ALIASES = {
    "left": ("lfingers", "LeftHandIndex1", "LeftHandMiddle1", "LeftFingerBase", "index_01_l"),
    "right": ("rfingers", "RightHandIndex1", "RightHandMiddle1", "RightFingerBase", "index_01_r"),
}
#: Shoulder (clavicle) joint names, the start of the fallback search for a fist.
_SHOULDER_ALIASES = {
    "left": ("lclavicle", "LeftShoulder", "LeftCollar", "clavicle_l", "LeftClavicle"),
    "right": ("rclavicle", "RightShoulder", "RightCollar", "clavicle_r", "RightClavicle"),
}
_AXIS = {"X": "x", "Y": "y", "Z": "z"}
_EPS = 1e-9


# ---- BVH hierarchy -> Skeleton ----------------------------------------------------------
def _rot_order(channels) -> str:
    """Application order of a joint's rotation channels: BVH ``Zrotation Xrotation
    Yrotation`` is R = Rz·Rx·Ry (Y applied first) -> ``"YXZ"``; missing axes appended."""
    listed = "".join(c[0] for c in channels if c.endswith("rotation"))
    order = listed[::-1]
    return order + "".join(a for a in "XYZ" if a not in order)


def _dofs(channels) -> tuple[str, ...]:
    return tuple(("r" if c.endswith("rotation") else "t") + _AXIS[c[0]] for c in channels)


def skeleton_from_bvh(
    bvh,
    *,
    length_unit: float,
    unit: str,
    unit_source: str,
    name: str = "bvh",
    file: str | None = None,
) -> Skeleton:
    """The :class:`Skeleton` of a BVH hierarchy (see the module docstring).

    Args:
      bvh: a :class:`~jaxlrl.motion.bvh.BvhSkeleton`.
      length_unit: data units per inch (:data:`BVH_UNITS`).
      unit, unit_source: the unit in words and how it was found.
      name: the skeleton's name.
      file: the BVH file (error messages).

    Raises:
      JaxlrlError: a root without 3 position and 3 rotation channels, position channels
        below the root, or duplicate joint names.
    """
    names = bvh.names
    lines = getattr(bvh, "lines", ()) or (None,) * len(names)
    _check_bvh_names(names, file)
    rc = bvh.channels[0]
    root_pos = sorted(c for c in rc if c.endswith("position"))
    if root_pos != ["Xposition", "Yposition", "Zposition"] or _n_rotations(rc) != 3:
        raise JaxlrlError(
            f"root {names[0]!r} has channels {' '.join(rc) or '(none)'}; expected 3 position "
            "and 3 rotation channels",
            file=file,
            line=lines[0],
            field=names[0],
        )
    bones: list[Bone] = []
    for j in range(1, len(names)):
        bones += _joint_bones(bvh, j, len(bones) + 1, file=file, line=lines[j])
    seen: dict[int, int] = {}
    for p, off in bvh.end_sites:
        k = seen.get(p, 0)
        seen[p] = k + 1
        end = f"{names[p]}@end" + (str(k) if k else "")
        bones.append(_fixed_bone(len(bones) + 1, end, _joint_name(names, p), off, "end"))
    return Skeleton(
        name=name,
        length_unit=float(length_unit),
        angle_unit="deg",
        root_order=_dofs(rc),
        root_axis=_rot_order(rc),
        root_position=tuple(float(v) for v in bvh.offsets[0]),
        root_orientation=(0.0, 0.0, 0.0),
        bones=tuple(bones),
        source_format="bvh",
        unit=unit,
        unit_source=unit_source,
        root_name=names[0],
    )


def _n_rotations(channels) -> int:
    return len([c for c in channels if c.endswith("rotation")])


def _check_bvh_names(names, file: str | None) -> None:
    """Joint names are distinct and avoid the reserved ``@`` and ``root``."""
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise JaxlrlError(f"joint name {dup!r} is used twice", file=file, field=dup)
    clash = [n for n in names[1:] if "@" in n or n == "root"]
    if clash:
        raise JaxlrlError(
            f"joint name {clash[0]!r}: '@' and 'root' are reserved", file=file, field=clash[0]
        )


def _joint_name(names, j: int) -> str:
    return "root" if j == 0 else names[j]


def _fixed_bone(bone_id: int, name: str, parent: str, off, kind: str) -> Bone:
    """A dof-less bone along the rest vector ``off`` (a joint's OFFSET or an End Site)."""
    off = np.asarray(off, np.float64)
    length = float(np.linalg.norm(off))
    return Bone(
        id=bone_id,
        name=name,
        parent=parent,
        direction=tuple(float(v) for v in (off / length if length > 0 else off)),
        length=length,
        axis=(0.0, 0.0, 0.0),
        axis_order="XYZ",
        dofs=(),
        limits=(),
        kind=kind,
    )


def _joint_bones(bvh, j: int, first_id: int, *, file: str | None, line) -> list[Bone]:
    """BVH joint ``j`` (not the root) as two bones: its ``OFFSET`` (dof-less, ids from
    ``first_id``) and a zero-length bone carrying its rotation channels."""
    names, cs = bvh.names, bvh.channels[j]
    pos = [c for c in cs if c.endswith("position")]
    if pos:
        raise JaxlrlError(
            f"joint {names[j]!r} has position channels ({' '.join(pos)}); only the root "
            "may translate",
            file=file,
            line=line,
            field=names[j],
        )
    parent = _joint_name(names, bvh.parents[j])
    offset = _fixed_bone(first_id, f"{names[j]}@offset", parent, bvh.offsets[j], "offset")
    dofs = _dofs(cs)
    rotation = Bone(
        id=first_id + 1,
        name=names[j],
        parent=f"{names[j]}@offset",
        direction=(0.0, 0.0, 0.0),
        length=0.0,
        axis=(0.0, 0.0, 0.0),
        axis_order="XYZ",
        dofs=dofs,
        limits=((-math.inf, math.inf),) * len(dofs),
        rot_order=_rot_order(cs),
        kind="joint",
    )
    return [offset, rotation]


# ---- joints by name ---------------------------------------------------------------------
def _named(skeleton: Skeleton) -> list[str]:
    """Joint names a user may give: the file's joints, then its End Sites
    (``<joint>@end``; not the ``@offset`` helpers)."""
    joints = [n for n in skeleton.joint_names[1:] if "@" not in n]
    return joints + [b.name for b in skeleton.bones if b.kind == "end"]


def joint_choices(skeleton: Skeleton) -> list[str]:
    """What ``--effector`` accepts: the root, the file's joints and its End Sites."""
    return [skeleton.root_name] + _named(skeleton)


def _same_name(a: str, n: str) -> bool:
    """``a`` names ``n`` ignoring case and a namespace prefix (``mixamorig:``)."""
    return a.rpartition(":")[2].lower() == n.rpartition(":")[2].lower()


def hand_end(skeleton: Skeleton, hand: str, side: str = "left") -> str:
    """The end of the hand whose joint is ``hand``: on a BVH rig (where a joint sits at its
    segment's START, the wrist) its first End Site, else its child joint named as a finger
    base (:data:`FINGER_ALIASES`), else ``hand`` itself; on an ASF rig ``hand`` (a bone's
    joint is its END already)."""
    if skeleton.source_format != "bvh":
        return hand
    ends = [b.name for b in skeleton.bones if b.kind == "end" and b.parent == hand]
    if ends:
        return ends[0]
    kids = [
        b.name[: -len("@offset")] for b in skeleton.bones if b.kind == "offset" and b.parent == hand
    ]
    for alias in FINGER_ALIASES[side]:
        for k in kids:
            if _same_name(alias, k):
                return k
    return hand


def find_joint(skeleton: Skeleton, aliases) -> str | None:
    """The first of ``aliases`` naming a joint: exact, then ignoring case, then ignoring a
    namespace prefix (``mixamorig1:LeftHand`` for ``LeftHand``); ``None`` if none does."""
    pairs = [(n, n) for n in _named(skeleton)] + [(skeleton.root_name, "root")]
    for match in (
        lambda a, n: a == n,
        lambda a, n: a.lower() == n.lower(),
        _same_name,
    ):
        for a in aliases:
            for shown, joint in pairs:
                if match(a, shown):
                    return joint
    return None


def _children(skeleton: Skeleton) -> dict[int, list[int]]:
    out: dict[int, list[int]] = {}
    for j, p in enumerate(skeleton.parents):
        out.setdefault(p, []).append(j)
    return out


def _subtree_depth(skeleton: Skeleton, j: int, kids: dict[int, list[int]]) -> float:
    """Longest rest path length (data units) from joint ``j`` down to a leaf."""
    best, stack = 0.0, [(j, 0.0)]
    while stack:
        k, d = stack.pop()
        best = max(best, d)
        for c in kids.get(k, []):
            stack.append((c, d + skeleton.bones[c - 1].length))
    return best


def _chain_end(skeleton: Skeleton, start: int) -> int:
    """Follow the longest branch from joint ``start`` to its leaf."""
    kids = _children(skeleton)
    j = start
    while kids.get(j):
        j = max(
            kids[j], key=lambda c: skeleton.bones[c - 1].length + _subtree_depth(skeleton, c, kids)
        )
    return j


def effector_joint(skeleton: Skeleton, side: str = "left") -> str:
    """Name of the fist joint on ``side``: the joint chosen at load time
    (:attr:`Skeleton.effectors`), else the end (:func:`hand_end`) of the first hand joint of
    :data:`EFFECTOR_ALIASES`, else the end of the longest chain below the shoulder
    (:data:`_SHOULDER_ALIASES`).

    Raises:
      JaxlrlError: no joint found (the message lists the names tried).
    """
    if side not in ("left", "right"):
        raise JaxlrlError(f"side must be 'left' or 'right', got {side!r}", field="side")
    i = 0 if side == "left" else 1
    if len(skeleton.effectors) == 2 and skeleton.effectors[i]:
        return skeleton.effectors[i]
    hit = find_joint(skeleton, EFFECTOR_ALIASES[side])
    if hit is not None:
        return hand_end(skeleton, hit, side)
    sh = find_joint(skeleton, _SHOULDER_ALIASES[side])
    if sh is not None:
        return skeleton.joint_names[_chain_end(skeleton, skeleton.joint_index(sh))]
    tried = ", ".join(EFFECTOR_ALIASES[side] + _SHOULDER_ALIASES[side])
    raise JaxlrlError(
        f"no {side} fist joint found; tried the names {tried} (and the end of the chain below "
        "the shoulder); name one with --effector",
        field="effector",
    )


def _rest(skeleton: Skeleton) -> np.ndarray:
    return rest_positions(skeleton)


def arm_path(skeleton: Skeleton, side: str = "left") -> tuple[int, ...]:
    """Joints from the spine to the fist on ``side``: the lowest common ancestor of both
    fists (the chest), then down to the fist, dropping joints that coincide with the previous
    one at rest (a BVH joint's ``@offset`` end and the joint itself)."""
    names = skeleton.joint_names
    eff = names.index(effector_joint(skeleton, side))
    other = names.index(effector_joint(skeleton, "right" if side == "left" else "left"))
    parents = skeleton.parents

    def up(j):
        out = [j]
        while parents[out[-1]] >= 0:
            out.append(parents[out[-1]])
        return out

    mine, theirs = up(eff), set(up(other))
    k = next((i for i, j in enumerate(mine) if j in theirs and i > 0), len(mine) - 1)
    path = mine[: k + 1][::-1]  # spine ... fist
    if len(path) < 2 or eff == other:
        raise JaxlrlError(
            f"the {side} fist {names[eff]!r} has no arm chain of its own (the fists "
            f"{names[eff]!r} and {names[other]!r} share it); name the fist with --effector",
            field="effector",
        )
    rest = _rest(skeleton)
    keep = [path[0]]
    for j in path[1:]:
        if np.linalg.norm(rest[j] - rest[keep[-1]]) > _EPS:
            keep.append(j)
        else:  # the same point: keep the lower joint (the named one of a BVH pair)
            keep[-1] = j
    if len(keep) < 2:
        raise JaxlrlError(
            f"the {side} arm chain from {names[path[0]]!r} to the fist {names[eff]!r} has zero "
            "length at rest (every OFFSET along it is 0); expected a rig with arm offsets",
            field="effector",
        )
    return tuple(keep)


def shoulder_joint(skeleton: Skeleton, side: str = "left") -> int:
    """Joint index of the shoulder: the start of the longest segment of :func:`arm_path`
    (the upper arm; CMU: the clavicle's end)."""
    path = arm_path(skeleton, side)
    rest = _rest(skeleton)
    seg = np.linalg.norm(np.diff(rest[list(path)], axis=0), axis=-1)
    return int(path[int(np.argmax(seg))])


def arm_length(skeleton: Skeleton, side: str = "left") -> float:
    """Rest length (data units) of the arm from :func:`shoulder_joint` to the fist."""
    path = arm_path(skeleton, side)
    rest = _rest(skeleton)[list(path)]
    k = path.index(shoulder_joint(skeleton, side))
    return float(np.sum(np.linalg.norm(np.diff(rest[k:], axis=0), axis=-1)))


#: Effector names (the task files' ``effector``) -> the CMU bone whose END is the effector
#: (on any rig the joint :func:`effector_joint` finds for that side).
EFFECTORS = {"left_fist": "lhand", "right_fist": "rhand"}


def effector_index(skeleton: Skeleton, name: str = "left_fist") -> int:
    """Joint index (into fk's J axis) of an effector in :data:`EFFECTORS` (``left_fist`` /
    ``right_fist``), found on any rig by :func:`jaxlrl.motion.rig.effector_joint` (CMU:
    ``lhand``'s end; a BVH rig: ``LeftHand``, ``mixamorig:LeftHand``, ... or ``--effector``)."""
    if name not in EFFECTORS:
        raise JaxlrlError(
            f"unknown effector {name!r}; expected one of {', '.join(sorted(EFFECTORS))}",
            field="effector",
        )
    return skeleton.joint_index(effector_joint(skeleton, name.split("_")[0]))


def arm_indices(skeleton: Skeleton, side: str = "left") -> tuple[int, ...]:
    """Joints along one arm, below the chest down to the fist (CMU: clavicle end (shoulder),
    humerus end (elbow), radius end (wrist), wrist end, hand end (fist)). Consecutive entries
    are arm segments."""
    return arm_chain(skeleton, side)[1:]


def arm_chain(skeleton: Skeleton, side: str = "left") -> tuple[int, ...]:
    """The arm as a chain of joints for segment tests, from the spine (the joint where the
    two arms' chains meet; CMU: the thorax end, the clavicle's start) to the fist
    (:func:`jaxlrl.motion.rig.arm_path`); consecutive entries are the clavicle, upper arm,
    forearm, wrist and hand segments on CMU."""
    if side not in ("left", "right"):
        raise JaxlrlError(f"side must be 'left' or 'right', got {side!r}", field="side")
    return arm_path(skeleton, side)


# ---- axes and units ---------------------------------------------------------------------
def rest_axes(skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """``(up, forward)`` unit vectors of the rest pose in the root's frame: up from the root
    towards the shoulders' midpoint, forward = (left shoulder − right shoulder) × up."""
    rest = _rest(skeleton)
    ls, rs = rest[shoulder_joint(skeleton, "left")], rest[shoulder_joint(skeleton, "right")]
    up = (ls + rs) / 2 - rest[0]
    up = up / max(np.linalg.norm(up), _EPS)
    fwd = np.cross(ls - rs, up)
    return up, fwd / max(np.linalg.norm(fwd), _EPS)


def standing_height(skeleton: Skeleton, up=(0.0, 1.0, 0.0)) -> float:
    """Rest-pose extent along ``up`` (data units): the standing height of a T- or A-pose."""
    y = _rest(skeleton) @ np.asarray(up, np.float64)
    return float(y.max() - y.min())


#: Axis names accepted by ``--up`` / ``--facing``.
AXES = ("+x", "-x", "+y", "-y", "+z", "-z", "x", "y", "z")


def axis_vector(name: str, *, field: str) -> np.ndarray:
    """``"+z"`` / ``"-x"`` / ``"y"`` -> unit vector."""
    if name not in AXES:
        raise JaxlrlError(f"expected one of {', '.join(AXES)}, got {name!r}", field=field)
    v = np.zeros(3)
    v["xyz".index(name[-1])] = -1.0 if name[0] == "-" else 1.0
    return v


def snap(v) -> np.ndarray:
    """The signed coordinate axis nearest ``v``."""
    return axis_vector(axis_name(v), field="axis")


def upright(up, forward) -> np.ndarray:
    """Rotation A about the body's lateral axis taking the rest ``up`` (an axis) to +y, so
    the poses live in a y-up world and a mirror across the lateral axis commutes with A.

    Raises:
      JaxlrlError: ``up`` and ``forward`` are not perpendicular axes, or the lateral axis is
        y (a rig lying on its side).
    """
    up, forward = np.asarray(up, np.float64), np.asarray(forward, np.float64)
    side = np.cross(up, forward)
    if np.linalg.norm(side) < 0.5:
        raise JaxlrlError(
            f"up {axis_name(up)} and facing {axis_name(forward)} must be perpendicular axes",
            field="--up/--facing",
        )
    if abs(side[1]) > 0.5:
        raise JaxlrlError(
            f"up {axis_name(up)} with facing {axis_name(forward)} puts the body's side along y; "
            "only rigs whose shoulder line is horizontal (x or z) can be turned upright",
            field="--up/--facing",
        )
    y = np.array([0.0, 1.0, 0.0])
    src = np.stack([side, up, np.cross(side, up)], axis=1)
    dst = np.stack([side, y, np.cross(side, y)], axis=1)
    return dst @ src.T


def infer_unit(height: float) -> str | None:
    """The length unit in which a standing height of ``height`` is 0.9–2.5 m, or ``None``."""
    for unit, lo, hi in (("m", 0.9, 2.5), ("inch", 36.0, 98.0), ("cm", 99.0, 250.0)):
        if lo <= height <= hi:
            return unit
    return None


def axis_name(v) -> str:
    """``"+z"``-style name of the coordinate axis nearest ``v``."""
    v = np.asarray(v, np.float64)
    k = int(np.argmax(np.abs(v)))
    return ("+" if v[k] >= 0 else "-") + "xyz"[k]
