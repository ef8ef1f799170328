"""``jaxlrl demo``: the README's main job on the embedded dataset.

Embedded punching dataset → GPDM fit → 50×40 latent grid → the paper's four Figure-7 tasks
× 32 seeds in one batched call → figures, punch GIFs, AMC/BVH exports, checkpoints and
``summary.json`` in ``checkpoints/demo-<time>/`` (or ``--out``).
"""
from __future__ import annotations

import argparse
import json
import time

from jaxlrl.commands._common import add_run_flags
from jaxlrl.errors import JaxlrlError


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "demo", help="the main job: fit a GPDM on the embedded data and plan the paper's punches",
        description=__doc__.split("\n\n")[1] if __doc__ else None)
    p.add_argument("--out", default=None, help="run folder (default checkpoints/demo-<time>)")
    p.add_argument("--seeds", type=int, default=32, help="learners per task (default 32)")
    p.add_argument("--episodes", type=int, default=None, help="episodes per learner")
    p.add_argument("--fit-iters", type=int, default=30, help="GPDM optimiser iterations (default 30)")
    p.add_argument("--model", choices=("gpdm", "gplvm", "bc-gplvm", "pca"), default="gpdm")
    p.add_argument("--grid", type=int, nargs=2, default=(50, 40), metavar=("NX", "NY"))
    p.add_argument("--variations", type=int, default=10, help="sequences per pattern")
    add_run_flags(p, "demo")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from jaxlrl import plan as P
    from jaxlrl.commands._common import prepare_out, report

    t0 = time.perf_counter()
    for name in ("seeds", "episodes", "fit_iters", "variations"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise JaxlrlError(f"expected a positive integer, got {v}", field=f"--{name.replace('_', '-')}")
    learner = {} if args.episodes is None else {"episodes": args.episodes}
    cfg = P.PlanConfig(model=args.model, fit_iters=args.fit_iters, seeds=args.seeds,
                       grid_shape=tuple(args.grid), learner=learner,
                       data_variations=args.variations)
    task_file = P.demo_task_file(seeds=args.seeds)
    out = prepare_out(args.out, default_name="demo", resume=args.resume,
                      overwrite=args.overwrite, marker="config.json")
    if args.resume:
        saved = json.loads((out / "config.json").read_text())
        if saved.get("config") != cfg.to_dict():
            raise JaxlrlError("config differs from the interrupted run; resume with the same "
                              "arguments", file=out / "config.json")
    else:
        (out / "config.json").write_text(json.dumps(
            {"config": cfg.to_dict(), "tasks": task_file.to_dict()}, indent=2))
    log = (lambda *a: None) if args.json else (lambda *a: print(*a, flush=True))
    log(f"jaxlrl demo → {out}")
    dataset = P.load_dataset(cfg)
    log(f"data: embedded punching set, {dataset.n_sequences} sequences, "
        f"{dataset.n_frames} frames × {dataset.Y.shape[1]} channels")
    model, info, fit_s = P.fit_or_resume(out, dataset, cfg, progress=not args.json,
                                         resume=args.resume)
    log(f"fit: {cfg.model} objective {info['objective']:.1f} ({fit_s:.1f} s)")
    grid = P.build_grid(model, dataset, cfg)
    result = P.plan(model, dataset, grid, task_file, cfg, progress=not args.json,
                    checkpoint_dir=out / "policies", resume=args.resume)
    log(f"plan: {len(task_file.tasks)} tasks × {task_file.seeds} seeds in {result.wall_s:.1f} s")
    summary = P.write_run(out, dataset, model, grid, result, cfg=cfg,
                          extra={"fit": info, "fit_s": fit_s,
                                 "task_offset_note": P.DEMO_OFFSET_NOTE},
                          animate=not args.no_animate)
    return report(out, summary, t0, as_json=args.json,
                  note=f"boxes shifted by {list(task_file.offset)} (body frame, data units): "
                       f"{P.DEMO_OFFSET_NOTE}")
