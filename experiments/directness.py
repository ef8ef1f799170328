"""Direct strikes and a grid from the data: the measurements behind ``docs/choices.md``'s rows
"direct strikes", "grid" and "move limit" (issue 22, items 1 and 4).

Per capture (``experiments/_captures.py``, plus the demo's embedded data): the latent model
(the experiments' 200 iterations), the planner's grid and move limit, and 64 sampled boxes of
the paper's size (task (a)'s target) around effector positions of confident grid states the
guard start reaches under the move limit, every second one with an obstacle cube. Measured:

* ``data_strikes``: the directness of the data's own strikes (each training sequence from its
  first frame to the frame where the fist is farthest from it), on the captured poses, on the
  GP mean at the training latents and on the grid (each latent's nearest grid state);
* ``route_bound``: on the obstacle-free sampled tasks, the route whose fist path is shortest
  (Dijkstra over the moves, weight = fist displacement), through confident states only and
  through any state: what no reward on these grid states can beat;
* ``variants``: the exact optimum (value iteration, ``pipeline.prepare_tasks`` + ``dp_batch``)
  of every obstacle-free sampled task (the half the issue's directness figures are on) under
  each reward variant: median directness and the fraction without
  retractions on the obstacle-free reachable tasks, paths through unconfident states, tasks
  whose optimum never reaches (before the reaching bonus);
* ``grid_rule``: the shapes of :func:`jaxlrl.pipeline.space.data_grid_shape`.

The constant (``line_cost``) is chosen on :data:`CHOSEN` alone (the ``line_cost_<w>``
variants and ``line_cost_choice``) and checked on the captures held out (``with_line_cost``
against ``strike_cost_only``, the planner's default).

Run: ``python experiments/directness.py [--quick] [--captures NAME ...] [--models DIR]``
(``--models``: keep the fitted models there and reuse them); writes
``experiments/results/directness.json`` (``--quick``: ``directness_quick.json``).
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import _captures  # noqa: E402
import numpy as np  # noqa: E402
from _common import parser, write_json  # noqa: E402
from scipy.sparse import csr_matrix  # noqa: E402
from scipy.sparse.csgraph import dijkstra  # noqa: E402

from jaxlrl import latent, motion, rl  # noqa: E402
from jaxlrl import pipeline as P  # noqa: E402
from jaxlrl.motion import effector_index, fk_numpy  # noqa: E402
from jaxlrl.pipeline.config import (  # noqa: E402
    CONFIDENT_QUANTILE,
    DEFAULT_GRID_MARGIN,
    DEFAULT_GRID_SHAPE,
    reward_config,
)
from jaxlrl.pipeline.coords import to_reading  # noqa: E402
from jaxlrl.pipeline.metrics import data_kinematics, move_steps, strike_quality  # noqa: E402
from jaxlrl.pipeline.plan import (  # noqa: E402
    dp_batch,
    planned_move_limit,
    prepare_tasks,
    resolve_start,
    task_mdp,
)
from jaxlrl.pipeline.space import confidence_reference, data_grid_shape  # noqa: E402
from jaxlrl.pipeline.taskfile import parse_task_dict  # noqa: E402

#: The capture the constant is chosen on (every other one is held out).
CHOSEN = "cmu13_17"
#: Fit budget of every capture (the experiments' 200).
FIT_ITERS = 200
#: Sampled boxes per capture (half with an obstacle).
SAMPLED = 64
#: The paper's box size (task (a)'s target, inches).
BOX_SIZE = np.array([4.0, 3.0, 5.0])
#: ``line_cost`` values scanned on :data:`CHOSEN`.
LINE_COSTS = (0.0, 0.05, 0.1, 0.2, 0.3)
#: The ``line_cost`` :func:`line_cost_choice` picks on :data:`CHOSEN` (checked on the others).
CHOSEN_LINE_COST = 0.3
#: Reward variants measured on every capture (overrides of the planner's defaults).
VARIANTS = {
    "no_preference": {"strike_cost": 0.0, "line_cost": 0.0},
    "strike_cost_only": {"strike_cost": 0.03, "line_cost": 0.0},
    "with_line_cost": {"strike_cost": 0.03, "line_cost": CHOSEN_LINE_COST},
}
#: Grid cells per median latent frame step tried by the grid rule.
CELLS_PER_STEP = (1.0, 1.5, 2.0)


def _demo_capture() -> _captures.Capture:
    return _captures.Capture("embedded_default", motion.DataSource(), "embedded generator (demo)")


def _model(cap, models: Path | None, iters: int):
    """The capture's dataset and latent model (fitted, or loaded from ``models``)."""
    ds = motion.load_dataset(cap.source)
    where = models / f"{cap.name}_{iters}" if models is not None else None
    if where is not None and where.exists():
        return ds, latent.load_model(where)[0]
    cfg = P.PlanConfig(fit_iters=iters)
    model, _ = P.fit_latent(ds, cfg)
    if where is not None:
        latent.save_model(where, model, config=cfg.fit_config(), dataset_meta=ds.meta_dict())
    return ds, model


def limited_mdp(grid, ds, kin, model):
    """The planner's left-fist MDP under the planner's default move limit (raised where the
    default rule raises it; boxes in the paper's reading)."""
    mdp = task_mdp(grid, ds.skeleton, "left_fist", P.paper_task_file().reading)
    steps = move_steps(grid.joints, np.asarray(mdp.next_state)) / kin.step
    limit = planned_move_limit(model, ds, grid, P.PlanConfig(), kinematics=kin)
    return rl.limit_moves(mdp, steps, limit)


def sampled_tasks(grid, ds, model, kin, n, rng) -> list[dict]:
    """``n`` boxes of :data:`BOX_SIZE` around effector positions of confident grid states the
    guard start reaches under the move limit; every second one with an obstacle cube (a
    quarter of the start–target distance) 60 % of the way there."""
    mdp = limited_mdp(grid, ds, kin, model)
    start = resolve_start("guard", model, ds, mdp)
    ref = float(np.quantile(confidence_reference(grid, model.x), CONFIDENT_QUANTILE))
    dist = rl.move_counts(mdp.next_state, start)
    pool = np.flatnonzero((dist > 0) & (np.asarray(grid.variance) <= ref))
    eff = np.asarray(mdp.effector)
    p0 = eff[start]
    far = pool[np.linalg.norm(eff[pool] - p0, axis=1) > np.linalg.norm(BOX_SIZE)]
    pick = rng.choice(far if far.size >= n else pool, size=n, replace=far.size < n)
    tasks = []
    for i, s in enumerate(pick):
        c = eff[s]
        t = {
            "name": f"s{i:02d}",
            "target": {"min": list(c - BOX_SIZE / 2), "max": list(c + BOX_SIZE / 2)},
        }
        if i % 2:
            mid, half = p0 + 0.6 * (c - p0), 0.125 * np.linalg.norm(c - p0)
            t["obstacles"] = [{"min": list(mid - half), "max": list(mid + half)}]
        tasks.append(t)
    return tasks


def _directness(seg: np.ndarray) -> float:
    length = float(np.sum(np.linalg.norm(np.diff(seg, axis=0), axis=-1)))
    return float(np.linalg.norm(seg[-1] - seg[0]) / length) if length > 0 else 1.0


def data_strikes(ds, model, grid, kin) -> dict:
    """Directness of the data's strikes: captured fist, GP-mean fist, grid fist."""
    reading, unit = P.paper_task_file().reading, ds.skeleton.length_unit
    k = effector_index(ds.skeleton, "left_fist")

    def fist(joints):
        return to_reading(joints[:, k], joints[:, 0], reading, unit)

    x = np.asarray(model.x)[:, :2]
    captured = fist(kin.joints)
    gp_mean = fist(fk_numpy(ds.skeleton, np.asarray(latent.predict(model, x)[0])))
    pts = np.asarray(grid.points)
    nearest = np.array([int(np.argmin(((pts - p) ** 2).sum(-1))) for p in x])
    grid_fist = fist(np.asarray(grid.joints))
    bounds = [*np.asarray(ds.seq_starts).tolist(), len(x)]
    rows = {"captured": [], "gp_mean": [], "grid": []}
    for a, b in zip(bounds[:-1], bounds[1:]):
        peak = int(np.argmax(np.linalg.norm(captured[a:b] - captured[a], axis=1)))
        if peak < 2:
            continue
        rows["captured"].append(_directness(captured[a : a + peak + 1]))
        rows["gp_mean"].append(_directness(gp_mean[a : a + peak + 1]))
        s = nearest[a : a + peak + 1]
        rows["grid"].append(_directness(grid_fist[s[np.r_[True, s[1:] != s[:-1]]]]))
    out = {f"{k}_median": float(np.median(v)) for k, v in rows.items()}
    out["strikes"] = len(rows["captured"])
    out["captured_ge_0.8"] = float(np.mean(np.array(rows["captured"]) >= 0.8))
    return out


def _shortest_fist_route(mdp, start, allowed, target):
    """The route from ``start`` into ``target`` whose fist path is shortest (``None``: none)."""
    eff, nxt = np.asarray(mdp.effector, np.float64), np.asarray(mdp.next_state)
    S = nxt.shape[0]
    src, dst = np.repeat(np.arange(S), nxt.shape[1]), nxt.reshape(-1)
    keep = (allowed | target)[src] & (allowed | target)[dst] & ~target[src] & (src != dst)
    w = np.linalg.norm(eff[dst[keep]] - eff[src[keep]], axis=1) + 1e-9
    dist, pred = dijkstra(
        csr_matrix((w, (src[keep], dst[keep])), shape=(S, S)),
        indices=start,
        return_predecessors=True,
    )
    hits = np.flatnonzero(target & np.isfinite(dist))
    if hits.size == 0:
        return None
    path = [int(hits[np.argmin(dist[hits])])]
    while path[-1] != start:
        path.append(int(pred[path[-1]]))
    return np.array(path[::-1])


def route_bound(prep, free: list[int]) -> dict:
    """Median directness and retraction-free fraction of the shortest fist routes."""
    mdp, eff = prep.mdp, np.asarray(prep.mdp.effector)
    confident = np.asarray(prep.mdp.variance) <= prep.reward_config.variance_ref
    out = {}
    for name, allowed in (("confident", confident), ("any", np.ones_like(confident))):
        d, r = [], []
        for t in free:
            target = np.asarray(prep.compiled[t].target, bool)
            path = _shortest_fist_route(mdp, int(prep.starts[t]), allowed, target)
            if path is not None:
                di, ri = strike_quality(eff[path], target[path], prep.planned[t].target)
                d.append(di)
                r.append(ri)
        out[name] = _quality(d, r)
    return out


def _quality(d: list, r: list) -> dict:
    return {
        "tasks": len(d),
        "directness_median": float(np.median(d)) if d else None,
        "retractions_zero_fraction": float(np.mean(np.array(r) == 0)) if r else None,
    }


def optimum_rows(ds, model, grid, kin, tasks, reward: dict) -> tuple[list[dict], object]:
    """The exact optimum of every task under ``reward`` (overrides of the defaults)."""
    cfg = P.PlanConfig(
        grid_shape=tuple(len(a) for a in grid.axes), solver="dp", reward=reward_config(reward)
    )
    tf = parse_task_dict({"task": tasks}, file="<directness>")
    prep = prepare_tasks(model, ds, grid, tf, cfg, kinematics=kin)
    batch = dp_batch(prep)
    eff, var = np.asarray(prep.mdp.effector), np.asarray(grid.variance)
    ref, rows = prep.reward_config.variance_ref, []
    for t, task in enumerate(tasks):
        path = np.asarray(batch.path[t])[: int(batch.path_len[t])]
        path = path[path >= 0]
        target = np.asarray(prep.compiled[t].target, bool)
        d, r = strike_quality(eff[path], target[path], prep.planned[t].target)
        rows.append(
            {
                "name": task["name"],
                "obstacles": len(task.get("obstacles", [])),
                "reachable": prep.reach[t].reachable,
                "confident_route": prep.reach[t].confident_route,
                "reaching_bonus": prep.penalty_scale[t] < 1,
                "success": bool(batch.success[t]),
                "directness": d,
                "retractions": r,
                "unconfident_states": int(np.sum(var[path] > ref)),
                "moves": int(len(path) - 1),
            }
        )
    return rows, prep


def summarise(rows: list[dict]) -> dict:
    """The issue's figures on the obstacle-free reachable tasks, and the confidence checks."""
    reach = [r for r in rows if r["reachable"]]
    free = [r for r in reach if r["obstacles"] == 0 and r["directness"] is not None]
    conf = [r for r in free if r["confident_route"]]
    return {
        "reachable": len(reach),
        "success": sum(r["success"] for r in reach),
        "reaching_bonus": sum(r["reaching_bonus"] for r in reach),
        "reaching_bonus_with_confident_route": sum(
            r["reaching_bonus"] for r in reach if r["confident_route"]
        ),
        "unconfident_paths_with_confident_route": sum(
            r["unconfident_states"] > 0 for r in reach if r["confident_route"]
        ),
        "no_obstacle": _quality([r["directness"] for r in free], [r["retractions"] for r in free]),
        "no_obstacle_confident_route": _quality(
            [r["directness"] for r in conf], [r["retractions"] for r in conf]
        ),
    }


def grid_rule(model, kin_step_shape) -> dict:
    """The rule's shapes for every :data:`CELLS_PER_STEP` (and the fixed default's)."""
    out = {"fixed_default": list(DEFAULT_GRID_SHAPE)}
    for c in CELLS_PER_STEP:
        out[f"cells_per_step_{c:g}"] = list(
            data_grid_shape(model, margin=DEFAULT_GRID_MARGIN, cells_per_step=c)
        )
    out["default_rule"] = list(data_grid_shape(model, margin=DEFAULT_GRID_MARGIN))
    out.update(kin_step_shape)
    return out


def capture_row(cap, args, n: int) -> dict:
    t0 = time.perf_counter()
    ds, model = _model(cap, args.models, args.iters)
    kin = data_kinematics(ds)
    grid = P.build_grid(model, ds, P.PlanConfig())
    sampled = sampled_tasks(grid, ds, model, kin, n, np.random.default_rng(0))
    tasks = [t for t in sampled if not t.get("obstacles")]  # the issue's figures' half
    out = {
        "what": cap.what,
        "frames": int(ds.Y.shape[0]),
        "data_strikes": data_strikes(ds, model, grid, kin),
    }
    out["grid_rule"] = grid_rule(model, {})
    variants = dict(VARIANTS)
    if cap.name == CHOSEN:
        variants.update({f"line_cost_{w:g}": {"line_cost": w} for w in LINE_COSTS})
    out["variants"], prep = {}, None
    for name, reward in variants.items():
        rows, prep_v = optimum_rows(ds, model, grid, kin, tasks, reward)
        prep = prep if prep is not None else prep_v
        out["variants"][name] = {"reward": reward, "summary": summarise(rows), "tasks": rows}
    free = [i for i in range(len(tasks)) if prep.reach[i].reachable]
    out["route_bound"] = route_bound(prep, free)
    if args.rule_grid:
        shape = data_grid_shape(model, margin=DEFAULT_GRID_MARGIN)
        rgrid = P.build_grid(model, ds, P.PlanConfig(grid_shape=shape))
        rows, _ = optimum_rows(ds, model, rgrid, kin, tasks, VARIANTS["strike_cost_only"])
        out["variants"]["strike_cost_only_on_rule_grid"] = {
            "grid_shape": list(shape),
            "summary": summarise(rows),
            "tasks": rows,
        }
    if cap.name == CHOSEN:
        out["line_cost_choice"] = line_cost_choice(out["variants"])
        if out["line_cost_choice"]["chosen"] != CHOSEN_LINE_COST:
            print(f"note: the rule now picks {out['line_cost_choice']['chosen']:g}", flush=True)
    out["wall_s"] = time.perf_counter() - t0
    return out


def line_cost_choice(variants: dict) -> dict:
    """The rule that picks ``line_cost`` on :data:`CHOSEN`: the largest scanned weight under
    which no task's optimum passes more unconfident poses than with ``line_cost = 0`` and no
    task with a confident route needs the reaching bonus (the preference stays below
    confidence and below reaching)."""
    base = {r["name"]: r["unconfident_states"] for r in variants["line_cost_0"]["tasks"]}
    ok = []
    for w in LINE_COSTS:
        v = variants[f"line_cost_{w:g}"]
        worse = [r["name"] for r in v["tasks"] if r["unconfident_states"] > base[r["name"]]]
        if not worse and v["summary"]["reaching_bonus_with_confident_route"] == 0:
            ok.append(w)
    return {
        "rule": "largest line_cost under which no optimum passes more unconfident poses than "
        "with line_cost 0 and no confident-route task needs the reaching bonus",
        "scanned": list(LINE_COSTS),
        "passing": ok,
        "chosen": max(ok) if ok else 0.0,
    }


def main():
    p = parser(__doc__.split("\n\n")[0])
    p.add_argument("--captures", nargs="+", default=None, help="names from _captures.py")
    p.add_argument("--models", type=Path, default=None, help="keep/reuse fitted models here")
    p.add_argument("--rule-grid", action="store_true", help="also plan on the rule's grid")
    p.add_argument(
        "--update",
        action="store_true",
        help="rerun only --captures and keep the other captures of the results JSON",
    )
    args = p.parse_args()
    args.iters = args.iters or (30 if args.quick else FIT_ITERS)
    work = Path(tempfile.gettempdir()) / f"jaxlrl-directness-{os.getuid()}"
    caps = {c.name: c for c in [_demo_capture(), *_captures.captures(work)]}
    names = args.captures or [CHOSEN] + [c for c in caps if c != CHOSEN]
    path = Path(args.out) / ("directness_quick.json" if args.quick else "directness.json")
    load = Path("/proc/loadavg")
    out = {
        "chosen_on": CHOSEN,
        "held_out": [c for c in names if c != CHOSEN],
        "defaults": {"reward": reward_config().to_dict(), "grid_shape": list(DEFAULT_GRID_SHAPE)},
        "fit_iters": args.iters,
        "loadavg_start": load.read_text().split()[:3] if load.exists() else None,
        "captures": {},
    }
    if args.update and path.exists():
        old = json.loads(path.read_text())
        out["captures"] = {k: v for k, v in old["captures"].items() if k not in names}
        out["held_out"] = [c for c in old["captures"] if c != CHOSEN]
        names = [n for n in old["captures"] if n in names] + [
            n for n in names if n not in old["captures"]
        ]
    for name in names:
        if caps[name].skipped:
            out["captures"][name] = {"what": caps[name].what, "skipped": caps[name].skipped}
            continue
        print(f"capture {name} ...", flush=True)
        out["captures"][name] = capture_row(caps[name], args, 8 if args.quick else SAMPLED)
        print(
            name,
            {k: v["summary"]["no_obstacle"] for k, v in out["captures"][name]["variants"].items()},
            flush=True,
        )
        write_json(path, out)
    out["loadavg_end"] = load.read_text().split()[:3] if load.exists() else None
    write_json(path, out)


if __name__ == "__main__":
    main()
