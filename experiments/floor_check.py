"""Whether the per-channel noise floor (``β w_d² ≤ CHANNEL_PRECISION_MAX``) binds in the
fits the committed results use: the default GPDM at the experiments' budget (200
iterations) on every capture of the generality benchmark (``experiments/_captures.py``).

Where the largest ``β w_d²`` of a fit stays under the floor, the cap is inactive along it
and the fit is the one the code before the cap made, bit for bit; a capture at the floor
would need its results rerun. Writes ``experiments/results/floor_check.json``.

Usage: ``python experiments/floor_check.py [--iters 200]``
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from jaxlrl import runtime

runtime.configure()  # XLA flags before the first computation
import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _captures import datasets  # noqa: E402
from _common import write_json  # noqa: E402

from jaxlrl import latent  # noqa: E402
from jaxlrl.latent import FitConfig  # noqa: E402
from jaxlrl.latent.gpdm import CHANNEL_PRECISION_MAX  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--iters", type=int, default=200)
    ap.add_argument("--out", default=str(RESULTS / "floor_check.json"))
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as work:
        for name, ds in datasets(work).items():
            m, info = latent.fit(ds.Y, ds.seq_starts, FitConfig(model="gpdm", iters=args.iters))
            p = m.params
            log_prec = float(p.ky.log_beta) + 2.0 * np.asarray(p.log_w)
            at = int(np.sum(log_prec >= np.log(CHANNEL_PRECISION_MAX) - 1e-9))
            rows.append(
                {
                    "capture": name,
                    "frames": int(ds.n_frames),
                    "iterations": int(info.n_iters),
                    "max_channel_precision": float(np.exp(log_prec.max())),
                    "channels_at_floor": at,
                }
            )
            print(rows[-1], flush=True)
    write_json(
        Path(args.out),
        {
            "iters": args.iters,
            "channel_precision_max": CHANNEL_PRECISION_MAX,
            "captures": rows,
            "floor_binds_anywhere": any(r["channels_at_floor"] for r in rows),
        },
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
