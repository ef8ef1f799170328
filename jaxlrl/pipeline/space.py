"""The planning state space: a grid over the 2-D latent space, the model's predicted pose and
variance at every grid point, and the forward kinematics of those poses.

The GP layer (:mod:`jaxlrl.latent`) predicts poses; this module composes its predictions
with :func:`jaxlrl.motion.fk`, so the latent package never needs to know about fists.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxlrl import rl
from jaxlrl.errors import JaxlrlError
from jaxlrl.latent import LatentModel, grid_points, predict
from jaxlrl.motion import Dataset, Skeleton, effector_index, fk
from jaxlrl.pipeline.config import (
    CONFIDENT_QUANTILE,
    DEFAULT_GRID_CELLS_PER_STEP,
    DEFAULT_GRID_MARGIN,
    DEFAULT_GRID_SHAPE,
    GRID_RULE_CAP,
    GRID_RULE_FLOOR,
    PlanConfig,
)

__all__ = [
    "LatentGrid",
    "build_grid",
    "confidence_bound",
    "confidence_reference",
    "data_grid_shape",
    "grid_shape_rule",
    "grid_state",
    "make_grid",
    "variance_grid",
]


class LatentGrid(NamedTuple):
    """Latent grid over the data's bounding box (the RL state space).

    State ``s = ix * ny + iy`` sits at ``points[s] = (gx[ix], gy[iy])``.
    """

    points: jax.Array  # [S, 2]
    axes: tuple  # (gx [nx], gy [ny])
    mean_pose: jax.Array  # [S, D] data units
    variance: jax.Array  # [S]
    joints: jax.Array  # [S, J, 3] FK joint positions
    fist: jax.Array  # [S, 3] effector position
    #: ``[N]`` the confidence reference measured at another resolution
    #: (:func:`make_grid`'s ``reference_shape``); ``None``: at this grid's own states
    reference: np.ndarray | None = None


def _check_grid(model: LatentModel, shape, margin) -> None:
    if model.latent_dim != 2:
        raise JaxlrlError(
            f"the latent grid needs a 2-D latent space, this model has Q = {model.latent_dim}",
            field="latent_dim",
        )
    if len(shape) != 2 or min(int(shape[0]), int(shape[1])) < 2:
        raise JaxlrlError(f"grid shape must be two sizes >= 2, got {shape}", field="shape")
    if not (margin >= 0):
        raise JaxlrlError(f"margin must be >= 0, got {margin}", field="margin")


def make_grid(
    model: LatentModel,
    skeleton: Skeleton,
    *,
    shape: tuple[int, int] = DEFAULT_GRID_SHAPE,
    margin: float = DEFAULT_GRID_MARGIN,
    effector: str = "left_fist",
    reference_shape: tuple[int, int] | None = None,
) -> LatentGrid:
    """Predictions and forward kinematics on a latent grid.

    Args:
      model: a fitted model with ``Q = 2``.
      skeleton: :class:`jaxlrl.motion.Skeleton` of the data's channels.
      shape: ``(nx, ny)`` grid points per axis (``S = nx * ny``).
      margin: grid extends past the latent bounding box by this fraction per side.
      effector: joint whose position is ``fist``.
      reference_shape: ``(nx, ny)`` of the grid (same box and margin) the confidence
        reference is measured on (:func:`confidence_reference`); ``None`` or ``shape``:
        this grid itself.

    Returns:
      :class:`LatentGrid` (``points [S, 2]``, ``mean_pose [S, D]``, ``variance [S]``,
      ``joints [S, J, 3]``, ``fist [S, 3]``, ``reference``).

    Raises:
      JaxlrlError: ``Q != 2``, a grid size below 2 or a negative margin.
    """
    _check_grid(model, shape, margin)
    reference = None
    if reference_shape is not None and tuple(reference_shape) != tuple(shape):
        _check_grid(model, reference_shape, margin)
        _, _, ref_pts = grid_points(np.asarray(model.x), shape=reference_shape, margin=margin)
        _, ref_var = predict(model, jnp.asarray(ref_pts, model.arrays.x.dtype))
        reference = _nearest_variance(ref_pts, np.asarray(ref_var), model.x)
    gx, gy, pts = grid_points(np.asarray(model.x), shape=shape, margin=margin)
    points = jnp.asarray(pts, model.arrays.x.dtype)
    mean, var = predict(model, points)
    joints = jax.jit(fk, static_argnums=0)(skeleton, mean)
    fist = joints[:, effector_index(skeleton, effector)]
    return LatentGrid(
        points=points,
        axes=(jnp.asarray(gx), jnp.asarray(gy)),
        mean_pose=mean,
        variance=var,
        joints=joints,
        fist=fist,
        reference=reference,
    )


def build_grid(model: LatentModel, dataset: Dataset, cfg: PlanConfig) -> LatentGrid:
    """The grid of a run (``cfg.grid_shape``, ``cfg.grid_margin``, the confidence reference
    at ``cfg.confidence_grid``) on ``dataset``'s skeleton."""
    return make_grid(
        model,
        dataset.skeleton,
        shape=cfg.grid_shape,
        margin=cfg.grid_margin,
        reference_shape=cfg.confidence_grid,
    )


def variance_grid(
    model: LatentModel,
    *,
    shape: tuple[int, int] = DEFAULT_GRID_SHAPE,
    margin: float = DEFAULT_GRID_MARGIN,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Predictive variance on the latent grid (no poses or FK): for latent-map figures.

    Returns:
      ``(gx [nx], gy [ny], var [S])`` with ``s = ix * ny + iy``.
    """
    _check_grid(model, shape, margin)
    gx, gy, pts = grid_points(np.asarray(model.x), shape=shape, margin=margin)
    _, var = predict(model, pts)
    return gx, gy, np.asarray(var)


def grid_state(grid: LatentGrid, point: jax.typing.ArrayLike) -> int:
    """Grid state nearest (Euclidean, latent space) to ``point [Q]`` (``rl.nearest_state``)."""
    mdp = rl.mdp_from_latent_grid(grid)
    return rl.nearest_state(mdp, point)


def confidence_reference(grid: LatentGrid, latents: jax.typing.ArrayLike) -> np.ndarray:
    """The grid variance at the training data: for every training latent point, the variance
    of its nearest grid state, sorted (``[N]``).

    This is the reference the planner's confidence is measured against at the resolution it
    plans on. The GP variance at the training points themselves is close to the noise level,
    and grid states lie between them (up to half a cell away): measured against the points,
    hardly a grid state is "confident" and the confident ones do not connect, on any grid
    (``experiments/calibrate.py``). Measured against the data's own cells, every cell the data
    passes through is as confident as the data, and the confident region follows the
    training sequences.

    A grid made with a ``reference_shape`` (:func:`make_grid`) carries the reference of
    that resolution instead (``grid.reference``, of its model's training latents): a finer
    grid's nearest states lie closer to the data, where the variance is lower, so a
    reference taken on the planning grid itself tightens as the grid is refined
    (``docs/generality.md``).

    Raises:
      JaxlrlError: ``latents`` is not ``[N, 2]`` finite numbers with ``N >= 1``, or not as
        many as the grid's own reference holds.
    """
    x = np.asarray(latents, dtype=np.float64)
    pts = np.asarray(grid.points, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] == 0 or x.shape[1] < pts.shape[1] or not np.isfinite(x).all():
        raise JaxlrlError(
            f"expected finite training latents [N, >= {pts.shape[1]}], got shape {x.shape}",
            field="latents",
        )
    if grid.reference is None:
        return _nearest_variance(pts, np.asarray(grid.variance), x)
    if len(grid.reference) != x.shape[0]:
        raise JaxlrlError(
            f"this grid's confidence reference holds {len(grid.reference)} training latents, "
            f"got {x.shape[0]}",
            field="latents",
        )
    return np.asarray(grid.reference, np.float64)


def _nearest_variance(pts, variance, latents) -> np.ndarray:
    """``[N]`` sorted: the variance of each training latent's nearest point of ``pts``."""
    pts = np.asarray(pts, np.float64)
    x = np.asarray(latents, np.float64)[:, : pts.shape[1]]
    nearest = np.empty(x.shape[0], np.int64)
    for i in range(0, x.shape[0], 1024):  # [1024, S] distances at a time
        d = ((x[i : i + 1024, None, :] - pts[None]) ** 2).sum(-1)
        nearest[i : i + 1024] = d.argmin(axis=1)
    return np.sort(np.asarray(variance, np.float64)[nearest])


def confidence_bound(grid: LatentGrid, latents: jax.typing.ArrayLike) -> float:
    """The planner's confidence bound: the :data:`~jaxlrl.pipeline.config.CONFIDENT_QUANTILE`
    of :func:`confidence_reference` (a grid state is confident at or below it)."""
    return float(np.quantile(confidence_reference(grid, latents), CONFIDENT_QUANTILE))


def grid_shape_rule(
    latents: np.ndarray,
    seq_starts: np.ndarray,
    *,
    margin: float = DEFAULT_GRID_MARGIN,
    cells_per_step: float = DEFAULT_GRID_CELLS_PER_STEP,
    floor: int = GRID_RULE_FLOOR,
    cap: int = GRID_RULE_CAP,
) -> tuple[int, int]:
    """A grid shape from the data: ``cells_per_step`` cells per median distance between
    consecutive latents of the same sequence, along each axis of the latent bounding box
    plus ``margin`` (the box :func:`make_grid` spans), each count clipped to ``[floor, cap]``.

    Args:
      latents: ``[N, 2]`` training latents.
      seq_starts: ``[P]`` first row of each sequence.

    Returns:
      ``(nx, ny)``: ``clip(ceil(span · (1 + 2 · margin) · cells_per_step / step) + 1)``.

    Raises:
      JaxlrlError: latents not ``[N, 2]`` finite numbers, no two consecutive distinct
        latents in a sequence, or bad settings (the field named).
    """
    x = np.asarray(latents, np.float64)
    if x.ndim != 2 or x.shape[1] != 2 or x.shape[0] < 2 or not np.isfinite(x).all():
        raise JaxlrlError(
            f"expected finite latents [N >= 2, 2], got shape {x.shape}", field="latents"
        )
    if not (cells_per_step > 0 and math.isfinite(cells_per_step)):
        raise JaxlrlError(f"expected a number > 0, got {cells_per_step!r}", field="cells_per_step")
    if not 2 <= int(floor) <= int(cap):
        raise JaxlrlError(f"expected 2 <= floor <= cap, got {floor}, {cap}", field="floor")
    bounds = [*np.asarray(seq_starts, np.int64).tolist(), x.shape[0]]
    steps = np.concatenate(
        [np.linalg.norm(np.diff(x[a:b], axis=0), axis=1) for a, b in zip(bounds[:-1], bounds[1:])]
        + [np.zeros(0)]
    )
    steps = steps[steps > 0]
    if steps.size == 0:
        raise JaxlrlError("no two consecutive latents of a sequence differ", field="latents")
    step = float(np.median(steps))
    span = (x.max(axis=0) - x.min(axis=0)) * (1.0 + 2.0 * margin)
    counts = np.ceil(span * cells_per_step / step - 1e-9).astype(np.int64) + 1
    nx, ny = np.clip(counts, int(floor), int(cap)).tolist()
    return int(nx), int(ny)


def data_grid_shape(model: LatentModel, **kwargs) -> tuple[int, int]:
    """:func:`grid_shape_rule` on a fitted model's training latents and sequences."""
    return grid_shape_rule(
        np.asarray(model.x)[:, :2], np.asarray(model.arrays.seq_starts), **kwargs
    )
