"""Sweep overhead and scaling: a 16-cell sweep (2 fits, 16 plans) run serially in one
process, on a 1-node Ray cluster and on a 2-node Ray cluster (one CPU per node, all on this
machine: ``ray.cluster_utils.Cluster``). Each cell plans the paper's four boxes and 12 boxes
sampled on its fit (every second one with an obstacle), 16 seeds, 300 episodes: a study's
cell, of >= 10 s. Every worker (and the serial process) is pinned to the one core it
requested (``$JAXLRL_PIN_CORES=1``, :func:`jaxlrl.runtime.claim_cores`; ``cores`` per
attempt in ``attempts.jsonl``, ``worker_cores`` here), so a 1-CPU cell uses one CPU in all
three runs: unpinned, the 1-node run's cells also use part of the idle second core.

``overhead_fraction`` = (1-node sweep wall − serial wall) / serial wall: what Ray, the
workers' start-up and the sweep's bookkeeping add to the same cells (goal ≤ 0.10 for cells
of ≥ 10 s: the full size; ``cells_at_least_10_s`` says whether its cells were); and
``speedup_2_nodes`` = 1-node wall / 2-node wall (goal ≥ 1.8). ``nodes`` splits each cluster
run's wall time per node into the seconds inside its tasks and the rest (worker start,
imports, scheduling gaps, the idle tail). The three runs' results are compared cell by cell
(``identical_results``). The machine's load average is recorded before and after: timings on
a shared machine are contended.

Run: ``python experiments/bench_sweep.py [--quick] [--unpinned]``; writes
``experiments/results/bench_sweep.json`` (``--unpinned``: the workers on any core, the
sweep's default, into ``bench_sweep_unpinned.json``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

from _common import RESULTS, parser, write_json

from jaxlrl import sweep as S
from jaxlrl.runtime import PIN_ENV

#: 2 models x 4 learners x 2 grids = 16 cells on 2 fits.
SPEC = """\
name = "bench16"
max_retries = 1
[[data]]
name = "synth"
variations = {variations}
[[model]]
name = "gpdm"
kind = "gpdm"
iters = {iters}
[[model]]
name = "gplvm"
kind = "gplvm"
iters = {iters}
[[tasks]]
name = "paper+{sampled}"
paper = true
seeds = {seeds}
sample = {{ n = {sampled}, seed = 0, size = [4.0, 3.0, 5.0], obstacles = 0.5 }}
[[learner]]
name = "a5"
alpha = 0.5
episodes = {episodes}
[[learner]]
name = "a4"
alpha = 0.4
episodes = {episodes}
[[learner]]
name = "a3"
alpha = 0.3
episodes = {episodes}
[[learner]]
name = "l3"
lam = 0.3
episodes = {episodes}
[[grid]]
name = "g{nx}"
shape = [{nx}, {ny}]
max_move_step = "none"
[[grid]]
name = "g{nx2}"
shape = [{nx2}, {ny2}]
max_move_step = "none"
"""


def _loadavg() -> list[float]:
    return [float(v) for v in Path("/proc/loadavg").read_text().split()[:3]]


def _serial(spec_path: Path, out: Path) -> float:
    """The cells one by one in one fresh process with a worker's settings (1 CPU)."""
    code = (
        "import sys; from jaxlrl import sweep as S; S.setup_worker(1); "
        "S.run_serial(S.load_sweep_spec(sys.argv[1]), sys.argv[2])"
    )
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-c", code, str(spec_path), str(out)],
        env={**os.environ, **S.worker_env(1)},
        check=True,
    )
    return time.perf_counter() - t0


def _on_cluster(spec, out: Path, nodes: int) -> float:
    """The sweep on a cluster of ``nodes`` 1-CPU nodes (and a head without CPUs)."""
    import ray
    from ray.cluster_utils import Cluster

    small = {"object_store_memory": 100 * 2**20}
    c = Cluster(
        initialize_head=True, head_node_args={"num_cpus": 0, "include_dashboard": False, **small}
    )
    try:
        for _ in range(nodes):
            c.add_node(num_cpus=1, **small)
        c.wait_for_nodes(timeout=120)
        t0 = time.perf_counter()
        S.run_sweep(spec, out, address=c.address, log=print)
        return time.perf_counter() - t0
    finally:
        ray.shutdown()
        c.shutdown()


def _rows(out: Path) -> dict:
    rows = json.loads((out / "sweep.json").read_text())["cells"]
    return {
        r["id"]: {k: v for k, v in r.items() if k not in ("fit_seconds", "plan_wall_s")}
        for r in rows
    }


def _cell_seconds(out: Path) -> list[float]:
    return [float(json.loads(p.read_text())["seconds"]) for p in sorted((out / "status").iterdir())]


def _cores(out: Path) -> list:
    """The distinct core sets the run's attempts ran on."""
    return sorted({tuple(r.get("cores") or ()) for r in S.attempts(out)})


def _nodes(out: Path, wall: float) -> dict:
    """Where a cluster run's wall time went, per node: tasks run, seconds inside them (the
    fits' ``fit_seconds``, the plans' cell seconds) and the rest of the wall time (worker
    start, imports, scheduling gaps, the idle tail)."""
    names: dict[str, str] = {}
    busy: dict[str, float] = {}
    tasks: dict[str, int] = {}
    for row in S.attempts(out):
        node = names.setdefault(row["node"], f"node{len(names) + 1}")
        tasks[node] = tasks.get(node, 0) + 1
        if row["kind"] == "fit":
            fit = json.loads((out / "fits" / row["id"] / "fit.json").read_text())
            busy[node] = busy.get(node, 0.0) + float(fit["fit_seconds"])
        else:
            st = json.loads((out / "status" / f"{row['id']}.json").read_text())
            busy[node] = busy.get(node, 0.0) + float(st["seconds"])
    return {
        n: {"tasks": tasks[n], "busy_s": busy.get(n, 0.0), "other_s": wall - busy.get(n, 0.0)}
        for n in tasks
    }


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument(
        "--unpinned",
        action="store_true",
        help="workers on any core (the sweep's default) -> bench_sweep_unpinned.json",
    )
    args = p.parse_args()
    # pinned: the workers (worker_env passes it on) and the serial run
    os.environ[PIN_ENV] = "0" if args.unpinned else "1"
    # the full size: cells of >= 10 s (the overhead goal is stated for them; checked below)
    size = (
        {"variations": 2, "iters": 10, "seeds": 4, "episodes": 50, "nx": 24, "ny": 20}
        if args.quick
        else {"variations": 4, "iters": 40, "seeds": 16, "episodes": 300, "nx": 50, "ny": 40}
    )
    size.update(nx2=size["nx"] + 10, ny2=size["ny"] + 8, sampled=2 if args.quick else 12)
    name = "bench_sweep_unpinned.json" if args.unpinned else "bench_sweep.json"
    out_json = Path(args.out) / name
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        root = Path(tmp)
        spec_path = root / "spec.toml"
        spec_path.write_text(textwrap.dedent(SPEC.format(**size)))
        spec = S.load_sweep_spec(spec_path)
        load_before = _loadavg()
        serial = _serial(spec_path, root / "serial")
        one = _on_cluster(spec, root / "one", 1)
        two = _on_cluster(spec, root / "two", 2)
        load_after = _loadavg()
        cells = _cell_seconds(root / "serial")
        nodes = {"one_node": _nodes(root / "one", one), "two_nodes": _nodes(root / "two", two)}
        cores = {k: _cores(root / k) for k in ("serial", "one", "two")}
        same = _rows(root / "serial") == _rows(root / "one") == _rows(root / "two")
        failed = sum(r["status"] != "done" for r in _rows(root / "serial").values())
    result = {
        "cells": len(spec.cells),
        "fits": len(spec.fits),
        "settings": size,
        "serial_wall_s": serial,
        "one_node_wall_s": one,
        "two_nodes_wall_s": two,
        "overhead_fraction": (one - serial) / serial,
        "speedup_2_nodes": one / two,
        "goals": {"overhead_fraction": "<= 0.10 (cells >= 10 s)", "speedup_2_nodes": ">= 1.8"},
        "serial_cell_seconds": {"min": min(cells), "median": sorted(cells)[len(cells) // 2]},
        "cells_at_least_10_s": min(cells) >= 10.0,
        "nodes": nodes,
        "worker_cores": cores,
        "pinned": not args.unpinned,
        "identical_results": same,
        "failed_cells": failed,
        "loadavg_before": load_before,
        "loadavg_after": load_after,
        "cpu_cores": os.cpu_count(),
        "note": "1-CPU Ray nodes on this machine; serial = the same cells one by one in one "
        "process with the workers' thread settings. Timings on a shared machine are "
        "contended: read them with the load averages.",
    }
    print(json.dumps(result, indent=2))
    write_json(out_json if args.out else RESULTS / name, result)


if __name__ == "__main__":
    main()
