"""``report.html`` of a run folder (``demo``, ``plan``, ``fit``, ``render``): the summary table,
the run's numbers, its choices, the config and every figure and GIF of the folder embedded
(:mod:`jaxlrl.viz.report`), so one file shows the run in a browser.
"""

from __future__ import annotations

from pathlib import Path

from jaxlrl.textio import write_text_atomic
from jaxlrl.viz.report import report_html, table_html

__all__ = ["REPORT_FILE", "move_limit_choice", "write_fit_report", "write_report"]

REPORT_FILE = "report.html"

_TASK_COLUMNS = (
    ("success rate", "success_rate"),
    ("converged episode", "converged_episode"),
    ("moves", "path_length"),
    ("return / optimum", "return_ratio"),
    ("optimal return", "optimal_return"),
    ("seeds at optimum", "optimal_fraction"),
    ("max pose step", "max_pose_step"),
    ("variance quantile", "path_variance_quantile"),
    ("new pose", "terminal_is_new"),
    ("novelty", "terminal_novelty"),
)
_PUNCH_COLUMNS = (
    ("frames", "frames"),
    ("fps", "fps"),
    ("seconds", "seconds"),
    ("guard hold (frames each end)", "hold"),
    ("median step / data step", "median_step_ratio"),
    ("max step / data step", "max_step_ratio"),
)
_CAPTIONS = {
    "fig2_3": "Figures 2/3: standard GPLVM vs GPDM, three sequences and all sequences",
    "fig5": "Figure 5: the latent space with its patterns, and poses synthesised across it",
    "fig6": "Figure 6: the reachable punching area (confident grid states past z > 15)",
    "fig7": "Figure 7: per task, the best path on the confidence map, steps and return per episode",
    "latent_map": "the latent space over its confidence map",
}


def _caption(path: Path) -> str:
    stem = path.stem
    if stem in _CAPTIONS:
        return _CAPTIONS[stem]
    if stem.startswith("punch_"):
        task = stem[len("punch_") :]
        what = "animation, front and side views" if path.suffix == ".gif" else "frames"
        return f"task {task}: the planned punch at the capture's speed ({what})"
    return stem


def _images(folder: Path) -> list[tuple[str, str, bytes]]:
    order = ["fig2_3", "fig5", "fig6", "fig7", "latent_map"]
    pngs = sorted(
        list((folder / "figures").glob("*.png")) + list(folder.glob("latent_map.png")),
        key=lambda p: (order.index(p.stem) if p.stem in order else len(order), p.name),
    )
    gifs = sorted((folder / "animations").glob("*.gif"))
    return [(_caption(p), "image/png", p.read_bytes()) for p in pngs] + [
        (_caption(p), "image/gif", p.read_bytes()) for p in gifs
    ]


def _task_table(summary: dict) -> str:
    rows, keys = [], []
    for i, r in enumerate(summary.get("tasks", [])):
        rows.append([r["name"]] + [r.get(k) for _, k in _TASK_COLUMNS])
        keys.append([None] + [f"tasks.{i}.{k}" if k in r else None for _, k in _TASK_COLUMNS])
    return table_html(["task"] + [h for h, _ in _TASK_COLUMNS], rows, keys=keys)


def _punch_table(summary: dict) -> str:
    rows, keys = [], []
    for i, r in enumerate(summary.get("punches", [])):
        rows.append([r["name"]] + [r.get(k) for _, k in _PUNCH_COLUMNS])
        keys.append([None] + [f"punches.{i}.{k}" for _, k in _PUNCH_COLUMNS])
    return table_html(["task"] + [h for h, _ in _PUNCH_COLUMNS], rows, keys=keys)


def _scalars(summary: dict, prefix: str = "") -> list[tuple[str, object]]:
    """``(key path, value)`` of the numbers and flags of a (nested) dict, lists skipped."""
    out = []
    for k, v in summary.items():
        path = f"{prefix}{k}"
        if isinstance(v, dict):
            out += _scalars(v, path + ".")
        elif isinstance(v, bool | int | float) or v is None:
            out.append((path, v))
    return out


def _numbers_table(summary: dict, keys: tuple[str, ...]) -> str:
    items = []
    for k in keys:
        if k in summary:
            v = summary[k]
            items += _scalars(v, k + ".") if isinstance(v, dict) else [(k, v)]
    items = [(p, v) for p, v in items if v is None or isinstance(v, bool | int | float)]
    return table_html(
        ["number", "value"], [[p, v] for p, v in items], keys=[[None, p] for p, _ in items]
    )


def move_limit_choice(cfg: dict, summary: dict) -> str:
    """The move limit a run planned with, and the rule that set it."""
    limit = summary.get("move_limit", cfg.get("max_move_step"))
    if limit is None:
        return "none"
    asked, rule = cfg.get("max_move_step"), cfg.get("move_limit_rule", "fixed")
    text = f"{limit:.3g} frame steps (rule {rule!r}"
    if asked is not None and limit > asked:
        text += f"; {asked:g} asked, raised: it would have split the confident region"
    return text + f"; {summary.get('limited_moves', 0):.0%} of the moves are stays)"


def _choices(summary: dict) -> str:
    """What the run chose (the README's "Choices the paper leaves open", with this run's
    values)."""
    cfg, lc = summary.get("config", {}), summary.get("learner", {})
    rw = cfg.get("reward", {}) if isinstance(cfg.get("reward"), dict) else {}
    rows = [
        (
            "units and origin of the boxes",
            f"{summary.get('units')} from the {summary.get('frame')}",
            "the only reading under which grid states reach the paper's boxes (README)",
        ),
        ("box offset", str(summary.get("offset")), "the boxes as written"),
        ("latent model", str(cfg.get("model")), "balanced GPDM (λ = D/Q) by default"),
        ("fit budget", str(cfg.get("fit_iters")), "L-BFGS iterations"),
        (
            "grid",
            f"{cfg.get('grid_shape')} + margin {cfg.get('grid_margin')}",
            "states = grid points",
        ),
        (
            "move limit",
            move_limit_choice(cfg, summary),
            "a move longer than the limit is a stay: the punch moves smoothly",
        ),
        ("start pose", "grid state nearest the guard frame", "every punch starts from the guard"),
        ("algorithm", f"{lc.get('algorithm')}, {lc.get('trace')} traces", "the paper's Figure 1"),
        ("γ, λ, α", f"{lc.get('gamma')}, {lc.get('lam')}, {lc.get('alpha')}", "README choices"),
        (
            "ε (decay per episode)",
            f"{lc.get('epsilon')} (× {lc.get('epsilon_decay')})",
            "README choices",
        ),
        ("episodes, max steps", f"{lc.get('episodes')}, {lc.get('max_steps')}", "per learner"),
        (
            "reward",
            ", ".join(f"{k} {v}" for k, v in rw.items()) or "planner defaults",
            "variance term 0 on confident poses (README)",
        ),
        (
            "confident pose",
            "grid variance ≤ 95th percentile of the grid variance at the training data "
            "(each training latent's nearest grid state)",
            "the data's own spread, at the resolution planned on",
        ),
        (
            "punch export",
            "arc-length resampling in pose space at the capture's frame rate, "
            "0.25 s guard hold at both ends",
            "plays like the capture (median step ≈ data step)",
        ),
    ]
    return table_html(["choice", "value", "why"], [list(r) for r in rows], text=True)


def write_report(folder: str | Path, summary: dict, *, kind: str) -> Path:
    """Writes ``folder/report.html`` for a planned run (``demo``, ``plan``, ``render``).

    Args:
      folder: the run (or render) folder; its ``figures/`` and ``animations/`` are embedded.
      summary: the run's ``summary.json`` content.
      kind: the command that made the folder (the page title).

    Returns:
      The report's path.
    """
    folder = Path(folder)
    sections = [
        ("Summary (one row per task)", _task_table(summary)),
        ("Exported punches (AMC, BVH and GIF share these frames)", _punch_table(summary)),
        (
            "Run numbers",
            _numbers_table(
                summary, ("wall_s", "plan_wall_s", "fit_s", "a_differs_from_b", "reach")
            ),
        ),
        ("Choices", _choices(summary)),
    ]
    page = report_html(
        title=f"jaxlrl {kind}: {folder.name}",
        intro=f"Run folder {folder}. Task boxes read as {summary.get('units')} from the "
        f"{summary.get('frame')}. Every number below is the value in summary.json.",
        sections=sections,
        images=_images(folder),
        config={k: summary[k] for k in ("config", "learner") if k in summary},
    )
    path = folder / REPORT_FILE
    write_text_atomic(path, page)
    return path


def write_fit_report(folder: str | Path, fit_json: dict) -> Path:
    """Writes ``folder/report.html`` for ``jaxlrl fit`` (its ``fit.json`` numbers and the
    latent map)."""
    folder = Path(folder)
    items = [(k, v) for k, v in fit_json.items() if v is None or isinstance(v, bool | int | float)]
    page = report_html(
        title=f"jaxlrl fit: {folder.name}",
        intro=f"Fit folder {folder}. Every number below is the value in fit.json.",
        sections=[
            (
                "Fit",
                table_html(
                    ["number", "value"],
                    [list(i) for i in items],
                    keys=[[None, k] for k, _ in items],
                ),
            ),
        ],
        images=_images(folder),
        config={k: v for k, v in fit_json.items() if isinstance(v, str)},
    )
    path = folder / REPORT_FILE
    write_text_atomic(path, page)
    return path
