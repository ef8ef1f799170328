"""BVH (Biovision hierarchy) writer for any ASF pose sequence, and a general BVH reader.

Export mapping: every ASF bone becomes a BVH joint placed at the bone's START; its children's
``OFFSET`` is the bone's rest vector ``direction × length`` (world axes, identity rest
orientation), leaves get an ``End Site`` at the bone end. The joint's rotation is the ASF
local rotation L = C·M·C⁻¹, written as ``Zrotation Yrotation Xrotation`` (L = Rz·Ry·Rx),
so BVH tools reproduce exactly the joint positions of :func:`jaxlrl.motion.fk`.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from pathlib import Path

import jax
import numpy as np

from jaxlrl.errors import JaxlrlError, in_file
from jaxlrl.motion.asf import MAX_BONES
from jaxlrl.motion.fk import euler_matrix_np, fk_tables, local_rotations
from jaxlrl.motion.rig import (
    BVH_UNITS,
    axis_name,
    axis_vector,
    effector_joint,
    find_joint,
    infer_unit,
    joint_choices,
    rest_axes,
    skeleton_from_bvh,
    snap,
    standing_height,
    upright,
)
from jaxlrl.motion.root import root_angles, root_channels, root_rotations
from jaxlrl.motion.skeleton import Skeleton, mirror_name
from jaxlrl.textio import parse_motion_number as _num
from jaxlrl.textio import read_text

#: Largest OFFSET component accepted (file units): larger ones overflow the kinematics.
MAX_OFFSET = 1e9

_CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")


@dataclasses.dataclass(frozen=True)
class BvhSkeleton:
    """A BVH hierarchy.

    Attributes:
      names: joint names (``End Site`` entries are not joints).
      parents: parent joint index per joint (-1 for the root).
      offsets: [J, 3] OFFSET of each joint relative to its parent.
      channels: per joint, its channel names in file order.
      end_sites: tuple of (parent joint index, offset (3,)) for every End Site.
      lines: per joint, the 1-based line of its ``ROOT``/``JOINT`` keyword (error messages).
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_sites: tuple[tuple[int, tuple[float, float, float]], ...]
    lines: tuple[int, ...] = ()

    @property
    def n_channels(self) -> int:
        return sum(len(c) for c in self.channels)

    @property
    def channel_names(self) -> tuple[str, ...]:
        return tuple(f"{n}.{c}" for n, cs in zip(self.names, self.channels) for c in cs)

    def positions(self, poses) -> np.ndarray:
        """World positions [N, J + E, 3] of joints then End Sites (NumPy FK, degrees)."""
        poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
        N, J = poses.shape[0], len(self.names)
        G = np.zeros((N, J, 3, 3))
        X = np.zeros((N, J, 3))
        k = 0
        slots = []
        for cs in self.channels:
            slots.append(range(k, k + len(cs)))
            k += len(cs)
        for j in range(J):
            R = np.broadcast_to(np.eye(3), (N, 3, 3)).copy()
            t = np.zeros((N, 3))
            for c, col in zip(self.channels[j], slots[j]):
                v = poses[:, col]
                if c.endswith("position"):
                    t[:, "XYZ".index(c[0])] = v
                else:
                    r = np.stack([euler_matrix_np([a], c[0]) for a in np.deg2rad(v)])
                    R = R @ r
            p = self.parents[j]
            if p < 0:
                G[:, j] = R
                X[:, j] = self.offsets[j] + t
            else:
                G[:, j] = G[:, p] @ R
                X[:, j] = X[:, p] + G[:, p] @ self.offsets[j] + t
        ends = [X[:, p] + G[:, p] @ np.asarray(o) for p, o in self.end_sites]
        return np.concatenate([X] + ([np.stack(ends, axis=1)] if ends else []), axis=1)


class BvhFrameCountWarning(UserWarning):
    """A BVH file whose frame rows differ in number from its ``Frames:`` header (the rows
    are read: all of them when there are more, as many as there are when fewer)."""


def frame_count_message(file: str, declared: int, read: int) -> str:
    """The warning text for a ``Frames:`` header that disagrees with the rows."""
    how = "more rows than declared" if read > declared else "fewer rows than declared"
    return f"{file}: header 'Frames: {declared}' but {read} frame rows ({how}); read {read} frames"


def _zyx_from_matrix(R: np.ndarray) -> np.ndarray:
    """Euler (z, y, x) radians with R = Rz(z)·Ry(y)·Rx(x); R [..., 3, 3]."""
    sy = np.clip(-R[..., 2, 0], -1.0, 1.0)
    y = np.arcsin(sy)
    x = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    z = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    # gimbal lock (|cos y| ~ 0): put everything in z
    lock = np.abs(np.cos(y)) < 1e-9
    if np.any(lock):
        x = np.where(lock, 0.0, x)
        z = np.where(lock, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), z)
    return np.stack([z, y, x], axis=-1)


def _unwrap_deg(a: np.ndarray) -> np.ndarray:
    return np.rad2deg(np.unwrap(np.deg2rad(a), axis=0))


#: Local rotations jitted with the skeleton static (``jax.jit`` caches per skeleton/shape).
_local_rotations_jit = jax.jit(local_rotations, static_argnums=0)


def _local_rotations_np(skeleton: Skeleton, poses: np.ndarray) -> np.ndarray:
    """Local rotations C·M·C⁻¹ ``[N, J, 3, 3]`` via the FK code, as float64 NumPy."""
    dtype = np.float64 if jax.config.jax_enable_x64 else np.float32
    rot = _local_rotations_jit(skeleton, np.asarray(poses, dtype=dtype))
    return np.asarray(rot, dtype=np.float64)


def _fmt(v) -> str:
    return " ".join(repr(float(x)) for x in v)


def _children(parents) -> dict[int, list[int]]:
    children: dict[int, list[int]] = {}
    for j, p in enumerate(parents):
        children.setdefault(p, []).append(j)
    return children


def _hierarchy_lines(skeleton: Skeleton, tab, scale: float) -> tuple[list[str], list[int]]:
    """The BVH ``HIERARCHY`` block and the joints in its (depth-first) channel order.

    Iterative (an explicit stack), so any bone-chain depth is written without recursion.
    """
    names, parents = skeleton.joint_names, skeleton.parents
    children = _children(parents)
    out: list[str] = ["HIERARCHY"]
    order: list[int] = []
    stack: list[tuple[int, int, bool]] = [(0, 0, False)]  # (joint, depth, closing)
    while stack:
        j, depth, closing = stack.pop()
        ind = "  " * depth
        kids = children.get(j, [])
        if closing:
            if not kids:
                out += [
                    f"{ind}  End Site",
                    f"{ind}  {{",
                    f"{ind}    OFFSET {_fmt(tab.offsets[j] * scale)}",
                    f"{ind}  }}",
                ]
            out.append(ind + "}")
            continue
        order.append(j)
        if parents[j] < 0:
            out += [
                f"{ind}ROOT {names[j]}",
                ind + "{",
                f"{ind}  OFFSET {_fmt(tab.root_position * scale)}",
                f"{ind}  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation",
            ]
        else:
            out += [
                f"{ind}JOINT {names[j]}",
                ind + "{",
                f"{ind}  OFFSET {_fmt(tab.offsets[parents[j]] * scale)}",
                f"{ind}  CHANNELS 3 Zrotation Yrotation Xrotation",
            ]
        stack.append((j, depth, True))
        stack.extend((c, depth + 1, False) for c in reversed(kids))
    return out, order


def save_bvh(
    path: str | os.PathLike, skeleton: Skeleton, poses, fps: float, *, scale: float = 1.0
) -> None:
    """Write poses ``[N, D]`` of ``skeleton`` as a BVH file at frame rate ``fps``.

    Args:
      path: output file.
      skeleton: the skeleton the poses belong to; one read from a BVH file
        (:func:`load_bvh_rig`) is written back in its own hierarchy and channel order.
      poses: [N, D] channel values.
      fps: frame rate (frames per second).
      scale: multiply lengths by this (e.g. ``skeleton.to_metres(1.0)`` for metres).
    """
    poses = skeleton.checked_poses(poses)
    if not (fps > 0):
        raise JaxlrlError(f"expected a positive frame rate, got {fps}", field="fps")
    if skeleton.source_format == "bvh":
        _save_source_bvh(path, skeleton, poses, fps, scale)
        return
    tab = fk_tables(skeleton)
    rot = _local_rotations_np(skeleton, poses)  # [N, J, 3, 3]
    eul = _unwrap_deg(np.rad2deg(_zyx_from_matrix(rot)))  # [N, J, 3] (z, y, x)
    out, order = _hierarchy_lines(skeleton, tab, scale)
    pad = np.concatenate([poses, np.zeros((len(poses), 1))], axis=1)
    trans = pad[:, tab.trans_idx] * scale
    rows = np.concatenate([trans, eul[:, order].reshape(len(poses), -1)], axis=1)
    out += ["MOTION", f"Frames: {len(poses)}", f"Frame Time: {1.0 / fps!r}"]
    out += [_fmt(row) for row in rows]
    Path(path).write_text("\n".join(out) + "\n")


def load_bvh(path: str | os.PathLike) -> tuple[BvhSkeleton, np.ndarray, float]:
    """Read a BVH file.

    A ``Frames:`` header that disagrees with the frame rows is not an error: every row is
    read (more rows than declared: all of them; fewer: as far as they go) and a
    :class:`BvhFrameCountWarning` names the file and both counts.

    Returns:
      (hierarchy, poses [N, C] raw channel values in file order (degrees), fps).

    Raises:
      JaxlrlError: a malformed hierarchy or frame row (file, line, field), or no frame rows.
    """
    path = Path(path)
    text = read_text(path, "BVH file")
    return parse_bvh(text, file=str(path))


def parse_bvh(text: str, file: str = "<bvh>") -> tuple[BvhSkeleton, np.ndarray, float]:
    """Parse BVH ``text`` (see :func:`load_bvh`).

    The sections have their own readers: the ``HIERARCHY`` joints, End Sites, offsets and
    channels (:class:`_Hierarchy`), the ``MOTION`` header (:func:`_motion_header`) and the
    frame rows (:func:`_frame_rows`).
    """
    lines = text.splitlines()
    n = len(lines)
    i = _keyword(lines, 0, "HIERARCHY", "expected 'HIERARCHY' as the first line", file)
    h = _Hierarchy(file)
    i = h.read(lines, i)
    i = _keyword(lines, i, "MOTION", "truncated file: expected 'MOTION'", file)
    i, n_frames, dt = _motion_header(lines, i, file)
    C = sum(len(c) for c in h.channels)
    rows = _frame_rows(lines, i, C, file)
    if not rows:
        raise JaxlrlError(
            f"truncated file: 'Frames: {n_frames}' but no frame rows",
            file=file,
            line=max(n, 1),
            field="Frames",
        )
    if len(rows) != n_frames:
        warnings.warn(frame_count_message(file, n_frames, len(rows)), BvhFrameCountWarning, 2)
    missing = [h.names[j] for j, o in enumerate(h.offsets) if o is None]
    if missing:
        raise JaxlrlError(
            f"joint {missing[0]!r} has no OFFSET (or its '{{' block is missing)",
            file=file,
            field=missing[0],
        )
    sk = BvhSkeleton(
        names=tuple(h.names),
        parents=tuple(h.parents),
        offsets=np.asarray(h.offsets, dtype=np.float64),
        channels=tuple(h.channels),
        end_sites=tuple(h.ends),
        lines=tuple(h.joint_lines),
    )
    poses = np.asarray(rows, dtype=np.float64).reshape(len(rows), C)
    return sk, poses, 1.0 / dt


def _keyword(lines: list[str], i: int, word: str, message: str, file: str) -> int:
    """The index after the first non-blank line from ``i``, which must start with ``word``."""
    n = len(lines)
    while i < n and not lines[i].split():
        i += 1
    if i >= n or lines[i].split()[0] != word:
        raise JaxlrlError(message, file=file, line=min(i + 1, max(n, 1)))
    return i + 1


class _Hierarchy:
    """The ``HIERARCHY`` section as it is read, one keyword per method.

    ``stack`` holds the open braces: a joint index, or -2 for an End Site; ``pending`` the
    ``("joint", index)`` or ``("end", parent)`` awaiting its ``{``; ``current_end`` the open
    End Site's ``[parent, offset, line]``.
    """

    def __init__(self, file: str):
        self.file = file
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[tuple | None] = []
        self.channels: list[tuple] = []
        self.ends: list = []
        self.joint_lines: list[int] = []
        self.stack: list[int] = []
        self.pending: tuple[str, int] | None = None
        self.current_end: list | None = None

    def read(self, lines: list[str], i: int) -> int:
        """Read from line index ``i`` to the root's closing brace; returns the index after
        it."""
        keys = {
            "ROOT": self.joint,
            "JOINT": self.joint,
            "End": self.end_site,
            "{": self.open,
            "OFFSET": self.offset,
            "CHANNELS": self.channel_list,
        }
        n = len(lines)
        while i < n:
            t = lines[i].split()
            ln = i + 1
            i += 1
            if not t:
                continue
            if t[0] == "}":
                if self.close(ln):
                    return i
            elif t[0] in keys:
                keys[t[0]](t, ln)
            else:
                raise JaxlrlError(f"unexpected {t[0]!r} in HIERARCHY", file=self.file, line=ln)
        raise JaxlrlError(
            "truncated file: HIERARCHY not closed; expected '}' and a MOTION section",
            file=self.file,
            line=max(n, 1),
        )

    def joint(self, t: list[str], ln: int) -> None:
        key, file, stack = t[0], self.file, self.stack
        if (key == "ROOT") != (not self.names and not stack):
            raise JaxlrlError(
                f"unexpected {key}; expected one ROOT then JOINTs inside it", file=file, line=ln
            )
        if len(t) != 2:
            raise JaxlrlError(f"expected '{key} <name>'", file=file, line=ln, field="joint")
        if key == "JOINT" and not stack:
            raise JaxlrlError("JOINT outside a joint's braces (missing '{'?)", file=file, line=ln)
        parent = -1 if key == "ROOT" else stack[-1]
        if parent == -2:
            raise JaxlrlError("JOINT inside an End Site", file=file, line=ln)
        if len(self.names) > MAX_BONES:
            raise JaxlrlError(
                f"more than {MAX_BONES} joints below the root (the limit)", file=file, line=ln
            )
        self.names.append(t[1])
        self.joint_lines.append(ln)
        self.parents.append(parent)
        self.offsets.append(None)
        self.channels.append(())
        self.pending = ("joint", len(self.names) - 1)

    def end_site(self, t: list[str], ln: int) -> None:
        if len(t) != 2 or t[1] != "Site" or not self.stack:
            raise JaxlrlError("expected 'End Site' inside a joint", file=self.file, line=ln)
        self.pending = ("end", self.stack[-1])

    def open(self, t: list[str], ln: int) -> None:
        if self.pending is None:
            raise JaxlrlError("unexpected '{'", file=self.file, line=ln)
        if self.pending[0] == "joint":
            self.stack.append(self.pending[1])
        else:
            self.stack.append(-2)
            self.current_end = [self.pending[1], None, ln]
        self.pending = None

    def close(self, ln: int) -> bool:
        """A ``}``; true when it closes the root."""
        if not self.stack:
            raise JaxlrlError("unbalanced '}'", file=self.file, line=ln)
        top = self.stack.pop()
        if top == -2:
            if self.current_end[1] is None:
                raise JaxlrlError("End Site without OFFSET", file=self.file, line=ln)
            self.ends.append((self.current_end[0], self.current_end[1]))
        elif self.offsets[top] is None:
            name = self.names[top]
            raise JaxlrlError(f"joint {name!r} has no OFFSET", file=self.file, line=ln, field=name)
        return not self.stack

    def offset(self, t: list[str], ln: int) -> None:
        file = self.file
        if not self.stack:
            raise JaxlrlError("OFFSET outside a joint", file=file, line=ln)
        if len(t) != 4:
            raise JaxlrlError(
                f"expected 3 numbers after OFFSET, got {len(t) - 1}",
                file=file,
                line=ln,
                field="OFFSET",
            )
        v = tuple(_num(x, file=file, line=ln, field="OFFSET") for x in t[1:])
        if max(abs(c) for c in v) > MAX_OFFSET:
            raise JaxlrlError(
                f"OFFSET component {max(v, key=abs):g} is too large; expected at most "
                f"{MAX_OFFSET:g} in magnitude (a joint offset in the file's length unit)",
                file=file,
                line=ln,
                field="OFFSET",
            )
        if self.stack[-1] == -2:
            self.current_end[1] = v
        else:
            self.offsets[self.stack[-1]] = v

    def channel_list(self, t: list[str], ln: int) -> None:
        file = self.file
        if not self.stack or self.stack[-1] == -2:
            raise JaxlrlError("CHANNELS outside a joint", file=file, line=ln)
        j = self.stack[-1]
        name = self.names[j]
        try:
            k = int(t[1])
        except (IndexError, ValueError):
            raise JaxlrlError(
                "expected 'CHANNELS <count> <names...>'", file=file, line=ln, field=name
            ) from None
        cs = tuple(t[2:])
        if len(cs) != k:
            raise JaxlrlError(
                f"CHANNELS says {k} but lists {len(cs)}", file=file, line=ln, field=name
            )
        bad = [c for c in cs if c not in _CHANNELS]
        if bad:
            raise JaxlrlError(
                f"unknown channel {bad[0]!r}; expected one of {', '.join(_CHANNELS)}",
                file=file,
                line=ln,
                field=name,
            )
        self.channels[j] = cs


def _motion_header(lines: list[str], i: int, file: str) -> tuple[int, int, float]:
    """``Frames:`` and ``Frame Time:`` from line index ``i``; returns ``(index after them,
    declared frame count, frame time)``."""
    n = len(lines)
    if i >= n or not lines[i].startswith("Frames:"):
        raise JaxlrlError("expected 'Frames: <count>'", file=file, line=min(i + 1, n))
    try:
        n_frames = int(lines[i].split(":", 1)[1])
    except ValueError:
        raise JaxlrlError(
            "expected an integer frame count", file=file, line=i + 1, field="Frames"
        ) from None
    i += 1
    if i >= n or not lines[i].startswith("Frame Time:"):
        raise JaxlrlError("expected 'Frame Time: <seconds>'", file=file, line=min(i + 1, n))
    dt = _num(lines[i].split(":", 1)[1].strip(), file=file, line=i + 1, field="Frame Time")
    if dt <= 0:
        raise JaxlrlError(
            "expected a positive frame time", file=file, line=i + 1, field="Frame Time"
        )
    return i + 1, n_frames, dt


def _frame_rows(lines: list[str], i: int, C: int, file: str) -> list[list[float]]:
    """The frame rows from line index ``i`` on (blank lines skipped), ``C`` values each."""
    rows = []
    for k in range(i, len(lines)):
        t = lines[k].split()
        if not t:
            continue
        if len(t) != C:
            raise JaxlrlError(
                f"expected {C} values in frame row, got {len(t)}",
                file=file,
                line=k + 1,
                field=f"frame {len(rows)}",
            )
        rows.append([_num(x, file=file, line=k + 1, field=f"frame {len(rows)}") for x in t])
    return rows


# ---- BVH as fitting input ---------------------------------------------------------------
_DOF_CHANNEL = {
    "tx": "Xposition",
    "ty": "Yposition",
    "tz": "Zposition",
    "rx": "Xrotation",
    "ry": "Yrotation",
    "rz": "Zrotation",
}


def _file_root(skeleton: Skeleton) -> np.ndarray:
    """The root OFFSET in the file's world (undoing :attr:`Skeleton.world`)."""
    p = np.asarray(skeleton.root_position, np.float64)
    return p if not skeleton.world else np.asarray(skeleton.world).reshape(3, 3).T @ p


def _save_source_bvh(path, skeleton: Skeleton, poses: np.ndarray, fps: float, scale: float):
    """Write poses of a BVH-built skeleton (:func:`jaxlrl.motion.skeleton_from_bvh`) in
    the source hierarchy and channel order: the pose vector is the MOTION row."""
    bones = {b.name: b for b in skeleton.bones}
    kids: dict[str, list] = {}
    for b in skeleton.bones:
        if b.kind == "joint":
            kids.setdefault(bones[b.parent].parent, []).append(b)
        elif b.kind == "end":
            kids.setdefault(b.parent, []).append(b)

    def off(b) -> np.ndarray:
        return np.asarray(b.direction) * b.length * scale

    out = [
        "HIERARCHY",
        f"ROOT {skeleton.root_name}",
        "{",
        f"  OFFSET {_fmt(_file_root(skeleton) * scale)}",
        f"  CHANNELS {len(skeleton.root_order)} "
        + " ".join(_DOF_CHANNEL[c] for c in skeleton.root_order),
    ]
    stack: list = [(c, 1, False) for c in reversed(kids.get("root", []))]
    while stack:
        b, depth, closing = stack.pop()
        ind = "  " * depth
        if closing:
            out.append(ind + "}")
            continue
        if b.kind == "end":
            out += [f"{ind}End Site", ind + "{", f"{ind}  OFFSET {_fmt(off(b))}", ind + "}"]
            continue
        out += [f"{ind}JOINT {b.name}", ind + "{", f"{ind}  OFFSET {_fmt(off(bones[b.parent]))}"]
        out.append(
            f"{ind}  CHANNELS {len(b.dofs)}" + "".join(" " + _DOF_CHANNEL[d] for d in b.dofs)
        )
        stack.append((b, depth, True))
        stack.extend((c, depth + 1, False) for c in reversed(kids.get(b.name, [])))
    out.append("}")
    rows = turn_root(skeleton, poses, inverse=True)
    t = [i for i, n in enumerate(skeleton.channel_names) if n.startswith("root.t")]
    rows[:, t] *= scale
    out += ["MOTION", f"Frames: {len(rows)}", f"Frame Time: {1.0 / fps!r}"]
    out += [_fmt(row) for row in rows]
    Path(path).write_text("\n".join(out) + "\n")


@dataclasses.dataclass(frozen=True, eq=False)
class BvhTake:
    """A BVH file read for fitting (:func:`load_bvh_rig`).

    Attributes:
      skeleton: the rig as a :class:`Skeleton` (its unit, fists and facing found).
      poses: [N, D] the MOTION rows (channels in the file's order; degrees, file units).
      fps: frame rate.
      notes: what was declared, inferred or detected, one line each (``inspect`` prints them).
    """

    skeleton: Skeleton
    poses: np.ndarray
    fps: float
    notes: tuple[str, ...]


def turn_root(skeleton: Skeleton, poses: np.ndarray, *, inverse: bool) -> np.ndarray:
    """Root channels of ``poses [N, D]`` from the file's world into the stored y-up world
    (R' = A·R, t' = A·t with A = :attr:`Skeleton.world`), or back (``inverse``)."""
    if not skeleton.world:
        return np.asarray(poses, np.float64)
    A = np.asarray(skeleton.world, np.float64).reshape(3, 3)
    if inverse:
        A = A.T
    out = np.array(poses, dtype=np.float64)
    t, r = root_channels(skeleton)
    R = A @ root_rotations(skeleton.root_axis, np.deg2rad(out[:, r]))
    out[:, r] = np.rad2deg(np.unwrap(root_angles(skeleton.root_axis, R), axis=0))
    out[:, t] = out[:, t] @ A.T
    return out


def load_bvh_rig(
    path: str | os.PathLike,
    *,
    units: str | None = None,
    effector: str | None = None,
    up: str | None = None,
    facing: str | None = None,
) -> BvhTake:
    """Read a BVH file as fitting input: its hierarchy as a :class:`Skeleton`, its frames.

    Args:
      path: the BVH file.
      units: ``"cm"``, ``"m"`` or ``"inch"``; ``None`` infers it from the standing height
        of the rest pose (0.9–2.5 m) and says so in ``notes``.
      effector: the left fist: any joint, or an End Site as ``<joint>@end``
        (``--effector LeftHand@end``); the right one is its mirror name (``LeftHand`` ->
        ``RightHand``). ``None``: the hand's end, found by name
        (:func:`jaxlrl.motion.effector_joint`: the hand joint's End Site where it has
        one).
      up, facing: the rest pose's up and facing axes (``"+z"``, ``"-y"``, ...); ``None``
        detects them (up: root to the shoulders; facing: the shoulder line × up). A rig
        that is not y-up is turned upright about its lateral axis (:attr:`Skeleton.world`).

    Raises:
      JaxlrlError: a bad file (file, line, field), an unknown unit, a unit that cannot be
        inferred, a missing effector (with the names tried), or up/facing axes that are
        not perpendicular or put the shoulder line vertical.
    """
    path = Path(path)
    file = str(path)
    bsk, poses, fps, notes = _read_noting_warnings(path)
    sk = skeleton_from_bvh(bsk, length_unit=1.0, unit="", unit_source="", name=path.stem, file=file)
    with in_file(file):
        sk = _with_effectors(sk, effector, file, notes)
        up_d, fwd_d = rest_axes(sk)
        up_v = snap(up_d) if up is None else axis_vector(up, field="--up")
        fwd_v = snap(fwd_d) if facing is None else axis_vector(facing, field="--facing")
        A = upright(up_v, fwd_v)
    said = {True: "declared", False: "detected from the rest pose"}
    notes.append(
        f"up {axis_name(up_v)} ({said[up is not None]}: root to shoulders), facing "
        f"{axis_name(fwd_v)} ({said[facing is not None]}: shoulder line x up)"
        + ("" if np.allclose(A, np.eye(3)) else "; stored turned upright (y up)")
    )
    sk = dataclasses.replace(
        sk,
        forward=tuple(float(v) for v in fwd_v),
        up=tuple(float(v) for v in up_v),
        world=() if np.allclose(A, np.eye(3)) else tuple(float(v) for v in A.ravel()),
        root_position=tuple(float(v) for v in A @ np.asarray(sk.root_position)),
    )
    height = standing_height(sk, up_v)
    unit, source = _length_unit(height, units, file)
    sk = dataclasses.replace(sk, length_unit=BVH_UNITS[unit], unit=unit, unit_source=source)
    notes.append(f"unit: {unit} ({source}); standing height {sk.to_metres(height):.3f} m")
    poses = turn_root(sk, poses, inverse=False)
    return BvhTake(sk, poses, float(fps), tuple(notes))


def _read_noting_warnings(path: Path) -> tuple[BvhSkeleton, np.ndarray, float, list[str]]:
    """:func:`load_bvh`, its frame-count warnings passed on and also returned as notes."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BvhFrameCountWarning)
        bsk, poses, fps = load_bvh(path)
    notes = []
    for w in caught:
        warnings.warn(w.message, w.category, 3)
        if issubclass(w.category, BvhFrameCountWarning):
            notes.append(f"warning: {w.message}")
    return bsk, poses, fps, notes


def _with_effectors(sk: Skeleton, effector: str | None, file: str, notes: list[str]) -> Skeleton:
    """``sk`` with its (left, right) fists: ``effector`` and its mirror name, or found by
    name; the choice appended to ``notes``."""
    if effector is not None:
        left = find_joint(sk, [effector])
        if left is None:
            joints = ", ".join(joint_choices(sk))
            raise JaxlrlError(
                f"no joint named {effector!r}; the file's joints and End Sites (<joint>@end) "
                f"are {joints}",
                file=file,
                field="--effector",
            )
        right = mirror_name(left, sk.joint_names)
        if right == left:
            right = effector_joint(sk, "right")
        sk = dataclasses.replace(sk, effectors=(left, right))
        how = "declared (--effector)"
    else:
        sk = dataclasses.replace(
            sk, effectors=(effector_joint(sk, "left"), effector_joint(sk, "right"))
        )
        how = "found by name"
    notes.append(f"effector: left {sk.effectors[0]}, right {sk.effectors[1]} ({how})")
    return sk


def _length_unit(height: float, units: str | None, file: str) -> tuple[str, str]:
    """``(unit, how it was chosen)``: ``units`` as declared, else inferred from the rest
    pose's standing ``height`` (file units)."""
    if units is None:
        unit = infer_unit(height)
        if unit is None:
            raise JaxlrlError(
                f"cannot infer the length unit from the standing height {height:.4g} (not "
                "0.9-2.5 m in m, inch or cm); pass --units cm|m|inch",
                file=file,
                field="--units",
            )
        return unit, f"inferred from the standing height {height:.4g} {unit}; --units overrides"
    if units not in BVH_UNITS:
        raise JaxlrlError(f"expected one of {', '.join(BVH_UNITS)}, got {units!r}", field="--units")
    return units, "declared (--units)"
