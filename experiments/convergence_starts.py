"""Our GPLVM fit with GPy's objective on the bench data of ``bench_latent.py``, from several
starts of the pose kernel: the objective after 25, 50, 100 and ``--iters`` L-BFGS
iterations (no convergence test) and the first iteration at or below GPy's 100-evaluation
objective (``gpy_final_objective`` in ``results/bench_latent.json``).

Each start is ``(noise precision β, latent scale c)``: latents ``c · PCA`` (unit variance)
with the RBF's inverse squared width ``γ / c²``, the same function, a different point for
L-BFGS. GPy's start is ``β = 1, c = 1``.

Usage: ``python experiments/convergence_starts.py [--iters 150] [--starts 100,1 1,1 10,1]``
"""

from __future__ import annotations

import argparse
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
from jaxlrl.latent.fit import loop_blas_threads, make_fit, prepare  # noqa: E402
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iters", type=int, default=150)
    ap.add_argument("--starts", nargs="+", default=["100,1", "1,1", "10,1"], help="beta,c")
    args = ap.parse_args(argv)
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
