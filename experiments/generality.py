"""Generality: the planner's defaults on captures they were not chosen on.

One set of defaults (the planner's: adaptive episode budget, the reaching bonus, the move
limit), no per-capture tuning, over every capture buildable without downloads
(``experiments/_captures.py``): CMU 13_17 alone, 13_18 alone, both; CMU 13 re-rigged as a
BVH of another rig (Mixamo-style names, cm, ZXY channels, 60 fps, a header one frame short);
CMU 13 with its yaw turning through the take; the embedded generator with other seeds, body
proportions (0.85×, 1.15×) and speeds (0.5×, 2×). Per capture: the paper's four boxes plus
64 boxes of the paper's size (task (a)'s target, 4 × 3 × 5 inches) centred on effector
positions sampled from the capture's confident grid states the guard pose can reach in the
plan's own move graph (the move limit applied: :func:`jaxlrl.pipeline.sample_tasks`), half
with one obstacle box between start and target, all planned in one batched call
(``pipeline.plan``), then checked against value iteration on the same rewards. The same
rows come from ``jaxlrl sweep`` over the spec :func:`sweep_spec` writes
(``experiments/generality_sweep.py``).

Reported per capture: status counts, success, return ÷ optimum, settled episode, directness,
retractions, wall time; per task the row of ``summary.json``.

Run: ``python experiments/generality.py [--quick] [--captures NAME ...] [--resume]``;
writes ``experiments/results/generality.json`` (``--quick``: ``generality_quick.json``)
after every capture (``--resume`` keeps the captures already there).
"""

from __future__ import annotations

import json
import os
import tempfile
import time
import warnings
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import _captures  # noqa: E402
import numpy as np  # noqa: E402
from _common import parser, write_json
from tables import generality_table  # noqa: E402

from jaxlrl import motion, rl  # noqa: E402
from jaxlrl import pipeline as P  # noqa: E402
from jaxlrl.errors import JaxlrlError  # noqa: E402
from jaxlrl.pipeline.config import (  # noqa: E402
    DEFAULT_GRID_SHAPE,
    DEFAULT_MAX_MOVE_STEP,
    DEFAULT_MOVE_LIMIT_RULE,
    PAPER_TASKS,
    learner_config,
    reward_config,
)
from jaxlrl.pipeline.plan import STATUSES  # noqa: E402
from jaxlrl.pipeline.targets import PAPER_BOX_SIZE  # noqa: E402
from jaxlrl.pipeline.taskfile import parse_task_dict  # noqa: E402

#: Fit budget of every capture (the README's results use 200).
FIT_ITERS = 200
#: Sampled boxes per capture (half with an obstacle).
SAMPLED = 64
#: The paper's box size (task (a)'s target, inches).
BOX_SIZE = PAPER_BOX_SIZE


def captures(work: str | os.PathLike) -> dict:
    """Capture name → ``(what it is, a function building its Dataset, why it was skipped)``:
    the list of ``experiments/_captures.py``, each read like a user's file
    (:func:`jaxlrl.motion.load_dataset`)."""
    return {
        c.name: (c.what, (lambda src=c.source: motion.load_dataset(src)), c.skipped)
        for c in _captures.captures(work)
    }


def _toml_value(v) -> str:
    """A TOML value of a string, number, flag or list of them (JSON's spelling is TOML's)."""
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(float(v) if isinstance(v, np.floating) else v)


def sweep_spec(caps, *, iters, sampled, seeds, learner=None, name="generality") -> str:
    """The sweep spec (TOML text) whose cells are :func:`capture_row`'s for the captures
    ``caps`` (``_captures.Capture`` values): one ``[[data]]`` table per capture, one GPDM
    fit of ``iters`` iterations, the paper's four boxes plus ``sampled`` reachable boxes
    (seed 0, the paper's size, every second one with an obstacle), ``seeds`` learners per
    task, ``learner`` overrides (none: the planner's)."""
    lines = [f'name = "{name}"', ""]
    for c in caps:
        lines.append("[[data]]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in _captures.data_entry(c).items()]
        lines.append("")
    size = _toml_value(list(BOX_SIZE))
    lines += ["[[model]]", 'name = "gpdm"', 'kind = "gpdm"', f"iters = {int(iters)}", ""]
    lines += ["[[tasks]]", 'name = "generality"', "paper = true", f"seeds = {int(seeds)}"]
    lines += [f"sample = {{ n = {int(sampled)}, seed = 0, size = {size}, obstacles = 0.5 }}", ""]
    lines += ["[[learner]]", 'name = "planner"']
    lines += [f"{k} = {_toml_value(v)}" for k, v in (learner or {}).items()]
    return "\n".join(lines) + "\n"


def task_rows(rows: list[dict], task_file) -> list[dict]:
    """A plan's ``summary.json`` task rows with the benchmark's two columns added: the
    task's obstacle count and whether it is one of the paper's four boxes."""
    for row, task in zip(rows, task_file.tasks, strict=True):
        row["obstacles"] = len(task.obstacles)
        row["paper_task"] = row["name"] in {"a", "b", "c", "d"}
    return rows


def sweep_rows(sweep_dir) -> dict:
    """Capture name → ``{"tasks", "summary"}`` (:func:`capture_row`'s numbers) of a finished
    ``jaxlrl sweep`` over :func:`sweep_spec`: each cell's run folder read back."""
    sweep_dir = Path(sweep_dir)
    out = {}
    for cell in json.loads((sweep_dir / "sweep.json").read_text())["cells"]:
        name = cell["data"]
        if cell["status"] != "done":
            out[name] = {"error": cell.get("error", cell["status"])}
            continue
        run = P.RunDir.open(sweep_dir / "cells" / cell["id"])
        rows = task_rows(json.loads(run.summary_path.read_text())["tasks"], run.read_config()[1])
        out[name] = {"summary": capture_summary(rows), "tasks": rows}
    return out


def work_dir() -> Path:
    """Where the built captures (re-rigged BVHs, turning takes) are written."""
    return Path(tempfile.gettempdir()) / f"jaxlrl-generality-{os.getuid()}"


def _portable(message: str) -> str:
    """``message`` with this machine's work folder written as ``<work>``."""
    return message.replace(str(work_dir()), "<work>")


def capture_row(name, build, *, iters, sampled, seeds, learner=None) -> dict:
    """One capture's entry of the results: ``build()``'s dataset fitted with ``iters``
    iterations, the paper's four boxes and ``sampled`` boxes of :func:`jaxlrl.pipeline.
    sample_tasks` (seed 0, the paper's box size, every second one with an obstacle) planned
    with ``seeds`` learners per task (``learner``: overrides of the planner's learner, for a
    shorter check; the benchmark uses none)."""
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ds = build()
    cfg = P.PlanConfig(fit_iters=iters, seeds=seeds, learner=learner_config(learner))
    model, info = P.fit_latent(ds, cfg)
    t_fit = time.perf_counter() - t0
    grid = P.build_grid(model, ds, cfg)
    drawn, sample_error = _drawn(model, ds, grid, cfg, sampled)
    tasks = [dict(t) for t in PAPER_TASKS] + drawn
    tf = parse_task_dict({"task": tasks, "seeds": seeds}, file=f"<generality {name}>")
    t1 = time.perf_counter()
    res = P.plan(model, ds, grid, tf, cfg)
    t_plan = time.perf_counter() - t1
    summary = res.summary()
    rows = task_rows(summary["tasks"], tf)
    return {
        "load_warnings": sorted({_portable(str(w.message))[:200] for w in caught}),
        "sample_error": sample_error,
        "limited_moves": summary["limited_moves"],
        "move_limit": summary["move_limit"],
        "frames": int(ds.Y.shape[0]),
        "sequences": int(ds.n_sequences),
        "fit_iters": iters,
        "fit_s": t_fit,
        "plan_wall_s": t_plan,
        "episodes_cap": res.learner_config.episodes,
        "summary": capture_summary(rows),
        "tasks": rows,
    }


def _drawn(model, ds, grid, cfg, sampled: int) -> tuple[list[dict], str | None]:
    """The sampled boxes, or none and why (a capture whose start reaches no confident state
    beyond a box's size: the paper's four tasks are still planned and reported)."""
    try:
        kw = {"n": sampled, "seed": 0, "size": BOX_SIZE, "obstacles": 0.5}
        return P.sample_tasks(model, ds, grid, cfg, **kw), None
    except JaxlrlError as err:
        return [], str(err)


def capture_summary(rows) -> dict:
    """The per-capture figures the issue asks for (reachable tasks only, where it says so)."""
    reach = [r for r in rows if r["status"] != "unreachable"]
    free = [r for r in reach if r["obstacles"] == 0 and r["directness"] is not None]
    counts = {s: sum(r["status"] == s for r in rows) for s in STATUSES}
    ratio = [r["return_ratio"] for r in reach if r["return_ratio"] is not None]

    def frac(xs):
        return float(np.mean(xs)) if xs else None

    return {
        "tasks": len(rows),
        "status_counts": counts,
        "reachable": len(reach),
        "success_rate_min": min((r["success_rate"] for r in reach), default=None),
        "success_ge_0.95": frac([r["success_rate"] >= 0.95 for r in reach]),
        "return_ratio_min": min(ratio, default=None),
        "return_ratio_ge_0.99": frac([x >= 0.99 for x in ratio]),
        "never_punch_optimum": sum(r["return_ratio"] is None for r in reach),
        "settled_episode_p95_median": frac([r["converged_episode_p95"] for r in reach]),
        "episodes_run": max((r["episodes_run"] for r in rows), default=0),
        "directness_median_no_obstacle": (
            float(np.median([r["directness"] for r in free])) if free else None
        ),
        "retractions_zero_fraction_no_obstacle": frac([r["retractions"] == 0 for r in free]),
        "unreachable_with_nearest": sum(
            r["status"] == "unreachable" and r["nearest_reachable"] is not None for r in rows
        ),
    }


def _header(seeds: int, quick: bool) -> dict:
    load = Path("/proc/loadavg")
    return {
        "note": "one set of defaults (the planner's), no per-capture tuning; boxes in the "
        "paper's reading (inches from the pelvis)",
        "defaults": {
            "learner": learner_config().to_dict(),
            "reward": reward_config().to_dict(),
            "grid_shape": list(DEFAULT_GRID_SHAPE),
            "max_move_step": DEFAULT_MAX_MOVE_STEP,
            "move_limit_rule": DEFAULT_MOVE_LIMIT_RULE,
        },
        "seeds": seeds,
        "quick": bool(quick),
        "loadavg_start": load.read_text().split()[:3] if load.exists() else None,
        "captures": {},
    }


def same_defaults(old: dict | None, new: dict) -> bool:
    """Whether two results' ``defaults`` plan alike: learner and reward read through their
    configs (a field an older file lacks reads as its default, e.g. ``line_cost`` 0), grid
    and move limit equal."""
    if not isinstance(old, dict):
        return False
    try:
        configs = all(
            cls.from_dict(old[key]) == cls.from_dict(new[key])
            for key, cls in (("learner", rl.LearnerConfig), ("reward", rl.RewardConfig))
        )
    except (KeyError, TypeError, JaxlrlError):
        return False
    rest = ("grid_shape", "max_move_step", "move_limit_rule")
    return configs and all(old.get(k) == new.get(k) for k in rest)


def main():
    p = parser(__doc__.split("\n\n")[0])
    p.add_argument("--captures", nargs="+", default=None, help="names from _captures.py")
    p.add_argument("--seeds", type=int, default=32)
    p.add_argument("--table", action="store_true", help="print the table of the results JSON")
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep the captures already in the results JSON (same defaults) and run the rest",
    )
    args = p.parse_args()
    path = Path(args.out) / ("generality_quick.json" if args.quick else "generality.json")
    if args.table:
        print(generality_table(json.loads(path.read_text())))
        return
    caps = captures(work_dir())
    names = args.captures or list(caps)
    unknown = sorted(set(names) - set(caps))
    if unknown:
        p.error(f"unknown capture(s) {unknown}; expected names from {sorted(caps)}")
    seeds = 4 if args.quick else args.seeds
    out = _header(seeds, args.quick)
    if args.resume and path.exists():
        old = json.loads(path.read_text())
        if same_defaults(old.get("defaults"), out["defaults"]) and old.get("seeds") == seeds:
            out["captures"] = old.get("captures", {})
    for name in names:
        what, build, skipped = caps[name]
        if name in out["captures"] and "summary" in out["captures"][name]:
            continue
        if skipped:
            out["captures"][name] = {"what": what, "skipped": skipped}
            continue
        print(f"capture {name} ...", flush=True)
        row = capture_row(
            name,
            build,
            iters=30 if args.quick else FIT_ITERS,
            sampled=8 if args.quick else SAMPLED,
            seeds=seeds,
        )
        out["captures"][name] = {"what": what, **row}
        out["captures"] = {n: out["captures"][n] for n in caps if n in out["captures"]}
        print(name, out["captures"][name]["summary"], flush=True)
        write_json(path, out)  # what is done so far survives an interruption
    load = Path("/proc/loadavg")
    out["loadavg_end"] = load.read_text().split()[:3] if load.exists() else None
    write_json(path, out)


if __name__ == "__main__":
    main()
