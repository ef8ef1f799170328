"""The planning pipeline end to end on a small grid: data → GPDM → grid → tasks → learners →
best trace → poses → FK, plus run writing/restoring and the paper-task definitions."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from jaxlrl import motion, rl
from jaxlrl import pipeline as P
from jaxlrl.errors import JaxlrlError
from jaxlrl.pipeline.config import (
    CONFIDENT_QUANTILE,
    PLAN_LEARNER_DEFAULTS,
    PLAN_REWARD_DEFAULTS,
    learner_config,
    reward_config,
)
from jaxlrl.pipeline.coords import PAPER_READING, to_reading
from jaxlrl.pipeline.fitting import save_model
from jaxlrl.pipeline.metrics import (
    joint_step,
    novelty,
    path_return,
    path_smoothness,
    pose_steps,
    terminal_novelty,
)
from jaxlrl.pipeline.plan import STATUSES, prepare_tasks, resolve_start, task_mdp
from jaxlrl.pipeline.punch import plan_punches, write_exports
from jaxlrl.pipeline.runs import write_run
from jaxlrl.pipeline.space import confidence_reference
from jaxlrl.pipeline.taskfile import parse_task_dict


@pytest.fixture(scope="module")
def small():
    cfg = P.PlanConfig(
        data_variations=2,
        fit_iters=8,
        grid_shape=(16, 12),
        max_move_step=None,  # a coarse grid: moves span many frame steps (tested apart)
        seeds=3,
        learner={"episodes": 120, "max_steps": 60},
    )
    ds = P.load_dataset(cfg)
    model, info = P.fit_latent(ds, cfg)
    grid = P.build_grid(model, ds, cfg)
    return cfg, ds, model, grid


def _box_around(grid, state, half=0.6):
    f = np.asarray(grid.fist)[state]
    return {"min": list(f - half), "max": list(f + half)}


def _tasks(grid, start):
    """A target around the fist of the grid state farthest (in fist z) from the start."""
    fist = np.asarray(grid.fist)
    far = int(np.argmax(fist[:, 2] - 10 * (np.asarray(grid.variance) > np.median(grid.variance))))
    return parse_task_dict(
        {
            "frame": "ground",  # boxes around grid fists: the data's own frame and units
            "units": "data",
            "task": [
                {"name": "reach", "target": _box_around(grid, far)},
                {
                    "name": "blocked",
                    "target": _box_around(grid, far),
                    "obstacles": [_box_around(grid, far, 0.1)],
                },
            ],
        },
        file="<test>",
    )


def test_pipeline_end_to_end(small, tmp_path):
    cfg, ds, model, grid = small
    start = resolve_start("guard", model, ds, rl.mdp_from_latent_grid(grid))
    tf = _tasks(grid, start)
    res = P.plan(model, ds, grid, tf, cfg)
    B = len(tf.tasks) * cfg.seeds
    assert res.batch.q.shape == (B, 16 * 12, 8)
    assert res.batch.steps.shape == (B, 120)
    o = res.outcomes[0]
    # the best path starts at the guard state, follows grid moves and its poses are the
    # grid's mean poses, whose FK is what is returned
    assert o.path[0] == res.start_states[0] == start
    coords = np.stack(np.unravel_index(o.path, (16, 12)), -1)
    assert np.all(np.abs(np.diff(coords, axis=0)) <= 1)
    np.testing.assert_allclose(o.poses, np.asarray(grid.mean_pose)[o.path])
    np.testing.assert_allclose(o.joints, motion.fk_numpy(ds.skeleton, o.poses), atol=1e-9)
    if o.success:
        fist = o.joints[-1, motion.effector_index(ds.skeleton)]
        box = tf.tasks[0].target
        assert np.all(fist >= np.array(box.lo) - 1e-9) and np.all(fist <= np.array(box.hi) + 1e-9)
    assert 0.0 <= o.success_rate <= 1.0
    assert res.outcomes[0].success_rate > 0, "the reachable task was never solved"
    s = res.summary()
    assert [r["name"] for r in s["tasks"]] == ["reach", "blocked"]
    for r in s["tasks"]:
        assert set(r) >= {
            "name",
            "success_rate",
            "episodes_to_converge",
            "path_length",
            "terminal_is_new",
        }
    # write the run, restore it, and get the same outcomes back
    run = P.RunDir.create(tmp_path / "run", default_name="run")
    out = run.path
    save_model(run, model, cfg.fit_config(), ds)
    run.write_config(cfg, tf)
    summary = write_run(run, ds, model, grid, res, cfg=cfg, animate=False)
    run.write_summary(summary)
    assert json.loads((out / "summary.json").read_text())["tasks"] == summary["tasks"]
    with pytest.raises(JaxlrlError, match="already written"):
        run.write_summary(summary)
    for name in ("fig5", "fig6", "fig7"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 10_000
    punches = plan_punches(model, ds, res)
    for t, frames in zip(tf.tasks, punches):
        amc, bvh = out / "exports" / f"punch_{t.name}.amc", out / "exports" / f"punch_{t.name}.bvh"
        # AMC and BVH hold the same frames: the path resampled to the capture's speed
        np.testing.assert_allclose(motion.load_amc(amc, ds.skeleton), frames.poses, atol=1e-5)
        _, bposes, fps = motion.load_bvh(bvh)
        assert len(bposes) == len(frames.poses) and fps == pytest.approx(ds.fps)
    res2, ds2, model2, grid2 = P.load_run(out)
    np.testing.assert_array_equal(res2.batch.q, res.batch.q)
    np.testing.assert_array_equal(np.asarray(grid2.variance), np.asarray(grid.variance))
    for a, b in zip(res2.outcomes, res.outcomes):
        np.testing.assert_array_equal(a.path, b.path)
        assert a.success_rate == b.success_rate


def test_obstacle_changes_the_solution(small):
    """An obstacle on the free task's optimal path: the obstacle task's optimum still
    succeeds, on another path that touches no obstacle state; the learners' greedy paths
    never enter one."""
    cfg, ds, model, grid = small
    start = resolve_start("guard", model, ds, rl.mdp_from_latent_grid(grid))
    target = _tasks(grid, start).tasks[0]  # the reach task's target box, as _tasks puts it
    target = {"min": list(target.target.lo), "max": list(target.target.hi)}

    def task_file(*tasks):
        return parse_task_dict(
            {"frame": "ground", "units": "data", "task": list(tasks)}, file="<test>"
        )

    dp_cfg = dataclasses.replace(cfg, solver="dp")
    free_tf = task_file({"name": "free", "target": target})
    free_path = P.plan(model, ds, grid, free_tf, dp_cfg).outcomes[0].path
    arm = np.asarray(grid.joints)[:, list(motion.arm_indices(ds.skeleton, "left"))]
    fist = np.asarray(grid.fist)

    def touches(box, states):
        lo, hi = np.asarray(box["min"]), np.asarray(box["max"])
        return np.all((arm[states] >= lo) & (arm[states] <= hi), -1).any(-1)

    lo, hi = np.asarray(target["min"]), np.asarray(target["max"])
    keep = np.r_[start, np.flatnonzero(np.all((fist >= lo) & (fist <= hi), -1))]
    # the obstacle: a small box around the fist of a state halfway along the free optimum,
    # touching neither the start nor any target state
    mids = [int(m) for m in free_path[1:-1] if not touches(_box_around(grid, m, 0.3), keep).any()]
    assert mids, "the free optimum has no intermediate state to block"
    box = _box_around(grid, mids[len(mids) // 2], 0.3)
    tf = task_file(
        {"name": "free", "target": target},
        {"name": "blocked", "target": target, "obstacles": [box]},
    )
    free, blocked = P.plan(model, ds, grid, tf, dp_cfg).outcomes  # the exact optima
    assert free.success and blocked.success
    assert touches(box, free.path).any() and not touches(box, blocked.path[1:]).any()
    assert not np.array_equal(free.path, blocked.path)
    # the learners: no greedy path of the obstacle task enters an obstacle state
    free, blocked = P.plan(model, ds, grid, tf, cfg).outcomes
    assert free.success and not touches(box, blocked.path[1:]).any()


def test_a_fixed_budget_too_short_to_settle_says_so(small):
    """With 20 episodes the settle test (steady over 50 episodes) cannot apply: a task that
    is not settled says the budget is too short and how long it must be."""
    cfg, ds, model, grid = small
    start = resolve_start("guard", model, ds, rl.mdp_from_latent_grid(grid))
    short = dataclasses.replace(cfg, learner={"episodes": 20, "max_steps": 60})
    rows = P.plan(model, ds, grid, _tasks(grid, start), short).summary()["tasks"]
    late = [r for r in rows if r["status"] == "not_settled" and r["success_rate"] > 0]
    assert late, rows
    for r in late:
        assert "20 episodes are too few" in r["reason"] and "--episodes 60" in r["reason"]


def test_terminal_novelty_is_zero_on_training_frames(small):
    cfg, ds, model, grid = small
    assert terminal_novelty(ds.Y[5], ds) == pytest.approx(0.0, abs=1e-9)
    # a pose halfway between two distant frames is new
    mid = 0.5 * (ds.Y[0] + ds.Y[ds.seq_starts[-1] + 20])
    assert terminal_novelty(mid, ds) > 1.0


def test_unreachable_target_is_reported_and_the_others_planned(small):
    cfg, ds, model, grid = small
    start = resolve_start("guard", model, ds, rl.mdp_from_latent_grid(grid))
    reach = _tasks(grid, start).tasks[0]
    tf = parse_task_dict(
        {
            "frame": "ground",
            "units": "data",
            "task": [
                {"name": "moon", "target": {"min": [0, 500, 0], "max": [1, 501, 1]}},
                {
                    "name": "reach",
                    "target": {"min": list(reach.target.lo), "max": list(reach.target.hi)},
                },
            ],
        },
        file="tasks.toml",
    )
    res = P.plan(model, ds, grid, tf, cfg)  # no abort
    moon, ok = (o.summary() for o in res.outcomes)
    assert moon["status"] == "unreachable" and "target box" in moon["reason"]
    near = moon["nearest_reachable"]
    fist = np.asarray(res.mdp.effector)
    # the nearest reachable point is the grid fist closest to the box (distance in its units)
    box = rl.Box((0, 500, 0), (1, 501, 1))
    assert near["distance"] == pytest.approx(float(rl.box_distance(fist, box).min()), rel=1e-9)
    assert np.allclose(near["point"], fist[near["state"]])
    lo, hi = np.array(near["reachable_box"]["min"]), np.array(near["reachable_box"]["max"])
    assert np.allclose(hi - lo, [1, 1, 1]) and rl.Box(tuple(lo), tuple(hi)).contains(fist).any()
    assert ok["status"] in STATUSES and ok["status"] != "unreachable"
    assert "moon unreachable" in P.summary_table(res.summary())


def test_paper_tasks_and_offset_are_stated():
    tf = P.paper_task_file()
    assert [t.name for t in tf.tasks] == ["a", "b", "c", "d"]
    assert tf.tasks[0].target.lo == (-2.0, 12.0, 18.0) and tf.tasks[0].target.hi == (
        2.0,
        15.0,
        23.0,
    )
    assert tf.tasks[0].obstacles[0].hi == (0.0, 15.0, 23.0)
    d = P.demo_task_file()
    for a, b in zip(tf.tasks, d.tasks):  # the demo plans the paper's boxes as written
        assert a.target == b.target and a.obstacles == b.obstacles
    assert d.offset == (0.0, 0.0, 0.0)
    assert d.reading == PAPER_READING and d.reading.to_dict() == {
        "frame": "root",
        "units": "inch",
    }


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"data": "bvh"}, "data"),
        ({"model": "vae"}, "model"),
        ({"latent_dim": 3}, "latent_dim"),
        ({"grid_shape": (1, 5)}, "grid_shape"),
        ({"seeds": 0}, "seeds"),
        ({"data": "cmu"}, "asf/amc"),
        ({"grid_margin": -1.0}, "grid_margin"),
        ({"confidence_grid": (60, 1)}, "confidence_grid"),
        ({"confidence_grid": (60,)}, "confidence_grid"),
        ({"confidence_grid": (60.0, 48)}, "confidence_grid"),
        ({"confidence_grid": "60 48"}, "confidence_grid"),
    ],
)
def test_config_validation(kw, field):
    with pytest.raises(JaxlrlError) as err:
        P.PlanConfig(**kw)
    assert err.value.field == field


def test_config_json_round_trip():
    cfg = P.PlanConfig(seeds=4, learner={"episodes": 5}, grid_shape=(10, 8))
    assert isinstance(cfg.learner, rl.LearnerConfig) and isinstance(cfg.reward, rl.RewardConfig)
    # a dict is read as overrides of the planner's defaults (PLAN_LEARNER_DEFAULTS)
    want = {**PLAN_LEARNER_DEFAULTS, "episodes": 5, "budget": "fixed"}  # a stated count
    assert cfg.learner == rl.LearnerConfig(**want)
    assert cfg.reward == rl.RewardConfig(**PLAN_REWARD_DEFAULTS)
    assert P.PlanConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert cfg.confidence_grid is None  # the default: the reference on the planning grid
    ref = P.PlanConfig(grid_shape=(90, 72), confidence_grid=[60, 48])
    assert ref.confidence_grid == (60, 48) and ref.to_dict()["confidence_grid"] == [60, 48]
    assert P.PlanConfig.from_dict(json.loads(json.dumps(ref.to_dict()))) == ref
    with pytest.raises(JaxlrlError, match="seedz"):
        P.PlanConfig.from_dict({"seedz": 3})
    with pytest.raises(JaxlrlError, match="episodez") as err:
        P.PlanConfig.from_dict({"learner": {"episodez": 3}})
    assert err.value.field == "learner"
    with pytest.raises(JaxlrlError, match="weight") as err:
        P.PlanConfig.from_dict({"reward": {"weight": 3}})
    assert err.value.field == "reward"


def test_config_of_an_older_run_still_loads():
    """config.json written before the redesign: learner/reward as dicts of overrides."""
    old = {
        "data": "synthetic",
        "asf": None,
        "amc": [],
        "data_seed": 0,
        "data_variations": 3,
        "model": "gpdm",
        "latent_dim": 2,
        "fit_iters": 10,
        "fit_seed": 0,
        "grid_shape": [24, 20],
        "grid_margin": 0.1,
        "seeds": 3,
        "learner": {"episodes": 40},
        "reward": {},
    }
    cfg = P.PlanConfig.from_dict(old)
    assert cfg.learner == learner_config({"episodes": 40}) and cfg.learner.impl == "sparse"
    assert cfg.reward == reward_config({})  # overrides of the planner's current defaults
    assert cfg.confidence_grid is None  # no key: the reference on the planning grid


def test_config_line_cost_round_trip_and_older_full_reward():
    cfg = P.PlanConfig(reward={"line_cost": 0.25})
    d = json.loads(json.dumps(cfg.to_dict()))
    assert d["reward"]["line_cost"] == 0.25
    assert P.PlanConfig.from_dict(d) == cfg
    assert P.PlanConfig().reward.line_cost == PLAN_REWARD_DEFAULTS["line_cost"]
    # a reward written in full before line_cost existed planned without it, whatever the
    # current default (shown with a nonzero one)
    del d["reward"]["line_cost"]
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(PLAN_REWARD_DEFAULTS, "line_cost", 0.5)
        assert P.PlanConfig.from_dict(d).reward.line_cost == 0.0
        # overrides (an older run's partial table) still mean the current defaults
        d["reward"] = {"strike_cost": 0.03}
        assert P.PlanConfig.from_dict(d).reward.line_cost == 0.5
    with pytest.raises(JaxlrlError, match="line_cost"):
        P.PlanConfig(reward={"line_cost": -1.0})


def test_task_file_settings_override_the_config(small):
    cfg, ds, model, grid = small
    start = resolve_start("guard", model, ds, rl.mdp_from_latent_grid(grid))
    tf = _tasks(grid, start)
    tf = P.TaskFile(
        **{**tf.__dict__, "learner": {"max_steps": 30}, "reward": {"variance_weight": 2.0}}
    )
    prep = prepare_tasks(model, ds, grid, tf, cfg)
    want = {**PLAN_LEARNER_DEFAULTS, "episodes": 120, "budget": "fixed", "max_steps": 30}
    assert prep.learner_config == rl.LearnerConfig(**want)
    # the excess reward's reference is filled from the training data (the 95th percentile of
    # the grid variance at the training latents)
    np.testing.assert_array_equal(prep.data_variance, confidence_reference(grid, model.x))
    ref = np.quantile(prep.data_variance, CONFIDENT_QUANTILE)
    assert prep.reward_config == rl.RewardConfig(
        **{**PLAN_REWARD_DEFAULTS, "variance_weight": 2.0, "variance_ref": ref}
    )
    bad = P.TaskFile(**{**tf.__dict__, "learner": {"speed": 1}, "source": "t.toml"})
    with pytest.raises(JaxlrlError, match="speed") as err:
        prepare_tasks(model, ds, grid, bad, cfg)
    assert "t.toml" in str(err.value)


def test_paper_boxes_reach_confident_grid_states_with_no_offset(small):
    """Read as inches from the pelvis, every paper box holds grid states of the embedded
    data's GPDM (no offset), and the planner's MDP puts the fist there."""
    cfg, ds, model, grid = small
    tf = P.paper_task_file()
    eff = to_reading(
        np.asarray(grid.fist), np.asarray(grid.joints)[:, 0], tf.reading, ds.skeleton.length_unit
    )
    mdp = task_mdp(grid, ds.skeleton, "left_fist", tf.reading)
    np.testing.assert_allclose(np.asarray(mdp.effector), eff)
    for t in tf.tasks:
        assert t.target.contains(eff).sum() >= 1, t.name


def test_metrics_against_hand_values():
    J = np.zeros((4, 2, 3))
    J[1, :, 0] = 1.0  # step 1 (RMS over joints)
    J[2, :, 0] = 3.0  # step 2
    J[3, :, 0] = 3.0  # step 0
    np.testing.assert_allclose(pose_steps(J), [1.0, 2.0, 0.0])
    assert joint_step(J, np.array([0])) == pytest.approx(1.5)  # median of non-zero steps
    assert novelty(J[1] + [0.0, 0.0, 0.5], J, 0.5) == pytest.approx(1.0)
    s = path_smoothness(J, 2.0)
    assert s == {"mean_pose_step": pytest.approx(0.5), "max_pose_step": pytest.approx(1.0)}
    ta = rl.make_task_arrays(np.array([0.0, 1.0, 2.0, 10.0]), np.array([0, 0, 0, 1], bool))
    # entered states 1, 2, 3 with gamma 0.5: 1 + 0.5 * 2 + 0.25 * 10
    assert path_return(np.array([0, 1, 2, 3, -1]), 4, ta, 0.5) == pytest.approx(4.5)


def test_same_config_gives_identical_policies_and_exported_files(small, tmp_path):
    cfg, ds, model, grid = small
    start = resolve_start("guard", model, ds, rl.mdp_from_latent_grid(grid))
    tf = _tasks(grid, start)
    r1 = P.plan(model, ds, grid, tf, cfg)
    r2 = P.plan(model, ds, grid, tf, cfg)
    np.testing.assert_array_equal(r1.batch.q, r2.batch.q)
    np.testing.assert_array_equal(r1.batch.path, r2.batch.path)
    p1, p2 = plan_punches(model, ds, r1), plan_punches(model, ds, r2)
    f1 = write_exports(P.RunDir.create(tmp_path / "one", default_name="one"), ds, r1, p1)
    f2 = write_exports(P.RunDir.create(tmp_path / "two", default_name="two"), ds, r2, p2)
    for a, b in zip(f1, f2):
        assert Path(a).read_bytes() == Path(b).read_bytes()
    # the grid (latent model -> poses -> FK) is rebuilt bit-identically
    g2 = P.build_grid(model, ds, cfg)
    np.testing.assert_array_equal(np.asarray(g2.fist), np.asarray(grid.fist))


def test_confidence_reference_is_the_grid_variance_at_the_data_cells(small):
    cfg, ds, model, grid = small
    x = np.asarray(model.x)
    pts, var = np.asarray(grid.points), np.asarray(grid.variance)
    by_hand = sorted(var[int(np.argmin(((pts - xi) ** 2).sum(1)))] for xi in x)
    np.testing.assert_array_equal(confidence_reference(grid, x), by_hand)
    # a grid point itself is its own cell
    np.testing.assert_array_equal(confidence_reference(grid, pts[[5, 7]]), np.sort(var[[5, 7]]))
    for bad in (np.zeros((0, 2)), np.full((3, 2), np.nan), np.zeros(4)):
        with pytest.raises(JaxlrlError) as err:
            confidence_reference(grid, bad)
        assert err.value.field == "latents"


def test_reward_calibration_keeps_the_optimum_on_confident_states():
    """On a small hand-made grid, the planner's reward (the confidence penalty) makes the
    exact optimum take a confident detour that the graded variance term alone cuts through,
    and the learners with the planner's settings find that path within the bound."""
    # 9 x 5 grid; row iy = 2 is an unconfident band except for a confident gap at ix = 4
    # (8 moves round through it, against 4 straight through the band)
    nx, ny = 9, 5
    var = np.full((nx, ny), 1e-3)
    var[:, 2] = 2e-3  # just past the reference: the graded term alone costs little there
    var[4, 2] = 1e-3
    var[8, 0] = 5e-2  # the least confident state, far from both paths
    start = 0 * ny + 0  # state s = ix * ny + iy
    goal = 0 * ny + 4
    eff = np.zeros((nx * ny, 3))
    eff[goal] = (1.0, 1.0, 1.0)
    mdp = rl.make_grid_mdp((nx, ny), var.reshape(-1), eff)
    task = rl.Task(name="t", target=rl.Box((0.5, 0.5, 0.5), (1.5, 1.5, 1.5)))
    ref = 1e-3  # every state off the band is as confident as the data
    defaults = {**PLAN_REWARD_DEFAULTS, "variance_ref": ref}
    lc = learner_config()
    worst = {}
    for label, reward in (
        ("graded only", {**defaults, "confidence_penalty": 0.0}),
        ("planner", defaults),
    ):
        ta = rl.compile_task(mdp, task, rl.RewardConfig(**reward))
        opt = rl.value_iteration(mdp, rl.stack_tasks([ta]), lc.gamma)
        path, n, ok = rl.greedy_path(mdp, ta, np.asarray(opt.q)[0], start, 100)
        path = np.asarray(path)[: int(n)]
        assert bool(ok), label
        worst[label] = float(var.reshape(-1)[path].max())
    assert worst["graded only"] > ref  # the short cut through the band
    assert worst["planner"] <= ref  # the confident detour through the corridor
    ta = rl.compile_task(mdp, task, rl.RewardConfig(**defaults))
    batch = rl.run_batch(mdp, rl.stack_tasks([ta]), np.array([start]), np.arange(16), lc)
    ok = np.asarray(batch.success).astype(bool)
    assert ok.mean() == 1.0
    vs = var.reshape(-1)
    within = [
        vs[np.asarray(batch.path[b])[: int(batch.path_len[b])]].max() <= ref
        for b in np.flatnonzero(ok)
    ]
    assert np.mean(within) >= 0.9
    # and they settle early: the greedy return within 1 % of its final value by episode 100
    assert np.quantile(np.asarray(batch.converged_return_episode), 0.95) <= 100


def test_diverging_learners_are_reported_not_silent(small):
    """Learners whose updates overflow (optimistic Q near float32's limit, alpha = lam = 1)
    end with inf/NaN Q-tables: the summary counts them and plan warns."""
    cfg, ds, model, grid = small
    start = resolve_start("guard", model, ds, rl.mdp_from_latent_grid(grid))
    tf = _tasks(grid, start)
    bad = dataclasses.replace(
        cfg,
        learner=learner_config(
            {"alpha": 1.0, "lam": 1.0, "q_init_rule": "constant", "q_init": 3e38, "episodes": 20}
        ),
    )
    with pytest.warns(RuntimeWarning, match="overflowed to inf/NaN"):
        res = P.plan(model, ds, grid, tf, bad)
    rows = res.summary()["tasks"]
    assert max(r["diverged_fraction"] for r in rows) > 0
    q = np.asarray(res.batch.q)
    assert not np.isfinite(q).all()
    good = P.plan(model, ds, grid, tf, cfg)
    assert all(r["diverged_fraction"] == 0.0 for r in good.summary()["tasks"])


def test_the_datas_fk_is_computed_once_per_plan(small, monkeypatch):
    """The training data's FK (and frame step) is computed once per plan and carried by the
    result to the punches; handed in, it is not computed at all, and the numbers agree."""
    from jaxlrl.pipeline import metrics
    from jaxlrl.pipeline.metrics import data_kinematics

    cfg, ds, model, grid = small
    cfg = dataclasses.replace(cfg, solver="dp", max_move_step=50.0)  # the move limit reads it
    calls = []
    real = metrics.fk_numpy

    def counting(skeleton, Y):
        calls.append(np.shape(Y)[0])
        return real(skeleton, Y)

    monkeypatch.setattr(metrics, "fk_numpy", counting)
    tf = _tasks(grid, "guard")
    r1 = P.plan(model, ds, grid, tf, cfg)
    p1 = plan_punches(model, ds, r1)
    assert calls.count(ds.n_frames) == 1  # not once per consumer (limit, outcomes, punches)
    kin = data_kinematics(ds)
    calls.clear()
    r2 = P.plan(model, ds, grid, tf, cfg, kinematics=kin)
    p2 = plan_punches(model, ds, r2)
    assert calls.count(ds.n_frames) == 0 and r2.kinematics is kin
    assert r1.summary()["tasks"] == r2.summary()["tasks"]
    np.testing.assert_array_equal(p1[0].poses, p2[0].poses)
