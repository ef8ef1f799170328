"""Fitting latent models: one jitted optimisation loop (L-BFGS or Adam), batched restarts.

The loop is a ``lax.while_loop`` inside one ``jax.jit``; it runs for at most a given
iteration count (a traced argument, so any chunk length reuses the compiled loop).
:func:`make_fit` returns the pure functions; :func:`fit` is a thin host loop over jitted
chunks that calls an ``on_chunk`` hook after each (checkpoints, progress bars:
:mod:`jaxlrl.latent.io`, :mod:`jaxlrl.latent.hooks`) and continues from an ``initial``
state the caller restored. Restarts run in one compiled call, split over the CPU devices
with a ``lax.map`` over the loop state on each (see :func:`run_restarts` for why not
``vmap``). A non-finite objective or gradient (e.g. a failed Cholesky) stops that restart
at its last finite parameters; :func:`fit` then retries it with ten times the jitter
(:func:`raise_jitter`). The BLAS thread count the route needs is set on the host around
the loop (:func:`loop_blas_threads`) and restored when the fit returns.

The configuration, validation and preparation live in :mod:`jaxlrl.latent.fit_config`
(re-exported here).

Shape legend: ``R`` restarts, ``N`` frames, ``D`` channels, ``Q`` latent dims.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P

from jaxlrl.errors import JaxlrlError
from jaxlrl.latent.fit_config import (
    DEFAULT_MAX_ITERS,
    EXACT_MAX_FRAMES,
    GPLVM_INIT_ITERS,
    SPARSE_DEFAULT,
    FitConfig,
    Prepared,
    available_memory,
    check_memory,
    choose_sparse,
    memory_needed,
    prepare,
    validate_inputs,
)
from jaxlrl.latent.gpdm import dynamics_pairs
from jaxlrl.latent.gplvm import GPParams
from jaxlrl.latent.kernels import DYN_THETA0, RBF_THETA0, log_params
from jaxlrl.latent.likelihood import blas_threads, pair_blas_threads
from jaxlrl.latent.model import FitData, LatentModel, ModelSpec, build_model, kind_of, objective
from jaxlrl.latent.sparse import SparseParams, inducing_indices
from jaxlrl.runtime import cpu_cores

__all__ = [
    "FitConfig",
    "FitInfo",
    "LoopState",
    "FitState",
    "FitFns",
    "Prepared",
    "validate_inputs",
    "prepare",
    "make_fit",
    "initial_state",
    "fit",
    "raise_jitter",
    "restart_devices",
    "run_restarts",
    "loop_blas_threads",
    "choose_sparse",
    "memory_needed",
    "available_memory",
    "check_memory",
    "EXACT_MAX_FRAMES",
    "SPARSE_DEFAULT",
    "STATUS_RUNNING",
    "STATUS_CONVERGED",
    "STATUS_NONFINITE",
    "STATUS_GTOL",
    "STOP_REASONS",
    "DEFAULT_MAX_ITERS",
    "GPLVM_INIT_ITERS",
    "gplvm_start",
]

#: Loop status: running; converged on the objective window (``ftol``); non-finite objective
#: or gradient; converged on the gradient (``gtol``).
STATUS_RUNNING, STATUS_CONVERGED, STATUS_NONFINITE, STATUS_GTOL = 0, 1, 2, 3
#: ``FitInfo.stop_reason`` of each status (the fit.json key ``stop_reason``).
STOP_REASONS = {
    STATUS_RUNNING: "iteration_cap",
    STATUS_CONVERGED: "ftol",
    STATUS_NONFINITE: "nonfinite",
    STATUS_GTOL: "gtol",
}


@dataclasses.dataclass(frozen=True)
class FitInfo:
    """What a fit reports (host values)."""

    objective: float  # final objective of the best restart
    n_iters: int  # iterations the best restart ran
    converged: bool  # met ftol/gtol before ``iters``
    message: str  # human-readable outcome
    history: np.ndarray  # [n_iters] objective per iteration (best restart)
    restart_objectives: np.ndarray  # [R]
    best_restart: int
    jitter: float  # jitter of the best restart at the end
    stop_reason: str = "iteration_cap"  # one of STOP_REASONS' values


class LoopState(NamedTuple):
    """State of one restart's optimisation loop (batched over ``R`` restarts)."""

    params: GPParams  # current iterate
    good: GPParams  # last iterate with a finite objective and gradient
    opt_state: Any  # optax state
    it: jax.Array  # [] int32 iterations applied
    value: jax.Array  # [] last finite objective
    status: jax.Array  # [] int32: 0 running, 1 converged, 2 non-finite
    history: jax.Array  # [iters] objective per iteration (nan where not run)
    jitter: jax.Array  # [] float64


class FitState(NamedTuple):
    """What :func:`fit`'s host loop carries: given to ``on_chunk`` after every chunk, and
    what ``initial`` continues from (a checkpoint stores exactly this)."""

    loop: LoopState  # every restart's loop state (leaves [R, ...])
    retries: np.ndarray  # [R] int64 jitter raises so far
    chunk: int  # jitted chunks run so far (counts on across a resume)


# ---------------------------------------------------------------------------------------
# the jitted loop


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """The settings of :class:`FitConfig` the jitted loop depends on (hashable, static)."""

    optimizer: str
    learning_rate: float
    memory_size: int
    ftol: float
    gtol: float
    window: int
    init_noise: float
    init_beta: float | None
    iters: int
    jitter: float

    @classmethod
    def of(cls, cfg: FitConfig) -> LoopConfig:
        return cls(
            optimizer=cfg.optimizer,
            learning_rate=float(cfg.learning_rate),
            memory_size=int(cfg.memory_size),
            ftol=float(cfg.ftol),
            gtol=float(cfg.gtol),
            window=int(cfg.window),
            init_noise=float(cfg.init_noise),
            init_beta=None if cfg.init_beta is None else float(cfg.init_beta),
            iters=int(cfg.iters),
            jitter=float(cfg.jitter),
        )


def _optimizer(loop: LoopConfig) -> optax.GradientTransformation:
    if loop.optimizer == "adam":
        return optax.adam(loop.learning_rate)
    return optax.lbfgs(
        memory_size=loop.memory_size,
        linesearch=optax.scale_by_zoom_linesearch(max_linesearch_steps=20),
    )


def _tree_finite(tree) -> jax.Array:
    leaves = jax.tree_util.tree_leaves(tree)
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(l)) for l in leaves]))


def _select(pred, a, b):
    return jax.tree_util.tree_map(lambda u, v: jnp.where(pred, u, v), a, b)


def _opt_init(params: GPParams, loop: LoopConfig):
    # optax leaves some scalars weak-typed; a weak leaf makes ``run`` retrace once the state
    # has passed through it (or through a checkpoint), so make them strong
    return jax.tree_util.tree_map(
        lambda a: jax.lax.convert_element_type(a, a.dtype), _optimizer(loop).init(params)
    )


def _sparse_init(params: GPParams, data: FitData, spec: ModelSpec) -> SparseParams:
    """Inducing inputs at ``M`` latents spread evenly over the frames (pose mapping) and over
    the dynamics inputs (GPDM; a GPLVM's unused ``z_x`` copies ``z_y``)."""
    x = params.x
    z_y = x[inducing_indices(x.shape[0], spec.sparse)]
    if kind_of(spec).dynamics:
        x_in, _ = dynamics_pairs(x, data.in_idx, order=spec.order, velocity=spec.velocity)
        z_x = x_in[inducing_indices(x_in.shape[0], spec.sparse)]
    else:
        z_x = z_y
    return SparseParams(*params, z_y=z_y, z_x=z_x)


def _rbf_start(loop: LoopConfig):
    """The pose kernel's start: :data:`RBF_THETA0`, its ``β`` replaced by ``init_beta``."""
    if loop.init_beta is None:
        return RBF_THETA0
    return RBF_THETA0._replace(log_beta=loop.init_beta)


def init_restart(key, data: FitData, x0, *, loop: LoopConfig, spec: ModelSpec) -> LoopState:
    """The initial loop state of one restart: PCA latents ``x0 [N, Q]`` plus noise."""
    noisy = x0 + loop.init_noise * jax.random.normal(key, x0.shape, x0.dtype)
    dt = x0.dtype
    params = GPParams(
        x=kind_of(spec).init_x(x0, noisy, data),
        ky=log_params(_rbf_start(loop), dt),
        kx=log_params(DYN_THETA0, dt),
        log_w=jnp.zeros((data.y.shape[1],), dt),
    )
    if spec.sparse:
        params = _sparse_init(params, data, spec)
    return LoopState(
        params=params,
        good=params,
        opt_state=_opt_init(params, loop),
        it=jnp.zeros((), jnp.int32),
        value=jnp.asarray(jnp.inf, dt),
        status=jnp.zeros((), jnp.int32),
        history=jnp.full((loop.iters,), jnp.nan, dt),
        jitter=jnp.asarray(loop.jitter, dt),
    )


def _step(st: LoopState, fn, loop: LoopConfig) -> LoopState:
    """One optimiser iteration of objective ``fn``; keeps the last finite iterate."""
    opt = _optimizer(loop)
    if loop.optimizer == "lbfgs":
        v, g = optax.value_and_grad_from_state(fn)(st.params, state=st.opt_state)
    else:
        v, g = jax.value_and_grad(fn)(st.params)
    ok = jnp.isfinite(v) & _tree_finite(g)
    ftol_met, gtol_met = _converged(st, v, g, loop)
    conv = ok & (ftol_met | gtol_met)
    if loop.optimizer == "lbfgs":
        updates, new_opt = opt.update(g, st.opt_state, st.params, value=v, grad=g, value_fn=fn)
    else:
        updates, new_opt = opt.update(g, st.opt_state, st.params)
    new_params = optax.apply_updates(st.params, updates)
    proceed = ok & ~conv
    return LoopState(
        params=_select(proceed, new_params, _select(ok, st.params, st.good)),
        good=_select(ok, st.params, st.good),
        opt_state=_select(proceed, new_opt, st.opt_state),
        it=st.it + proceed.astype(jnp.int32),
        value=jnp.where(ok, v, st.value),
        status=jnp.where(
            ok,
            jnp.where(conv, jnp.where(ftol_met, STATUS_CONVERGED, STATUS_GTOL), STATUS_RUNNING),
            STATUS_NONFINITE,
        ).astype(jnp.int32),
        history=jnp.where(ok, st.history.at[st.it].set(v), st.history),
        jitter=st.jitter,
    )


def _converged(st: LoopState, v, g, loop: LoopConfig) -> tuple[jax.Array, jax.Array]:
    """``(ftol test, gtol test)`` at iterate ``it`` with objective ``v`` and gradient ``g``.

    ftol: the objective fell by at most ``ftol · window · max(|v|, 1)`` over the last
    ``window`` iterations (``history[it − window] − v``; a window, not one step, so a single
    short line-search step does not end a fit that is still moving). gtol: the largest
    gradient entry is at most ``gtol · max(|v|, 1) / P`` (``P`` parameters), a test free of
    the objective's scale (it grows with ``N·D``)."""
    leaves = jax.tree_util.tree_leaves(g)
    gmax = jnp.max(jnp.stack([jnp.max(jnp.abs(l)) for l in leaves]))
    n_par = sum(int(l.size) for l in leaves)
    scale = jnp.maximum(jnp.abs(v), 1.0)
    w = loop.window
    past = st.history[jnp.maximum(st.it - w, 0)]
    ftol_met = (st.it >= w) & (past - v <= loop.ftol * w * scale)
    gtol_met = gmax <= loop.gtol * scale / n_par
    return ftol_met, gtol_met


def run_restart(
    state: LoopState,
    data: FitData,
    until,
    *,
    loop: LoopConfig,
    spec: ModelSpec,
    side_by_side: bool = True,
) -> LoopState:
    """Iterates one restart while it is running and ``it < until`` (traced)."""

    def fn(p):
        return objective(p, data, state.jitter, spec, side_by_side=side_by_side)

    until = jnp.minimum(until, loop.iters)
    return jax.lax.while_loop(
        lambda st: (st.status == STATUS_RUNNING) & (st.it < until),
        lambda st: _step(st, fn, loop),
        state,
    )


def restart_devices(restarts: int, *, route: str = "native") -> int:
    """How many devices :func:`run_restarts` splits ``restarts`` over: the local CPU devices,
    at most one per restart (1 = ``lax.map`` on one device; always 1 off CPU, and on the
    ``"lapack"`` likelihood route, whose ``pure_callback`` inside ``shard_map`` over two CPU
    devices deadlocked XLA's CPU runtime)."""
    if jax.default_backend() != "cpu" or route == "lapack":
        return 1
    return max(1, min(jax.local_device_count(), int(restarts)))


def loop_blas_threads(spec: ModelSpec, devices: int) -> int | None:
    """BLAS threads the likelihoods of a fit need (set on the host around the loop):
    ``cores / devices`` when restarts are split over ``devices > 1`` (so the devices do not
    fight over the cores), half the cores per likelihood for the GPDM's side-by-side native
    pair, 1 for a sparse model (its LAPACK calls are ``M × M``; idle OpenBLAS threads
    spinning beside XLA's doubled the CPU time of an N = 10⁴ objective), else ``None``
    (leave OpenBLAS's count alone)."""
    if spec.sparse:  # M × M factorisations only: more threads spin against XLA's (measured)
        return 1
    if devices > 1:
        return max(1, cpu_cores() // devices)
    if kind_of(spec).dynamics and spec.likelihood == "native":
        return pair_blas_threads()
    return None


def run_restarts(
    states: LoopState, data: FitData, until, *, loop: LoopConfig, spec: ModelSpec
) -> LoopState:
    """:func:`run_restart` over the leading (restart) axis of ``states``, in one compiled
    call. With several CPU devices (``jaxlrl.runtime.configure`` makes one per core) the
    restarts are split over them with ``shard_map`` — each device maps its share with
    ``lax.map``, the GPDM's two likelihoods one after the other (run it under
    ``blas_threads(loop_blas_threads(...))``); padded with copies of the last restart to a
    multiple of the device count. Otherwise ``lax.map`` on one device.

    Not ``vmap``: a vmapped L-BFGS loop (nested while-loops with a batched predicate)
    intermittently deadlocked XLA's CPU runtime on 2 cores, and it is slow — each iteration
    runs the zoom line search until the slowest restart's ends (experiments/bench_latent.py:
    4 restarts took 4.3x as long vmapped as one after another). Results equal a Python loop
    over restarts (tested)."""
    r = jax.tree_util.tree_leaves(states)[0].shape[0]
    ndev = restart_devices(r, route=spec.likelihood)
    one = functools.partial(run_restart, loop=loop, spec=spec, side_by_side=ndev < 2)
    if ndev < 2:
        return jax.lax.map(lambda st: one(st, data, until), states)
    pad = (-r) % ndev
    if pad:
        states = jax.tree_util.tree_map(
            lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], pad, axis=0)]), states
        )

    def local(st, data, n):
        return jax.lax.map(lambda s: one(s, data, n), st)

    mesh = Mesh(np.array(jax.local_devices()[:ndev]), ("restart",))
    out = jax.shard_map(
        local, mesh=mesh, in_specs=(P("restart"), P(), P()), out_specs=P("restart"), check_vma=False
    )(states, data, until)
    return jax.tree_util.tree_map(lambda a: a[:r], out) if pad else out


def _objective_of(params, data, jitter, *, spec):
    return objective(params, data, jitter, spec)


def _init_restarts(keys, data, x0, *, loop, spec):
    return jax.vmap(lambda k: init_restart(k, data, x0, loop=loop, spec=spec))(keys)


def _values(params, data, jitter, *, spec):
    return jax.vmap(functools.partial(_objective_of, spec=spec), in_axes=(0, None, 0))(
        params, data, jitter
    )


def _reset(params, *, loop):
    return jax.vmap(functools.partial(_opt_init, loop=loop))(params)


# the jitted functions, shared by every make_fit of equal statics (jit's own cache)
_RUN_RESTARTS = jax.jit(run_restarts, static_argnames=("loop", "spec"))
_INIT_RESTARTS = jax.jit(_init_restarts, static_argnames=("loop", "spec"))
_VALUES = jax.jit(_values, static_argnames=("spec",))
_RESET = jax.jit(_reset, static_argnames=("loop",))
_BUILD_MODEL = jax.jit(build_model, static_argnames=("spec",))


class FitFns(NamedTuple):
    """Pure functions of one configuration (see :func:`make_fit`)."""

    init: Callable  # (key, data, x0) -> LoopState                     (one restart)
    run: Callable  # (state, data, until) -> LoopState                (one restart)
    run_batched: Callable  # jitted (states [R], data, until) -> states [R]  (run_restarts)
    init_batched: Callable  # jitted (keys [R], data, x0) -> LoopState [R]
    value: Callable  # jitted (params [R], data, jitter [R]) -> [R] objectives
    reset: Callable  # jitted (params [R]) -> fresh optimiser states [R]
    spec: ModelSpec


def make_fit(cfg: FitConfig, spec: ModelSpec) -> FitFns:
    """Pure init/run functions for ``cfg`` and ``spec``; the jitted ones take the static
    settings as static arguments, so equal configs share their compilations.

    ``run(state, data, until)`` iterates while the status is running and ``it < until``
    (``until`` is traced, so chunks of any length reuse one compilation).
    """
    loop = LoopConfig.of(cfg)
    return FitFns(
        init=functools.partial(init_restart, loop=loop, spec=spec),
        run=functools.partial(run_restart, loop=loop, spec=spec),
        run_batched=functools.partial(_RUN_RESTARTS, loop=loop, spec=spec),
        init_batched=functools.partial(_INIT_RESTARTS, loop=loop, spec=spec),
        value=functools.partial(_VALUES, spec=spec),
        reset=functools.partial(_RESET, loop=loop),
        spec=spec,
    )


# ---------------------------------------------------------------------------------------
# the host loop


def raise_jitter(fns: FitFns, state: LoopState, mask: np.ndarray) -> LoopState:
    """Retry after a Cholesky failure: raises the jitter ×10 (at least 1e-6) of the masked
    restarts (``mask [R]``) and restarts their optimiser from their last good parameters."""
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


def initial_state(prep: Prepared, cfg: FitConfig) -> FitState:
    """The fit state before the first chunk: every restart initialised (keys from
    ``cfg.seed``), no retries, no chunk run. Also the template a checkpoint restores onto."""
    fns = make_fit(cfg, prep.spec)
    keys = jax.random.split(jax.random.key(int(cfg.seed)), int(cfg.restarts))
    loop = fns.init_batched(keys, prep.data, jnp.asarray(prep.x0))
    return FitState(loop=loop, retries=np.zeros(int(cfg.restarts), np.int64), chunk=0)


def _optimise(
    fns: FitFns, data: FitData, st: FitState, cfg: FitConfig, chunk: int, on_chunk
) -> FitState:
    """Jitted chunks of at most ``chunk`` iterations until every restart has stopped, with
    the jitter raised where a restart failed and retries remain; ``on_chunk`` after each."""
    while True:
        its, status = np.asarray(st.loop.it), np.asarray(st.loop.status)
        retry = (status == STATUS_NONFINITE) & (st.retries < cfg.max_retries) & (its < cfg.iters)
        if retry.any():
            st = st._replace(loop=raise_jitter(fns, st.loop, retry), retries=st.retries + retry)
            continue
        active = (status == STATUS_RUNNING) & (its < cfg.iters)
        if not active.any():
            return st
        until = int(min(its[active].min() + chunk, cfg.iters))
        loop = fns.run_batched(st.loop, data, jnp.asarray(until, jnp.int32))
        st = FitState(loop=loop, retries=st.retries, chunk=st.chunk + 1)
        if on_chunk is not None:
            on_chunk(st)


def _status_message(status, it, cfg: FitConfig, retries_used, jitter) -> str:
    iters = cfg.iters
    if status == STATUS_CONVERGED:
        msg = (
            f"converged after {it} iterations (objective fell by less than "
            f"{cfg.ftol:g} per iteration over the last {cfg.window})"
        )
    elif status == STATUS_GTOL:
        msg = f"converged after {it} iterations (gradient below gtol {cfg.gtol:g})"
    elif status == STATUS_NONFINITE:
        msg = (
            f"stopped at the last good parameters after {it} iterations: non-finite "
            f"objective (Cholesky failure) even with jitter {jitter:.1e}"
        )
    else:
        msg = f"reached the iteration limit ({iters}) without meeting the tolerances"
    if retries_used:
        msg += f"; jitter raised {retries_used}x to {jitter:.1e} after Cholesky failures"
    return msg


def _result(prep: Prepared, st: FitState, finals: np.ndarray, cfg: FitConfig):
    """The best restart's model and the fit's :class:`FitInfo`."""
    finals_safe = np.where(np.isfinite(finals), finals, np.inf)
    best = int(np.argmin(finals_safe))
    if not np.isfinite(finals_safe[best]):
        raise JaxlrlError(
            "every restart failed: the objective is non-finite even at the "
            "initial parameters (check the data scale)",
            field="Y",
        )
    pick = jax.tree_util.tree_map(lambda a: a[best], st.loop)
    model = _BUILD_MODEL(
        pick.good,
        prep.data,
        pick.jitter,
        prep.spec,
        jnp.asarray(prep.mean),
        jnp.asarray(prep.std),
        jnp.asarray(prep.seq_starts, jnp.int32),
    )
    it = int(pick.it)
    hist = np.asarray(pick.history)[: it + 1]  # + the converged iterate's value
    hist = hist[np.isfinite(hist)]
    status = int(pick.status)
    info = FitInfo(
        objective=float(finals[best]),
        n_iters=it,
        converged=status in (STATUS_CONVERGED, STATUS_GTOL),
        message=_status_message(status, it, cfg, int(st.retries[best]), float(pick.jitter)),
        history=hist,
        restart_objectives=finals,
        best_restart=best,
        jitter=float(pick.jitter),
        stop_reason=STOP_REASONS.get(status, "iteration_cap"),
    )
    return model, info


def gplvm_start(y, seq_starts, cfg: FitConfig) -> np.ndarray:
    """``[N, Q]`` the latents that start a fit with ``init = "gplvm"``: those of a
    :data:`GPLVM_INIT_ITERS`-iteration GPLVM fit of the same data (whitened-PCA start, its
    unit-Gaussian X prior and bias, one restart; ``cfg``'s ``Q``, seed, jitter, optimiser
    and sparsity), in the standardised data's latent space that :func:`prepare`'s PCA
    latents live in."""
    sub = dataclasses.replace(
        cfg,
        model="gplvm",
        init="pca_whiten",
        iters=GPLVM_INIT_ITERS,
        restarts=1,
        bias=None,
        x_prior=True,
        bc_gamma=None,
    )
    model, _ = fit(y, seq_starts, sub)
    return np.asarray(model.x, np.float64)


def fit(
    y,
    seq_starts,
    cfg: FitConfig,
    *,
    initial: FitState | None = None,
    on_chunk: Callable[[FitState], None] | None = None,
) -> tuple[LatentModel, FitInfo]:
    """Fits a latent model to raw data.

    Args:
      y: ``[N, D]`` raw data (standardised inside; the statistics live in the model).
      seq_starts: ``[P]`` first frame of each sequence.
      cfg: the configuration.
      initial: a state to continue from (e.g. :func:`jaxlrl.latent.io.restore_fit_state`);
        with the same chunking the result is bit-identical to an uninterrupted run.
      on_chunk: called on the host with the :class:`FitState` after each jitted chunk of
        ``cfg.chunk_iters`` iterations (checkpoint savers, progress bars:
        :func:`jaxlrl.latent.io.fit_checkpointer`, :func:`jaxlrl.latent.hooks.tqdm_progress`).
        Without it the loop runs in one chunk.

    Returns:
      ``(model, info)``.

    Raises:
      JaxlrlError: bad data or config (before anything is traced).
    """
    prep = prepare(y, seq_starts, cfg)
    if cfg.init == "gplvm" and initial is None:
        prep = prep._replace(x0=gplvm_start(y, seq_starts, cfg))
    fns = make_fit(cfg, prep.spec)
    st = initial if initial is not None else initial_state(prep, cfg)
    chunk = int(cfg.chunk_iters) if on_chunk is not None else int(cfg.iters)
    devices = restart_devices(int(cfg.restarts), route=prep.spec.likelihood)
    with blas_threads(loop_blas_threads(prep.spec, devices)):
        st = _optimise(fns, prep.data, st, cfg, chunk, on_chunk)
    with blas_threads(loop_blas_threads(prep.spec, 1)):
        finals = np.asarray(fns.value(st.loop.good, prep.data, st.loop.jitter))
    return _result(prep, st, finals, cfg)
