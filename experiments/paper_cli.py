"""The paper's tasks on CMU 13 from the command line, as the README shows them.

Runs the README's three commands in a temporary folder — ``jaxlrl fit`` (GPDM, 200
iterations, both boxing takes), ``jaxlrl plan`` with the committed task file
``experiments/tasks/paper.toml`` (the paper's boxes, no offset), and the same plan with
``--solver dp`` (the exact optimum) — and tabulates both summaries.

Run: ``python experiments/paper_cli.py``; writes ``experiments/results/paper_cli_cmu.json``
(the two summaries' task rows and ``table_markdown``) and prints the Markdown table.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import RESULTS, write_json

from jaxlrl.paths import cmu_dir

TASKS = Path(__file__).resolve().parent / "tasks" / "paper.toml"
FIT_ITERS = 200
KEYS = (
    "name",
    "success_rate",
    "converged_episode",
    "converged_episode_p95",
    "path_length",
    "return_ratio",
    "max_pose_step",
    "path_variance_quantile",
    "terminal_is_new",
    "terminal_novelty",
)


def _jaxlrl(*argv: str) -> dict:
    """Runs one command with ``--json`` and returns its summary (the last stdout line)."""
    cmd = [sys.executable, "-m", "jaxlrl.cli", *argv, "--json"]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(argv[:1])} failed ({res.returncode}): {res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def _table(rows: dict[str, list[dict]]) -> str:
    lines = [
        "| solver | task | success | converged (median / p95) | moves | return / optimum "
        "| max step | var q | new (novelty) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for solver, tasks in rows.items():
        for t in tasks:
            lines.append(
                f"| {solver} | {t['name']} | {t['success_rate']:.0%} | "
                f"{t['converged_episode']:.0f} / {t['converged_episode_p95']:.0f} | "
                f"{t['path_length']} | {t['return_ratio']:.3f} | {t['max_pose_step']:.2f} | "
                f"{t['path_variance_quantile']:.2f} | {t['terminal_is_new']} "
                f"({t['terminal_novelty']:.2f}) |"
            )
    return "\n".join(lines)


def main() -> None:
    d = cmu_dir()
    with tempfile.TemporaryDirectory() as tmp:
        fit, plan, dp = (str(Path(tmp) / n) for n in ("cmu-fit", "cmu-plan", "cmu-dp"))
        amc = [str(d / "13_17.amc"), str(d / "13_18.amc")]
        _jaxlrl("fit", "--asf", str(d / "13.asf"), "--amc", *amc, "--iters", str(FIT_ITERS),
                "--out", fit)  # fmt: skip
        runs = {
            "sarsa": _jaxlrl(
                "plan", "--model", fit, "--tasks", str(TASKS), "--out", plan, "--no-animate"
            ),  # fmt: skip
            "dp": _jaxlrl(
                "plan",
                "--model",
                fit,
                "--tasks",
                str(TASKS),
                "--out",
                dp,
                "--solver",
                "dp",
                "--no-animate",
            ),  # fmt: skip
        }
    rows = {k: [{key: t[key] for key in KEYS} for t in s["tasks"]] for k, s in runs.items()}
    out = {
        "fit_iters": FIT_ITERS,
        "tasks_file": "experiments/tasks/paper.toml",
        "offset": runs["sarsa"]["offset"],
        "frame": runs["sarsa"]["frame"],
        "units": runs["sarsa"]["units"],
        "limited_moves": runs["sarsa"]["limited_moves"],
        "a_differs_from_b": runs["sarsa"].get("a_differs_from_b"),
        "plan_wall_s": {k: s["plan_wall_s"] for k, s in runs.items()},
        "tasks": rows,
        "table_markdown": _table(rows),
    }
    write_json(RESULTS / "paper_cli_cmu.json", out)
    print(out["table_markdown"])


if __name__ == "__main__":
    main()
