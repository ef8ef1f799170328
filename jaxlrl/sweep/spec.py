"""Sweep specs (TOML): axes of settings, combined into cells (a fit followed by a plan).

Format (every axis optional; an absent axis is one entry of defaults)::

    name = "calibration"         # optional, stated in sweep.json
    combine = "product"          # "product" of the axes (default) | "list" of [[cell]] tables
    cpus_per_cell = 1            # CPUs each Ray task requests (threads are set to match)
    max_retries = 3              # retries of a cell whose worker or node was lost

    [[data]]                     # axis: data sources (a DataSource each)
    name = "synthetic"
    source = "embedded"          # "embedded" | "cmu" | "asf_amc" | "bvh"
    seed = 0                     # embedded: generator seed, variations per pattern, frames,
    variations = 10              # and (optional) scale, speed
    frames = 40

    [[data]]
    name = "cmu13"
    source = "cmu"               # or "asf_amc" (also: amc_fps, fps, mirror)
    asf = "13.asf"               # relative to the spec's folder, else to $JAXLRL_CMU_DIR
    amc = ["13_17.amc", "13_18.amc"]

    [[data]]
    name = "rig"
    source = "bvh"
    bvh = ["a.bvh", "b.bvh"]     # relative to the spec's folder
    units = "cm"                 # rig options: units, effector, up, facing; fps, mirror

    [[model]]                    # axis: model kinds and fit settings
    name = "gpdm"
    kind = "gpdm"                # any latent model kind
    iters = 200                  # any other FitConfig field (seed, restarts, chunk_iters, ...)

    [[tasks]]                    # axis: tasks
    name = "paper"
    paper = true                 # the paper's four boxes | file = "tasks.toml" | sample = {...}
    seeds = 32                   # learners per task (default: the task file's, else 32)
    slices = 1                   # task slices run as Ray tasks on several nodes, then merged

    [[tasks]]
    name = "sampled"             # box centres uniform in [min, max]
    sample = { n = 20, seed = 0, min = [-8, 8, 10], max = [8, 20, 26], size = [4, 3, 5] }

    [[tasks]]
    name = "reachable"           # no min / max: jaxlrl.pipeline.sample_tasks on the cell's
    paper = true                 # fit (the paper's four boxes first, with paper = true)
    sample = { n = 64, seed = 0, size = [4, 3, 5], obstacles = 0.5 }

    [[learner]]                  # axis: learner overrides (any LearnerConfig field)
    name = "base"
    episodes = 200

    [[reward]]                   # axis: reward overrides (any RewardConfig field)
    name = "c1"
    confidence_penalty = 1.0

    [[grid]]                     # axis: planning grid
    name = "60x48"
    shape = [60, 48]
    max_move_step = 2.0          # frame steps, or "none"
    move_limit_rule = "connected"  # "connected" | "fixed"
    solver = "sarsa"             # "sarsa" | "dp"

    [[cell]]                     # combine = "list": one table per cell naming one entry per
    data = "cmu13"               # axis (an axis left out: its first entry)
    model = "gpdm"

Parsing is pure (no JAX): :func:`load_sweep_spec` checks the structure and the types and
names the file, the line of the offending table or key and the field
(``spec.toml:14 [model[1].iters]``); the settings' meaning (learner, reward and fit fields,
task files) is checked by :func:`jaxlrl.sweep.boundary.check_spec` before any cell runs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
import re
import tomllib
from pathlib import Path
from typing import Any

from jaxlrl.errors import JaxlrlError
from jaxlrl.paths import cmu_dir

__all__ = [
    "AXES",
    "Cell",
    "FitJob",
    "SweepSpec",
    "canonical_hash",
    "load_sweep_spec",
    "parse_sweep_text",
]

#: The axes, in the order cells enumerate them (the last varies fastest).
AXES: tuple[str, ...] = ("data", "model", "tasks", "learner", "reward", "grid")
_TOP_KEYS = frozenset({"name", "combine", "cpus_per_cell", "max_retries", "cell", *AXES})
_DATA_KEYS = {
    "embedded": frozenset({"name", "source", "seed", "variations", "frames", "scale", "speed"}),
    "cmu": frozenset({"name", "source", "asf", "amc"}),
    "asf_amc": frozenset({"name", "source", "asf", "amc", "amc_fps", "fps", "mirror"}),
    "bvh": frozenset(
        {"name", "source", "bvh", "units", "effector", "up", "facing", "fps", "mirror"}
    ),
}
#: Data settings of a file source that are numbers > 0, a flag, or rig names (strings);
#: their values are checked by :class:`jaxlrl.motion.DataSource` (``check_spec``).
_DATA_NUMBERS = ("scale", "speed", "amc_fps", "fps")
_DATA_NAMES = ("units", "effector", "up", "facing")
_TASKS_KEYS = frozenset({"name", "file", "paper", "sample", "seeds", "slices"})
#: ``sample`` tables: uniform box centres in ``[min, max]`` ("box"), or boxes around the
#: effector positions of grid states the plan reaches ("reachable": no min / max)
_SAMPLE_KEYS = {
    "box": frozenset({"n", "seed", "min", "max", "size"}),
    "reachable": frozenset({"n", "seed", "size", "obstacles"}),
}
#: A reachable sample's box size unless given: the paper's (task (a)'s target, inches).
SAMPLE_SIZE = (4.0, 3.0, 5.0)
#: The fraction of a reachable sample's tasks with an obstacle unless given.
SAMPLE_OBSTACLES = 0.5
_GRID_KEYS = frozenset({"name", "shape", "max_move_step", "move_limit_rule", "solver"})
#: Largest spec file read (bytes).
MAX_SPEC_BYTES = 1 << 20
#: Most cells one spec may expand to.
MAX_CELLS = 100_000


def canonical_hash(obj: Any, n: int = 12) -> str:
    """The first ``n`` hex digits of the SHA-256 of ``obj`` as canonical JSON."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:n]


def _file_hash(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


@dataclasses.dataclass(frozen=True)
class FitJob:
    """One latent-model fit, shared by every cell with the same data and fit settings.

    Attributes:
      key: content hash of ``data`` (with the data files' own hashes) and ``model``: the fit
        folder is ``fits/<key>``.
      data: the data entry (paths absolute).
      model: the model entry (``kind`` and FitConfig fields).
    """

    key: str
    data: dict
    model: dict


@dataclasses.dataclass(frozen=True)
class Cell:
    """One cell: a fit (``fit``, maybe shared) followed by a plan in ``cells/<id>``.

    Attributes:
      id: ``<index>-<hash>`` (index in the spec's order, hash of the settings).
      index: position in the spec's order.
      axes: axis -> the entry's name (the row's axis values in ``sweep.csv``).
      fit: the fit this cell plans on.
      tasks: the tasks entry (``file`` absolute, or ``paper`` / ``sample``).
      learner: learner overrides.
      reward: reward overrides (put on top of the task file's ``[reward]``).
      grid: the grid entry (``shape``, ``max_move_step``, ``solver``).
    """

    id: str
    index: int
    axes: dict
    fit: FitJob
    tasks: dict
    learner: dict
    reward: dict
    grid: dict

    @property
    def slices(self) -> int:
        """Task slices of this cell's plan (1: one plan task)."""
        return int(self.tasks.get("slices", 1))

    def to_dict(self) -> dict:
        return {
            "id": self.id,
            "index": self.index,
            "axes": dict(self.axes),
            "fit": self.fit.key,
            "data": self.fit.data,
            "model": self.fit.model,
            "tasks": self.tasks,
            "learner": self.learner,
            "reward": self.reward,
            "grid": self.grid,
        }


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep spec.

    Attributes:
      source: the spec file.
      name: the sweep's name.
      combine: ``"product"`` or ``"list"``.
      cpus_per_cell: CPUs per Ray task.
      max_retries: retries of a cell lost with its worker or node.
      axes: axis -> its entries (dicts with ``name``).
      cells: the cells, in order.
      lines: axis -> the line of each entry's ``[[axis]]`` header (for messages).
    """

    source: str
    name: str
    combine: str
    cpus_per_cell: int
    max_retries: int
    axes: dict
    cells: tuple[Cell, ...]
    lines: dict = dataclasses.field(default_factory=dict, compare=False)

    def error(self, msg: str, axis: str, index: int, field: str) -> JaxlrlError:
        """A :class:`JaxlrlError` at entry ``index`` of ``axis`` (its header's line)."""
        lines = self.lines.get(axis, [])
        line = lines[index] if index < len(lines) else None
        return JaxlrlError(msg, file=self.source, line=line, field=f"{axis}[{index}].{field}")

    @property
    def fits(self) -> tuple[FitJob, ...]:
        """The distinct fits, in the order cells first need them."""
        seen: dict[str, FitJob] = {}
        for c in self.cells:
            seen.setdefault(c.fit.key, c.fit)
        return tuple(seen.values())

    def to_dict(self) -> dict:
        """What ``sweep_spec.json`` holds (compared on ``--resume``)."""
        return {
            "name": self.name,
            "combine": self.combine,
            "cpus_per_cell": self.cpus_per_cell,
            "max_retries": self.max_retries,
            "cells": [c.to_dict() for c in self.cells],
        }


class _Where:
    """Line numbers of a spec's keys and ``[[table]]`` headers, for messages."""

    def __init__(self, file: str, text: str):
        self.file = file
        self.headers: dict[str, list[int]] = {}
        self.keys: dict[str, int] = {}
        for i, line in enumerate(text.splitlines(), 1):
            s = line.strip()
            m = re.match(r"^\[\[\s*([A-Za-z0-9_.-]+)\s*\]\]", s)
            if m:
                self.headers.setdefault(m.group(1), []).append(i)
                continue
            m = re.match(r"^([A-Za-z0-9_-]+)\s*=", s)
            if m and m.group(1) not in self.keys:
                self.keys[m.group(1)] = i

    def line(self, axis: str | None, index: int | None = None) -> int | None:
        if axis is None:
            return None
        if index is not None:
            lines = self.headers.get(axis, [])
            return lines[index] if index < len(lines) else None
        return self.keys.get(axis)

    def error(self, msg: str, field: str, axis: str | None = None, index: int | None = None):
        return JaxlrlError(msg, file=self.file, line=self.line(axis, index), field=field)


def _int(value, where: _Where, field, axis=None, index=None, *, low: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise where.error(f"expected an integer >= {low}, got {value!r:.80}", field, axis, index)
    return int(value)


def _name(value, where: _Where, field, axis, index) -> str:
    if not (isinstance(value, str) and re.fullmatch(r"[A-Za-z0-9_.=+-]{1,64}", value)):
        raise where.error(
            f"expected a name of 1-64 letters, digits or '_.=+-', got {value!r:.80}",
            field,
            axis,
            index,
        )
    return value


def _finite_values(table: dict, where: _Where, field, axis, index) -> dict:
    for k, v in table.items():
        if isinstance(v, float) and not math.isfinite(v):
            raise where.error(f"expected a finite number, got {v!r}", f"{field}.{k}", axis, index)
        if isinstance(v, dict):
            raise where.error(
                f"expected a value, got a table {v!r:.80}", f"{field}.{k}", axis, index
            )
    return dict(table)


def _resolve_file(
    value, base: Path, where: _Where, field, axis, index, *, cmu: bool = False
) -> str:
    """A file named relative to the spec's folder (CMU files: else to ``$JAXLRL_CMU_DIR``)."""
    if not (isinstance(value, str) and value):
        raise where.error(f"expected a file name, got {value!r:.80}", field, axis, index)
    p = Path(value).expanduser()
    tried = [p] if p.is_absolute() else [base / p] + ([cmu_dir() / p] if cmu else [])
    for cand in tried:
        if cand.is_file():
            return str(cand.resolve())
    where_txt = " or ".join(str(c) for c in tried)
    hint = " (set $JAXLRL_CMU_DIR to the CMU data folder)" if cmu else ""
    raise where.error(f"file not found: {where_txt}{hint}", field, axis, index)


def _data_options(e: dict, where: _Where, f: str, i: int) -> dict:
    """The optional numbers, flag and rig names of a data entry (only those given, so a
    spec without them keeps its fit keys), their types checked."""
    out: dict[str, Any] = {}
    for key in _DATA_NUMBERS:
        if key in e:
            v = e[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise where.error(f"expected a number > 0, got {v!r:.80}", f"{f}.{key}", "data", i)
            if not math.isfinite(v):
                raise where.error(f"expected a finite number, got {v!r}", f"{f}.{key}", "data", i)
            out[key] = float(v)
    if "mirror" in e:
        if not isinstance(e["mirror"], bool):
            raise where.error(
                f"expected true or false, got {e['mirror']!r:.80}", f"{f}.mirror", "data", i
            )
        out["mirror"] = e["mirror"]
    for key in _DATA_NAMES:
        if key in e:
            if not (isinstance(e[key], str) and e[key]):
                raise where.error(f"expected a name, got {e[key]!r:.80}", f"{f}.{key}", "data", i)
            out[key] = e[key]
    return out


def _data_files(e: dict, base: Path, where: _Where, f: str, i: int, source: str) -> dict:
    """The files of a file source, resolved (``bvh``: relative to the spec's folder; ASF /
    AMC: else to ``$JAXLRL_CMU_DIR``)."""
    keys = ("bvh",) if source == "bvh" else ("asf", "amc")
    for key in keys:
        if key not in e:
            raise where.error(f"source {source!r} needs '{key}'", f"{f}.{key}", "data", i)
    out: dict[str, Any] = {}
    if "asf" in keys:
        out["asf"] = _resolve_file(e["asf"], base, where, f"{f}.asf", "data", i, cmu=True)
    for key in ("amc", "bvh"):
        if key not in keys:
            continue
        files = e[key] if isinstance(e[key], list) else [e[key]]
        if not files:
            raise where.error(f"expected at least one {key.upper()} file", f"{f}.{key}", "data", i)
        out[key] = [
            _resolve_file(a, base, where, f"{f}.{key}[{j}]", "data", i, cmu=key == "amc")
            for j, a in enumerate(files)
        ]
    return out


def _data_entry(e: dict, base: Path, where: _Where, f: str, i: int) -> dict:
    source = e.get("source", "embedded")
    if source not in _DATA_KEYS:
        raise where.error(
            f"expected source 'embedded', 'cmu', 'asf_amc' or 'bvh', got {source!r:.80}",
            f"{f}.source",
            "data",
            i,
        )
    unknown = set(e) - _DATA_KEYS[source]
    if unknown:
        raise where.error(
            f"unknown key(s) {sorted(unknown)} for source {source!r}; expected some of "
            f"{sorted(_DATA_KEYS[source])}",
            f,
            "data",
            i,
        )
    out = {"name": e["name"], "source": source}
    if source == "embedded":
        out["seed"] = _int(e.get("seed", 0), where, f"{f}.seed", "data", i)
        out["variations"] = _int(
            e.get("variations", 10), where, f"{f}.variations", "data", i, low=1
        )
        out["frames"] = _int(e.get("frames", 40), where, f"{f}.frames", "data", i, low=4)
        return {**out, **_data_options(e, where, f, i)}
    return {**out, **_data_files(e, base, where, f, i, source), **_data_options(e, where, f, i)}


def _vec(value, where, field, axis, index) -> list[float]:
    ok = isinstance(value, list) and len(value) == 3
    ok = ok and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    if not ok or not all(math.isfinite(v) for v in value):
        raise where.error(
            f"expected [x, y, z] (3 finite numbers), got {value!r:.80}", field, axis, index
        )
    return [float(v) for v in value]


def _reachable_sample(s: dict, where: _Where, f: str, i: int) -> dict:
    """A ``sample`` table without ``min`` / ``max``: ``n`` boxes around effector positions of
    confident states the plan's move graph reaches (:func:`jaxlrl.pipeline.sample_tasks`,
    drawn on the cell's own fit and grid)."""
    if "n" not in s:
        raise where.error("missing 'n'", f"{f}.sample.n", "tasks", i)
    size = _vec(s.get("size", list(SAMPLE_SIZE)), where, f"{f}.sample.size", "tasks", i)
    if any(v <= 0 for v in size):
        raise where.error("expected sizes > 0", f"{f}.sample.size", "tasks", i)
    frac = s.get("obstacles", SAMPLE_OBSTACLES)
    ok = isinstance(frac, (int, float)) and not isinstance(frac, bool)
    if not (ok and 0.0 <= frac <= 1.0):
        raise where.error(
            f"expected the fraction of tasks with an obstacle, in [0, 1], got {frac!r:.80}",
            f"{f}.sample.obstacles",
            "tasks",
            i,
        )
    return {
        "reachable": True,
        "n": _int(s["n"], where, f"{f}.sample.n", "tasks", i, low=1),
        "seed": _int(s.get("seed", 0), where, f"{f}.sample.seed", "tasks", i),
        "size": size,
        "obstacles": float(frac),
    }


def _sample_entry(s, where: _Where, f: str, i: int) -> dict:
    """The ``sample = {...}`` table of a tasks entry, checked."""
    if not isinstance(s, dict):
        raise where.error(f"expected a table, got {s!r:.80}", f"{f}.sample", "tasks", i)
    mode = "box" if "min" in s or "max" in s else "reachable"
    unknown = set(s) - _SAMPLE_KEYS[mode]
    if unknown:
        raise where.error(
            f"unknown key(s) {sorted(unknown)} for {mode} samples; expected some of "
            f"{sorted(_SAMPLE_KEYS[mode])}",
            f"{f}.sample",
            "tasks",
            i,
        )
    if mode == "reachable":
        return _reachable_sample(s, where, f, i)
    for key in ("n", "min", "max", "size"):
        if key not in s:
            raise where.error(f"missing '{key}'", f"{f}.sample.{key}", "tasks", i)
    lo = _vec(s["min"], where, f"{f}.sample.min", "tasks", i)
    hi = _vec(s["max"], where, f"{f}.sample.max", "tasks", i)
    size = _vec(s["size"], where, f"{f}.sample.size", "tasks", i)
    if any(a > b for a, b in zip(lo, hi)) or any(v <= 0 for v in size):
        raise where.error(
            "expected min <= max on every axis and sizes > 0", f"{f}.sample", "tasks", i
        )
    return {
        "n": _int(s["n"], where, f"{f}.sample.n", "tasks", i, low=1),
        "seed": _int(s.get("seed", 0), where, f"{f}.sample.seed", "tasks", i),
        "min": lo,
        "max": hi,
        "size": size,
    }


def _tasks_entry(e: dict, base: Path, where: _Where, f: str, i: int) -> dict:
    unknown = set(e) - _TASKS_KEYS
    if unknown:
        raise where.error(
            f"unknown key(s) {sorted(unknown)}; expected some of {sorted(_TASKS_KEYS)}",
            f,
            "tasks",
            i,
        )
    kinds = [k for k in ("file", "paper", "sample") if k in e]
    if kinds == ["paper", "sample"]:  # the paper's four boxes, then the sampled ones
        kinds = ["sample"]
        if e["paper"] is not True:
            raise where.error(
                f"expected paper = true, got {e['paper']!r:.80}", f"{f}.paper", "tasks", i
            )
        out_paper = True
    elif len(kinds) > 1:
        raise where.error(
            f"give one of 'file', 'paper', 'sample' (or 'paper' with 'sample'), not {kinds}",
            f,
            "tasks",
            i,
        )
    else:
        out_paper = False
    out: dict[str, Any] = {"name": e["name"]}
    if "seeds" in e:
        out["seeds"] = _int(e["seeds"], where, f"{f}.seeds", "tasks", i, low=1)
    out["slices"] = _int(e.get("slices", 1), where, f"{f}.slices", "tasks", i, low=1)
    kind = kinds[0] if kinds else "paper"
    if kind == "file":
        out["file"] = _resolve_file(e["file"], base, where, f"{f}.file", "tasks", i)
        out["file_hash"] = _file_hash(Path(out["file"]))
    elif kind == "paper":
        if e.get("paper", True) is not True:
            raise where.error(
                f"expected paper = true, got {e['paper']!r:.80}", f"{f}.paper", "tasks", i
            )
        out["paper"] = True
    else:
        out["sample"] = _sample_entry(e["sample"], where, f, i)
        if out_paper:
            out["paper"] = True
    n = out["sample"]["n"] + 4 * out_paper if kind == "sample" else None
    if n is not None and out["slices"] > n:
        raise where.error(f"{out['slices']} slices but only {n} tasks", f"{f}.slices", "tasks", i)
    return out


def _grid_entry(e: dict, where: _Where, f: str, i: int) -> dict:
    unknown = set(e) - _GRID_KEYS
    if unknown:
        raise where.error(
            f"unknown key(s) {sorted(unknown)}; expected some of {sorted(_GRID_KEYS)}", f, "grid", i
        )
    out: dict[str, Any] = {"name": e["name"]}
    if "shape" in e:
        s = e["shape"]
        if not (
            isinstance(s, list)
            and len(s) == 2
            and all(isinstance(n, int) and not isinstance(n, bool) and n >= 2 for n in s)
        ):
            raise where.error(
                f"expected [nx, ny], two integers >= 2, got {s!r:.80}", f"{f}.shape", "grid", i
            )
        out["shape"] = [int(n) for n in s]
    if "max_move_step" in e:
        m = e["max_move_step"]
        if isinstance(m, str) and m.lower() in ("none", "off"):
            out["max_move_step"] = None
        elif isinstance(m, (int, float)) and not isinstance(m, bool) and math.isfinite(m) and m > 0:
            out["max_move_step"] = float(m)
        else:
            raise where.error(
                f'expected a number > 0 (frame steps) or "none", got {m!r:.80}',
                f"{f}.max_move_step",
                "grid",
                i,
            )
    if "move_limit_rule" in e:
        if e["move_limit_rule"] not in ("connected", "fixed"):
            raise where.error(
                f"expected 'connected' or 'fixed', got {e['move_limit_rule']!r:.80}",
                f"{f}.move_limit_rule",
                "grid",
                i,
            )
        out["move_limit_rule"] = e["move_limit_rule"]
    if "solver" in e:
        if e["solver"] not in ("sarsa", "dp"):
            raise where.error(
                f"expected 'sarsa' or 'dp', got {e['solver']!r:.80}", f"{f}.solver", "grid", i
            )
        out["solver"] = e["solver"]
    return out


def _axis(data: dict, axis: str, base: Path, where: _Where) -> list[dict]:
    raw = data.get(axis, [{}])
    if isinstance(raw, dict):
        raw = [raw]
    if not isinstance(raw, list) or not raw:
        raise where.error(f"expected [[{axis}]] tables, got {raw!r:.80}", axis, axis)
    entries, names = [], set()
    for i, e in enumerate(raw):
        f = f"{axis}[{i}]"
        if not isinstance(e, dict):
            raise where.error(f"expected a table, got {e!r:.80}", f, axis, i)
        e = dict(e)
        e["name"] = _name(e.get("name", f"{axis}{i}"), where, f"{f}.name", axis, i)
        if e["name"] in names:
            raise where.error(f"duplicate {axis} name {e['name']!r}", f"{f}.name", axis, i)
        names.add(e["name"])
        if axis == "data":
            e = _data_entry(e, base, where, f, i)
        elif axis == "model":
            kind = e.pop("kind", "gpdm")
            if not isinstance(kind, str):
                raise where.error(f"expected a model kind, got {kind!r:.80}", f"{f}.kind", axis, i)
            e = {"name": e.pop("name"), "kind": kind, **_finite_values(e, where, f, axis, i)}
        elif axis == "tasks":
            e = _tasks_entry(e, base, where, f, i)
        elif axis == "grid":
            e = _grid_entry(e, where, f, i)
        else:  # learner / reward overrides
            e = {"name": e.pop("name"), **_finite_values(e, where, f, axis, i)}
        e["_index"] = i
        entries.append(e)
    return entries


def _data_key(d: dict) -> dict:
    """The data entry as it enters the fit's content hash: files by their content."""
    out = {k: v for k, v in d.items() if k not in ("name", "_index")}
    if "asf" in d:
        out["asf"] = _file_hash(Path(d["asf"]))
    for key in ("amc", "bvh"):
        if key in d:
            out[key] = [_file_hash(Path(a)) for a in d[key]]
    return out


def _strip(e: dict) -> dict:
    return {k: v for k, v in e.items() if k != "_index"}


def _combos(data: dict, axes: dict, where: _Where, combine: str) -> list[dict]:
    if combine == "product":
        if "cell" in data:
            raise where.error('[[cell]] tables need combine = "list"', "cell", "cell", 0)
        return [dict(zip(AXES, combo)) for combo in itertools.product(*(axes[a] for a in AXES))]
    raw = data.get("cell")
    if not isinstance(raw, list) or not raw:
        raise where.error('combine = "list" needs [[cell]] tables', "cell", "combine")
    out = []
    for i, c in enumerate(raw):
        f = f"cell[{i}]"
        if not isinstance(c, dict):
            raise where.error(f"expected a table, got {c!r:.80}", f, "cell", i)
        unknown = set(c) - set(AXES)
        if unknown:
            raise where.error(
                f"unknown key(s) {sorted(unknown)}; expected axis names {list(AXES)}", f, "cell", i
            )
        combo = {}
        for a in AXES:
            by_name = {e["name"]: e for e in axes[a]}
            name = c.get(a, axes[a][0]["name"])
            if name not in by_name:
                raise where.error(
                    f"no {a} entry named {name!r:.80}; expected one of {sorted(by_name)}",
                    f"{f}.{a}",
                    "cell",
                    i,
                )
            combo[a] = by_name[name]
        out.append(combo)
    return out


def _top(data: dict, where: _Where, file: str) -> tuple[str, str, int, int]:
    """The top-level keys: ``(name, combine, cpus_per_cell, max_retries)``, checked."""
    unknown = set(data) - _TOP_KEYS
    if unknown:
        key = sorted(unknown)[0]
        raise where.error(
            f"unknown key(s) {sorted(unknown)}; expected some of {sorted(_TOP_KEYS)}", key, key
        )
    name = data.get("name", Path(file).stem)
    if not isinstance(name, str):
        raise where.error(f"expected a string, got {name!r:.80}", "name", "name")
    combine = data.get("combine", "product")
    if combine not in ("product", "list"):
        raise where.error(
            f"expected 'product' or 'list', got {combine!r:.80}", "combine", "combine"
        )
    cpus = _int(data.get("cpus_per_cell", 1), where, "cpus_per_cell", "cpus_per_cell", low=1)
    retries = _int(data.get("max_retries", 3), where, "max_retries", "max_retries")
    return name, combine, cpus, retries


def _overrides(entry: dict) -> dict:
    """An axis entry's settings without its name."""
    return {k: v for k, v in _strip(entry).items() if k != "name"}


def _cells(combos: list[dict]) -> list[Cell]:
    """The cells of the combinations, each fit keyed by its data and fit settings (one
    :class:`FitJob` per key)."""
    fits: dict[str, FitJob] = {}
    cells = []
    for i, combo in enumerate(combos):
        d, m = _strip(combo["data"]), _strip(combo["model"])
        fkey = canonical_hash({"data": _data_key(combo["data"]), "model": _overrides(m)})
        fit = fits.setdefault(fkey, FitJob(fkey, d, m))
        settings = {a: _strip(combo[a]) for a in AXES}
        cells.append(
            Cell(
                id=f"{i:04d}-{canonical_hash(settings, 8)}",
                index=i,
                axes={a: combo[a]["name"] for a in AXES},
                fit=fit,
                tasks=_strip(combo["tasks"]),
                learner=_overrides(combo["learner"]),
                reward=_overrides(combo["reward"]),
                grid=_overrides(combo["grid"]),
            )
        )
    return cells


def parse_sweep_text(text: str, *, file: str, base: Path | None = None) -> SweepSpec:
    """Parses a spec's TOML text (``base``: the folder relative file names start from)."""
    where = _Where(file, text)
    base = Path(file).resolve().parent if base is None else Path(base)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        m = re.search(r"line (\d+)", str(err))
        raise JaxlrlError(
            f"invalid TOML: {err}", file=file, line=int(m.group(1)) if m else None
        ) from None
    name, combine, cpus, retries = _top(data, where, file)
    axes = {a: _axis(data, a, base, where) for a in AXES}
    combos = _combos(data, axes, where, combine)
    if len(combos) > MAX_CELLS:
        raise where.error(
            f"{len(combos)} cells, more than the limit of {MAX_CELLS}", "combine", "combine"
        )
    return SweepSpec(
        source=file,
        name=name,
        combine=combine,
        cpus_per_cell=cpus,
        max_retries=retries,
        axes={a: [_strip(e) for e in axes[a]] for a in AXES},
        cells=tuple(_cells(combos)),
        lines={a: list(where.headers.get(a, [])) for a in AXES},
    )


def load_sweep_spec(path: str | os.PathLike) -> SweepSpec:
    """Reads and parses a ``.toml`` sweep spec (paths in it are relative to its folder).

    Raises:
      JaxlrlError: a missing or unreadable file, invalid TOML, or a bad field (named with
        the line of its table or key).
    """
    path = Path(path)
    file = str(path)
    if path.suffix.lower() != ".toml":
        raise JaxlrlError(f"expected a .toml sweep spec, got suffix {path.suffix!r}", file=file)
    if not path.is_file():
        raise JaxlrlError("sweep spec not found", file=file)
    if path.stat().st_size > MAX_SPEC_BYTES:
        raise JaxlrlError(f"sweep spec larger than {MAX_SPEC_BYTES} bytes", file=file)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as err:
        raise JaxlrlError(f"cannot read the sweep spec: {err}", file=file) from None
    return parse_sweep_text(text, file=file, base=path.resolve().parent)
