"""The grid MDP over the latent space: S = nx·ny states, 8 neighbour moves, deterministic.

State ``s = ix * ny + iy`` is the grid point ``(gx[ix], gy[iy])`` (the latent grid's
ordering). Action ``a`` moves by ``ACTIONS[a] = (dix, diy)``.

Border (a documented choice): a move that would leave the grid keeps the agent where it is
(``next_state[s, a] = s``) and pays the reward of the state it stays in, as in the usual
grid-world convention. No action is ever masked, so every state has the same 8 actions and
the Q-table is a dense ``[S, A]`` array.

Move limit (optional, :func:`limit_moves`): a move whose cost (e.g. the pose change between
the two grid poses) exceeds a limit is treated like a move off the grid — the agent stays —
so every path the learners can take is made of short moves only. :func:`connected_move_limit`
raises a limit that would split the confident region into pieces none of which keeps half of
it (a capture sampled densely in time, whose every move is long in frame steps).

References:
  Reinforcement Learning in Latent Space, Sec. 4 (states are latent grid points; actions move
  to a neighbouring grid point).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import jax
import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.rl.types import GridMDP

__all__ = [
    "ACTIONS",
    "GridMDP",
    "connected_move_limit",
    "default_start",
    "limit_moves",
    "make_grid_mdp",
    "mdp_from_latent_grid",
    "nearest_state",
    "state_index",
]

#: The 8 neighbour moves ``(dix, diy)``; the index is the action id.
ACTIONS: tuple[tuple[int, int], ...] = (
    (-1, -1),
    (-1, 0),
    (-1, 1),
    (0, -1),
    (0, 1),
    (1, -1),
    (1, 0),
    (1, 1),
)


def state_index(ix, iy, ny: int):
    """``s = ix * ny + iy`` (works on ints and arrays)."""
    return ix * ny + iy


def _next_state_table(nx: int, ny: int) -> np.ndarray:
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    ix, iy = ix.reshape(-1), iy.reshape(-1)
    cols = []
    for dix, diy in ACTIONS:
        jx, jy = ix + dix, iy + diy
        inside = (jx >= 0) & (jx < nx) & (jy >= 0) & (jy < ny)
        cols.append(np.where(inside, jx * ny + jy, ix * ny + iy))
    return np.stack(cols, axis=1).astype(np.int32)


def _finite(name: str, arr: np.ndarray) -> None:
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr).reshape(arr.shape[0], -1).all(axis=1))[0, 0])
        raise JaxlrlError(
            f"non-finite value (NaN/inf) at grid state {bad}; expected finite numbers everywhere",
            field=name,
        )


def make_grid_mdp(
    shape: tuple[int, int],
    variance: jax.typing.ArrayLike,
    effector: jax.typing.ArrayLike,
    body_points: jax.typing.ArrayLike | None = None,
    *,
    points: jax.typing.ArrayLike | None = None,
) -> GridMDP:
    """Builds the grid MDP from plain per-state arrays.

    Args:
      shape: ``(nx, ny)``; ``S = nx * ny``.
      variance: ``[S]`` predictive variance per state (finite, ≥ 0).
      effector: ``[S, 3]`` effector position per state.
      body_points: ``[S, K, 3]`` chain of points checked against obstacles (consecutive
        points are segments, e.g. the arm's joints from the thorax end to the fist; the
        effector is appended as the chain's last point); ``None`` uses the effector alone
        (``K = 1``: a point test).
      points: ``[S, Q]`` latent coordinates; ``None`` uses the integer grid coordinates.

    Returns:
      A :class:`GridMDP` with numpy arrays (float64 geometry, int32 tables).

    Raises:
      JaxlrlError: wrong shapes or non-finite values (named by field).
    """
    if len(tuple(shape)) != 2 or any(int(n) < 1 for n in shape):
        raise JaxlrlError(f"grid shape must be two positive ints, got {shape!r}", field="shape")
    nx, ny = (int(n) for n in shape)
    S = nx * ny
    variance = np.asarray(variance, dtype=np.float64)
    effector = np.asarray(effector, dtype=np.float64)
    if variance.shape != (S,):
        raise JaxlrlError(f"expected shape [S={S}], got {variance.shape}", field="variance")
    if effector.shape != (S, 3):
        raise JaxlrlError(f"expected shape [S={S}, 3], got {effector.shape}", field="effector")
    if body_points is None:
        body_points = effector[:, None, :]
    body_points = np.asarray(body_points, dtype=np.float64)
    if body_points.ndim != 3 or body_points.shape[0] != S or body_points.shape[2] != 3:
        raise JaxlrlError(
            f"expected shape [S={S}, K, 3], got {body_points.shape}", field="body_points"
        )
    _finite("variance", variance)
    _finite("effector", effector)
    _finite("body_points", body_points)
    if np.any(variance < 0):
        raise JaxlrlError("variance must be >= 0", field="variance")
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    coords = np.stack([ix.reshape(-1), iy.reshape(-1)], axis=1).astype(np.int32)
    if points is None:
        points = coords.astype(np.float64)
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[0] != S:
        raise JaxlrlError(f"expected shape [S={S}, Q], got {points.shape}", field="points")
    return GridMDP(
        next_state=_next_state_table(nx, ny),
        coords=coords,
        points=points,
        variance=variance,
        effector=effector,
        body_points=body_points,
    )


def mdp_from_latent_grid(
    grid: Any,
    arm_joint_indices: Sequence[int] | None = None,
    *,
    effector_joint_index: int | None = None,
) -> GridMDP:
    """Builds the MDP from a latent grid (duck-typed: reads only the fields named below).

    With ``arm_joint_indices`` and ``effector_joint_index`` from the skeleton (e.g.
    ``motion.arm_indices(skeleton, side)`` and ``motion.effector_index(skeleton, effector)``)
    this is the MDP the planning pipeline builds: effector ``joints[:, effector_joint_index]``,
    body points ``joints[:, arm_joint_indices]``, a chain in that order (e.g. thorax end →
    shoulder → elbow → wrist → hand → fist): :func:`jaxlrl.rl.compile_task` appends the
    effector and tests every segment between consecutive points against the obstacles.

    Args:
      grid: object with ``axes = (gx [nx], gy [ny])``, ``points [S, Q]``, ``variance [S]``,
        ``joints [S, J, 3]`` and ``fist [S, 3]`` (the latent package's ``LatentGrid``).
      arm_joint_indices: joint indices (into J) of the arm chain checked against obstacles,
        ordered along the chain (segments join consecutive joints); ``None`` checks the
        effector only.
      effector_joint_index: use ``joints[:, index]`` as the effector instead of ``fist``.

    Returns:
      The :class:`GridMDP` (``body_points [S, len(arm_joint_indices), 3]``).

    Raises:
      JaxlrlError: joint indices outside ``[0, J)``, or what :func:`make_grid_mdp` raises.
    """
    gx, gy = grid.axes
    shape = (int(np.shape(gx)[0]), int(np.shape(gy)[0]))
    joints = np.asarray(grid.joints, dtype=np.float64)
    J = joints.shape[1]
    if effector_joint_index is None:
        effector = np.asarray(grid.fist, dtype=np.float64)
    else:
        if not 0 <= int(effector_joint_index) < J:
            raise JaxlrlError(
                f"effector joint index must lie in [0, {J}), got {effector_joint_index}",
                field="effector_joint_index",
            )
        effector = joints[:, int(effector_joint_index)]
    body = None
    if arm_joint_indices is not None:
        idx = np.asarray(list(arm_joint_indices), dtype=np.int64)
        if idx.size == 0 or idx.min() < 0 or idx.max() >= J:
            raise JaxlrlError(
                f"arm joint indices must lie in [0, {J}), got {idx.tolist()}",
                field="arm_joint_indices",
            )
        body = joints[:, idx]
    return make_grid_mdp(
        shape, np.asarray(grid.variance), effector, body, points=np.asarray(grid.points)
    )


def nearest_state(mdp: GridMDP, point: jax.typing.ArrayLike) -> int:
    """Grid state nearest (Euclidean, latent space) to ``point [Q]`` (ties: lowest state).

    Args:
      mdp: the grid MDP (``points [S, Q]``).
      point: ``[Q]`` latent point (pass ``x[:Q]`` for a model with more latent dims).

    Returns:
      The state index.

    Raises:
      JaxlrlError: ``point`` is not ``Q`` finite numbers.
    """
    pts = np.asarray(mdp.points)
    point = np.asarray(point, dtype=np.float64).reshape(-1)
    if point.shape != (pts.shape[1],) or not np.all(np.isfinite(point)):
        raise JaxlrlError(
            f"expected a finite latent point of length {pts.shape[1]}, got {point.tolist()}",
            field="start",
        )
    return int(np.argmin(np.sum((pts - point) ** 2, axis=1)))


def default_start(mdp: GridMDP) -> int:
    """The most confident (lowest-variance) state; used when no guard-pose point is given."""
    return int(np.argmin(np.asarray(mdp.variance)))


def _move_costs(move_cost: jax.typing.ArrayLike, next_state: np.ndarray) -> np.ndarray:
    """``move_cost`` as float64, checked: the shape of ``next_state``, finite, >= 0."""
    cost = np.asarray(move_cost, dtype=np.float64)
    if cost.shape != next_state.shape:
        raise JaxlrlError(
            f"expected shape {list(next_state.shape)}, got {list(cost.shape)}", field="move_cost"
        )
    _finite("move_cost", cost)
    if np.any(cost < 0):
        raise JaxlrlError("move costs must be >= 0", field="move_cost")
    return cost


def _check_limit(value: Any, field: str) -> None:
    """A move limit: a finite number > 0."""
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not (math.isfinite(value) and value > 0)
    ):
        raise JaxlrlError(f"expected a finite number > 0, got {value!r}", field=field)


def limit_moves(mdp: GridMDP, move_cost: jax.typing.ArrayLike, limit: float) -> GridMDP:
    """The MDP with every move costing more than ``limit`` turned into a stay.

    A limited move behaves like a move off the grid (``next_state[s, a] = s``): the agent
    stays and is paid the reward of the state it stays in. Used by the planner to keep every
    move of a path within a pose step (``PlanConfig.max_move_step``).

    Args:
      mdp: the grid MDP.
      move_cost: ``[S, A]`` cost of each move (finite, >= 0; stays may cost anything).
      limit: the largest allowed cost (finite, > 0).

    Returns:
      A :class:`GridMDP` with the new ``next_state`` (every other field shared).

    Raises:
      JaxlrlError: a wrong shape, a non-finite or negative cost, or a bad limit.
    """
    nxt = np.asarray(mdp.next_state)
    cost = _move_costs(move_cost, nxt)
    _check_limit(limit, "limit")
    stay = np.arange(nxt.shape[0], dtype=nxt.dtype)[:, None]
    return mdp._replace(next_state=np.where(cost > limit, stay, nxt).astype(np.int32))


def connected_move_limit(
    next_state: jax.typing.ArrayLike,
    move_cost: jax.typing.ArrayLike,
    nodes: jax.typing.ArrayLike,
    floor: float,
    keep: float = 0.5,
) -> float:
    """The smallest move limit ``>= floor`` under which the largest connected piece of the
    ``nodes`` (moves between two of them only) holds at least ``keep`` of the states its
    largest piece holds without any limit.

    A limit removes the long moves. Where they are a few isolated jumps, the region stays
    in one piece and ``floor`` is returned. Where most moves are long, because the data was
    sampled so densely in time that one grid move spans several frame steps, the limit
    shatters the region; the limit is then raised to the least cost at which a piece keeps
    ``keep`` of it (Kruskal's sweep over the moves in order of cost, union-find).

    Args:
      next_state: ``[S, A]`` successors (a move off the grid is ``next_state[s, a] = s``).
      move_cost: ``[S, A]`` cost of each move (finite, >= 0, the same both ways).
      nodes: ``[S]`` bool, the states that count (e.g. the confident ones).
      floor: the limit asked for (finite, > 0).
      keep: share of the unlimited largest piece the limited one must keep, in (0, 1].

    Returns:
      The limit (``floor`` or one of the move costs).

    Raises:
      JaxlrlError: mismatched shapes, bad costs, a bad ``floor`` or ``keep``.
    """
    nxt = np.asarray(next_state)
    cost = _move_costs(move_cost, nxt)
    mask = np.asarray(nodes, dtype=bool)
    if mask.shape != nxt.shape[:1]:
        raise JaxlrlError(f"expected shape [{nxt.shape[0]}], got {list(mask.shape)}", field="nodes")
    _check_limit(floor, "floor")
    if isinstance(keep, bool) or not (isinstance(keep, (int, float)) and 0 < keep <= 1):
        raise JaxlrlError(f"expected a fraction in (0, 1], got {keep!r}", field="keep")
    S = nxt.shape[0]
    src, act = np.nonzero((nxt != np.arange(S)[:, None]) & mask[:, None] & mask[nxt])
    dst = nxt[src, act]
    one_way = src < dst  # each move once (the grid's moves come in pairs)
    src, dst, w = src[one_way], dst[one_way], cost[src, act][one_way]
    order = np.argsort(w, kind="stable")
    parent = np.arange(S)
    size = np.ones(S, np.int64)

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    grown = []  # (cost, largest piece so far) after each merge
    largest = 1 if mask.any() else 0
    for k in order:
        a, b = root(int(src[k])), root(int(dst[k]))
        if a == b:
            continue
        if size[a] < size[b]:
            a, b = b, a
        parent[b] = a
        size[a] += size[b]
        largest = max(largest, int(size[a]))
        grown.append((float(w[k]), largest))
    need = keep * largest
    first = next((c for c, n in grown if n >= need), 0.0) if largest > 1 else 0.0
    return max(float(floor), first)
