"""Where the default GPDM's objective goes after the first few hundred iterations, and the
channel scales W fitted jointly (the default) against their closed form (``w_update =
"profile"``).

The demo's data (the embedded generator, ``--variations`` sequences per pattern), the
default GPDM (``FitConfig(model="gpdm")``) with the convergence test switched off, run
``--iters`` iterations in chunks of ``--chunk``, once per ``w_update``, each compiled first
by a one-chunk fit. After every chunk it records the wall seconds, the objective, and what
moved: the pose noise precision β, the dynamics noise precision, the largest channel noise
precision ``β w_d²`` (capped at the floor ``CHANNEL_PRECISION_MAX``), the channels at that
cap, and the RMS change of the latents X since the previous chunk (in X's own units; X has
unit variance at the start). For each mode: the first iteration and wall second at or below
each of ``--targets`` (objective values; default the joint fit's objective after 200 and
1000 iterations, those of the demo's budget and the default cap).

Writes ``experiments/results/gpdm_descent.json``.

Usage: ``python experiments/gpdm_descent.py [--iters 1000] [--chunk 50] [--variations 10]``
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from pathlib import Path

from jaxlrl import runtime

runtime.configure()  # XLA flags before the first computation
import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_json  # noqa: E402

from jaxlrl import latent, motion  # noqa: E402
from jaxlrl.latent import FitConfig  # noqa: E402
from jaxlrl.latent.fit_config import prepare  # noqa: E402
from jaxlrl.latent.gpdm import CHANNEL_PRECISION_MAX, W_UPDATES, channel_log_w  # noqa: E402
from jaxlrl.motion import DataSource  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"


def _stats(st, prev_x, prep, w_update):
    loop = jax.tree_util.tree_map(lambda a: np.asarray(a)[0], st.loop)
    p = loop.params
    x = np.asarray(p.x)
    cap = float(np.log(CHANNEL_PRECISION_MAX))
    log_beta = min(float(p.ky.log_beta), cap)
    log_w = channel_log_w(
        p, prep.data.y, bias=prep.spec.bias, jitter=loop.jitter, w_update=w_update
    )  # the channel scales the objective used (closed form for "profile"), capped
    log_prec = log_beta + 2.0 * np.asarray(log_w)
    return x, {
        "iteration": int(loop.it),
        "objective": float(loop.value),
        "beta": float(np.exp(log_beta)),
        "dyn_beta": float(np.exp(min(float(p.kx.log_beta), cap))),
        "max_channel_precision": float(np.exp(log_prec.max())),
        "channels_at_floor": int(np.sum(log_prec >= cap - 1e-6)),
        "x_rms_change": None if prev_x is None else float(np.sqrt(np.mean((x - prev_x) ** 2))),
    }


class _Stop(Exception):
    pass


def _stop(_):
    raise _Stop


def run_mode(ds, w_update: str, iters: int, chunk: int) -> dict:
    cfg = FitConfig(
        model="gpdm", iters=iters, ftol=0.0, gtol=0.0, chunk_iters=chunk, w_update=w_update
    )
    t = time.perf_counter()
    with contextlib.suppress(_Stop):  # compile: the same config, stopped after one chunk
        latent.fit(ds.Y, ds.seq_starts, cfg, on_chunk=_stop)
    compile_s = time.perf_counter() - t
    prep = prepare(ds.Y, ds.seq_starts, cfg)
    trace, prev, aside = [], [None], [0.0]  # aside: seconds spent on the records
    t0 = time.perf_counter()

    def on_chunk(st):
        t = time.perf_counter()
        x, row = _stats(st, prev[0], prep, w_update)
        prev[0] = x
        row["seconds"] = t - t0 - aside[0]
        trace.append(row)
        aside[0] += time.perf_counter() - t

    _, info = latent.fit(ds.Y, ds.seq_starts, cfg, on_chunk=on_chunk)
    wall = time.perf_counter() - t0 - aside[0]
    return {
        "w_update": w_update,
        "compile_s": compile_s,
        "fit_s": wall,
        "iterations": int(info.n_iters),
        "objective": float(info.objective),
        "seconds_per_iteration": wall / max(1, int(info.n_iters)),
        "trace": trace,
    }


def _first_at(trace, target):
    for row in trace:
        if row["objective"] <= target:
            return {"iteration": row["iteration"], "seconds": row["seconds"]}
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--iters", type=int, default=1000)
    ap.add_argument("--chunk", type=int, default=50)
    ap.add_argument("--variations", type=int, default=10, help="sequences per pattern")
    ap.add_argument("--targets", type=float, nargs="*", default=None)
    ap.add_argument("--out", default=str(RESULTS / "gpdm_descent.json"))
    args = ap.parse_args(argv)
    ds = motion.load_dataset(DataSource(kind="embedded", seed=0, variations=args.variations))
    load_before = list(os.getloadavg())
    modes = {w: run_mode(ds, w, args.iters, args.chunk) for w in W_UPDATES}
    joint = modes["joint"]["trace"]
    targets = args.targets
    if not targets:
        at = {row["iteration"]: row["objective"] for row in joint}
        targets = [at[i] for i in (200, args.iters) if i in at]
    out = {
        "data": {
            "source": "embedded",
            "variations": args.variations,
            "frames": int(ds.n_frames),
            "channels": int(np.asarray(ds.Y).shape[1]),
        },
        "config": "FitConfig(model='gpdm') defaults, ftol = gtol = 0 (no convergence test)",
        "channel_precision_max": CHANNEL_PRECISION_MAX,
        "iters": args.iters,
        "chunk": args.chunk,
        "cores": os.cpu_count(),
        "load_average_before": load_before,
        "load_average_after": list(os.getloadavg()),
        "targets": targets,
        "modes": modes,
        "time_to_target": {
            w: [_first_at(m["trace"], t) for t in targets] for w, m in modes.items()
        },
    }
    write_json(Path(args.out), out)
    for w, m in modes.items():
        print(w, f"{m['objective']:.0f} after {m['iterations']} in {m['fit_s']:.1f} s")
    print(json.dumps(out["time_to_target"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
