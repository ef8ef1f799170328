"""``jaxlrl sweep``: the cells of a sweep spec (fit + plan each) as Ray tasks, locally or on a
cluster, with resume; writes sweep.json, sweep.csv, sweep.png and report.html."""

from __future__ import annotations

import argparse
import json
import sys


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="run a study (a sweep spec of fits and plans) as Ray tasks, locally or on a cluster",
        description="Expands SPEC (TOML: axes of data, models, tasks, learner/reward overrides, "
        "grids) into cells, each a fit (shared by cells with the same data and fit settings) "
        "followed by a plan, runs them as Ray tasks and writes DIR/sweep.json, sweep.csv, "
        "sweep.png and report.html. Without --address a local Ray instance is started on this "
        "machine. Needs Ray: pip install 'jaxlrl[cluster]'.",
    )
    p.add_argument("spec", metavar="SPEC", help="sweep spec (.toml)")
    p.add_argument("--out", required=True, metavar="DIR", help="sweep folder (new, or --resume)")
    p.add_argument(
        "--address",
        metavar="ADDR",
        default=None,
        help="join this Ray cluster (HOST:PORT printed by `ray start --head`); default: a local "
        "Ray instance on this machine",
    )
    p.add_argument(
        "--max-parallel",
        type=int,
        default=None,
        metavar="N",
        help="most tasks in flight at once (default: as many as the cluster's CPUs admit)",
    )
    p.add_argument(
        "--resume", action="store_true", help="continue the sweep in DIR: run only unfinished cells"
    )
    p.add_argument("--json", action="store_true", help="print sweep.json's counts as one JSON line")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from jaxlrl import sweep

    spec = sweep.load_sweep_spec(args.spec)
    log = (lambda line: None) if args.json else (lambda line: print(line, flush=True))
    content = sweep.run_sweep(
        spec,
        args.out,
        address=args.address,
        max_parallel=args.max_parallel,
        resume=args.resume,
        log=log,
    )
    c = content["counts"]
    if args.json:
        print(json.dumps({"out": args.out, **c}))
    else:
        for row in content["cells"]:
            if row["status"] == "failed":
                print(f"failed {row['id']}: {row['error']}")
        print(
            f"{c['done']} of {c['cells']} cells done, {c['failed']} failed; wrote "
            f"{args.out}/sweep.json, sweep.csv, report.html"
        )
    sys.stdout.flush()
    return 0 if c["failed"] == 0 and c["missing"] == 0 else 1
