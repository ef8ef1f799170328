"""What a hostile user can type or do, run through the CLI (issue 14): the table through
``jaxlrl.cli.main`` in this process and a few of its cases as ``python -m jaxlrl.cli``
processes, folder ownership, signals, tampered checkpoints and a closed stdout as processes.

Every case ends with its exit status (0, 2, or 130/143 for signals) and at most one line on
stderr — no traceback, no hang — within a minute, and a refused run leaves no ``--out``
folder behind. The table covers size limits (checked before any work), parser limits,
output paths, tampered run files and folder ownership; signals and a closed stdout follow.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BOX = "target = { min = [-2, 12, 18], max = [2, 15, 23] }"
TASK = f'[[task]]\nname = "a"\n{BOX}\n'


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("MPLBACKEND", "Agg")
    return env


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "jaxlrl.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=_env(),
        cwd=REPO,
    )


def _popen(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "jaxlrl.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
        cwd=REPO,
    )


def _one_line(stderr: str) -> str:
    lines = [ln for ln in stderr.strip().splitlines() if ln.strip()]
    assert "Traceback" not in stderr, stderr
    assert len(lines) <= 1, stderr
    return lines[0] if lines else ""


@pytest.fixture(scope="module")
def fit_dir(tmp_path_factory) -> Path:
    """A small fitted model (``jaxlrl fit``), shared by the plan cases."""
    out = tmp_path_factory.mktemp("hostile") / "fit"
    fit = ("fit", "--synthetic", "--variations", "3", "--iters", "10")
    res = _cli(*fit, "--out", str(out), timeout=900)  # a hang guard on a shared machine
    assert res.returncode == 0, res.stderr
    return out


def _write(path: Path, text: str | bytes) -> Path:
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


def _chain_asf(n: int) -> str:
    head = ":version 1.10\n:name chain\n:units\n  length 1\n  angle deg\n:root\n"
    head += "   order TX TY TZ RX RY RZ\n   axis XYZ\n   position 0 0 0\n   orientation 0 0 0\n"
    bones = "".join(
        f"  begin\n     id {i}\n     name b{i}\n     direction 0 1 0\n     length 1\n"
        f"     axis 0 0 0 XYZ\n    dof rx ry rz\n  end\n"
        for i in range(1, n + 1)
    )
    links = "".join(f"    b{i} b{i + 1}\n" for i in range(1, n))
    return head + ":bonedata\n" + bones + ":hierarchy\n  begin\n    root b1\n" + links + "  end\n"


# ---- the table: (case id, setup(tmp) -> argv (``{model}`` is the fitted model), expected
# exit status, what the one stderr line must contain)


def _plan(tasks: Path, *extra: str) -> list[str]:
    return ["plan", "--model", "{model}", "--tasks", str(tasks), "--json", *extra]


def _out(tmp: Path) -> str:
    return str(tmp / "out")


CASES = [
    (
        "a million seeds",
        lambda t: _plan(_write(t / "t.toml", TASK), "--seeds", "1000000", "--out", _out(t)),
        2,
        "seeds per task is more than",
    ),
    (
        "a 100000 x 100000 grid",
        lambda t: _plan(_write(t / "t.toml", TASK), "--grid", "100000", "100000", "--out", _out(t)),
        2,
        "grid size 100000",
    ),
    (
        "more memory than any machine",
        lambda t: _plan(
            _write(t / "t.toml", TASK),
            *("--grid", "1000", "1000", "--seeds", "100000", "--out", _out(t)),
        ),
        2,
        "of memory",
    ),
    (
        "path_len 1e9",
        lambda t: _plan(
            _write(t / "t.toml", "[learner]\npath_len = 1000000000\n" + TASK), "--out", _out(t)
        ),
        2,
        "path_len",
    ),
    (
        "target_reward overflows float32",
        lambda t: _plan(
            _write(t / "t.toml", "[reward]\ntarget_reward = 1e308\n" + TASK), "--out", _out(t)
        ),
        2,
        "not a finite float32",
    ),
    (
        "start far outside the grid",
        lambda t: _plan(_write(t / "t.toml", "start = [1e308, -1e308]\n" + TASK), "--out", _out(t)),
        2,
        "outside the grid's extent",
    ),
    (
        "a 300-character task name",
        lambda t: _plan(
            _write(t / "t.toml", f'[[task]]\nname = "{"n" * 300}"\n{BOX}\n'), "--out", _out(t)
        ),
        2,
        "at most 64",
    ),
    (
        "a bad learner setting",
        lambda t: _plan(_write(t / "t.toml", "[learner]\nalpha = 7\n" + TASK), "--out", _out(t)),
        2,
        "alpha",
    ),
    (
        "an unknown reward key",
        lambda t: _plan(_write(t / "t.toml", "[reward]\nbogus = 1\n" + TASK), "--out", _out(t)),
        2,
        "bogus",
    ),
    (
        "JSON nested 100000 deep",
        lambda t: _plan(_write(t / "t.json", "[" * 100_000 + "]" * 100_000), "--out", _out(t)),
        2,
        "levels deep",
    ),
    (
        "TOML inline tables nested 50000 deep",
        lambda t: _plan(
            _write(t / "t.toml", "seeds = " + "{a = " * 50_000 + "1" + "}" * 50_000 + "\n"),
            "--out",
            _out(t),
        ),
        2,
        "levels deep",
    ),
    (
        "TOML dotted table 5000 deep",
        lambda t: _plan(
            _write(t / "t.toml", "[" + ".".join(["a"] * 5000) + "]\n"), "--out", _out(t)
        ),
        2,
        "levels deep",
    ),
    (
        "a 2 MB JSON task file",
        lambda t: _plan(
            _write(t / "t.json", '{"task": [' + ",".join(['{"name": "a"}'] * 160_000) + "]}"),
            "--out",
            _out(t),
        ),
        2,
        "more than the limit of 1048576 bytes",
    ),
    (
        "JSON duplicate keys",
        lambda t: _plan(
            _write(t / "t.json", '{"seeds": 2, "seeds": 3, "task": [{"name": "a"}]}'),
            "--out",
            _out(t),
        ),
        2,
        "duplicate key 'seeds'",
    ),
    (
        "a UTF-8 BOM is read (the refusal is the seeds, not the encoding)",
        lambda t: _plan(
            _write(t / "t.toml", b"\xef\xbb\xbf" + TASK.encode()),
            "--seeds",
            "1000000",
            "--out",
            _out(t),
        ),
        2,
        "seeds per task",
    ),
    (
        "--out under a regular file",
        lambda t: _plan(_write(t / "t.toml", TASK), "--out", str(_write(t / "f", "") / "run")),
        2,
        "lies under a regular file",
    ),
    (
        "--out under /proc",
        lambda t: _plan(_write(t / "t.toml", TASK), "--out", "/proc/jaxlrl-run"),
        2,
        "/proc",
    ),
    (
        "ASF with a 5000-bone chain",
        lambda t: [
            *("inspect", "--asf", str(_write(t / "c.asf", _chain_asf(5000)))),
            *("--amc", str(_write(t / "c.amc", ":FULLY-SPECIFIED\n:DEGREES\n"))),
        ],
        2,
        "more than the limit of 256",
    ),
    (
        "inspect --fps nan",
        lambda t: ["inspect", "--synthetic", "--fps", "nan"],
        2,
        "--fps",
    ),
    (
        "render: config.json is not JSON",
        lambda t: ["render", str(_run_folder(t, "[1, 2"))],
        2,
        "invalid JSON",
    ),
    (
        "render: config.json has wrong types",
        lambda t: [
            "render",
            str(_run_folder(t, json.dumps({"config": {"seeds": "many"}, "tasks": {}}))),
        ],
        2,
        "config.seeds",
    ),
    (
        "render: config.json is a list",
        lambda t: ["render", str(_run_folder(t, "[]"))],
        2,
        "expected a JSON object",
    ),
]


def _run_folder(tmp: Path, config_text: str) -> Path:
    run = tmp / "run"
    run.mkdir()
    (run / "config.json").write_text(config_text)
    return run


def _check_refusal(tmp_path, res_code, stderr, code, needle):
    line = _one_line(stderr)
    assert res_code == code, stderr
    assert needle in line, line
    assert line.startswith("jaxlrl ") and " error: " in line, line
    assert not (tmp_path / "out").exists()  # refused before the folder was made


@pytest.mark.parametrize(
    ("setup", "code", "needle"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_hostile_case(tmp_path, fit_dir, capsys, setup, code, needle):
    """Each case through ``jaxlrl.cli.main`` in this process (fast: no interpreter and JAX
    start per case); :func:`test_hostile_cases_as_processes` runs some as processes."""
    from jaxlrl.cli import main

    argv = [a.replace("{model}", str(fit_dir)) for a in setup(tmp_path)]
    capsys.readouterr()
    rc = main(argv)
    _check_refusal(tmp_path, rc, capsys.readouterr().err, code, needle)


#: Cases also run as ``python -m jaxlrl.cli`` processes (the process path: signal watcher,
#: exit through ``os._exit``, nothing printed at interpreter exit).
PROCESS_CASES = ("a million seeds", "JSON nested 100000 deep", "render: config.json is not JSON")


@pytest.mark.parametrize("name", PROCESS_CASES)
def test_hostile_cases_as_processes(tmp_path, fit_dir, name):
    _, setup, code, needle = next(c for c in CASES if c[0] == name)
    argv = [a.replace("{model}", str(fit_dir)) for a in setup(tmp_path)]
    res = _cli(*argv)
    _check_refusal(tmp_path, res.returncode, res.stderr, code, needle)


def test_tampered_model_kind_and_deleted_checkpoint_data(tmp_path, fit_dir):
    tasks = _write(tmp_path / "t.toml", TASK)
    relabelled = tmp_path / "relabelled"
    shutil.copytree(fit_dir, relabelled)
    meta = next((relabelled / "model").glob("*/meta/metadata"))
    content = json.loads(meta.read_text())
    content["spec"]["model"] = content["config"]["model"] = "gplvm"
    meta.write_text(json.dumps(content))
    res = _cli("plan", "--model", str(relabelled), "--tasks", str(tasks), "--out", _out(tmp_path))
    line = _one_line(res.stderr)  # the edit is caught by the step's manifest, naming the file
    assert res.returncode == 2 and "does not match its manifest checksum" in line, line
    assert "meta/metadata" in line
    damaged = tmp_path / "damaged"
    shutil.copytree(fit_dir, damaged)
    for item in (damaged / "model").glob("*/state/*"):
        if item.is_file():
            item.unlink()
    res = _cli("plan", "--model", str(damaged), "--tasks", str(tasks), "--out", _out(tmp_path))
    line = _one_line(res.stderr)
    assert res.returncode == 2 and "cannot be restored" in line and "missing" in line, line
    assert not (tmp_path / "out").exists()


def test_overwrite_never_follows_a_symlinked_out(tmp_path, fit_dir):
    target = tmp_path / "precious"
    target.mkdir()
    (target / "keep.txt").write_text("mine")
    link = tmp_path / "link"
    link.symlink_to(target)
    tasks = _write(tmp_path / "t.toml", TASK)
    res = _cli(
        "plan", "--model", str(fit_dir), "--tasks", str(tasks), "--out", str(link), "--overwrite"
    )
    assert res.returncode == 2 and "symbolic link" in _one_line(res.stderr)
    assert (target / "keep.txt").read_text() == "mine"


def test_closed_stdout_ends_quietly():
    proc = _popen("inspect", "--synthetic", "--json")
    proc.stdout.read(10)
    proc.stdout.close()  # `| head -c 10`
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0 and err.strip() == "", err


def _sigint_blocked(pid: int) -> bool:
    """Whether the process has blocked SIGINT (the CLI's signal watcher is installed: from
    then on it imports JAX and the pipeline)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    blocked = next((ln.split()[1] for ln in status.splitlines() if ln.startswith("SigBlk:")), "0")
    return bool(int(blocked, 16) & (1 << (signal.SIGINT - 1)))


def test_ctrl_c_during_import_is_interrupted():
    """SIGINT sent at the event "the watcher is installed" (SIGINT blocked in the main
    thread, read from /proc), i.e. while the command is still importing."""
    proc = _popen("inspect", "--synthetic")
    _wait_for(lambda: _sigint_blocked(proc.pid) or proc.poll() is not None, poll=0.002)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert _one_line(err).endswith("interrupted")


def _wait_for(cond, timeout: float = 90.0, poll: float = 0.1) -> None:
    t0 = time.perf_counter()
    while not cond():
        assert time.perf_counter() - t0 < timeout, "timed out"
        time.sleep(poll)


FIT = ("fit", "--synthetic", "--variations", "3", "--optimizer", "adam", "--json")


def _steps(folder: Path) -> list[int]:
    return (
        sorted(int(p.name) for p in folder.iterdir() if p.name.isdigit()) if folder.is_dir() else []
    )


def test_one_owner_then_sigterm_then_resume_then_ctrl_c(tmp_path):
    """A second process on a running fit's folder is refused naming the owner's PID; SIGTERM
    ends the owner with 143 and a message; ``--resume`` continues from its last checkpoint
    (new steps after the old ones) and Ctrl-C ends that with 130."""
    out = tmp_path / "fit"
    state = out / "fit_state"
    args = (*FIT, "--iters", "100000", "--chunk-iters", "10", "--out", str(out))
    owner = _popen(*args)
    try:
        _wait_for(lambda: bool(_steps(state)))
        second = _cli(*args, "--resume")
        assert second.returncode == 2, second.stderr
        assert f"PID {owner.pid}" in _one_line(second.stderr)
        owner.send_signal(signal.SIGTERM)
        _, err = owner.communicate(timeout=60)
    finally:
        if owner.poll() is None:
            owner.kill()
    assert owner.returncode == 143, err
    assert _one_line(err).endswith("terminated (SIGTERM)")
    last = _steps(state)[-1]
    resumed = _popen(*args, "--resume")
    try:
        _wait_for(lambda: _steps(state)[-1] > last)
        resumed.send_signal(signal.SIGINT)
        _, err = resumed.communicate(timeout=60)
    finally:
        if resumed.poll() is None:
            resumed.kill()
    assert resumed.returncode == 130, err
    assert _one_line(err).endswith("interrupted")
    assert min(_steps(state)) > 1  # continued from the checkpoint, not from the start


# ---- in-process checks of the pieces behind the table


@pytest.mark.slow
def test_fk_of_a_deep_chain_loops_with_the_same_values(tmp_path, monkeypatch, cmu_path):
    import importlib

    import numpy as np

    from jaxlrl import motion

    fk_module = importlib.import_module("jaxlrl.motion.fk")

    rng = np.random.default_rng(0)
    for sk in (
        motion.load_asf(_write(tmp_path / "c.asf", _chain_asf(12))),
        motion.load_asf(cmu_path / "13.asf"),
    ):
        poses = rng.normal(scale=0.4, size=(3, sk.n_channels))
        monkeypatch.setattr(fk_module, "UNROLL_LEVELS", 10**6)
        levels = np.asarray(motion.fk(sk, poses))
        monkeypatch.setattr(fk_module, "UNROLL_LEVELS", 0)
        looped = np.asarray(motion.fk(sk, poses))
        np.testing.assert_allclose(looped, levels, rtol=1e-12, atol=1e-12)
    assert sk.n_joints == 31


def test_nesting_depth_by_hand():
    from jaxlrl.pipeline.taskfile import nesting_depth

    assert nesting_depth('a = [1, [2, [3]]]\ns = "[[[[["\n', toml=True) == 3
    assert nesting_depth("[a.b.c]\nx.y = 1  # [[[[\n", toml=True) == 3
    assert nesting_depth('{"a": [{"b": "]]]{{{"}]}', toml=False) == 3
    assert nesting_depth("x = 1.5\n", toml=True) == 0


def test_plan_memory_estimate_by_hand():
    from jaxlrl.errors import JaxlrlError
    from jaxlrl.pipeline import limits
    from jaxlrl.rl import LearnerConfig

    lc = LearnerConfig(impl="dense", episodes=10, eval_every=5, max_steps=9)
    res = limits.plan_resources(
        tasks=2, seeds=3, grid_shape=(4, 5), learner=lc, channels=1, joints=1, frames=1
    )
    per_learner = 2 * 20 * 8 * 4 + 10 * 4 + (10 + 2 + 2) * 4 + 64  # Q + trace, path, curves
    assert res.learner_bytes == 3 * 6 * per_learner + 2 * (20 * 24 + 3 * 20 * 8 * 8)
    assert res.grid_bytes == 3 * 20 * 8 * (3 + 1 + 3 + 1) + 20 * 8 * 4
    limits.check_plan_resources(res, available=res.total_bytes)
    with pytest.raises(JaxlrlError, match="available") as err:
        limits.check_plan_resources(res, available=res.total_bytes - 1)
    assert "2 tasks x 3 seeds" in str(err.value)
    with pytest.raises(JaxlrlError, match="float32"):
        limits.check_finite_in({"target_reward": 1e39}, "float32", what="reward")
    limits.check_finite_in({"target_reward": 1e39}, "float64", what="reward")


def test_what_the_fuzzer_found(cmu_path):
    """Regressions from ``experiments/fuzz.py``: an ASF ``limits`` line without values and a
    BVH ``JOINT`` outside any braces raised IndexError."""
    from jaxlrl import motion
    from jaxlrl.errors import JaxlrlError
    from jaxlrl.motion.bvh import parse_bvh

    text = (cmu_path / "13.asf").read_text()
    bad = text.replace("limits (-160.0 20.0)", "limits", 1)
    assert bad != text
    with pytest.raises(JaxlrlError, match="after 'limits'"):
        motion.parse_asf(bad, file="x.asf")
    with pytest.raises(JaxlrlError, match="outside a joint"):
        parse_bvh("HIERARCHY\nROOT a\nJOINT b\n{\n}\n", file="x.bvh")


@pytest.mark.slow
def test_ctrl_c_mid_fit_and_mid_plan_resumes_bit_identically(tmp_path, monkeypatch):
    """``experiments/kill_resume.py``'s harness with Ctrl-C (SIGINT) instead of SIGKILL: the
    interrupted fit and plan resume to the uninterrupted run's arrays, bit for bit."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "kill_resume", REPO / "experiments" / "kill_resume.py"
    )
    harness = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(harness)
    monkeypatch.setattr(harness, "KILL_SIGNAL", [signal.SIGINT])
    case = harness.make_case(quick=True, optimizer="adam")
    case["episodes"] = 40
    res = harness.run_all(
        True,
        tmp_path,
        points=[("fit", ["mid"]), ("plan", ["mid"])],
        damage=[],
        case=case,
        check_rerun=False,
    )
    for rec in res["details"]:
        assert rec["completed"] and rec["bit_identical"], rec
        assert all(k and not k.get("missed") for k in rec["kills"]), rec["kills"]
        assert rec["restorable"]["ok"] and not rec["leftover_tmp"], rec
    assert res["resumed_cleanly"] == res["kill_points_tried"] == 2
