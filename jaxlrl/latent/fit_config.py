"""Fit configuration and the host-side preparation of a fit: :class:`FitConfig`, input
validation, the choice between the exact and the sparse GP, the memory check, and
:func:`prepare` (standardised data, the static :class:`~jaxlrl.latent.model.ModelSpec`, PCA
latents). Nothing here is traced.

Shape legend: ``N`` frames, ``D`` channels, ``Q`` latent dims, ``P`` sequences.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.latent.backconstraint import bc_kernel, default_bc_gamma
from jaxlrl.latent.gpdm import W_UPDATES, dynamics_indices
from jaxlrl.latent.gplvm import pca
from jaxlrl.latent.likelihood import IMPLS, host_impl
from jaxlrl.latent.model import SPARSE_MODELS, FitData, ModelSpec, kind_of
from jaxlrl.settings import config_from_dict

__all__ = [
    "FitConfig",
    "Prepared",
    "validate_inputs",
    "prepare",
    "choose_sparse",
    "memory_needed",
    "available_memory",
    "check_memory",
    "EXACT_MAX_FRAMES",
    "SPARSE_DEFAULT",
    "DEFAULT_MAX_ITERS",
    "GPLVM_INIT_ITERS",
]

#: Iteration cap of a fit unless ``iters`` is given: the convergence test (``ftol`` over
#: ``window`` iterations, ``gtol``) normally ends it first.
DEFAULT_MAX_ITERS = 1000


@dataclasses.dataclass(frozen=True)
class FitConfig:
    """Static fitting configuration.

    Attributes:
      model: one of :data:`~jaxlrl.latent.model.MODELS` (``pca``: latents fixed at PCA,
        kernel hyperparameters learned so predictions work; ``pca_dyn``: the same with the
        GPDM's dynamics mapping, so dynamics predictions and rollouts work too).
      latent_dim: ``Q``.
      iters: the iteration cap (:data:`DEFAULT_MAX_ITERS`); the convergence test below
        normally stops the fit first.
      optimizer: ``'lbfgs'`` (optax L-BFGS with zoom line search) or ``'adam'``.
      learning_rate: Adam step size.
      balanced: GPDM λ = D/Q (else λ = 1).
      dynamics_order: 1 or 2.
      velocity: model velocities in the dynamics.
      restarts: ``R`` random restarts (batched in one compiled call); the best objective wins.
      seed: PRNG seed of the restart perturbations.
      init: ``'pca_whiten'`` or ``'pca'``; ``'gplvm'`` (opt-in, dynamics models only): the
        latents of a :data:`GPLVM_INIT_ITERS`-iteration GPLVM fit of the same data
        (whitened-PCA start, the GPLVM's X prior, the same ``Q``, seed and jitter) instead
        of PCA (``docs/convergence.md``).
      init_noise: std of the Gaussian perturbation added to the PCA latents per restart.
      init_beta: initial noise precision ``β`` of the pose mapping (``None``: the kernel's
        default start, ``RBF_THETA0.log_beta`` = 100; GPy's GPLVM starts at ``β = 1``).
      bias: bias term in the Y kernel (``None``: on for GPLVM models, off for GPDM).
      x_prior: unit-Gaussian prior on X for (bc-)GPLVM.
      jitter: initial diagonal jitter (raised ×10 on a Cholesky failure).
      max_retries: jitter raises allowed per restart.
      ftol: converged when the objective fell by less than ``ftol`` per iteration, relative
        to its magnitude, over the last ``window`` iterations:
        ``f[k − window] − f[k] ≤ ftol · window · max(|f[k]|, 1)``.
      gtol: converged when the largest gradient entry falls below ``gtol · max(|f|, 1) / P``
        (``P`` parameters: the mean gradient entry a relative change of ``gtol`` implies).
      window: iterations the ``ftol`` test looks back over.
      memory_size: L-BFGS history.
      chunk_iters: iterations per jitted chunk when :func:`fit` has an ``on_chunk`` hook.
      bc_gamma: back-constraint inverse squared width (``None``: 1/median squared distance).
      likelihood: GP-likelihood route, ``'auto' | 'native' | 'lapack' | 'xla'``
        (:mod:`jaxlrl.latent.likelihood`); resolved once on the host into ``ModelSpec``.
      sparse: inducing points ``M`` of the sparse GPDM / GPLVM (:mod:`jaxlrl.latent.sparse`);
        ``0`` the exact GP; ``None`` chooses from ``N`` (:func:`choose_sparse`: exact up to
        :data:`EXACT_MAX_FRAMES` frames, else ``M =`` :data:`SPARSE_DEFAULT`).
      w_update: how the GPDM's channel scales ``W`` are fitted: ``'joint'`` (optimised
        with everything else) or ``'profile'`` (opt-in: closed form given X and the kernel
        at every evaluation, :func:`jaxlrl.latent.gpdm.channel_log_w`, or from the sparse
        bound, :func:`jaxlrl.latent.sparse.vfe_nll_profiled`; dynamics models only).
        Both keep every channel's noise precision ``β w_d²`` under the noise floor
        (``docs/convergence.md``).
    """

    model: str = "gpdm"
    latent_dim: int = 2
    iters: int = DEFAULT_MAX_ITERS
    optimizer: str = "lbfgs"
    learning_rate: float = 0.01
    balanced: bool = True
    dynamics_order: int = 1
    velocity: bool = False
    restarts: int = 1
    seed: int = 0
    init: str = "pca_whiten"
    init_noise: float = 0.01
    init_beta: float | None = None
    bias: bool | None = None
    x_prior: bool = True
    jitter: float = 1e-8
    max_retries: int = 3
    ftol: float = 1e-5
    gtol: float = 1e-6
    window: int = 10
    memory_size: int = 10
    chunk_iters: int = 25
    bc_gamma: float | None = None
    likelihood: str = "auto"
    sparse: int | None = None
    w_update: str = "joint"

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> FitConfig:
        """The config of ``d`` (missing keys take their defaults).

        Raises:
          JaxlrlError: ``d`` has keys that are not fields, naming them.
        """
        return config_from_dict(cls, d)


# ---------------------------------------------------------------------------------------
# validation and preparation (host side, before anything is traced)


def validate_inputs(y, seq_starts, cfg: FitConfig) -> tuple[np.ndarray, np.ndarray]:
    """Checks data and config; returns ``(Y [N, D] float64, seq_starts [P] int64)``.

    Raises:
      JaxlrlError: naming the field and what was expected.
    """
    kind = kind_of(cfg.model)  # an unknown model raises, naming the known ones
    _validate_choices(cfg)
    if cfg.init == "gplvm" and not kind.dynamics:
        raise JaxlrlError(
            f"init 'gplvm' starts a dynamics model (gpdm) from a GPLVM fit; {cfg.model!r} "
            "has no dynamics: use 'pca_whiten'",
            field="init",
        )
    if cfg.w_update == "profile" and not kind.dynamics:
        raise JaxlrlError(
            f"w_update 'profile' fits the channel scales W of a dynamics model (gpdm, "
            f"pca_dyn); {cfg.model!r} has none: use 'joint'",
            field="w_update",
        )
    _validate_numbers(cfg)
    _validate_sparse(cfg)
    y, s = _validate_data(y, seq_starts, cfg)
    if cfg.sparse:
        need = 3 if kind.dynamics else 2
        if cfg.sparse < need or cfg.sparse > y.shape[0]:
            raise JaxlrlError(
                f"sparse M = {cfg.sparse} inducing points must lie in {need} .. N = {y.shape[0]}",
                field="sparse",
            )
    return y, s


#: Iterations of the GPLVM fit whose latents start a fit with ``init = "gplvm"``.
GPLVM_INIT_ITERS = 50

#: The options of :class:`FitConfig` with a fixed set of values: ``(what, values)``.
_CHOICES = {
    "optimizer": ("optimizer", ("lbfgs", "adam")),
    "init": ("init", ("pca", "pca_whiten", "gplvm")),
    "likelihood": ("likelihood route", IMPLS),
    "dynamics_order": ("dynamics_order", (1, 2)),
    "w_update": ("w_update", W_UPDATES),
}


def _validate_choices(cfg: FitConfig) -> None:
    for name, (what, allowed) in _CHOICES.items():
        value = getattr(cfg, name)
        if value not in allowed:
            raise JaxlrlError(
                f"unknown {what} {value!r}; expected one of {', '.join(map(repr, allowed))}",
                field=name,
            )


def _validate_numbers(cfg: FitConfig) -> None:
    for name in ("iters", "restarts", "chunk_iters", "latent_dim", "window"):
        if int(getattr(cfg, name)) < 1:
            raise JaxlrlError(f"{name} must be >= 1, got {getattr(cfg, name)}", field=name)
    for name in ("ftol", "gtol", "jitter"):
        v = getattr(cfg, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise JaxlrlError(f"{name} must be a finite number >= 0, got {v!r}", field=name)
    b = cfg.init_beta
    if b is not None and not (
        isinstance(b, (int, float)) and not isinstance(b, bool) and math.isfinite(b) and b > 0
    ):
        raise JaxlrlError(
            f"init_beta must be a finite number > 0 (or None), got {b!r}", field="init_beta"
        )


def _validate_sparse(cfg: FitConfig) -> None:
    if cfg.sparse is None:
        return
    if isinstance(cfg.sparse, bool) or not isinstance(cfg.sparse, (int, np.integer)):
        raise JaxlrlError(
            f"sparse must be an integer number of inducing points (0: exact), got {cfg.sparse!r}",
            field="sparse",
        )
    if cfg.sparse < 0:
        raise JaxlrlError(f"sparse must be >= 0, got {cfg.sparse}", field="sparse")
    if cfg.sparse > 0 and cfg.model not in SPARSE_MODELS:
        raise JaxlrlError(
            f"a sparse model exists for {SPARSE_MODELS}, not {cfg.model!r}; use sparse 0",
            field="sparse",
        )


# ---------------------------------------------------------------------------------------
# exact or sparse, and the memory a fit needs (host side, before any allocation)

#: Above this many frames a fit with ``sparse=None`` is sparse: the exact GP's ``O(N³)``
#: Cholesky per evaluation (≈ 1 s at N = 4000 on 2 cores) and ``N × N`` matrices dominate.
EXACT_MAX_FRAMES = 4000
#: Inducing points of an automatically chosen sparse fit.
SPARSE_DEFAULT = 200
#: Live float64 ``N × N`` (exact) or ``M × N`` (sparse) matrices per GP mapping while an
#: objective and its gradient are evaluated (kernel, factor, inverse / solves, cotangents;
#: an upper estimate from the routes' buffers), and the float64 ``N × D`` copies (data,
#: standardised data, scaled outputs and their cotangents).
_LIVE_SQUARE, _LIVE_CROSS, _LIVE_ROWS = 5, 12, 8


def choose_sparse(n: int, d: int, cfg: FitConfig) -> tuple[int, str]:
    """``(M, reason)``: the inducing points of a fit of ``n × d`` data (0 = exact) and why.

    ``cfg.sparse`` given: that (``reason`` says it was asked for). ``None``: exact for
    models without a sparse variant and up to :data:`EXACT_MAX_FRAMES` frames, else
    :data:`SPARSE_DEFAULT` inducing points (at most ``n``). Pure: depends on ``n`` and
    ``cfg`` only, so a resumed fit chooses the same.
    """
    if cfg.sparse is not None:
        m = int(cfg.sparse)
        if m == 0:
            return 0, f"exact GP ({n} frames; sparse 0 asked for)"
        return m, f"sparse GP with {m} inducing points ({n} frames; --sparse {m} asked for)"
    if cfg.model not in SPARSE_MODELS:
        return 0, f"exact GP ({n} frames; {cfg.model} has no sparse variant)"
    if n <= EXACT_MAX_FRAMES:
        return 0, f"exact GP ({n} frames <= {EXACT_MAX_FRAMES})"
    m = min(SPARSE_DEFAULT, n)
    return m, (
        f"sparse GP with {m} inducing points ({n} frames > {EXACT_MAX_FRAMES}: the exact GP "
        f"would need {_gb(memory_needed(n, d, 0, cfg))} and O(N^3) per iteration; "
        "--sparse 0 forces it)"
    )


def memory_needed(n: int, d: int, m: int, cfg: FitConfig) -> int:
    """Estimated peak bytes of a fit of ``n × d`` data with ``m`` inducing points (0: exact):
    the float64 matrices of every GP mapping (two for a GPDM), the ``N × D`` copies and
    the optimiser's history, per restart on one device at a time."""
    kind = kind_of(cfg.model)
    mappings = 2 if kind.dynamics else 1
    f8 = 8
    if m:
        gp = mappings * (_LIVE_CROSS * m * n + 4 * m * m) * f8
    else:
        gp = mappings * _LIVE_SQUARE * n * n * f8
        if kind.back_constraint:
            gp += 2 * n * n * f8
    rows = _LIVE_ROWS * n * d * f8
    q = int(cfg.latent_dim)
    history = (2 * int(cfg.memory_size) + 4) * (n + 2 * max(m, 0)) * q * f8
    return int(gp + rows + history)


def available_memory() -> int:
    """Bytes this process can still allocate: ``MemAvailable`` (``/proc/meminfo``), capped
    by the cgroup's ``memory.max`` headroom where one is set; else physical memory."""
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
    except OSError:
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        except (ValueError, OSError, AttributeError):
            avail = 2**63 - 1
    try:
        with open("/sys/fs/cgroup/memory.max") as f:
            limit = f.read().strip()
        with open("/sys/fs/cgroup/memory.current") as f:
            used = int(f.read().strip())
        if limit != "max":
            avail = min(avail, int(limit) - used)
    except (OSError, ValueError):
        pass
    return int(avail)


def _gb(b: int) -> str:
    return f"{b / 2**30:.1f} GB"


def check_memory(n: int, d: int, m: int, cfg: FitConfig, *, available: int | None = None):
    """Refuses a fit that cannot fit in memory, before anything is allocated.

    Raises:
      JaxlrlError: naming the frames, the memory needed and available, and ``--sparse``.
    """
    need = memory_needed(n, d, m, cfg)
    avail = available_memory() if available is None else int(available)
    if need <= avail:
        return
    what = f"the sparse GP with {m} inducing points" if m else "the exact GP"
    hint = (
        f"fewer inducing points (--sparse M with M < {m}) or fewer frames"
        if m
        else (
            f"--sparse M (inducing points, e.g. --sparse {SPARSE_DEFAULT}: about "
            f"{_gb(memory_needed(n, d, SPARSE_DEFAULT, cfg))})"
            if cfg.model in SPARSE_MODELS
            else f"fewer frames, or model gpdm/gplvm with --sparse {SPARSE_DEFAULT}"
        )
    )
    raise JaxlrlError(
        f"{n} frames: {what} needs about {_gb(need)} of memory, {_gb(avail)} is available; "
        f"use {hint}",
        field="sparse",
    )


def _validate_data(y, seq_starts, cfg: FitConfig) -> tuple[np.ndarray, np.ndarray]:
    """The data half of :func:`validate_inputs`."""
    y = np.asarray(y)
    if y.ndim != 2:
        raise JaxlrlError(f"Y must be a [N, D] array, got shape {y.shape}", field="Y")
    if not np.issubdtype(y.dtype, np.number):
        raise JaxlrlError(f"Y must be numeric, got dtype {y.dtype}", field="Y")
    y = y.astype(np.float64)
    n, d = y.shape
    bad = ~np.isfinite(y)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise JaxlrlError(
            f"Y has {int(bad.sum())} non-finite value(s) (NaN/inf), first at "
            f"frame {r}, channel {c}; expected finite numbers",
            field="Y",
        )
    if n < 3:
        raise JaxlrlError(f"need at least 3 frames, got N = {n}", field="Y")
    q = int(cfg.latent_dim)
    if q >= d:
        raise JaxlrlError(
            f"latent_dim Q = {q} must be smaller than the data dimension D = {d}",
            field="latent_dim",
        )
    s = np.asarray(seq_starts)
    if s.ndim != 1 or s.size == 0 or not np.issubdtype(s.dtype, np.integer):
        raise JaxlrlError(
            f"seq_starts must be a non-empty 1-D integer array, got {s!r}", field="seq_starts"
        )
    s = s.astype(np.int64)
    if s[0] != 0 or np.any(np.diff(s) <= 0) or s[-1] >= n:
        raise JaxlrlError(
            f"seq_starts must start at 0, increase strictly and stay below "
            f"N = {n}; got {s.tolist()}",
            field="seq_starts",
        )
    lengths = np.diff(np.append(s, n))
    need = 1 + (cfg.dynamics_order if kind_of(cfg.model).dynamics else 1)
    if np.any(lengths < need):
        p = int(np.argmax(lengths < need))
        raise JaxlrlError(
            f"sequence {p} (start {s[p]}) has {lengths[p]} frame(s); every "
            f"sequence needs at least {need}" + (" for second-order dynamics" if need == 3 else ""),
            field="seq_starts",
        )
    return y, s


def _spec(cfg: FitConfig, ystd: np.ndarray, sparse: int = 0) -> ModelSpec:
    d = ystd.shape[1]
    q = int(cfg.latent_dim)
    kind = kind_of(cfg.model)
    bias = cfg.bias if cfg.bias is not None else kind.default_bias
    gamma = 1.0
    if kind.back_constraint:
        gamma = float(cfg.bc_gamma) if cfg.bc_gamma is not None else default_bc_gamma(ystd)
    return ModelSpec(
        model=cfg.model,
        latent_dim=q,
        lam=(d / q) if cfg.balanced else 1.0,
        order=int(cfg.dynamics_order),
        velocity=bool(cfg.velocity),
        bias=bool(bias),
        x_prior=bool(cfg.x_prior),
        bc_gamma=gamma,
        likelihood=host_impl(cfg.likelihood),
        sparse=int(sparse),
        w_update=str(cfg.w_update),
    )  # loads the kernel: host side


class Prepared(NamedTuple):
    data: FitData
    spec: ModelSpec
    mean: np.ndarray
    std: np.ndarray
    seq_starts: np.ndarray
    x0: np.ndarray  # [N, Q] PCA latents


def prepare(y, seq_starts, cfg: FitConfig) -> Prepared:
    """Validates, standardises and builds the objective's data, and resolves the likelihood
    route (host side, before anything is traced)."""
    y, s = validate_inputs(y, seq_starts, cfg)
    m, _ = choose_sparse(y.shape[0], y.shape[1], cfg)
    check_memory(y.shape[0], y.shape[1], m, cfg)
    mean = y.mean(axis=0)
    std = y.std(axis=0)
    std = np.where(std > 1e-8 * max(1.0, float(np.abs(y).max())), std, 1.0)
    ystd = (y - mean) / std
    spec = _spec(cfg, ystd, m)
    kind = kind_of(spec)
    order = spec.order if kind.dynamics else 1
    in_idx, start_idx = dynamics_indices(s, y.shape[0], order)
    if kind.back_constraint:
        kbc = np.asarray(bc_kernel(jnp.asarray(ystd), jnp.asarray(ystd), spec.bc_gamma))
    else:
        kbc = np.zeros((0, 0))
    data = FitData(
        y=jnp.asarray(ystd),
        in_idx=jnp.asarray(in_idx),
        start_idx=jnp.asarray(start_idx),
        kbc=jnp.asarray(kbc),
    )
    x0 = pca(ystd, spec.latent_dim, whiten=cfg.init != "pca")  # "gplvm": fit() replaces it
    return Prepared(data, spec, mean, std, s, x0)
