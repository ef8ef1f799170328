"""Skeleton description (ASF semantics) shared by the parsers, FK and the datasets.

A :class:`Skeleton` is a frozen, hashable dataclass so it can be closed over as a static
constant by jitted code (``fk``). Channel layout of a pose vector ``[D]``: the root channels
in the ASF ``:root order`` (``root.tx root.ty root.tz root.rx root.ry root.rz`` for CMU),
then every bone's dofs in bone file order (``lfemur.rx``, ``lfemur.ry``, ...). For the CMU
skeleton ``D = 62``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from jaxlrl.errors import JaxlrlError

#: Inches per metre factor used by CMU: metres = value * (1 / length_unit) * 0.0254.
_INCH = 0.0254


@dataclasses.dataclass(frozen=True)
class Bone:
    """One ASF bone (a segment from its parent's end to its own end).

    Attributes:
      id: the ASF ``id``.
      name: bone name (``lfemur``).
      parent: parent bone name, ``"root"`` for children of the root.
      direction: unit direction of the segment in the world frame at rest.
      length: segment length in ASF length units.
      axis: the ``axis`` Euler angles (degrees) of the bone's local frame C.
      axis_order: rotation order of ``axis`` (``"XYZ"``: C = Rz·Ry·Rx).
      dofs: rotational/translational dofs in file order (``("rx", "ry", "rz")``).
      limits: one ``(lo, hi)`` per dof (degrees), ``(-inf, inf)`` when not given.
      rot_order: rotation application order (``"YXZ"``: M = Rz·Rx·Ry) when it is not the
        dof order (a BVH joint lists ``Zrotation Xrotation Yrotation`` and applies Y first);
        ``""``: the rotation dofs' file order (ASF).
      kind: ``""`` an ASF bone; for a skeleton built from a BVH hierarchy ``"joint"`` (a
        zero-length bone carrying the joint's Euler channels), ``"offset"`` (a dof-less bone
        along the joint's OFFSET) or ``"end"`` (the OFFSET of an End Site).
    """

    id: int
    name: str
    parent: str | None
    direction: tuple[float, float, float]
    length: float
    axis: tuple[float, float, float]
    axis_order: str
    dofs: tuple[str, ...]
    limits: tuple[tuple[float, float], ...]
    rot_order: str = ""
    kind: str = ""


@dataclasses.dataclass(frozen=True)
class Skeleton:
    """An ASF skeleton: units, root description and the non-root bones in file order.

    Attributes:
      name: the ASF ``:name``.
      length_unit: ASF ``:units length`` (0.45 for CMU).
      angle_unit: ``"deg"`` or ``"rad"``.
      root_order: root channel order, e.g. ``("tx", "ty", "tz", "rx", "ry", "rz")``.
      root_axis: rotation order of the root (``"XYZ"``).
      root_position: root rest position (3,).
      root_orientation: root ``orientation`` Euler angles (3,), degrees.
      bones: non-root bones in file order (parents precede children is NOT assumed here;
        :attr:`topo_order` gives a parent-first order).
      source_format: ``"asf"`` or ``"bvh"`` (the rig exports go back out in).
      unit: the data's length unit in words (``"inch/0.45"`` for CMU, ``"cm"``, ``"m"``,
        ``"inch"``); :attr:`length_unit` is its value in data units per inch.
      unit_source: how the unit was found (``"asf :units length 0.45"``, ``"declared"``,
        ``"inferred from standing height 176.2 cm"``).
      root_name: the root joint's name in the source file (``"root"`` in ASF, ``"Hips"``...).
      effectors: ``(left, right)`` joint names of the fists, chosen when the skeleton was
        loaded (``--effector``); ``()``: found by name (:mod:`jaxlrl.motion.rig`).
      forward: the body's facing direction in the root's rest frame (``(0, 0, 1)``: +z).
      up: the body's up direction in the root's rest frame (``(0, 1, 0)``: +y).
      world: row-major 3×3 rotation A taking the file's world to the y-up world the poses
        are stored in (root rotation A·R, root position A·x; ``()``: identity). A BVH read
        from a z-up rig is turned upright on load and turned back on export.
    """

    name: str
    length_unit: float
    angle_unit: str
    root_order: tuple[str, ...]
    root_axis: str
    root_position: tuple[float, float, float]
    root_orientation: tuple[float, float, float]
    bones: tuple[Bone, ...]
    source_format: str = "asf"
    unit: str = ""
    unit_source: str = ""
    root_name: str = "root"
    effectors: tuple[str, ...] = ()
    forward: tuple[float, float, float] = (0.0, 0.0, 1.0)
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    world: tuple[float, ...] = ()

    # ---- joints -------------------------------------------------------------------------
    @property
    def joint_names(self) -> tuple[str, ...]:
        """``('root', *bone names)``: the J axis of :func:`jaxlrl.motion.fk`."""
        return ("root",) + tuple(b.name for b in self.bones)

    @property
    def n_joints(self) -> int:
        return 1 + len(self.bones)

    @property
    def parents(self) -> tuple[int, ...]:
        """Parent joint index per joint (``-1`` for the root)."""
        index = {n: i for i, n in enumerate(self.joint_names)}
        return (-1,) + tuple(index[b.parent] for b in self.bones)

    @property
    def topo_order(self) -> tuple[int, ...]:
        """Joint indices with every parent before its children (root first)."""
        parents = self.parents
        children: dict[int, list[int]] = {}
        for j, p in enumerate(parents):
            children.setdefault(p, []).append(j)
        order: list[int] = []
        stack = [0]
        while stack:
            j = stack.pop()
            order.append(j)
            stack.extend(reversed(children.get(j, [])))
        return tuple(order)

    def joint_index(self, name: str) -> int:
        """Index of joint ``name`` on fk's J axis."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise JaxlrlError(
                f"unknown joint {name!r}; expected one of {', '.join(self.joint_names)}",
                field="joint",
            ) from None

    def bone(self, name: str) -> Bone:
        for b in self.bones:
            if b.name == name:
                return b
        raise JaxlrlError(
            f"unknown bone {name!r}; expected one of {', '.join(b.name for b in self.bones)}",
            field="bone",
        )

    # ---- channels -----------------------------------------------------------------------
    @property
    def channel_names(self) -> tuple[str, ...]:
        """Name per channel of the pose vector: ``root.tx``, ..., ``lfemur.rx``, ..."""
        names = [f"root.{c}" for c in self.root_order]
        for b in self.bones:
            names.extend(f"{b.name}.{d}" for d in b.dofs)
        return tuple(names)

    @property
    def n_channels(self) -> int:
        return len(self.root_order) + sum(len(b.dofs) for b in self.bones)

    def checked_poses(self, poses) -> np.ndarray:
        """``poses`` as a finite float64 ``[N, D]`` array of this skeleton's channels (what a
        writer accepts), else a :class:`JaxlrlError` naming ``poses``."""
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != self.n_channels:
            raise JaxlrlError(
                f"expected poses of shape [N, {self.n_channels}], got {poses.shape}", field="poses"
            )
        if not np.all(np.isfinite(poses)):
            raise JaxlrlError("poses contain NaN or inf", field="poses")
        return poses

    def channel_index(self, name: str) -> int:
        """Index of channel ``name`` (``"lhumerus.rz"``) in the pose vector."""
        try:
            return self.channel_names.index(name)
        except ValueError:
            raise JaxlrlError(
                f"unknown channel {name!r}; expected one of {', '.join(self.channel_names)}",
                field="channel",
            ) from None

    @property
    def channel_limits(self) -> np.ndarray:
        """``[D, 2]`` (lo, hi) per channel; root channels are unbounded."""
        lim = [(-np.inf, np.inf)] * len(self.root_order)
        for b in self.bones:
            lim.extend(b.limits)
        return np.asarray(lim, dtype=np.float64)

    # ---- units --------------------------------------------------------------------------
    def to_metres(self, x):
        """ASF length units -> metres (``x / length_unit * 0.0254``)."""
        return x * (1.0 / self.length_unit) * _INCH

    def from_metres(self, x):
        """Metres -> ASF length units."""
        return x * self.length_unit / _INCH


def _f(x) -> Any:
    """JSON-safe float (inf as a string)."""
    x = float(x)
    if np.isinf(x):
        return "inf" if x > 0 else "-inf"
    return x


def _uf(x) -> float:
    return float(x)


def skeleton_to_dict(skeleton: Skeleton) -> dict:
    """JSON-serialisable dict of a skeleton (inverse: :func:`skeleton_from_dict`)."""
    return {
        "name": skeleton.name,
        "length_unit": float(skeleton.length_unit),
        "angle_unit": skeleton.angle_unit,
        "root_order": list(skeleton.root_order),
        "root_axis": skeleton.root_axis,
        "root_position": [float(v) for v in skeleton.root_position],
        "root_orientation": [float(v) for v in skeleton.root_orientation],
        "source_format": skeleton.source_format,
        "unit": skeleton.unit,
        "unit_source": skeleton.unit_source,
        "root_name": skeleton.root_name,
        "effectors": list(skeleton.effectors),
        "forward": [float(v) for v in skeleton.forward],
        "up": [float(v) for v in skeleton.up],
        "world": [float(v) for v in skeleton.world],
        "bones": [
            {
                "id": int(b.id),
                "name": b.name,
                "parent": b.parent,
                "direction": [float(v) for v in b.direction],
                "length": float(b.length),
                "axis": [float(v) for v in b.axis],
                "axis_order": b.axis_order,
                "dofs": list(b.dofs),
                "limits": [[_f(lo), _f(hi)] for lo, hi in b.limits],
                "rot_order": b.rot_order,
                "kind": b.kind,
            }
            for b in skeleton.bones
        ],
    }


def skeleton_from_dict(d: dict) -> Skeleton:
    """Rebuild a :class:`Skeleton` from :func:`skeleton_to_dict` output (exact round trip)."""
    bones = tuple(
        Bone(
            id=int(b["id"]),
            name=str(b["name"]),
            parent=b["parent"],
            direction=tuple(_uf(v) for v in b["direction"]),
            length=_uf(b["length"]),
            axis=tuple(_uf(v) for v in b["axis"]),
            axis_order=str(b["axis_order"]),
            dofs=tuple(b["dofs"]),
            limits=tuple((_uf(lo), _uf(hi)) for lo, hi in b["limits"]),
            rot_order=str(b.get("rot_order", "")),
            kind=str(b.get("kind", "")),
        )
        for b in d["bones"]
    )
    return Skeleton(
        name=str(d["name"]),
        length_unit=_uf(d["length_unit"]),
        angle_unit=str(d["angle_unit"]),
        root_order=tuple(d["root_order"]),
        root_axis=str(d["root_axis"]),
        root_position=tuple(_uf(v) for v in d["root_position"]),
        root_orientation=tuple(_uf(v) for v in d["root_orientation"]),
        bones=bones,
        # absent in checkpoints written before BVH input: an ASF skeleton
        source_format=str(d.get("source_format", "asf")),
        unit=str(d.get("unit", "")),
        unit_source=str(d.get("unit_source", "")),
        root_name=str(d.get("root_name", "root")),
        effectors=tuple(str(e) for e in d.get("effectors", ())),
        forward=tuple(_uf(v) for v in d.get("forward", (0.0, 0.0, 1.0))),
        up=tuple(_uf(v) for v in d.get("up", (0.0, 1.0, 0.0))),
        world=tuple(_uf(v) for v in d.get("world", ())),
    )


def mirror_name(name: str, names) -> str:
    """The other side's joint of ``name`` among ``names`` (``name`` itself when none).

    Tried in turn: ``Left``/``Right``, ``left``/``right``, ``_l``/``_r`` and ``.L``/``.R``
    suffixes, ``L_``/``R_`` prefixes, then the CMU rule (a leading ``l``/``r``: ``lhand``).
    """
    names = set(names)
    head, _, base = name.rpartition(":")
    pre = head + ":" if head else ""
    for c in _mirror_candidates(base):
        if pre + c in names and pre + c != name:
            return pre + c
    return name


def _mirror_candidates(base: str) -> list[str]:
    """The other side's names of ``base`` (no namespace), in the order :func:`mirror_name`
    tries them."""
    cands = []
    for a, b in (("Left", "Right"), ("left", "right"), ("LEFT", "RIGHT")):
        for x, y in ((a, b), (b, a)):
            if x in base:
                cands.append(base.replace(x, y))
    for a, b in (("_l", "_r"), ("_L", "_R"), (".L", ".R"), (".l", ".r")):
        for x, y in ((a, b), (b, a)):
            if base.endswith(x):
                cands.append(base[: -len(x)] + y)
    for a, b in (("L_", "R_"), ("l_", "r_")):
        for x, y in ((a, b), (b, a)):
            if base.startswith(x):
                cands.append(y + base[len(x) :])
    if base[:1] in ("l", "r"):
        cands.append(("r" if base[0] == "l" else "l") + base[1:])
    return cands


def lateral_axis(skeleton: Skeleton) -> int:
    """Index of the axis across the body (:attr:`Skeleton.up` × :attr:`Skeleton.forward`,
    root rest frame; x on CMU): the normal of the mirror plane."""
    side = np.cross(np.asarray(skeleton.up, np.float64), np.asarray(skeleton.forward, np.float64))
    return int(np.argmax(np.abs(side)))


def mirror_permutation(skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """Channel permutation and signs that mirror a pose across the sagittal (x = 0) plane.

    Left/right bones swap channels (:func:`mirror_name`); with a mirror S = diag(-1, 1, 1)
    (lateral axis x; :func:`lateral_axis`) and mirror-symmetric axes (S·C_l·S = C_r), the
    local rotation maps as M_r = S·M_l·S, i.e. ``rx`` keeps its sign and ``ry``, ``rz``
    flip; root ``tx`` flips (``ty``, ``tz`` keep), root ``ry``, ``rz`` flip. A rig facing ±x
    mirrors across z instead (``rz`` keeps, ``rx``, ``ry`` and ``tz`` flip).

    Returns:
      perm [D] int: ``mirrored[:, i] = sign[i] * poses[:, perm[i]]``; sign [D] float.
    """
    names = skeleton.channel_names
    index = {n: i for i, n in enumerate(names)}
    perm = np.arange(len(names))
    sign = np.ones(len(names))
    joints = skeleton.joint_names
    lat = "xyz"[lateral_axis(skeleton)]
    flip = {"t" + lat} | {"r" + a for a in "xyz" if a != lat}
    for i, n in enumerate(names):
        bone, ch = n.rsplit(".", 1)
        other = bone
        if bone != "root":
            cand = mirror_name(bone, joints)
            if f"{cand}.{ch}" in index:
                other = cand
        perm[i] = index[f"{other}.{ch}"]
        if ch in flip:
            sign[i] = -1.0
    return perm, sign


def mirror_poses(skeleton: Skeleton, poses: np.ndarray) -> np.ndarray:
    """Mirror poses ``[..., D]`` left<->right (see :func:`mirror_permutation`)."""
    perm, sign = mirror_permutation(skeleton)
    return np.asarray(poses)[..., perm] * sign
