"""Fuzzes every text input with the hypothesis targets of ``tests/test_fuzz_inputs.py`` at
full size (issue 14): ``--examples`` mutated files (1-3 mutations each) per format (ASF,
AMC, BVH, TOML and JSON task files; default 10^4 each, CI runs 120 each), each parsed
under a watchdog.

An example passes when it parses (and the parsed result is sane: finite poses, ordered
boxes) or raises :class:`jaxlrl.errors.JaxlrlError` naming the file. Any other exception
(or a failed sanity check) is counted in ``non_project_exceptions`` with its first
messages; an example still running after ``--hang-s`` seconds is stopped and counted in
``hangs``. Writes ``experiments/results/fuzz.json``.

Usage: python experiments/fuzz.py [--examples 10000] [--hang-s 10]
"""

from __future__ import annotations

import argparse
import collections
import importlib.util
import signal
import sys
import time
import traceback
from pathlib import Path

from _common import RESULTS, write_json
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

HERE = Path(__file__).resolve().parent
TARGETS_FILE = HERE.parent / "tests" / "test_fuzz_inputs.py"


class Hang(Exception):
    """The watchdog stopped an example."""


def _targets():
    spec = importlib.util.spec_from_file_location("fuzz_targets", TARGETS_FILE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _on_alarm(signum, frame):
    raise Hang


def fuzz_format(mod, valid: dict, fmt: str, examples: int, hang_s: float) -> dict:
    """Runs ``examples`` mutations of the ``fmt`` file through its target; never raises."""
    check = mod.TARGETS[fmt]
    counts = collections.Counter()
    failures: list[str] = []
    slowest = [0.0]

    @given(data=st.data())
    @settings(
        max_examples=examples,
        deadline=None,
        derandomize=True,
        database=None,
        phases=[Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    def run(data):
        blob = data.draw(mod.mutation_chains(valid[fmt]))
        counts["examples"] += 1
        t0 = time.perf_counter()
        signal.setitimer(signal.ITIMER_REAL, hang_s)
        try:
            check(valid, blob)
        except Hang:
            counts["hangs"] += 1
            failures.append(f"hang > {hang_s} s on a {len(blob)}-byte input")
        except Exception as err:  # noqa: BLE001 - counting them is the point
            counts["non_project_exceptions"] += 1
            if len(failures) < 10:
                where = traceback.extract_tb(err.__traceback__)[-1]
                failures.append(
                    f"{type(err).__name__}: {str(err)[:200]} "
                    f"({Path(where.filename).name}:{where.lineno})"
                )
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        slowest[0] = max(slowest[0], time.perf_counter() - t0)

    t0 = time.perf_counter()
    run()
    return {
        "examples": counts["examples"],
        "non_project_exceptions": counts["non_project_exceptions"],
        "hangs": counts["hangs"],
        "slowest_example_s": slowest[0],
        "wall_s": time.perf_counter() - t0,
        "failures": failures,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--examples", type=int, default=10_000, help="examples per format")
    p.add_argument("--hang-s", type=float, default=10.0, help="watchdog per example (s)")
    p.add_argument("--formats", nargs="+", default=None, help="formats to fuzz (default all)")
    p.add_argument("--out", default=str(RESULTS / "fuzz.json"))
    args = p.parse_args()
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxlrl.paths import cmu_dir

    mod = _targets()
    valid = mod.make_valid_files(cmu_dir())
    signal.signal(signal.SIGALRM, _on_alarm)
    formats = {}
    for fmt in args.formats or list(mod.TARGETS):
        formats[fmt] = fuzz_format(mod, valid, fmt, args.examples, args.hang_s)
        r = formats[fmt]
        print(
            f"{fmt}: {r['examples']} examples, {r['non_project_exceptions']} non-JaxlrlError "
            f"exceptions, {r['hangs']} hangs, slowest {r['slowest_example_s']:.3f} s "
            f"({r['wall_s']:.1f} s)",
            flush=True,
        )
    total = {
        k: sum(r[k] for r in formats.values())
        for k in ("examples", "non_project_exceptions", "hangs")
    }
    write_json(
        Path(args.out),
        {
            "examples_per_format": {f: r["examples"] for f, r in formats.items()},
            **total,
            "hang_s": args.hang_s,
            "formats": formats,
            "targets": str(TARGETS_FILE.relative_to(HERE.parent)),
            "note": "run on a shared 2-core machine (wall times are contended)",
        },
    )
    return 0 if total["non_project_exceptions"] == total["hangs"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
