"""Presentation of a run's results: the plain-text table the commands print and the
one-figure overview of many tasks (``figures/task_summary.png``). The computing modules
return numbers; this module turns them into text and pictures."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxlrl.pipeline.plan import PlanResult

__all__ = ["move_limit_raised", "summary_table", "task_summary_figure"]


def task_summary_figure(path: Path, result: PlanResult) -> str:
    """One figure for any number of tasks: success rate and path length per task; returns
    the path written."""
    import matplotlib.pyplot as plt

    rate = np.array([o.success_rate for o in result.outcomes], float)
    length = np.array([np.nan if o.path_length is None else o.path_length for o in result.outcomes])
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.2))
    a1.hist(rate, bins=np.linspace(0, 1, 21))
    a1.set(xlabel="success rate over seeds", ylabel="tasks", title=f"{len(rate)} tasks")
    ok = length[np.isfinite(length)]
    a2.hist(ok if ok.size else [0], bins=20)
    a2.set(xlabel="moves in the best path", ylabel="tasks", title=f"{ok.size} tasks reached")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return str(path)


def move_limit_raised(summary: dict) -> str | None:
    """The line saying that the move limit was raised (``move_limit_rule="connected"``), or
    ``None`` where the run planned with the limit it was given."""
    cfg = summary.get("config") or {}
    limit, asked = summary.get("move_limit"), cfg.get("max_move_step")
    if limit is None or asked is None or limit <= asked:
        return None
    return (
        f"move limit raised from {asked:g} to {limit:.3g} frame steps: with {asked:g} no piece "
        "of the confident region kept half of its states (one grid move spans several frames "
        "of this data, or its latent space is discontinuous); --move-limit-rule fixed keeps "
        f"{asked:g}"
    )


def summary_table(summary: dict) -> str:
    """A plain-text table of ``summary["tasks"]``."""
    cols = (
        "task",
        "status",
        "success",
        "converged",
        "moves",
        "return/opt",
        "max step",
        "var q",
        "new pose",
        "novelty",
    )
    widths = (8, 20, 9, 11, 7, 12, 10, 7, 10, 9)
    head = "".join(
        f"{c:<{w}}" if i == 0 else f"{c:>{w}}" for i, (c, w) in enumerate(zip(cols, widths))
    )
    lines = [head, "-" * len(head)]
    for r in summary["tasks"]:
        pl = "-" if r["path_length"] is None else str(r["path_length"])
        cells = (
            r["name"],
            r.get("status", "solved"),
            f"{r['success_rate']:.0%}",
            f"{r['converged_episode']:.0f}",
            pl,
            "-" if r["return_ratio"] is None else f"{r['return_ratio']:.3f}",
            f"{r['max_pose_step']:.2f}",
            f"{r['path_variance_quantile']:.2f}",
            str(r["terminal_is_new"]),
            f"{r['terminal_novelty']:.2f}",
        )
        lines.append(
            "".join(
                f"{c:<{w}}" if i == 0 else f"{c:>{w}}"
                for i, (c, w) in enumerate(zip(cells, widths))
            )
        )
    if "a_differs_from_b" in summary:
        lines.append(f"(a) solution differs from (b): {summary['a_differs_from_b']}")
    raised = move_limit_raised(summary)
    if raised:
        lines.append(raised)
    for r in summary["tasks"]:
        if r.get("reason"):
            lines.append(f"task {r['name']} {r['status']}: {r['reason']}")
    return "\n".join(lines)
