"""Benchmark: ``jaxlrl demo`` on a fresh clone, first run after installation and warm.

Clones the repository's committed ``HEAD`` into a temporary folder, installs it into a fresh
virtual environment (``pip install <clone>``, as a newcomer would), then runs
``jaxlrl demo --out RUN --json`` twice with an empty jaxlrl cache folder
(``JAXLRL_CACHE_DIR``, so the native kernels are built and every program compiled on the
first run; the second finds them in the persistent compilation cache). Records the wall
time of each command, the per-stage ``timings`` of its ``summary.json``, the figures of
merit, and the load average beside every timing. Writes
``experiments/results/bench_demo.json``.

Usage: ``python experiments/bench_demo.py [--keep] [--out FILE]`` (one command; the goal of
issue 23 is a first run of at most 30 s on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
GOAL_S = 30.0


def _loadavg() -> list[float]:
    try:
        return [float(v) for v in Path("/proc/loadavg").read_text().split()[:3]]
    except OSError:
        return []


def _sh(cmd, *, env=None, cwd=None) -> tuple[float, subprocess.CompletedProcess]:
    t = time.perf_counter()
    proc = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, check=False)
    dt = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(
            f"{' '.join(map(str, cmd))} failed ({proc.returncode}):\n{proc.stderr[-4000:]}"
        )
    return dt, proc


def _install(tmp: Path) -> dict:
    """Clone ``HEAD`` and install it into a fresh venv; returns what it took."""
    clone = tmp / "repo"
    head = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True, check=True
    ).stdout.strip()
    clone_s, _ = _sh(["git", "clone", "--quiet", "--no-hardlinks", str(REPO), str(clone)])
    venv = tmp / "venv"
    venv_s, _ = _sh([sys.executable, "-m", "venv", str(venv)])
    pip_s, _ = _sh([str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet", str(clone)])
    return {
        "commit": head,
        "clone_s": clone_s,
        "venv_s": venv_s,
        "install_s": pip_s,
        "install_load_average": _loadavg(),
        "jaxlrl": str(venv / "bin" / "jaxlrl"),
    }


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _demo(jaxlrl: str, out: Path, env: dict) -> dict:
    """One ``jaxlrl demo --json`` run: wall and CPU time, stage timings and figures of merit
    (CPU seconds over both cores: a load-independent check on a busy machine)."""
    before = _loadavg()
    cpu0 = _children_cpu()
    wall, proc = _sh([jaxlrl, "demo", "--out", str(out), "--json"], env=env, cwd=out.parent)
    cpu = _children_cpu() - cpu0
    summary = json.loads((out / "summary.json").read_text())
    tasks = summary.get("tasks") or []
    return {
        "wall_s": wall,
        "cpu_s": cpu,
        "load_average_before": before,
        "load_average_after": _loadavg(),
        "timings": summary.get("timings"),
        "summary_wall_s": summary.get("wall_s"),
        "fit": summary.get("fit"),
        "figures": len(summary.get("figures") or []),
        "exports": len(summary.get("exports") or []),
        "tasks": [
            {
                k: t.get(k)
                for k in (
                    "name",
                    "success_rate",
                    "return_ratio",
                    "max_pose_step",
                    "path_variance_quantile",
                )
                if k in t
            }
            for t in tasks
            if isinstance(t, dict)
        ],
        "stdout_tail": proc.stdout[-2000:],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(REPO / "experiments" / "results" / "bench_demo.json"))
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder")
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="jaxlrl-bench-demo-"))
    try:
        res = {"cores": os.cpu_count(), "goal_first_run_s": GOAL_S, **_install(tmp)}
        env = {**os.environ, "JAXLRL_CACHE_DIR": str(tmp / "cache"), "MPLBACKEND": "Agg"}
        env.pop("XLA_FLAGS", None)
        res["first_run"] = _demo(res.pop("jaxlrl"), tmp / "run1", env)
        res["warm_run"] = _demo(str(tmp / "venv" / "bin" / "jaxlrl"), tmp / "run2", env)
        res["first_run_s"] = res["first_run"]["wall_s"]
        res["warm_run_s"] = res["warm_run"]["wall_s"]
        res["goal_met"] = res["first_run_s"] <= GOAL_S
        res["cache_note"] = (
            "first run: empty JAXLRL_CACHE_DIR (native kernels built, every program "
            "compiled); warm run: same cache folder (compiled programs from JAX's "
            "persistent compilation cache in $JAXLRL_CACHE_DIR/xla)"
        )
    finally:
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(json.dumps({k: v for k, v in res.items() if not isinstance(v, dict)}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
