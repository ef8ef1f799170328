"""Benchmark: GPLVM/GPDM objective+gradient evaluations and fits against GPy's GPLVM.

Writes ``experiments/results/bench_latent.json``. Same data, same machine, same run:

* seconds per objective+gradient evaluation: ours (GPLVM, GPDM; Q = 2 and 3) and GPy's
  ``GPLVM(Y, 2, RBF)``; the floor (one Cholesky + one triangular inverse per kernel matrix);
* L-BFGS fits: GPy's ``lbfgsb`` and ours (matching objective: RBF + white, no X prior), with
  our time to reach GPy's final objective value;
* time to a converged fit (``--convergence``, also part of a full run): GPLVM with GPy's
  objective — ``time_to_gpy100_s`` (our wall time to GPy's 100-iteration objective),
  ``converged_objective`` / ``converged_s`` (ours, default convergence test) against
  ``gpy_converged_objective`` / ``gpy_converged_s`` (GPy's L-BFGS-B with ``factr`` set to
  the same per-iteration relative tolerance) and ``time_to_gpy_converged_s`` (our time to
  the objective GPy's converged fit stopped at); the GPDM against our own
  ``--reference-iters``-iteration objective (``gpdm_reference_objective``,
  ``gpdm_converged_*``, ``gpdm_time_to_reference_0p1pct_s``), and the GPDM with the
  closed-form channel scales (``w_update="profile"``) against the same reference
  (``gpdm_profile_*``, ``gpdm_profile_time_to_reference_0p1pct_s``);
* batched restarts (one compiled call: split over the CPU devices, ``lax.map`` on each;
  and ``jax.vmap``) against the same restarts run one after another;
* peak resident memory of the process.

Usage: ``python experiments/bench_latent.py [--quick] [--iters N] [--evals-only]
[--convergence [--convergence-parts gpdm gpdm_profile ...]]`` (``--convergence``: only the
time-to-convergence keys, merged into the existing JSON; ``convergence_part_runs`` records
when each part last ran).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import signal
import sys
import time
from pathlib import Path
from types import SimpleNamespace

from _machine import cpu_jiffies, steal_fraction  # noqa: E402

from jaxlrl import runtime  # noqa: E402

runtime.configure()  # XLA flags before the first computation
import jax

jax.config.update("jax_enable_x64", True)

import dataclasses  # noqa: E402

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxlrl import motion  # noqa: E402
from jaxlrl.latent import FitConfig, continuity_metrics, fit, native, predict  # noqa: E402
from jaxlrl.latent.fit import loop_blas_threads, make_fit, prepare, restart_devices  # noqa: E402
from jaxlrl.latent.likelihood import blas_threads  # noqa: E402
from jaxlrl.latent.model import objective  # noqa: E402
from jaxlrl.latent.predict import grid_points  # noqa: E402
from jaxlrl.viz.latent import pattern_groups  # noqa: E402


def _data(n_target, quick):
    """The first whole sequences of the embedded dataset holding at most ``n_target`` frames:
    ``(Y, seq_starts, colour groups)``."""
    ds = motion.make_punching_dataset(0, n_variations=3 if quick else 12, n_frames=40)
    keep = int(np.searchsorted(np.cumsum(ds.seq_lengths), n_target, side="right"))
    ds = ds.subset(range(max(keep, 1)))
    return ds.Y, np.asarray(ds.seq_starts), pattern_groups(ds)


def _eval_fn(y, s, cfg, callback=False):
    """A blocking zero-argument callable: one objective + gradient evaluation of ``cfg``
    (``callback``: the likelihood on the ``pure_callback`` route instead of the native one),
    on the BLAS thread count a fit of ``cfg`` uses."""
    if callback:
        cfg = dataclasses.replace(cfg, likelihood="lapack")
    prep = prepare(y, s, cfg)
    fns = make_fit(cfg, prep.spec)
    st = fns.init_batched(jax.random.split(jax.random.key(0), 1), prep.data, jnp.asarray(prep.x0))
    p = jax.tree_util.tree_map(lambda a: a[0], st.params)
    vg = jax.jit(jax.value_and_grad(lambda p: objective(p, prep.data, cfg.jitter, prep.spec)))
    threads = loop_blas_threads(prep.spec, 1)

    def run():
        with blas_threads(threads):
            return jax.block_until_ready(vg(p))

    run()  # compile
    return run


def _interleaved(fns: dict, rounds: int, gap: float = 0.0) -> dict:
    """Times every callable once per round, round-robin, so all contenders see the same
    machine conditions (other tenants, CPU steal); returns ``{name: (min_s, median_s)}``.

    ``gap`` seconds of sleep precede each call: OpenBLAS worker threads spin for up to
    ~0.1 s after a call before parking, and GPy (NumPy's OpenBLAS) and ours (SciPy's) are
    different OpenBLAS instances, so without a gap each contender would share the cores
    with the previous one's spinning threads."""
    times = {k: [] for k in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            time.sleep(gap)
            t = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t)
    return {k: (float(np.min(v)), float(np.median(v))) for k, v in times.items()}


def _floor_fns(n):
    """Callables for one Cholesky plus one triangular inverse of an ``n×n`` SPD matrix:
    ``{"xla", "lapack", "native"}`` — XLA (``cholesky`` + ``solve_triangular`` against I,
    what a pure-JAX likelihood must do), LAPACK (``potrf`` + ``trtri`` through SciPy, no
    JAX) and the recursive blocked ``potrf`` + ``trtri`` of our native kernel (absent when
    it is not built). The floor is the cheapest of them."""
    import scipy.linalg

    from jaxlrl.latent import native

    rng = np.random.default_rng(0)
    a = rng.normal(size=(n, n))
    k_np = a @ a.T / n + np.eye(n)
    k = jnp.asarray(k_np)

    @jax.jit
    def f(k):
        chol = jnp.linalg.cholesky(k)
        return jax.scipy.linalg.solve_triangular(chol, jnp.eye(n, dtype=k.dtype), lower=True)

    potrf, trtri, lauum = scipy.linalg.get_lapack_funcs(("potrf", "trtri", "lauum"), (k_np,))

    def g():
        c, _ = potrf(k_np, lower=1, clean=0)
        return trtri(c, lower=1, overwrite_c=1)

    def g_grad():  # + K^-1 = L^-T L^-1: what the exact gradient's trace term needs
        w, _ = g()
        return lauum(w, lower=1, overwrite_c=1)

    jax.block_until_ready(f(k))
    fns = {"xla": lambda: jax.block_until_ready(f(k)), "lapack": g, "grad_lapack": g_grad}
    lib = native.load()
    if lib is not None:

        def h():
            c = np.asfortranarray(k_np)  # one copy, as potrf(clean=0) makes
            lib.potrf(c)
            lib.trtri(c)
            return c

        def h_grad():
            lib.lauum(h())

        fns["native"] = h
        fns["grad_native"] = h_grad
    return fns


def _breakdown_fns(y, s, cfg):
    """The GPLVM evaluation of ``cfg`` (objective + exact gradient) cut into its passes, each
    a callable returning its own seconds, timed alone at the same size (see
    :func:`_time_breakdown`):

    * ``kernel_build``: ``K = RBF(X) + white + jitter`` (XLA, jitted, as in the objective);
    * ``potrf``, ``trtri``, ``lauum``: the native kernel's recursive Cholesky, triangular
      inverse and ``WᵀW`` (K⁻¹), each in place on a prepared copy (the copy is not timed);
    * ``alpha_symm``: ``α = K⁻¹R`` (``dsymm``, 2N²D flops) and ``w_syrk``: ``D·K⁻¹ − ααᵀ``
      in place (``dsyrk``, N²D flops), through SciPy's OpenBLAS, which the kernel calls;
    * ``gp_ffi``: the whole native likelihood call (value, ``2G`` packed beside K, α) in a
      jitted function that owns K's buffer (donated; the fresh copy is not timed): the five
      passes above plus the log-determinant and ``tr(RᵀK⁻¹R)``;
    * ``kernel_vjp``: the RBF kernel's VJP from the packed buffer (``jaxlrl_rbf_vjp``: dX,
      d log v, d log γ, the bias and diagonal terms in one pass), jitted; and
      ``kernel_vjp_xla``, the XLA VJP the objective ran before (``rbf_gram``'s, on a
      separate K: six ``N²`` passes), for comparison, not part of the sum;
    * ``copy_nn``: one ``N×N`` float64 copy (what the unfused objective added: XLA kept K
      for the kernel's VJP while the native call overwrote it), not part of the sum;
    * ``dispatch``: a jitted call that takes the evaluation's operands and does nothing;
    * ``unfused_eval``: the whole evaluation as it was before the kernel was fused into the
      likelihood (``obs_parts`` then ``gp_nll(K, R, impl="native")``: XLA builds K, copies
      it, runs the kernel's VJP in six ``N²`` passes), not part of the sum.
    """
    e = _xla_pieces(y, s, cfg)
    k_np, r_np = np.asarray(e.k), np.asarray(e.r)
    n = _native_pieces(k_np, r_np)
    d = r_np.shape[1]
    work = np.empty_like(n.kf)
    out = np.empty_like(n.kf)
    threads = loop_blas_threads(e.spec, 1)

    def in_place(fn, start):
        def run():
            np.copyto(work, start)  # untimed set-up
            t = time.perf_counter()
            with blas_threads(threads):
                fn(work)
            return time.perf_counter() - t

        return run

    def timed(fn, setup=lambda: None):
        def run():
            arg = setup()
            t = time.perf_counter()
            with blas_threads(threads):
                fn(arg)
            return time.perf_counter() - t

        return run

    def fresh_k():
        return jax.block_until_ready(jnp.array(e.k, copy=True))

    def ready(fn, *args):
        return timed(lambda _: jax.block_until_ready(fn(*args)))

    return {
        "kernel_build": ready(e.build, e.p),
        "potrf": in_place(n.lib.potrf, n.kf),
        "trtri": in_place(n.lib.trtri, n.chol),
        "lauum": in_place(n.lib.lauum, n.linv),
        "alpha_symm": timed(lambda _: n.dsymm(1.0, n.kinv, r_np, side=0, lower=1)),
        "w_syrk": in_place(
            lambda w: n.dsyrk(-1.0, n.alpha, beta=float(d), c=w, trans=0, lower=1, overwrite_c=1),
            n.kinv,
        ),
        "gp_ffi": timed(lambda kk: jax.block_until_ready(e.gp(kk, e.r)), fresh_k),
        "kernel_vjp": ready(e.vjp, e.packed, e.p.x, e.hyp),
        "kernel_vjp_xla": ready(e.vjp_xla, e.p.x, e.k_rbf, e.log_gamma, e.gk),
        "copy_nn": timed(lambda _: np.copyto(out, n.kf)),
        "dispatch": ready(e.nothing, e.p, e.data),
        "unfused_eval": ready(e.unfused, e.p),
    }


def _xla_pieces(y, s, cfg):
    """The jitted pieces of :func:`_breakdown_fns` at the start of a fit of ``cfg``, each
    called once (compiled), and their operands."""
    from jaxlrl.latent.gplvm import obs_parts
    from jaxlrl.latent.kernels import RBF_BOUNDS, clamp_log, rbf_gram, rbf_gram_bwd
    from jaxlrl.latent.likelihood import gp_nll, native_nll, native_nll_packed, rbf_vjp_native

    if cfg.x_prior or cfg.model != "gplvm":
        raise ValueError("the breakdown is of the plain GPLVM objective (no X prior)")
    prep = prepare(y, s, cfg)
    fns = make_fit(cfg, prep.spec)
    st = fns.init_batched(jax.random.split(jax.random.key(0), 1), prep.data, jnp.asarray(prep.x0))
    p = jax.tree_util.tree_map(lambda a: a[0], st.params)
    data, jitter = prep.data, cfg.jitter
    build = jax.jit(lambda p: obs_parts(p.x, p.ky, None, data.y, bias=cfg.bias, jitter=jitter))
    k, r, _ = jax.block_until_ready(build(p))
    gp = jax.jit(native_nll_packed, donate_argnums=0)
    _, packed, _ = jax.block_until_ready(gp(jnp.array(k, copy=True), r))
    ky = clamp_log(p.ky, RBF_BOUNDS)
    hyp = jnp.stack([jnp.exp(ky.log_var), jnp.exp(ky.log_gamma), jnp.zeros(())])
    vjp = jax.jit(rbf_vjp_native)
    jax.block_until_ready(vjp(packed, p.x, hyp))
    _, gk, _ = jax.jit(lambda k, r: native_nll(k, r, True))(k, r)
    k_rbf = jax.jit(rbf_gram)(p.x, ky.log_var, ky.log_gamma)
    vjp_xla = jax.jit(lambda x, k, lg, g: rbf_gram_bwd((x, k, lg), g))
    jax.block_until_ready(vjp_xla(p.x, k_rbf, ky.log_gamma, gk))

    def unfused_objective(p):
        k, r, extra = obs_parts(p.x, p.ky, None, data.y, bias=cfg.bias, jitter=jitter)
        return gp_nll(k, r, impl="native") + extra

    unfused = jax.jit(jax.value_and_grad(unfused_objective))
    jax.block_until_ready(unfused(p))
    nothing = jax.jit(lambda p, data: p.x[0, 0])
    jax.block_until_ready(nothing(p, data))
    return SimpleNamespace(
        spec=prep.spec,
        p=p,
        data=data,
        build=build,
        k=k,
        r=r,
        gp=gp,
        packed=packed,
        hyp=hyp,
        vjp=vjp,
        gk=gk,
        k_rbf=k_rbf,
        log_gamma=ky.log_gamma,
        vjp_xla=vjp_xla,
        unfused=unfused,
        nothing=nothing,
    )


def _native_pieces(k_np, r_np):
    """The native kernel's factors of ``K`` (Cholesky, its inverse, ``K⁻¹``), ``α = K⁻¹R``
    and SciPy's ``dsymm`` / ``dsyrk``: the inputs of the in-place passes."""
    import scipy.linalg

    lib = native.load()
    dsymm, dsyrk = scipy.linalg.get_blas_funcs(("symm", "syrk"), (k_np,))
    kf = np.asfortranarray(k_np)
    src = kf.copy(order="F")
    lib.potrf(src)
    chol = src.copy(order="F")
    lib.trtri(src)
    linv = src.copy(order="F")
    lib.lauum(src)
    kinv = src  # lower triangle: K⁻¹
    alpha = dsymm(1.0, kinv, r_np, side=0, lower=1)
    return SimpleNamespace(
        lib=lib, dsymm=dsymm, dsyrk=dsyrk, kf=kf, chol=chol, linv=linv, kinv=kinv, alpha=alpha
    )


def _time_breakdown(y, s, cfg, total_fn, args, res):
    """Times the passes of :func:`_breakdown_fns` round-robin with the whole evaluation
    (``total_fn``), each after ``args.gap`` s idle; records medians (``eval_breakdown_s``;
    minima in ``eval_breakdown_min_s``), their sum over the passes the evaluation runs once
    each (``eval_breakdown_sum_s``: ``kernel_build``, ``gp_ffi``, ``kernel_vjp``,
    ``dispatch``), the evaluation's own median in the same rounds
    (``eval_breakdown_total_s``) and what ``gp_ffi`` spends beyond its five BLAS/LAPACK
    passes (``eval_breakdown_ffi_rest_s``)."""
    parts = _breakdown_fns(y, s, cfg)
    times = {k: [] for k in (*parts, "total")}
    load0, before = os.getloadavg()[0], cpu_jiffies()
    for _ in range(args.rounds):
        for name, fn in parts.items():
            time.sleep(args.gap)
            times[name].append(fn())
        time.sleep(args.gap)
        t = time.perf_counter()
        total_fn()
        times["total"].append(time.perf_counter() - t)
    med = {k: float(np.median(v)) for k, v in times.items()}
    # other tenants: the 1-minute load average before and after, and the stolen CPU time
    res["eval_breakdown_load_average"] = [load0, os.getloadavg()[0]]
    res["eval_breakdown_cpu_steal_fraction"] = steal_fraction(before, cpu_jiffies())
    res["eval_breakdown_s"] = {k: med[k] for k in parts}
    res["eval_breakdown_min_s"] = {k: float(np.min(times[k])) for k in parts}
    once = ("kernel_build", "gp_ffi", "kernel_vjp", "dispatch")
    res["eval_breakdown_sum_s"] = float(sum(med[k] for k in once))
    res["eval_breakdown_total_s"] = med["total"]
    blas = ("potrf", "trtri", "lauum", "alpha_symm", "w_syrk")
    res["eval_breakdown_ffi_rest_s"] = med["gp_ffi"] - sum(med[k] for k in blas)
    print(
        "breakdown",
        res["eval_breakdown_s"],
        "sum",
        res["eval_breakdown_sum_s"],
        "total",
        med["total"],
        flush=True,
    )


def _gpy_model(y):
    try:
        import GPy
    except Exception as err:  # noqa: BLE001
        return None, f"GPy not available: {type(err).__name__}: {err}"
    m = GPy.models.GPLVM(y, 2, kernel=GPy.kern.RBF(2))
    x0 = m.optimizer_array.copy()
    m._objective_grads(x0)
    return (m, x0), None


def _gpy_fit(m, iters):
    t = time.perf_counter()
    m.optimize("lbfgsb", max_iters=iters, messages=False)
    return {
        "fit_s": time.perf_counter() - t,
        "final_objective": float(m.objective_function()),
        "iters": iters,
    }


#: The parts of ``--convergence``, in the order they run (GPy's converged fit, the
#: longest, last).
CONVERGENCE_PARTS = ("gplvm_ours", "gpdm", "gpdm_profile", "gplvm_gpy")


def _parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small case (N ≈ 360)")
    ap.add_argument("--iters", type=int, default=None)
    ap.add_argument("--restarts", type=int, default=4)
    ap.add_argument(
        "--rounds",
        type=int,
        default=11,
        help="interleaved timing rounds per evaluation (min is reported)",
    )
    ap.add_argument(
        "--gap",
        type=float,
        default=0.2,
        help="seconds of idle before each timed evaluation (see _interleaved)",
    )
    ap.add_argument(
        "--restart-rounds",
        type=int,
        default=2,
        help="alternating rounds of batched / sequential restarts (min reported)",
    )
    ap.add_argument(
        "--evals-only",
        action="store_true",
        help="time only the evaluations and the GPLVM evaluation's passes; their keys replace "
        "those in the existing JSON (fits and restarts stay from the last full run; "
        "evals_only_run says so)",
    )
    ap.add_argument(
        "--convergence",
        action="store_true",
        help="time only the fits to convergence; their keys replace those in the existing JSON",
    )
    ap.add_argument(
        "--convergence-parts",
        nargs="+",
        choices=CONVERGENCE_PARTS,
        default=None,
        help="with --convergence: only these parts (default all; gpdm_profile needs gpdm, "
        "whose reference it is measured against); the others' keys stay as they were",
    )
    ap.add_argument(
        "--reference-iters",
        type=int,
        default=2000,
        help="iterations of the GPDM reference fit (no convergence test)",
    )
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "bench_latent.json"))
    return ap.parse_args(argv)


def _header(y, s, quick, iters):
    """Prints the data's shape; the results' opening keys."""
    n, d = y.shape
    print(f"data: N={n}, D={d}, P={len(s)}", flush=True)
    return {
        "n": n,
        "d": d,
        "sequences": int(len(s)),
        "quick": bool(quick),
        "device": str(jax.devices()[0]),
        "iters": iters,
    }


def _contenders(y, s, cfg_gp, gpy, res):
    """The timed evaluations: ours (native and, when the kernel is built, callback routes),
    the floors on the ``n×n`` and dynamics kernel matrices, and GPy's (when available)."""
    m_dyn = y.shape[0] - len(s)
    contenders = {
        "gplvm": _eval_fn(y, s, cfg_gp),
        "gpdm": _eval_fn(y, s, FitConfig(model="gpdm", latent_dim=2)),
        "gplvm_q3": _eval_fn(
            y, s, FitConfig(model="gplvm", latent_dim=3, bias=False, x_prior=False)
        ),
        "gpdm_q3": _eval_fn(y, s, FitConfig(model="gpdm", latent_dim=3)),
    }
    lib = native.load()  # the file name only: the cache folder is this machine's
    res["native_kernel"] = f"loaded {lib.path.name}" if lib is not None else native.status()
    if lib is not None:
        contenders["gplvm_callback"] = _eval_fn(y, s, cfg_gp, callback=True)
        contenders["gpdm_callback"] = _eval_fn(
            y, s, FitConfig(model="gpdm", latent_dim=2), callback=True
        )
    for tag, size in (("", y.shape[0]), ("_dyn", m_dyn)):
        for how, fn in _floor_fns(size).items():
            contenders[f"floor{tag}_{how}"] = fn
    if gpy is not None:
        m, x0 = gpy
        contenders["gpy_gplvm"] = lambda: m._objective_grads(x0)
    return contenders


def _time_evaluations(contenders, args, gpy, res):
    """Times the contenders interleaved; records their times and the ratios between them."""
    before = cpu_jiffies()
    timed = _interleaved(contenders, rounds=args.rounds, gap=args.gap)
    res["eval_cpu_steal_fraction"] = steal_fraction(before, cpu_jiffies())
    res["eval_rounds"], res["eval_gap_s"] = args.rounds, args.gap
    res["eval_median_s"] = {k: v[1] for k, v in timed.items()}
    best = {k: v[0] for k, v in timed.items()}
    res["gpy_gplvm_eval_s"] = best.get("gpy_gplvm")
    res["gplvm_eval_s"], res["gpdm_eval_s"] = best["gplvm"], best["gpdm"]
    res["gplvm_q3_eval_s"], res["gpdm_q3_eval_s"] = best["gplvm_q3"], best["gpdm_q3"]
    for name in ("gplvm_callback", "gpdm_callback"):
        res[f"{name}_eval_s"] = best.get(name)
    for tag in ("", "_dyn"):
        floors = {how: best.get(f"floor{tag}_{how}") for how in ("xla", "lapack", "native")}
        for how, sec in floors.items():
            res[f"floor{tag}_{how}_eval_s"] = sec
        # the floor: the cheapest Cholesky + triangular inverse we can run
        res[f"floor{tag}_eval_s"] = min(v for v in floors.values() if v is not None)
        # the exact gradient's floor: the same plus the full inverse (lauum), which the
        # trace term tr(K^-1 dK) against every latent coordinate needs
        grads = {how: best.get(f"floor{tag}_grad_{how}") for how in ("lapack", "native")}
        for how, sec in grads.items():
            res[f"gradient_floor{tag}_{how}_eval_s"] = sec
        res[f"gradient_floor{tag}_eval_s"] = min(v for v in grads.values() if v is not None)
    _record_eval_ratios(gpy, res)
    print({k: v for k, v in res.items() if "eval" in k or "floor" in k}, flush=True)


def _record_eval_ratios(gpy, res):
    res["gplvm_over_floor"] = res["gplvm_eval_s"] / res["floor_eval_s"]
    res["gpdm_over_floor"] = res["gpdm_eval_s"] / (res["floor_eval_s"] + res["floor_dyn_eval_s"])
    res["gplvm_over_lapack_floor"] = res["gplvm_eval_s"] / res["floor_lapack_eval_s"]
    res["gpdm_over_lapack_floor"] = res["gpdm_eval_s"] / (
        res["floor_lapack_eval_s"] + res["floor_dyn_lapack_eval_s"]
    )
    res["gplvm_over_gradient_floor"] = res["gplvm_eval_s"] / res["gradient_floor_eval_s"]
    res["gpdm_over_gradient_floor"] = res["gpdm_eval_s"] / (
        res["gradient_floor_eval_s"] + res["gradient_floor_dyn_eval_s"]
    )
    if gpy is not None:
        res["speedup_gplvm_vs_gpy"] = res["gpy_gplvm_eval_s"] / res["gplvm_eval_s"]
        res["speedup_gpdm_vs_gpy_gplvm"] = res["gpy_gplvm_eval_s"] / res["gpdm_eval_s"]


def _time_gpy_fit(gpy, iters, res):
    if gpy is not None:
        fit_gpy = _gpy_fit(gpy[0], iters)
        res["gpy_gplvm_fit_s"], res["gpy_final_objective"] = (
            fit_gpy["fit_s"],
            fit_gpy["final_objective"],
        )
        print("gpy fit", fit_gpy, flush=True)
    else:
        res["gpy_gplvm_fit_s"] = res["gpy_final_objective"] = None


def _latent_panel(name, model, x, mets):
    """One panel of the latent-map figure: ``(title, x, (gx, gy, variance))``."""
    gx, gy, pts = grid_points(x)
    return (
        f"{name}: max jump ratio {mets['max_jump_ratio']:.2f}, "
        f"T {mets['trustworthiness']:.3f}, C {mets['continuity']:.3f}",
        x,
        (gx, gy, np.asarray(predict(model, pts)[1])),
    )


def _time_fits(y, s, cfg_gp, iters, gpy, res):
    """Our GPLVM and GPDM fits (compile excluded: each is run twice, the second timed);
    returns the latent-map panels."""
    panels = []
    for name, cfg in (("gplvm", cfg_gp), ("gpdm", FitConfig(model="gpdm", iters=iters))):
        fit(y, s, cfg)
        t = time.perf_counter()
        model, info = fit(y, s, cfg)
        dt = time.perf_counter() - t
        x = np.asarray(model.x)
        mets = continuity_metrics(y, x, s, Y_rec=np.asarray(predict(model, x)[0]))
        res[f"{name}_metrics"] = mets
        panels.append(_latent_panel(name, model, x, mets))
        res[f"{name}_fit_s"] = dt
        res[f"{name}_final_objective"] = info.objective
        res[f"{name}_fit_iters"] = info.n_iters
        if name == "gplvm" and gpy is not None:
            hit = np.nonzero(info.history <= res["gpy_final_objective"])[0]
            res["gplvm_time_to_gpy_objective_s"] = (
                None if hit.size == 0 else dt * (hit[0] + 1) / max(info.n_iters, 1)
            )
        print(name, dt, info.objective, info.message, flush=True)
    return panels


class _Trace:
    """An ``on_chunk`` hook recording ``(seconds since start, iterations, objective)``
    after each jitted chunk (the best restart's last finite objective); ``progress(points)``
    after each (a run cut short keeps what it reached)."""

    def __init__(self, progress=lambda pts: None):
        self.t0 = time.perf_counter()
        self.points = []
        self.progress = progress

    def __call__(self, st):
        v = np.asarray(st.loop.value)
        self.points.append((time.perf_counter() - self.t0, int(np.max(st.loop.it)), float(v.min())))
        self.progress(self.points)

    def time_to(self, target):
        """Seconds until the objective first was at most ``target`` (``None``: never)."""
        return next((t for t, _, v in self.points if v <= target), None)


class _Compiled(Exception):
    """Ends a warm-up fit after its first chunk (the program is compiled by then)."""


def _abort(st):
    raise _Compiled


def _timed_fit(y, s, cfg, chunk=5, progress=lambda pts: None):
    """Our fit, compiled first (the same config stopped after its first chunk), then timed
    with a trace every ``chunk`` iterations: ``(info, seconds, trace)``."""
    cfg = dataclasses.replace(cfg, chunk_iters=chunk)
    with contextlib.suppress(_Compiled):
        fit(y, s, cfg, on_chunk=_abort)
    trace = _Trace(progress)
    model, info = fit(y, s, cfg, on_chunk=trace)
    return info, time.perf_counter() - trace.t0, trace


class _Cut(Exception):
    """SIGTERM (``timeout``): the part running is cut; what it reached is saved."""


def _on_sigterm(signum, frame):
    raise _Cut


def _progress(res, prefix, target=None, key=None):
    """A :class:`_Trace` progress hook: ``res[prefix + "_progress"]`` = the last point, and
    ``res[key]`` = the seconds to ``target`` once reached."""

    def hook(pts):
        t, it, v = pts[-1]
        res[f"{prefix}_progress"] = {"s": t, "iters": it, "objective": v}
        if key is not None and target is not None and res.get(key) is None and v <= target:
            res[key] = t

    return hook


def _gpy_converged(gpy, ftol, max_evals):
    """GPy's L-BFGS-B from its start, to the per-iteration relative tolerance ``ftol``
    (``factr = ftol / eps``: scipy stops when ``(f_k − f_{k+1}) / max(|f_k|, |f_{k+1}|, 1)
    ≤ factr · eps``), at most ``max_evals`` evaluations."""
    m, x0 = gpy
    m.optimizer_array = x0.copy()
    t = time.perf_counter()
    m.optimize(
        "lbfgsb", max_iters=max_evals, messages=False, bfgs_factor=ftol / np.finfo(float).eps
    )
    return float(m.objective_function()), time.perf_counter() - t


def _time_convergence(y, s, cfg_gp, gpy, args, res, save=lambda: None):
    """The time-to-convergence keys (see the module docstring), GPy's converged fit last
    (it is the longest); ``save()`` after each part, so a run cut short keeps what it got
    (``convergence_parts_done`` lists the parts)."""
    res["convergence_load_average_before"] = list(os.getloadavg())
    res["convergence_parts_done"] = []
    res.pop("convergence_cut", None)  # an earlier run's
    cap = 20000
    conv = dataclasses.replace(cfg_gp, iters=cap)
    res["convergence_test"] = (
        f"ours: objective fell by less than ftol={conv.ftol:g} per iteration (relative) over "
        f"the last {conv.window} iterations, or max |gradient| <= gtol·|f|/P "
        f"(gtol={conv.gtol:g}); cap {cap}. GPy: L-BFGS-B factr = ftol/eps (the same "
        "per-iteration relative decrease, tested on one iteration)"
    )
    traces: dict = {}  # our GPLVM's trace, for our time to GPy's converged objective
    parts = [("gplvm_ours", lambda: _gplvm_converged(y, s, conv, gpy, res, traces))]
    parts.append(("gpdm", lambda: _gpdm_convergence(y, s, args, res)))
    parts.append(("gpdm_profile", lambda: _gpdm_profile_convergence(y, s, res)))
    if gpy is not None:
        parts.append(("gplvm_gpy", lambda: _gpy_converged_keys(gpy, conv, cap, res, traces)))
    chosen = _chosen_parts(args)
    parts = [(name, part) for name, part in parts if name in chosen]
    res["convergence_part_runs"] = {}
    signal.signal(signal.SIGTERM, _on_sigterm)
    for name, part in parts:
        try:
            part()
        except _Cut:
            res["convergence_cut"] = f"{name}: cut by the time limit (SIGTERM); *_progress holds"
            res["convergence_load_average_after"] = list(os.getloadavg())
            save()
            return
        res["convergence_parts_done"].append(name)
        res["convergence_part_runs"][name] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        res["convergence_load_average_after"] = list(os.getloadavg())
        save()


def _chosen_parts(args) -> tuple:
    """The convergence parts ``--convergence-parts`` names (all by default)."""
    chosen = tuple(args.convergence_parts or CONVERGENCE_PARTS)
    if "gpdm_profile" in chosen and "gpdm" not in chosen:
        raise SystemExit("--convergence-parts gpdm_profile is measured against gpdm's reference")
    return chosen


def _gplvm_converged(y, s, conv, gpy, res, traces):
    """Our GPLVM (GPy's objective and start) to convergence, and its time to GPy's
    100-evaluation objective."""
    target = res.get("gpy_final_objective") if gpy is not None else None
    res["time_to_gpy100_s"] = None
    hook = _progress(res, "converged", target, "time_to_gpy100_s")
    info, dt, trace = _timed_fit(y, s, conv, progress=hook)
    traces["gplvm"] = trace
    res["time_to_gpy100_s"] = None if target is None else trace.time_to(target)
    res["converged_objective"], res["converged_s"] = info.objective, dt
    res["converged_iters"], res["converged_stop_reason"] = info.n_iters, info.stop_reason
    print("gplvm converged", info.objective, dt, res["time_to_gpy100_s"], flush=True)


def _gpy_converged_keys(gpy, conv, cap, res, traces):
    """GPy's converged fit, and our GPLVM's time to the objective it stopped at
    (``time_to_gpy_converged_s``, from the trace of our converged fit)."""
    obj, sec = _gpy_converged(gpy, conv.ftol, cap)
    res["gpy_converged_objective"], res["gpy_converged_s"] = obj, sec
    ours = traces.get("gplvm")
    res["time_to_gpy_converged_s"] = None if ours is None else ours.time_to(obj)
    print("gpy converged", obj, sec, flush=True)


def _gpdm_convergence(y, s, args, res):
    """The GPDM (default config) to convergence against our own ``--reference-iters``
    reference objective (no convergence test)."""
    ref_cfg = FitConfig(model="gpdm", iters=args.reference_iters, ftol=0.0, gtol=0.0)
    ref_info, ref_s, _ = _timed_fit(
        y, s, ref_cfg, chunk=100, progress=_progress(res, "gpdm_reference")
    )
    res["gpdm_reference_iters"] = ref_info.n_iters
    res["gpdm_reference_objective"], res["gpdm_reference_s"] = ref_info.objective, ref_s
    info, dt, trace = _timed_fit(y, s, FitConfig(model="gpdm"), progress=_progress(res, "gpdm"))
    ref = ref_info.objective
    res["gpdm_converged_objective"], res["gpdm_converged_s"] = info.objective, dt
    res["gpdm_converged_iters"], res["gpdm_converged_stop_reason"] = (
        info.n_iters,
        info.stop_reason,
    )
    res["gpdm_converged_gap_to_reference"] = (info.objective - ref) / abs(ref)
    res["gpdm_time_to_reference_0p1pct_s"] = trace.time_to(ref + 1e-3 * abs(ref))
    print("gpdm reference", ref, ref_s, "converged", info.objective, dt, flush=True)


def _gpdm_profile_convergence(y, s, res):
    """The GPDM with the closed-form channel scales (``w_update="profile"``, default cap and
    convergence test) against the same reference objective as :func:`_gpdm_convergence`."""
    cfg = FitConfig(model="gpdm", w_update="profile")
    info, dt, trace = _timed_fit(y, s, cfg, progress=_progress(res, "gpdm_profile"))
    ref = res["gpdm_reference_objective"]
    res["gpdm_profile_objective"], res["gpdm_profile_s"] = info.objective, dt
    res["gpdm_profile_iters"], res["gpdm_profile_stop_reason"] = info.n_iters, info.stop_reason
    res["gpdm_profile_gap_to_reference"] = (info.objective - ref) / abs(ref)
    res["gpdm_profile_time_to_reference_0p1pct_s"] = trace.time_to(ref + 1e-3 * abs(ref))
    print("gpdm profile", info.objective, dt, flush=True)


def _save_maps(panels, s, groups, out):
    try:
        from jaxlrl.viz.latent import plot_latent_maps

        fig = plot_latent_maps(panels, s, groups=groups)
        fig.savefig(Path(out).parent / "bench_latent_maps.png", dpi=90)
    except Exception as err:  # noqa: BLE001  (the figure is a by-product)
        print("figure failed:", err)


def _restart_runner(prep, fns, until):
    def run(st):  # on the BLAS thread count fit() uses for this many restarts
        ndev = restart_devices(st.it.shape[0], route=prep.spec.likelihood)
        with blas_threads(loop_blas_threads(prep.spec, ndev)):
            return jax.block_until_ready(fns.run_batched(st, prep.data, until))

    return run


def _time_restarts(y, s, iters, args, res):
    """The same R initialisations in one compiled call vs one after another (same compiled
    single-restart loop), compile excluded; plus a jax.vmap over restarts."""
    r = args.restarts
    cfg_r = FitConfig(model="gplvm", iters=max(10, iters // 5), restarts=r, init_noise=0.1)
    prep = prepare(y, s, cfg_r)
    fns = make_fit(cfg_r, prep.spec)
    states = fns.init_batched(
        jax.random.split(jax.random.key(0), r), prep.data, jnp.asarray(prep.x0)
    )
    until = jnp.asarray(cfg_r.iters, jnp.int32)
    singles = [jax.tree_util.tree_map(lambda a, i=i: a[i : i + 1], states) for i in range(r)]
    vmapped = jax.jit(jax.vmap(fns.run, in_axes=(0, None, None)))
    run = _restart_runner(prep, fns, until)

    def sequential():
        return [run(one) for one in singles]

    # compile excluded; batched and sequential alternate (same machine conditions)
    out_b = run(states)
    run(singles[0])
    timed_r = _interleaved(
        {"batched": lambda: run(states), "sequential": sequential},
        rounds=args.restart_rounds,
        gap=args.gap,
    )
    res["restarts_batched_s"], res["restarts_sequential_s"] = (
        timed_r["batched"][0],
        timed_r["sequential"][0],
    )
    res["restarts_rounds"] = args.restart_rounds
    outs = sequential()
    res["restarts_vmap_s"] = _time_vmap(vmapped, states, prep.data, until)
    seq_values = np.concatenate([np.asarray(o.value) for o in outs])
    res["restarts_batched_equals_sequential"] = bool(
        np.allclose(np.asarray(out_b.value), seq_values, rtol=1e-9, atol=0)
    )
    res["restarts_iters"] = cfg_r.iters
    _record_restart_mechanism(r, prep.spec.likelihood, res)


def _time_vmap(vmapped, states, data, until):
    """Seconds of one ``vmapped`` call, compile excluded."""
    jax.block_until_ready(vmapped(states, data, until))  # compile
    t = time.perf_counter()
    jax.block_until_ready(vmapped(states, data, until))
    return time.perf_counter() - t


def _record_restart_mechanism(r, route, res):
    ndev = restart_devices(r, route=route)
    res["restarts_devices"] = ndev
    res["restarts_mechanism"] = (
        f"shard_map over {ndev} CPU devices, lax.map on each, one compiled call (run_batched)"
        if ndev > 1
        else "lax.map inside one jit (run_batched)"
    )
    res["restarts"] = r


def _merge_evals(res, out, what="evaluation"):
    """``--evals-only``: the evaluation keys of ``res`` replace those of the JSON at ``out``
    (which must hold a full run); ``evals_only_run`` records when and that fits and restarts
    are the full run's."""
    path = Path(out)
    if not path.is_file():
        raise SystemExit(f"--evals-only updates an existing full run's JSON; {path} is missing")
    full = json.loads(path.read_text())
    if full.get("quick") != res["quick"] or full.get("n") != res["n"]:
        raise SystemExit(f"{path} is of another size (n, quick): run without --evals-only")
    runs = {**full.get("convergence_part_runs", {}), **res.get("convergence_part_runs", {})}
    full.update(res)
    if "convergence_part_runs" in res:
        full["convergence_part_runs"] = runs
    key = "evals_only_run" if what == "evaluation" else "convergence_only_run"
    full[key] = (
        time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        + f": {what} keys from this run; the others from the last full run"
    )
    _write_results(full, out)


def _write_results(res, out):
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(json.dumps(res, indent=2))


def main(argv=None):
    args = _parse_args(argv)
    n_target = 360 if args.quick else 1200
    iters = args.iters or (30 if args.quick else 100)
    y, s, groups = _data(n_target, args.quick)
    res = _header(y, s, args.quick, iters)

    # our GPLVM with GPy's objective (RBF + white, no bias, no X prior) and GPy's start
    # (unit-variance PCA latents, variance 1, lengthscale 1, noise variance 1: init_beta 1);
    # GPy fits the very data ours does (standardised by ``prepare``)
    cfg_gp = FitConfig(
        model="gplvm",
        latent_dim=2,
        iters=iters,
        bias=False,
        x_prior=False,
        init_noise=0.0,
        init_beta=1.0,
    )
    res["gplvm_init_beta"] = cfg_gp.init_beta
    gpy, why = _gpy_model(np.asarray(prepare(y, s, cfg_gp).data.y))
    res["gpy_note"] = why
    if args.convergence:
        if "gplvm_ours" in _chosen_parts(args):
            _time_gpy_fit(gpy, iters, res)
            # this run's GPy 100-evaluation time beside ours; the full run's stays in the table
            res["convergence_gpy100_s"] = res.pop("gpy_gplvm_fit_s")

        def save():
            _merge_evals(dict(res), args.out, what="time-to-convergence")

        _time_convergence(y, s, cfg_gp, gpy, args, res, save=save)
        return 0
    contenders = _contenders(y, s, cfg_gp, gpy, res)
    _time_evaluations(contenders, args, gpy, res)
    _time_breakdown(y, s, cfg_gp, contenders["gplvm"], args, res)
    if args.evals_only:
        _merge_evals(res, args.out)
        return 0
    res["evals_only_run"] = None
    _time_gpy_fit(gpy, iters, res)
    panels = _time_fits(y, s, cfg_gp, iters, gpy, res)
    _time_convergence(y, s, cfg_gp, gpy, args, res)
    _save_maps(panels, s, groups, args.out)
    _time_restarts(y, s, iters, args, res)
    res["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    _write_results(res, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
