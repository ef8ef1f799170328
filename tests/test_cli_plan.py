"""`jaxlrl demo`, `jaxlrl plan` and `jaxlrl render` end to end (small settings), resume,
no silent overwrite, and one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxlrl.cli import main

SMALL_DEMO = [
    "--variations",
    "3",
    "--fit-iters",
    "10",
    "--grid",
    "24",
    "20",
    "--max-move-step",  # a 24 x 20 grid on a 10-iteration fit: moves of many frame steps
    "none",
    "--seeds",
    "3",
    "--episodes",
    "40",
]


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "run"
    assert main(["demo", "--out", str(out), *SMALL_DEMO]) == 0
    return out


def test_demo_writes_everything(demo_run, capsys):
    s = json.loads((demo_run / "summary.json").read_text())
    assert [r["name"] for r in s["tasks"]] == ["a", "b", "c", "d"]
    for r in s["tasks"]:
        assert {
            "name",
            "success_rate",
            "episodes_to_converge",
            "path_length",
            "terminal_is_new",
        } <= set(r)
    assert s["wall_s"] > 0 and s["offset"] == [0.0, 0.0, 0.0]
    # the comparison fits ran beside the figures: their own time and the wait for them
    assert {"fit", "plan", "compare_fits", "compare_wait", "figures"} <= set(s["timings"])
    assert (s["frame"], s["units"]) == ("root", "inch")
    for r in s["tasks"]:  # the exact optimum beside every result
        assert np.isfinite(r["optimal_return"]) and 0 <= r["optimal_fraction"] <= 1
        # no ratio where the optimum does not pay (not worth reaching at these settings)
        assert (r["return_ratio"] is None) == (r["optimal_return"] <= 0)
        assert {
            "converged_episode",
            "return_ratio",
            "max_pose_step",
            "path_variance_quantile",
        } <= set(r)
    assert "a_differs_from_b" in s
    for f in (
        "figures/fig2_3.png",
        "figures/fig5.png",
        "figures/fig6.png",
        "figures/fig7.png",
        "report.html",
        "animations/punch_a.gif",
        "exports/punch_a.amc",
        "exports/punch_d.bvh",
        "config.json",
    ):
        assert (demo_run / f).stat().st_size > 0, f
    assert (demo_run / "animations/punch_a.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    for ck in ("model", "policy", "policies", "fit_state"):
        assert (demo_run / ck).is_dir(), ck


def test_existing_run_dir_is_not_overwritten(demo_run, capsys):
    before = (demo_run / "summary.json").read_text()
    assert main(["demo", "--out", str(demo_run), *SMALL_DEMO]) == 2
    err = capsys.readouterr().err
    assert "exists" in err and "--resume" in err and len(err.strip().splitlines()) == 1
    assert (demo_run / "summary.json").read_text() == before


def test_demo_resume_of_a_finished_run_gives_same_policy(demo_run):
    from jaxlrl import rl

    q0 = rl.load_policy(demo_run / "policy")[0].q
    (demo_run / "summary.json").unlink()
    assert main(["demo", "--out", str(demo_run), "--resume", "--no-animate", *SMALL_DEMO]) == 0
    q1 = rl.load_policy(demo_run / "policy")[0].q
    np.testing.assert_array_equal(q0, q1)
    assert (demo_run / "summary.json").is_file()


def test_plan_from_model_and_render(demo_run, tmp_path):
    tasks = tmp_path / "tasks.json"
    cfg = json.loads((demo_run / "config.json").read_text())
    tasks.write_text(
        json.dumps({"seeds": 2, "learner": {"episodes": 20}, "task": cfg["tasks"]["task"][:2]})
    )
    out = tmp_path / "plan"
    assert (
        main(
            [
                "plan",
                "--model",
                str(demo_run),
                "--tasks",
                str(tasks),
                "--out",
                str(out),
                "--no-animate",
                "--json",
            ]
        )
        == 0
    )
    s = json.loads((out / "summary.json").read_text())
    assert [r["name"] for r in s["tasks"]] == ["a", "b"]
    assert (out / "policy").is_dir() and (out / "exports/punch_b.bvh").is_file()
    # the plan folder has its report, and fig2_3 from the comparison fits of the model's run
    assert (out / "report.html").is_file() and (out / "figures/fig2_3.png").is_file()
    r = tmp_path / "render"
    assert main(["render", str(out), "--out", str(r), "--no-animate"]) == 0
    assert (r / "figures/fig7.png").stat().st_size > 10_000 and (r / "report.html").is_file()


def _neighbours(points: np.ndarray) -> np.ndarray:
    """[S, 8] next states of the 8 moves on the grid of ``points`` (a move off the grid stays),
    found from the latent coordinates alone."""
    gx, gy = np.unique(points[:, 0]), np.unique(points[:, 1])
    ix, iy = np.searchsorted(gx, points[:, 0]), np.searchsorted(gy, points[:, 1])
    where = {(int(i), int(j)): s for s, (i, j) in enumerate(zip(ix, iy))}
    moves = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if (dx, dy) != (0, 0)]
    return np.array(
        [
            [where.get((int(i) + dx, int(j) + dy), s) for dx, dy in moves]
            for s, (i, j) in enumerate(zip(ix, iy))
        ]
    )


def _brute_force_optimum(ns, task, s0, gamma, horizon):
    """Best discounted return over all 8^horizon action sequences from ``s0`` (vectorised):
    a move into a blocked state stays and pays the penalty, entering a terminal state ends
    the episode. Returns the best return and whether its sequence reached a terminal."""
    reward, terminal = np.asarray(task.reward, float), np.asarray(task.terminal, bool)
    blocked, penalty = np.asarray(task.blocked, bool), np.asarray(task.penalty, float)
    s = np.array([s0])
    total, done = np.zeros(1), np.zeros(1, bool)
    best, best_done = -np.inf, False
    for t in range(horizon):
        s2 = ns[s].reshape(-1)  # [n * 8]
        s = np.repeat(s, 8)
        total, done = np.repeat(total, 8), np.repeat(done, 8)
        blk = blocked[s2]
        r = np.where(blk, reward[s] + penalty[s2], reward[s2])
        s2 = np.where(blk, s, s2)
        total = total + np.where(done, 0.0, gamma**t * r)
        done = done | terminal[s2]
        s = np.where(done, s, s2)
        if done.any() and total[done].max() > best:
            best, best_done = float(total[done].max()), True
        keep = ~done  # finished sequences are recorded; the rest grow
        s, total, done = s[keep], total[keep], done[keep]
    if len(total) and total.max() > best:
        best, best_done = float(total.max()), False
    return best, best_done


def test_plan_solver_dp_is_the_brute_force_optimum(demo_run, tmp_path):
    """``plan --solver dp`` on an 8 × 6 grid: its optimal return and its greedy path's return
    equal the best return over every action sequence (enumerated, not value iteration)."""
    tasks = tmp_path / "tasks.json"
    far = 100.0  # boxes reaching far past the grid's fists on all but one side
    boxes = {
        "wide": ([9, -far, -far], [far, far, far]),
        "low": ([-far, -far, -far], [far, 6.5, far]),
        "across": ([-far, -far, -far], [-2, far, far]),
    }
    tasks.write_text(
        json.dumps(
            {
                "task": [
                    {"name": n, "target": {"min": lo, "max": hi}} for n, (lo, hi) in boxes.items()
                ]
            }
        )
    )
    out = tmp_path / "dp-small"
    args = ["plan", "--model", str(demo_run), "--tasks", str(tasks), "--out", str(out)]
    grid = ["--grid", "8", "6", "--max-move-step", "none"]
    assert main([*args, "--solver", "dp", *grid, "--no-animate", "--json"]) == 0
    s = json.loads((out / "summary.json").read_text())
    from jaxlrl import pipeline as P

    run = P.load_run(out)
    res = run.result
    ns = _neighbours(np.asarray(run.grid.points))
    np.testing.assert_array_equal(np.sort(ns, 1), np.sort(np.asarray(res.mdp.next_state), 1))
    gamma = res.learner_config.gamma
    for t, row in enumerate(s["tasks"]):
        task, s0 = res.compiled[t], int(res.start_states[t])
        want, reached = _brute_force_optimum(ns, task, s0, gamma, horizon=6)
        assert reached, row["name"]  # the enumerated optimum ends in the target
        assert row["optimal_return"] == pytest.approx(want, rel=1e-9, abs=1e-9), row["name"]
        assert row["success_rate"] == 1.0 and row["return_ratio"] == pytest.approx(1.0, abs=1e-9)
        # the dp's greedy path, replayed by the same rules, earns the enumerated optimum
        path = res.outcomes[t].path
        total = 0.0
        for k, (a, b) in enumerate(zip(path[:-1], path[1:])):
            assert b in ns[a] or b == a
            total += gamma**k * float(task.reward[b])
        assert task.terminal[path[-1]] and total == pytest.approx(want, rel=1e-9, abs=1e-9)
    assert max(r["path_length"] for r in s["tasks"]) >= 4  # not a one-move optimum


def test_plan_with_one_unreachable_task_exits_0_and_reports_it(demo_run, tmp_path, capsys):
    tasks = tmp_path / "tasks.json"
    cfg = json.loads((demo_run / "config.json").read_text())
    moon = {"name": "moon", "target": {"min": [0, 500, 0], "max": [4, 503, 5]}}
    tasks.write_text(
        json.dumps(
            {"seeds": 2, "learner": {"episodes": 20}, "task": [cfg["tasks"]["task"][1], moon]}
        )
    )
    out = tmp_path / "plan"
    args = ["plan", "--model", str(demo_run), "--tasks", str(tasks), "--out", str(out)]
    assert main([*args, "--no-animate"]) == 0
    printed = capsys.readouterr().out
    s = json.loads((out / "summary.json").read_text())
    b, m = s["tasks"]
    assert b["name"] == "b" and b["status"] != "unreachable"
    assert m["status"] == "unreachable" and m["reason"]
    near = m["nearest_reachable"]
    assert near["distance"] > 400 and len(near["point"]) == 3 and near["state"] >= 0
    lo, hi = np.array(near["reachable_box"]["min"]), np.array(near["reachable_box"]["max"])
    np.testing.assert_allclose(hi - lo, [4, 3, 5])
    assert "moon unreachable" in printed and "nearest reachable" in printed


@pytest.mark.parametrize("command", ["", "demo", "fit", "plan", "render", "inspect", "sweep"])
def test_every_command_prints_its_help(command, capsys):
    """``--help`` of every command (argparse expands ``%`` in help texts: a literal one
    must be doubled, or the help itself fails)."""
    with pytest.raises(SystemExit) as done:
        main([*([command] if command else []), "--help"])
    assert done.value.code == 0 and "usage:" in capsys.readouterr().out


def test_plan_with_a_start_inside_its_box_or_no_move_out_exits_0(demo_run, tmp_path, capsys):
    """Two starts that used to abort the whole plan: a start no move leaves (every move past
    a 0.05-frame-step limit) and a target box around the start's own fist. Each is an
    ``unreachable`` task with its reason; the plan exits 0 and renders."""
    cfg = json.loads((demo_run / "config.json").read_text())
    b = cfg["tasks"]["task"][1]
    tasks = tmp_path / "tasks.json"
    tasks.write_text(json.dumps({"seeds": 2, "learner": {"episodes": 20}, "task": [b]}))
    base = ["plan", "--model", str(demo_run), "--tasks", str(tasks), "--no-animate"]
    stuck = tmp_path / "stuck"
    tiny = ["--max-move-step", "0.05", "--move-limit-rule", "fixed"]
    assert main([*base, "--out", str(stuck), *tiny]) == 0
    (row,) = json.loads((stuck / "summary.json").read_text())["tasks"]
    assert row["status"] == "unreachable" and "no move leaves the start" in row["reason"]
    assert row["nearest_reachable"]["reachable_box"] is None
    assert "b unreachable" in capsys.readouterr().out
    fist = np.asarray(row["nearest_reachable"]["point"])  # the start's own fist, task units
    here = {"name": "here", "target": {"min": list(fist - 1.0), "max": list(fist + 1.0)}}
    tasks.write_text(json.dumps({"seeds": 2, "learner": {"episodes": 20}, "task": [b, here]}))
    out = tmp_path / "here"
    assert main([*base, "--out", str(out)]) == 0
    rb, rh = json.loads((out / "summary.json").read_text())["tasks"]
    assert rb["status"] != "unreachable"
    assert rh["status"] == "unreachable" and "already puts" in rh["reason"]
    box = rh["nearest_reachable"]["reachable_box"]
    lo, hi = np.array(box["min"]), np.array(box["max"])
    np.testing.assert_allclose(hi - lo, [2, 2, 2])
    assert not np.all((fist >= lo) & (fist <= hi))  # the box planned leaves the start out
    assert (out / "figures/punch_here.png").exists()


def test_plan_solver_dp_writes_its_policy_and_renders(demo_run, tmp_path):
    """The dp run's folder (its optimum against enumeration: the brute-force test above)."""
    tasks = tmp_path / "tasks.json"
    cfg = json.loads((demo_run / "config.json").read_text())
    tasks.write_text(json.dumps({"task": cfg["tasks"]["task"]}))
    out = tmp_path / "dp"
    args = ["plan", "--model", str(demo_run), "--tasks", str(tasks), "--out", str(out)]
    assert main([*args, "--solver", "dp", "--no-animate", "--json"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert json.loads((out / "config.json").read_text())["config"]["solver"] == "dp"
    assert all(r["converged_episode"] == 0 for r in s["tasks"])  # no learning episodes
    batch = __import__("jaxlrl").rl.load_policy(out / "policy")[0]
    assert batch.q.shape[0] == len(s["tasks"])
    r = tmp_path / "render"
    assert main(["render", str(out), "--out", str(r), "--no-animate"]) == 0
    assert (r / "figures/fig7.png").stat().st_size > 10_000


def test_bad_task_file_is_one_line_no_traceback(tmp_path, demo_run):
    bad = tmp_path / "bad.toml"
    bad.write_text('[[task]]\nname = "x"\ntarget = { min = [0, 0, 0], max = [-1, 0, 0] }\n')
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "jaxlrl.cli",
            "plan",
            "--model",
            str(demo_run),
            "--tasks",
            str(bad),
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "bad.toml" in proc.stderr and "task[0].target" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def _rerigged_bvh(cmu_path, path):
    """700 frames of CMU 13_17 re-rigged as a BVH (Mixamo-style names, centimetres, 60 fps),
    by the repository's own writer (``experiments/_rerig.py``)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
    from _rerig import write_rerigged_bvh

    from jaxlrl.motion import load_amc, load_asf

    sk = load_asf(cmu_path / "13.asf")
    path.parent.mkdir(parents=True, exist_ok=True)
    write_rerigged_bvh(path, sk, load_amc(cmu_path / "13_17.amc", sk)[:1400])
    return path


def test_plan_on_the_bvh_source_a_task_file_names(cmu_path, tmp_path, capsys):
    bvh = _rerigged_bvh(cmu_path, tmp_path / "takes" / "short.bvh")
    box = {"min": [-2, 12, 18], "max": [0, 15, 23]}  # the paper's (b), inches from the root
    tasks = tmp_path / "takes" / "tasks.toml"
    tasks.write_text(
        "seeds = 4\n[learner]\nepisodes = 150\n"
        # a relative path: read from the task file's folder
        '[data]\nkind = "bvh"\nbvh = ["short.bvh"]\nunits = "cm"\n'
        'effector = "mixamorig:LeftHand"\n'
        f'[[task]]\nname = "b"\ntarget = {{ min = {box["min"]}, max = {box["max"]} }}\n'
    )
    out = tmp_path / "plan"
    argv = ["plan", "--tasks", str(tasks), "--out", str(out), "--fit-iters", "3"]
    assert main([*argv, "--grid", "20", "16", "--no-animate", "--json"]) == 0
    capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    source = summary["config"]["data"]
    assert source["kind"] == "bvh" and source["bvh"] == [str(bvh)]
    assert summary["config"]["fit_iters"] == 3 and summary["fit"]["n_iters"] <= 3
    assert summary["exports"] == ["exports/punch_b.bvh"]  # the source's rig, no AMC
    (b,) = summary["tasks"]
    assert b["optimal_return"] > 0 and b["success_rate"] >= 0.75, b
    # the run folder restores (the model fitted into it, the source in config.json)
    from jaxlrl.pipeline import load_run

    run = load_run(out)
    assert run.dataset.Y.shape[1] == 96 and run.result.outcomes[0].name == "b"


def test_plan_needs_one_data_source(cmu_path, demo_run, tmp_path, capsys):
    bvh = _rerigged_bvh(cmu_path, tmp_path / "short.bvh")
    tasks = tmp_path / "tasks.json"
    task = {"name": "b", "target": {"min": [-2, 12, 18], "max": [0, 15, 23]}}
    tasks.write_text(json.dumps({"data": {"kind": "bvh", "bvh": [str(bvh)]}, "task": [task]}))
    capsys.readouterr()
    both = ["plan", "--model", str(demo_run), "--tasks", str(tasks), "--out", str(tmp_path / "a")]
    assert main(both) == 2
    err = capsys.readouterr().err
    assert f"{tasks} [data]" in err and "give one of them" in err
    assert not (tmp_path / "a").exists()
    tasks.write_text(json.dumps({"task": [task]}))
    neither = ["plan", "--tasks", str(tasks), "--out", str(tmp_path / "b")]
    assert main(neither) == 2
    err = capsys.readouterr().err
    assert "[--model]" in err and "nothing to plan on" in err
    assert not (tmp_path / "b").exists()
    fitted = ["plan", "--model", str(demo_run), "--tasks", str(tasks), "--fit-iters", "3"]
    assert main([*fitted, "--out", str(tmp_path / "c")]) == 2
    assert "[--fit-iters]" in capsys.readouterr().err and not (tmp_path / "c").exists()


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["demo", "--seeds", "0"], "--seeds"),
        (["demo", "--fit-iters", "0"], "--fit-iters"),
        (["demo", "--variations", "0"], "--variations"),
        (["demo", "--episodes", "0"], "--episodes"),
        (["demo", "--grid", "1", "5"], "--grid"),
        (["fit", "--synthetic", "--iters", "0"], "--iters"),
        (["fit", "--synthetic", "--chunk-iters", "0"], "--chunk-iters"),
    ],
)
def test_a_bad_option_is_refused_by_the_configs_check_naming_its_flag(tmp_path, capsys, argv, flag):
    """Each run option is checked once, by the config it sets (PlanConfig, LearnerConfig), or
    by the command for fit's loop settings, and the one-line error names the flag; nothing is
    written."""
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"[{flag}]" in err[0], err
    assert not out.exists()


def test_move_limit_default_is_the_configs(tmp_path):
    """``--max-move-step`` not given: the config's default, not one of the command's."""
    import argparse

    from jaxlrl.commands import plan as plan_cmd
    from jaxlrl.pipeline.config import PlanConfig

    parser = argparse.ArgumentParser()
    plan_cmd.add_parser(parser.add_subparsers())
    args = parser.parse_args(["plan", "--model", "m", "--tasks", "t", "--out", "o"])
    assert not hasattr(args, "max_move_step")
    from jaxlrl.commands._common import run_config
    from jaxlrl.pipeline.config import paper_task_file

    cfg, _ = run_config(args, paper_task_file())
    assert cfg.max_move_step == PlanConfig().max_move_step
    args = parser.parse_args(
        ["plan", "--model", "m", "--tasks", "t", "--out", "o", "--max-move-step", "none"]
    )
    assert run_config(args, paper_task_file())[0].max_move_step is None


def test_plan_confidence_grid_measures_the_reference_on_the_stated_grid(demo_run, tmp_path):
    """``plan --grid 16 12 --confidence-grid 8 6``: config.json records it, the run's grid
    (rebuilt from the folder) carries the 8 × 6 grid's reference, and the planned
    confident region is the 16 × 12 states at or below that reference's bound."""
    from jaxlrl import pipeline as P
    from jaxlrl.pipeline.space import confidence_bound, confidence_reference, make_grid

    tasks = tmp_path / "tasks.json"
    tasks.write_text(
        json.dumps(
            {"task": [{"name": "wide", "target": {"min": [9, -100, -100], "max": [100, 100, 100]}}]}
        )
    )
    out = tmp_path / "cg"
    args = ["plan", "--model", str(demo_run), "--tasks", str(tasks), "--out", str(out)]
    flags = ["--grid", "16", "12", "--confidence-grid", "8", "6", "--solver", "dp"]
    assert main([*args, *flags, "--no-animate", "--json"]) == 0
    cfg = json.loads((out / "config.json").read_text())["config"]
    assert cfg["grid_shape"] == [16, 12] and cfg["confidence_grid"] == [8, 6]
    run = P.load_run(out)
    model, skeleton = run.model, run.dataset.skeleton
    coarse = make_grid(model, skeleton, shape=(8, 6))
    assert run.grid.reference is not None and len(run.grid.points) == 16 * 12
    np.testing.assert_allclose(
        confidence_reference(run.grid, model.x), confidence_reference(coarse, model.x), rtol=1e-12
    )
    bound = confidence_bound(coarse, model.x)
    s = json.loads((out / "summary.json").read_text())
    assert s["reach"]["confident_states"] == int(np.sum(np.asarray(run.grid.variance) <= bound))
    assert (
        main(["plan", *args[1:5], "--confidence-grid", "8", "1", "--out", str(tmp_path / "x")]) == 2
    )
