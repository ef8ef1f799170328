"""The fitted latent model: arrays (a NamedTuple) plus static settings (a frozen dataclass).

Shape legend: ``N`` frames, ``D`` channels, ``Q`` latent dims, ``P`` sequences,
``M = N − oP`` dynamics pairs (GPDM; 0 otherwise), ``Qi`` dynamics input dims.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxlrl.errors import JaxlrlError
from jaxlrl.latent.backconstraint import bc_kernel, bc_latents, bc_objective
from jaxlrl.latent.gpdm import channel_log_w, dynamics_pairs, gpdm_objective
from jaxlrl.latent.gplvm import GPParams, gplvm_objective
from jaxlrl.latent.kernels import add_diagonal, dyn_kernel, rbf_y
from jaxlrl.latent.sparse import (
    sparse_cache,
    sparse_channel_log_w,
    sparse_gpdm_objective,
    sparse_gplvm_objective,
)
from jaxlrl.settings import config_from_dict

__all__ = [
    "MODELS",
    "KINDS",
    "ModelKind",
    "kind_of",
    "ModelSpec",
    "FitData",
    "LatentArrays",
    "GPLVMArrays",
    "GPDMArrays",
    "BCArrays",
    "SparseGPLVMArrays",
    "SparseGPDMArrays",
    "LatentModel",
    "SPARSE_MODELS",
    "objective",
    "latents_of",
    "build_model",
]


@dataclasses.dataclass(frozen=True)
class ModelSpec:
    """Static (hashable) description of a model: never traced."""

    model: str = "gpdm"  # one of MODELS
    latent_dim: int = 2  # Q
    lam: float = 1.0  # weight of L_X (D/Q when balanced)
    order: int = 1  # dynamics order
    velocity: bool = False  # velocity dynamics
    bias: bool = False  # bias term in the Y kernel
    x_prior: bool = True  # unit-Gaussian prior on X (GPLVM / bc-GPLVM)
    bc_gamma: float = 1.0  # back-constraint inverse squared width
    likelihood: str = "auto"  # GP-likelihood route (jaxlrl.latent.likelihood.IMPLS)
    sparse: int = 0  # inducing points M of the sparse model (0: the exact GP)
    w_update: str = "joint"  # channel scales W: "joint" or "profile" (closed form; GPDM)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ModelSpec:
        """The spec of ``d`` (missing keys take their defaults).

        Raises:
          JaxlrlError: ``d`` has keys that are not fields, naming them.
        """
        return config_from_dict(cls, d)


class FitData(NamedTuple):
    """Arrays an objective needs besides the parameters."""

    y: jax.Array  # [N, D] standardised data
    in_idx: jax.Array  # [M] dynamics window starts (int32)
    start_idx: jax.Array  # [oP] sequence-start frames (int32)
    kbc: jax.Array  # [N, N] back-constraint kernel (bc-gplvm) or [0, 0]


class GPLVMArrays(NamedTuple):
    """The arrays of a fitted GPLVM or ``pca`` model (what a checkpoint stores)."""

    params: GPParams  # the optimised unconstrained parameters
    x: jax.Array  # [N, Q] latents
    y: jax.Array  # [N, D] standardised training data
    mean: jax.Array  # [D] standardiser mean (data units)
    std: jax.Array  # [D] standardiser scale (data units)
    seq_starts: jax.Array  # [P] int32
    chol_y: jax.Array  # [N, N] lower Cholesky factor of K_Y (+ jitter)
    alpha_y: jax.Array  # [N, D] K_Y⁻¹ Y
    jitter: jax.Array  # [] diagonal jitter used


class GPDMArrays(NamedTuple):
    """The arrays of a fitted GPDM: those of :class:`GPLVMArrays` plus the dynamics."""

    params: GPParams
    x: jax.Array  # [N, Q]
    y: jax.Array  # [N, D]
    mean: jax.Array  # [D]
    std: jax.Array  # [D]
    seq_starts: jax.Array  # [P] int32
    chol_y: jax.Array  # [N, N]
    alpha_y: jax.Array  # [N, D]
    jitter: jax.Array  # []
    x_in: jax.Array  # [M, Qi] dynamics inputs
    chol_x: jax.Array  # [M, M] lower Cholesky factor of K_X (+ jitter)
    alpha_x: jax.Array  # [M, Q] K_X⁻¹ X_out


class BCArrays(NamedTuple):
    """The arrays of a fitted back-constrained GPLVM: :class:`GPLVMArrays` plus the
    back-constraint (``x = k_bc(y, y_bc) a_bc``)."""

    params: GPParams  # params.x holds the weights A
    x: jax.Array  # [N, Q] latents K_bc A
    y: jax.Array  # [N, D]
    mean: jax.Array  # [D]
    std: jax.Array  # [D]
    seq_starts: jax.Array  # [P] int32
    chol_y: jax.Array  # [N, N]
    alpha_y: jax.Array  # [N, D]
    jitter: jax.Array  # []
    y_bc: jax.Array  # [N, D] data the back-constraint is anchored on
    a_bc: jax.Array  # [N, Q] back-constraint weights


class SparseGPLVMArrays(NamedTuple):
    """The arrays of a sparse GPLVM (:mod:`jaxlrl.latent.sparse`): ``chol_y`` / ``alpha_y``
    are ``L = chol(K_mm) [M, M]`` and ``α [M, D]`` on the inducing inputs ``z_y``."""

    params: GPParams  # a SparseParams
    x: jax.Array  # [N, Q]
    y: jax.Array  # [N, D]
    mean: jax.Array  # [D]
    std: jax.Array  # [D]
    seq_starts: jax.Array  # [P] int32
    chol_y: jax.Array  # [M, M]
    alpha_y: jax.Array  # [M, D]
    jitter: jax.Array  # []
    z_y: jax.Array  # [M, Q] inducing inputs of the pose mapping
    chol_by: jax.Array  # [M, M] L_B of the pose mapping


class SparseGPDMArrays(NamedTuple):
    """The arrays of a sparse GPDM: :class:`SparseGPLVMArrays` plus the dynamics on its
    own inducing inputs (``x_in``, ``chol_x``, ``alpha_x``, ``chol_bx``)."""

    params: GPParams  # a SparseParams
    x: jax.Array  # [N, Q]
    y: jax.Array  # [N, D]
    mean: jax.Array  # [D]
    std: jax.Array  # [D]
    seq_starts: jax.Array  # [P] int32
    chol_y: jax.Array  # [M, M]
    alpha_y: jax.Array  # [M, D]
    jitter: jax.Array  # []
    z_y: jax.Array  # [M, Q]
    chol_by: jax.Array  # [M, M]
    x_in: jax.Array  # [Mx, Qi] inducing inputs of the dynamics
    chol_x: jax.Array  # [Mx, Mx] chol(K_mm) of the dynamics
    alpha_x: jax.Array  # [Mx, Q]
    chol_bx: jax.Array  # [Mx, Mx] L_B of the dynamics


#: Any model's arrays (each kind has its own type: :attr:`ModelKind.arrays`).
LatentArrays = GPLVMArrays | GPDMArrays | BCArrays | SparseGPLVMArrays | SparseGPDMArrays


def _gpdm_objective(params, data: FitData, jitter, spec: ModelSpec, side_by_side: bool):
    return gpdm_objective(
        params,
        data.y,
        data.in_idx,
        data.start_idx,
        lam=spec.lam,
        order=spec.order,
        velocity=spec.velocity,
        bias=spec.bias,
        jitter=jitter,
        impl=spec.likelihood,
        side_by_side=side_by_side,
        w_update=spec.w_update,
    )


def _sparse_gpdm(params, data: FitData, jitter, spec: ModelSpec, side_by_side: bool):
    del side_by_side
    return sparse_gpdm_objective(
        params,
        data.y,
        data.in_idx,
        data.start_idx,
        lam=spec.lam,
        order=spec.order,
        velocity=spec.velocity,
        bias=spec.bias,
        jitter=jitter,
        w_update=spec.w_update,
    )


def _gplvm_objective(params, data: FitData, jitter, spec: ModelSpec, side_by_side: bool):
    del side_by_side
    return gplvm_objective(
        params, data.y, bias=spec.bias, x_prior=spec.x_prior, jitter=jitter, impl=spec.likelihood
    )


def _sparse_gplvm(params, data: FitData, jitter, spec: ModelSpec, side_by_side: bool):
    del side_by_side
    return sparse_gplvm_objective(
        params, data.y, bias=spec.bias, x_prior=spec.x_prior, jitter=jitter
    )


def _bc_objective(params, data: FitData, jitter, spec: ModelSpec, side_by_side: bool):
    del side_by_side
    return bc_objective(
        params,
        data.y,
        data.kbc,
        bias=spec.bias,
        x_prior=spec.x_prior,
        jitter=jitter,
        impl=spec.likelihood,
    )


def _pca_objective(params, data: FitData, jitter, spec: ModelSpec, side_by_side: bool):
    """Latents fixed at PCA; only the kernel is learned (no X prior: X does not move)."""
    del side_by_side
    frozen = params._replace(x=jax.lax.stop_gradient(params.x))
    return gplvm_objective(
        frozen, data.y, bias=spec.bias, x_prior=False, jitter=jitter, impl=spec.likelihood
    )


def _pca_dyn_objective(params, data: FitData, jitter, spec: ModelSpec, side_by_side: bool):
    """PCA latents held fixed; the GPDM's pose-mapping and dynamics hyperparameters (and
    per-channel scales ``W``) are learned, so predictions and dynamics rollouts work."""
    frozen = params._replace(x=jax.lax.stop_gradient(params.x))
    return _gpdm_objective(frozen, data, jitter, spec, side_by_side)


def _own_latents(params, data: FitData):
    del data
    return params.x


def _bc_of(params, data: FitData):
    return bc_latents(params.x, data.kbc)


def _start_at(x0, x_noisy, data: FitData):
    """Initial ``params.x``: the perturbed PCA latents."""
    del x0, data
    return x_noisy


def _start_at_pca(x0, x_noisy, data: FitData):
    """Initial ``params.x`` of a model whose latents stay at PCA."""
    del x_noisy, data
    return x0


def _start_bc(x0, x_noisy, data: FitData, ridge=1e-3):
    """Initial back-constraint weights ``A``: ridge least squares, ``K_bc A ≈ x_noisy``."""
    del x0
    kbc = data.kbc
    n = kbc.shape[0]
    return jnp.linalg.solve(kbc.T @ kbc + ridge * jnp.eye(n, dtype=kbc.dtype), kbc.T @ x_noisy)


def _chol_alpha(k, r):
    chol = jnp.linalg.cholesky(k)
    return chol, jax.scipy.linalg.cho_solve((chol, True), r)


def _no_extras(x, params, data: FitData, jitter, spec: ModelSpec) -> dict:
    del x, params, data, jitter, spec
    return {}


def _dyn_extras(x, params, data: FitData, jitter, spec: ModelSpec) -> dict:
    """The dynamics' cached arrays: inputs, Cholesky factor of ``K_X``, ``K_X⁻¹ X_out``."""
    x_in, x_out = dynamics_pairs(x, data.in_idx, order=spec.order, velocity=spec.velocity)
    kx = add_diagonal(dyn_kernel(x_in, x_in, params.kx, white=True), jitter)
    chol_x, alpha_x = _chol_alpha(kx, x_out)
    return {"x_in": x_in, "chol_x": chol_x, "alpha_x": alpha_x}


def _bc_extras(x, params, data: FitData, jitter, spec: ModelSpec) -> dict:
    del x, jitter, spec
    return {"y_bc": data.y, "a_bc": params.x}


@dataclasses.dataclass(frozen=True)
class ModelKind:
    """One latent model kind: everything the fit, the checkpoints, the predictions and the
    sparse variant need to know about it (one entry of :data:`KINDS`).

    Attributes:
      name: the ``FitConfig.model`` / ``ModelSpec.model`` string.
      objective: ``(params, data, jitter, spec, side_by_side) -> []`` of the exact model.
      sparse_objective: the same for the inducing-point model (``None``: no sparse variant).
      latents: ``(params, data) -> X [N, Q]``.
      init_x: ``(x0, x_noisy, data) -> params.x`` at the start of a restart (PCA latents,
        the perturbed ones; back-constraint weights for the bc-GPLVM).
      dynamics: has the GPDM's dynamics mapping (its arrays, its per-channel scales ``W``,
        two GP mappings' memory, sequences of at least ``order + 1`` frames).
      back_constraint: latents are ``K_bc A`` (stores ``y_bc``, ``a_bc``; projects by them).
      linear_projection: projects new poses by the PCA map (latents fixed at PCA).
      default_bias: bias term in the Y kernel unless ``FitConfig.bias`` says otherwise.
      arrays: the NamedTuple of the fitted model's arrays (what a checkpoint stores).
      extras: ``(x, params, data, jitter, spec) -> {field: array}``, the fields of
        ``arrays`` beyond the pose mapping's (the dynamics', the back-constraint's).
      sparse_arrays: the arrays of the sparse variant (``None``: no sparse variant).
    """

    name: str
    objective: Callable
    sparse_objective: Callable | None
    latents: Callable
    init_x: Callable
    dynamics: bool = False
    back_constraint: bool = False
    linear_projection: bool = False
    default_bias: bool = True
    arrays: type = GPLVMArrays
    extras: Callable = _no_extras
    sparse_arrays: type | None = None


#: The latent-model table: fit, io, predict and sparse dispatch through it. A new model is
#: one entry here (and its objective).
KINDS: dict[str, ModelKind] = {
    k.name: k
    for k in (
        ModelKind(
            "gpdm",
            _gpdm_objective,
            _sparse_gpdm,
            _own_latents,
            _start_at,
            dynamics=True,
            default_bias=False,
            arrays=GPDMArrays,
            extras=_dyn_extras,
            sparse_arrays=SparseGPDMArrays,
        ),
        ModelKind(
            "gplvm",
            _gplvm_objective,
            _sparse_gplvm,
            _own_latents,
            _start_at,
            sparse_arrays=SparseGPLVMArrays,
        ),
        ModelKind(
            "bc-gplvm",
            _bc_objective,
            None,
            _bc_of,
            _start_bc,
            back_constraint=True,
            arrays=BCArrays,
            extras=_bc_extras,
        ),
        ModelKind("pca", _pca_objective, None, _own_latents, _start_at_pca, linear_projection=True),
        ModelKind(
            "pca_dyn",
            _pca_dyn_objective,
            None,
            _own_latents,
            _start_at_pca,
            dynamics=True,
            linear_projection=True,
            default_bias=False,
            arrays=GPDMArrays,
            extras=_dyn_extras,
        ),
    )
}
#: The latent models (``FitConfig.model``, ``ModelSpec.model``).
MODELS = tuple(KINDS)
#: The models with a sparse (inducing-point) variant (``ModelSpec.sparse > 0``).
SPARSE_MODELS = tuple(k for k, v in KINDS.items() if v.sparse_objective is not None)


def kind_of(model: str | ModelSpec) -> ModelKind:
    """The :class:`ModelKind` of a model name or spec.

    Raises:
      JaxlrlError: an unknown model, naming the known ones.
    """
    name = model.model if isinstance(model, ModelSpec) else model
    kind = KINDS.get(name) if isinstance(name, str) else None
    if kind is None:
        raise JaxlrlError(f"unknown model {name!r}; expected one of {MODELS}", field="model")
    return kind


def objective(
    params: GPParams, data: FitData, jitter, spec: ModelSpec, *, side_by_side: bool = True
) -> jax.Array:
    """The objective of ``spec.model`` (scalar, lower is better), its likelihoods on the
    route ``spec.likelihood``; ``side_by_side`` (static): the GPDM's native pair on two
    threads (see :func:`jaxlrl.latent.likelihood.gp_nll_pair`)."""
    kind = kind_of(spec)
    fn = kind.sparse_objective if spec.sparse else kind.objective
    if fn is None:
        raise JaxlrlError(f"{spec.model!r} has no sparse variant", field="sparse")
    return fn(params, data, jitter, spec, side_by_side)


def latents_of(params: GPParams, data: FitData, spec: ModelSpec) -> jax.Array:
    """Latent points ``[N, Q]`` of the parameters (``K_bc A`` for the back-constrained model)."""
    return kind_of(spec).latents(params, data)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LatentModel:
    """A fitted latent model: arrays plus the static :class:`ModelSpec` (a pytree)."""

    arrays: LatentArrays
    spec: ModelSpec = dataclasses.field(metadata={"static": True})

    @property
    def x(self) -> jax.Array:
        return self.arrays.x

    @property
    def params(self) -> GPParams:
        return self.arrays.params

    @property
    def seq_starts(self) -> jax.Array:
        return self.arrays.seq_starts

    @property
    def latent_dim(self) -> int:
        return self.spec.latent_dim

    def standardise(self, y) -> jax.Array:
        return (jnp.asarray(y) - self.arrays.mean) / self.arrays.std

    def unstandardise(self, z) -> jax.Array:
        return jnp.asarray(z) * self.arrays.std + self.arrays.mean


def build_model(
    params: GPParams, data: FitData, jitter, spec: ModelSpec, mean, std, seq_starts
) -> LatentModel:
    """Caches latents and Cholesky factors of fitted parameters (pure; jit-able); the arrays
    are the kind's own type (:attr:`ModelKind.arrays` / ``sparse_arrays``)."""
    kind = kind_of(spec)
    if kind.dynamics:  # the channel scales the objective used (floored; closed form if so)
        if spec.sparse and spec.w_update == "profile":
            log_w = sparse_channel_log_w(params, data.y, bias=spec.bias, jitter=jitter)
        else:
            log_w = channel_log_w(
                params, data.y, bias=spec.bias, jitter=jitter, w_update=spec.w_update
            )
        params = params._replace(log_w=log_w)
    common = {
        "params": params,
        "y": data.y,
        "mean": jnp.asarray(mean),
        "std": jnp.asarray(std),
        "seq_starts": jnp.asarray(seq_starts, jnp.int32),
    }
    if spec.sparse:
        return LatentModel(
            arrays=_sparse_arrays(kind, params, data, jitter, spec, common), spec=spec
        )
    x = latents_of(params, data, spec)
    k = add_diagonal(rbf_y(x, x, params.ky, bias=spec.bias, white=True), jitter)
    chol_y, alpha_y = _chol_alpha(k, data.y)
    arrays = kind.arrays(
        **common,
        x=x,
        chol_y=chol_y,
        alpha_y=alpha_y,
        jitter=jnp.asarray(jitter, x.dtype),
        **kind.extras(x, params, data, jitter, spec),
    )
    return LatentModel(arrays=arrays, spec=spec)


def _sparse_arrays(kind: ModelKind, params, data, jitter, spec, common: dict):
    """The arrays of a sparse model (:func:`~jaxlrl.latent.sparse.sparse_cache`)."""
    chol_y, chol_by, alpha_y, z_x, chol_x, chol_bx, alpha_x = sparse_cache(
        params,
        data.y,
        data.in_idx,
        dynamics=kind.dynamics,
        order=spec.order,
        velocity=spec.velocity,
        bias=spec.bias,
        jitter=jitter,
    )
    vals = {
        **common,
        "x": params.x,
        "chol_y": chol_y,
        "alpha_y": alpha_y,
        "jitter": jnp.asarray(jitter, params.x.dtype),
        "z_y": params.z_y,
        "chol_by": chol_by,
        "x_in": z_x,
        "chol_x": chol_x,
        "alpha_x": alpha_x,
        "chol_bx": chol_bx,
    }
    cls = kind.sparse_arrays
    return cls(**{f: vals[f] for f in cls._fields})


def bc_project(model: LatentModel, y_std: jax.Array) -> jax.Array:
    """Back-constraint mapping ``x* = k_bc(y*, Y) A`` for standardised ``y_std [M, D]``."""
    return bc_kernel(y_std, model.arrays.y_bc, model.spec.bc_gamma) @ model.arrays.a_bc
