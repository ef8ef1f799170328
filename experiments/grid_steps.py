"""How far one grid move carries the pose, per capture: the measurement behind "a grid and
move limit chosen from the data" (issue 22), on the captures of ``generality.py``.

Per capture (a 200-iteration GPDM, the planner's confidence threshold) and grid shape
(60 × 48, the default, then 1.5× and 2× finer over the same extent): the median RMS joint
displacement of one move between two confident grid states, in the data's median frame
steps (``median_confident_move``), the share of those moves longer than the default move
limit (``limited_confident``, the moves the limit turns into stays), the same two over all
in-grid moves, and the confident states. A grid on which the median confident move is about
one frame step plans poses as far apart as consecutive frames; the default grid's median
runs from under one frame step to several, capture by capture.

Per grid also the planner's confidence bound (``confidence_bound``: its quantile of the grid
variance at the data's nearest grid states, so it moves with the grid) and the share of
grid states under it (``confident_fraction``), against a bound no grid enters
(``midpoint_bound``, per capture: the same quantile of the GP variance at the midpoints of
consecutive training latents) and the share under that (``confident_fraction_midpoint``).

Run: ``python experiments/grid_steps.py [--captures NAME ...]``; writes
``experiments/results/grid_steps.json``.
"""

from __future__ import annotations

import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _common import parser, write_json  # noqa: E402
from generality import FIT_ITERS, captures, work_dir  # noqa: E402

from jaxlrl import pipeline as P  # noqa: E402
from jaxlrl import rl  # noqa: E402
from jaxlrl.latent import predict  # noqa: E402
from jaxlrl.pipeline.config import (  # noqa: E402
    CONFIDENT_QUANTILE,
    DEFAULT_GRID_SHAPE,
    DEFAULT_MAX_MOVE_STEP,
)
from jaxlrl.pipeline.metrics import data_kinematics, move_steps  # noqa: E402
from jaxlrl.pipeline.space import confidence_bound  # noqa: E402

#: Grid shapes measured: the default and 1.5x, 2x finer.
FACTORS = (1.0, 1.5, 2.0)


def midpoint_bound(model) -> float:
    """A confidence bound that no grid enters: the ``CONFIDENT_QUANTILE`` of the GP variance
    at the midpoints of consecutive training latents (within each sequence), the points a
    trajectory through the data passes between its frames."""
    x = np.asarray(model.x)
    s = np.asarray(model.seq_starts)
    ends = np.append(s[1:], len(x))
    mids = np.concatenate([(x[a : b - 1] + x[a + 1 : b]) / 2 for a, b in zip(s, ends) if b - a > 1])
    _, var = predict(model, jnp.asarray(mids, x.dtype))
    return float(np.quantile(np.asarray(var), CONFIDENT_QUANTILE))


def shape_row(model, ds, kin, shape: tuple[int, int], mid: float) -> dict:
    grid = P.build_grid(model, ds, P.PlanConfig(fit_iters=FIT_ITERS, grid_shape=shape))
    nxt = np.asarray(rl.mdp_from_latent_grid(grid).next_state)
    steps = move_steps(grid.joints, nxt) / kin.step
    bound = confidence_bound(grid, model.x)
    var = np.asarray(grid.variance)
    conf = var <= bound
    moves = nxt != np.arange(nxt.shape[0])[:, None]
    both = moves & conf[:, None] & conf[nxt]
    return {
        "shape": list(shape),
        "median_confident_move": float(np.median(steps[both])),
        "limited_confident": float(np.mean(steps[both] > DEFAULT_MAX_MOVE_STEP)),
        "median_move": float(np.median(steps[moves])),
        "limited": float(np.mean(steps[moves] > DEFAULT_MAX_MOVE_STEP)),
        "confident_states": int(conf.sum()),
        "confidence_bound": bound,
        "confident_fraction": float(conf.mean()),
        "confident_fraction_midpoint": float(np.mean(var <= mid)),
    }


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--captures", nargs="+", default=None, help="names from _captures.py")
    args = p.parse_args()
    caps = captures(work_dir())
    names = args.captures or list(caps)
    out = {
        "fit_iters": FIT_ITERS,
        "max_move_step": DEFAULT_MAX_MOVE_STEP,
        "unit": "the data's median frame step (RMS joint displacement)",
        "captures": {},
    }
    for name in names:
        what, build, skipped = caps[name]
        if skipped:
            out["captures"][name] = {"what": what, "skipped": skipped}
            continue
        t0 = time.perf_counter()
        ds = build()
        model, _ = P.fit_latent(ds, P.PlanConfig(fit_iters=FIT_ITERS))
        kin = data_kinematics(ds)
        nx, ny = DEFAULT_GRID_SHAPE
        shapes = [(round(nx * f), round(ny * f)) for f in FACTORS]
        mid = midpoint_bound(model)
        out["captures"][name] = {
            "what": what,
            "midpoint_bound": mid,
            "grids": [shape_row(model, ds, kin, s, mid) for s in shapes],
            "seconds": time.perf_counter() - t0,
        }
        print(name, out["captures"][name]["grids"][0], flush=True)
    write_json(Path(args.out) / "grid_steps.json", out)


if __name__ == "__main__":
    main()
