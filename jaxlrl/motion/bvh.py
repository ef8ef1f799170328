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
from pathlib import Path

import jax
import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion.asf import MAX_BONES
from jaxlrl.motion.fk import euler_matrix_np, fk_tables, local_rotations
from jaxlrl.motion.skeleton import Skeleton
from jaxlrl.textio import parse_number as _num
from jaxlrl.textio import read_text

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
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_sites: tuple[tuple[int, tuple[float, float, float]], ...]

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
      skeleton: the ASF skeleton the poses belong to.
      poses: [N, D] channel values.
      fps: frame rate (frames per second).
      scale: multiply lengths by this (e.g. ``skeleton.to_metres(1.0)`` for metres).
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != skeleton.n_channels:
        raise JaxlrlError(
            f"expected poses of shape [N, {skeleton.n_channels}], got {poses.shape}", field="poses"
        )
    if not np.all(np.isfinite(poses)):
        raise JaxlrlError("poses contain NaN or inf", field="poses")
    if not (fps > 0):
        raise JaxlrlError(f"expected a positive frame rate, got {fps}", field="fps")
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

    Returns:
      (hierarchy, poses [N, C] raw channel values in file order (degrees), fps).
    """
    path = Path(path)
    text = read_text(path, "BVH file")
    return parse_bvh(text, file=str(path))


def parse_bvh(text: str, file: str = "<bvh>") -> tuple[BvhSkeleton, np.ndarray, float]:
    """Parse BVH ``text`` (see :func:`load_bvh`)."""
    lines = text.splitlines()
    n = len(lines)
    names: list[str] = []
    parents: list[int] = []
    offsets: list[tuple] = []
    channels: list[tuple] = []
    ends: list = []
    stack: list[int] = []  # joint index, or -2 for an end site
    i = 0

    def toks(k):
        return lines[k].split()

    while i < n and not toks(i):
        i += 1
    if i >= n or toks(i)[0] != "HIERARCHY":
        raise JaxlrlError(
            "expected 'HIERARCHY' as the first line", file=file, line=min(i + 1, max(n, 1))
        )
    i += 1
    pending = None  # ("joint", idx) or ("end", parent) awaiting '{'
    current_end = None
    done = False
    while i < n:
        t = toks(i)
        ln = i + 1
        i += 1
        if not t:
            continue
        key = t[0]
        if key in ("ROOT", "JOINT"):
            if (key == "ROOT") != (not names and not stack):
                raise JaxlrlError(
                    f"unexpected {key}; expected one ROOT then JOINTs inside it", file=file, line=ln
                )
            if len(t) != 2:
                raise JaxlrlError(f"expected '{key} <name>'", file=file, line=ln, field="joint")
            if key == "JOINT" and not stack:
                raise JaxlrlError(
                    "JOINT outside a joint's braces (missing '{'?)", file=file, line=ln
                )
            parent = -1 if key == "ROOT" else stack[-1]
            if parent == -2:
                raise JaxlrlError("JOINT inside an End Site", file=file, line=ln)
            if len(names) > MAX_BONES:
                raise JaxlrlError(
                    f"more than {MAX_BONES} joints below the root (the limit)", file=file, line=ln
                )
            names.append(t[1])
            parents.append(parent)
            offsets.append(None)
            channels.append(())
            pending = ("joint", len(names) - 1)
        elif key == "End":
            if len(t) != 2 or t[1] != "Site" or not stack:
                raise JaxlrlError("expected 'End Site' inside a joint", file=file, line=ln)
            pending = ("end", stack[-1])
        elif key == "{":
            if pending is None:
                raise JaxlrlError("unexpected '{'", file=file, line=ln)
            if pending[0] == "joint":
                stack.append(pending[1])
            else:
                stack.append(-2)
                current_end = [pending[1], None, ln]
            pending = None
        elif key == "}":
            if not stack:
                raise JaxlrlError("unbalanced '}'", file=file, line=ln)
            top = stack.pop()
            if top == -2:
                if current_end[1] is None:
                    raise JaxlrlError("End Site without OFFSET", file=file, line=ln)
                ends.append((current_end[0], current_end[1]))
            elif offsets[top] is None:
                raise JaxlrlError(
                    f"joint {names[top]!r} has no OFFSET", file=file, line=ln, field=names[top]
                )
            if not stack:
                done = True
                break
        elif key == "OFFSET":
            if not stack:
                raise JaxlrlError("OFFSET outside a joint", file=file, line=ln)
            if len(t) != 4:
                raise JaxlrlError(
                    f"expected 3 numbers after OFFSET, got {len(t) - 1}",
                    file=file,
                    line=ln,
                    field="OFFSET",
                )
            v = tuple(_num(x, file=file, line=ln, field="OFFSET") for x in t[1:])
            if stack[-1] == -2:
                current_end[1] = v
            else:
                offsets[stack[-1]] = v
        elif key == "CHANNELS":
            if not stack or stack[-1] == -2:
                raise JaxlrlError("CHANNELS outside a joint", file=file, line=ln)
            j = stack[-1]
            try:
                k = int(t[1])
            except (IndexError, ValueError):
                raise JaxlrlError(
                    "expected 'CHANNELS <count> <names...>'", file=file, line=ln, field=names[j]
                ) from None
            cs = tuple(t[2:])
            if len(cs) != k:
                raise JaxlrlError(
                    f"CHANNELS says {k} but lists {len(cs)}", file=file, line=ln, field=names[j]
                )
            bad = [c for c in cs if c not in _CHANNELS]
            if bad:
                raise JaxlrlError(
                    f"unknown channel {bad[0]!r}; expected one of {', '.join(_CHANNELS)}",
                    file=file,
                    line=ln,
                    field=names[j],
                )
            channels[j] = cs
        else:
            raise JaxlrlError(f"unexpected {key!r} in HIERARCHY", file=file, line=ln)
    if not done:
        raise JaxlrlError(
            "truncated file: HIERARCHY not closed; expected '}' and a MOTION section",
            file=file,
            line=max(n, 1),
        )
    # MOTION
    while i < n and not toks(i):
        i += 1
    if i >= n or toks(i)[0] != "MOTION":
        raise JaxlrlError(
            "truncated file: expected 'MOTION'", file=file, line=min(i + 1, max(n, 1))
        )
    i += 1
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
    i += 1
    C = sum(len(c) for c in channels)
    rows = []
    for k in range(i, n):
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
    if len(rows) != n_frames:
        raise JaxlrlError(
            f"truncated file: 'Frames: {n_frames}' but {len(rows)} frame rows",
            file=file,
            line=max(n, 1),
            field="Frames",
        )
    missing = [names[j] for j, o in enumerate(offsets) if o is None]
    if missing:
        raise JaxlrlError(
            f"joint {missing[0]!r} has no OFFSET (or its '{{' block is missing)",
            file=file,
            field=missing[0],
        )
    sk = BvhSkeleton(
        names=tuple(names),
        parents=tuple(parents),
        offsets=np.asarray(offsets, dtype=np.float64),
        channels=tuple(channels),
        end_sites=tuple(ends),
    )
    poses = np.asarray(rows, dtype=np.float64).reshape(n_frames, C)
    return sk, poses, 1.0 / dt
