"""Fitting latent models: one jitted optimisation loop (L-BFGS or Adam), batched restarts.

The loop is a ``lax.while_loop`` inside one ``jax.jit``; it runs for at most a given
iteration count (a traced argument, so any chunk length reuses the compiled loop), so
progress bars and checkpoints are a host loop over chunks. Restarts run in one compiled
call, split over the CPU devices with a ``lax.map`` over the loop state on each
(:func:`_map_restarts`; see :func:`make_fit` for why not ``vmap``). A non-finite
objective or gradient (e.g. a failed Cholesky) stops that restart at its last finite
parameters; :func:`fit` then retries it with ten times the jitter.

Shape legend: ``R`` restarts, ``N`` frames, ``D`` channels, ``Q`` latent dims.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxlrl import checkpoint as ckpt
from jaxlrl.errors import JaxlrlError
from jaxlrl.latent import native
from jaxlrl.latent.backconstraint import bc_kernel, default_bc_gamma, init_bc_weights
from jaxlrl.latent.gpdm import dynamics_indices
from jaxlrl.latent.gplvm import GPParams, pca
from jaxlrl.latent.model import (MODELS, FitData, LatentModel, ModelSpec, build_model,
                                 objective, np_tree)
from jaxlrl.runtime import cpu_cores

__all__ = ["FitConfig", "FitInfo", "LoopState", "validate_inputs", "prepare", "make_fit",
           "fit", "STATUS_RUNNING", "STATUS_CONVERGED", "STATUS_NONFINITE"]

STATUS_RUNNING, STATUS_CONVERGED, STATUS_NONFINITE = 0, 1, 2


@dataclasses.dataclass(frozen=True)
class FitConfig:
    """Static fitting configuration.

    Attributes:
      model: ``'gpdm' | 'gplvm' | 'bc-gplvm' | 'pca'`` (``pca``: latents fixed at PCA,
        kernel hyperparameters learned so predictions work).
      latent_dim: ``Q``.
      iters: maximum optimiser iterations.
      optimizer: ``'lbfgs'`` (optax L-BFGS with zoom line search) or ``'adam'``.
      learning_rate: Adam step size.
      balanced: GPDM λ = D/Q (else λ = 1).
      dynamics_order: 1 or 2.
      velocity: model velocities in the dynamics.
      restarts: ``R`` random restarts (batched in one compiled call); the best objective wins.
      seed: PRNG seed of the restart perturbations.
      init: ``'pca_whiten'`` or ``'pca'``.
      init_noise: std of the Gaussian perturbation added to the PCA latents per restart.
      bias: bias term in the Y kernel (``None``: on for GPLVM models, off for GPDM).
      x_prior: unit-Gaussian prior on X for (bc-)GPLVM.
      jitter: initial diagonal jitter (raised ×10 on a Cholesky failure).
      max_retries: jitter raises allowed per restart.
      ftol: stop when the relative objective change falls below this.
      gtol: stop when the largest gradient entry falls below this.
      memory_size: L-BFGS history.
      chunk_iters: iterations per jitted chunk when progress/checkpoints are on.
      bc_gamma: back-constraint inverse squared width (``None``: 1/median squared distance).
    """

    model: str = "gpdm"
    latent_dim: int = 2
    iters: int = 40
    optimizer: str = "lbfgs"
    learning_rate: float = 0.01
    balanced: bool = True
    dynamics_order: int = 1
    velocity: bool = False
    restarts: int = 1
    seed: int = 0
    init: str = "pca_whiten"
    init_noise: float = 0.01
    bias: bool | None = None
    x_prior: bool = True
    jitter: float = 1e-8
    max_retries: int = 3
    ftol: float = 1e-10
    gtol: float = 1e-6
    memory_size: int = 10
    chunk_iters: int = 25
    bc_gamma: float | None = None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "FitConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


@dataclasses.dataclass(frozen=True)
class FitInfo:
    """What a fit reports (host values)."""

    objective: float              # final objective of the best restart
    n_iters: int                  # iterations the best restart ran
    converged: bool               # met ftol/gtol before ``iters``
    message: str                  # human-readable outcome
    history: np.ndarray           # [n_iters] objective per iteration (best restart)
    restart_objectives: np.ndarray  # [R]
    best_restart: int
    jitter: float                 # jitter of the best restart at the end


class LoopState(NamedTuple):
    """State of one restart's optimisation loop (batched over ``R`` by vmap)."""

    params: GPParams   # current iterate
    good: GPParams     # last iterate with a finite objective and gradient
    opt_state: Any     # optax state
    it: jax.Array      # [] int32 iterations applied
    value: jax.Array   # [] last finite objective
    status: jax.Array  # [] int32: 0 running, 1 converged, 2 non-finite
    history: jax.Array  # [iters] objective per iteration (nan where not run)
    jitter: jax.Array  # [] float64


# ---------------------------------------------------------------------------------------
# validation and preparation (host side, before anything is traced)


def validate_inputs(y, seq_starts, cfg: FitConfig) -> tuple[np.ndarray, np.ndarray]:
    """Checks data and config; returns ``(Y [N, D] float64, seq_starts [P] int64)``.

    Raises:
      JaxlrlError: naming the field and what was expected.
    """
    if cfg.model not in MODELS:
        raise JaxlrlError(f"unknown model {cfg.model!r}; expected one of {MODELS}",
                          field="model")
    if cfg.optimizer not in ("lbfgs", "adam"):
        raise JaxlrlError(f"unknown optimizer {cfg.optimizer!r}; expected 'lbfgs' or 'adam'",
                          field="optimizer")
    if cfg.init not in ("pca", "pca_whiten"):
        raise JaxlrlError(f"unknown init {cfg.init!r}; expected 'pca' or 'pca_whiten'",
                          field="init")
    if cfg.dynamics_order not in (1, 2):
        raise JaxlrlError(f"dynamics_order must be 1 or 2, got {cfg.dynamics_order}",
                          field="dynamics_order")
    for name in ("iters", "restarts", "chunk_iters", "latent_dim"):
        if int(getattr(cfg, name)) < 1:
            raise JaxlrlError(f"{name} must be >= 1, got {getattr(cfg, name)}", field=name)
    if not (cfg.jitter >= 0 and math.isfinite(cfg.jitter)):
        raise JaxlrlError(f"jitter must be a finite number >= 0, got {cfg.jitter}",
                          field="jitter")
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
        raise JaxlrlError(f"Y has {int(bad.sum())} non-finite value(s) (NaN/inf), first at "
                          f"frame {r}, channel {c}; expected finite numbers", field="Y")
    if n < 3:
        raise JaxlrlError(f"need at least 3 frames, got N = {n}", field="Y")
    q = int(cfg.latent_dim)
    if q >= d:
        raise JaxlrlError(f"latent_dim Q = {q} must be smaller than the data dimension "
                          f"D = {d}", field="latent_dim")
    s = np.asarray(seq_starts)
    if s.ndim != 1 or s.size == 0 or not np.issubdtype(s.dtype, np.integer):
        raise JaxlrlError(f"seq_starts must be a non-empty 1-D integer array, got {s!r}",
                          field="seq_starts")
    s = s.astype(np.int64)
    if s[0] != 0 or np.any(np.diff(s) <= 0) or s[-1] >= n:
        raise JaxlrlError(f"seq_starts must start at 0, increase strictly and stay below "
                          f"N = {n}; got {s.tolist()}", field="seq_starts")
    lengths = np.diff(np.append(s, n))
    need = 1 + (cfg.dynamics_order if cfg.model == "gpdm" else 1)
    if np.any(lengths < need):
        p = int(np.argmax(lengths < need))
        raise JaxlrlError(f"sequence {p} (start {s[p]}) has {lengths[p]} frame(s); every "
                          f"sequence needs at least {need}"
                          + (" for second-order dynamics" if need == 3 else ""),
                          field="seq_starts")
    return y, s


def _spec(cfg: FitConfig, ystd: np.ndarray) -> ModelSpec:
    d = ystd.shape[1]
    q = int(cfg.latent_dim)
    bias = cfg.bias if cfg.bias is not None else cfg.model != "gpdm"
    gamma = 1.0
    if cfg.model == "bc-gplvm":
        gamma = float(cfg.bc_gamma) if cfg.bc_gamma is not None else default_bc_gamma(ystd)
    return ModelSpec(model=cfg.model, latent_dim=q,
                     lam=(d / q) if cfg.balanced else 1.0,
                     order=int(cfg.dynamics_order), velocity=bool(cfg.velocity),
                     bias=bool(bias), x_prior=bool(cfg.x_prior), bc_gamma=gamma)


class Prepared(NamedTuple):
    data: FitData
    spec: ModelSpec
    mean: np.ndarray
    std: np.ndarray
    seq_starts: np.ndarray
    x0: np.ndarray  # [N, Q] PCA latents


def prepare(y, seq_starts, cfg: FitConfig) -> Prepared:
    """Validates, standardises and builds the objective's data (host side)."""
    y, s = validate_inputs(y, seq_starts, cfg)
    mean = y.mean(axis=0)
    std = y.std(axis=0)
    std = np.where(std > 1e-8 * max(1.0, float(np.abs(y).max())), std, 1.0)
    ystd = (y - mean) / std
    spec = _spec(cfg, ystd)
    order = spec.order if cfg.model == "gpdm" else 1
    in_idx, start_idx = dynamics_indices(s, y.shape[0], order)
    if cfg.model == "bc-gplvm":
        kbc = np.asarray(bc_kernel(jnp.asarray(ystd), jnp.asarray(ystd), spec.bc_gamma))
    else:
        kbc = np.zeros((0, 0))
    data = FitData(y=jnp.asarray(ystd), in_idx=jnp.asarray(in_idx),
                   start_idx=jnp.asarray(start_idx), kbc=jnp.asarray(kbc))
    x0 = pca(ystd, spec.latent_dim, whiten=cfg.init == "pca_whiten")
    return Prepared(data, spec, mean, std, s, x0)


# ---------------------------------------------------------------------------------------
# the jitted loop


def _optimizer(cfg: FitConfig) -> optax.GradientTransformation:
    if cfg.optimizer == "adam":
        return optax.adam(cfg.learning_rate)
    return optax.lbfgs(memory_size=cfg.memory_size,
                       linesearch=optax.scale_by_zoom_linesearch(max_linesearch_steps=20))


def _tree_finite(tree) -> jax.Array:
    leaves = jax.tree_util.tree_leaves(tree)
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(l)) for l in leaves]))


def _select(pred, a, b):
    return jax.tree_util.tree_map(lambda u, v: jnp.where(pred, u, v), a, b)


class FitFns(NamedTuple):
    """Pure functions of one configuration (see :func:`make_fit`)."""

    init: Callable    # (key, data, x0) -> LoopState                    (one restart)
    run: Callable     # (state, data, until) -> LoopState               (one restart)
    run_batched: Callable  # jitted ``run`` over restarts (devices x lax.map, _map_restarts)
    init_batched: Callable  # (keys [R], data, x0) -> LoopState [R]
    value: Callable   # jitted (params [R], data, jitter [R]) -> [R] objectives
    reset: Callable   # (params) -> fresh optimiser state
    spec: ModelSpec


_FNS_CACHE: dict = {}


def make_fit(cfg: FitConfig, spec: ModelSpec) -> FitFns:
    """Pure init/run functions for ``cfg``; jitted ones are shared between equal configs.

    ``run(state, data, until)`` iterates while the status is running and ``it < until``
    (``until`` is traced, so chunks of any length reuse one compilation).
    """
    key = (cfg.optimizer, cfg.learning_rate, cfg.memory_size, cfg.ftol, cfg.gtol,
           cfg.init_noise, int(cfg.iters), spec)
    if key in _FNS_CACHE:
        return _FNS_CACHE[key]
    opt = _optimizer(cfg)
    lbfgs = cfg.optimizer == "lbfgs"

    def opt_init(params):
        # optax leaves some scalars weak-typed; a weak leaf makes ``run`` retrace once the
        # state has passed through it (or through a checkpoint), so make them strong
        return jax.tree_util.tree_map(lambda a: jax.lax.convert_element_type(a, a.dtype),
                                      opt.init(params))
    n_hist = int(cfg.iters)

    def f(params, data, jitter):
        return objective(params, data, jitter, spec)

    def init(k, data, x0):
        noise = cfg.init_noise * jax.random.normal(k, x0.shape, x0.dtype)
        x = x0 + noise
        if spec.model == "pca":
            x = x0
        d = data.y.shape[1]
        dt = x0.dtype
        params = GPParams(
            x=x,
            log_ky=jnp.log(jnp.asarray([1.0, 1.0, 1e-3, 100.0], dt)),
            log_kx=jnp.log(jnp.asarray([1.0, 1.0, 0.1, 100.0], dt)),
            log_w=jnp.zeros((d,), dt),
        )
        if spec.model == "bc-gplvm":
            params = params._replace(x=_bc_init(data.kbc, x))
        return LoopState(params=params, good=params, opt_state=opt_init(params),
                         it=jnp.zeros((), jnp.int32), value=jnp.asarray(jnp.inf, dt),
                         status=jnp.zeros((), jnp.int32),
                         history=jnp.full((n_hist,), jnp.nan, dt),
                         jitter=jnp.asarray(cfg.jitter, dt))

    def run(state: LoopState, data: FitData, until) -> LoopState:
        def fn(p):
            return f(p, data, state.jitter)

        vg_state = optax.value_and_grad_from_state(fn)
        vg_plain = jax.value_and_grad(fn)

        def cond(st):
            return (st.status == STATUS_RUNNING) & (st.it < until)

        def body(st):
            if lbfgs:
                v, g = vg_state(st.params, state=st.opt_state)
            else:
                v, g = vg_plain(st.params)
            ok = jnp.isfinite(v) & _tree_finite(g)
            gmax = jnp.max(jnp.stack([jnp.max(jnp.abs(l)) for l in
                                      jax.tree_util.tree_leaves(g)]))
            small_change = jnp.abs(st.value - v) <= cfg.ftol * jnp.maximum(1.0, jnp.abs(v))
            conv = ok & ((small_change & (st.it > 0)) | (gmax < cfg.gtol))
            if lbfgs:
                updates, new_opt = opt.update(g, st.opt_state, st.params, value=v, grad=g,
                                              value_fn=fn)
            else:
                updates, new_opt = opt.update(g, st.opt_state, st.params)
            new_params = optax.apply_updates(st.params, updates)
            proceed = ok & ~conv
            hist = jnp.where(ok, st.history.at[st.it].set(v), st.history)
            return LoopState(
                params=_select(proceed, new_params, _select(ok, st.params, st.good)),
                good=_select(ok, st.params, st.good),
                opt_state=_select(proceed, new_opt, st.opt_state),
                it=st.it + proceed.astype(jnp.int32),
                value=jnp.where(ok, v, st.value),
                status=jnp.where(ok, jnp.where(conv, STATUS_CONVERGED, STATUS_RUNNING),
                                 STATUS_NONFINITE).astype(jnp.int32),
                history=hist,
                jitter=st.jitter,
            )

        until = jnp.minimum(until, n_hist)
        return jax.lax.while_loop(cond, body, state)

    # Restarts run inside ONE compiled call: split over the CPU devices (each device maps
    # its share with ``lax.map``, one BLAS thread per device), or ``lax.map`` on one device.
    # Not ``vmap``: a vmapped L-BFGS loop (nested while-loops with a batched predicate)
    # intermittently deadlocked XLA's CPU runtime on 2 cores, and it is slow — each
    # iteration runs the zoom line search until the slowest restart's ends, so a batch
    # costs the restart count times the longest line search (experiments/bench_latent.py:
    # 4 restarts took 4.3x as long vmapped as one after another). Results equal a Python
    # loop over restarts (tested).
    run_batched_jit = jax.jit(functools.partial(_map_restarts, run))

    def run_batched(states, data, n):
        out = run_batched_jit(states, data, n)
        if restart_devices(jax.tree_util.tree_leaves(states)[0].shape[0]) > 1:
            jax.block_until_ready(out)  # the devices ran with one BLAS thread each
            native.reset_blas_threads()
        return out

    run_batched._cache_size = run_batched_jit._cache_size  # the retrace guard's view
    init_batched = jax.jit(jax.vmap(init, in_axes=(0, None, None)))
    value = jax.jit(jax.vmap(f, in_axes=(0, None, 0)))
    reset = jax.jit(jax.vmap(opt_init))
    fns = FitFns(init=init, run=run, run_batched=run_batched, init_batched=init_batched,
                 value=value, reset=reset, spec=spec)
    _FNS_CACHE[key] = fns
    return fns


def restart_devices(restarts: int) -> int:
    """How many devices ``run_batched`` splits ``restarts`` over: the local CPU devices, at
    most one per restart (1 = ``lax.map`` on one device; always 1 off CPU)."""
    if jax.default_backend() != "cpu":
        return 1
    return max(1, min(jax.local_device_count(), int(restarts)))


def _map_restarts(run, states, data, n):
    """``run`` over the leading (restart) axis of ``states``. With several CPU devices
    (``jaxlrl.runtime.configure`` makes one per core) the restarts are split over them with
    ``shard_map`` — each device maps its share with ``lax.map`` and its likelihoods use
    ``cores / devices`` BLAS threads, so the devices do not fight over the cores; padded
    with copies of the last restart to a multiple of the device count. Otherwise
    ``lax.map`` on one device."""
    r = jax.tree_util.tree_leaves(states)[0].shape[0]
    ndev = restart_devices(r)
    if ndev < 2:
        return jax.lax.map(lambda st: run(st, data, n), states)
    from jax.sharding import Mesh, PartitionSpec as P

    pad = (-r) % ndev
    if pad:
        states = jax.tree_util.tree_map(
            lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], pad, axis=0)]), states)
    threads = max(1, cpu_cores() // ndev)

    def local(st, data, n):
        with native.blas_threads(threads):  # read while tracing the likelihoods
            return jax.lax.map(lambda one: run(one, data, n), st)

    mesh = Mesh(np.array(jax.local_devices()[:ndev]), ("restart",))
    out = jax.shard_map(local, mesh=mesh, in_specs=(P("restart"), P(), P()),
                        out_specs=P("restart"), check_vma=False)(states, data, n)
    return jax.tree_util.tree_map(lambda a: a[:r], out) if pad else out


def _bc_init(kbc, x0, ridge=1e-3):
    n = kbc.shape[0]
    return jnp.linalg.solve(kbc.T @ kbc + ridge * jnp.eye(n, dtype=kbc.dtype), kbc.T @ x0)


_build_model = jax.jit(build_model, static_argnames=("spec",))


# ---------------------------------------------------------------------------------------
# public entry point


def _status_message(status, it, iters, retries_used, jitter) -> str:
    if status == STATUS_CONVERGED:
        msg = f"converged after {it} iterations"
    elif status == STATUS_NONFINITE:
        msg = (f"stopped at the last good parameters after {it} iterations: non-finite "
               f"objective (Cholesky failure) even with jitter {jitter:.1e}")
    else:
        msg = f"reached the iteration limit ({iters}) without meeting the tolerances"
    if retries_used:
        msg += f"; jitter raised {retries_used}x to {jitter:.1e} after Cholesky failures"
    return msg


def fit(
    y,
    seq_starts,
    cfg: FitConfig,
    *,
    progress: bool = False,
    checkpoint_dir=None,
    resume: bool = False,
    callback: Callable[[int, LoopState], None] | None = None,
) -> tuple[LatentModel, FitInfo]:
    """Fits a latent model to raw data.

    Args:
      y: ``[N, D]`` raw data (standardised inside; the statistics live in the model).
      seq_starts: ``[P]`` first frame of each sequence.
      cfg: the configuration.
      progress: show a tqdm bar (one jitted chunk of ``cfg.chunk_iters`` per update).
      checkpoint_dir: if set, the loop state of every restart is saved there (via
        :mod:`jaxlrl.checkpoint`) after each chunk.
      resume: continue from the newest step in ``checkpoint_dir``; with the same chunking
        the result is bit-identical to an uninterrupted run.
      callback: called as ``callback(chunk_index, state)`` after each chunk (host side).

    Returns:
      ``(model, info)``.

    Raises:
      JaxlrlError: bad data or config (before anything is traced), or an unusable
        resume checkpoint.
    """
    prep = prepare(y, seq_starts, cfg)
    fns = make_fit(cfg, prep.spec)
    x0 = jnp.asarray(prep.x0)
    keys = jax.random.split(jax.random.key(int(cfg.seed)), int(cfg.restarts))
    state = fns.init_batched(keys, prep.data, x0)
    chunked = progress or checkpoint_dir is not None or callback is not None
    chunk = int(cfg.chunk_iters) if chunked else int(cfg.iters)
    chunk_index = 0
    retries = np.zeros(int(cfg.restarts), np.int64)
    if resume and checkpoint_dir is None:
        raise JaxlrlError("resume needs a checkpoint directory", field="checkpoint_dir")
    if resume and ckpt.latest_step(checkpoint_dir) is not None:  # else nothing to resume yet
        template = {"loop": np_tree(state), "retries": retries}
        restored, meta, step = ckpt.restore(checkpoint_dir, template)
        if meta.get("config") != _cfg_json(cfg):
            raise JaxlrlError("the checkpoint was written with a different configuration: "
                              f"{meta.get('config')}", file=checkpoint_dir, field="config")
        state = jax.tree_util.tree_map(jnp.asarray, restored["loop"])
        retries = np.asarray(restored["retries"])
        chunk_index = int(step)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=int(cfg.iters), desc=f"fit {cfg.model}", unit="it")
        bar.update(int(np.max(np.asarray(state.it))))
    try:
        while True:
            its = np.asarray(state.it)
            status = np.asarray(state.status)
            active = (status == STATUS_RUNNING) & (its < cfg.iters)
            retry = (status == STATUS_NONFINITE) & (retries < cfg.max_retries) & (its < cfg.iters)
            if retry.any():
                state = _retry(fns, state, retry)
                retries = retries + retry
                continue
            if not active.any():
                break
            until = int(min(its[active].min() + chunk, cfg.iters)) if chunked else cfg.iters
            before = int(its.max())
            state = fns.run_batched(state, prep.data, jnp.asarray(until, jnp.int32))
            chunk_index += 1
            if bar is not None:
                bar.update(int(np.max(np.asarray(state.it))) - before)
                bar.set_postfix(objective=f"{float(np.min(np.asarray(state.value))):.4g}")
            if checkpoint_dir is not None:
                ckpt.save(checkpoint_dir, chunk_index,
                          {"loop": np_tree(state), "retries": retries},
                          {"config": _cfg_json(cfg), "chunk": chunk_index}, keep=2)
            if callback is not None:
                callback(chunk_index, state)
    finally:
        if bar is not None:
            bar.close()
    finals = np.asarray(fns.value(state.good, prep.data, state.jitter))
    finals_safe = np.where(np.isfinite(finals), finals, np.inf)
    best = int(np.argmin(finals_safe))
    if not np.isfinite(finals_safe[best]):
        raise JaxlrlError("every restart failed: the objective is non-finite even at the "
                          "initial parameters (check the data scale)", field="Y")
    pick = jax.tree_util.tree_map(lambda a: a[best], state)
    model = _build_model(pick.good, prep.data, pick.jitter, prep.spec,
                         jnp.asarray(prep.mean), jnp.asarray(prep.std),
                         jnp.asarray(prep.seq_starts, jnp.int32))
    it = int(pick.it)
    hist = np.asarray(pick.history)[: max(it, 1)]
    hist = hist[np.isfinite(hist)]
    st = int(pick.status)
    info = FitInfo(objective=float(finals[best]), n_iters=it,
                   converged=st == STATUS_CONVERGED,
                   message=_status_message(st, it, cfg.iters, int(retries[best]),
                                           float(pick.jitter)),
                   history=hist, restart_objectives=finals, best_restart=best,
                   jitter=float(pick.jitter))
    return model, info


def _cfg_json(cfg: FitConfig) -> dict:
    import json

    return json.loads(json.dumps(cfg.to_dict()))


def _retry(fns: FitFns, state: LoopState, mask: np.ndarray) -> LoopState:
    """Raises the jitter ×10 (at least 1e-6) of masked restarts and restarts their optimiser
    from their last good parameters."""
    m = jnp.asarray(mask)
    new_jitter = jnp.where(m, jnp.maximum(10.0 * state.jitter, 1e-6), state.jitter)
    fresh = fns.reset(state.good)

    def sel(a, b):
        return jnp.where(m.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)

    return state._replace(
        params=jax.tree_util.tree_map(sel, state.good, state.params),
        opt_state=jax.tree_util.tree_map(sel, fresh, state.opt_state),
        status=jnp.where(m, STATUS_RUNNING, state.status).astype(jnp.int32),
        value=jnp.where(m, jnp.inf, state.value),
        jitter=new_jitter,
    )
