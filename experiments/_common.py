"""Shared set-up of the experiment scripts (not an algorithm: data choice and output paths)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from jaxlrl import runtime

runtime.configure()  # XLA flags before the first computation (see jaxlrl/runtime.py)

RESULTS = Path(__file__).resolve().parent / "results"


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument(
        "--data",
        choices=("synthetic", "cmu"),
        default="synthetic",
        help="embedded generator or CMU subject 13 (from $JAXLRL_CMU_DIR)",
    )
    p.add_argument("--out", default=str(RESULTS), help="results folder")
    p.add_argument("--iters", type=int, default=None, help="fit iterations")
    p.add_argument("--quick", action="store_true", help="small, fast settings")
    return p


def plan_config(args, **kw):
    from jaxlrl.paths import cmu_dir
    from jaxlrl.pipeline import PlanConfig

    if args.data == "cmu":
        d = cmu_dir()
        kw.update(
            data="cmu", asf=str(d / "13.asf"), amc=(str(d / "13_17.amc"), str(d / "13_18.amc"))
        )
    if args.quick:
        kw.setdefault("data_variations", 4)
    return PlanConfig(fit_iters=args.iters, **kw)


def write_json(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=2, default=float))
    print(f"wrote {path}")
