"""BVH as fitting input on another rig: CMU 13 re-rigged (``_rerig.py``: Mixamo-style names,
cm, ZXY channel order, 60 fps) read by ``jaxlrl.motion.load_bvh_rig``, against the ASF/AMC
reading of the same takes.

Measures: the FK of the rig against CMU's FK (same points, cm); the punches ``inspect`` lists
on both (count, hands, start/end/peak in each file's frames, height labels); and, unless
``--quick``, a GPDM fitted to the BVH takes (``jaxlrl fit --bvh``), the paper's four tasks
planned on it (``jaxlrl plan``, ``experiments/tasks/paper.toml``) and the exported BVH read
back by the independent parser (``BvhSkeleton.positions``) against the rig's FK.

Run: ``python experiments/bvh_rerig.py [--quick] [--iters N]``; writes
``experiments/results/bvh_rerig.json``. The BVH files go to a temporary folder (no CMU data
in the repository).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _common import RESULTS, parser, write_json  # noqa: E402
from _rerig import CM, write_rerigged_bvh  # noqa: E402

from jaxlrl import motion  # noqa: E402
from jaxlrl.paths import cmu_dir  # noqa: E402
from jaxlrl.pipeline.inspect import inspect_motion  # noqa: E402

TAKES = ("13_17", "13_18")
#: The experiments' fit budget.
DEFAULT_ITERS = 200


def _fk_error(sk, Y60, bvh: Path) -> float:
    take = motion.load_bvh_rig(bvh)
    rc, rb = motion.rest_positions(sk) * CM, motion.rest_positions(take.skeleton)
    match = np.linalg.norm(rc[:, None] - rb[None], axis=-1).argmin(axis=1)
    X_cmu = motion.fk_numpy(sk, Y60) * CM
    X_rig = motion.fk_numpy(take.skeleton, take.poses)[:, match]
    return float(np.abs(X_rig - X_cmu).max())


def _compare(ref: list[dict], got: list[dict]) -> dict:
    same_hand = all(a["hand"] == b["hand"] for a, b in zip(ref, got))
    shift = {
        k: float(max(abs(a[k] / 2 - b[k]) for a, b in zip(ref, got)))
        for k in ("start", "end", "peak")
    }
    labels = sum(a["height"] == b["height"] for a, b in zip(ref, got))
    return {
        "punches_asf": len(ref),
        "punches_bvh": len(got),
        "same_hands": bool(same_hand and len(ref) == len(got)),
        "max_frame_shift_60fps": shift,
        "same_height_label": int(labels),
        "differing_labels": [
            {"asf": a, "bvh": b} for a, b in zip(ref, got) if a["height"] != b["height"]
        ],
    }


def _cli(*args) -> dict:
    """``jaxlrl ARGS --json`` as a user runs it (a subprocess); its last line, parsed."""
    cmd = [sys.executable, "-m", "jaxlrl.cli", *args, "--json"]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"jaxlrl {' '.join(args)} failed ({done.returncode}): {done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main_() -> None:
    p = parser(__doc__.splitlines()[0])
    args = p.parse_args()
    d = cmu_dir()
    sk = motion.load_asf(d / "13.asf")
    out: dict = {"rig": "mixamorig names, cm, Zrotation Xrotation Yrotation, 60 fps"}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        out["takes"], bvhs, out["notes"] = _takes(d, sk, tmp)
        if not args.quick:
            iters = args.iters or DEFAULT_ITERS
            t0 = time.perf_counter()
            fit = _cli("fit", "--bvh", *bvhs, "--out", str(tmp / "fit"), "--iters", str(iters))
            out["fit"] = {
                k: fit[k] for k in ("objective", "n", "d", "rmse", "trustworthiness", "continuity")
            }
            out["fit"].update(iters=iters, wall_s=time.perf_counter() - t0)
            out["plan"] = _plan(tmp, bvhs)
    write_json(Path(args.out if args.out else RESULTS) / "bvh_rerig.json", out)
    for t, r in out["takes"].items():
        print(
            f"{t}: {r['punches_asf']} ASF punches, {r['punches_bvh']} BVH, same hands "
            f"{r['same_hands']}, labels {r['same_height_label']}/{r['punches_asf']}, "
            f"frame shift {r['max_frame_shift_60fps']}, FK error {r['fk_max_error_cm']:.2g} cm"
        )


def _takes(d: Path, sk, tmp: Path) -> tuple[dict, list[str], list]:
    """Each take re-rigged into ``tmp`` and inspected both ways: ``(per-take comparison,
    the BVH files, the last BVH reading's notes)``."""
    takes, bvhs = {}, []
    for t in TAKES:
        Y = motion.load_amc(d / f"{t}.amc", sk)
        bvh = tmp / f"{t}.bvh"
        Y60 = write_rerigged_bvh(bvh, sk, Y)
        bvhs.append(str(bvh))
        ref, _ = inspect_motion(str(d / "13.asf"), [str(d / f"{t}.amc")])
        got, _ = inspect_motion(bvh=[str(bvh)])
        takes[t] = {
            "frames_asf": ref["frames"][t],
            "frames_bvh": got["frames"][t],
            "fk_max_error_cm": _fk_error(sk, Y60, bvh),
            **_compare(ref["punches"], got["punches"]),
        }
    return takes, bvhs, got["notes"]


def _plan(tmp: Path, bvhs: list[str]) -> dict:
    """``jaxlrl plan`` on the fit in ``tmp/fit``: per task its outcome, and the exports'
    hierarchy and FK error against the source rig."""
    tasks = Path(__file__).resolve().parent / "tasks" / "paper.toml"
    run = tmp / "run"
    _cli("plan", "--model", str(tmp / "fit"), "--tasks", str(tasks), "--out", str(run),
         "--no-animate")  # fmt: skip
    s = json.loads((run / "summary.json").read_text())
    keys = ("name", "success_rate", "return_ratio", "optimal_return", "path_length")
    out = {"tasks": [{k: r[k] for k in keys} for r in s["tasks"]], "exports": s["exports"]}
    src, _, _ = motion.load_bvh(bvhs[0])
    rig = motion.load_bvh_rig(bvhs[0]).skeleton
    err = 0.0
    for e in s["exports"]:
        back, P, _ = motion.load_bvh(run / e)
        assert back.names == src.names and back.channels == src.channels
        X = motion.fk_numpy(rig, P)
        idx = [0] + [rig.joint_names.index(n) for n in back.names[1:]]
        err = max(err, float(np.abs(back.positions(P)[:, : len(idx)] - X[:, idx]).max()))
    out["export_same_hierarchy"] = True
    out["export_fk_max_error_cm"] = err
    return out


if __name__ == "__main__":
    main_()
