"""``jaxlrl fit``: fit a latent model to motion data and write a checkpoint + figure."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from jaxlrl.commands._common import add_bvh_flags, add_run_flags
from jaxlrl.errors import JaxlrlError
from jaxlrl.latent.fit import DEFAULT_MAX_ITERS, FitConfig
from jaxlrl.pipeline.config import DEFAULT_MODEL, MODELS

_FIT = FitConfig()


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "fit",
        help="fit a latent model (GPDM, GPLVM, back-constrained GPLVM, PCA)",
        description="Fits a latent model, writes DIR/model (checkpoint), DIR/latent_map.png, "
        "DIR/fit.json, and prints the objective and continuity metrics.",
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--synthetic",
        action="store_true",
        help="the embedded procedural punching dataset (default)",
    )
    src.add_argument("--asf", help="CMU skeleton file (with --amc)")
    p.add_argument("--amc", nargs="+", help="CMU take(s); segmented into punches first")
    src.add_argument(
        "--bvh", nargs="+", metavar="FILE", help="BVH take(s) of one rig; segmented into punches"
    )
    add_bvh_flags(p)
    p.add_argument("--model", choices=MODELS, default=DEFAULT_MODEL)
    p.add_argument("--latent-dim", type=int, default=2)
    p.add_argument(
        "--iters",
        type=int,
        default=None,
        help=f"iteration cap (default {DEFAULT_MAX_ITERS}); the fit stops earlier when it "
        f"converges: the objective fell by less than {_FIT.ftol:g} per iteration (relative) "
        f"over the last {_FIT.window} iterations, or the gradient vanished; fit.json records "
        "converged, iterations and stop_reason",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--restarts", type=int, default=1)
    p.add_argument(
        "--chunk-iters",
        type=int,
        default=None,
        help="iterations between checkpoints of fit_state (default 25)",
    )
    p.add_argument("--optimizer", choices=("lbfgs", "adam"), default="lbfgs")
    p.add_argument(
        "--sparse",
        type=int,
        default=None,
        metavar="M",
        help="sparse GPDM/GPLVM with M inducing points (0: exact GP; default: exact up to "
        "4000 frames, else 200 inducing points)",
    )
    p.add_argument("--variations", type=int, default=10, help="synthetic: variations per pattern")
    p.add_argument("--frames", type=int, default=40, help="synthetic: frames per sequence")
    p.add_argument("--out", required=True, help="output folder (must not exist or be empty)")
    add_run_flags(p, "fit", animate=False)
    p.set_defaults(func=run)


def _dataset(args):
    from jaxlrl import motion

    if args.bvh:
        if args.amc:
            raise JaxlrlError("give --bvh or --asf/--amc, not both", field="--bvh")
        for f in args.bvh:
            if not Path(f).is_file():
                raise JaxlrlError("file not found", file=f)
        ds, notes = motion.load_bvh_punches(
            args.bvh, units=args.units, effector=args.effector, up=args.up, facing=args.facing
        )
        if not args.json:
            for line in notes:
                print(f"bvh: {line}", flush=True)
        return ds
    if any(getattr(args, k) is not None for k in ("units", "effector", "up", "facing")):
        raise JaxlrlError(
            "--units, --effector, --up and --facing apply to --bvh input", field="--bvh"
        )
    if args.asf or args.amc:
        if not (args.asf and args.amc):
            raise JaxlrlError("real data needs both --asf and --amc", field="--asf/--amc")
        for f in [args.asf, *args.amc]:
            if not Path(f).is_file():
                raise JaxlrlError("file not found", file=f)
        return motion.load_cmu_punches(args.asf, args.amc)
    return motion.make_punching_dataset(
        seed=args.seed, n_variations=args.variations, n_frames=args.frames
    )


def run(args: argparse.Namespace) -> int:
    from jaxlrl import latent, pipeline
    from jaxlrl.compile_cache import enable_compile_cache

    enable_compile_cache()  # compiled programs persist across runs (jaxlrl/compile_cache.py)

    if args.iters is not None and args.iters < 1:
        raise JaxlrlError(f"--iters must be >= 1, got {args.iters}", field="--iters")
    if args.chunk_iters is not None and args.chunk_iters < 1:
        raise JaxlrlError(
            f"--chunk-iters must be >= 1, got {args.chunk_iters}", field="--chunk-iters"
        )
    ds = _dataset(args)
    kw = {} if args.iters is None else {"iters": args.iters}
    if args.chunk_iters is not None:
        kw["chunk_iters"] = args.chunk_iters
    cfg = latent.FitConfig(
        model=args.model,
        latent_dim=args.latent_dim,
        seed=args.seed,
        restarts=args.restarts,
        optimizer=args.optimizer,
        sparse=args.sparse,
        **kw,
    )
    m, _ = latent.choose_sparse(ds.Y.shape[0], ds.Y.shape[1], cfg)
    latent.check_memory(ds.Y.shape[0], ds.Y.shape[1], m, cfg)  # before the run folder
    result = pipeline.fit_run(
        ds,
        cfg,
        out=args.out,
        resume=args.resume,
        overwrite=args.overwrite,
        progress=not args.json,
        # stdout (stderr is kept for the one-line errors and signal messages); with --json
        # the choice is in the result's "approximation"
        log=(lambda line: None) if args.json else (lambda line: print(line, flush=True)),
    )
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{args.model}: objective {result['objective']:.4f} ({result['message']})")
        for k in ("rmse", "max_jump_ratio", "trustworthiness", "continuity"):
            print(f"  {k:16s} {result[k]:.4f}")
        print(f"wrote {result['out']}")
    sys.stdout.flush()
    return 0
