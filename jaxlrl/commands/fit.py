"""``jaxlrl fit``: fit a latent model to motion data and write a checkpoint + figure."""
from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import sys
from pathlib import Path

from jaxlrl.commands._common import add_run_flags, prepare_out
from jaxlrl.errors import JaxlrlError


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "fit", help="fit a latent model (GPDM, GPLVM, back-constrained GPLVM, PCA)",
        description="Fits a latent model, writes DIR/model (checkpoint), DIR/latent_map.png, "
                    "DIR/fit.json, and prints the objective and continuity metrics.")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--synthetic", action="store_true",
                     help="the embedded procedural punching dataset (default)")
    src.add_argument("--asf", help="CMU skeleton file (with --amc)")
    p.add_argument("--amc", nargs="+", help="CMU take(s); segmented into punches first")
    p.add_argument("--model", choices=("gpdm", "gplvm", "bc-gplvm", "pca"), default="gpdm")
    p.add_argument("--latent-dim", type=int, default=2)
    p.add_argument("--iters", type=int, default=None, help="optimiser iterations")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--restarts", type=int, default=1)
    p.add_argument("--chunk-iters", type=int, default=None,
                   help="iterations between checkpoints of fit_state (default 25)")
    p.add_argument("--optimizer", choices=("lbfgs", "adam"), default="lbfgs")
    p.add_argument("--variations", type=int, default=10,
                   help="synthetic: variations per pattern")
    p.add_argument("--frames", type=int, default=40, help="synthetic: frames per sequence")
    p.add_argument("--out", required=True, help="output folder (must not exist or be empty)")
    add_run_flags(p, "fit", animate=False)
    p.set_defaults(func=run)


def _dataset(args):
    from jaxlrl import motion

    if args.asf or args.amc:
        if not (args.asf and args.amc):
            raise JaxlrlError("real data needs both --asf and --amc", field="--asf/--amc")
        for f in [args.asf, *args.amc]:
            if not Path(f).is_file():
                raise JaxlrlError("file not found", file=f)
        return motion.load_cmu_punches(args.asf, args.amc)
    return motion.make_punching_dataset(seed=args.seed, n_variations=args.variations,
                                        n_frames=args.frames)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from jaxlrl import latent
    from jaxlrl.latent.predict import grid_points

    if args.iters is not None and args.iters < 1:
        raise JaxlrlError(f"--iters must be >= 1, got {args.iters}", field="--iters")
    if args.chunk_iters is not None and args.chunk_iters < 1:
        raise JaxlrlError(f"--chunk-iters must be >= 1, got {args.chunk_iters}",
                          field="--chunk-iters")
    ds = _dataset(args)
    out = prepare_out(args.out, default_name="fit", resume=args.resume,
                      overwrite=args.overwrite, marker="fit_state", resume_empty=True)
    kw = {} if args.iters is None else {"iters": args.iters}
    if args.chunk_iters is not None:
        kw["chunk_iters"] = args.chunk_iters
    cfg = latent.FitConfig(model=args.model, latent_dim=args.latent_dim, seed=args.seed,
                           restarts=args.restarts, optimizer=args.optimizer, **kw)
    state_dir = out / "fit_state"
    initial = (latent.restore_fit_state(state_dir, cfg, ds.Y, ds.seq_starts)
               if args.resume else None)
    save = latent.fit_checkpointer(state_dir, cfg)
    with contextlib.nullcontext() if args.json else latent.tqdm_progress(cfg) as bar:
        model, info = latent.fit(ds.Y, ds.seq_starts, cfg, initial=initial,
                                 on_chunk=latent.chain(bar, save))
    x = np.asarray(model.x)
    mean, _ = latent.predict(model, x)
    metrics = latent.continuity_metrics(ds.Y, x, ds.seq_starts, Y_rec=np.asarray(mean))
    result = {"model": args.model, "objective": info.objective, **metrics,
              "n_iters": info.n_iters, "converged": info.converged, "message": info.message,
              "n": int(x.shape[0]), "d": int(ds.Y.shape[1]), "latent_dim": args.latent_dim,
              "out": str(out)}
    if (out / "model").exists():  # only reachable with --resume: the fit is re-finalised
        shutil.rmtree(out / "model")
    latent.save_model(out / "model", model, config=cfg, dataset_meta=ds.meta_dict(),
                      extra={k: v for k, v in result.items() if k != "out"})
    from jaxlrl.viz.latent import pattern_groups, plot_latent_map

    var_grid = None
    if args.latent_dim == 2:
        gx, gy, pts = grid_points(x, shape=(50, 40), margin=0.1)
        _, var = latent.predict(model, pts)
        var_grid = (gx, gy, np.asarray(var))
    groups = pattern_groups(ds)
    fig = plot_latent_map(x, ds.seq_starts, groups=groups, var_grid=var_grid,
                          title=f"{args.model} latent space (objective {info.objective:.1f})")
    fig.savefig(out / "latent_map.png", dpi=100)
    (out / "fit.json").write_text(json.dumps(result, indent=2))
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{args.model}: objective {info.objective:.4f} ({info.message})")
        for k in ("rmse", "max_jump_ratio", "trustworthiness", "continuity"):
            print(f"  {k:16s} {metrics[k]:.4f}")
        print(f"wrote {out}")
    sys.stdout.flush()
    return 0
