"""``jaxlrl plan``: a latent-model checkpoint + a task file → policies, figures, exports."""
from __future__ import annotations

import argparse
import json
import time

from jaxlrl.commands._common import add_run_flags
from jaxlrl.errors import JaxlrlError


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "plan", help="plan punches for the tasks of a file on a fitted latent model",
        description="Loads a latent model (the --out folder of `jaxlrl fit`, or a run folder), "
                    "runs tasks x seeds learners in one batch, writes the policy checkpoint, "
                    "figures, punch animations, AMC/BVH exports and summary.json to --out.")
    p.add_argument("--model", required=True, help="folder written by `jaxlrl fit` (or its model/)")
    p.add_argument("--tasks", required=True, help="task file (.toml or .json)")
    p.add_argument("--seeds", type=int, default=None, help="learners per task (default: the "
                   "task file's `seeds`, else 32)")
    p.add_argument("--episodes", type=int, default=None, help="episodes per learner")
    p.add_argument("--grid", type=int, nargs=2, default=None, metavar=("NX", "NY"),
                   help="latent grid size (default 50 40)")
    p.add_argument("--out", required=True, help="run folder (must not exist or be empty)")
    add_run_flags(p, "plan")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from jaxlrl import latent
    from jaxlrl import plan as P
    from jaxlrl.commands._common import prepare_out, report
    from jaxlrl.taskfile import load_task_file

    t0 = time.perf_counter()
    task_file = load_task_file(args.tasks)  # validate before touching the output folder
    if args.seeds is not None and args.seeds < 1:
        raise JaxlrlError(f"expected a positive integer, got {args.seeds}", field="--seeds")
    if args.episodes is not None and args.episodes < 1:
        raise JaxlrlError(f"expected a positive integer, got {args.episodes}", field="--episodes")
    mdir = P.model_dir(args.model)
    model, meta = latent.load_model(mdir)
    dataset = P.dataset_from_model(model, meta)
    out = prepare_out(args.out, default_name="plan", resume=args.resume,
                      overwrite=args.overwrite, marker="config.json")
    learner = {} if args.episodes is None else {"episodes": args.episodes}
    cfg = P.PlanConfig(model=model.spec.model, seeds=args.seeds or task_file.seeds or 32,
                       grid_shape=tuple(args.grid or (50, 40)), learner=learner)
    if args.seeds is not None:
        task_file = type(task_file)(**{**task_file.__dict__, "seeds": args.seeds})
    if args.resume:
        saved = json.loads((out / "config.json").read_text())
        if saved.get("config") != cfg.to_dict() or saved.get("tasks") != task_file.to_dict():
            raise JaxlrlError("config or tasks differ from the interrupted run; resume with the "
                              "same arguments", file=out / "config.json")
    else:
        (out / "config.json").write_text(json.dumps(
            {"config": cfg.to_dict(), "tasks": task_file.to_dict(), "model": str(mdir)}, indent=2))
    grid = P.build_grid(model, dataset, cfg)
    result = P.plan(model, dataset, grid, task_file, cfg, progress=not args.json,
                    checkpoint_dir=out / "policies", resume=args.resume)
    summary = P.write_run(out, dataset, model, grid, result, cfg=cfg,
                          extra={"model_dir": str(mdir)}, animate=not args.no_animate)
    return report(out, summary, t0, as_json=args.json)
