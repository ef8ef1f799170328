"""Throughput benchmark of the batched learners (issues 4 and 15).

Learner-steps per second (summed over the batch) on the 50×40×8 grid for the batched
learner's variants — the pure-JAX lockstep loop (``kernel="xla"``: dense and sparse traces,
threefry and hash draws) and the native FFI kernel (``kernel="native"``, sparse traces, the
planner's default route), on 1 and 2 XLA devices — against the loops a practitioner writes
instead: the same SARSA(λ) in Numba (``_numba_peer.py``: the same ring-buffer truncation K,
tasks, episodes, ε-greedy rule and ε decay, hash draws; one thread, and ``numba.prange`` over
all cores, also with only the ring slots of the current episode visited) and a plain NumPy
loop of the paper's Figure 1. Every variant is compiled first and then timed in interleaved
rounds (median of the rounds), so contention from other processes hits all of them alike.
Also: learning quality beside speed (greedy-path success rate, mean episode length) and the
Numba peer checked against the JAX learner on the same tasks (same draws: identical
trajectories expected; threefry draws: equal in distribution), cost against batch size B =
1 … 4096 and devices (1, 2) with a figure (``bench_rl_scaling.png``), memory per learner,
compile times, the dense update's memory-bandwidth bound. Writes
``experiments/results/bench_rl.json``.

    python experiments/bench_rl.py            # full (several minutes on 2 cores)
    python experiments/bench_rl.py --quick    # under a minute
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time
from pathlib import Path

if "--xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
    # splitting the batch over 2 host devices uses both cores (see the measurements)
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"
    ).strip()

from _machine import cpu_jiffies, steal_fraction  # noqa: E402

from jaxlrl import runtime  # noqa: E402

runtime.configure()  # XLA flags before the first computation
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxlrl.pipeline.config import learner_config  # noqa: E402
from jaxlrl.rl import (  # noqa: E402
    Box,
    LearnerConfig,
    RewardConfig,
    Task,
    batch_layout,
    compile_task,
    epsilon_at,
    make_grid_mdp,
    make_keys,
    make_run,
    native,
    resolve_kernel,
    run_batch,
    stack_tasks,
)

NX, NY, A = 50, 40, 8


def synthetic_grid():
    """A 50×40 grid whose confident region is a band (like a GPDM's data manifold) and whose
    'fist' position is a smooth map of the grid coordinates (body frame, data units)."""
    gx, gy = np.linspace(-2, 2, NX), np.linspace(-1.6, 1.6, NY)
    X, Y = np.meshgrid(gx, gy, indexing="ij")
    dist = np.abs(Y - 0.6 * np.sin(1.5 * X))
    var = (0.02 + 1.0 - np.exp(-((dist / 0.35) ** 2))).reshape(-1)
    fist = np.stack([4 * X, 14 + 3 * Y, 18 + 2 * np.cos(X) + Y], -1).reshape(-1, 3)
    elbow = 0.5 * fist + np.array([0.0, 7.0, 9.0])
    return make_grid_mdp(
        (NX, NY), var, fist, np.stack([elbow, fist], 1), points=np.stack([X, Y], -1).reshape(-1, 2)
    )


def tasks_for(mdp):
    fist = np.asarray(mdp.effector)
    var = np.asarray(mdp.variance)
    start = int(np.argmin(np.where(np.abs(np.asarray(mdp.points)[:, 0] + 1.5) < 0.1, var, 9)))
    out = []
    for i, xt in enumerate((-1.0, -0.7, -0.4, -1.2)):
        s = int(np.argmin(np.where(np.abs(np.asarray(mdp.points)[:, 0] - xt) < 0.05, var, 9)))
        c = fist[s]
        target = Box(tuple(c - [0.4, 0.4, 0.4]), tuple(c + [0.4, 0.4, 0.4]))
        mid = fist[
            int(
                np.argmin(
                    np.where(np.abs(np.asarray(mdp.points)[:, 0] - (xt - 1.5) / 2) < 0.05, var, 9)
                )
            )
        ]
        obst = Box(tuple(mid - [0.3, 0.3, 0.3]), tuple(mid + [0.3, 0.3, 0.3]))
        out.append(Task(f"t{i}", target))
        out.append(Task(f"t{i}_obst", target, obstacles=(obst,)))
    return out, start


def numpy_figure1_steps_per_s(next_state, reward, terminal, start, cfg, budget_s):
    """Plain NumPy SARSA(λ) of Figure 1 (dense traces, one learner): steps per second."""
    rng = np.random.default_rng(0)
    S = next_state.shape[0]
    Q = np.zeros((S, A), np.float32)
    e = np.zeros((S, A), np.float32)
    gl, alpha, gamma, eps = (
        np.float32(cfg.gamma * cfg.lam),
        np.float32(cfg.alpha),
        np.float32(cfg.gamma),
        cfg.epsilon,
    )

    def choose(row):
        return int(rng.integers(A)) if rng.random() < eps else int(np.argmax(row))

    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < budget_s:
        e[:] = 0
        s = start
        a = choose(Q[s])
        for _ in range(cfg.max_steps):
            s2 = next_state[s, a]
            r = reward[s2]
            a2 = choose(Q[s2])
            delta = r + (0.0 if terminal[s2] else gamma * Q[s2, a2]) - Q[s, a]
            e[s, a] += 1
            Q += alpha * delta * e
            e *= gl
            steps += 1
            s, a = s2, a2
            if terminal[s2]:
                break
    return steps / (time.perf_counter() - t0)


def bandwidth_gb_s(nbytes=256 * 2**20, reps=5):
    """Copy bandwidth (read + write) of a large float32 array with NumPy."""
    a = np.ones(nbytes // 4, np.float32)
    b = np.empty_like(a)
    best = np.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        np.copyto(b, a)
        best = min(best, time.perf_counter() - t0)
    return 2 * nbytes / best / 1e9


def peak_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _subset(arrays, starts, batch):
    """``(tasks, starts, seeds per task)`` for a batch of ``batch`` learners."""
    T = np.shape(arrays.reward)[0]
    if batch < T:
        return type(arrays)(*(np.asarray(f)[:batch] for f in arrays)), starts[:batch], 1
    return arrays, starts, max(1, batch // T)


class JaxVariant:
    """One batched-learner variant: ``kernel`` route, trace impl, draws, devices."""

    def __init__(self, impl, rng, kernel, devices):
        self.impl, self.rng, self.kernel, self.devices = impl, rng, kernel, devices
        self.name = f"{impl}/{rng}/{kernel}/d{devices}"

    def cfg(self, base):
        return LearnerConfig(impl=self.impl, rng=self.rng, kernel=self.kernel, **base)

    def run(self, mdp, arrays, starts, batch, base, seed0=10_000):
        tasks, st, per_task = _subset(arrays, starts, batch)
        res = run_batch(
            mdp, tasks, st, np.arange(per_task) + seed0, self.cfg(base), shard=self.devices > 1
        )
        return res, int(res.steps.sum())


class NumbaVariant:
    """The Numba peer: serial, or ``prange`` over ``threads`` threads (hash draws)."""

    def __init__(self, threads, live_only=False):
        self.threads, self.live_only = threads, live_only
        self.name = f"numba/{'serial' if threads == 1 else f'{threads}threads'}" + (
            "/live" if live_only else ""
        )

    def run(self, mdp, arrays, starts, batch, base, seed0=10_000):
        import _numba_peer as peer
        import numba

        tasks, st, per_task = _subset(arrays, starts, batch)
        T = np.shape(tasks.reward)[0]
        cfg = LearnerConfig(impl="sparse", rng="hash", **base)
        tidx, sidx, _ = batch_layout(T, per_task)
        keys = np.asarray(jax.random.key_data(make_keys(np.arange(per_task) + seed0)))[sidx]
        eps = np.asarray(epsilon_at(cfg, jnp.arange(cfg.episodes + 1)), np.float32)
        eps = np.broadcast_to(eps, (cfg.episodes + 1,))
        args = (np.asarray(mdp.next_state), tasks, tidx, st[tidx], keys, eps, cfg)
        if self.threads == 1:
            q, steps, returns, success = peer.sarsa_serial(*args, live_only=self.live_only)
        else:
            numba.set_num_threads(self.threads)
            q, steps, returns, success = peer.sarsa_parallel(*args, live_only=self.live_only)
        return (steps, success), int(steps.sum())


def _quality(variant, res, base):
    if isinstance(variant, NumbaVariant):
        steps, success = res
    else:
        steps, success = res.steps, res.success
    return {
        "success_rate": float(np.mean(success)),
        "mean_episode_length": float(steps.mean()),
        "final_mean_episode_length": float(steps[:, -max(1, base["episodes"] // 5) :].mean()),
    }


def _cpu_s():
    """CPU seconds (user + system) used so far by every thread of this process."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _timed(variant, mdp, arrays, starts, batch, base):
    before = cpu_jiffies()
    c0, t0 = _cpu_s(), time.perf_counter()
    res, steps = variant.run(mdp, arrays, starts, batch, base)
    wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
    return res, steps, (wall, cpu), steps_frac(before)


def steps_frac(before):
    return steal_fraction(before, cpu_jiffies())


def bench_batch(variants, mdp, arrays, starts, batch, base, rounds):
    """Every variant at one batch size: a first (compiling) run each, then ``rounds``
    interleaved timed rounds (the order rotates each round). Returns one entry per variant
    (median steps/s; each round's value kept) and the results of the last round."""
    first, results, samples = {}, {}, {v.name: [] for v in variants}
    steal = {v.name: [] for v in variants}
    for v in variants:
        t0 = time.perf_counter()
        v.run(mdp, arrays, starts, batch, base)
        first[v.name] = time.perf_counter() - t0
    for r in range(rounds):
        order = variants[r % len(variants) :] + variants[: r % len(variants)]
        for v in order:
            res, steps, (wall, cpu), st = _timed(v, mdp, arrays, starts, batch, base)
            samples[v.name].append((steps, wall, cpu))
            steal[v.name].append(st)
            results[v.name] = res
    out = []
    for v in variants:
        sps = [n / w for n, w, _ in samples[v.name]]
        med = float(np.median(sps))
        walls = [w for _, w, _ in samples[v.name]]
        cpus = [c for _, _, c in samples[v.name]]
        entry = {
            "variant": v.name,
            "batch": batch,
            "devices": getattr(v, "devices", 1),
            "threads": getattr(v, "threads", None),
            "episodes": base["episodes"],
            "learner_steps": samples[v.name][0][0],
            "run_s": float(np.median(walls)),
            "steps_per_s": med,
            "steps_per_s_rounds": sps,
            # contention-robust: steps per CPU-second of this process (all its threads)
            "cpu_s": float(np.median(cpus)),
            "steps_per_cpu_s": float(np.median([n / c for n, _, c in samples[v.name]])),
            "first_run_s": first[v.name],
            "compile_s": max(first[v.name] - float(np.median(walls)), 0.0),
            **_quality(v, results[v.name], base),
            "peak_rss_mb": peak_rss_mb(),
            "cpu_steal_fraction": None if None in steal[v.name] else float(np.mean(steal[v.name])),
        }
        if isinstance(v, JaxVariant):
            entry.update(impl=v.impl, rng=v.rng, kernel=v.kernel, algorithm="sarsa")
        out.append(entry)
        print(
            f"{v.name:28s} B={batch:5d} {med:.3e} steps/s {entry['steps_per_cpu_s']:.3e}/cpu-s "
            f"first run {first[v.name]:.1f}s "
            f"success {entry['success_rate']:.2f} mean len {entry['mean_episode_length']:.1f}",
            flush=True,
        )
    return out, results


def _parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a smaller case (< 1 minute)")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "bench_rl.json"))
    return parser.parse_args(argv)


def _learner_base(episodes):
    """The learner settings every variant shares: the issue's γ = 0.9, λ = 0.95 (K = 67),
    α = 0.3, and the planner's ε schedule (ε, its per-episode decay and floor)."""
    plan = learner_config()
    eps = {k: getattr(plan, k) for k in ("epsilon", "epsilon_decay", "epsilon_min")}
    return {
        "episodes": episodes,
        "max_steps": 200,
        "eval_every": episodes // 2,
        "alpha": 0.3,
        "lam": 0.95,
        "gamma": 0.9,
        **eps,
    }


def _numpy_baseline(mdp, arrays, start, base, quick):
    """Steps per second of the plain NumPy Figure 1 loop on the first task."""
    return numpy_figure1_steps_per_s(
        np.asarray(mdp.next_state),
        np.asarray(arrays.reward[0], np.float32),
        np.asarray(arrays.terminal[0]),
        start,
        LearnerConfig(**base),
        2.0 if quick else 5.0,
    )


def _peer_check(jax_res, numba_res, jax_tf_res):
    """The Numba peer against the JAX learner on the same learners: with the same (hash)
    draws trajectory for trajectory; against threefry draws, in distribution (success rate:
    two-proportion z; per-learner mean episode length: Welch's t)."""
    steps_n, succ_n = numba_res
    same = {
        "jax_variant_same_draws": "hash",
        "episode_lengths_equal": bool(np.array_equal(steps_n, jax_res.steps)),
        "success_equal": bool(np.array_equal(succ_n, jax_res.success)),
        "success_rate": [float(succ_n.mean()), float(jax_res.success.mean())],
        "mean_episode_length": [float(steps_n.mean()), float(jax_res.steps.mean())],
    }
    p1, p2, n = float(succ_n.mean()), float(jax_tf_res.success.mean()), succ_n.size
    pool = (p1 + p2) / 2
    z = (p1 - p2) / max(np.sqrt(2 * pool * (1 - pool) / n), 1e-12)
    l1, l2 = steps_n.mean(axis=1), jax_tf_res.steps.mean(axis=1)
    t = (l1.mean() - l2.mean()) / np.sqrt(l1.var(ddof=1) / l1.size + l2.var(ddof=1) / l2.size)
    dist = {
        "jax_variant_other_draws": "threefry",
        "success_rate": [p1, p2],
        "success_z": float(z),
        "mean_episode_length": [float(l1.mean()), float(l2.mean())],
        "episode_length_welch_t": float(t),
        "equal_in_distribution": bool(abs(z) < 4 and abs(t) < 4),
    }
    return {"learners": int(n), "same_draws": same, "threefry_draws": dist}


def _memory_per_learner(base, num_states):
    """Bytes per learner of the batched state (Q, trace, curves and bookkeeping) from the
    shapes of a fresh batch of 1, and the Numba peer's Q + ring."""
    cfg = resolve_kernel(LearnerConfig(impl="sparse", **base))
    fns = make_run(cfg, num_states, A)
    shape = jax.eval_shape(fns.init, make_keys([0]), jnp.zeros(1, jnp.int32))
    ln = shape.learner

    def nbytes(tree):
        return int(sum(x.size * x.dtype.itemsize for x in jax.tree_util.tree_leaves(tree)))

    q, trace = nbytes(ln.q), nbytes(ln.trace)
    total = nbytes(shape)
    K = cfg.sparse_len
    return {
        "K": K,
        "q_bytes": q,
        "trace_bytes": trace,
        "curves_and_state_bytes": total - q - trace,
        "total_bytes": total,
        "native_scratch_bytes_per_thread": K * (4 + 4),
        "numba_q_plus_ring_bytes": q + K * (8 + 8 + 4),
    }


def _figure(scaling, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    names = sorted({r["variant"] for r in scaling}, key=lambda n: (n.startswith("numba"), n))
    for name in names:
        rows = sorted((r for r in scaling if r["variant"] == name), key=lambda r: r["batch"])
        style = "--" if name.startswith("numba") else "-"
        ax.plot(
            [r["batch"] for r in rows], [r["steps_per_s"] for r in rows], style, marker="o",
            label=name,
        )  # fmt: skip
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("learners B")
    ax.set_ylabel("learner-steps / s (median of interleaved rounds)")
    ax.set_title("SARSA(λ) on the 50×40×8 grid, K = 67 ring; 2 shared cores")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _write_results(out, path):
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(out, indent=2))


def _kernel_status() -> str:
    path, why = native.load_result()
    return f"loaded {path.name}" if path is not None else f"not built: {why}"


def _measure(args) -> dict:
    """Every timing of the benchmark (sections 1-3 and the baselines), as named values."""
    mdp = synthetic_grid()
    specs, start = tasks_for(mdp)
    arrays = stack_tasks([compile_task(mdp, t, RewardConfig(step_reward=-0.01)) for t in specs])
    starts = np.full(len(specs), start)
    quick = args.quick
    base = _learner_base(10 if quick else 40)
    cores = runtime.cpu_cores()
    devs = (1, 2) if jax.device_count() >= 2 else (1,)
    main_batch = 256 if quick else 1024
    rounds = 1 if quick else 3
    native.load()
    print(f"native kernel: {native.status()}")

    # 1. every variant at the main batch size, interleaved
    xla = JaxVariant("sparse", "threefry", "xla", devs[-1])
    variants = [] if quick else [xla]  # quick: the lockstep loop's compiles take too long
    variants += [JaxVariant("sparse", r, "native", d) for r in ("threefry", "hash") for d in devs]
    variants += [NumbaVariant(1), NumbaVariant(cores), NumbaVariant(cores, live_only=True)]
    main_runs, main_res = bench_batch(variants, mdp, arrays, starts, main_batch, base, rounds)
    small = [JaxVariant("dense", "threefry", "xla", devs[-1]), xla]
    small.append(JaxVariant("sparse", "threefry", "native", devs[-1]))
    runs = bench_batch(small, mdp, arrays, starts, 1 if quick else 64, base, rounds)[0]
    runs += main_runs

    by = {r["variant"]: r for r in main_runs}
    jax_runs = [r for r in main_runs if not r["variant"].startswith("numba")]
    best = max(jax_runs, key=lambda r: r["steps_per_s"])
    best_v = next(v for v in variants if v.name == best["variant"])

    # 2. the Numba peer against the JAX learner on the same learners
    check = _peer_check(
        main_res[f"sparse/hash/native/d{devs[-1]}"],
        main_res[NumbaVariant(cores).name],
        main_res[f"sparse/threefry/native/d{devs[-1]}"],
    )

    # 3. cost against size and devices: the best variant's route on 1 and 2 devices, the peer
    sizes = (1, 16, 64, 256) if quick else (1, 16, 64, 256, 1024, 4096)
    scale_vs = [JaxVariant(best_v.impl, best_v.rng, best_v.kernel, d) for d in devs]
    scale_vs += [NumbaVariant(1), NumbaVariant(cores)]
    scaling = []
    for b in sizes:
        if b == main_batch:
            scaling += [by[v.name] for v in scale_vs]
            continue
        scaling += bench_batch(scale_vs, mdp, arrays, starts, b, base, rounds)[0]
    fig_path = Path(args.out).with_name("bench_rl_scaling.png")
    _figure(scaling, fig_path)
    return {
        "quick": quick,
        "base": base,
        "cores": cores,
        "main_batch": main_batch,
        "rounds": rounds,
        "runs": runs,
        "by": by,
        "xla": xla,
        "best": best,
        "check": check,
        "scaling": scaling,
        "fig_path": fig_path,
        "np_sps": _numpy_baseline(mdp, arrays, start, base, quick),
    }


def _results(m: dict) -> dict:
    """``bench_rl.json``'s content from :func:`_measure`'s values."""
    by, best, cores, xla = m["by"], m["best"], m["cores"], m["xla"]
    peer, serial = by[NumbaVariant(cores).name], by[NumbaVariant(1).name]
    np_sps = m["np_sps"]
    bw = bandwidth_gb_s()
    bytes_per_step = 2 * 2 * NX * NY * A * 4
    dense = [r for r in m["runs"] if r.get("impl") == "dense"]
    return {
        "quick": m["quick"],
        "grid": [NX, NY, A],
        "devices": jax.device_count(),
        "cores": cores,
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "load_average_at_end": os.getloadavg(),
        # the file name only: the cache folder is this machine's
        "native_kernel": _kernel_status(),
        "learner": m["base"],
        "main_batch": m["main_batch"],
        "rounds": m["rounds"],
        "runs": m["runs"],
        "best_variant": best["variant"],
        "best_at_max_batch": {
            "variant": best["variant"],
            "batch": m["main_batch"],
            "steps_per_s": best["steps_per_s"],
            "speedup_vs_numpy": best["steps_per_s"] / np_sps,
            "speedup_vs_numba": best["steps_per_s"] / peer["steps_per_s"],
            "speedup_vs_numba_serial": best["steps_per_s"] / serial["steps_per_s"],
            "speedup_vs_xla_lockstep": (
                best["steps_per_s"] / by[xla.name]["steps_per_s"] if xla.name in by else None
            ),
        },
        "numba_steps_per_s": peer["steps_per_s"],
        "numba_serial_steps_per_s": serial["steps_per_s"],
        "numba_live_steps_per_s": by[NumbaVariant(cores, live_only=True).name]["steps_per_s"],
        "best_steps_per_cpu_s": best["steps_per_cpu_s"],
        "numba_steps_per_cpu_s": peer["steps_per_cpu_s"],
        "numba_serial_steps_per_cpu_s": serial["steps_per_cpu_s"],
        "numba_threads": cores,
        "numba_vs_jax": m["check"],
        "scaling": m["scaling"],
        "scaling_figure": m["fig_path"].name,
        "memory_per_learner": _memory_per_learner(m["base"], NX * NY),
        "numpy_steps_per_s": np_sps,
        "bandwidth_gb_s": bw,
        "dense_bytes_per_step": bytes_per_step,
        "dense_bound_steps_per_s": bw * 1e9 / bytes_per_step,
        "dense_fraction_of_bound": (
            max(r["steps_per_s"] for r in dense) / (bw * 1e9 / bytes_per_step) if dense else None
        ),
        "peak_rss_mb": peak_rss_mb(),
    }


def main(argv=None):
    args = _parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    m = _measure(args)
    out = _results(m)
    best, cores = m["best"], m["cores"]
    peer, serial = m["by"][NumbaVariant(cores).name], m["by"][NumbaVariant(1).name]
    ratio = best["steps_per_s"] / peer["steps_per_s"]
    same, dist = m["check"]["same_draws"], m["check"]["threefry_draws"]
    print(
        f"B={m['main_batch']}: best {best['variant']} {best['steps_per_s']:.3e} steps/s; numba "
        f"{cores} threads {peer['steps_per_s']:.3e} (x{ratio:.2f}), serial "
        f"{serial['steps_per_s']:.3e}; numpy {m['np_sps']:.3e}; peer check: same draws "
        f"identical {same['episode_lengths_equal']}, threefry equal in distribution "
        f"{dist['equal_in_distribution']}"
    )
    _write_results(out, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
