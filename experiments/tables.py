"""Writes every generated block of the README and docs/ from the committed results JSON.

Run: ``python experiments/tables.py`` (no arguments) after any results script; it rewrites,
in ``README.md`` and ``docs/*.md``, the text between ``<!-- BEGIN generated:NAME -->`` and
``<!-- END generated:NAME -->`` with what :data:`BLOCKS` ``[NAME]`` makes from
``experiments/results/*.json`` (nothing is recomputed). ``--check`` rewrites nothing and
exits 1, naming the stale blocks, when a file differs from what it would write
(``tests/test_docs.py`` runs it). ``--print NAME`` prints one block.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "experiments" / "results"
TASKS = ("a", "b", "c", "d")
BLOCK = re.compile(
    r"(<!-- BEGIN generated:(?P<name>[a-z0-9_]+) -->\n)(?P<body>.*?)"
    r"(<!-- END generated:(?P=name) -->)",
    re.S,
)


@cache
def load(name: str) -> dict:
    """``experiments/results/<name>.json``."""
    return json.loads((RESULTS / f"{name}.json").read_text())


def _span(values, fmt: str = "{:.1f}") -> str:
    """``lo–hi`` of the values (one value when they agree after formatting)."""
    lo, hi = fmt.format(min(values)), fmt.format(max(values))
    return lo if lo == hi else f"{lo}–{hi}"


def _pct(x: float) -> str:
    return f"{x:.0%}"


def _row(cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _header(cells) -> str:
    return _row(cells) + "\n" + "|---" * len(cells) + "|"


# --- coordinates ---------------------------------------------------------------------------


def coordinates() -> str:
    lines = [
        _header(
            [
                "data",
                "reading",
                "(a) states / confident / data frames",
                "(b)",
                "(c)",
                "(d)",
                "confident states with z > 15",
            ]
        )
    ]
    for data, label in (("synthetic", "embedded"), ("cmu", "CMU 13")):
        d = load(f"coordinates_{data}")
        for r in d["readings"]:
            boxes = [
                f"{b['states']} / {b['confident_states']} / {b['data_frames']}"
                for b in (r["boxes"][t] for t in TASKS)
            ]
            name = f"{label} ({d['n_frames']} frames)"
            lines.append(_row([name, r["reading"], *boxes, r["confident_z_over_15"]]))
    return "\n".join(lines)


def coordinates_fit() -> str:
    d = load("coordinates_synthetic")
    shape = "×".join(str(n) for n in d["grid_shape"])
    return (
        f"Each dataset's GPDM is fitted for {d['fit_iters']} L-BFGS iterations and planned on "
        f"a {shape} grid."
    )


def datasets() -> str:
    syn, cmu = load("exp1_synthetic"), load("exp1_cmu")
    return (
        f"The embedded dataset: {syn['n_frames']} frames in {syn['n_sequences']} sequences; "
        f"CMU 13_17 + 13_18: {cmu['n_sequences']} punches, {cmu['n_frames']} frames "
        "(`experiments/results/exp1_<data>.json`)."
    )


# --- Experiment 1 --------------------------------------------------------------------------

_EXP1_MODELS = (
    ("gplvm", "GPLVM"),
    ("gpdm", "GPDM (balanced)"),
    ("gpdm-unbalanced", "GPDM (λ = 1)"),
)


def _exp1(data: str) -> str:
    d = load(f"exp1_{data}")
    lines = [
        _header(
            [
                "data",
                "model",
                "rmse",
                "max jump ratio",
                "mean jump ratio",
                "trustworthiness",
                "continuity",
                "iterations",
            ]
        )
    ]
    for part, label in (("three", "3 sequences"), ("all", f"{d['n_sequences']} sequences")):
        for key, name in _EXP1_MODELS:
            m = d[f"{part}_{key}"]
            lines.append(
                _row(
                    [
                        label,
                        name,
                        f"{m['rmse']:.3f}",
                        f"{m['max_jump_ratio']:.1f}",
                        f"{m['mean_jump_ratio']:.1f}",
                        f"{m['trustworthiness']:.3f}",
                        f"{m['continuity']:.3f}",
                        m["n_iters"],
                    ]
                )
            )
    return "\n".join(lines)


def exp1_synthetic() -> str:
    return _exp1("synthetic")


def exp1_cmu() -> str:
    return _exp1("cmu")


def exp1_balance() -> str:
    d = load("exp1_cmu")
    bal, unb, lvm = d["all_gpdm"], d["all_gpdm-unbalanced"], d["all_gplvm"]
    return (
        f"On CMU, all {d['n_sequences']} sequences: max jump ratio {bal['max_jump_ratio']:.0f} "
        f"balanced against {unb['max_jump_ratio']:.0f} unbalanced and "
        f"{lvm['max_jump_ratio']:.0f} for the GPLVM; rmse {bal['rmse']:.2f}° against "
        f"{unb['rmse']:.2f}°; trustworthiness {bal['trustworthiness']:.3f} against "
        f"{unb['trustworthiness']:.3f}."
    )


# --- Experiment 2 --------------------------------------------------------------------------


def _exp2_cells(t: dict, *, moves_first: bool = False, optimal: bool = True) -> list:
    ratio = "—" if t["return_ratio"] is None else f"{t['return_ratio']:.3f}"
    new = f"{t['terminal_is_new']} ({t['terminal_novelty']:.2f})"
    conv = f"{t['converged_episode']:.0f} / {t['converged_episode_p95']:.0f}"
    cells = [_pct(t["success_rate"]), conv]
    if moves_first:
        cells += [t["path_length"], ratio]
    else:
        cells += [ratio]
        if optimal:
            cells += [_pct(t["optimal_fraction"])]
        cells += [t["path_length"]]
    cells += [f"{t['max_pose_step']:.2f}", f"{t['path_variance_quantile']:.2f}", new]
    return cells


_EXP2_HEAD = [
    "model",
    "task",
    "status",
    "success",
    "converged (median / p95)",
    "return / optimum",
    "at optimum",
    "moves",
    "max step",
    "var q",
    "new (novelty)",
]


def _exp2(data: str) -> str:
    d = load(f"exp2_{data}")
    lines = [_header(_EXP2_HEAD)]
    for kind, m in d["models"].items():
        if "error" in m:
            lines.append(_row([kind, "—", m["error"]]) + "|" * 8)
            continue
        for t in m["tasks"]:
            lines.append(_row([kind, t["name"], t.get("status", "—"), *_exp2_cells(t)]))
        lines.append(_row([kind, "(a) ≠ (b)", m["a_differs_from_b"]]) + "|" * 8)
    return "\n".join(lines)


def exp2_synthetic() -> str:
    return _exp2("synthetic")


def exp2_cmu() -> str:
    return _exp2("cmu")


def _gpdm_tasks() -> list[dict]:
    return [
        t for data in ("synthetic", "cmu") for t in load(f"exp2_{data}")["models"]["gpdm"]["tasks"]
    ]


def exp2_claims() -> str:
    """The measured answer to the paper's claims, from both datasets' GPDM rows."""
    ts = _gpdm_tasks()
    syn = load("exp2_synthetic")["models"]
    cmu = load("exp2_cmu")["models"]["gpdm"]["tasks"]
    differs = all(
        load(f"exp2_{x}")["models"]["gpdm"]["a_differs_from_b"] for x in ("synthetic", "cmu")
    )
    every = all(t["success_rate"] == 1.0 for t in ts)
    optimum = all(round(t["return_ratio"], 3) == 1.0 for t in ts)
    return (
        f"In the GPDM space {'every' if every else 'not every'} task is solved by every seed on "
        f"both datasets (success {_span([t['success_rate'] for t in ts], '{:.0%}')}), "
        f"(a) ≠ (b) {'on both' if differs else 'not on both'}; the best learner's return / "
        f"optimum is {_span([t['return_ratio'] for t in ts], '{:.3f}')}"
        f"{' (the exact optimum on every task)' if optimum else ''}; the greedy return settles "
        f"by episode {_span([t['converged_episode'] for t in ts], '{:.0f}')} (median), 95 % of "
        f"the seeds by episode {_span([t['converged_episode_p95'] for t in ts], '{:.0f}')}; "
        f"var q {_span([t['path_variance_quantile'] for t in ts], '{:.2f}')}, largest pose step "
        f"{_span([t['max_pose_step'] for t in ts], '{:.1f}')} frame steps. Terminal-pose "
        f"novelty: {_span([t['terminal_novelty'] for t in syn['gpdm']['tasks']], '{:.2f}')} "
        f"on the embedded data (the generator's strikes end inside the boxes), "
        f"{_span([t['terminal_novelty'] for t in cmu], '{:.1f}')} on CMU. The GPLVM's optimal "
        f"returns on the embedded data are "
        f"{_span([t['optimal_return'] for t in syn['gplvm']['tasks']], '{:.2f}')} against the "
        f"GPDM's {_span([t['optimal_return'] for t in syn['gpdm']['tasks']], '{:.2f}')}, and "
        f"{_span([t['success_rate'] for t in syn['gplvm']['tasks']], '{:.0%}')} of its "
        f"learners reach the box, on paths whose least confident pose has var q "
        f"{_span([t['path_variance_quantile'] for t in syn['gplvm']['tasks']], '{:.2f}')}: "
        f"{_count_status(syn['gplvm']['tasks'], 'no_confident_route')} of its "
        f"{len(syn['gplvm']['tasks'])} tasks have no confident route "
        f"(status `no_confident_route`).{_ablation_limits()}"
    )


def _ablation_limits() -> str:
    """The move limit the ablation plans every latent space with, and what the planner's
    default rule would choose on each (``connected_move_limit`` of the exp2 JSON)."""
    parts, fixed = [], None
    for data, label in (("synthetic", "the embedded data"), ("cmu", "CMU")):
        d = load(f"exp2_{data}")
        fixed = d.get("max_move_step", fixed)
        got = {k: m.get("connected_move_limit") for k, m in d["models"].items()}
        if d.get("move_limit_rule") != "fixed" or None in got.values():
            return ""
        parts.append(f"{label}: " + ", ".join(f"{k} {v:.2f}" for k, v in got.items()))
    return (
        f" Every latent space is planned with the same move limit, {fixed:g} frame steps as "
        'given (`move_limit_rule = "fixed"`); the planner\'s default rule, which raises the '
        "limit where it leaves no piece of the confident region with half of it, would plan "
        f"with ({'; '.join(parts)}) frame steps."
    )


def _count_status(tasks: list[dict], status: str) -> int:
    return sum(t.get("status") == status for t in tasks)


def main_results() -> str:
    """The README's one results table: the planner's GPDM on both datasets."""
    lines = [
        _header(
            [
                "data",
                "task",
                "success",
                "return / optimum",
                "converged (median / p95)",
                "moves",
                "max step",
                "var q",
                "new (novelty)",
            ]
        )
    ]
    for data, label in (("synthetic", "embedded"), ("cmu", "CMU 13")):
        for t in load(f"exp2_{data}")["models"]["gpdm"]["tasks"]:
            c = _exp2_cells(t, moves_first=True)
            lines.append(_row([label, t["name"], c[0], c[3], c[1], c[2], *c[4:]]))
    return "\n".join(lines)


def paper_cli() -> str:
    d = load("paper_cli_cmu")
    head = [
        "solver",
        "task",
        "success",
        "converged (median / p95)",
        "moves",
        "return / optimum",
        "max step",
        "var q",
        "new (novelty)",
    ]
    lines = [_header(head)]
    for solver, rows in d["tasks"].items():
        for t in rows:
            lines.append(_row([solver, t["name"], *_exp2_cells(t, moves_first=True)]))
    return "\n".join(lines)


# --- calibration ---------------------------------------------------------------------------


def _cell(t: dict) -> str:
    ratio = "—" if t["return_ratio"] is None else f"{t['return_ratio']:.2f}"
    return (
        f"{t['success_rate']:.0%} / {ratio} / {t['path_variance_quantile']:.2f} / "
        f"{t['max_pose_step']:.1f} / {t['converged_episode']:.0f} / {t['converged_by_100']:.0%}"
    )


def calibration_table(rows: list[dict], first: str) -> str:
    names = [t["name"] for t in rows[0]["tasks"]]
    lines = [_header([first, *(f"({n})" for n in names)])]
    for r in rows:
        lines.append(_row([r["label"], *(_cell(t) for t in r["tasks"])]))
    return "\n".join(lines)


def optimum_table(d: dict) -> str:
    names = [t["name"] for t in d["settings"][0]["tasks"]]
    lines = [_header(["optimum of", *(f"({n})" for n in names)])]
    for r in d["settings"]:
        cells = [
            f"{t['optimum_path']['path_variance_quantile']:.2f} / "
            f"{t['optimum_path']['max_pose_step']:.1f} / {t['optimum_path']['moves']}"
            for t in r["tasks"]
        ]
        lines.append(_row([r["label"], *cells]))
    for g in d.get("grids", []):
        cells = [
            "unreachable"
            if "unreachable" in t
            else f"{t['path_variance_quantile']:.2f} / {t['max_pose_step']:.1f} / {t['moves']}"
            for t in g["tasks"]
        ]
        shape = "×".join(str(n) for n in g["grid_shape"])
        limit = g.get("max_move_step")
        moves = "no move limit" if limit is None else f"moves ≤ {limit:g} frame steps"
        lines.append(_row([f"planner's reward, {shape} grid, {moves}", *cells]))
    return "\n".join(lines)


def _calibration(data: str, part: str) -> Callable[[], str]:
    def block() -> str:
        d = load(f"calibrate_{data}")
        if part == "optimum":
            return optimum_table(d)
        return calibration_table(d[part], "reward" if part == "settings" else "learner")

    return block


# --- benchmarks ----------------------------------------------------------------------------


def bench_latent() -> str:
    d = load("bench_latent")
    g = d["gpy_gplvm_eval_s"]
    rows = [
        ("GPy `GPLVM(Y, 2, RBF)`", f"{g:.3f}"),
        ("jaxlrl GPLVM", f"{d['gplvm_eval_s']:.3f} ({g / d['gplvm_eval_s']:.2f}× faster than GPy)"),
        (
            "jaxlrl GPDM (two kernel matrices)",
            f"{d['gpdm_eval_s']:.3f} ({g / d['gpdm_eval_s']:.2f}× faster than GPy's GPLVM)",
        ),
        (
            "same, likelihood through `pure_callback` (the fallback): GPLVM / GPDM",
            f"{d['gplvm_callback_eval_s']:.3f} / {d['gpdm_callback_eval_s']:.3f}",
        ),
        (
            "floor, LAPACK (K_Y; K_X)",
            f"{d['floor_lapack_eval_s']:.3f}; {d['floor_dyn_lapack_eval_s']:.3f}",
        ),
        (
            "floor, native recursive (K_Y; K_X)",
            f"{d['floor_native_eval_s']:.3f}; {d['floor_dyn_native_eval_s']:.3f}",
        ),
        ("floor, XLA (K_Y)", f"{d['floor_xla_eval_s']:.3f}"),
        (
            "gradient floor: the floor + the full inverse (`lauum`), LAPACK / native (K_Y)",
            f"{d['gradient_floor_lapack_eval_s']:.3f} / {d['gradient_floor_native_eval_s']:.3f}",
        ),
        (
            f"GPy L-BFGS-B fit, {d['iters']} iterations",
            f"{d['gpy_gplvm_fit_s']:.1f} s, objective {d['gpy_final_objective']:.0f}",
        ),
        (
            f"jaxlrl GPLVM L-BFGS fit, {d['gplvm_fit_iters']} iterations",
            f"{d['gplvm_fit_s']:.1f} s, objective {d['gplvm_final_objective']:.0f}",
        ),
        (f"jaxlrl GPDM L-BFGS fit, {d['gpdm_fit_iters']} iterations", f"{d['gpdm_fit_s']:.1f} s"),
        (
            f"{d['restarts']} restarts × {d['restarts_iters']} iterations: batched "
            f"({d['restarts_devices']} devices) / one after another / `jax.vmap`",
            f"{d['restarts_batched_s']:.2f} s / {d['restarts_sequential_s']:.2f} s / "
            f"{d['restarts_vmap_s']:.1f} s",
        ),
    ]
    head = f"N = {d['n']}, D = {d['d']}, Q = 2"
    return "\n".join([_header([head, "seconds per evaluation"]), *(_row(r) for r in rows)])


def bench_latent_goals() -> str:
    d = load("bench_latent")
    seq = d["restarts_batched_s"] / d["restarts_sequential_s"]
    return "\n".join(
        [
            f"* GPLVM evaluation against GPy's: {d['speedup_gplvm_vs_gpy']:.2f}× faster "
            "(goal ≥ 2×).",
            f"* GPDM evaluation (two kernel matrices) against GPy's GPLVM: "
            f"{d['speedup_gpdm_vs_gpy_gplvm']:.2f}× faster (goal > 1×).",
            f"* Against the floor: the GPLVM is {d['gplvm_over_lapack_floor']:.2f}× and the GPDM "
            f"{d['gpdm_over_lapack_floor']:.2f}× the LAPACK floor; {d['gplvm_over_floor']:.2f}× "
            f"and {d['gpdm_over_floor']:.2f}× the native floor; "
            f"{d['gplvm_over_gradient_floor']:.2f}× and {d['gpdm_over_gradient_floor']:.2f}× the "
            "gradient floor (goal: within 2×; issue 15's GPLVM ≤ 1.3× the LAPACK floor is "
            f"{'met' if d['gplvm_over_lapack_floor'] <= 1.3 else 'not met'}).",
            f"* Batched restarts: {seq:.2f}× the sequential time, in one compiled call "
            f"({d['restarts_mechanism']}); `jax.vmap` took "
            f"{d['restarts_vmap_s'] / d['restarts_sequential_s']:.1f}× the sequential time.",
            f"* The rounds saw {d['eval_cpu_steal_fraction']:.2%} of the CPU time stolen.",
        ]
    )


def _sec(x) -> str:
    return "—" if x is None else f"{x:.1f} s"


def _met(ok: bool | None) -> str:
    return "not measured" if ok is None else ("met" if ok else "**not met**")


def _gpdm_row(d: dict, prefix: str, time_key: str, label: str) -> tuple:
    """A GPDM row of :func:`bench_latent_convergence`: the ``<prefix>_*`` keys of one fit
    against the reference objective, and the 30 s goal."""
    t = d.get(time_key)
    measured = (
        f"{d[prefix + '_objective']:.0f} in {_sec(d.get(prefix + '_s'))} "
        f"({d.get(prefix + '_iters')} iterations, {d.get(prefix + '_stop_reason')}; "
        f"{d[prefix + '_gap_to_reference']:+.2%} against the reference); "
        + ("never within 0.1 % of it" if t is None else f"within 0.1 % after {_sec(t)}")
    )
    return label, measured, _met(t is not None and t <= 30.0) + " (goal: within 0.1 % in ≤ 30 s)"


def bench_latent_convergence() -> str:
    """The time-to-convergence keys of ``bench_latent.py --convergence`` against issue 23's
    goals."""
    d = load("bench_latent")
    t100, g100 = d.get("time_to_gpy100_s"), d.get("convergence_gpy100_s")
    ours, ours_s = d.get("converged_objective"), d.get("converged_s")
    gpy, gpy_s = d.get("gpy_converged_objective"), d.get("gpy_converged_s")
    ref = d.get("gpdm_reference_objective")
    rows = [
        (
            "GPLVM, GPy's objective: to GPy's 100-iteration objective "
            f"({d['gpy_final_objective']:.0f})",
            f"{_sec(t100)} against GPy's {_sec(g100)} for its 100 iterations",
            _met(None if t100 is None or g100 is None else t100 <= 0.25 * g100) + " (goal ≤ ¼)",
        ),
        (
            "GPLVM to convergence (ours / GPy's L-BFGS-B, the same tolerance)",
            f"{ours:.0f} in {_sec(ours_s)} ({d.get('converged_iters')} iterations, "
            f"{d.get('converged_stop_reason')}) / "
            + ("not run" if gpy is None else f"{gpy:.0f} in {_sec(gpy_s)}")
            + (
                ""
                if d.get("time_to_gpy_converged_s") is None
                else f"; ours reached GPy's converged objective after "
                f"{_sec(d['time_to_gpy_converged_s'])}"
            ),
            _met(None if gpy is None else ours <= gpy and ours_s <= 0.25 * gpy_s)
            + " (goal: ours ≤ GPy's objective, in ≤ ¼ of its time)",
        ),
        _gpdm_row(
            d,
            "gpdm_converged",
            "gpdm_time_to_reference_0p1pct_s",
            f"GPDM to convergence against our {d.get('gpdm_reference_iters')}-iteration "
            f"reference ({ref:.0f} in {_sec(d.get('gpdm_reference_s'))})",
        ),
    ]
    if d.get("gpdm_profile_objective") is not None:
        rows.append(
            _gpdm_row(
                d,
                "gpdm_profile",
                "gpdm_profile_time_to_reference_0p1pct_s",
                'GPDM with the closed-form channel scales (`w_update = "profile"`, opt-in) '
                "against the same reference",
            )
        )
    before = "/".join(f"{x:.2f}" for x in d["convergence_load_average_before"])
    after = "/".join(f"{x:.2f}" for x in d["convergence_load_average_after"])
    cut = d.get("convergence_cut")
    runs = d.get("convergence_part_runs") or {}
    when = (
        " Parts last run: " + ", ".join(f"{k} {v}" for k, v in runs.items()) + "." if runs else ""
    )
    note = (
        f"{d['convergence_test']}. Load average (1/5/15 min) of the last run {before} → "
        f"{after}." + (f" Cut: {cut}." if cut else "") + when
    )
    return "\n".join([_header(["fit", "measured", "goal"]), *(_row(r) for r in rows), "", note])


def gpdm_descent() -> str:
    """``gpdm_descent.py``: what moves in the default GPDM's fit, per ``w_update``."""
    d = load("gpdm_descent")
    show = (50, 200, 350, 600, d["iters"])
    rows = []
    for w, m in d["modes"].items():
        for r in m["trace"]:
            if r["iteration"] not in show:
                continue
            x = r["x_rms_change"]
            rows.append(
                _row(
                    [
                        f"`{w}`",
                        r["iteration"],
                        f"{r['seconds']:.1f}",
                        f"{r['objective']:.0f}",
                        f"{r['beta']:.3g}",
                        f"{r['dyn_beta']:.3g}",
                        f"{r['max_channel_precision']:.3g}",
                        r["channels_at_floor"],
                        "—" if x is None else f"{x:.4f}",
                    ]
                )
            )
    hits = []
    for t, j, p in zip(d["targets"], d["time_to_target"]["joint"], d["time_to_target"]["profile"]):
        if j and p:
            hits.append(
                f"{t:.0f}: `joint` at iteration {j['iteration']} ({j['seconds']:.1f} s), "
                f"`profile` at {p['iteration']} ({p['seconds']:.1f} s), "
                f"{j['seconds'] / p['seconds']:.1f}× sooner"
            )
    data = d["data"]
    head = _header(
        [
            "W",
            "iteration",
            "s",
            "objective",
            "β",
            "dynamics β",
            "max β w_d²",
            "channels at the floor",
            f"X RMS change over the last {d['chunk']}",
        ]
    )
    load_b = "/".join(f"{x:.2f}" for x in d["load_average_before"])
    modes = d["modes"].items()
    compiled = ", ".join(f"`{w}` {m['compile_s']:.1f} s" for w, m in modes)
    per_it = ", ".join(f"`{w}` {1000 * m['seconds_per_iteration']:.0f} ms" for w, m in modes)
    note = (
        f"The embedded data ({data['frames']} frames × {data['channels']} channels), "
        f"{d['config']}, on {d['cores']} cores (load average {load_b} at the start); "
        f"seconds after compilation ({compiled}); {per_it} per iteration. First iteration "
        "at or below each target objective: " + "; ".join(hits) + "."
    )
    return "\n".join([head, *rows, "", note])


_BREAKDOWN = (
    ("kernel_build", "K = RBF(X) + white + jitter (XLA, one fused `exp` pass)"),
    ("potrf", "`potrf`, native recursive (N³/3 flops)"),
    ("trtri", "`trtri`, native recursive (N³/3)"),
    ("lauum", "`lauum` → K⁻¹, native recursive (N³/3)"),
    ("alpha_symm", "α = K⁻¹R, `dsymm` (2N²D)"),
    ("w_syrk", "D K⁻¹ − ααᵀ in place, `dsyrk` (N²D)"),
    ("gp_ffi", "the whole native likelihood call (the five above, log-determinant, `tr(RᵀK⁻¹R)`)"),
    ("kernel_vjp", "kernel VJP: dX, d log v, d log γ, white, jitter in one native pass"),
    ("dispatch", "XLA dispatch (a jitted call on the same operands that does nothing)"),
)


def bench_latent_breakdown() -> str:
    d = load("bench_latent")
    med, mn = d["eval_breakdown_s"], d["eval_breakdown_min_s"]
    lines = [_header(["pass", "median ms", "min ms"])]
    for key, label in _BREAKDOWN:
        if key in med:
            lines.append(_row([label, f"{1e3 * med[key]:.1f}", f"{1e3 * mn[key]:.1f}"]))
    lines.append(
        _row(
            [
                "**sum** (build + likelihood call + VJP + dispatch) / **measured evaluation**",
                f"**{1e3 * d['eval_breakdown_sum_s']:.1f} / "
                f"{1e3 * d['eval_breakdown_total_s']:.1f}**",
                "",
            ]
        )
    )
    for keys, label in (
        (
            ("kernel_vjp_xla", "copy_nn"),
            "*removed:* the XLA kernel VJP (six N² passes) / one N×N copy of K",
        ),
        (("unfused_eval",), "*before:* the unfused evaluation, timed in the same rounds"),
    ):
        if all(k in med for k in keys):
            cells = [" / ".join(f"{1e3 * src[k]:.1f}" for k in keys) for src in (med, mn)]
            lines.append(_row([label, *cells]))
    return "\n".join(lines)


_RL_ROWS = (
    ("sparse/hash/native/d2", "batched, native kernel, hash draws, 2 devices"),
    ("sparse/hash/native/d1", "batched, native kernel, hash draws, 1 device"),
    (
        "sparse/threefry/native/d2",
        "batched, native kernel, threefry draws (the planner's), 2 devices",
    ),
    ("sparse/threefry/native/d1", "batched, native kernel, threefry draws, 1 device"),
    (
        "sparse/threefry/xla/d2",
        'batched, pure-JAX lockstep loop (`kernel="xla"`), threefry, 2 devices',
    ),
    ("numba/2threads", "Numba SARSA(λ), `prange` over 2 threads (`numba_steps_per_s`)"),
    ("numba/serial", "Numba SARSA(λ), one thread (`numba_serial_steps_per_s`)"),
    ("numba/2threads/live", "Numba, 2 threads, visiting only the current episode's ring slots"),
)


def bench_rl() -> str:
    d = load("bench_rl")
    b = d["main_batch"]
    runs = {r["variant"]: r for r in d["runs"] if r["batch"] == b}
    lines = [
        _header(
            [
                f"variant (B = {b})",
                "steps/s",
                "steps per CPU-s",
                "success rate",
                "mean episode length",
            ]
        )
    ]
    for key, label in _RL_ROWS:
        r = runs[key]
        rate = f"{r['steps_per_s']:.2e}"
        rate = f"**{rate}**" if key == d["best_variant"] else rate
        lines.append(
            _row(
                [
                    label,
                    rate,
                    f"{r['steps_per_cpu_s']:.2e}",
                    f"{r['success_rate']:.3f}",
                    f"{r['mean_episode_length']:.1f}",
                ]
            )
        )
    return "\n".join(lines)


def bench_rl_setup() -> str:
    d = load("bench_rl")
    lc = d["learner"]
    nx, ny = d["grid"][:2]
    return (
        f"The grid is {nx}×{ny}×8, {lc['episodes']} episodes, γ = {lc['gamma']}, λ = {lc['lam']}, "
        f"α = {lc['alpha']}, Q starting at 0, ε {lc['epsilon']} × {lc['epsilon_decay']} per "
        f"episode; {d['rounds']} interleaved rounds (median); load average at the end "
        f"{_span(d['load_average_at_end'])} on {d['cores']} cores."
    )


def bench_rl_claims() -> str:
    d = load("bench_rl")
    best = d["best_at_max_batch"]
    nv = d["numba_vs_jax"]["threefry_draws"]
    same = d["numba_vs_jax"]["same_draws"]
    mem = d["memory_per_learner"]
    return "\n".join(
        [
            f"* At B = {best['batch']} the batched learner ran at {best['speedup_vs_numba']:.2f}× "
            f"the 2-thread Numba loop and {best['speedup_vs_numba_serial']:.2f}× the serial one; "
            f"per CPU-second {d['best_steps_per_cpu_s'] / d['numba_steps_per_cpu_s']:.2f}× the "
            f"2-thread loop; {best['speedup_vs_xla_lockstep']:.0f}× the pure-JAX lockstep loop; "
            f"{best['speedup_vs_numpy']:.0f}× the per-learner NumPy loop of Figure 1 "
            f"({d['numpy_steps_per_s']:.1e} steps/s).",
            f"* The Numba loop that visits only the current episode's ring slots runs at "
            f"{d['numba_live_steps_per_s'] / best['steps_per_s']:.2f}× the kernel's speed.",
            f"* With the same (hash) draws, Numba and the batched learner give "
            f"{'identical' if same['success_equal'] and same['episode_lengths_equal'] else 'other'}"
            " "
            f"successes and episode lengths for all {d['numba_vs_jax']['learners']} learners; "
            f"against threefry draws success {nv['success_rate'][0]:.3f} vs "
            f"{nv['success_rate'][1]:.3f} (z = {nv['success_z']:.2f}), mean episode length "
            f"{nv['mean_episode_length'][0]:.1f} vs {nv['mean_episode_length'][1]:.1f} "
            f"(Welch t = {nv['episode_length_welch_t']:.2f}).",
            f"* Memory per learner: Q {mem['q_bytes']} B, trace {mem['trace_bytes']} B (K = "
            f"{mem['K']} slots), curves and bookkeeping {mem['curves_and_state_bytes']} B: "
            f"{mem['total_bytes']} B in all; native scratch "
            f"{mem['native_scratch_bytes_per_thread']} B per thread; peak RSS of the benchmark "
            f"{d['peak_rss_mb'] / 1024:.1f} GB.",
            f"* Dense traces in the XLA loop: {d['dense_fraction_of_bound']:.0%} of the "
            f"memory-bandwidth bound of {d['dense_bound_steps_per_s']:.1e} steps/s "
            f"({d['dense_bytes_per_step'] // 1000} kB per step, {d['bandwidth_gb_s']:.1f} GB/s "
            f"measured).",
        ]
    )


_SCALING_ROWS = (
    ("sparse/hash/native/d1", "native, 1 device"),
    ("sparse/hash/native/d2", "native, 2 devices"),
    ("numba/serial", "Numba, 1 thread"),
    ("numba/2threads", "Numba, 2 threads"),
)


def bench_rl_scaling() -> str:
    d = load("bench_rl")
    batches = sorted({r["batch"] for r in d["scaling"]})
    by = {(r["variant"], r["batch"]): r["steps_per_s"] for r in d["scaling"]}
    lines = [_header(["B", *batches])]
    for key, label in _SCALING_ROWS:
        lines.append(_row([label, *(f"{by[key, b]:.2e}" for b in batches)]))
    return "\n".join(lines)


def bench_scale() -> str:
    d = load("bench_scale")
    m = d["m_inducing"]
    head = [
        "N",
        "exact GPLVM",
        "exact GPDM",
        f"sparse GPDM (M = {m})",
        f"GPy `SparseGPLVM` (M = {m})",
        f"sparse GPDM {d['iters']} iterations",
        "peak RSS sparse / exact GPDM",
    ]
    lines = [_header(head)]

    def sec(x):
        return "skipped" if x is None else (f"{x:.3g} s")

    for s in d["sizes"]:
        n = s["details"]["sparse_gpdm"]["n"]
        label = f"CMU {n}" if isinstance(s["n"], str) else n
        rss = s["peak_rss_mb"]
        exact = "—" if rss["exact_gpdm"] is None else f"{rss['exact_gpdm']:.0f}"
        lines.append(
            _row(
                [
                    label,
                    sec(s["exact_gplvm_s_per_iter"]),
                    sec(s["exact_gpdm_s_per_iter"]),
                    sec(s["sparse_gpdm_s_per_iter"]),
                    sec(s["gpy_sparse_gplvm_s_per_iter"]),
                    f"{s['sparse_gpdm_fit_s']:.0f} s",
                    f"{rss['sparse_gpdm']:.0f} / {exact} MB",
                ]
            )
        )
    return "\n".join(lines)


def bench_scale_goals() -> str:
    d = load("bench_scale")
    big = max((s for s in d["sizes"] if not isinstance(s["n"], str)), key=lambda s: s["n"])
    n = big["details"]["sparse_gpdm"]["n"]
    rss = big["peak_rss_mb"]["sparse_gpdm"]
    fit = big["sparse_gpdm_fit_s"]
    finite = "finite" if big["sparse_gpdm_fit_finite"] else "not finite"
    return (
        f"Against the goals at N = {n}: the sparse GPDM's peak RSS is {rss / 1024:.1f} GB "
        f"(goal < 2 GB: {'met' if rss < 2048 else 'not met'}) and its objective is {finite}; its "
        f"{d['iters']}-iteration fit took {fit:.0f} s in this contended run (goal < 60 s: "
        f"{'met' if fit < 60 else 'not met in this run'})." + _sparse_command(d)
    )


def _sparse_command(d: dict) -> str:
    out = ""
    for key in ("sparse_command", "sparse_command_profile"):
        c = d.get(key)
        if not c or "fit" not in c:
            continue
        f = c["fit"]
        load_b = "/".join(f"{x:.2f}" for x in c["load_average_before"])
        met = "met" if c["sparse_command_s"] <= c["goal_s"] else "not met"
        out += (
            f" The whole command `{c['command']}` (N = {f['n']}, its default cap and "
            f"convergence test) took {c['sparse_command_s']:.0f} s, the fit "
            f"{f['fit_seconds']:.0f} s of it: {f['n_iters']} iterations, stop reason "
            f"`{f['stop_reason']}`, objective {f['objective']:.0f}; load average {load_b} at "
            f"its start (goal ≤ {c['goal_s']:.0f} s: {met})."
        )
    return out


# --- robustness, rigs ----------------------------------------------------------------------


def native_parity() -> str:
    d = load("native_parity")
    lc = d["learner"]
    return (
        f"With α = {lc['alpha']}, λ = {lc['lam']}, γ = {lc['gamma']} and Q starting at "
        f"{lc['q_init']:g} on a 50×40 test grid, {d['learners_q_above_1e6']} of "
        f"{d['learners']} learners reached |Q| > 10⁶, {d['learners_q_nonfinite']} of them "
        f"inf/NaN; native kernel and pure-JAX step "
        f"{'bit-identical in every field' if d['bit_identical'] else 'differ'} "
        f"(`experiments/native_parity.py`, `experiments/results/native_parity.json`)."
    )


def fuzz() -> str:
    d = load("fuzz")
    slowest = max(f["slowest_example_s"] for f in d["formats"].values())
    per = sorted(set(d["examples_per_format"].values()))
    return (
        f"`experiments/fuzz.py`: {d['examples']:,} examples "
        f"({', '.join(f'{n:,}' for n in per)} per "
        f"format, {len(d['formats'])} formats), {d['non_project_exceptions']} exceptions other "
        f"than `JaxlrlError`, {d['hangs']} hangs under a {d['hang_s']:g} s watchdog, slowest "
        f"example {slowest:.2f} s (`experiments/results/fuzz.json`)."
    )


def _kill(d: dict) -> str:
    return (
        f"{d['kill_points_tried']} kill points tried ({d['signal']}), {d['resumed_cleanly']} "
        f"resumed cleanly, {d['bit_identical']} bit-identical to the uninterrupted run, "
        f"{d['restorable']} with every checkpoint folder restorable"
    )


def kill_resume() -> str:
    return (
        f"`experiments/kill_resume.py`: {_kill(load('kill_resume'))} "
        f"(`experiments/results/kill_resume.json`); `--quick --signal INT`: "
        f"{_kill(load('kill_resume_sigint'))} (`experiments/results/kill_resume_sigint.json`)."
    )


def bvh_rerig() -> str:
    d = load("bvh_rerig")
    names = list(d["takes"])
    tk = [d["takes"][n] for n in names]
    lines = [_header(["", *names])]
    lines.append(
        _row(
            [
                "FK of the BVH rig vs CMU FK (same points, cm)",
                *(f"{t['fk_max_error_cm']:.1e} cm" for t in tk),
            ]
        )
    )
    lines.append(
        _row(
            [
                "punches ASF/AMC → BVH",
                *(
                    f"{t['punches_asf']} → {t['punches_bvh']}, "
                    f"{'same' if t['same_hands'] else 'different'} hands"
                    for t in tk
                ),
            ]
        )
    )
    lines.append(
        _row(
            [
                "largest start / end / peak shift (BVH frames)",
                *(
                    " / ".join(
                        f"{t['max_frame_shift_60fps'][k]:g}" for k in ("start", "end", "peak")
                    )
                    for t in tk
                ),
            ]
        )
    )
    lines.append(
        _row(
            ["same height label", *(f"{t['same_height_label']} of {t['punches_asf']}" for t in tk)]
        )
    )
    return "\n".join(lines)


def bvh_rerig_plan() -> str:
    d = load("bvh_rerig")
    f, p = d["fit"], d["plan"]
    cells = ", ".join(
        f"({t['name']}) {_pct(t['success_rate'])} success, return ratio {t['return_ratio']:.3f}, "
        f"optimal return {t['optimal_return']:.2f}"
        for t in p["tasks"]
    )
    return (
        f"A GPDM fitted to both BVH takes ({f['iters']} iterations, {f['n']} frames × {f['d']} "
        f"channels) plans the paper's four tasks: {cells}. The exported BVHs have "
        f"{'the source' if p['export_same_hierarchy'] else 'another'} hierarchy, and their joint "
        f"positions read back by jaxlrl's own BVH parser match the rig's FK to "
        f"{p['export_fk_max_error_cm']:.0e} cm."
    )


def generality_table(results: dict) -> str:
    """A markdown table of every capture's ``summary`` in ``generality.json``."""
    head = (
        "| capture | tasks | move limit (frame steps) | "
        "solved / unreachable / not_settled / no_confident_route | "
        "success ≥ 0.95 | return ÷ opt ≥ 0.99 | settled ep. (median p95) | episodes run | "
        "directness (median, no obstacle) | no retraction | fit s | plan s |"
    )
    lines = [head, "|" + "---|" * 12]
    asked = results.get("defaults", {}).get("max_move_step")
    for name, c in results["captures"].items():
        if "summary" not in c:
            lines.append(f"| {name} | skipped: {c.get('skipped', '')} |" + " |" * 10)
            continue
        m = c["summary"]
        k = m["status_counts"]

        def pct(x):
            return "-" if x is None else f"{x:.0%}"

        def num(x, f=".2f"):
            return "-" if x is None else format(x, f)

        limit = c.get("move_limit", asked)
        raised = limit is not None and asked is not None and limit > asked
        limit_cell = "none" if limit is None else f"{limit:.2f}{' (raised)' if raised else ''}"
        lines.append(
            f"| {name} | {m['tasks']} | {limit_cell} | "
            f"{k['solved']} / {k['unreachable']} / {k['not_settled']}"
            f" / {k['no_confident_route']} | {pct(m['success_ge_0.95'])} | "
            f"{pct(m['return_ratio_ge_0.99'])} | {num(m['settled_episode_p95_median'], '.0f')} | "
            f"{m['episodes_run']} | {num(m['directness_median_no_obstacle'])} | "
            f"{pct(m['retractions_zero_fraction_no_obstacle'])} | {c['fit_s']:.0f} | "
            f"{c['plan_wall_s']:.0f} |"
        )
    return "\n".join(lines)


def bench_demo() -> str:
    """docs/benchmarks.md's demo timings, from ``bench_demo.json``."""
    d = load("bench_demo")

    def stages(run: dict) -> str:
        return ", ".join(f"{k} {v:.1f}" for k, v in run["timings"].items())

    return (
        f"Last run ({d['cores']} cores): first run {d['first_run_s']:.1f} s, warm run "
        f"{d['warm_run_s']:.1f} s (goal {d['goal_first_run_s']:.0f} s: "
        f"{'met' if d['goal_met'] else 'not met'}). Stages of the first run (s): "
        f"{stages(d['first_run'])}; of the warm run: {stages(d['warm_run'])}."
    )


def bench_sweep() -> str:
    """docs/sweep.md's benchmark numbers, from ``bench_sweep.json`` (workers pinned) and
    ``bench_sweep_unpinned.json`` (the default)."""
    d = load("bench_sweep")
    per = d["nodes"]
    one = sum(n["busy_s"] for n in per["one_node"].values())
    two = sum(n["busy_s"] for n in per["two_nodes"].values())
    u = load("bench_sweep_unpinned")
    return (
        f"Last run ({d['cells']} cells on {d['fits']} fits, {d['cpu_cores']} cores, workers "
        f"pinned): serial {d['serial_wall_s']:.1f} s, 1 node {d['one_node_wall_s']:.1f} s, "
        f"2 nodes {d['two_nodes_wall_s']:.1f} s; `overhead_fraction` "
        f"{d['overhead_fraction']:.3f}, `speedup_2_nodes` {d['speedup_2_nodes']:.2f}, "
        f"identical results: {d['identical_results']}, cells of at least 10 s: "
        f"{d['cells_at_least_10_s']}. "
        f"The nodes spent {one:.1f} s inside tasks on 1 node and {two:.1f} s on 2 nodes "
        f"together ({two / one - 1:+.0%}): the same tasks take longer when both cores run "
        "one, with Ray's own processes and the driver sharing those two cores (the head "
        "node has no core of its own here). Cores per run: "
        f"{_cores_text(d.get('worker_cores'))}. Unpinned (`--unpinned`, the default; cores "
        f"per run: {_cores_text(u.get('worker_cores'))}): serial {u['serial_wall_s']:.1f} s, "
        f"1 node {u['one_node_wall_s']:.1f} s "
        f"({u['one_node_wall_s'] / d['one_node_wall_s'] - 1:+.0%} against pinned), 2 nodes "
        f"{u['two_nodes_wall_s']:.1f} s "
        f"({u['two_nodes_wall_s'] / d['two_nodes_wall_s'] - 1:+.0%}), "
        f"`overhead_fraction` {u['overhead_fraction']:.3f}, `speedup_2_nodes` "
        f"{u['speedup_2_nodes']:.2f}."
    )


def _cores_text(cores) -> str:
    if not cores:
        return "not recorded"
    return "; ".join(f"{k} {', '.join(str(list(c)) for c in v)}" for k, v in cores.items())


def grid_steps() -> str:
    """docs/generality.md's table of one grid move in frame steps, from ``grid_steps.json``."""
    d = load("grid_steps")
    caps = {n: c for n, c in d["captures"].items() if "grids" in c}
    shapes = ["×".join(map(str, g["shape"])) for g in next(iter(caps.values()))["grids"]]
    head = "| capture | " + " | ".join(f"{s}: median move, limited" for s in shapes) + " |"
    rows = [head, "|---|" + "---|" * len(shapes)]
    for n, c in caps.items():
        cells = [
            f"{g['median_confident_move']:.2f}, {g['limited_confident']:.0%}" for g in c["grids"]
        ]
        rows.append(f"| {n} | " + " | ".join(cells) + " |")
    worst = max(caps, key=lambda n: caps[n]["grids"][0]["median_confident_move"])
    w = caps[worst]["grids"]
    return (
        "\n".join(rows)
        + f"\n\nMedian pose change of one move between confident grid states, in the data's "
        f"median frame steps, and the share of those moves longer than the move limit "
        f"({d['max_move_step']:g} frame steps: the moves it turns into stays), after a "
        f"{d['fit_iters']}-iteration GPDM. {worst}: {w[0]['median_confident_move']:.2f} "
        f"frame steps on the default grid and still {w[-1]['median_confident_move']:.2f} "
        f"on the {shapes[-1]} grid, where the limit still stops "
        f"{w[-1]['limited_confident']:.0%} of its confident moves: a finer grid alone does "
        "not rescue a capture sampled more densely in time, because the limit's unit (the "
        "median frame step) shrinks as the same motion is sampled more densely."
    )


def grid_reference() -> str:
    """docs/generality.md: the planner's confidence bound per grid against a bound no grid
    enters (the GP variance at the midpoints of consecutive training latents), from
    ``grid_steps.json``."""
    d = load("grid_steps")
    caps = {n: c for n, c in d["captures"].items() if "grids" in c and "midpoint_bound" in c}
    if not caps:
        return "(grid_steps.json has no midpoint bound: rerun experiments/grid_steps.py)"
    shapes = ["×".join(map(str, g["shape"])) for g in next(iter(caps.values()))["grids"]]
    head = (
        "| capture | "
        + " | ".join(f"{s}: bound ÷ midpoint bound" for s in shapes)
        + " | confident share on "
        + ", ".join(shapes)
        + ": grid bound / midpoint bound |"
    )
    rows = [head, "|---|" + "---|" * (len(shapes) + 1)]
    for n, c in caps.items():
        mid = c["midpoint_bound"]
        ratios = [f"{g['confidence_bound'] / mid:.2f}" for g in c["grids"]]
        shares = "; ".join(
            f"{g['confident_fraction']:.0%} / {g['confident_fraction_midpoint']:.0%}"
            for g in c["grids"]
        )
        rows.append(f"| {n} | " + " | ".join(ratios) + f" | {shares} |")
    return "\n".join(rows)


def _plan_cell(plan: dict) -> str:
    """One plan of ``confidence_grid.json``: solved count, statuses of (a)-(d), confident share."""
    st = [t["status"] for t in plan["tasks"]]
    short = {"solved": "s", "unreachable": "u", "no_confident_route": "n", "not_settled": "x"}
    return (
        f"{sum(x == 'solved' for x in st)}/4 ({''.join(short.get(x, '?') for x in st)}), "
        f"{plan['confident_fraction']:.0%}"
    )


def confidence_grid() -> str:
    """docs/generality.md: the paper's tasks on the data's grid with the reference on that
    grid and at the default resolution, from ``confidence_grid.json``."""
    d = load("confidence_grid")
    caps = {n: c for n, c in d["captures"].items() if "plans" in c}
    head = _header(
        [
            "capture",
            "data grid",
            "60×48",
            "data grid, reference on it",
            "data grid, reference at 60×48",
            "directness (a)-(d), 60×48 → data grid at 60×48",
        ]
    )
    rows = [head]
    solved = dict.fromkeys(("default", "rule", "rule_reference_60x48"), 0)
    for n, c in caps.items():
        pl = c["plans"]
        for k in solved:
            solved[k] += sum(t["status"] == "solved" for t in pl[k]["tasks"])

        def direct(plan):
            return "/".join(
                "–" if t["directness"] is None else f"{t['directness']:.2f}" for t in plan["tasks"]
            )

        rows.append(
            f"| {n} | {'×'.join(map(str, pl['rule']['grid_shape']))} | {_plan_cell(pl['default'])} "
            f"| {_plan_cell(pl['rule'])} | {_plan_cell(pl['rule_reference_60x48'])} "
            f"| {direct(pl['default'])} → {direct(pl['rule_reference_60x48'])} |"
        )
    return (
        "\n".join(rows)
        + f"\n\nThe paper's four boxes as written, the exact optimum (value iteration) after a "
        f"{d['fit_iters']}-iteration GPDM, per capture: tasks solved of 4 and (a)–(d)'s "
        "status (s solved, n no confident route, u unreachable, x not settled), and the share "
        f"of the grid's states that are confident. Solved over the {len(caps)} captures: "
        f"{solved['default']} on 60×48, {solved['rule']} on the data's grid with the "
        f"reference on it, {solved['rule_reference_60x48']} on the data's grid with the "
        "reference at 60×48."
    )


def floor_check() -> str:
    """docs/convergence.md: the per-channel noise floor against the committed fits."""
    d = load("floor_check")
    rows = [_header(["capture", "frames", "largest β w_d²", "channels at the floor"])]
    for r in d["captures"]:
        rows.append(
            _row(
                [
                    r["capture"],
                    r["frames"],
                    f"{r['max_channel_precision']:.3g}",
                    r["channels_at_floor"],
                ]
            )
        )
    verdict = (
        "The floor binds in at least one of these fits."
        if d["floor_binds_anywhere"]
        else "No channel of any of these fits reaches the floor "
        f"({d['channel_precision_max']:.0e})."
    )
    return "\n".join(
        [*rows, "", f"The default GPDM after {d['iters']} iterations on each capture. {verdict}"]
    )


def generality() -> str:
    """docs/generality.md's results: the table and which captures the JSON holds."""
    d = load("generality")
    done = [n for n, c in d["captures"].items() if "summary" in c]
    load_avg = f"{'/'.join(d['loadavg_start'])} → {'/'.join(d.get('loadavg_end') or ['?'])}"
    unsampled = "".join(
        f" {n}: no boxes sampled ({c['sample_error'].split(': ', 1)[-1]}; the move limit "
        f"turned {c['limited_moves']:.0%} of the grid's moves into stays), so only the "
        "paper's four tasks were planned."
        for n, c in d["captures"].items()
        if c.get("sample_error")
    )
    return (
        generality_table(d)
        + f"\n\n{len(done)} captures, {d['seeds']} seeds per task; load average (1/5/15 min) "
        f"{load_avg} over the script's last run (`--resume` runs only the missing captures: "
        "earlier rows ran under other loads). The success and return columns are shares of "
        "the reachable tasks." + unsampled
    )


def generality_goals() -> str:
    """docs/generality.md's reading of ``generality.json`` against the issue's goals."""
    d = load("generality")
    caps = {n: c for n, c in d["captures"].items() if "summary" in c}
    asked = d["defaults"]["max_move_step"]
    rows = [(n, r) for n, c in caps.items() for r in c["tasks"]]
    reach = [(n, r) for n, r in rows if r["status"] != "unreachable"]
    unreach = [r for _, r in rows if r["status"] == "unreachable"]
    with_nearest = sum(r["nearest_reachable"] is not None for r in unreach)
    never = sum(c["summary"]["never_punch_optimum"] for c in caps.values())
    ratio_ok = sum(r["return_ratio"] is not None and r["return_ratio"] >= 0.99 for _, r in reach)
    low = [(n, r) for n, r in reach if r["success_rate"] < 0.95]
    raised = {n: c["move_limit"] for n, c in caps.items() if (c.get("move_limit") or 0) > asked}
    dirs = {n: c["summary"]["directness_median_no_obstacle"] for n, c in caps.items()}
    dirs = {n: v for n, v in dirs.items() if v is not None}
    dir_ok = [n for n, v in dirs.items() if v >= 0.8]
    ret = {n: c["summary"]["retractions_zero_fraction_no_obstacle"] for n, c in caps.items()}
    ret = {n: v for n, v in ret.items() if v is not None}
    ret_ok = [n for n, v in ret.items() if v >= 0.9]

    def span(xs, f):
        return f"{f.format(min(xs))}–{f.format(max(xs))}" if xs else "-"

    def met(ok):
        return "met" if ok else "not met"

    low_text = (
        "; below it: " + ", ".join(f"{n} {r['name']} ({r['success_rate']:.2f})" for n, r in low)
        if low
        else ""
    )
    lim_text = ", ".join(f"{n} {v:.2f}" for n, v in raised.items()) or "none"
    return "\n".join(
        [
            f"- **No plan aborted: {met(with_nearest == len(unreach))}.** Every unreachable "
            f"task ({len(unreach)} over the {len(caps)} captures) carries its nearest "
            f"reachable point and a reachable box ({with_nearest} of {len(unreach)}); "
            f'{never} reachable task(s) with a "never punch" optimum. The boxes planned in '
            "the unreachable tasks' place are reached by ≥ 95 % of the seeds on "
            f"{sum(r['success_rate'] >= 0.95 for r in unreach)} of {len(unreach)}.",
            f"- **Return ÷ optimum ≥ 0.99: {met(ratio_ok == len(reach))}** on {ratio_ok} of "
            f"the {len(reach)} reachable tasks.",
            f"- **Success ≥ 0.95: {met(not low)}** on {len(reach) - len(low)} of the "
            f"{len(reach)} reachable tasks{low_text}.",
            f"- **Move limit raised** (from {asked:g} frame steps, where it left no piece of "
            f"the confident region with half of it) on: {lim_text}.",
            f"- **Median directness ≥ 0.8 on obstacle-free tasks: {met(len(dir_ok) == len(dirs))}"
            f"** (reached on {len(dir_ok)} of the {len(dirs)} captures"
            f"{': ' + ', '.join(dir_ok) if dir_ok else ''}; the medians run "
            f"{span(list(dirs.values()), '{:.2f}')}). **No retraction on ≥ 90 % of best paths: "
            f"{met(len(ret_ok) == len(ret))}** (reached on {len(ret_ok)} of {len(ret)}; "
            f"{span(list(ret.values()), '{:.0%}')} of the best paths without one).",
        ]
    )


def _quality_cell(m: dict) -> str:
    if m["directness_median"] is None:
        return "-"
    return f"{m['directness_median']:.3f}, {m['retractions_zero_fraction']:.0%}"


def directness() -> str:
    """docs/choices.md's direct-strike and grid measurements (``directness.json``)."""
    d = load("directness")
    head = (
        "| capture | data strikes: captured / GP mean / grid | shortest confident route | "
        "optimum, strike cost only (default) | with line cost | with line cost, confident-route "
        "tasks | no confident route | rule grid (2 cells/step) | strike cost only on it |"
    )
    lines = [head, "|" + "---|" * 9]
    q = _quality_cell
    for name, c in d["captures"].items():
        if "variants" not in c:
            continue
        s, v = c["data_strikes"], c["variants"]
        after = v["with_line_cost"]["summary"]
        rule = v.get("strike_cost_only_on_rule_grid")
        free = after["no_obstacle"]["tasks"]
        conf = after["no_obstacle_confident_route"]["tasks"]
        label = f"{name} (chosen on)" if name == d["chosen_on"] else name
        lines.append(
            f"| {label} | {s['captured_median']:.2f} / {s['gp_mean_median']:.2f} / "
            f"{s['grid_median']:.2f} | {q(c['route_bound']['confident'])} | "
            f"{q(v['strike_cost_only']['summary']['no_obstacle'])} | {q(after['no_obstacle'])} | "
            f"{q(after['no_obstacle_confident_route'])} | {free - conf} of {free} | "
            f"{'×'.join(map(str, c['grid_rule']['default_rule']))} | "
            f"{q(rule['summary']['no_obstacle']) if rule else '-'} |"
        )
    choice = d["captures"][d["chosen_on"]]["line_cost_choice"]
    return (
        "\n".join(lines)
        + "\n\nCells: median directness, share without a retraction, of the exact optima on "
        "the obstacle-free reachable sampled tasks. `line_cost` scanned "
        f"{', '.join(f'{w:g}' for w in choice['scanned'])} on {d['chosen_on']}: "
        f"{choice['rule']}; passing {', '.join(f'{w:g}' for w in choice['passing'])}; "
        f"chosen {choice['chosen']:g}; the planner's default stays 0 (docs/choices.md, "
        "direct strikes). Load average (1/5/15 min) "
        f"{'/'.join(d['loadavg_start'] or ['?'])} → {'/'.join(d.get('loadavg_end') or ['?'])}."
    )


BLOCKS: dict[str, Callable[[], str]] = {
    "datasets": datasets,
    "coordinates": coordinates,
    "coordinates_fit": coordinates_fit,
    "exp1_synthetic": exp1_synthetic,
    "exp1_cmu": exp1_cmu,
    "exp1_balance": exp1_balance,
    "exp2_synthetic": exp2_synthetic,
    "exp2_cmu": exp2_cmu,
    "exp2_claims": exp2_claims,
    "main_results": main_results,
    "paper_cli": paper_cli,
    **{
        f"calibrate_{data}_{part}": _calibration(data, part)
        for data in ("synthetic", "cmu")
        for part in ("settings", "learners", "optimum")
    },
    "bench_latent": bench_latent,
    "bench_latent_goals": bench_latent_goals,
    "bench_latent_breakdown": bench_latent_breakdown,
    "bench_latent_convergence": bench_latent_convergence,
    "gpdm_descent": gpdm_descent,
    "bench_rl": bench_rl,
    "bench_rl_setup": bench_rl_setup,
    "bench_rl_claims": bench_rl_claims,
    "bench_rl_scaling": bench_rl_scaling,
    "bench_scale": bench_scale,
    "bench_scale_goals": bench_scale_goals,
    "native_parity": native_parity,
    "fuzz": fuzz,
    "kill_resume": kill_resume,
    "bvh_rerig": bvh_rerig,
    "bvh_rerig_plan": bvh_rerig_plan,
    "generality": generality,
    "generality_goals": generality_goals,
    "bench_sweep": bench_sweep,
    "bench_demo": bench_demo,
    "directness": directness,
    "grid_steps": grid_steps,
    "grid_reference": grid_reference,
    "confidence_grid": confidence_grid,
    "floor_check": floor_check,
}


def documents() -> list[Path]:
    """The files whose generated blocks this script writes."""
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def render(text: str, where: str = "") -> str:
    """``text`` with every generated block rewritten; an unknown block name is an error."""

    def sub(m: re.Match) -> str:
        name = m["name"]
        if name not in BLOCKS:
            raise SystemExit(
                f"{where}: unknown generated block {name!r} (known: {', '.join(BLOCKS)})"
            )
        return f"{m.group(1)}{BLOCKS[name]()}\n{m.group(4)}"

    return BLOCK.sub(sub, text)


def stale_blocks(old: str, new: str) -> list[str]:
    """Names of the blocks whose text differs between ``old`` and ``new``."""
    a = {m["name"]: m["body"] for m in BLOCK.finditer(old)}
    b = {m["name"]: m["body"] for m in BLOCK.finditer(new)}
    return sorted(n for n in b if a.get(n) != b[n])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="rewrite nothing; exit 1 if stale")
    p.add_argument("--print", dest="name", choices=sorted(BLOCKS), help="print one block")
    args = p.parse_args(argv)
    if args.name:
        print(BLOCKS[args.name]())
        return 0
    stale = []
    for path in documents():
        old = path.read_text()
        new = render(old, str(path.relative_to(ROOT)))
        if new != old:
            stale += [f"{path.relative_to(ROOT)}: {n}" for n in stale_blocks(old, new)]
            if not args.check:
                path.write_text(new)
    if args.check and stale:
        print("stale generated blocks (run python experiments/tables.py):", *stale, sep="\n  ")
        return 1
    if not args.check:
        print(f"{len(stale)} block(s) rewritten" + "".join(f"\n  {s}" for s in stale))
    return 0


if __name__ == "__main__":
    sys.exit(main())
