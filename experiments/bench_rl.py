"""Throughput benchmark of the batched learners (issue 4).

Learner-steps per second (summed over the batch) for B = 1, 64, 1024 learners on the
50×40×8 grid, for dense and sparse traces, against a plain NumPy per-learner loop of the
paper's Figure 1; compile time separately; peak memory; the memory-bandwidth bound of the
dense update (2 tables × S·A × 4 bytes, read and write, per learner-step ÷ bandwidth
measured here); learning quality (greedy-path success rate, mean episode length) beside
speed. Writes ``experiments/results/bench_rl.json``.

    python experiments/bench_rl.py            # full (a few minutes on 2 cores)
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
import numpy as np  # noqa: E402

from jaxlrl.rl import (
    Box,
    LearnerConfig,
    RewardConfig,
    Task,
    compile_task,  # noqa: E402
    make_grid_mdp,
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


def bench_one(mdp, arrays, starts, batch, cfg):
    T = np.shape(arrays.reward)[0]
    per_task = max(1, batch // T) if batch >= T else 1
    if batch < T:
        arrays = type(arrays)(*(np.asarray(f)[:batch] for f in arrays))
        starts = starts[:batch]
        T = batch
    seeds = np.arange(per_task)
    t0 = time.perf_counter()
    run_batch(mdp, arrays, starts, seeds, cfg)
    first = time.perf_counter() - t0
    before = cpu_jiffies()
    t0 = time.perf_counter()
    res = run_batch(mdp, arrays, starts, seeds + 10_000, cfg)
    wall = time.perf_counter() - t0
    steal = steal_fraction(before, cpu_jiffies())
    total = int(res.steps.sum())
    return {
        "variant": f"{cfg.impl}/{cfg.rng}",
        "impl": cfg.impl,
        "rng": cfg.rng,
        "algorithm": cfg.algorithm,
        "batch": int(T * per_task),
        "episodes": cfg.episodes,
        "learner_steps": total,
        "run_s": wall,
        "steps_per_s": total / wall,
        "compile_s": max(first - wall, 0.0),
        "success_rate": float(res.success.mean()),
        "mean_episode_length": float(res.steps.mean()),
        "final_mean_episode_length": float(res.steps[:, -max(1, cfg.episodes // 5) :].mean()),
        "peak_rss_mb": peak_rss_mb(),
        "cpu_steal_fraction": steal,
    }


VARIANTS = (("dense", "threefry"), ("sparse", "threefry"), ("sparse", "hash"))


def _parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a smaller case (< 1 minute)")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "bench_rl.json"))
    return parser.parse_args(argv)


def _learner_base(episodes):
    """The learner settings every variant shares."""
    return {
        "episodes": episodes,
        "max_steps": 200,
        "eval_every": episodes // 2,
        "alpha": 0.3,
        "lam": 0.95,
        "gamma": 0.9,
        "epsilon": 0.1,
    }


def _bench_variants(mdp, arrays, starts, batches, base):
    """Every batch size × learner variant (dense traces only up to B = 64); prints a line
    per run and returns the runs."""
    runs = []
    for batch in batches:
        for impl, rng in VARIANTS:
            if impl == "dense" and batch > 64:
                continue  # memory-bound (see dense_bound_steps_per_s); minutes at B = 1024
            cfg = LearnerConfig(impl=impl, rng=rng, **base)
            r = bench_one(mdp, arrays, starts, batch, cfg)
            runs.append(r)
            print(
                f"{r['variant']:16s} B={r['batch']:5d} {r['steps_per_s']:.3e} steps/s "
                f"compile {r['compile_s']:.1f}s success {r['success_rate']:.2f} "
                f"mean len {r['mean_episode_length']:.1f}",
                flush=True,
            )
    return runs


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


def _summary(quick, runs, np_sps):
    """The results: runs, the NumPy baseline and the dense update's bandwidth bound."""
    bw = bandwidth_gb_s()
    bytes_per_step = 2 * 2 * NX * NY * A * 4
    bound = bw * 1e9 / bytes_per_step
    dense_big = [
        r
        for r in runs
        if r["impl"] == "dense"
        and r["batch"] == max(x["batch"] for x in runs if x["impl"] == "dense")
    ]
    return {
        "quick": quick,
        "grid": [NX, NY, A],
        "devices": jax.device_count(),
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "runs": runs,
        "numpy_steps_per_s": np_sps,
        "bandwidth_gb_s": bw,
        "dense_bytes_per_step": bytes_per_step,
        "dense_bound_steps_per_s": bound,
        "dense_fraction_of_bound": (dense_big[0]["steps_per_s"] / bound) if dense_big else None,
        "peak_rss_mb": peak_rss_mb(),
    }


def _best_at_max_batch(runs, batches, np_sps):
    best = max((r for r in runs if r["batch"] == max(batches)), key=lambda r: r["steps_per_s"])
    return best, {
        "variant": best["variant"],
        "steps_per_s": best["steps_per_s"],
        "speedup_vs_numpy": best["steps_per_s"] / np_sps,
    }


def _write_results(out, path):
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(out, indent=2))


def main(argv=None):
    args = _parse_args(argv)
    jax.config.update("jax_enable_x64", True)

    mdp = synthetic_grid()
    specs, start = tasks_for(mdp)
    arrays = stack_tasks([compile_task(mdp, t, RewardConfig(step_reward=-0.01)) for t in specs])
    starts = np.full(len(specs), start)
    episodes = 10 if args.quick else 40
    batches = (1, 64, 1024) if not args.quick else (1, 64)
    base = _learner_base(episodes)
    runs = _bench_variants(mdp, arrays, starts, batches, base)
    np_sps = _numpy_baseline(mdp, arrays, start, base, args.quick)
    out = _summary(args.quick, runs, np_sps)
    best, out["best_at_max_batch"] = _best_at_max_batch(runs, batches, np_sps)
    print(
        f"numpy {np_sps:.3e} steps/s; bandwidth {out['bandwidth_gb_s']:.1f} GB/s -> dense bound "
        f"{out['dense_bound_steps_per_s']:.3e} steps/s; best at B={max(batches)}: "
        f"{best['variant']} {best['steps_per_s']:.3e} ({best['steps_per_s'] / np_sps:.1f}x numpy)"
    )
    _write_results(out, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
