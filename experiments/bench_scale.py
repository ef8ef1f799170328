"""Benchmark: fit cost against data size — exact GPLVM, exact GPDM, sparse GPDM (M = 200)
and GPy's sparse GPLVM (``GPy.models.SparseGPLVM``, M = 200), per size N, in the same run.

Writes ``experiments/results/bench_scale.json`` and ``bench_scale.png``. Every (method, N)
runs in its own subprocess (``--worker``), so each peak resident memory (``ru_maxrss``) is
that fit's own. Data: the embedded generator with more variations per pattern (the first
whole 40-frame sequences holding at most N frames); ``--cmu`` adds the concatenated CMU
13 takes (punches found by the segmenter).

Seconds per iteration are L-BFGS iterations (line-search evaluations included), after the
compilation (timed apart, ``compile_s``): ours by the jitted loop the fit runs
(``make_fit(...).run_batched``), GPy's by SciPy's L-BFGS-B on its objective and gradient
(``nit`` iterations). The sparse GPDM runs ``--iters`` iterations (default 200), so
``sparse_gpdm_fit_s`` (compilation + those iterations) is what its fit's loop costs: the
goal is N = 10⁴ in < 60 s with < 2 GB peak. GPy runs ``--gpy-iters`` (default 30).
Exact models run a few iterations (their ``O(N³)`` iterations are long) and are skipped
above ``--exact-max`` frames (null, with the reason).

The whole command ``jaxlrl fit --synthetic --variations 84 --sparse 200 --json`` (N ≈ 10⁴,
its default cap and convergence test) is timed end to end in a subprocess
(``sparse_command_s``, with its ``fit.json`` — ``n_iters``, ``converged``, ``stop_reason``,
``fit_seconds`` — and the load average; goal ≤ 40 s); ``--command-only`` runs just that and
merges it into the existing JSON (``--w-update-profile``: the same command with
``--w-update profile``, as ``sparse_command_profile``).

Usage: ``python experiments/bench_scale.py [--quick] [--sizes 300 1000 ...] [--command-only]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
METHODS = ("exact_gplvm", "exact_gpdm", "sparse_gpdm", "gpy_sparse_gplvm")
M_INDUCING = 200


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _data(n: int | None, cmu: bool):
    from jaxlrl import motion

    if cmu:
        from jaxlrl.paths import cmu_dir

        d = cmu_dir()
        ds = motion.load_cmu_punches(d / "13.asf", [d / "13_17.amc", d / "13_18.amc"])
        return ds.Y, ds.seq_starts
    per = 3 * 40
    ds = motion.make_punching_dataset(0, n_variations=max(1, math.ceil(n / per)), n_frames=40)
    import numpy as np

    keep = int(np.searchsorted(np.cumsum(ds.seq_lengths), n, side="right"))
    ds = ds.subset(range(max(keep, 1)))
    return ds.Y, ds.seq_starts


def _ours(method, y, s, iters):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxlrl.latent import FitConfig
    from jaxlrl.latent.fit import initial_state, loop_blas_threads, make_fit, prepare
    from jaxlrl.latent.likelihood import blas_threads

    model = "gplvm" if method == "exact_gplvm" else "gpdm"
    sparse = M_INDUCING if method == "sparse_gpdm" else 0
    cfg = FitConfig(model=model, iters=iters + 1, sparse=sparse, ftol=0.0, gtol=0.0)
    prep = prepare(y, s, cfg)
    fns = make_fit(cfg, prep.spec)
    st = initial_state(prep, cfg).loop
    with blas_threads(loop_blas_threads(prep.spec, 1)):
        t = time.perf_counter()
        st = jax.block_until_ready(fns.run_batched(st, prep.data, jnp.asarray(1, jnp.int32)))
        compile_s = time.perf_counter() - t
        it0 = int(st.it[0])
        t = time.perf_counter()
        st = jax.block_until_ready(
            fns.run_batched(st, prep.data, jnp.asarray(iters + 1, jnp.int32))
        )
        dt = time.perf_counter() - t
    done = int(st.it[0]) - it0
    out = {
        "s_per_iter": dt / max(done, 1),
        "iters_timed": done,
        "compile_s": compile_s,
        "objective": float(st.value[0]),
    }
    if method == "sparse_gpdm":  # what the fit's loop costs, compilation included
        out["fit_s"] = compile_s + dt
        out["fit_iters"] = int(st.it[0])
        out["fit_finite"] = bool(np.isfinite(float(st.value[0])))
    return out


def _gpy(y, iters):
    import numpy as np
    import scipy.optimize

    try:
        import GPy
    except Exception as err:  # noqa: BLE001
        return {"error": f"GPy not available: {type(err).__name__}: {err}"}
    ystd = (y - y.mean(axis=0)) / np.where(y.std(axis=0) > 0, y.std(axis=0), 1.0)
    t = time.perf_counter()
    m = GPy.models.SparseGPLVM(ystd, 2, num_inducing=min(M_INDUCING, y.shape[0]))
    x0 = m.optimizer_array.copy()
    m._objective_grads(x0)
    setup = time.perf_counter() - t
    t = time.perf_counter()
    _, f, info = scipy.optimize.fmin_l_bfgs_b(
        m._objective_grads, x0, maxiter=iters, maxfun=20 * iters
    )
    dt = time.perf_counter() - t
    return {
        "s_per_iter": dt / max(int(info["nit"]), 1),
        "iters_timed": int(info["nit"]),
        "evaluations": int(info["funcalls"]),
        "compile_s": setup,
        "objective": float(f),
    }


def worker(method: str, n: int | None, iters: int, cmu: bool) -> dict:
    """One (method, N) measurement in this process (run by the parent as a subprocess)."""
    if method != "gpy_sparse_gplvm":
        from jaxlrl import runtime

        runtime.configure()
        import jax

        jax.config.update("jax_enable_x64", True)
    y, s = _data(n, cmu)
    out = _gpy(y, iters) if method == "gpy_sparse_gplvm" else _ours(method, y, s, iters)
    out.update(method=method, n=int(y.shape[0]), d=int(y.shape[1]), peak_rss_mb=_peak_mb())
    return out


def _run_worker(method, n, iters, cmu, timeout):
    cmd = [sys.executable, __file__, "--worker", method, "--iters", str(iters)]
    cmd += ["--cmu"] if cmu else ["--n", str(n)]
    env = dict(os.environ)
    t = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout} s"}
    wall = time.perf_counter() - t
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
        return {"error": f"exit {proc.returncode}: {tail[0][:300]}"}
    res = json.loads(lines[-1])
    res["wall_s"] = wall
    return res


def _row(n_label, results: dict, notes: dict) -> dict:
    def get(method, key):
        r = results.get(method) or {}
        return r.get(key)

    row = {
        "n": n_label,
        "exact_gplvm_s_per_iter": get("exact_gplvm", "s_per_iter"),
        "exact_gpdm_s_per_iter": get("exact_gpdm", "s_per_iter"),
        "sparse_gpdm_s_per_iter": get("sparse_gpdm", "s_per_iter"),
        "gpy_sparse_gplvm_s_per_iter": get("gpy_sparse_gplvm", "s_per_iter"),
        "sparse_gpdm_fit_s": get("sparse_gpdm", "fit_s"),
        "sparse_gpdm_fit_finite": get("sparse_gpdm", "fit_finite"),
        "peak_rss_mb": {m: get(m, "peak_rss_mb") for m in METHODS},
        "details": results,
    }
    if notes:
        row["notes"] = notes
    return row


def _figure(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rows if isinstance(r["n"], int)]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    for m in METHODS:
        pts = [(r["n"], r[f"{m}_s_per_iter"]) for r in rows if r[f"{m}_s_per_iter"] is not None]
        if pts:
            a.plot(*zip(*pts), "o-", label=m)
        mem = [(r["n"], r["peak_rss_mb"][m]) for r in rows if r["peak_rss_mb"][m] is not None]
        if mem:
            b.plot(*zip(*mem), "o-", label=m)
    a.set(xscale="log", yscale="log", xlabel="frames N", ylabel="s per L-BFGS iteration")
    b.set(xscale="log", yscale="log", xlabel="frames N", ylabel="peak RSS (MB)")
    b.axhline(2048, color="grey", ls=":", lw=1)
    a.legend(fontsize=8)
    a.set_title("fit time per iteration")
    b.set_title("peak memory (own process)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


SPARSE_COMMAND = ("fit", "--synthetic", "--variations", "84", "--sparse", "200", "--json")


def sparse_command(timeout: int, extra: tuple = ()) -> dict:
    """Times the whole ``jaxlrl fit`` command of :data:`SPARSE_COMMAND` (plus ``extra``
    flags; a fresh process, into a temporary folder): wall seconds, its ``fit.json``
    summary, the load average."""
    import shutil
    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix="jaxlrl-bench-scale-"))
    command = (*SPARSE_COMMAND, *extra)
    cmd = [sys.executable, "-m", "jaxlrl.cli", *command, "--out", str(tmp / "fit")]
    before = list(os.getloadavg())
    t = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)
        wall = time.perf_counter() - t
        if proc.returncode != 0:
            return {"error": proc.stderr[-2000:], "command": "jaxlrl " + " ".join(command)}
        fit = json.loads((tmp / "fit" / "fit.json").read_text())
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    keep = ("n", "n_iters", "converged", "stop_reason", "message", "fit_seconds", "objective")
    return {
        "command": "jaxlrl " + " ".join(command),
        "sparse_command_s": wall,
        "goal_s": 40.0,
        "fit": {k: fit.get(k) for k in keep},
        "load_average_before": before,
        "load_average_after": list(os.getloadavg()),
    }


def _parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 300, 1000 and 20 iterations")
    ap.add_argument("--sizes", type=int, nargs="+", default=None)
    ap.add_argument("--iters", type=int, default=None, help="sparse/GPy iterations (200)")
    ap.add_argument("--exact-iters", type=int, default=5, help="timed exact iterations")
    ap.add_argument("--gpy-iters", type=int, default=30, help="timed GPy iterations")
    ap.add_argument("--exact-max", type=int, default=3000, help="largest exact N")
    ap.add_argument("--cmu", action="store_true", help="also the concatenated CMU 13 takes")
    ap.add_argument("--timeout", type=int, default=1800, help="seconds per measurement")
    ap.add_argument("--out", default=str(RESULTS / "bench_scale.json"))
    ap.add_argument(
        "--w-update-profile",
        action="store_true",
        help="with --command-only: time the command with --w-update profile instead "
        "(sparse_command_profile)",
    )
    ap.add_argument(
        "--command-only",
        action="store_true",
        help="only time the sparse fit command; merged into the existing JSON",
    )
    ap.add_argument("--worker", choices=METHODS, help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, help=argparse.SUPPRESS)
    return ap.parse_args(argv)


def _case(n, cmu, iters, args):
    """One row of the table: every method at ``n`` frames (or the CMU takes)."""
    results, notes = {}, {}
    for m in METHODS:
        exact = m.startswith("exact")
        if exact and n is not None and n > args.exact_max:
            results[m] = None
            notes[m] = f"skipped: N > --exact-max {args.exact_max} (O(N^3) iterations)"
            continue
        k = args.exact_iters if exact else args.gpy_iters if m.startswith("gpy") else iters
        print(f"N={n or 'cmu'} {m} ({k} iterations) ...", flush=True)
        results[m] = _run_worker(m, n, k, cmu, args.timeout)
        if "error" in results[m]:
            notes[m] = results[m]["error"]
            print(f"  {notes[m]}", flush=True)
            results[m] = None
        else:
            r = results[m]
            print(
                f"  {r['s_per_iter']:.4f} s/iter, peak {r['peak_rss_mb']:.0f} MB"
                + (f", fit {r['fit_s']:.1f} s" if "fit_s" in r else ""),
                flush=True,
            )
    label = n if not cmu else "cmu"
    if cmu:
        got = [r for r in results.values() if r]
        label = f"cmu ({got[0]['n']} frames)" if got else "cmu"
    return _row(label, results, notes)


def main(argv=None) -> int:
    args = _parse_args(argv)
    iters = args.iters or (20 if args.quick else 200)
    if args.worker:
        print(json.dumps(worker(args.worker, args.n, iters, args.cmu)), flush=True)
        return 0
    if args.command_only:
        out = Path(args.out)
        res = json.loads(out.read_text()) if out.is_file() else {}
        key = "sparse_command" + ("_profile" if args.w_update_profile else "")
        extra = ("--w-update", "profile") if args.w_update_profile else ()
        res[key] = sparse_command(args.timeout, extra)
        out.write_text(json.dumps(res, indent=2))
        print(json.dumps(res[key], indent=2))
        return 0
    sizes = args.sizes or ([300, 1000] if args.quick else [300, 1000, 3000, 10000])
    cases = [(n, False) for n in sizes] + ([(None, True)] if args.cmu else [])
    rows = [_case(n, cmu, iters, args) for n, cmu in cases]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    res = {
        "quick": bool(args.quick),
        "iters": iters,
        "exact_iters": args.exact_iters,
        "gpy_iters": args.gpy_iters,
        "m_inducing": M_INDUCING,
        "cores": os.cpu_count(),
        "note": "timed on a shared 2-core machine (other engineers' jobs running); each "
        "(method, N) in its own subprocess, peak_rss_mb its ru_maxrss",
        "sizes": rows,
        "sparse_command": None if args.quick else sparse_command(args.timeout),
    }
    out.write_text(json.dumps(res, indent=2))
    _figure(rows, out.with_suffix(".png"))
    print(f"wrote {out} and {out.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
