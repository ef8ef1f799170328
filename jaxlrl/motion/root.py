"""Root handling: unwrap root Euler angles and move sequences into/out of the body frame.

Body frame of a sequence: the root of its FIRST frame sits at the origin of the ground plane
(root x = z = 0, height y kept) and the sequence faces +z: its heading (by default the
circular mean over the sequence of the yaw of the root's forward axis — boxers twist the
pelvis by up to ~90° within one punch, so the mean points along the punch better than the
guard frame does; ``heading="first"`` uses the first frame) is removed. The removed heading
θ (radians, about +y) and ground origin o = (x0, 0, z0) are returned as a :class:`BodyFrame`
so world poses can be restored exactly (up to equivalent Euler angles).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion.fk import euler_matrix_np
from jaxlrl.motion.skeleton import Skeleton


class BodyFrame(NamedTuple):
    """What was removed from one sequence."""

    heading: float  # radians, rotation about +y that was removed
    origin: np.ndarray  # [3] (x0, 0, z0) ground-plane translation that was removed


def root_channels(skeleton: Skeleton) -> tuple[list[int], list[int]]:
    """Indices of the root's ``(tx, ty, tz)`` and ``(rx, ry, rz)`` channels.

    Raises:
      JaxlrlError: a root without the six channels, or with a non-zero orientation.
    """
    names = skeleton.channel_names
    try:
        t = [names.index(f"root.t{a}") for a in "xyz"]
        r = [names.index(f"root.r{a}") for a in "xyz"]
    except ValueError:
        raise JaxlrlError(
            "body-frame handling needs root tx ty tz rx ry rz channels", field="root.order"
        ) from None
    if sorted(skeleton.root_axis) != ["X", "Y", "Z"] or any(
        abs(v) > 0 for v in skeleton.root_orientation
    ):
        raise JaxlrlError(
            "body-frame handling expects a root rotation order of X, Y, Z (any order) and zero "
            "orientation",
            field="root.axis",
        )
    return t, r


def _elem_np(axis: str, a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(np.shape(a) + (3, 3))
    i = "XYZ".index(axis)
    j, k = [m for m in range(3) if m != i]
    R[..., i, i] = 1.0
    R[..., j, j] = c
    R[..., k, k] = c
    sign = -1.0 if axis == "Y" else 1.0  # Ry = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    R[..., j, k] = -s * sign
    R[..., k, j] = s * sign
    return R


def root_rotations(order: str, a: np.ndarray) -> np.ndarray:
    """``[N, 3, 3]`` root rotations of angles ``a [N, 3]`` (radians, x y z) applied in
    ``order`` (``"XYZ"``: Rz·Ry·Rx)."""
    if order == "XYZ":
        return _rzyx(a[:, 0], a[:, 1], a[:, 2])
    R = np.broadcast_to(np.eye(3), (len(a), 3, 3))
    for ax in order:
        R = _elem_np(ax, a[:, "XYZ".index(ax)]) @ R
    return R


def root_angles(order: str, R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`root_rotations`: angles ``[N, 3]`` (x y z, radians)."""
    if order == "XYZ":
        return _xyz_from_rzyx(R)
    from scipy.spatial.transform import Rotation

    # extrinsic "yxz" = apply y, then x, then z about fixed axes = Rz·Rx·Ry
    ang = Rotation.from_matrix(R).as_euler(order.lower())
    out = np.empty_like(ang)
    for k, ax in enumerate(order):
        out[:, "XYZ".index(ax)] = ang[:, k]
    return out


def unwrap_root(skeleton: Skeleton, poses) -> np.ndarray:
    """Unwrap the root rotation channels along time (removes 360° jumps). ``poses [N, D]``."""
    poses = np.array(poses, dtype=np.float64)
    _, r = root_channels(skeleton)
    poses[:, r] = np.rad2deg(np.unwrap(np.deg2rad(poses[:, r]), axis=0))
    return poses


def root_matrices(skeleton: Skeleton, poses) -> np.ndarray:
    """Root rotation matrices ``[N, 3, 3]`` (Rz·Ry·Rx of the root rx, ry, rz for ASF; the
    root's channel order on a BVH rig)."""
    poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    _, r = root_channels(skeleton)
    return root_rotations(skeleton.root_axis, np.deg2rad(poses[:, r]))


def _rzyx(x, y, z) -> np.ndarray:
    cx, sx, cy, sy, cz, sz = np.cos(x), np.sin(x), np.cos(y), np.sin(y), np.cos(z), np.sin(z)
    R = np.empty(np.shape(x) + (3, 3))
    R[..., 0, 0] = cz * cy
    R[..., 0, 1] = cz * sy * sx - sz * cx
    R[..., 0, 2] = cz * sy * cx + sz * sx
    R[..., 1, 0] = sz * cy
    R[..., 1, 1] = sz * sy * sx + cz * cx
    R[..., 1, 2] = sz * sy * cx - cz * sx
    R[..., 2, 0] = -sy
    R[..., 2, 1] = cy * sx
    R[..., 2, 2] = cy * cx
    return R


def _xyz_from_rzyx(R: np.ndarray) -> np.ndarray:
    y = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    x = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    z = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([x, y, z], axis=-1)


def root_heading(skeleton: Skeleton, poses) -> np.ndarray:
    """Heading per frame ``[N]`` (radians): yaw about +y of the body's forward direction
    (:attr:`Skeleton.forward` in the root's frame: +z on CMU)."""
    R = root_matrices(skeleton, poses)
    f = R @ np.asarray(skeleton.forward, dtype=np.float64)
    return np.arctan2(f[:, 0], f[:, 2])


def _rotate_root(
    skeleton: Skeleton, poses: np.ndarray, theta: float, origin: np.ndarray, inverse: bool
):
    t, r = root_channels(skeleton)
    out = np.array(poses, dtype=np.float64)
    Ry = euler_matrix_np([theta], "Y")
    R = root_matrices(skeleton, out)
    if inverse:  # body -> world
        Rn = Ry @ R
        p = out[:, t] @ Ry.T + origin
    else:  # world -> body
        Rn = Ry.T @ R
        p = (out[:, t] - origin) @ Ry
    ang = np.rad2deg(np.unwrap(root_angles(skeleton.root_axis, Rn), axis=0))
    out[:, r] = ang
    out[:, t] = p
    return out


def turn_heading(skeleton: Skeleton, poses, theta) -> np.ndarray:
    """The take ``poses [N, D]`` with the whole body turned about the vertical by ``theta``
    (radians, a scalar or ``[N]`` per frame) about the first frame's ground point o:
    R' = Ry(θ)·R, x' = o + Ry(θ)·(x − o). A stance that turns through a take (the generality
    captures; segmentation tests)."""
    poses = np.asarray(poses, dtype=np.float64)
    t, r = root_channels(skeleton)
    theta = np.broadcast_to(np.asarray(theta, np.float64), (len(poses),))
    c, s = np.cos(theta), np.sin(theta)
    Ry = np.zeros((len(poses), 3, 3))
    Ry[:, 0, 0], Ry[:, 0, 2], Ry[:, 1, 1], Ry[:, 2, 0], Ry[:, 2, 2] = c, s, 1.0, -s, c
    out = np.array(poses)
    R = Ry @ root_matrices(skeleton, poses)
    out[:, r] = np.rad2deg(np.unwrap(root_angles(skeleton.root_axis, R), axis=0))
    o = np.array([poses[0, t[0]], 0.0, poses[0, t[2]]])
    out[:, t] = o + np.einsum("nij,nj->ni", Ry, poses[:, t] - o)
    return out


def to_body_frame(
    skeleton: Skeleton, poses, *, heading: str = "mean"
) -> tuple[np.ndarray, BodyFrame]:
    """Express one sequence ``[T, D]`` in its body frame (see module docstring).

    Args:
      skeleton: the skeleton.
      poses: [T, D] world poses.
      heading: ``"mean"`` (circular mean over the sequence) or ``"first"`` (first frame).
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != skeleton.n_channels or len(poses) == 0:
        raise JaxlrlError(
            f"expected a sequence of shape [T, {skeleton.n_channels}], got {poses.shape}",
            field="poses",
        )
    t, _ = root_channels(skeleton)
    if heading == "first":
        theta = float(root_heading(skeleton, poses[:1])[0])
    elif heading == "mean":
        h = root_heading(skeleton, poses)
        theta = float(np.arctan2(np.sin(h).mean(), np.cos(h).mean()))
    else:
        raise JaxlrlError(f"heading must be 'mean' or 'first', got {heading!r}", field="heading")
    origin = np.array([poses[0, t[0]], 0.0, poses[0, t[2]]])
    return _rotate_root(skeleton, poses, theta, origin, inverse=False), BodyFrame(theta, origin)


def from_body_frame(skeleton: Skeleton, poses, frame: BodyFrame) -> np.ndarray:
    """Restore world poses ``[T, D]`` from body-frame poses and the removed :class:`BodyFrame`."""
    return _rotate_root(
        skeleton,
        np.asarray(poses, dtype=np.float64),
        float(frame.heading),
        np.asarray(frame.origin, dtype=np.float64),
        inverse=True,
    )
