"""Learners against an independent NumPy implementation of the paper's Figure 1."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jaxlrl import rl
from jaxlrl.errors import JaxlrlError
from jaxlrl.rl import (
    Box,
    LearnerConfig,
    RewardConfig,
    Task,
    compile_task,
    draw_words,
    make_grid_mdp,
    make_keys,
    make_task_arrays,
    run_batch,
    stack_tasks,
)

NX, NY = 5, 4


def _toy_mdp(variance=None):
    ix, iy = np.meshgrid(np.arange(NX), np.arange(NY), indexing="ij")
    var = (0.05 + 0.3 * ((ix - 2.0) ** 2 + (iy - 1.5) ** 2)).reshape(-1)
    eff = np.stack([ix, iy, 0 * ix], -1).reshape(-1, 3).astype(float)
    return make_grid_mdp((NX, NY), var if variance is None else variance, eff)


@pytest.fixture(scope="module")
def toy():
    mdp = _toy_mdp()
    task = Task(
        "corner",
        Box((3.5, 2.5, -1), (4.5, 3.5, 1)),
        obstacles=(Box((1.5, 0.5, -1), (2.5, 1.5, 1)),),
    )
    ta = compile_task(mdp, task, RewardConfig(step_reward=-0.05, target_reward=5.0))
    return mdp, ta


def _egreedy_np(q_row, w, eps):
    A = q_row.shape[0]
    a_rand = int(w) % A
    u = np.float32(int(w) >> 8) * np.float32(2.0**-24)
    if u < np.float32(eps):
        return a_rand
    order = [(a_rand + i) % A for i in range(A)]
    return order[int(np.argmax([q_row[o] for o in order]))]


def figure1_numpy(next_state, reward, terminal, start, cfg, words):
    """SARSA(λ) (Figure 1) / Watkins Q(λ) with dense traces, given the per-step draws.

    ``words[c]`` are the two uint32 draws of step counter ``c`` (see ``draw_words``).
    """
    S, A = next_state.shape
    Q = np.full((S, A), cfg.q_init)
    steps, returns = [], []
    a = _egreedy_np(Q[start], words[0][1], cfg.epsilon)
    for ep in range(cfg.episodes):
        e = np.zeros((S, A))  # traces cleared every episode
        s, ret = start, 0.0
        for t in range(cfg.max_steps):
            w = words[ep * cfg.max_steps + t + 1]
            s2 = next_state[s, a]  # take a, observe r, s'
            r = reward[s2]
            a2 = _egreedy_np(Q[s2], w[0], cfg.epsilon)  # choose a' from s' (ε-greedy)
            row2 = Q[s2].copy()
            if terminal[s2]:
                delta = r - Q[s, a]
            elif cfg.algorithm == "sarsa":
                delta = r + cfg.gamma * Q[s2, a2] - Q[s, a]
            elif cfg.algorithm == "expected_sarsa":
                v = (1 - cfg.epsilon) * row2.max() + cfg.epsilon * row2.mean()
                delta = r + cfg.gamma * v - Q[s, a]
            else:
                delta = r + cfg.gamma * row2.max() - Q[s, a]
            if cfg.trace == "accumulating":
                e[s, a] += 1.0
            else:
                e[s, a] = 1.0
            for si in range(S):  # for all s, a
                for ai in range(A):
                    Q[si, ai] += cfg.alpha * delta * e[si, ai]
                    if cfg.algorithm == "watkins_q" and row2[a2] < row2.max():
                        e[si, ai] = 0.0
                    else:
                        e[si, ai] *= cfg.gamma * cfg.lam
            ret += r
            s, a = s2, a2
            if terminal[s2] or t + 1 == cfg.max_steps:
                steps.append(t + 1)
                returns.append(ret)
                a = _egreedy_np(Q[start], w[1], cfg.epsilon)
                break
    return Q, np.array(steps), np.array(returns)


def _words(seed, cfg):
    key = make_keys([seed])[0]
    import jax

    counters = np.arange(cfg.episodes * cfg.max_steps + 1)
    return np.asarray(jax.vmap(lambda c: draw_words(key, c, cfg.rng))(counters))


@pytest.mark.parametrize(
    "algorithm,trace,q_init",
    [
        ("sarsa", "accumulating", 0.0),
        ("sarsa", "replacing", 0.0),
        ("watkins_q", "accumulating", 0.0),
        ("expected_sarsa", "replacing", 0.0),
        ("sarsa", "accumulating", 5.0),  # optimistic initial values (the planner's default)
    ],
)
def test_matches_numpy_figure1(toy, algorithm, trace, q_init):
    mdp, ta = toy
    cfg = LearnerConfig(
        algorithm=algorithm,
        trace=trace,
        q_init=q_init,
        impl="dense",
        alpha=0.4,
        epsilon=0.2,
        episodes=12,
        max_steps=25,
        dtype="float64",
        eval_every=4,
    )
    start, seed = 0, 7
    res = run_batch(mdp, stack_tasks([ta]), [start], [seed], cfg)
    q_ref, steps_ref, ret_ref = figure1_numpy(
        np.asarray(mdp.next_state),
        np.asarray(ta.reward),
        np.asarray(ta.terminal),
        start,
        cfg,
        _words(seed, cfg),
    )
    np.testing.assert_array_equal(res.steps[0], steps_ref)
    np.testing.assert_allclose(res.returns[0], ret_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.q[0], q_ref, rtol=0, atol=1e-12)
    assert np.abs(q_ref).max() > 0.1  # the reference actually learned something


@pytest.mark.parametrize(
    "algorithm,trace,q_init",
    [("sarsa", "replacing", 0.0), ("watkins_q", "replacing", 0.0), ("sarsa", "accumulating", 5.0)],
)
def test_sparse_equals_dense(toy, algorithm, trace, q_init):
    mdp, ta = toy
    base = {
        "algorithm": algorithm,
        "trace": trace,
        "q_init": q_init,
        "alpha": 0.4,
        "epsilon": 0.2,
        "episodes": 12,
        "max_steps": 25,
        "dtype": "float64",
        "eval_every": 4,
    }
    dense = run_batch(mdp, stack_tasks([ta]), [0], [3, 4], LearnerConfig(impl="dense", **base))
    # K = max_steps: nothing is truncated, so sparse must equal dense up to rounding
    full = run_batch(
        mdp, stack_tasks([ta]), [0], [3, 4], LearnerConfig(impl="sparse", trace_len=25, **base)
    )
    np.testing.assert_allclose(full.q, dense.q, atol=1e-12)
    np.testing.assert_array_equal(full.steps, dense.steps)


def test_sparse_truncation_close_to_dense(toy):
    """Default K from the tolerance: pairs older than K steps (trace < tol) are dropped."""
    mdp, ta = toy
    base = {
        "alpha": 0.4,
        "epsilon": 0.2,
        "episodes": 12,
        "dtype": "float64",
        "eval_every": 4,
        "max_steps": 100,
        "trace_tol": 1e-3,
    }
    dense = run_batch(mdp, stack_tasks([ta]), [0], [3, 4], LearnerConfig(impl="dense", **base))
    cfg = LearnerConfig(impl="sparse", **base)
    assert cfg.sparse_len == 45
    trunc = run_batch(mdp, stack_tasks([ta]), [0], [3, 4], cfg)
    assert dense.steps.max() > cfg.sparse_len  # some episodes are long enough to truncate
    np.testing.assert_array_equal(trunc.steps, dense.steps)
    # dropped trace mass per step <= alpha |delta| tol / (1 - γλ) ≈ 0.4 * 5 * 7e-3
    np.testing.assert_allclose(trunc.q, dense.q, atol=1.5e-2)
    assert not np.allclose(trunc.q, dense.q, atol=1e-12, rtol=0)  # truncation did happen


def test_sparse_len_formula():
    cfg = LearnerConfig(gamma=0.9, lam=0.95, trace_tol=10**-4.5, max_steps=1000)
    assert cfg.sparse_len == int(np.ceil(np.log(10**-4.5) / np.log(0.855)))
    assert 0.855**cfg.sparse_len <= 10**-4.5 < 0.855 ** (cfg.sparse_len - 1)
    assert LearnerConfig(lam=1.0, gamma=1.0, max_steps=50).sparse_len == 50
    assert LearnerConfig(lam=0.0).sparse_len == 1


@pytest.mark.parametrize(
    "field,value",
    [
        ("alpha", 0.0),
        ("alpha", 1.5),
        ("lam", -0.1),
        ("lam", 1.1),
        ("gamma", 2.0),
        ("epsilon", -1.0),
        ("episodes", 0),
        ("algorithm", "td"),
        ("trace", "dutch"),
        ("impl", "gpu"),
        ("alpha", float("nan")),
        ("q_init", float("nan")),
        ("q_init", float("inf")),
        ("q_init", "high"),
    ],
)
def test_config_errors(field, value):
    with pytest.raises(JaxlrlError) as err:
        LearnerConfig(**{field: value})
    assert err.value.field == field


def test_box_and_task_errors():
    with pytest.raises(JaxlrlError, match="min > max along x"):
        Box((2, 12, 18), (-2, 15, 23))
    with pytest.raises(JaxlrlError) as err:
        Box((0, 0), (1, 1, 1))
    assert err.value.field == "lo"
    with pytest.raises(JaxlrlError):
        Box((0, 0, float("nan")), (1, 1, 1))
    with pytest.raises(JaxlrlError) as err:
        Task("t", Box((0, 0, 0), (1, 1, 1)), effector="nose")
    assert err.value.field == "effector"
    with pytest.raises(JaxlrlError):
        Task("", Box((0, 0, 0), (1, 1, 1)))


def test_unreachable_target_box_reported():
    mdp = _toy_mdp()
    task = Task("far", Box((-2, 12, 18), (2, 15, 23)))
    with pytest.raises(JaxlrlError, match=r"'far'.*reaches x \[0, 4\]") as err:
        compile_task(mdp, task)
    assert err.value.field == "target"


def test_target_walled_off_reported():
    mdp = _toy_mdp()
    # obstacle column ix = 2 cuts the grid in two; target on the far side from start 0
    task = Task(
        "walled", Box((3.5, -1, -1), (4.5, 9, 1)), obstacles=(Box((1.5, -1, -1), (2.5, 9, 1)),)
    )
    ta = compile_task(mdp, task)
    with pytest.raises(JaxlrlError, match="no target state is reachable"):
        run_batch(mdp, stack_tasks([ta]), [0], [0], LearnerConfig(episodes=2, eval_every=1))


def test_nan_rewards_rejected():
    S = NX * NY
    reward = np.zeros(S)
    reward[3] = np.nan
    with pytest.raises(JaxlrlError, match="NaN") as err:
        make_task_arrays(reward, np.arange(S) == S - 1)
    assert err.value.field == "reward"
    var = np.ones(S)
    var[5] = np.nan
    with pytest.raises(JaxlrlError, match="non-finite") as err:
        _toy_mdp(variance=var)
    assert err.value.field == "variance"
    mdp = _toy_mdp()
    good = make_task_arrays(np.zeros(S), np.arange(S) == S - 1)
    bad = good._replace(reward=np.where(np.arange(S) == 2, np.nan, 0.0))
    with pytest.raises(JaxlrlError, match="NaN"):
        run_batch(mdp, stack_tasks([bad]), [0], [0], LearnerConfig(episodes=2, eval_every=1))


def test_bad_start_rejected(toy):
    mdp, ta = toy
    cfg = LearnerConfig(episodes=2, eval_every=1)
    with pytest.raises(JaxlrlError) as err:
        run_batch(mdp, stack_tasks([ta]), [NX * NY], [0], cfg)
    assert err.value.field == "start"
    target_state = int(np.flatnonzero(ta.target)[0])
    with pytest.raises(JaxlrlError, match="terminal"):
        run_batch(mdp, stack_tasks([ta]), [target_state], [0], cfg)


# --- the TD functions and the environment step, against hand-computed values --------------

TD_CASES = [  # q_tm1, a_tm1, r_t, discount_t, q_t, a_t, sarsa δ, Q(λ) δ
    ([1.0, 2.0, 3.0], 1, 0.5, 0.9, [4.0, -1.0, 0.0], 0, 0.5 + 0.9 * 4.0 - 2.0, 0.5 + 3.6 - 2.0),
    ([1.0, 2.0, 3.0], 2, -1.0, 0.9, [4.0, -1.0, 0.0], 1, -1.0 - 0.9 - 3.0, -1.0 + 3.6 - 3.0),
    ([0.0, 0.0], 0, 5.0, 0.0, [7.0, 9.0], 1, 5.0, 5.0),  # terminal: q_t ignored
    ([0.0, 0.0], 0, 5.0, 0.0, [np.inf, np.nan], 1, 5.0, 5.0),  # even when not finite
]


@pytest.mark.parametrize("jit", [False, True])
@pytest.mark.parametrize("case", TD_CASES)
def test_td_errors_hand_computed(case, jit):
    import jax
    import jax.numpy as jnp

    from jaxlrl.rl import q_lambda_td, sarsa_td

    q_tm1, a_tm1, r_t, d_t, q_t, a_t, want_sarsa, want_q = case
    args = (
        jnp.asarray(q_tm1),
        jnp.int32(a_tm1),
        jnp.float64(r_t),
        jnp.float64(d_t),
        jnp.asarray(q_t),
    )
    sarsa = jax.jit(sarsa_td) if jit else sarsa_td
    qlam = jax.jit(q_lambda_td) if jit else q_lambda_td
    assert float(sarsa(*args, jnp.int32(a_t))) == pytest.approx(want_sarsa, abs=1e-12)
    assert float(qlam(*args)) == pytest.approx(want_q, abs=1e-12)


def test_td_error_batched_equals_loop():
    import jax
    import jax.numpy as jnp

    from jaxlrl.rl import sarsa_td

    rng = np.random.default_rng(0)
    q_tm1, q_t = rng.normal(size=(2, 6, 4))
    a_tm1, a_t = rng.integers(0, 4, size=(2, 6))
    r, d = rng.normal(size=6), np.where(rng.random(6) < 0.3, 0.0, 0.9)
    got = jax.vmap(sarsa_td)(
        jnp.asarray(q_tm1),
        jnp.asarray(a_tm1, jnp.int32),
        jnp.asarray(r),
        jnp.asarray(d),
        jnp.asarray(q_t),
        jnp.asarray(a_t, jnp.int32),
    )
    want = [r[i] + d[i] * q_t[i, a_t[i]] - q_tm1[i, a_tm1[i]] for i in range(6)]
    np.testing.assert_allclose(np.asarray(got), want, rtol=0, atol=1e-12)


def test_td_error_rank_checked():
    import jax.numpy as jnp

    from jaxlrl.rl import sarsa_td

    with pytest.raises(AssertionError):
        sarsa_td(jnp.zeros((2, 3)), 0, 0.0, 0.9, jnp.zeros(3), 0)


def test_env_step_hand_computed():
    import jax

    from jaxlrl.rl import env_step

    mdp = _toy_mdp()
    S = NX * NY
    reward = np.arange(S, dtype=float)
    blocked = np.zeros(S, bool)
    blocked[1 * NY + 1] = True  # (1, 1)
    terminal = np.zeros(S, bool)
    terminal[2 * NY + 0] = True  # (2, 0)
    task = make_task_arrays(reward, terminal, blocked=blocked, penalty=np.where(blocked, -3.0, 0.0))
    step = jax.jit(env_step)
    # (0, 0) --(+1, +1)--> (1, 1) is blocked: stay, pay reward[s] + penalty
    s2, r, done = step(mdp, task, 0, 7)
    assert (int(s2), float(r), bool(done)) == (0, reward[0] - 3.0, False)
    # (1, 0) --(+1, 0)--> (2, 0) terminal, pays reward of the state entered
    s2, r, done = env_step(mdp, task, 1 * NY + 0, 6)
    assert (int(s2), float(r), bool(done)) == (2 * NY, reward[2 * NY], True)
    # off the grid: stay, pay the state's own reward
    s2, r, done = env_step(mdp, task, 0, 0)
    assert (int(s2), float(r), bool(done)) == (0, reward[0], False)


# --- configs from/to dicts -----------------------------------------------------------------


@pytest.mark.parametrize("cls", [LearnerConfig, RewardConfig])
def test_config_dict_roundtrip_and_unknown_keys(cls):
    cfg = cls()
    assert cls.from_dict(cfg.to_dict()) == cfg
    assert cls.from_dict({}) == cfg
    with pytest.raises(JaxlrlError, match="bogus") as err:
        cls.from_dict({**cfg.to_dict(), "bogus": 1, "zzz": 2}, file="tasks.toml")
    assert "zzz" in err.value.message and err.value.file == "tasks.toml"
    with pytest.raises(JaxlrlError):
        cls.from_dict([("a", 1)])


def test_learner_from_dict_validates_values():
    assert LearnerConfig.from_dict({"episodes": 7, "lam": 0.5}).episodes == 7
    with pytest.raises(JaxlrlError) as err:
        LearnerConfig.from_dict({"alpha": 2.0})
    assert err.value.field == "alpha"


def test_vec3_and_effector_names():
    from jaxlrl.rl import EFFECTOR_NAMES, vec3

    assert EFFECTOR_NAMES == ("left_fist", "right_fist")
    assert vec3([1, 2, 3], "lo") == (1.0, 2.0, 3.0)
    assert vec3(np.array([1.5, 2, 3]), "lo") == (1.5, 2.0, 3.0)
    with pytest.raises(JaxlrlError) as err:
        vec3([1, 2], "target.min", file="t.toml")
    assert err.value.field == "target.min" and err.value.file == "t.toml"
    with pytest.raises(JaxlrlError, match="finite") as err:
        vec3([1, float("nan"), 3], "lo")
    assert err.value.field == "lo[1]"
    for bad in ("123", [1, True, 3], [1, "2", 3], {"x": 1}):
        with pytest.raises(JaxlrlError):
            vec3(bad, "lo")


# --- the latent-grid MDP as the planning pipeline builds it --------------------------------


def test_mdp_from_latent_grid_matches_plan_construction():
    from types import SimpleNamespace

    from jaxlrl.rl import mdp_from_latent_grid, nearest_state

    rng = np.random.default_rng(1)
    gx, gy = np.linspace(-1, 1, 4), np.linspace(0, 2, 3)
    S, J = 12, 6
    pts = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)
    grid = SimpleNamespace(
        axes=(gx, gy),
        points=pts,
        variance=rng.random(S),
        joints=rng.normal(size=(S, J, 3)),
        fist=rng.normal(size=(S, 3)),
    )
    arm, eff = [1, 2], 3
    got = mdp_from_latent_grid(grid, arm, effector_joint_index=eff)
    # what jaxlrl.plan.prepare_tasks builds by hand
    want = make_grid_mdp(
        (4, 3), np.asarray(grid.variance), grid.joints[:, eff], grid.joints[:, arm], points=pts
    )
    for name in want._fields:
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    np.testing.assert_array_equal(mdp_from_latent_grid(grid).effector, grid.fist)
    with pytest.raises(JaxlrlError):
        mdp_from_latent_grid(grid, [J])
    with pytest.raises(JaxlrlError):
        mdp_from_latent_grid(grid, arm, effector_joint_index=J)
    # nearest_state: the plan's formula (argmin of squared distance, first on ties)
    for x in rng.normal(size=(5, 2)):
        assert nearest_state(got, x) == int(np.argmin(((pts - x) ** 2).sum(-1)))


def test_epsilon_schedule_by_hand():
    const = rl.LearnerConfig()
    assert rl.epsilon_at(const, jnp.asarray(7)) == const.epsilon  # constant: a Python float
    cfg = rl.LearnerConfig(epsilon=0.5, epsilon_decay=0.9, epsilon_min=0.05)
    got = [float(rl.epsilon_at(cfg, jnp.asarray(e))) for e in (0, 1, 2, 30)]
    np.testing.assert_allclose(got, [0.5, 0.45, 0.405, 0.05], rtol=1e-6)
    for bad in ({"epsilon_decay": 0.0}, {"epsilon_decay": 1.5}, {"epsilon_min": 0.2}):
        with pytest.raises(JaxlrlError) as err:
            rl.LearnerConfig(epsilon=0.1, **bad)
        assert err.value.field in bad


def test_decaying_epsilon_explores_less_late():
    """With ε decaying to 0 the last episodes are greedy: their lengths equal the greedy path's."""
    mdp = rl.make_grid_mdp((6, 1), np.zeros(6), np.arange(6.0)[:, None] * np.ones((1, 3)))
    task = rl.make_task_arrays(np.r_[np.full(5, -0.1), 1.0], np.r_[np.zeros(5, bool), True])
    cfg = rl.LearnerConfig(epsilon=1.0, epsilon_decay=0.8, episodes=60, max_steps=50)
    res = rl.run_batch(mdp, rl.stack_tasks([task]), [0], [0, 1, 2], cfg)
    steps = np.asarray(res.steps)
    assert np.all(steps[:, -10:] == 5)  # straight to the target, no random moves left
    assert steps[:, :5].mean() > 5  # early episodes wander
