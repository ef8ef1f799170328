"""A sweep's results, from its cells' ``status/<id>.json``: ``sweep.json`` and ``sweep.csv``
(one row per cell: its axis values, status and metrics), ``sweep.png`` (the main metrics
against each axis) and ``report.html``."""

from __future__ import annotations

import csv
import html
import io
import json
import math
import os
from pathlib import Path

from jaxlrl.sweep import cells as C
from jaxlrl.sweep.boundary import METRICS
from jaxlrl.sweep.spec import AXES, SweepSpec

__all__ = ["FIGURE_METRICS", "rows", "write_results"]

#: The metrics ``sweep.png`` draws against each axis.
FIGURE_METRICS: tuple[str, ...] = ("success_rate", "return_ratio", "path_length", "plan_wall_s")


def rows(spec: SweepSpec, out: Path) -> list[dict]:
    """One row per cell, in the spec's order (``status``: done, failed or missing)."""
    table = []
    for cell in spec.cells:
        st = C.read_status(out, cell.id) or {"status": "missing"}
        row = {"id": cell.id, **{a: cell.axes[a] for a in AXES}, "status": st["status"]}
        metrics = st.get("metrics") or {}
        row.update({m: metrics.get(m) for m in METRICS})
        row["error"] = st.get("error")
        table.append(row)
    return table


def _csv(table: list[dict]) -> str:
    buf = io.StringIO()
    cols = ["id", *AXES, "status", *METRICS, "error"]
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in table:
        w.writerow({k: "" if r.get(k) is None else r[k] for k in cols})
    return buf.getvalue()


def _figure(spec: SweepSpec, table: list[dict], path: Path) -> bool:
    """Each metric of :data:`FIGURE_METRICS` (rows) against each axis with more than one
    value (columns): every cell a dot, the mean per value a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes = [a for a in AXES if len(spec.axes[a]) > 1] or ["data"]
    done = [r for r in table if r["status"] == "done"]
    if not done:
        return False
    fig, grid = plt.subplots(
        len(FIGURE_METRICS),
        len(axes),
        figsize=(3.2 * len(axes), 2.4 * len(FIGURE_METRICS)),
        squeeze=False,
    )
    for j, axis in enumerate(axes):
        names = [e["name"] for e in spec.axes[axis]]
        for i, metric in enumerate(FIGURE_METRICS):
            ax = grid[i][j]
            means = []
            for x, name in enumerate(names):
                vals = [r[metric] for r in done if r[axis] == name and r[metric] is not None]
                ax.plot([x] * len(vals), vals, "o", color="0.6", ms=3)
                means.append(sum(vals) / len(vals) if vals else math.nan)
            ax.plot(range(len(names)), means, "o-", color="C0")
            ax.set_xticks(range(len(names)), names, rotation=30, fontsize=7)
            if j == 0:
                ax.set_ylabel(metric, fontsize=8)
            if i == 0:
                ax.set_title(axis, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return True


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _html(spec: SweepSpec, content: dict, figure: bool) -> str:
    cols = ["id", *AXES, "status", *METRICS, "error"]
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = "\n".join(
        "<tr>" + "".join(f"<td>{html.escape(_fmt(r.get(c)))}</td>" for c in cols) + "</tr>"
        for r in content["cells"]
    )
    c = content["counts"]
    img = '<p><img src="sweep.png" alt="metrics against each axis"></p>' if figure else ""
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>sweep {html.escape(spec.name)}</title>
<style>body{{font-family:sans-serif}} table{{border-collapse:collapse;font-size:12px}}
td,th{{border:1px solid #ccc;padding:2px 6px}}</style></head><body>
<h1>sweep {html.escape(spec.name)}</h1>
<p>{c["cells"]} cells: {c["done"]} done, {c["failed"]} failed, {c["missing"]} not run;
{content["fits"]} fits. Spec: {html.escape(str(spec.source))}</p>
{img}
<table><tr>{head}</tr>
{body}
</table></body></html>
"""


def write_results(spec: SweepSpec, out: str | os.PathLike) -> dict:
    """Writes ``sweep.json``, ``sweep.csv``, ``sweep.png`` and ``report.html`` into the sweep
    folder ``out``; returns the ``sweep.json`` content."""
    out = Path(out)
    table = rows(spec, out)
    counts = {
        "cells": len(table),
        **{s: sum(r["status"] == s for r in table) for s in ("done", "failed", "missing")},
    }
    content = {
        "name": spec.name,
        "spec": str(spec.source),
        "axes": {a: [e["name"] for e in spec.axes[a]] for a in AXES},
        "fits": len(spec.fits),
        "counts": counts,
        "metrics": list(METRICS),
        "cells": table,
    }
    C.atomic_json(out / "sweep.json", content)
    (out / "sweep.csv").write_text(_csv(table))
    figure = _figure(spec, table, out / "sweep.png")
    (out / "report.html").write_text(_html(spec, content, figure))
    return json.loads(json.dumps(content, default=str))
