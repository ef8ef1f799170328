"""Batched learning: B = T tasks × K seeds learners in lockstep inside one jit.

The learner of :mod:`jaxlrl.rl.learners` is written for one instance; :func:`make_run`
``vmap``-s it over a batch axis that enumerates (task, seed) pairs, task-major
(``b = t * K + k``), and returns pure functions: ``init``, ``run_block`` (step every learner
to the end of an evaluation block) and ``evaluate`` (greedy paths and convergence). Every
``eval_every`` episodes the learners synchronise and the greedy path of each is evaluated,
with its discounted return (a ``[B, n_evals]`` history; :func:`return_convergence` turns it
into the episode since which the return has settled);
between those points each learner runs its own episodes without waiting for the others (a
learner whose episode ended resets itself). With several devices the batch axis is split
over them with ``jax.shard_map`` (each device loops over its own learners); the results
equal the single-device run.

:func:`run_batch` is the thin host loop over evaluation blocks, the only door out of jit.
After each block it calls the caller's ``on_block`` hook (checkpoints:
:func:`jaxlrl.rl.run_checkpointer`; progress: :func:`jaxlrl.rl.progress_bar`), and inside a
block it compacts the batch — once the learners that still have episodes to run fit a batch
~1/√2 the size, they move there, so finished learners stop costing masked no-op steps (on the
benchmark's tasks 57% of the lockstep steps were no-ops without it). Results depend on none
of these. The block and evaluation functions are jitted once per (config, device count,
batch size) by ``jax.jit``'s own cache (``cfg`` is a static, hashable argument).

Two routes step the learners (``LearnerConfig.kernel``, resolved on the host by
:func:`resolve_kernel`): ``"xla"``, the pure-JAX :func:`jaxlrl.rl.learner_step` vmapped in
lockstep (the reference; every platform and algorithm), and ``"native"``, the CPU FFI
kernel of :mod:`jaxlrl.rl.native` for SARSA with sparse traces, in which each learner runs
its own steps to the end of the block (nothing to compact) and the greedy evaluation is
native too; its results are bit-identical to the reference (tests/test_rl_native.py).
``"auto"`` (the default) takes the native route where it applies and builds.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxlrl import runtime
from jaxlrl.errors import JaxlrlError
from jaxlrl.rl import native
from jaxlrl.rl.env import env_step
from jaxlrl.rl.learners import LearnerConfig, init_learner, learner_step, make_keys
from jaxlrl.rl.optimism import reach_bound
from jaxlrl.rl.tasks import check_start
from jaxlrl.rl.types import (
    BatchResult,
    BatchState,
    BlockEvent,
    GridMDP,
    LearnerState,
    TaskArrays,
)

__all__ = [
    "SHRINK",
    "RunFns",
    "batch_layout",
    "eval_episodes",
    "greedy_path",
    "make_keys",
    "make_run",
    "resolve_kernel",
    "return_convergence",
    "run_batch",
    "settled_learners",
    "tasks_settled",
]

#: Ratio of consecutive working-batch sizes in the compaction ladder.
SHRINK = 2**0.5

#: ``(mdp, tasks)`` as the jitted functions take them: a :class:`GridMDP` holding only
#: ``next_state [S, A]`` int32 and stacked :class:`TaskArrays` (``[T, S]``, rewards in
#: ``cfg.dtype``).
Env = tuple[GridMDP, TaskArrays]


class RunFns(NamedTuple):
    """Pure functions of a batched run (see :func:`make_run`)."""

    init: Callable[..., BatchState]
    run_block: Callable[..., LearnerState]
    evaluate: Callable[..., BatchState]


def greedy_step_path(mdp, task, q, start, L, gamma=0.0):
    """Greedy rollout of one learner (ties: lowest action): ``(path [L], length, success,
    ret)``, ``ret`` the discounted return ``sum_t gamma^t r_t`` of the path's moves (the
    rewards of :func:`env_step`, dtype of ``task.reward``)."""
    dt = task.reward.dtype
    gamma = jnp.asarray(gamma, dt)

    def body(carry, _):
        s, done, ret, disc = carry
        s2, r, term = env_step(mdp, task, s, jnp.argmax(q[s]))
        out = jnp.where(done, -1, s2)
        ret = jnp.where(done, ret, ret + disc * r.astype(dt))
        return (jnp.where(done, s, s2), done | term, ret, disc * gamma), out

    start = jnp.asarray(start, jnp.int32)
    init = (start, task.terminal[start], jnp.zeros((), dt), jnp.ones((), dt))
    (last, done, ret, _), rest = jax.lax.scan(body, init, None, length=L - 1)
    path = jnp.concatenate([start[None], rest.astype(jnp.int32)])
    length = jnp.sum(path >= 0).astype(jnp.int32)
    success = done & task.target[last]
    return path, length, success, ret


def greedy_path(
    mdp: GridMDP,
    task_arrays: TaskArrays,
    q: jax.typing.ArrayLike,
    start: int,
    max_len: int,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Greedy path from ``start`` under ``q``.

    Follows ``argmax_a q[s, a]`` (ties: lowest action id) until a terminal state or
    ``max_len`` states; refused (blocked) moves keep the state.

    Args:
      mdp: the grid MDP.
      task_arrays: one task (``[S]`` fields).
      q: ``[S, A]`` action values.
      start: start state.
      max_len: ``L``, path length including the start.

    Returns:
      ``(path [L] int32 padded with -1, length int32, success bool)``; success means the
      path ends in a target state.
    """
    q = jnp.asarray(q)
    chex.assert_rank(q, 2)
    chex.assert_shape(q, np.shape(mdp.next_state))
    chex.assert_rank(jnp.asarray(task_arrays.terminal), 1)
    task = TaskArrays(*(jnp.asarray(f) for f in task_arrays))
    return greedy_step_path(_env_mdp(mdp), task, q, start, int(max_len))[:3]


def eval_episodes(cfg: LearnerConfig) -> np.ndarray:
    """Episode counts at which a run of ``cfg`` evaluates its greedy paths.

    Returns:
      ``[n_evals]`` int32: ``eval_every, 2 * eval_every, …`` and, last, ``episodes``.
    """
    ends = list(range(cfg.eval_every, cfg.episodes + 1, cfg.eval_every))
    if not ends or ends[-1] != cfg.episodes:
        ends.append(cfg.episodes)
    return np.asarray(ends, np.int32)


def return_convergence(greedy_returns: Any, eval_episodes: Any, rtol: float = 0.01) -> np.ndarray:
    """The evaluation since which each learner's greedy return has settled (host, numpy).

    Learner ``b`` has converged at evaluation ``k`` when every later return is within
    ``rtol`` of the final one: ``|G_j - G_final| <= rtol * |G_final|`` for all ``j >= k``
    (absolute tolerance ``1e-6`` where ``G_final == 0``; a NaN, i.e. an evaluation not yet
    run, is never within; the final evaluation always is).

    Args:
      greedy_returns: ``[B, n_evals]`` discounted return of the greedy path at each
        evaluation (``BatchResult.greedy_returns``).
      eval_episodes: ``[n_evals]`` episodes completed at each evaluation.
      rtol: relative tolerance (finite, >= 0).

    Returns:
      ``[B]`` int32 ``eval_episodes[k]`` of the first such ``k``.

    Raises:
      JaxlrlError: shapes that do not match, an empty history, or a bad ``rtol``.
    """
    g = np.asarray(greedy_returns, np.float64)
    ep = np.asarray(eval_episodes)
    if g.ndim != 2 or ep.shape != (g.shape[1],) or g.shape[1] == 0:
        raise JaxlrlError(
            f"expected greedy_returns [B, n] and eval_episodes [n] with n >= 1, got "
            f"{g.shape} and {ep.shape}",
            field="greedy_returns",
        )
    if isinstance(rtol, bool) or not np.isfinite(rtol) or rtol < 0:
        raise JaxlrlError(f"expected a finite rtol >= 0, got {rtol!r}", field="rtol")
    final = g[:, -1:]
    tol = np.where(final == 0, 1e-6, rtol * np.abs(final))
    within = np.abs(g - final) <= tol
    within[:, -1] = True
    settled = np.cumprod(within[:, ::-1], axis=1).sum(axis=1)  # trailing run of "within"
    return ep[g.shape[1] - settled].astype(np.int32)


def settled_learners(greedy_returns: Any, cfg: LearnerConfig) -> np.ndarray:
    """Learners whose greedy return has stayed put over the last ``cfg.settle_window``
    episodes (host, numpy).

    Learner ``b`` has settled when its last ``w + 1`` evaluated returns (``w = ceil(
    settle_window / eval_every)``, the NaN slots of evaluations not yet run left out) are all
    within ``settle_rtol`` of the last (absolute ``1e-6`` where it is 0); with fewer than
    ``w + 1`` evaluations none has.

    Args:
      greedy_returns: ``[B, n]`` returns at the evaluations run so far (trailing NaN slots
        of evaluations not yet run are ignored).
      cfg: the learners' settings.

    Returns:
      ``[B]`` bool.
    """
    g = np.asarray(greedy_returns, np.float64)
    run = int(np.sum(~np.isnan(g).all(axis=0))) if g.size else 0
    w = -(-cfg.settle_window // cfg.eval_every)
    if g.ndim != 2 or run < w + 1:
        return np.zeros(g.shape[0] if g.ndim == 2 else 0, bool)
    recent = g[:, run - w - 1 : run]
    last = recent[:, -1:]
    tol = np.where(last == 0, 1e-6, cfg.settle_rtol * np.abs(last))
    return np.all(np.abs(recent - last) <= tol, axis=1)


def tasks_settled(
    greedy_returns: Any, task_index: Any, cfg: LearnerConfig, reached: Any = None
) -> np.ndarray:
    """``[T]`` bool: at least ``cfg.settle_fraction`` of each task's learners have settled
    (:func:`settled_learners`); ``task_index [B]`` maps learners to tasks. With
    ``reached [B]`` bool (the greedy path ends in a target state) only learners that reach
    count: a greedy path that wanders among confident poses keeps a steady return of 0
    while its learner is still lowering the values that keep it there."""
    ok = settled_learners(greedy_returns, cfg)
    if reached is not None:
        ok = ok & np.asarray(reached, bool)
    tidx = np.asarray(task_index)
    T = int(tidx.max()) + 1 if tidx.size else 0
    frac = np.bincount(tidx, ok, T) / np.maximum(np.bincount(tidx, None, T), 1)
    return frac >= cfg.settle_fraction - 1e-12


def _mesh(num_devices: int) -> Mesh:
    return Mesh(np.array(jax.devices()[:num_devices]), ("b",))


def _shard(fn, num_devices, n_batched, n_rest):
    """``fn`` split over ``num_devices`` along the batch axis of its first arguments."""
    if num_devices <= 1:
        return fn
    specs = (PartitionSpec("b"),) * n_batched + (PartitionSpec(),) * n_rest
    return jax.shard_map(
        fn,
        mesh=_mesh(num_devices),
        in_specs=specs,
        out_specs=PartitionSpec("b"),
        check_vma=False,
    )


def resolve_kernel(cfg: LearnerConfig) -> LearnerConfig:
    """``cfg`` with its ``kernel`` route resolved to ``"xla"`` or ``"native"`` (host only).

    ``"auto"`` is ``"native"`` for SARSA with sparse traces on the CPU backend when the FFI
    kernel builds and loads (:func:`jaxlrl.rl.native.load`, once per process), else
    ``"xla"``. Call outside any trace.

    Raises:
      JaxlrlError: ``kernel="native"`` where the kernel does not apply or cannot be built.
    """
    if cfg.kernel == "xla":
        return cfg
    why = ""
    if cfg.algorithm != "sarsa" or cfg.impl != "sparse":
        why = f"algorithm={cfg.algorithm!r}, impl={cfg.impl!r} (it runs sarsa/sparse)"
    elif jax.default_backend() != "cpu":
        why = f"the {jax.default_backend()} backend (it runs on cpu)"
    elif native.load() is None:
        why = native.status()
    if not why:
        return dataclasses.replace(cfg, kernel="native")
    if cfg.kernel == "native":
        raise JaxlrlError(f"the native learner kernel does not apply: {why}", field="kernel")
    return dataclasses.replace(cfg, kernel="xla")


def _native_threads(num_devices: int) -> int:
    """Kernel worker threads per device: the CPU cores shared out over the devices."""
    return max(1, runtime.cpu_cores() // max(1, num_devices))


def make_run(
    cfg: LearnerConfig, num_states: int, num_actions: int, *, num_devices: int = 1
) -> RunFns:
    """Pure functions of a batched run of ``cfg`` learners (PureJaxRL's ``make_train``).

    Args:
      cfg: learner settings (static).
      num_states: ``S``.
      num_actions: ``A``.
      num_devices: split the batch axis over this many devices (``shard_map``); the batch
        must then be a multiple of it.

    Returns:
      :class:`RunFns` with

      * ``init(keys [B], starts [B], q0=None) -> BatchState``: fresh learners (paths ``-2``
        and returns NaN: not yet evaluated) with ``Q = q0 [B, S, A]`` (``None``:
        ``cfg.q_init``);
      * ``run_block(learner, keys [B], task_index [B], starts [B], env, ep_end, min_active)
        -> LearnerState``: steps the batch in lockstep while more than ``min_active``
        learners (per device) have fewer than ``ep_end`` episodes (``0``: until all do);
        ``env = (mdp, tasks)`` (see :data:`Env`);
      * ``evaluate(state, task_index [B], starts [B], env, ep_end) -> BatchState``: greedy
        paths ``[B, L]``, their discounted returns (written to the history slot of
        evaluation ``ceil(ep_end / eval_every) - 1``, see :func:`eval_episodes`) and the
        convergence bookkeeping at the end of a block.

      With ``cfg.kernel`` resolving to ``"native"`` (:func:`resolve_kernel`), ``run_block``
      is the FFI kernel of :mod:`jaxlrl.rl.native`: every learner runs its own steps to
      ``ep_end`` (``min_active`` is not needed: no learner waits for another), with results
      bit-identical to the lockstep loop.
    """
    cfg = resolve_kernel(cfg)
    n_evals = int(eval_episodes(cfg).shape[0])

    def init(keys, starts, q0=None):
        if q0 is None:
            learner = jax.vmap(lambda k, st: init_learner(cfg, k, num_states, num_actions, st))(
                keys, starts
            )
        else:
            learner = jax.vmap(
                lambda k, st, q: init_learner(cfg, k, num_states, num_actions, st, q)
            )(keys, starts, q0)
        B = starts.shape[0]
        return BatchState(
            learner,
            jnp.full((B, cfg.greedy_len), -2, jnp.int32),
            jnp.zeros(B, jnp.int32),
            jnp.full((B, n_evals), jnp.nan, cfg.jnp_dtype),
        )

    def run_block(learner, keys, tidx, starts, env, ep_end, min_active):
        mdp, tasks = env
        if cfg.kernel == "native":
            threads = _native_threads(num_devices)
            return native.sarsa_block(
                cfg, learner, keys, tidx, starts, env, ep_end, threads=threads
            )

        def one(ls, key, ti, st):
            task = TaskArrays(*(f[ti] for f in tasks))
            return learner_step(cfg, ls, key, mdp, task, st, ep_end)

        step = jax.vmap(one)
        return jax.lax.while_loop(
            lambda ls: jnp.sum(ls.ep < ep_end) > min_active,
            lambda ls: step(ls, keys, tidx, starts),
            learner,
        )

    def evaluate(state, tidx, starts, env, ep_end):
        mdp, tasks = env
        L = state.path.shape[1]

        def one(q, ti, st):
            path, _, _, ret = greedy_step_path(
                mdp, TaskArrays(*(f[ti] for f in tasks)), q, st, L, cfg.gamma
            )
            return path, ret

        if cfg.kernel == "native":
            path, ret = native.greedy(state.learner.q, tidx, starts, env, L, cfg.gamma)
        else:
            path, ret = jax.vmap(one)(state.learner.q, tidx, starts)
        changed = jnp.any(path != state.path, axis=1)
        converged = jnp.where(changed, ep_end, state.converged).astype(jnp.int32)
        k = jnp.clip((ep_end + cfg.eval_every - 1) // cfg.eval_every - 1, 0, n_evals - 1)
        history = state.greedy_return.at[:, k].set(ret.astype(state.greedy_return.dtype))
        return BatchState(state.learner, path, converged, history)

    return RunFns(init, _shard(run_block, num_devices, 4, 3), _shard(evaluate, num_devices, 3, 2))


@functools.partial(jax.jit, static_argnames=("cfg", "num_devices"))
def _block_step(learner, keys, tidx, starts, env, ep_end, min_active, *, cfg, num_devices):
    S, A = learner.q.shape[1:]
    fns = make_run(cfg, S, A, num_devices=num_devices)
    return fns.run_block(learner, keys, tidx, starts, env, ep_end, min_active)


@functools.partial(jax.jit, static_argnames=("cfg", "num_states", "num_actions", "num_devices"))
def _init(keys, starts, q0_tasks, tidx, *, cfg, num_states, num_actions, num_devices):
    """Fresh learners, made where they will run (batch axis split over the devices);
    ``q0_tasks [T, S, A]`` (or ``None``) their initial values by task, ``tidx [B]``."""
    q0 = None if q0_tasks is None else q0_tasks[tidx]
    state = make_run(cfg, num_states, num_actions).init(keys, starts, q0)
    if num_devices > 1:
        sharding = NamedSharding(_mesh(num_devices), PartitionSpec("b"))
        state = jax.lax.with_sharding_constraint(state, sharding)
    return state


@functools.partial(jax.jit, static_argnames=("cfg", "num_devices"))
def _evaluate(state, tidx, starts, env, ep_end, *, cfg, num_devices):
    S, A = state.learner.q.shape[1:]
    return make_run(cfg, S, A, num_devices=num_devices).evaluate(state, tidx, starts, env, ep_end)


def _ladder(size: int, ndev: int, floor: int | None) -> list[int]:
    """Working-batch sizes ``size > s1 > s2 …``: each about ``size / √2^k``, a multiple of
    ``ndev``, not below ``floor`` (just ``[size]`` when ``floor`` is ``None``)."""
    sizes = [size]
    if floor is None:
        return sizes
    floor = max(floor, ndev)
    while True:
        nxt = int(sizes[-1] / SHRINK) // ndev * ndev
        if nxt < floor or nxt >= sizes[-1]:
            return sizes
        sizes.append(nxt)


def _put(tree, sharding):
    return jax.device_put(tree, sharding) if sharding is not None else jax.device_put(tree)


def _host(tree):
    return jax.tree_util.tree_map(np.asarray, jax.device_get(tree))


def _merge(full, idx, rows):
    """``full`` with rows ``idx`` replaced by ``rows`` (every leaf; numpy, in place)."""

    def one(f, w):
        f = np.array(f, copy=True) if not f.flags.writeable else f
        f[idx] = w
        return f

    return jax.tree_util.tree_map(one, full, rows)


def _take(tree, rows):
    """Rows ``rows`` of every leaf of ``tree``."""
    return jax.tree_util.tree_map(lambda x: x[rows], tree)


def _compact(work_np, ep_end, ladder, rung):
    """Next rung and the rows (into the working batch) that fill it: the active learners,
    then copies of an idle one (``None`` when no learner is active)."""
    active = np.nonzero(work_np.ep < ep_end)[0]
    if active.size == 0:
        return rung, None
    rung = max(r for r in range(rung + 1, len(ladder)) if ladder[r] >= active.size)
    pad = np.nonzero(work_np.ep >= ep_end)[0][0]
    return rung, np.concatenate([active, np.full(ladder[rung] - active.size, pad)])


def _run_block(cfg, learner, keys_b, tidx_b, starts_b, env, ep_end, ndev, sharding, compact_min):
    """Runs every learner of the batch to ``ep_end`` episodes, compacting the batch.

    All learners start in one lockstep batch. Once the active learners (the others have
    finished the block and would only run masked no-op steps) fit the next, ~1/√2 smaller
    rung of a fixed ladder of batch sizes (:func:`_ladder`; not below ``compact_min``,
    ``None`` disables compaction), they are gathered into a batch of that size and go on in
    lockstep there; finished learners are written back into the full batch. Each learner's
    computation is elementwise in the batch, so the results are bit-identical to one
    uncompacted batch (tested); each rung compiles once.

    Returns:
      ``(learner, batch sizes run)``.
    """
    ep_end_j = jnp.asarray(ep_end, jnp.int32)
    ladder = _ladder(int(starts_b.shape[0]), ndev, compact_min)
    tidx_np, starts_np = np.asarray(tidx_b), np.asarray(starts_b)
    idx = np.arange(ladder[0])  # row of the full batch held by each working row
    work, wkeys, wtidx, wstarts = learner, keys_b, tidx_b, starts_b
    full, rung, sizes = None, 0, [ladder[0]]  # full: host copy, from the first compaction on
    while True:
        last = rung + 1 >= len(ladder)
        # each device's loop stops once its active learners fit its share of the next rung
        min_active = jnp.int32(0 if last else ladder[rung + 1] // ndev)
        work = _block_step(
            work, wkeys, wtidx, wstarts, env, ep_end_j, min_active, cfg=cfg, num_devices=ndev
        )
        if last:
            break
        work_np = _host(work)
        full = work_np if full is None else _merge(full, idx, work_np)
        rung, pos = _compact(work_np, ep_end, ladder, rung)
        if pos is None:
            return _put(full, sharding), tuple(sizes)
        idx = idx[pos]
        sizes.append(ladder[rung])
        work = _put(_take(work_np, pos), sharding)
        wkeys = _put(keys_b[jnp.asarray(idx)], sharding)
        wtidx, wstarts = _put(tidx_np[idx], sharding), _put(starts_np[idx], sharding)
    if full is None:
        return work, tuple(sizes)
    return _put(_merge(full, idx, _host(work)), sharding), tuple(sizes)


def _validate(mdp, tasks, starts, cfg):
    if not isinstance(cfg, LearnerConfig):
        raise JaxlrlError(f"expected a LearnerConfig, got {type(cfg).__name__}", field="cfg")
    ns = np.asarray(mdp.next_state)
    if ns.ndim != 2:
        raise JaxlrlError(f"next_state must be [S, A], got {ns.shape}", field="next_state")
    S = ns.shape[0]
    for name in TaskArrays._fields:
        arr = np.asarray(getattr(tasks, name))
        if arr.ndim != 2 or arr.shape[1] != S:
            raise JaxlrlError(
                f"expected stacked task arrays of shape [T, S={S}], got {arr.shape} "
                "(use stack_tasks)",
                field=name,
            )
    T = np.shape(tasks.reward)[0]
    if not np.all(np.isfinite(np.asarray(tasks.reward))):
        raise JaxlrlError("task rewards contain NaN/inf; expected finite rewards", field="reward")
    starts = np.asarray(starts)
    if starts.shape != (T,) or not np.issubdtype(starts.dtype, np.integer):
        raise JaxlrlError(
            f"expected {T} integer start states (one per task), got {starts.dtype} {starts.shape}",
            field="starts",
        )
    for t in range(T):
        check_start(
            mdp, TaskArrays(*(np.asarray(f)[t] for f in tasks)), int(starts[t]), name=f"#{t}"
        )
    return starts.astype(np.int32)


def batch_layout(num_tasks: int, num_seeds: int, num_devices: int = 1):
    """Learner order of a batched run (task-major, ``b = t * K + k``) and its padding.

    Args:
      num_tasks: ``T``.
      num_seeds: ``K``.
      num_devices: the batch is padded to ``Bp``, a multiple of this.

    Returns:
      ``(task_index [B], seed_index [B], pad [Bp])`` int32; ``pad`` maps each row of the
      padded batch to a learner (padding repeats learner 0).
    """
    B = num_tasks * num_seeds
    tidx = np.repeat(np.arange(num_tasks, dtype=np.int32), num_seeds)
    sidx = np.tile(np.arange(num_seeds, dtype=np.int32), num_tasks)
    Bp = -(-B // num_devices) * num_devices
    pad = np.concatenate([np.arange(B), np.zeros(Bp - B, np.int64)]).astype(np.int32)
    return tidx, sidx, pad


def _env_mdp(mdp) -> GridMDP:
    """The MDP as the jitted step reads it: only ``next_state`` (int32)."""
    return GridMDP(
        next_state=jnp.asarray(mdp.next_state, jnp.int32),
        coords=None,
        points=None,
        variance=None,
        effector=None,
        body_points=None,
    )


def device_env(mdp, tasks, cfg) -> Env:
    dt = cfg.jnp_dtype
    stacked = TaskArrays(
        reward=jnp.asarray(tasks.reward, dt),
        terminal=jnp.asarray(tasks.terminal, bool),
        blocked=jnp.asarray(tasks.blocked, bool),
        penalty=jnp.asarray(tasks.penalty, dt),
        target=jnp.asarray(tasks.target, bool),
        obstacle=jnp.asarray(tasks.obstacle, bool),
    )
    return _env_mdp(mdp), stacked


def _initial_state(fns, initial, env, tidx_b, keys_b, starts_b, pad, B, cfg, ndev):
    """Fresh learners (one jitted call; ``cfg.q_init_rule`` sets their values), or
    ``initial = (state [B], episodes_done)`` padded like the batch."""
    episodes = cfg.episodes
    if initial is None:
        mdp, tasks = env
        S, A = np.shape(mdp.next_state)
        q0 = None
        if cfg.q_init_rule == "reach_bound":
            q0 = jnp.asarray(reach_bound(mdp.next_state, tasks, cfg.gamma), cfg.jnp_dtype)
        state = _init(
            keys_b, starts_b, q0, tidx_b, cfg=cfg, num_states=S, num_actions=A, num_devices=ndev
        )
        return state, 0
    state, done = initial
    want = jax.eval_shape(fns.init, keys_b[:B], starts_b[:B])
    leaves, wants = jax.tree_util.tree_leaves(state), jax.tree_util.tree_leaves(want)
    if jax.tree_util.tree_structure(state) != jax.tree_util.tree_structure(want) or any(
        np.shape(x) != w.shape or np.asarray(x).dtype != w.dtype for x, w in zip(leaves, wants)
    ):
        raise JaxlrlError(
            f"initial state does not fit this run ({B} learners, this config)", field="initial"
        )
    if isinstance(done, bool) or int(done) != done or not 0 <= int(done) <= episodes:
        raise JaxlrlError(
            f"episodes done must be in [0, {episodes}], got {done!r}", field="initial"
        )
    return jax.tree_util.tree_map(lambda x: jnp.asarray(np.asarray(x)[pad]), state), int(done)


def _block_ends(done: int, cfg: LearnerConfig) -> list[int]:
    """Episode counts at which the remaining evaluation blocks end."""
    ends = list(range(done + cfg.eval_every, cfg.episodes + 1, cfg.eval_every))
    if not ends or ends[-1] != cfg.episodes:
        ends = ends + ([cfg.episodes] if done < cfg.episodes else [])
    return ends


def run_batch(
    mdp: GridMDP,
    tasks: TaskArrays,
    starts: jax.typing.ArrayLike,
    seeds: Any,
    cfg: LearnerConfig,
    *,
    initial: tuple[BatchState, int] | None = None,
    on_block: Callable[[BlockEvent], None] | None = None,
    shard: bool = True,
    compact_min: int | None = 64,
) -> BatchResult:
    """Trains ``B = T * K`` learners (task-major, ``b = t * K + k``) in lockstep.

    Args:
      mdp: the grid MDP (``next_state [S, A]``).
      tasks: stacked :class:`TaskArrays` (``[T, S]`` fields).
      starts: ``[T]`` start state of each task.
      seeds: ``[K]`` integer seeds or typed keys; learner ``b`` uses ``seeds[b % K]``.
      cfg: learner settings.
      initial: ``(state, episodes_done)`` to continue from (a :class:`BatchState` with
        leading axis ``B``, e.g. from :func:`jaxlrl.rl.restore_run_state`); the result
        equals an uninterrupted run. ``None``: fresh learners.
      on_block: called with a :class:`BlockEvent` after each evaluation block (compose
        :func:`jaxlrl.rl.run_checkpointer`, :func:`jaxlrl.rl.progress_bar` with
        :func:`jaxlrl.rl.chain_hooks`).
      shard: split the batch over all visible devices when there are several.
      compact_min: smallest working batch of the compaction (learners that finished an
        evaluation block leave the lockstep batch, which shrinks by ~1/√2 steps down to
        this size; ``None``: never compact). Results do not depend on it.

    Returns:
      :class:`BatchResult`.

    Raises:
      JaxlrlError: bad shapes, NaN rewards, invalid or unreachable starts, an ``initial``
        state that does not fit the run.
    """
    starts = _validate(mdp, tasks, starts, cfg)
    cfg = resolve_kernel(cfg)
    if cfg.kernel == "native":
        compact_min = None  # no learner runs masked steps: nothing to compact
    keys = make_keys(seeds)
    T, K = starts.shape[0], keys.shape[0]
    ndev = max(1, jax.device_count() if shard else 1)
    tidx, sidx, pad = batch_layout(T, K, ndev)
    keys_b = keys[sidx[pad]]
    tidx_b, starts_b = jnp.asarray(tidx[pad]), jnp.asarray(starts[tidx[pad]])
    env = device_env(mdp, tasks, cfg)
    fns = make_run(cfg, *np.shape(mdp.next_state))
    sharding = NamedSharding(_mesh(ndev), PartitionSpec("b")) if ndev > 1 else None
    state, done = _initial_state(fns, initial, env, tidx_b, keys_b, starts_b, pad, T * K, cfg, ndev)
    if ndev > 1:
        state, keys_b, tidx_b, starts_b = jax.device_put(
            (state, keys_b, tidx_b, starts_b), sharding
        )
    B = T * K
    adaptive = cfg.budget == "adaptive"
    if adaptive and done > 0 and _settled(state, tasks, tidx, B, cfg):
        ends = []  # a resumed run that had already settled when it was saved
    else:
        ends = _block_ends(done, cfg)
    for end in ends:
        learner, sizes = _run_block(
            cfg, state.learner, keys_b, tidx_b, starts_b, env, end, ndev, sharding, compact_min
        )
        state = _evaluate(
            state._replace(learner=learner),
            tidx_b,
            starts_b,
            env,
            jnp.asarray(end, jnp.int32),
            cfg=cfg,
            num_devices=ndev,
        )
        stop = adaptive and end < cfg.episodes and _settled(state, tasks, tidx, B, cfg)
        if on_block is not None:
            on_block(
                BlockEvent(state, end, done, cfg.episodes, B, sizes, stop or end == cfg.episodes)
            )
        done = end
        if stop:
            break
    state = jax.tree_util.tree_map(lambda x: np.asarray(x)[:B], jax.device_get(state))
    return _result(tasks, state, tidx, sidx, cfg, done)


def _settled(state: BatchState, tasks, tidx, B: int, cfg: LearnerConfig) -> bool:
    """Every task has settled, counting only learners whose greedy path reaches (the
    adaptive budget's stopping rule; host)."""
    history = np.asarray(jax.device_get(state.greedy_return))[:B]
    return bool(tasks_settled(history, tidx, cfg, _reached(tasks, state, tidx, B)).all())


def _reached(tasks, state: BatchState, tidx, B: int) -> np.ndarray:
    """``[B]`` bool: the current greedy path ends in a target state."""
    path = np.asarray(jax.device_get(state.path))[:B]
    n = np.maximum((path >= 0).sum(axis=1), 1)
    last = np.maximum(path[np.arange(B), n - 1], 0)
    target = np.asarray(tasks.target, bool) & np.asarray(tasks.terminal, bool)
    return target[tidx, last] & (path[:, 0] >= 0)


def _result(tasks, state: BatchState, tidx, sidx, cfg: LearnerConfig, done: int) -> BatchResult:
    """The run's outputs, curves cut to the ``done`` episodes run (an adaptive run that
    settled before its cap ran fewer than ``cfg.episodes``)."""
    path = np.asarray(state.path)
    if np.any(path == -2):  # never evaluated (zero blocks run)
        raise JaxlrlError("run has no evaluated greedy path", field="episodes")
    path_len = (path >= 0).sum(axis=1).astype(np.int32)
    last = path[np.arange(path.shape[0]), path_len - 1]
    target = np.asarray(tasks.target)[tidx, last]
    terminal = np.asarray(tasks.terminal)[tidx, last]
    ln = state.learner
    episodes = eval_episodes(cfg)
    n_run = int(np.sum(episodes <= done))
    episodes = episodes[:n_run]
    history = np.asarray(state.greedy_return)[:, :n_run]
    return BatchResult(
        q=np.asarray(ln.q),
        steps=np.asarray(ln.steps)[:, :done],
        returns=np.asarray(ln.returns)[:, :done],
        path=path,
        path_len=path_len,
        success=(target & terminal).astype(bool),
        converged_episode=np.asarray(state.converged),
        task_index=tidx,
        seed=sidx,
        greedy_returns=history,
        eval_episodes=episodes,
        converged_return_episode=return_convergence(history, episodes),
    )
