"""Batched learning: B = T tasks × K seeds learners in lockstep inside one jit.

The learner of :mod:`jaxlrl.rl.learners` is written for one instance; here it is ``vmap``-ed
over a batch axis that enumerates (task, seed) pairs, task-major (``b = t * K + k``). Every
``eval_every`` episodes the learners synchronise and the greedy path of each is evaluated
(for convergence); between those points each learner runs its own episodes without
waiting for the others (a learner whose episode ended resets itself). With several devices
the batch axis is split over them with ``jax.shard_map`` (each device loops over its own
learners); the results equal the single-device run.

A host loop over evaluation blocks is the only door out of jit: it drives progress bars
and checkpoints (every ``chunk_episodes``), and compacts the batch inside a block — once the
learners that still have episodes to run fit a batch ~1/√2 the size, they move there, so
finished learners stop costing masked no-op steps (on the benchmark's tasks 57% of the
lockstep steps were no-ops without it). Results depend on none of these.
"""
from __future__ import annotations

import functools
from typing import NamedTuple, Sequence

import chex
import jax
import jax.numpy as jnp
import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.rl.grid import GridMDP
from jaxlrl.rl.learners import LearnerConfig, LearnerState, init_learner, learner_step
from jaxlrl.rl.tasks import Task, TaskArrays, check_start

__all__ = ["BatchResult", "BatchState", "run_batch", "greedy_path", "make_keys", "trace_count"]


class BatchState(NamedTuple):
    """Everything a run carries between blocks (all leaves have a leading ``B`` axis).

    Attributes:
      learner: the batched :class:`LearnerState`.
      path: ``[B, L]`` int32 greedy path at the last evaluation (``-1`` padded).
      converged: ``[B]`` int32 episodes completed at the first evaluation whose greedy path
        equals every later one (so far).
    """

    learner: LearnerState
    path: jax.Array
    converged: jax.Array


class BatchResult(NamedTuple):
    """Outputs of :func:`run_batch` (numpy arrays).

    Attributes:
      q: ``[B, S, A]`` final action values.
      steps: ``[B, E]`` steps per episode.
      returns: ``[B, E]`` undiscounted return per episode.
      path: ``[B, L]`` greedy path from the start (state ids, ``-1`` padded).
      path_len: ``[B]`` number of states in ``path``.
      success: ``[B]`` bool, the greedy path ends in a target state.
      converged_episode: ``[B]`` episodes after which the greedy path stopped changing
        (resolution ``eval_every``).
      task_index: ``[B]`` task of each learner.
      seed: ``[B]`` index into ``seeds`` of each learner.
    """

    q: np.ndarray
    steps: np.ndarray
    returns: np.ndarray
    path: np.ndarray
    path_len: np.ndarray
    success: np.ndarray
    converged_episode: np.ndarray
    task_index: np.ndarray
    seed: np.ndarray


def _greedy(next_state, terminal, blocked, target, q, start, L):
    """Greedy rollout of one learner: ``(path [L], length, success)`` (ties: lowest action)."""

    def body(carry, _):
        s, done = carry
        s2 = next_state[s, jnp.argmax(q[s])]
        s2 = jnp.where(blocked[s2], s, s2)
        out = jnp.where(done, -1, s2)
        return (jnp.where(done, s, s2), done | terminal[s2]), out

    start = jnp.asarray(start, jnp.int32)
    (last, done), rest = jax.lax.scan(body, (start, terminal[start]), None, length=L - 1)
    path = jnp.concatenate([start[None], rest.astype(jnp.int32)])
    length = jnp.sum(path >= 0).astype(jnp.int32)
    success = done & target[last]
    return path, length, success


def greedy_path(mdp: GridMDP, task_arrays: TaskArrays, q: jax.typing.ArrayLike,
                start: int, max_len: int) -> tuple[jax.Array, jax.Array, jax.Array]:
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
    return _greedy(jnp.asarray(mdp.next_state), jnp.asarray(task_arrays.terminal),
                   jnp.asarray(task_arrays.blocked), jnp.asarray(task_arrays.target), q,
                   start, int(max_len))


def make_keys(seeds, impl: str | None = None) -> jax.Array:
    """Typed keys ``[K]`` from integer seeds (an entry point: ``jax.random.key(seed)``)."""
    if isinstance(seeds, jax.Array) and jnp.issubdtype(seeds.dtype, jax.dtypes.prng_key):
        return seeds
    seeds = np.asarray(seeds)
    if seeds.ndim != 1 or seeds.size == 0 or not np.issubdtype(seeds.dtype, np.integer):
        raise JaxlrlError(f"expected a 1-D list of integer seeds or typed keys, got "
                          f"{seeds.dtype} {seeds.shape}", field="seeds")
    return jnp.stack([jax.random.key(int(s), impl=impl) for s in seeds])


def _tables(mdp, tasks, cfg):
    dt = cfg.jnp_dtype
    return (jnp.asarray(mdp.next_state, jnp.int32), jnp.asarray(tasks.reward, dt),
            jnp.asarray(tasks.terminal, bool), jnp.asarray(tasks.blocked, bool),
            jnp.asarray(tasks.penalty, dt), jnp.asarray(tasks.target, bool))


def _local_steps(cfg: LearnerConfig, learner: LearnerState, keys, tidx, starts, tables,
                 ep_end, min_active):
    """Steps a (local) batch in lockstep while more than ``min_active`` of its learners have
    fewer than ``ep_end`` episodes (``min_active = 0``: until every learner is done)."""
    next_state, reward, terminal, blocked, penalty, target = tables

    def one(ls, key, ti, st):
        return learner_step(cfg, ls, key, next_state, reward[ti], terminal[ti], blocked[ti],
                            penalty[ti], st, ep_end)

    step = jax.vmap(one)
    return jax.lax.while_loop(lambda ls: jnp.sum(ls.ep < ep_end) > min_active,
                              lambda ls: step(ls, keys, tidx, starts), learner)


def _local_eval(state: BatchState, tidx, starts, tables, ep_end):
    """Greedy paths at the end of an evaluation block, and the convergence bookkeeping."""
    next_state, reward, terminal, blocked, penalty, target = tables
    learner = state.learner
    L = state.path.shape[1]
    path, _, _ = jax.vmap(lambda q, ti, st: _greedy(next_state, terminal[ti], blocked[ti],
                                                     target[ti], q, st, L))(learner.q, tidx,
                                                                            starts)
    changed = jnp.any(path != state.path, axis=1)
    converged = jnp.where(changed, ep_end, state.converged).astype(jnp.int32)
    return BatchState(learner, path, converged)


#: How often each (config, devices) block function was traced (diagnostics; see tests).
_TRACES: dict = {}


def trace_count(cfg: LearnerConfig, num_devices: int = 1) -> int:
    """Number of times the block function for ``cfg`` has been traced (retrace guard)."""
    return _TRACES.get((cfg, num_devices), 0)


def _shard(fn, num_devices, n_batched, n_rest):
    if num_devices <= 1:
        return fn
    from jax.sharding import Mesh, PartitionSpec as P

    mesh = Mesh(np.array(jax.devices()[:num_devices]), ("b",))
    return jax.shard_map(fn, mesh=mesh, in_specs=(P("b"),) * n_batched + (P(),) * n_rest,
                         out_specs=P("b"), check_vma=False)


@functools.lru_cache(maxsize=32)
def _compiled_steps(cfg: LearnerConfig, num_devices: int):
    """The jitted stepping loop for ``cfg`` (cached, so repeated runs never retrace; each
    batch size compiles once)."""
    def fn(*args):
        _TRACES[(cfg, num_devices)] = _TRACES.get((cfg, num_devices), 0) + 1  # trace time only
        return _local_steps(cfg, *args)

    return jax.jit(_shard(fn, num_devices, 4, 3))


@functools.lru_cache(maxsize=32)
def _compiled_eval(num_devices: int):
    return jax.jit(_shard(_local_eval, num_devices, 3, 2))


#: Ratio of consecutive working-batch sizes in the compaction ladder.
SHRINK = 2 ** 0.5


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


def _run_block(cfg, learner, keys_b, tidx_b, starts_b, tables, ep_end, ndev, sharding,
               compact_min):
    """Runs every learner of the batch to ``ep_end`` episodes, compacting the batch.

    All learners start in one lockstep batch. Once the active learners (the others have
    finished the block and would only run masked no-op steps) fit the next, ~1/√2 smaller
    rung of a fixed ladder of batch sizes (:func:`_ladder`; not below ``compact_min``,
    ``None`` disables compaction), they are gathered into a batch of that size and go on in
    lockstep there; finished learners are written back into the full batch. Each learner's
    computation is elementwise in the batch, so the results are bit-identical to one
    uncompacted batch (tested); each rung compiles once.
    """
    steps = _compiled_steps(cfg, ndev)
    ep_end_j = jnp.asarray(ep_end, jnp.int32)
    size = int(starts_b.shape[0])
    ladder = _ladder(size, ndev, compact_min)
    tree_map = jax.tree_util.tree_map
    tidx_np, starts_np = np.asarray(tidx_b), np.asarray(starts_b)
    idx = np.arange(size)
    work, wkeys, wtidx, wstarts = learner, keys_b, tidx_b, starts_b
    full = None  # host copy of the whole batch, from the first compaction on
    rung = 0
    while True:
        last = rung + 1 >= len(ladder)
        # each device's loop stops once its active learners fit its share of the next rung
        min_active = jnp.int32(0 if last else ladder[rung + 1] // ndev)
        work = steps(work, wkeys, wtidx, wstarts, tables, ep_end_j, min_active)
        if last:
            break
        work_np = tree_map(np.asarray, jax.device_get(work))
        full = work_np if full is None else tree_map(lambda f, w: _set_rows(f, idx, w),
                                                     full, work_np)
        active = np.nonzero(work_np.ep < ep_end)[0]
        if active.size == 0:
            return _put(full, sharding)
        rung = max(r for r in range(rung + 1, len(ladder)) if ladder[r] >= active.size)
        new = ladder[rung]
        pad = np.nonzero(work_np.ep >= ep_end)[0][0]  # an idle learner fills the batch
        pos = np.concatenate([active, np.full(new - active.size, pad)])
        idx = idx[pos]
        work = _put(tree_map(lambda w: w[pos], work_np), sharding)
        wkeys = _put(keys_b[jnp.asarray(idx)], sharding)
        wtidx, wstarts = _put(tidx_np[idx], sharding), _put(starts_np[idx], sharding)
    if full is None:
        return work
    work_np = tree_map(np.asarray, jax.device_get(work))
    return _put(tree_map(lambda f, w: _set_rows(f, idx, w), full, work_np), sharding)


def _set_rows(full, idx, rows):
    full = np.array(full, copy=True) if not full.flags.writeable else full
    full[idx] = rows
    return full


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
            raise JaxlrlError(f"expected stacked task arrays of shape [T, S={S}], got "
                              f"{arr.shape} (use stack_tasks)", field=name)
    T = np.shape(tasks.reward)[0]
    if not np.all(np.isfinite(np.asarray(tasks.reward))):
        raise JaxlrlError("task rewards contain NaN/inf; expected finite rewards",
                          field="reward")
    starts = np.asarray(starts)
    if starts.shape != (T,) or not np.issubdtype(starts.dtype, np.integer):
        raise JaxlrlError(f"expected {T} integer start states (one per task), got "
                          f"{starts.dtype} {starts.shape}", field="starts")
    for t in range(T):
        check_start(mdp, TaskArrays(*(np.asarray(f)[t] for f in tasks)), int(starts[t]),
                    name=f"#{t}")
    return starts.astype(np.int32)


def _init_state(cfg, keys_b, starts_b, S, A):
    learner = jax.vmap(lambda k, st: init_learner(cfg, k, S, A, st))(keys_b, starts_b)
    B = starts_b.shape[0]
    return BatchState(learner, jnp.full((B, cfg.greedy_len), -2, jnp.int32),
                      jnp.zeros(B, jnp.int32))


def run_batch(
    mdp: GridMDP,
    tasks: TaskArrays,
    starts: jax.typing.ArrayLike,
    seeds,
    cfg: LearnerConfig,
    *,
    progress: bool = False,
    checkpoint_dir=None,
    resume: bool = False,
    chunk_episodes: int | None = None,
    specs: Sequence[Task] | None = None,
    shard: bool = True,
    compact_min: int | None = 64,
) -> BatchResult:
    """Trains ``B = T * K`` learners (task-major, ``b = t * K + k``) in lockstep.

    Args:
      mdp: the grid MDP.
      tasks: stacked :class:`TaskArrays` (``[T, S]`` fields).
      starts: ``[T]`` start state of each task.
      seeds: ``[K]`` integer seeds or typed keys; learner ``b`` uses ``seeds[b % K]``.
      cfg: learner settings.
      progress: show a tqdm bar over episodes.
      checkpoint_dir: save the run state every ``chunk_episodes`` episodes and at the end.
      resume: continue from the newest checkpoint in ``checkpoint_dir`` (which must hold the
        same tasks, seeds and config); the result equals an uninterrupted run.
      chunk_episodes: checkpoint interval (a multiple of ``cfg.eval_every``; default: the
        whole run).
      specs: the :class:`Task` objects (stored in the checkpoint metadata).
      shard: split the batch over all visible devices when there are several.
      compact_min: smallest working batch of the compaction (learners that finished an
        evaluation block leave the lockstep batch, which shrinks by ~1/√2 steps down to
        this size; ``None``: never compact). Results do not depend on it.

    Returns:
      :class:`BatchResult`.

    Raises:
      JaxlrlError: bad shapes, NaN rewards, invalid or unreachable starts, a checkpoint
        that does not match the run.
    """
    starts = _validate(mdp, tasks, starts, cfg)
    keys = make_keys(seeds)
    T, K = starts.shape[0], keys.shape[0]
    B = T * K
    S, A = np.shape(mdp.next_state)
    if chunk_episodes is None:
        chunk_episodes = cfg.episodes
    if (isinstance(chunk_episodes, bool) or int(chunk_episodes) < 1
            or int(chunk_episodes) % cfg.eval_every):
        raise JaxlrlError(f"chunk_episodes must be a positive multiple of eval_every "
                          f"({cfg.eval_every}), got {chunk_episodes!r}", field="chunk_episodes")
    tidx = np.repeat(np.arange(T, dtype=np.int32), K)
    sidx = np.tile(np.arange(K, dtype=np.int32), T)
    ndev = jax.device_count() if shard else 1
    ndev = ndev if ndev > 1 else 1
    Bp = -(-B // ndev) * ndev  # padded batch (padding repeats learner 0; dropped at the end)
    pad = np.concatenate([np.arange(B), np.zeros(Bp - B, np.int64)]).astype(np.int32)
    keys_b = keys[sidx[pad]]
    tidx_b = jnp.asarray(tidx[pad])
    starts_b = jnp.asarray(starts[tidx[pad]])
    tables = _tables(mdp, tasks, cfg)
    state = _init_state(cfg, keys_b, starts_b, S, A)
    done = 0

    meta = None
    if checkpoint_dir is not None:
        from jaxlrl.rl import io as rl_io

        meta = rl_io.run_meta(cfg, tasks, starts, keys, specs)
        if resume:
            restored = rl_io.restore_run(checkpoint_dir, state, meta)
            if restored is not None:
                state, done = restored
                state = jax.tree_util.tree_map(jnp.asarray, state)

    shard_b = None
    if ndev > 1:
        from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

        mesh = Mesh(np.array(jax.devices()[:ndev]), ("b",))
        shard_b = NamedSharding(mesh, P("b"))
        state, keys_b, tidx_b, starts_b = jax.device_put((state, keys_b, tidx_b, starts_b),
                                                         shard_b)
    evaluate = _compiled_eval(ndev)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=cfg.episodes, initial=done, unit="ep", desc=f"{B} learners")
    ends = list(range(done + cfg.eval_every, cfg.episodes + 1, cfg.eval_every))
    if not ends or ends[-1] != cfg.episodes:
        ends = ends + ([cfg.episodes] if done < cfg.episodes else [])
    for end in ends:
        learner = _run_block(cfg, state.learner, keys_b, tidx_b, starts_b, tables, end, ndev,
                             shard_b, compact_min)
        state = evaluate(state._replace(learner=learner), tidx_b, starts_b, tables,
                         jnp.asarray(end, jnp.int32))
        if bar is not None:
            bar.update(end - done)
        done = end
        if checkpoint_dir is not None and (end % chunk_episodes == 0 or end == cfg.episodes):
            rl_io.save_run(checkpoint_dir, state, meta, end)
    if bar is not None:
        bar.close()
    state = jax.tree_util.tree_map(lambda x: np.asarray(x)[:B], jax.device_get(state))
    return _result(mdp, tasks, state, tidx, sidx, cfg)


def _result(mdp, tasks, state: BatchState, tidx, sidx, cfg) -> BatchResult:
    path = np.asarray(state.path)
    if np.any(path == -2):  # never evaluated (zero blocks run): evaluate now
        raise JaxlrlError("run has no evaluated greedy path", field="episodes")
    path_len = (path >= 0).sum(axis=1).astype(np.int32)
    last = path[np.arange(path.shape[0]), path_len - 1]
    target = np.asarray(tasks.target)[tidx, last]
    terminal = np.asarray(tasks.terminal)[tidx, last]
    ln = state.learner
    return BatchResult(q=np.asarray(ln.q), steps=np.asarray(ln.steps),
                       returns=np.asarray(ln.returns), path=path, path_len=path_len,
                       success=(target & terminal).astype(bool),
                       converged_episode=np.asarray(state.converged), task_index=tidx,
                       seed=sidx)
