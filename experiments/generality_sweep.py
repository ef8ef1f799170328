"""Generality through ``jaxlrl sweep``: the benchmark of ``experiments/generality.py`` as a
sweep (one cell per capture), on a local Ray instance or a running cluster.

The captures are built as ``generality.py`` builds them (``experiments/_captures.py``: the
re-rigged BVH and turning takes written into its work folder), the spec is
``generality.sweep_spec`` (written to ``OUT/generality.toml``; its file names are this
machine's, so it is written here, not committed), and each cell's run folder is read back
into the rows and per-capture figures ``generality.json`` holds.

Run: ``python experiments/generality_sweep.py --out DIR [--quick] [--captures NAME ...]
[--address HOST:PORT]``; writes ``DIR/generality.toml``, the sweep folder ``DIR/sweep``
and ``DIR/generality_sweep.json``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import _captures
import generality
from _common import write_json

from jaxlrl import sweep


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--captures", nargs="+", default=None, help="names from _captures.py")
    p.add_argument("--seeds", type=int, default=32)
    p.add_argument("--quick", action="store_true", help="generality.py --quick's settings")
    p.add_argument("--address", default=None, help="a running Ray cluster (default: local)")
    args = p.parse_args()
    caps = [c for c in _captures.captures(generality.work_dir()) if c.source is not None]
    if args.captures:
        unknown = sorted(set(args.captures) - {c.name for c in caps})
        if unknown:
            p.error(f"unknown or skipped capture(s) {unknown}")
        caps = [c for c in caps if c.name in args.captures]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    text = generality.sweep_spec(
        caps,
        iters=30 if args.quick else generality.FIT_ITERS,
        sampled=8 if args.quick else generality.SAMPLED,
        seeds=4 if args.quick else args.seeds,
    )
    (out / "generality.toml").write_text(text)
    spec = sweep.load_sweep_spec(out / "generality.toml")
    sweep.run_sweep(spec, out / "sweep", address=args.address, log=print)
    write_json(out / "generality_sweep.json", {"captures": generality.sweep_rows(out / "sweep")})


if __name__ == "__main__":
    main()
