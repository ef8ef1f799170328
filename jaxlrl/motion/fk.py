"""Forward kinematics with ASF semantics, in pure ``jax.numpy`` (jit-able, vmappable).

For bone j with parent p, axis frame C_j (the ASF ``axis`` Euler angles in their rotation
order) and dof rotation M_j (the AMC values in dof order, applied first-to-last, so dofs
``rx ry rz`` give M = Rz·Ry·Rx):

    G_j = G_p · C_j · M_j · C_j⁻¹,          x_j = x_p + G_j · (direction_j × length_j)

and for the root G_0 = C_0 · M_0 · C_0⁻¹ (C_0 from ``orientation``), x_0 = root
``position`` + (tx, ty, tz). ``x_j`` is the END point of bone j, in ASF data units.

References:
  Acclaim ASF/AMC specification (Lander, "Working with motion capture file formats", 1998);
  CMU mocap ASF/AMC conventions (mocap.cs.cmu.edu).
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np

from jaxlrl.motion.skeleton import Skeleton


def _rot_np(axis: str, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    if axis == "X":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "Y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def euler_matrix_np(angles, order: str = "XYZ") -> np.ndarray:
    """NumPy rotation for Euler ``angles`` (radians) applied in ``order``: order XYZ -> Rz·Ry·Rx."""
    R = np.eye(3)
    for ax, a in zip(order.upper(), angles):
        R = _rot_np(ax, a) @ R
    return R


class FKTables:
    """Static (numpy) tables derived from a skeleton: axis frames ``C [J, 3, 3]``, bone
    offsets ``[J, 3]``, the channel gather table, rotation orders and the tree levels."""

    def __init__(self, sk: Skeleton):
        to_rad = np.pi / 180.0 if sk.angle_unit == "deg" else 1.0
        self.to_rad = to_rad
        J = sk.n_joints
        D = sk.n_channels
        C = np.zeros((J, 3, 3))
        C[0] = euler_matrix_np(np.asarray(sk.root_orientation) * to_rad, sk.root_axis)
        offsets = np.zeros((J, 3))
        for j, b in enumerate(sk.bones, start=1):
            C[j] = euler_matrix_np(np.asarray(b.axis) * to_rad, b.axis_order)
            offsets[j] = np.asarray(b.direction) * b.length
        self.C = C
        self.Cinv = np.transpose(C, (0, 2, 1))
        self.offsets = offsets
        # gather table: per joint, 3 (channel index, axis) slots in application order;
        # unused slots index the zero pad at D.
        idx = np.full((J, 3), D, dtype=np.int64)
        axes: list[str] = []
        names = sk.channel_names
        index = {n: i for i, n in enumerate(names)}
        root_rot = [c for c in sk.root_order if c[0] == "r"]
        # root rotation order follows root_axis; channel values by name
        order0 = sk.root_axis
        for k, ax in enumerate(order0):
            if f"r{ax.lower()}" in root_rot:
                idx[0, k] = index[f"root.r{ax.lower()}"]
        axes.append(order0)
        for j, b in enumerate(sk.bones, start=1):
            rot = [d for d in b.dofs if d[0] == "r"]
            order = b.rot_order or "".join(d[1].upper() for d in rot)
            order += "".join(a for a in "XYZ" if a not in order)
            for k, ax in enumerate(order):
                ch = f"{b.name}.r{ax.lower()}"
                if ch in index:
                    idx[j, k] = index[ch]
            axes.append(order)
        self.idx = idx
        self.axes = tuple(axes)
        self.trans_idx = np.array([index.get(f"root.t{a}", D) for a in "xyz"], dtype=np.int64)
        self.root_position = np.asarray(sk.root_position, dtype=np.float64)
        self.parents = sk.parents
        self.topo = sk.topo_order
        self.parents_np = np.asarray(self.parents, dtype=np.int64)
        depth = np.zeros(J, dtype=np.int64)
        for j in self.topo[1:]:
            depth[j] = depth[self.parents[j]] + 1
        self.levels = tuple(np.nonzero(depth == d)[0] for d in range(depth.max() + 1))
        self.D = D
        self.J = J


def fk_tables(skeleton: Skeleton) -> FKTables:
    """The :class:`FKTables` of ``skeleton`` (built at trace time; cheap next to FK itself)."""
    return FKTables(skeleton)


def _elem(axis: str, a: jax.Array) -> jax.Array:
    """Elementary rotations for angles ``a [...]`` -> ``[..., 3, 3]``."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    if axis == "X":
        rows = [[o, z, z], [z, c, -s], [z, s, c]]
    elif axis == "Y":
        rows = [[c, z, s], [z, o, z], [-s, z, c]]
    else:
        rows = [[c, -s, z], [s, c, z], [z, z, o]]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def local_rotations(skeleton: Skeleton, poses: jax.typing.ArrayLike) -> jax.Array:
    """``[..., J, 3, 3]`` local rotations C·M·C⁻¹ of ``poses [..., D]`` (vectorised over joints)."""
    return _local_rotations(fk_tables(skeleton), jnp.asarray(poses))


def _local_rotations(tab: FKTables, poses: jax.Array) -> jax.Array:
    pad = jnp.concatenate([poses, jnp.zeros(poses.shape[:-1] + (1,), poses.dtype)], axis=-1)
    ang = pad[..., tab.idx] * tab.to_rad  # [..., J, 3]
    M = None
    for k in range(3):
        Rk = 0.0
        for ax in "XYZ":
            mask = np.array([order[k] == ax for order in tab.axes], dtype=np.float64)
            if mask.any():
                Rk = Rk + _elem(ax, ang[..., k]) * jnp.asarray(mask, poses.dtype)[:, None, None]
        M = Rk if M is None else Rk @ M
    C = jnp.asarray(tab.C, poses.dtype)
    Ci = jnp.asarray(tab.Cinv, poses.dtype)
    return C @ M @ Ci


def fk_with_rotations(
    skeleton: Skeleton, poses: jax.typing.ArrayLike
) -> tuple[jax.Array, jax.Array]:
    """Forward kinematics: positions ``[..., J, 3]`` and global rotations ``[..., J, 3, 3]``."""
    poses = jnp.asarray(poses)
    if not jnp.issubdtype(poses.dtype, jnp.floating):
        poses = poses.astype(jnp.result_type(float))
    tab = fk_tables(skeleton)
    chex.assert_axis_dimension(poses, -1, tab.D)
    L = _local_rotations(tab, poses)
    off = jnp.asarray(tab.offsets, poses.dtype)
    t = jnp.concatenate([poses, jnp.zeros(poses.shape[:-1] + (1,), poses.dtype)], axis=-1)[
        ..., tab.trans_idx
    ]
    G = L  # level 0 (root) is already global
    X = jnp.zeros(poses.shape[:-1] + (tab.J, 3), poses.dtype)
    X = X.at[..., 0, :].set(t + jnp.asarray(tab.root_position, poses.dtype))
    if len(tab.levels) > UNROLL_LEVELS:  # a deep tree: one compiled loop over the joints
        return _fk_loop(tab, G, X, L, off)
    for lev in tab.levels[1:]:
        par = tab.parents_np[lev]
        Gl = G[..., par, :, :] @ L[..., lev, :, :]
        G = G.at[..., lev, :, :].set(Gl)
        X = X.at[..., lev, :].set(X[..., par, :] + jnp.einsum("...kij,kj->...ki", Gl, off[lev]))
    return X, G


#: Trees with more levels than this run forward kinematics as one ``lax.fori_loop`` over the
#: joints (parent first) instead of one unrolled step per level, so compile time stays
#: bounded for any depth (a 256-bone chain: a loop, not 256 unrolled steps).
UNROLL_LEVELS = 32


def _fk_loop(tab: FKTables, G, X, L, off) -> tuple[jax.Array, jax.Array]:
    """The level loop of :func:`fk_with_rotations` as a loop over joints in topological
    order (same products, so the same values)."""
    order = jnp.asarray(np.asarray(tab.topo[1:], np.int32))
    parents = jnp.asarray(tab.parents_np.astype(np.int32))

    def body(k, carry):
        G, X = carry
        j = order[k]
        p = parents[j]
        g = jnp.take(G, p, axis=-3) @ jnp.take(L, j, axis=-3)
        x = jnp.take(X, p, axis=-2) + jnp.einsum("...ij,j->...i", g, off[j])
        G = jax.lax.dynamic_update_index_in_dim(G, g, j, axis=G.ndim - 3)
        X = jax.lax.dynamic_update_index_in_dim(X, x, j, axis=X.ndim - 2)
        return G, X

    G, X = jax.lax.fori_loop(0, order.shape[0], body, (G, X))
    return X, G


def fk(skeleton: Skeleton, poses: jax.typing.ArrayLike) -> jax.Array:
    """Joint positions for poses.

    Args:
      skeleton: static skeleton (hashable; close over it or pass it as a static argument).
      poses: [..., D] channel values in ``skeleton.channel_names`` order (AMC units).

    Returns:
      [..., J, 3] positions of the END point of every bone (joint 0: the root position),
      in ASF data units.
    """
    return fk_with_rotations(skeleton, poses)[0]


def rest_positions(skeleton: Skeleton) -> np.ndarray:
    """``[J, 3]`` rest positions straight from the ASF (root position + chained offsets)."""
    tab = fk_tables(skeleton)
    X = np.zeros((tab.J, 3))
    for j in tab.topo:
        p = tab.parents[j]
        X[j] = tab.root_position if p < 0 else X[p] + tab.offsets[j]
    return X


#: FK jitted with the skeleton static: one program per (skeleton, chunk shape, dtype), cached
#: by ``jax.jit`` itself.
_fk_jit = jax.jit(fk, static_argnums=0)


def fk_numpy(skeleton: Skeleton, poses, *, chunk: int = 1024) -> np.ndarray:
    """Host helper: FK of ``poses [N, D]`` -> ``[N, J, 3]`` NumPy, in fixed-size chunks.

    One jitted program per (skeleton, chunk, dtype) is compiled and reused for any N (the last
    chunk is padded), so loading many takes of different lengths compiles once.
    """
    poses = np.asarray(poses)
    dtype = np.float64 if jax.config.jax_enable_x64 else np.float32
    poses = poses.astype(dtype).reshape(-1, skeleton.n_channels)
    N = len(poses)
    out = np.empty((N, skeleton.n_joints, 3), dtype=dtype)
    for s in range(0, N, chunk):
        part = poses[s : s + chunk]
        n = len(part)
        if n < chunk:
            part = np.concatenate([part, np.zeros((chunk - n, part.shape[1]), dtype)], axis=0)
        out[s : s + n] = np.asarray(_fk_jit(skeleton, part))[:n]
    return out
