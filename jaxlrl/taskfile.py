"""Task files (TOML or JSON): targets, obstacles, effector, start state, learner settings, seeds.

Format (TOML shown; JSON has the same structure)::

    seeds = 32                       # learners per task (optional)
    effector = "left_fist"           # default for every task (optional)
    start = "guard"                  # "guard" | grid state index | [x, y] latent point
    offset = [0.0, 0.0, 0.0]         # added to every box (body frame, data units), stated in outputs

    [learner]                        # any LearnerConfig field (optional)
    episodes = 300

    [reward]                         # any RewardConfig field (optional)
    variance_weight = 1.0

    [[task]]
    name = "a"
    target = { min = [-2, 12, 18], max = [2, 15, 23] }
    obstacles = [ { min = [-2, 12, 18], max = [0, 15, 23] } ]

Every field is validated here with a :class:`JaxlrlError` naming the file and the field
(``task[2].target.min``) and what was expected, before anything is traced.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import tomllib
from pathlib import Path
from typing import Any

from jaxlrl.errors import JaxlrlError
from jaxlrl.textio import read_text

__all__ = ["BoxSpec", "TaskSpec", "TaskFile", "load_task_file", "parse_task_dict", "EFFECTOR_NAMES"]

EFFECTOR_NAMES = ("left_fist", "right_fist")
_TOP_KEYS = {"seeds", "effector", "start", "offset", "learner", "reward", "task", "tasks"}
_TASK_KEYS = {"name", "target", "obstacles", "effector", "start"}


@dataclasses.dataclass(frozen=True)
class BoxSpec:
    """An axis-aligned box in the body frame (data units): ``lo`` / ``hi`` corners."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def shifted(self, offset) -> "BoxSpec":
        return BoxSpec(tuple(a + o for a, o in zip(self.lo, offset)),
                       tuple(a + o for a, o in zip(self.hi, offset)))

    def to_dict(self) -> dict:
        return {"min": list(self.lo), "max": list(self.hi)}


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    """One planning task as read from a file (before compiling onto a grid)."""

    name: str
    target: BoxSpec
    obstacles: tuple[BoxSpec, ...] = ()
    effector: str = "left_fist"
    start: str | int | tuple[float, ...] = "guard"

    def to_dict(self) -> dict:
        start = list(self.start) if isinstance(self.start, tuple) else self.start
        return {"name": self.name, "target": self.target.to_dict(),
                "obstacles": [b.to_dict() for b in self.obstacles],
                "effector": self.effector, "start": start}


@dataclasses.dataclass(frozen=True)
class TaskFile:
    """A parsed task file."""

    tasks: tuple[TaskSpec, ...]
    seeds: int | None = None
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    learner: dict = dataclasses.field(default_factory=dict)
    reward: dict = dataclasses.field(default_factory=dict)
    source: str | None = None

    def to_dict(self) -> dict:
        return {"seeds": self.seeds, "offset": list(self.offset), "learner": dict(self.learner),
                "reward": dict(self.reward), "task": [t.to_dict() for t in self.tasks]}


def _err(msg: str, file: str | None, field: str) -> JaxlrlError:
    return JaxlrlError(msg, file=file, field=field)


def _number(value: Any, file, field) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _err(f"expected a number, got {value!r}", file, field)
    value = float(value)
    if not math.isfinite(value):
        raise _err(f"expected a finite number, got {value!r}", file, field)
    return value


def _vec3(value: Any, file, field) -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise _err(f"expected a list of 3 numbers [x, y, z], got {value!r}", file, field)
    return tuple(_number(v, file, f"{field}[{i}]") for i, v in enumerate(value))


def _box(value: Any, file, field) -> BoxSpec:
    if not isinstance(value, dict):
        raise _err(f"expected a table {{min = [x, y, z], max = [x, y, z]}}, got {value!r}",
                   file, field)
    unknown = set(value) - {"min", "max"}
    if unknown:
        raise _err(f"unknown key(s) {sorted(unknown)}; expected 'min' and 'max'", file, field)
    for key in ("min", "max"):
        if key not in value:
            raise _err(f"missing '{key}' corner", file, field)
    lo = _vec3(value["min"], file, f"{field}.min")
    hi = _vec3(value["max"], file, f"{field}.max")
    for i, axis in enumerate("xyz"):
        if lo[i] > hi[i]:
            raise _err(f"min.{axis} = {lo[i]} is greater than max.{axis} = {hi[i]}; expected "
                       "min <= max on every axis", file, field)
    return BoxSpec(lo, hi)


def _start(value: Any, file, field):
    if isinstance(value, str):
        if value != "guard":
            raise _err(f"expected \"guard\", a grid state index or a latent point [x, y]; "
                       f"got {value!r}", file, field)
        return value
    if isinstance(value, bool):
        raise _err(f"expected a grid state index or a latent point, got {value!r}", file, field)
    if isinstance(value, int):
        if value < 0:
            raise _err(f"grid state index must be >= 0, got {value}", file, field)
        return value
    if isinstance(value, (list, tuple)) and len(value) in (2, 3):
        return tuple(_number(v, file, f"{field}[{i}]") for i, v in enumerate(value))
    raise _err(f"expected \"guard\", a grid state index or a latent point [x, y]; got {value!r}",
               file, field)


def _effector(value: Any, file, field) -> str:
    if value not in EFFECTOR_NAMES:
        raise _err(f"expected one of {list(EFFECTOR_NAMES)}, got {value!r}", file, field)
    return value


def _settings(value: Any, file, field) -> dict:
    if not isinstance(value, dict):
        raise _err(f"expected a table of settings, got {value!r}", file, field)
    for key, v in value.items():
        if isinstance(v, float) and not math.isfinite(v):
            raise _err(f"expected a finite number, got {v!r}", file, f"{field}.{key}")
    return dict(value)


def parse_task_dict(data: Any, *, file: str | None = None) -> TaskFile:
    """Validates a decoded task file (``dict``) and returns a :class:`TaskFile`."""
    if not isinstance(data, dict):
        raise _err("expected a table at the top level", file, "<root>")
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise _err(f"unknown key(s) {sorted(unknown)}; expected some of {sorted(_TOP_KEYS)}",
                   file, "<root>")
    if "task" in data and "tasks" in data:
        raise _err("give either 'task' or 'tasks', not both", file, "tasks")
    raw_tasks = data.get("task", data.get("tasks"))
    key = "task" if "task" in data else "tasks"
    if not isinstance(raw_tasks, list) or not raw_tasks:
        raise _err("expected a non-empty list of tasks ([[task]] tables)", file, key)
    seeds = data.get("seeds")
    if seeds is not None and (isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1):
        raise _err(f"expected a positive integer, got {seeds!r}", file, "seeds")
    effector = _effector(data.get("effector", "left_fist"), file, "effector")
    start = _start(data.get("start", "guard"), file, "start")
    offset = _vec3(data.get("offset", [0.0, 0.0, 0.0]), file, "offset")
    tasks, names = [], set()
    for i, t in enumerate(raw_tasks):
        f = f"{key}[{i}]"
        if not isinstance(t, dict):
            raise _err(f"expected a table, got {t!r}", file, f)
        unknown = set(t) - _TASK_KEYS
        if unknown:
            raise _err(f"unknown key(s) {sorted(unknown)}; expected some of {sorted(_TASK_KEYS)}",
                       file, f)
        name = t.get("name", f"task{i}")
        if not isinstance(name, str) or not name or not name.replace("-", "_").replace(".", "_").isidentifier():
            raise _err(f"expected a short name of letters, digits, '_', '-', got {name!r}",
                       file, f"{f}.name")
        if name in names:
            raise _err(f"duplicate task name {name!r}", file, f"{f}.name")
        names.add(name)
        if "target" not in t:
            raise _err("missing 'target' box", file, f"{f}.target")
        target = _box(t["target"], file, f"{f}.target").shifted(offset)
        obstacles_raw = t.get("obstacles", [])
        if not isinstance(obstacles_raw, list):
            raise _err(f"expected a list of boxes, got {obstacles_raw!r}", file, f"{f}.obstacles")
        obstacles = tuple(_box(b, file, f"{f}.obstacles[{j}]").shifted(offset)
                          for j, b in enumerate(obstacles_raw))
        tasks.append(TaskSpec(
            name=name, target=target, obstacles=obstacles,
            effector=_effector(t.get("effector", effector), file, f"{f}.effector"),
            start=_start(t.get("start", start), file, f"{f}.start"),
        ))
    return TaskFile(
        tasks=tuple(tasks), seeds=seeds, offset=offset,
        learner=_settings(data.get("learner", {}), file, "learner"),
        reward=_settings(data.get("reward", {}), file, "reward"),
        source=file,
    )


def load_task_file(path: str | os.PathLike) -> TaskFile:
    """Reads and validates a ``.toml`` or ``.json`` task file."""
    path = Path(path)
    file = str(path)
    text = read_text(path, "task file")
    suffix = path.suffix.lower()
    if suffix == ".toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            line = getattr(err, "lineno", None)
            if line is None:
                m = re.search(r"line (\d+)", str(err))
                line = int(m.group(1)) if m else None
            raise JaxlrlError(f"invalid TOML: {err}", file=file, line=line) from None
    elif suffix == ".json":
        try:
            data = json.loads(text, parse_constant=lambda c: float(c))
        except json.JSONDecodeError as err:
            raise JaxlrlError(f"invalid JSON: {err.msg}", file=file, line=err.lineno) from None
    else:
        raise JaxlrlError(f"expected a .toml or .json task file, got suffix {suffix!r}", file=file)
    return parse_task_dict(data, file=file)
