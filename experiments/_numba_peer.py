"""The loop a practitioner writes instead of the batched learner: SARSA(λ) in Numba (issue 15).

The same algorithm as :func:`jaxlrl.rl.learner_step` (module docstring of
:mod:`jaxlrl.rl.learners`), one learner after another: the grid move of
:func:`jaxlrl.rl.env_step` (blocked moves refused, with the penalty), the ε-greedy rule from
one uint32 word per draw (the ``"hash"`` counter draws, ε per episode from a table the caller
fills with :func:`jaxlrl.rl.epsilon_at`), accumulating or replacing traces, either a ring
buffer of the last ``K`` visited pairs (``cfg.sparse_len``, the planner's truncation) or the
dense ``[S, A]`` table, traces cleared at the start of each episode, truncation after
``max_steps`` steps, Q starting at ``cfg.q_init``. Float32 throughout.

``live_only=False`` is the straightforward loop of the issue (every step visits all ``K``
ring slots); ``live_only=True`` visits only the slots written since the episode began (the
others hold a zero trace), which is exact as well.

:func:`sarsa_serial` runs the learners in one thread, :func:`sarsa_parallel` splits them over
Numba's threads (``numba.prange``; the count: ``numba.set_num_threads``). Both return
``(q [B, S, A], steps [B, E], returns [B, E], success [B])``, ``success`` from the greedy
path (ties: lowest action) of at most ``max_steps`` moves after training.
"""

from __future__ import annotations

import numba
import numpy as np

_M32 = np.uint64(0xFFFFFFFF)


@numba.njit(inline="always", cache=True)
def _lowbias32(x):
    x = x & _M32
    x = x ^ (x >> np.uint64(16))
    x = (x * np.uint64(0x7FEB352D)) & _M32
    x = x ^ (x >> np.uint64(15))
    x = (x * np.uint64(0x846CA68B)) & _M32
    return x ^ (x >> np.uint64(16))


@numba.njit(inline="always", cache=True)
def _words(k0, k1, counter):
    """:func:`jaxlrl.rl.draw_words` with ``rng="hash"``."""
    h0 = _lowbias32(k0 ^ _lowbias32(np.uint64(counter) ^ k1))
    h1 = _lowbias32(h0 ^ ((k1 + np.uint64(0x9E3779B9)) & _M32))
    return h0, h1


@numba.njit(inline="always", cache=True)
def _egreedy(q, s, w, eps):
    A = q.shape[1]
    a_rand = np.int64(w % np.uint64(A))
    u = np.float32(w >> np.uint64(8)) * np.float32(2.0**-24)
    if u < eps:
        return a_rand
    best, bv = a_rand, q[s, a_rand]
    for i in range(1, A):
        b = (a_rand + i) % A
        if q[s, b] > bv:
            best, bv = b, q[s, b]
    return best


@numba.njit(inline="always", cache=True)
def _move(next_state, reward, terminal, blocked, penalty, s, a):
    s2 = next_state[s, a]
    if blocked[s2]:
        return s, reward[s] + penalty[s2], terminal[s]
    return s2, reward[s2], terminal[s2]


@numba.njit(cache=True)
def _one(
    b, q, steps, returns, success, next_state, rewards, terminals, blockeds, penalties, targets,
    tidx, starts, keys, eps_table, alpha, gamma, gl, max_steps, K, replacing, dense, live_only,
):  # fmt: skip
    S, A = next_state.shape
    E = steps.shape[1]
    ti = tidx[b]
    reward, terminal, blocked, penalty = rewards[ti], terminals[ti], blockeds[ti], penalties[ti]
    k0, k1 = np.uint64(keys[b, 0]), np.uint64(keys[b, 1])
    start = starts[b]
    Q = q[b]
    bs = np.zeros(K, np.int64)
    ba = np.zeros(K, np.int64)
    be = np.zeros(K, np.float32)
    et = np.zeros((S, A), np.float32) if dense else np.zeros((1, 1), np.float32)
    zero = np.float32(0.0)
    _, w1 = _words(k0, k1, 0)
    a = _egreedy(Q, start, w1, eps_table[0])
    for ep in range(E):
        s, ret, ptr, n = start, zero, 0, 0
        if dense:
            et[:] = zero
        else:
            be[:] = zero
        eps = eps_table[ep]
        for t in range(max_steps):
            s2, r, term = _move(next_state, reward, terminal, blocked, penalty, s, a)
            end = term or t + 1 >= max_steps
            w0, w1 = _words(k0, k1, ep * max_steps + t + 1)
            a2 = _egreedy(Q, s2, w0, eps)
            boot = zero if term else gamma * Q[s2, a2]
            delta = (r + boot) - Q[s, a]
            step = alpha * delta
            decay = zero if end else gl
            if dense:
                _dense_update(Q, et, s, a, step, decay, replacing)
            else:
                ptr, n = _buffer_update(
                    Q, bs, ba, be, ptr, n, s, a, step, decay, replacing, live_only
                )
            ret += r
            if end:
                steps[b, ep], returns[b, ep] = t + 1, ret
                nxt = eps_table[min(ep + 1, E)]
                a = _egreedy(Q, start, w1, nxt)
                break
            s, a = s2, a2
    s, done = _greedy_end(Q, next_state, reward, terminal, blocked, penalty, start, max_steps)
    success[b] = done and targets[ti, s]


@numba.njit(inline="always", cache=True)
def _dense_update(Q, et, s, a, step, decay, replacing):
    """SARSA(λ) on a dense [S, A] trace: mark (s, a), update every entry, decay."""
    S, A = Q.shape
    if replacing:
        et[s, a] = np.float32(1.0)
    else:
        et[s, a] += np.float32(1.0)
    for i in range(S):
        for j in range(A):
            Q[i, j] += step * et[i, j]
            et[i, j] *= decay


@numba.njit(inline="always", cache=True)
def _buffer_update(Q, bs, ba, be, ptr, n, s, a, step, decay, replacing, live_only):
    """SARSA(λ) on a ring buffer of the last K visits; returns the new (ptr, n)."""
    K = bs.shape[0]
    if replacing:
        for k in range(K):
            if bs[k] == s and ba[k] == a:
                be[k] = np.float32(0.0)
    bs[ptr], ba[ptr], be[ptr] = s, a, np.float32(1.0)
    n = min(n + 1, K)
    if live_only and n < K:
        for k in range(ptr - n + 1, ptr + 1):
            Q[bs[k], ba[k]] += step * be[k]
            be[k] *= decay
    else:
        for k in range(K):
            Q[bs[k], ba[k]] += step * be[k]
            be[k] *= decay
    return (ptr + 1) % K, n


@numba.njit(inline="always", cache=True)
def _greedy_end(Q, next_state, reward, terminal, blocked, penalty, start, max_steps):
    """The greedy path's last state and whether it ended (ties: lowest action), at most
    max_steps moves."""
    A = Q.shape[1]
    s, done = start, terminal[start]
    for _ in range(max_steps):
        if done:
            break
        best = 0
        for j in range(1, A):
            if Q[s, j] > Q[s, best]:
                best = j
        s, _, done = _move(next_state, reward, terminal, blocked, penalty, s, best)
    return s, done


def _make(parallel):
    # the on-disk cache is keyed by the closure's name and source line, the same for both
    # variants: with cache=True the prange variant loaded the serial one's machine code
    # (its CPU seconds equalled its wall time), so only the serial one is cached
    @numba.njit(parallel=parallel, cache=not parallel)
    def run(
        next_state, rewards, terminals, blockeds, penalties, targets, tidx, starts, keys,
        eps_table, alpha, gamma, gl, max_steps, K, episodes, replacing, dense, live_only, q_init,
    ):  # fmt: skip
        B = tidx.shape[0]
        S, A = next_state.shape
        q = np.full((B, S, A), q_init, np.float32)
        steps = np.zeros((B, episodes), np.int32)
        returns = np.zeros((B, episodes), np.float32)
        success = np.zeros(B, np.bool_)
        for b in numba.prange(B):
            _one(
                b, q, steps, returns, success, next_state, rewards, terminals, blockeds,
                penalties, targets, tidx, starts, keys, eps_table, alpha, gamma, gl, max_steps,
                K, replacing, dense, live_only,
            )  # fmt: skip
        return q, steps, returns, success

    return run


_serial = _make(False)
_parallel = _make(True)


def _call(fn, next_state, tasks, tidx, starts, keys, eps_table, cfg, live_only):
    f32 = np.float32
    return fn(
        np.ascontiguousarray(next_state, np.int64),
        np.ascontiguousarray(tasks.reward, f32),
        np.ascontiguousarray(tasks.terminal, np.bool_),
        np.ascontiguousarray(tasks.blocked, np.bool_),
        np.ascontiguousarray(tasks.penalty, f32),
        np.ascontiguousarray(tasks.target, np.bool_),
        np.ascontiguousarray(tidx, np.int64),
        np.ascontiguousarray(starts, np.int64),
        np.ascontiguousarray(keys, np.uint32),
        np.ascontiguousarray(eps_table, f32),
        f32(cfg.alpha),
        f32(cfg.gamma),
        f32(cfg.gamma * cfg.lam),
        int(cfg.max_steps),
        int(cfg.sparse_len),
        int(cfg.episodes),
        cfg.trace == "replacing",
        cfg.impl == "dense",
        bool(live_only),
        f32(cfg.q_init),
    )


def sarsa_serial(next_state, tasks, tidx, starts, keys, eps_table, cfg, *, live_only=False):
    """The learners one after another in this thread (see the module docstring).

    Args:
      next_state: ``[S, A]`` successor table.
      tasks: stacked task arrays (``[T, S]`` fields of :class:`jaxlrl.rl.TaskArrays`).
      tidx: ``[B]`` task of each learner.
      starts: ``[B]`` start state of each learner.
      keys: ``[B, 2]`` uint32 key words of each learner (``jax.random.key_data``).
      eps_table: ``[E + 1]`` float32 exploration rate of each episode.
      cfg: a :class:`jaxlrl.rl.LearnerConfig` (``algorithm="sarsa"``).
      live_only: visit only the ring slots written in the current episode.
    """
    return _call(_serial, next_state, tasks, tidx, starts, keys, eps_table, cfg, live_only)


def sarsa_parallel(next_state, tasks, tidx, starts, keys, eps_table, cfg, *, live_only=False):
    """:func:`sarsa_serial` with the learners split over Numba's threads (``prange``)."""
    return _call(_parallel, next_state, tasks, tidx, starts, keys, eps_table, cfg, live_only)
