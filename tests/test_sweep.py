"""Sweeps on a real multi-node Ray cluster on this machine (``ray.cluster_utils.Cluster``: a
head without CPUs, two nodes of one CPU each, shared by the tests of this module and shut
down by its fixture): a 4-cell sweep equal to its cells run one by one; a node killed
mid-fit, after which every cell completes with identical results; the driver interrupted
(SIGINT) and ``--resume`` running only the missing cells; a plan split over the two nodes
equal to the single-process plan."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="the cluster extra: pip install -e '.[cluster]'")
from ray.cluster_utils import Cluster  # noqa: E402

from jaxlrl import rl  # noqa: E402
from jaxlrl import sweep as S  # noqa: E402

#: Every wait of this module ends by then (seconds), loaded machine included.
DEADLINE = 420
#: Numbers that are wall times (they differ between runs of the same cell).
TIMES = {"fit_seconds", "plan_wall_s"}

TASKS = """\
seeds = 2
[learner]
episodes = 10
[[task]]
name = "a"
target = { min = [-6, 8, 12], max = [6, 18, 26] }
[[task]]
name = "b"
target = { min = [-6, 4, 10], max = [8, 14, 24] }
"""

#: 4 cells sharing one fit (2 learners x 2 grids); the fit checkpoints every 2 iterations.
FOUR = """\
name = "four"
max_retries = 3
[[data]]
name = "synth"
variations = 2
frames = 20
[[model]]
name = "gpdm"
iters = 8
chunk_iters = 2
[[tasks]]
name = "two"
file = "tasks.toml"
[[learner]]
name = "a5"
alpha = 0.5
[[learner]]
name = "a3"
alpha = 0.3
[[grid]]
name = "g12"
shape = [12, 10]
max_move_step = "none"
[[grid]]
name = "g14"
shape = [14, 12]
max_move_step = "none"
"""

#: The same plan twice on one fit, split into 2 task slices and in one task, and a cell
#: that fails on bad input.
SPLIT = """\
name = "split"
combine = "list"
[[data]]
name = "synth"
variations = 2
frames = 20
[[model]]
name = "gpdm"
iters = 6
[[tasks]]
name = "whole"
file = "tasks.toml"
[[tasks]]
name = "halves"
file = "tasks.toml"
slices = 2
[[grid]]
name = "g12"
shape = [12, 10]
max_move_step = "none"
[[tasks]]
name = "unreachable"
file = "far.toml"
[[cell]]
tasks = "halves"
[[cell]]
tasks = "whole"
[[cell]]
tasks = "unreachable"
"""

#: A task file that parses but cannot be planned: its start state lies past the grid (an
#: unreachable target, even one whose box holds the start, is not bad input: the plan
#: reports it and goes on).
FAR = """\
seeds = 2
[[task]]
name = "far"
start = 1000000
target = { min = [-5000, -5000, -5000], max = [5000, 5000, 5000] }
"""


def _write_spec(folder: Path, text: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "tasks.toml").write_text(TASKS)
    (folder / "far.toml").write_text(FAR)
    path = folder / "spec.toml"
    path.write_text(textwrap.dedent(text))
    return path


def _wait(cond, what: str, timeout: float = DEADLINE, every: float = 0.2):
    """Polls ``cond`` until it returns something truthy; fails after ``timeout`` seconds."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = cond()
        if got:
            return got
        time.sleep(every)
    pytest.fail(f"timed out after {timeout} s waiting for {what}")


def _in_thread(fn, *args, **kw):
    """Runs ``fn`` in a thread; returns ``join() -> result`` (bounded by :data:`DEADLINE`)."""
    box: dict = {}

    def target():
        try:
            box["result"] = fn(*args, **kw)
        except BaseException as err:  # reported by join
            box["error"] = err

    t = threading.Thread(target=target, daemon=True)
    t.start()

    def join():
        t.join(DEADLINE)
        if t.is_alive():
            pytest.fail(f"the sweep did not finish within {DEADLINE} s")
        if "error" in box:
            raise box["error"]
        return box["result"]

    return join


@pytest.fixture(scope="module")
def cluster():
    """A head node (no CPUs: it schedules nothing) and two 1-CPU nodes, on this machine."""
    small = {"object_store_memory": 80 * 2**20}
    c = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 0, "include_dashboard": False, **small},
    )
    try:
        for _ in range(2):
            c.add_node(num_cpus=1, **small)
        c.wait_for_nodes(timeout=120)
        ray.init(address=c.address, log_to_driver=False, logging_level="ERROR")
        yield c
    finally:
        ray.shutdown()
        c.shutdown()


def _rows(out: Path) -> dict:
    content = json.loads((out / "sweep.json").read_text())
    return {r["id"]: {k: v for k, v in r.items() if k not in TIMES} for r in content["cells"]}


def _policy(run: Path) -> rl.BatchResult:
    batch, _, _ = rl.load_policy(run / "policy")
    return batch


def _same_policy(a: Path, b: Path) -> None:
    pa, pb = _policy(a), _policy(b)
    for field in rl.BatchResult._fields:
        np.testing.assert_array_equal(
            np.asarray(getattr(pa, field)), np.asarray(getattr(pb, field)), err_msg=field
        )


def _summary(run: Path) -> dict:
    s = json.loads((run / "summary.json").read_text())
    for key in ("wall_s", "plan_wall_s", "model_dir"):
        s.pop(key)
    return s


@pytest.fixture(scope="module")
def four(cluster, tmp_path_factory):
    """The 4-cell sweep on the cluster: ``(spec, folder)``."""
    root = tmp_path_factory.mktemp("four")
    spec = S.load_sweep_spec(_write_spec(root, FOUR))
    out = root / "out"
    content = _in_thread(S.run_sweep, spec, out)()
    assert content["counts"] == {"cells": 4, "done": 4, "failed": 0, "missing": 0}
    return spec, out


def test_sweep_equals_its_cells_run_one_by_one(four, tmp_path):
    spec, out = four
    runs = S.attempts(out)
    assert sorted(r["kind"] for r in runs) == ["fit"] + ["plan"] * 4  # the fit ran once
    assert len({r["node"] for r in runs}) == 2  # both nodes worked
    # not pinned by default (jaxlrl.runtime.claim_cores): the cores recorded are this host's
    assert {tuple(r["cores"]) for r in runs} == {tuple(sorted(os.sched_getaffinity(0)))}
    # the reference: the same cells one after another in one process with a worker's
    # settings (1 CPU), no Ray
    ref = tmp_path / "serial"
    code = (
        "import sys; from jaxlrl import sweep as S; S.setup_worker(1); "
        "S.run_serial(S.load_sweep_spec(sys.argv[1]), sys.argv[2])"
    )
    env = {**os.environ, **S.worker_env(1)}
    subprocess.run(
        [sys.executable, "-c", code, str(spec.source), str(ref)],
        env=env,
        check=True,
        timeout=DEADLINE,
        capture_output=True,
    )
    assert _rows(out) == _rows(ref)
    for cell in spec.cells:
        _same_policy(out / "cells" / cell.id, ref / "cells" / cell.id)
        assert _summary(out / "cells" / cell.id) == {
            **_summary(ref / "cells" / cell.id),
        }
    assert (out / "sweep.csv").read_text().count("\n") == 5
    assert (out / "sweep.png").is_file() and (out / "report.html").is_file()


def test_node_killed_mid_fit_every_cell_completes_identically(cluster, four, tmp_path):
    spec, first = four
    out = tmp_path / "out"
    join = _in_thread(S.run_sweep, spec, out)
    fit_state = out / "fits" / spec.cells[0].fit.key / "fit_state"

    def checkpointed():  # the fit wrote a checkpoint: kill the node running it
        steps = [p for p in fit_state.iterdir() if p.name.isdigit()] if fit_state.is_dir() else []
        fits = [r for r in S.attempts(out) if r["kind"] == "fit"]
        return fits[-1]["node"] if steps and fits else None

    node_id = _wait(checkpointed, "the fit's first checkpoint")
    victim = next(n for n in cluster.list_all_nodes() if n.node_id == node_id)
    cluster.remove_node(victim, allow_graceful=False)
    try:
        content = join()
    finally:
        cluster.add_node(num_cpus=1, object_store_memory=80 * 2**20)  # for the next tests
        cluster.wait_for_nodes(timeout=120)
    assert content["counts"]["done"] == 4
    fits = [r for r in S.attempts(out) if r["kind"] == "fit"]
    assert len(fits) == 2 and fits[0]["node"] == node_id != fits[1]["node"]  # retried elsewhere
    assert _rows(out) == _rows(first)
    for cell in spec.cells:
        _same_policy(out / "cells" / cell.id, first / "cells" / cell.id)


@pytest.fixture(scope="module")
def interrupted(cluster, tmp_path_factory):
    """The split sweep driven by ``jaxlrl sweep --address``, interrupted (SIGINT) once a
    cell is done, then resumed: ``(spec, folder, cells done before the resume, the resumed
    run's exit status)``."""
    root = tmp_path_factory.mktemp("split")
    path = _write_spec(root, SPLIT)
    spec = S.load_sweep_spec(path)
    out = root / "out"
    cmd = [sys.executable, "-m", "jaxlrl.cli", "sweep", str(path), "--out", str(out)]
    proc = subprocess.Popen(
        [*cmd, "--address", cluster.address], stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )
    try:

        def one_done():
            return any((S.read_status(out, c.id) or {}).get("status") == "done" for c in spec.cells)

        _wait(one_done, "the first cell done")
        proc.send_signal(signal.SIGINT)
        output = proc.communicate(timeout=60)[0].decode()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)
    assert proc.returncode == 130, output
    done = {c.id for c in spec.cells if (S.read_status(out, c.id) or {}).get("status") == "done"}
    # the interrupted driver's workers end with its job: wait for them before resuming
    pids = {r["pid"] for r in S.attempts(out)}

    def gone():
        return not any(Path(f"/proc/{p}").exists() for p in pids)

    _wait(gone, "the interrupted sweep's workers to exit", timeout=120)
    result = subprocess.run(
        [*cmd, "--address", cluster.address, "--resume"],
        capture_output=True,
        timeout=DEADLINE,
        text=True,
    )
    assert result.returncode == 1, result.stdout + result.stderr  # 1: a cell failed
    return spec, out, done


def test_interrupted_sweep_resumes_only_the_missing_cells(interrupted):
    spec, out, done = interrupted
    assert 1 <= len(done) < len(spec.cells)
    runs = S.attempts(out)
    second = {r["id"].split("/")[0] for r in runs if r["session"] == 2}
    assert second and not second & done  # nothing finished ran again
    assert {c.id for c in spec.cells} == done | second
    assert not any(r["kind"] == "fit" and r["session"] == 2 for r in runs)  # the fit was done
    content = json.loads((out / "sweep.json").read_text())
    assert content["counts"] == {"cells": 3, "done": 2, "failed": 1, "missing": 0}


def test_a_cell_failing_on_bad_input_is_recorded_and_the_sweep_goes_on(interrupted):
    spec, out, _ = interrupted
    bad = spec.cells[2]
    status = S.read_status(out, bad.id)
    assert status["status"] == "failed"
    assert "far.toml" in status["error"] and "far" in status["error"]
    rows = {r["id"]: r for r in json.loads((out / "sweep.json").read_text())["cells"]}
    assert rows[bad.id]["error"] == status["error"] and rows[bad.id]["success_rate"] is None
    assert all(rows[c.id]["status"] == "done" for c in spec.cells[:2])
    assert status["error"].split(":")[0] in (out / "sweep.csv").read_text()


def test_plan_split_over_two_nodes_equals_the_single_process_plan(interrupted):
    spec, out, _ = interrupted
    halves, whole, _ = spec.cells
    assert halves.slices == 2
    runs = S.attempts(out)
    assert len({r["node"] for r in runs if r["kind"] == "slice"}) == 2  # one slice per node
    assert {r["id"] for r in runs if r["kind"] == "slice"} == {f"{halves.id}/0", f"{halves.id}/1"}
    a, b = out / "cells" / whole.id, out / "cells" / halves.id
    _same_policy(a, b)
    assert _summary(a) == _summary(b)
    assert json.loads((b / "slices.json").read_text())["slices"][1].endswith("001")


def _holder(folder: Path, seconds: float) -> subprocess.Popen:
    """Another process that takes ``folder``'s lock (a RunDir) and holds it ``seconds``."""
    code = (
        "import sys, time; from jaxlrl.pipeline.rundir import RunDir; "
        "RunDir.create(sys.argv[1], default_name='t'); print('held', flush=True); "
        "time.sleep(float(sys.argv[2]))"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(folder), str(seconds)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_retried_task_waits_for_the_lost_workers_lock(tmp_path, monkeypatch):
    """A task retried after its node was lost can start while the lost worker still holds its
    folder's lock: it waits for the lock (the first run's flake), and past the wait it is the
    error it was (the control)."""
    from jaxlrl.errors import JaxlrlError
    from jaxlrl.pipeline.rundir import RunDir
    from jaxlrl.sweep import cells as C

    folder = tmp_path / "cell"
    holder = _holder(folder, 2.0)
    try:
        t0 = time.monotonic()
        run = C.when_unlocked(
            RunDir.create, folder, default_name="t", resume=True, resume_empty=True
        )
        assert run.path == folder.resolve() and time.monotonic() - t0 >= 1.0
        assert holder.poll() is not None  # it got the lock only once the holder had exited
    finally:
        holder.kill()
        holder.wait(30)
    other = tmp_path / "other"
    holder = _holder(other, 30.0)
    monkeypatch.setattr(C, "LOCK_WAIT_S", 0.5)
    try:
        with pytest.raises(JaxlrlError, match="in use by another jaxlrl process"):
            C.when_unlocked(RunDir.create, other, default_name="t", resume=True, resume_empty=True)
    finally:
        holder.kill()
        holder.wait(30)
