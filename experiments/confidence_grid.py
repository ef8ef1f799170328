"""The paper's four tasks on the grid chosen from the data, with the confidence reference
measured on the planning grid itself and on the default grid's resolution (issue 22: "grid
and move limit chosen from the data").

Per capture of ``generality.py`` and the demo's data (a 200-iteration GPDM, the planner's
defaults otherwise, the exact optimum by value iteration, ``solver = "dp"``), three plans:

- ``default``: the 60 × 48 grid;
- ``rule``: the grid of :func:`jaxlrl.pipeline.space.data_grid_shape` (2 cells per median
  latent step), the reference on that grid (today's planner there);
- ``rule_reference_60x48``: the same grid, the reference measured on the 60 × 48 grid over
  the same box (``PlanConfig.confidence_grid``).

Per plan: the grid, the confident share of its states, each task's status, return, move
count, directness, largest pose step and where its least confident state falls among the
reference (``path_variance_quantile``), and the plan's seconds.

Run: ``python experiments/confidence_grid.py [--captures NAME ...]``; writes
``experiments/results/confidence_grid.json`` (``--captures``: those captures are replaced
in the file, the others kept).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _common import parser, write_json  # noqa: E402
from generality import FIT_ITERS, captures, task_rows, work_dir  # noqa: E402

from jaxlrl import motion  # noqa: E402
from jaxlrl import pipeline as P  # noqa: E402
from jaxlrl.pipeline.config import DEFAULT_GRID_SHAPE, PAPER_TASKS  # noqa: E402
from jaxlrl.pipeline.space import confidence_bound, data_grid_shape  # noqa: E402
from jaxlrl.pipeline.taskfile import parse_task_dict  # noqa: E402

#: Task-row keys kept per task.
KEYS = (
    "name",
    "status",
    "optimal_return",
    "path_length",
    "directness",
    "retractions",
    "max_pose_step",
    "path_variance_quantile",
    "unconfident_states",
)


def plan_row(model, ds, cfg) -> dict:
    """The paper's four tasks planned under ``cfg``: the grid, its confident share, a row
    per task (:data:`KEYS`) and the seconds."""
    t0 = time.perf_counter()
    grid = P.build_grid(model, ds, cfg)
    tf = parse_task_dict({"task": [dict(t) for t in PAPER_TASKS], "seeds": 1}, file="<paper>")
    res = P.plan(model, ds, grid, tf, cfg)
    rows = task_rows(res.summary()["tasks"], tf)
    bound = confidence_bound(grid, model.x)
    return {
        "grid_shape": list(cfg.grid_shape),
        "confidence_grid": None if cfg.confidence_grid is None else list(cfg.confidence_grid),
        "confidence_bound": bound,
        "confident_fraction": float(np.mean(np.asarray(grid.variance) <= bound)),
        "tasks": [{k: r.get(k) for k in KEYS} for r in rows],
        "seconds": time.perf_counter() - t0,
    }


def capture_entry(build) -> dict:
    """One capture: its fit and the three plans."""
    t0 = time.perf_counter()
    ds = build()
    base = P.PlanConfig(fit_iters=FIT_ITERS, solver="dp", seeds=1)
    model, _ = P.fit_latent(ds, base)
    rule = data_grid_shape(model)
    configs = {
        "default": base,
        "rule": P.PlanConfig(fit_iters=FIT_ITERS, solver="dp", seeds=1, grid_shape=rule),
        "rule_reference_60x48": P.PlanConfig(
            fit_iters=FIT_ITERS,
            solver="dp",
            seeds=1,
            grid_shape=rule,
            confidence_grid=DEFAULT_GRID_SHAPE,
        ),
    }
    plans = {name: plan_row(model, ds, cfg) for name, cfg in configs.items()}
    return {"plans": plans, "seconds": time.perf_counter() - t0}


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--captures", nargs="+", default=None, help="names from _captures.py")
    args = p.parse_args()
    demo = "the demo's data: the embedded generator, seed 0 (the defaults were chosen on it)"
    caps = {"demo": (demo, lambda: motion.load_dataset(motion.DataSource()), "")}
    caps.update(captures(work_dir()))
    path = Path(args.out) / "confidence_grid.json"
    out = {
        "fit_iters": FIT_ITERS,
        "solver": "dp",
        "tasks": "the paper's four boxes as written",
        "captures": {},
    }
    if args.captures and path.is_file():
        out["captures"] = json.loads(path.read_text())["captures"]
    for name in args.captures or list(caps):
        what, build, skipped = caps[name]
        if skipped:
            out["captures"][name] = {"what": what, "skipped": skipped}
            continue
        out["captures"][name] = {"what": what, **capture_entry(build)}
        plans = out["captures"][name]["plans"]
        print(name, {k: [t["status"] for t in v["tasks"]] for k, v in plans.items()}, flush=True)
        out["captures"] = {n: out["captures"][n] for n in caps if n in out["captures"]}
        write_json(path, out)


if __name__ == "__main__":
    main()
