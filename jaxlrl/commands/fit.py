"""``jaxlrl fit``: fit a latent model to motion data and write a checkpoint + figure."""

from __future__ import annotations

import argparse
import json
import sys

from jaxlrl.commands._common import add_bvh_flags, add_run_flags
from jaxlrl.errors import JaxlrlError
from jaxlrl.latent.fit import DEFAULT_MAX_ITERS, FitConfig
from jaxlrl.latent.gpdm import W_UPDATES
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
    p.add_argument(
        "--w-update",
        choices=W_UPDATES,
        default="joint",
        help="GPDM channel scales W: 'joint' (optimised with the rest, the default) or "
        "'profile' (closed form at every evaluation: a faster descent)",
    )
    p.add_argument("--variations", type=int, default=10, help="synthetic: variations per pattern")
    p.add_argument("--frames", type=int, default=40, help="synthetic: frames per sequence")
    p.add_argument("--out", required=True, help="output folder (must not exist or be empty)")
    add_run_flags(p, "fit", animate=False)
    p.set_defaults(func=run)


def _dataset(args):
    """The dataset the flags name, read through the one data-source seam."""
    from jaxlrl import motion

    rig = {k: getattr(args, k) for k in ("units", "effector", "up", "facing")}
    if args.bvh:
        if args.amc:
            raise JaxlrlError("give --bvh or --asf/--amc, not both", field="--bvh")
        source = motion.DataSource(kind="bvh", bvh=tuple(args.bvh), **rig)
    elif any(v is not None for v in rig.values()):
        raise JaxlrlError(
            "--units, --effector, --up and --facing apply to --bvh input", field="--bvh"
        )
    elif args.asf or args.amc:
        if not (args.asf and args.amc):
            raise JaxlrlError("real data needs both --asf and --amc", field="--asf/--amc")
        source = motion.DataSource(kind="asf_amc", asf=args.asf, amc=tuple(args.amc))
    else:
        source = motion.DataSource(
            kind="embedded", seed=args.seed, variations=args.variations, frames=args.frames
        )
    ds = motion.load_dataset(source)
    if not args.json:
        for line in ds.notes:
            print(f"{source.kind}: {line}", flush=True)
    return ds


def run(args: argparse.Namespace) -> int:
    from jaxlrl import latent, pipeline
    from jaxlrl.compile_cache import enable_compile_cache
    from jaxlrl.pipeline import limits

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
        w_update=args.w_update,
        **kw,
    )
    m, _ = latent.choose_sparse(ds.Y.shape[0], ds.Y.shape[1], cfg)
    latent.check_memory(ds.Y.shape[0], ds.Y.shape[1], m, cfg)  # before the run folder
    limits.check_fit_restarts(limits.restarts_of(cfg, *ds.Y.shape, inducing=m))  # likewise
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
