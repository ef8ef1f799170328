"""CPU-steal bookkeeping for the benchmarks (a shared VM's other tenants take CPU time that
no timer inside the process can see; the benchmarks report the stolen fraction)."""

from __future__ import annotations

from pathlib import Path


def cpu_jiffies():
    """``(steal, total)`` CPU jiffies from /proc/stat, or ``None`` where unavailable."""
    try:
        vals = [int(v) for v in Path("/proc/stat").read_text().split("\n")[0].split()[1:]]
    except (OSError, ValueError):
        return None
    return (vals[7] if len(vals) > 7 else 0), sum(vals)


def steal_fraction(before, after):
    """Fraction of all CPU time between two :func:`cpu_jiffies` readings that was stolen."""
    if before is None or after is None or after[1] == before[1]:
        return None
    return (after[0] - before[0]) / (after[1] - before[1])
