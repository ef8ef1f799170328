"""Tabular learners on the grid MDP, written for ONE learner (callers ``vmap``).

The learner of the paper (its Figure 1, Sutton & Barto's SARSA(λ) with accumulating
traces), replacing traces, and Watkins's Q(λ), each with a dense trace table
(``e [S, A]``, every pair updated every step, exactly as Figure 1) or a sparse trace (a ring
buffer of the last ``K`` visited pairs; pairs older than ``K`` steps carry a trace below
``(γλ)^K <= trace_tol`` and are dropped).

One environment step of one learner (Figure 1, SARSA)::

    s' = next_state[s, a];  r = reward[s']           (blocked: s' = s, r = reward[s] + penalty)
    a' = ε-greedy(Q[s', :])                          (chosen before the update)
    δ  = r + γ Q[s', a'] − Q[s, a]                   (Q[terminal, :] ≡ 0)
    e[s, a] += 1            (replacing: e[s, a] = 1)
    Q += α δ e;  e *= γ λ                            (all s, a)

Watkins's Q(λ): ``δ = r + γ max_b Q[s', b] − Q[s, a]`` and traces are cut (``e = 0``) when
``a'`` is exploratory (``Q[s', a'] < max_b Q[s', b]``).

Expected SARSA: ``δ = r + γ ((1 − ε) max_b Q[s', b] + ε mean_b Q[s', b]) − Q[s, a]``.

The pieces are separate pure functions (rlax / gymnax style): the move is
:func:`jaxlrl.rl.env_step`; :data:`ALGORITHM_TABLE` maps each algorithm to its TD error
(:func:`sarsa_td`, :func:`q_lambda_td`, :func:`expected_sarsa_td`; discount ``γ``, 0 on
entering a terminal state) and its trace rule (Watkins's cut belongs to Q(λ));
:data:`TRACE_UPDATES` maps each trace implementation to its update (dense table or sparse
ring buffer); :func:`learner_step` composes them.

Episodes and traces: traces are cleared at the start of every episode. An episode ends on
entering a terminal state or after ``max_steps`` steps (truncation bootstraps as usual).
The learner resets itself (``s = start``, ``a = ε-greedy(Q[start])``) inside the step, so a
batch of learners runs in lockstep while their episodes end at different steps.

Random draws (explicit, per learner): step ``t`` of episode ``ep`` uses the two 32-bit words
``draw_words(key, ep * max_steps + t + 1)``: word 0 selects ``a'``; word 1 selects the first
action of the next episode if this step ends the episode. Counter 0 (word 1) selects the very
first action. A learner's trajectory therefore depends only on its own key — never on the
batch it runs in or on how the run is chunked. ε-greedy from one word ``w``: ``a_rand = w mod
A``, ``u = (w >> 8) / 2^24``; explore (take ``a_rand``) iff ``u < ε``, else the greedy action
with ties broken by the first maximum in cyclic order starting at ``a_rand``. ε is the
config's constant (the paper's) or, with ``epsilon_decay < 1``, ``max(epsilon_min, epsilon ·
epsilon_decay^ep)`` in episode ``ep`` (:func:`epsilon_at`).

References:
  Sutton & Barto (1998), Reinforcement Learning: An Introduction, Fig. 7.11 (SARSA(λ)),
  Fig. 7.14 (Watkins's Q(λ)), Sec. 7.8 (replacing traces); the paper's Figure 1.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.rl.env import env_step
from jaxlrl.rl.types import (
    DenseTrace,
    GridMDP,
    LearnerState,
    SparseTrace,
    TaskArrays,
    config_from_dict,
)

__all__ = [
    "ALGORITHMS",
    "ALGORITHM_TABLE",
    "Algorithm",
    "BUDGETS",
    "Q_INIT_RULES",
    "IMPLS",
    "KERNELS",
    "RNGS",
    "TRACES",
    "DenseTrace",
    "LearnerConfig",
    "LearnerState",
    "SparseTrace",
    "draw_words",
    "egreedy",
    "epsilon_at",
    "expected_sarsa_td",
    "init_learner",
    "learner_step",
    "make_keys",
    "q_lambda_td",
    "sarsa_td",
    "TRACE_UPDATES",
]

TRACES = ("accumulating", "replacing")
IMPLS = ("dense", "sparse")  # the keys of TRACE_UPDATES
RNGS = ("threefry", "hash")
KERNELS = ("auto", "xla", "native")
BUDGETS = ("fixed", "adaptive")
Q_INIT_RULES = ("constant", "reach_bound")


#: Fields with a fixed set of values (:class:`LearnerConfig`).
_CHOICES: dict[str, tuple[str, ...]] = {
    "algorithm": (),  # filled below, once ALGORITHM_TABLE exists
    "trace": TRACES,
    "impl": IMPLS,
    "rng": RNGS,
    "kernel": KERNELS,
    "budget": BUDGETS,
    "q_init_rule": Q_INIT_RULES,
    "dtype": ("float32", "float64"),
}
#: Finite float fields and their ranges ``(lo, lo open, hi, hi open)``; ``"epsilon"`` as a
#: bound reads that field.
_RANGES: dict[str, tuple[float, bool, Any, bool]] = {
    "q_init": (-math.inf, True, math.inf, True),
    "alpha": (0.0, True, 1.0, False),
    "gamma": (0.0, False, 1.0, False),
    "lam": (0.0, False, 1.0, False),
    "epsilon": (0.0, False, 1.0, False),
    "epsilon_decay": (0.0, True, 1.0, False),
    "epsilon_min": (0.0, False, "epsilon", False),
    "settle_fraction": (0.0, True, 1.0, False),
    "settle_rtol": (0.0, False, math.inf, True),
    "trace_tol": (0.0, True, 1.0, True),
}


def _finite(cfg, name: str) -> float:
    """The field as a float (in place), or an error naming it."""
    v = getattr(cfg, name)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise JaxlrlError(f"expected a finite number, got {v!r}", field=name)
    object.__setattr__(cfg, name, float(v))
    return float(v)


def _positive_int(cfg, name: str, *, optional: bool) -> None:
    """The field as a positive int (in place; ``None`` kept when ``optional``)."""
    v = getattr(cfg, name)
    if v is None and optional:
        return
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        what = "a positive int or None" if optional else "a positive int"
        raise JaxlrlError(f"expected {what}, got {v!r}", field=name)
    object.__setattr__(cfg, name, int(v))


@dataclasses.dataclass(frozen=True)
class LearnerConfig:
    """Static learner settings (hashable; never traced).

    Args:
      algorithm: a key of :data:`ALGORITHM_TABLE`: ``"sarsa"`` (Figure 1), ``"watkins_q"``
        or ``"expected_sarsa"``.
      trace: ``"accumulating"`` (Figure 1) or ``"replacing"``.
      impl: a key of :data:`TRACE_UPDATES`: ``"dense"`` (all ``S×A`` pairs per step) or
        ``"sparse"`` (ring buffer).
      alpha: step size in (0, 1].
      gamma: discount in [0, 1].
      lam: trace decay λ in [0, 1].
      epsilon: exploration rate in [0, 1] (at episode 0 when it decays).
      epsilon_decay: per-episode factor in (0, 1] of the exploration rate,
        ``ε_e = max(epsilon_min, epsilon · epsilon_decay^e)``; 1 keeps ε constant (the
        paper's Figure 1).
      epsilon_min: floor of the decaying exploration rate, in [0, epsilon].
      episodes: episodes per learner (E).
      max_steps: steps per episode before truncation (T).
      trace_tol: sparse traces below this are dropped (sets ``K``).
      trace_len: sparse buffer length ``K``; ``None`` gives ``ceil(log tol / log γλ)``
        capped at ``max_steps`` (then sparse equals dense exactly).
      eval_every: the greedy path is evaluated every this many episodes (convergence
        resolution); learners synchronise at these boundaries.
      path_len: greedy path length ``L`` (``None``: ``max_steps + 1``).
      dtype: ``"float32"`` or ``"float64"`` for Q, traces and rewards.
      rng: per-step draws from ``"threefry"`` (``jax.random.fold_in``) or ``"hash"`` (a
        cheap integer hash of the key words and the step counter).
      q_init: the initial value of every ``Q(s, a)`` (finite; 0 in the paper's Figure 1). A
        value at least the best return a task can pay ("optimism in the face of
        uncertainty") makes every untried move look best, so the learners try the moves
        around a paying path before they settle on it. Used where ``q_init_rule`` is
        ``"constant"``.
      q_init_rule: ``"constant"`` (every ``Q(s, a) = q_init``: the paper's Figure 1 with
        0) or ``"reach_bound"`` (each task's ``Q(s, a)`` starts at an upper bound of the
        return the move can lead to: the best undiscounted reward sum of any route to the
        target, discounted over the fewest moves left; :func:`jaxlrl.rl.reach_bound`,
        computed by :func:`jaxlrl.rl.run_batch` from the task arrays).
      budget: ``"fixed"`` (every learner runs ``episodes`` episodes: the paper's budget) or
        ``"adaptive"`` (``episodes`` is a cap: a batched run stops at the first evaluation
        where, for every task, at least ``settle_fraction`` of its learners have a greedy
        path that reaches the target with a return that stayed within ``settle_rtol`` of
        its current value over the last ``settle_window`` episodes;
        :func:`jaxlrl.rl.tasks_settled`).
      settle_window: episodes a greedy return must stay put to count as settled (a
        multiple of ``eval_every`` is exact; others round up).
      settle_fraction: fraction of a task's learners that must have settled, in (0, 1].
      settle_rtol: relative tolerance of "stayed put" (finite, >= 0; absolute 1e-6 where
        the return is 0).
      kernel: how a batched run steps its learners (:func:`jaxlrl.rl.make_run`):
        ``"xla"`` the pure-JAX :func:`learner_step` vmapped in lockstep (the reference, every
        platform), ``"native"`` the CPU FFI kernel of :mod:`jaxlrl.rl.native` (SARSA with
        sparse traces; bit-identical results), ``"auto"`` native where it applies and can
        be built, else xla (:func:`jaxlrl.rl.resolve_kernel`). Results do not depend on it.
    """

    algorithm: str = "sarsa"
    trace: str = "accumulating"
    impl: str = "dense"
    alpha: float = 0.3
    gamma: float = 0.9
    lam: float = 0.95
    epsilon: float = 0.1
    epsilon_decay: float = 1.0
    epsilon_min: float = 0.0
    episodes: int = 300
    max_steps: int = 200
    trace_tol: float = 10**-4.5
    trace_len: int | None = None
    eval_every: int = 10
    path_len: int | None = None
    dtype: str = "float32"
    rng: str = "threefry"
    q_init: float = 0.0
    q_init_rule: str = "constant"
    kernel: str = "auto"
    budget: str = "fixed"
    settle_window: int = 50
    settle_fraction: float = 0.95
    settle_rtol: float = 0.01

    def __post_init__(self):
        for name, options in _CHOICES.items():
            if getattr(self, name) not in options:
                raise JaxlrlError(
                    f"expected one of {options}, got {getattr(self, name)!r}", field=name
                )
        for name, (lo, lo_open, hi, hi_open) in _RANGES.items():
            v = _finite(self, name)
            hi = self.epsilon if hi == "epsilon" else hi
            if (v <= lo if lo_open else v < lo) or (v >= hi if hi_open else v > hi):
                lb, rb = "(" if lo_open else "[", ")" if hi_open else "]"
                raise JaxlrlError(f"{name} must be in {lb}{lo:g}, {hi:g}{rb}, got {v}", field=name)
        for name in ("episodes", "max_steps", "eval_every", "settle_window"):
            _positive_int(self, name, optional=False)
        for name in ("trace_len", "path_len"):
            _positive_int(self, name, optional=True)
        if self.episodes * self.max_steps + 1 >= 2**31:
            raise JaxlrlError(
                "episodes * max_steps must stay below 2^31 (step counter)", field="episodes"
            )

    @property
    def sparse_len(self) -> int:
        """Ring-buffer length ``K`` of the sparse trace."""
        if self.trace_len is not None:
            return min(self.trace_len, self.max_steps)
        gl = self.gamma * self.lam
        if gl <= 0.0:
            return 1
        if gl >= 1.0:
            return self.max_steps
        return int(min(self.max_steps, math.ceil(math.log(self.trace_tol) / math.log(gl))))

    @property
    def greedy_len(self) -> int:
        return self.path_len if self.path_len is not None else self.max_steps + 1

    @property
    def jnp_dtype(self):
        return jnp.dtype(self.dtype)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, file: str | None = None) -> LearnerConfig:
        """Builds the config from ``{field: value}`` (missing fields: defaults).

        Raises:
          JaxlrlError: an unknown key (named) or an invalid value.
        """
        return config_from_dict(cls, data, file=file)

    def to_dict(self) -> dict:
        """``{field: value}``; :meth:`from_dict` inverts it."""
        return dataclasses.asdict(self)


def _lowbias32(x):
    x = x ^ (x >> 16)
    x = x * jnp.uint32(0x7FEB352D)
    x = x ^ (x >> 15)
    x = x * jnp.uint32(0x846CA68B)
    return x ^ (x >> 16)


def draw_words(key: jax.Array, counter: jax.typing.ArrayLike, rng: str = "threefry") -> jax.Array:
    """Two uint32 words for step ``counter`` of the learner with ``key`` (``[2]``).

    ``"threefry"``: the key data of ``jax.random.fold_in(key, counter)`` (one threefry-2x32
    hash of the counter). ``"hash"``: a lowbias32 integer hash of the key words and counter.
    """
    counter = jnp.asarray(counter, jnp.uint32)
    if rng == "threefry":
        return jax.random.key_data(jax.random.fold_in(key, counter))[:2].astype(jnp.uint32)
    k = jax.random.key_data(key).astype(jnp.uint32)
    h0 = _lowbias32(k[0] ^ _lowbias32(counter ^ k[1]))
    h1 = _lowbias32(h0 ^ (k[1] + jnp.uint32(0x9E3779B9)))
    return jnp.stack([h0, h1])


def epsilon_at(cfg: LearnerConfig, episode: jax.Array) -> jax.Array | float:
    """The exploration rate of ``episode`` (a Python float when it does not decay)."""
    if cfg.epsilon_decay == 1.0:
        return cfg.epsilon
    e = jnp.float32(cfg.epsilon) * jnp.float32(cfg.epsilon_decay) ** episode.astype(jnp.float32)
    return jnp.maximum(e, jnp.float32(cfg.epsilon_min))


def egreedy(q_row: jax.Array, word: jax.Array, epsilon: float | jax.Array) -> jax.Array:
    """ε-greedy action from ``q_row [A]`` and one uint32 draw (see module docstring). A NaN
    entry (a learner whose Q-table overflowed) ranks above every number, as in
    ``jnp.argmax``; the native kernel follows (``jaxlrl/rl/sarsa_ffi.cc``: ArgmaxFrom)."""
    A = q_row.shape[0]
    a_rand = (word % jnp.uint32(A)).astype(jnp.int32)
    u = (word >> 8).astype(jnp.float32) * jnp.float32(2.0**-24)
    order = (a_rand + jnp.arange(A, dtype=jnp.int32)) % A
    greedy = order[jnp.argmax(q_row[order])].astype(jnp.int32)
    return jnp.where(u < jnp.float32(epsilon), a_rand, greedy)


def init_learner(
    cfg: LearnerConfig,
    key: jax.Array,
    num_states: int,
    num_actions: int,
    start: jax.typing.ArrayLike,
    q0: jax.typing.ArrayLike | None = None,
) -> LearnerState:
    """Fresh learner: ``Q = q0`` (``[S, A]``; ``None``: ``cfg.q_init`` everywhere), empty
    traces, at ``start`` with its first action drawn."""
    dt = cfg.jnp_dtype
    if q0 is None:
        q = jnp.full((num_states, num_actions), cfg.q_init, dt)
    else:
        q = jnp.asarray(q0, dt)
        chex.assert_shape(q, (num_states, num_actions))
    if cfg.impl == "dense":
        trace = DenseTrace(jnp.zeros((num_states, num_actions), dt))
    else:
        K = cfg.sparse_len
        trace = SparseTrace(
            jnp.zeros(K, jnp.int32),
            jnp.zeros(K, jnp.int32),
            jnp.zeros(K, dt),
            jnp.zeros((), jnp.int32),
        )
    start = jnp.asarray(start, jnp.int32)
    a0 = egreedy(q[start], draw_words(key, 0, cfg.rng)[1], cfg.epsilon)
    E = cfg.episodes
    return LearnerState(
        q=q,
        trace=trace,
        s=start,
        a=a0,
        t=jnp.zeros((), jnp.int32),
        ep=jnp.zeros((), jnp.int32),
        ret=jnp.zeros((), dt),
        steps=jnp.zeros(E, jnp.int32),
        returns=jnp.zeros(E, dt),
    )


def make_keys(seeds: Any, impl: str | None = None) -> jax.Array:
    """Typed keys ``[K]`` from integer seeds (an entry point: ``jax.random.key(seed)``).

    Args:
      seeds: ``[K]`` integer seeds, or typed keys (returned unchanged).
      impl: PRNG implementation (``None``: JAX's default).

    Returns:
      ``[K]`` typed keys.

    Raises:
      JaxlrlError: not a non-empty 1-D list of integers.
    """
    if isinstance(seeds, jax.Array) and jnp.issubdtype(seeds.dtype, jax.dtypes.prng_key):
        return seeds
    seeds = np.asarray(seeds)
    if seeds.ndim != 1 or seeds.size == 0 or not np.issubdtype(seeds.dtype, np.integer):
        raise JaxlrlError(
            f"expected a 1-D list of integer seeds or typed keys, got {seeds.dtype} {seeds.shape}",
            field="seeds",
        )
    return jnp.stack([jax.random.key(int(s), impl=impl) for s in seeds])


def _bootstrap(discount_t, v_t):
    """``discount_t * v_t``, exactly 0 where ``discount_t == 0`` (a terminal step ignores
    ``v_t``). The select also keeps XLA from contracting ``r + d * v`` into one fused
    multiply-add, so the TD error rounds as the NumPy reference does (bit for bit)."""
    return jnp.where(discount_t == 0, jnp.zeros_like(v_t), discount_t * v_t)


def sarsa_td(
    q_tm1: jax.Array,
    a_tm1: jax.typing.ArrayLike,
    r_t: jax.typing.ArrayLike,
    discount_t: jax.typing.ArrayLike,
    q_t: jax.Array,
    a_t: jax.typing.ArrayLike,
) -> jax.Array:
    """SARSA temporal-difference error ``δ = r_t + discount_t q_t[a_t] − q_tm1[a_tm1]``.

    Args:
      q_tm1: ``[A]`` action values at the state the move left.
      a_tm1: int scalar action taken there.
      r_t: scalar reward of the move.
      discount_t: scalar discount (``γ``, or 0 on entering a terminal state).
      q_t: ``[A]`` action values at the state entered.
      a_t: int scalar action chosen there (ε-greedy, before the update).

    Returns:
      Scalar TD error (dtype of ``q_tm1``).

    References:
      Sutton & Barto (1998), Fig. 7.11 (SARSA(λ)); the paper's Figure 1.
    """
    chex.assert_rank([q_tm1, a_tm1, r_t, discount_t, q_t, a_t], [1, 0, 0, 0, 1, 0])
    chex.assert_type([a_tm1, a_t], int)
    target_tm1 = r_t + _bootstrap(discount_t, q_t[a_t])
    return target_tm1 - q_tm1[a_tm1]


def q_lambda_td(
    q_tm1: jax.Array,
    a_tm1: jax.typing.ArrayLike,
    r_t: jax.typing.ArrayLike,
    discount_t: jax.typing.ArrayLike,
    q_t: jax.Array,
) -> jax.Array:
    """Watkins Q(λ) TD error ``δ = r_t + discount_t max_b q_t[b] − q_tm1[a_tm1]``.

    Args:
      q_tm1: ``[A]`` action values at the state the move left.
      a_tm1: int scalar action taken there.
      r_t: scalar reward of the move.
      discount_t: scalar discount (``γ``, or 0 on entering a terminal state).
      q_t: ``[A]`` action values at the state entered.

    Returns:
      Scalar TD error (dtype of ``q_tm1``).

    References:
      Sutton & Barto (1998), Fig. 7.14 (Watkins's Q(λ)).
    """
    chex.assert_rank([q_tm1, a_tm1, r_t, discount_t, q_t], [1, 0, 0, 0, 1])
    chex.assert_type(a_tm1, int)
    target_tm1 = r_t + _bootstrap(discount_t, jnp.max(q_t))
    return target_tm1 - q_tm1[a_tm1]


def expected_sarsa_td(
    q_tm1: jax.Array,
    a_tm1: jax.typing.ArrayLike,
    r_t: jax.typing.ArrayLike,
    discount_t: jax.typing.ArrayLike,
    q_t: jax.Array,
    epsilon_t: jax.typing.ArrayLike,
) -> jax.Array:
    """Expected SARSA TD error under the ε-greedy policy:
    ``δ = r_t + discount_t ((1 − ε) max_b q_t[b] + ε mean_b q_t[b]) − q_tm1[a_tm1]``.

    Args:
      q_tm1, a_tm1, r_t, discount_t, q_t: as :func:`sarsa_td`.
      epsilon_t: the exploration rate of the step (a random action is uniform over the
        ``A`` actions, the greedy one takes the rest).

    Returns:
      Scalar TD error (dtype of ``q_tm1``).

    References:
      Sutton & Barto (2018), Sec. 6.6 (Expected Sarsa); van Seijen et al. (2009).
    """
    chex.assert_rank([q_tm1, a_tm1, r_t, discount_t, q_t], [1, 0, 0, 0, 1])
    chex.assert_type(a_tm1, int)
    eps = jnp.asarray(epsilon_t, q_t.dtype)
    v_t = (1 - eps) * jnp.max(q_t) + eps * jnp.mean(q_t)
    return r_t + _bootstrap(discount_t, v_t) - q_tm1[a_tm1]


class Algorithm(NamedTuple):
    """One tabular algorithm: its TD error and its trace rule.

    Attributes:
      td: ``td(q_tm1 [A], a_tm1, r_t, discount_t, q_t [A], a_t, epsilon_t) -> δ``.
      trace_decay: ``trace_decay(q_t [A], a_t, γλ) -> factor`` the traces are multiplied by
        after the update (``γλ``; Watkins's Q(λ) cuts them to 0 after an exploratory
        action).
    """

    td: Callable[..., jax.Array]
    trace_decay: Callable[..., jax.Array]


def _keep_traces(q_t, a_t, gl):
    """Traces decay by ``γλ`` (SARSA(λ), expected SARSA(λ))."""
    return gl


def _watkins_cut(q_t, a_t, gl):
    """Watkins's cut: traces go to 0 when ``a_t`` is exploratory (``q_t[a_t] < max q_t``)."""
    return jnp.where(q_t[a_t] >= jnp.max(q_t), gl, jnp.zeros_like(gl))


#: Algorithm name → its TD function and trace rule (a new algorithm is one entry here).
ALGORITHM_TABLE: dict[str, Algorithm] = {
    "sarsa": Algorithm(
        lambda q0, a0, r, d, q1, a1, eps: sarsa_td(q0, a0, r, d, q1, a1), _keep_traces
    ),
    "watkins_q": Algorithm(
        lambda q0, a0, r, d, q1, a1, eps: q_lambda_td(q0, a0, r, d, q1), _watkins_cut
    ),
    "expected_sarsa": Algorithm(
        lambda q0, a0, r, d, q1, a1, eps: expected_sarsa_td(q0, a0, r, d, q1, eps), _keep_traces
    ),
}
ALGORITHMS = tuple(ALGORITHM_TABLE)
_CHOICES["algorithm"] = ALGORITHMS


def _dense_update(cfg, trace, q, s, a, step, decay, active):
    """Trace bump at ``(s, a)``, ``Q += step e``, decay (the dense table, every pair)."""
    dt = cfg.jnp_dtype
    e = trace.e
    if cfg.trace == "accumulating":
        e = e.at[s, a].add(active.astype(dt))
    else:
        e = e.at[s, a].set(jnp.where(active, jnp.ones((), dt), e[s, a]))
    q = q + step * e
    e = e * jnp.where(active, decay, jnp.ones((), dt))
    return q, DenseTrace(e)


def _sparse_update(cfg, trace, q, s, a, step, decay, active):
    """The same on the ring buffer of the last ``K`` visited pairs."""
    dt = cfg.jnp_dtype
    K = trace.e.shape[0]
    be = trace.e
    if cfg.trace == "replacing":
        be = jnp.where((trace.s == s) & (trace.a == a), jnp.zeros((), dt), be)
    bs = trace.s.at[trace.ptr].set(s)
    ba = trace.a.at[trace.ptr].set(a)
    be = be.at[trace.ptr].set(jnp.ones((), dt))
    q = q.at[bs, ba].add(step * be)
    be = be * decay
    return q, SparseTrace(
        s=jnp.where(active, bs, trace.s),
        a=jnp.where(active, ba, trace.a),
        e=jnp.where(active, be, trace.e),
        ptr=jnp.where(active, (trace.ptr + 1) % K, trace.ptr).astype(jnp.int32),
    )


#: Trace implementation (``LearnerConfig.impl``) → its update ``(cfg, trace, q, s, a, step,
#: decay, active) -> (q, trace)`` (each applies the accumulating or replacing rule).
TRACE_UPDATES: dict[str, Callable] = {"dense": _dense_update, "sparse": _sparse_update}


def _advance(cfg, state, q, trace, active, end, s2, a2, r, a0, start):
    """Position, episode counters and curves after the step (frozen while inactive)."""
    dt = cfg.jnp_dtype
    t1 = state.t + 1
    ret = state.ret + r
    idx = jnp.minimum(state.ep, cfg.episodes - 1)
    write = active & end
    steps = state.steps.at[idx].set(jnp.where(write, t1, state.steps[idx]))
    returns = state.returns.at[idx].set(jnp.where(write, ret, state.returns[idx]))
    keep = ~active
    new_s = jnp.where(end, start, s2)
    new_a = jnp.where(end, a0, a2)
    return LearnerState(
        q=q,
        trace=trace,
        s=jnp.where(keep, state.s, new_s).astype(jnp.int32),
        a=jnp.where(keep, state.a, new_a).astype(jnp.int32),
        t=jnp.where(keep, state.t, jnp.where(end, 0, t1)).astype(jnp.int32),
        ep=(state.ep + write.astype(jnp.int32)).astype(jnp.int32),
        ret=jnp.where(keep, state.ret, jnp.where(end, jnp.zeros((), dt), ret)),
        steps=steps,
        returns=returns,
    )


def learner_step(
    cfg: LearnerConfig,
    state: LearnerState,
    key: jax.Array,
    mdp: GridMDP,
    task: TaskArrays,
    start: jax.typing.ArrayLike,
    ep_end: jax.typing.ArrayLike,
) -> LearnerState:
    """One environment step + learning update of one learner (no-op once ``ep >= ep_end``).

    Composes :func:`jaxlrl.rl.env_step`, :func:`sarsa_td` (or :func:`q_lambda_td`) and the
    trace update (dense table or sparse ring buffer), as in the module docstring.

    Args:
      cfg: learner settings.
      state: the learner (``q [S, A]``; see :class:`LearnerState`).
      key: the learner's typed key.
      mdp: the grid MDP (``next_state [S, A]`` int32 is read).
      task: one task (``[S]`` fields, rewards in ``cfg.dtype``).
      start: int32 start state.
      ep_end: the learner is active while ``state.ep < ep_end``.

    Returns:
      The updated learner.

    References:
      The paper's Figure 1; Sutton & Barto (1998) Figs. 7.11, 7.14.
    """
    chex.assert_rank([state.q, task.reward], [2, 1])
    dt = cfg.jnp_dtype
    gamma, gl = jnp.asarray(cfg.gamma, dt), jnp.asarray(cfg.gamma * cfg.lam, dt)
    q, s, a = state.q, state.s, state.a
    active = state.ep < ep_end
    s2, r, term = env_step(mdp, task, s, a)
    r = r.astype(dt)
    end = term | (state.t + 1 >= cfg.max_steps)
    words = draw_words(key, state.ep * cfg.max_steps + state.t + 1, cfg.rng)
    row2 = q[s2]
    eps = epsilon_at(cfg, state.ep)
    a2 = egreedy(row2, words[0], eps)
    discount = jnp.where(term, jnp.zeros((), dt), gamma)
    algo = ALGORITHM_TABLE[cfg.algorithm]
    delta = algo.td(q[s], a, r, discount, row2, a2, eps)
    decay = algo.trace_decay(row2, a2, gl)
    delta = jnp.where(active, delta, jnp.zeros((), dt))
    decay = jnp.where(end, jnp.zeros((), dt), decay)
    update = TRACE_UPDATES[cfg.impl]
    q, trace = update(cfg, state.trace, q, s, a, jnp.asarray(cfg.alpha, dt) * delta, decay, active)
    a0 = egreedy(q[start], words[1], epsilon_at(cfg, state.ep + end.astype(jnp.int32)))
    return _advance(cfg, state, q, trace, active, end, s2, a2, r, a0, start)
