"""Our GPLVM fit with GPy's objective on the bench data of ``bench_latent.py``, from several
starts of the pose kernel: the objective after 25, 50, 100 and ``--iters`` L-BFGS
iterations (no convergence test) and the first iteration at or below GPy's 100-evaluation
objective (``gpy_final_objective`` in ``results/bench_latent.json``).

Each start is ``(noise precision β, latent scale c)``: latents ``c · PCA`` (unit variance)
with the RBF's inverse squared width ``γ / c²``, the same function, a different point for
L-BFGS. GPy's start is ``β = 1, c = 1``.

``--gpdm-init``: instead, the default GPDM (``FitConfig(model="gpdm")``, no convergence
test) from its PCA start against the opt-in ``init="gplvm"`` start (the latents of a
``GPLVM_INIT_ITERS``-iteration GPLVM fit, its time counted), each compiled first: the
objective every ``--chunk`` iterations with wall and process-CPU seconds, and each start's
first wall/CPU seconds and iteration at or below the PCA start's objective after
``--target-iters`` (200, the demo's budget). Writes ``results/convergence_gpdm_init.json``.

Usage: ``python experiments/convergence_starts.py [--iters 150] [--starts 100,1 1,1 10,1]``,
``python experiments/convergence_starts.py --gpdm-init [--iters 400] [--target-iters 200]``
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

from jaxlrl import runtime

runtime.configure()  # XLA flags before the first computation
import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxlrl import motion  # noqa: E402
from jaxlrl.latent import FitConfig  # noqa: E402
from jaxlrl.latent.fit import gplvm_start, loop_blas_threads, make_fit, prepare  # noqa: E402
from jaxlrl.latent.likelihood import blas_threads  # noqa: E402

RESULTS = Path(__file__).parent / "results"


def _bench_data(n_target=1200):
    """The bench data of ``bench_latent.py``: the first whole sequences of the embedded
    dataset (12 variations) holding at most ``n_target`` frames."""
    ds = motion.make_punching_dataset(0, n_variations=12, n_frames=40)
    keep = int(np.searchsorted(np.cumsum(ds.seq_lengths), n_target, side="right"))
    ds = ds.subset(range(max(keep, 1)))
    return ds.Y, np.asarray(ds.seq_starts)


def _run(fns, prep, st0, beta, c, iters):
    p = st0.params
    ky = p.ky._replace(
        log_beta=jnp.full_like(p.ky.log_beta, np.log(beta)),
        log_gamma=p.ky.log_gamma - 2 * np.log(c),
    )
    p = p._replace(x=p.x * c, ky=ky)
    st = st0._replace(params=p, good=p, opt_state=fns.reset(p))
    t = time.perf_counter()
    with blas_threads(loop_blas_threads(prep.spec, 1)):
        out = fns.run_batched(st, prep.data, jnp.asarray(iters, jnp.int32))
        hist = np.asarray(out.history[0])
    return hist, time.perf_counter() - t


def _clocks() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def _traced(fns, prep, st, iters: int, chunk: int, t0: tuple) -> list:
    """Runs ``st`` to ``iters`` in chunks: ``[(wall s, CPU s since t0, iterations, objective)]``."""
    pts = []
    with blas_threads(loop_blas_threads(prep.spec, 1)):
        for until in range(chunk, iters + chunk, chunk):
            st = fns.run_batched(st, prep.data, jnp.asarray(min(until, iters), jnp.int32))
            v = float(np.asarray(st.value)[0])
            w, c = _clocks()
            pts.append((w - t0[0], c - t0[1], int(np.asarray(st.it)[0]), v))
    return pts


def _gpdm_start(fns, prep, x0):
    keys = jax.random.split(jax.random.key(0), 1)
    return fns.init_batched(keys, prep.data, jnp.asarray(x0))


def gpdm_init(args) -> int:
    """``--gpdm-init`` (see the module docstring)."""
    y, s = _bench_data()
    base = FitConfig(model="gpdm", iters=args.iters, ftol=0.0, gtol=0.0)
    cfgs = {"pca_whiten": base, "gplvm": dataclasses.replace(base, init="gplvm")}
    prep = prepare(y, s, base)
    fns = make_fit(base, prep.spec)
    st = _gpdm_start(fns, prep, prep.x0)
    fns.run_batched(st, prep.data, jnp.asarray(0, jnp.int32))  # compile the loop
    gplvm_start(y, s, cfgs["gplvm"])  # compile the GPLVM start's loop
    res = {"n": int(y.shape[0]), "iters": args.iters, "chunk": args.chunk}
    res["load_average_before"] = list(os.getloadavg())
    for name, cfg in cfgs.items():
        t0 = _clocks()
        x0 = gplvm_start(y, s, cfg) if name == "gplvm" else prep.x0
        w, c = _clocks()
        pts = _traced(fns, prep, _gpdm_start(fns, prep, x0), args.iters, args.chunk, t0)
        res[name] = {"start_wall_s": w - t0[0], "start_cpu_s": c - t0[1], "trace": pts}
        print(name, pts[-1], flush=True)
    target = next(v for _, _, it, v in res["pca_whiten"]["trace"] if it >= args.target_iters)
    res["target_iters"], res["target_objective"] = args.target_iters, target
    for name in cfgs:
        hit = next((p for p in res[name]["trace"] if p[3] <= target), None)
        res[name]["to_target"] = None if hit is None else dict(zip(("wall_s", "cpu_s", "it"), hit))
    res["load_average_after"] = list(os.getloadavg())
    out = RESULTS / "convergence_gpdm_init.json"
    out.write_text(json.dumps(res, indent=2))
    print(json.dumps({k: res[k]["to_target"] for k in cfgs}, indent=2), "target", target)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iters", type=int, default=None, help="150; --gpdm-init: 400")
    ap.add_argument("--starts", nargs="+", default=["100,1", "1,1", "10,1"], help="beta,c")
    ap.add_argument("--gpdm-init", action="store_true", help="PCA vs GPLVM start of the GPDM")
    ap.add_argument("--target-iters", type=int, default=200)
    ap.add_argument("--chunk", type=int, default=10)
    args = ap.parse_args(argv)
    if args.gpdm_init:
        args.iters = args.iters or 400
        return gpdm_init(args)
    args.iters = args.iters or 150
    target = json.loads((RESULTS / "bench_latent.json").read_text())["gpy_final_objective"]
    y, s = _bench_data()
    cfg = FitConfig(
        model="gplvm",
        iters=args.iters,
        bias=False,
        x_prior=False,
        init_noise=0.0,
        ftol=0.0,
        gtol=0.0,
    )
    prep = prepare(y, s, cfg)
    fns = make_fit(cfg, prep.spec)
    st0 = fns.init_batched(jax.random.split(jax.random.key(0), 1), prep.data, jnp.asarray(prep.x0))
    print(f"N={y.shape[0]} target {target:.1f} load {os.getloadavg()}", flush=True)
    for start in args.starts:
        beta, c = (float(v) for v in start.split(","))
        hist, sec = _run(fns, prep, st0, beta, c, args.iters)
        hit = np.nonzero(hist <= target)[0]
        at = " ".join(
            f"{k}:{hist[k - 1]:.0f}" for k in (25, 50, 100, args.iters) if k <= args.iters
        )
        first = int(hit[0]) + 1 if hit.size else None
        print(f"beta={beta:g} c={c:g} f0={hist[0]:.0f} {at} first<=target {first} ({sec:.1f} s)")
    print(f"load {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
