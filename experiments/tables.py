"""The README's calibration tables, printed as Markdown from the committed results JSON.

Run: ``python experiments/tables.py [--data synthetic|cmu]`` after ``calibrate.py``; reads
``experiments/results/calibrate_<data>.json`` (nothing is recomputed).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def _cell(t: dict) -> str:
    ratio = "—" if t["return_ratio"] is None else f"{t['return_ratio']:.2f}"
    return (
        f"{t['success_rate']:.0%} / {ratio} / {t['path_variance_quantile']:.2f} / "
        f"{t['max_pose_step']:.1f} / {t['converged_episode']:.0f} / {t['converged_by_100']:.0%}"
    )


def calibration_table(rows: list[dict], first: str) -> str:
    names = [t["name"] for t in rows[0]["tasks"]]
    lines = [f"| {first} | " + " | ".join(f"({n})" for n in names) + " |"]
    lines.append("|---" * (len(names) + 1) + "|")
    for r in rows:
        lines.append(f"| {r['label']} | " + " | ".join(_cell(t) for t in r["tasks"]) + " |")
    return "\n".join(lines)


def optimum_table(d: dict) -> str:
    names = [t["name"] for t in d["settings"][0]["tasks"]]
    lines = ["| optimum of | " + " | ".join(f"({n})" for n in names) + " |"]
    lines.append("|---" * (len(names) + 1) + "|")
    for r in d["settings"]:
        cells = [
            f"{t['optimum_path']['path_variance_quantile']:.2f} / "
            f"{t['optimum_path']['max_pose_step']:.1f} / {t['optimum_path']['moves']}"
            for t in r["tasks"]
        ]
        lines.append(f"| {r['label']} | " + " | ".join(cells) + " |")
    for g in d.get("grids", []):
        cells = [
            "unreachable"
            if "unreachable" in t
            else f"{t['path_variance_quantile']:.2f} / {t['max_pose_step']:.1f} / {t['moves']}"
            for t in g["tasks"]
        ]
        shape = "×".join(str(n) for n in g["grid_shape"])
        limit = g.get("max_move_step")
        moves = "no move limit" if limit is None else f"moves ≤ {limit:g} frame steps"
        lines.append(f"| planner's reward, {shape} grid, {moves} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", choices=("synthetic", "cmu"), default="synthetic")
    args = p.parse_args()
    d = json.loads((RESULTS / f"calibrate_{args.data}.json").read_text())
    print(calibration_table(d["settings"], "reward"), end="\n\n")
    print(calibration_table(d["learners"], "learner"), end="\n\n")
    print(optimum_table(d))


if __name__ == "__main__":
    main()
