"""The paper's coordinates: which reading of its boxes falls on the punches a GPDM grid offers.

The paper gives its four boxes and the Figure 6 threshold "z > 15" with no units and no
origin. For each candidate reading (origin on the ground or at the pelvis; data units or
inches), this counts the grid states of a fitted GPDM (the planner's 60 × 48 grid) whose
left fist lies inside each box — all of them, and the confident ones (GP variance at most
the 95th percentile of the grid variance at the training data's latent points,
``pipeline.confidence_reference``) — and the training frames inside.

Run: ``python experiments/coordinates.py [--data cmu] [--iters N]``; writes
``experiments/results/coordinates_<data>.json`` and prints a Markdown table.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _common import parser, plan_config, write_json  # noqa: E402

from jaxlrl import motion  # noqa: E402
from jaxlrl import pipeline as P  # noqa: E402
from jaxlrl.pipeline.config import CONFIDENT_QUANTILE, PAPER_TASKS  # noqa: E402
from jaxlrl.pipeline.coords import READINGS, box_counts, to_reading  # noqa: E402
from jaxlrl.pipeline.space import confidence_reference  # noqa: E402

#: Fit budget of the table (L-BFGS iterations), the same on both datasets.
DEFAULT_ITERS = 100


def _boxes() -> dict[str, tuple]:
    return {t["name"]: (t["target"]["min"], t["target"]["max"]) for t in PAPER_TASKS}


def _counts(ds, model, grid) -> list[dict]:
    threshold = float(np.quantile(confidence_reference(grid, model.x), CONFIDENT_QUANTILE))
    joints = np.asarray(grid.joints)
    data_joints = motion.fk_numpy(ds.skeleton, ds.Y)
    eff = motion.effector_index(ds.skeleton, "left_fist")
    rows = []
    for reading in READINGS:
        counts = box_counts(
            joints,
            np.asarray(grid.variance),
            threshold,
            _boxes(),
            reading,
            effector=eff,
            length_unit=ds.skeleton.length_unit,
            data_joints=data_joints,
        )
        fist = to_reading(joints[:, eff], joints[:, 0], reading, ds.skeleton.length_unit)
        conf = np.asarray(grid.variance) <= threshold
        rows.append(
            {
                **reading.to_dict(),
                "reading": reading.name,
                "boxes": counts,
                "confident_fist_lo": fist[conf].min(0).tolist(),
                "confident_fist_hi": fist[conf].max(0).tolist(),
                "confident_z_over_15": int((fist[conf, 2] > 15).sum()),
            }
        )
    return rows


def _table(rows: list[dict]) -> str:
    names = list(_boxes())
    head = "| reading | " + " | ".join(f"({n}) states / confident / data" for n in names)
    lines = [head + " | confident z > 15 |", "|---" * (len(names) + 2) + "|"]
    for r in rows:
        cells = [
            f"{b['states']} / {b['confident_states']} / {b['data_frames']}"
            for b in (r["boxes"][n] for n in names)
        ]
        lines.append(
            f"| {r['reading']} | " + " | ".join(cells) + f" | {r['confident_z_over_15']} |"
        )
    return "\n".join(lines)


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    cfg = plan_config(args)
    if cfg.fit_iters is None:
        cfg = dataclasses.replace(cfg, fit_iters=DEFAULT_ITERS)
    ds = P.load_dataset(cfg)
    model, info = P.fit_latent(ds, cfg)
    grid = P.build_grid(model, ds, cfg)
    rows = _counts(ds, model, grid)
    print(_table(rows))
    write_json(
        Path(args.out) / f"coordinates_{args.data}.json",
        {
            "data": args.data,
            "n_frames": int(ds.n_frames),
            "fit_iters": cfg.fit_iters,
            "fit_objective": float(info.objective),
            "confident": "GP variance <= 95th percentile of the grid variance at the training "
            "latents (each latent's nearest grid state; pipeline.confidence_reference)",
            "grid_shape": list(cfg.grid_shape),
            "readings": rows,
            "table_markdown": _table(rows),
        },
    )


if __name__ == "__main__":
    main()
