"""Task files (TOML or JSON): targets, obstacles, effector, start state, learner settings, seeds.

Format (TOML shown; JSON has the same structure)::

    seeds = 32                       # learners per task (optional)
    effector = "left_fist"           # default for every task (optional)
    start = "guard"                  # "guard" | grid state index | [x, y] latent point
    frame = "root"                   # box origin: "root" (pelvis, default) | "ground"
    units = "inch"                   # box units: "inch" (default) | "cm" | "m" | "data"
    offset = [0.0, 0.0, 0.0]         # added to every box (in the file's frame and units)

    [learner]                        # any LearnerConfig field (optional)
    episodes = 300

    [reward]                         # any RewardConfig field (optional)
    variance_weight = 1.0

    [data]                           # the motion data to fit and plan on (optional)
    kind = "bvh"                     # "embedded" | "asf_amc" | "bvh"
    bvh = ["take.bvh"]               # relative paths: from the task file's folder
    units = "cm"                     # any jaxlrl.motion.DataSource field

    [[task]]
    name = "a"
    target = { min = [-2, 12, 18], max = [2, 15, 23] }
    obstacles = [ { min = [-2, 12, 18], max = [0, 15, 23] } ]

A ``[data]`` table is a :class:`jaxlrl.motion.DataSource` (:attr:`TaskFile.data`):
``jaxlrl plan --tasks FILE`` without ``--model`` fits the run's latent model on it first
(:func:`jaxlrl.pipeline.config.plan_config` states the precedence).

Boxes are read in the file's ``frame`` and ``units`` (:mod:`jaxlrl.pipeline.coords`; the
default, inches from the pelvis with y up and +z the facing direction, is the reading under
which the paper's boxes fall on the captured and synthesised punches — README, "The paper's
coordinates"); ``frame = "ground"``, ``units = "data"`` is the data's own frame.

Every field is validated here with a :class:`JaxlrlError` naming the file and the field
(``task[2].target.min``) and what was expected, before anything is traced. Tasks parse
straight into :class:`jaxlrl.rl.Task` / :class:`jaxlrl.rl.Box` (``min``/``max`` in files are
``lo``/``hi`` in Python); the start of each task (``"guard"``, a state index or a latent point)
is kept beside it in :attr:`TaskFile.starts`.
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
from jaxlrl.motion import DataSource
from jaxlrl.pipeline.coords import FRAMES, PAPER_READING, UNITS, Reading
from jaxlrl.rl import EFFECTOR_NAMES, Box, Task, vec3
from jaxlrl.textio import read_text

__all__ = [
    "MAX_NAME_LEN",
    "MAX_NESTING",
    "MAX_OBSTACLES",
    "MAX_TASK_FILE_BYTES",
    "Start",
    "TaskFile",
    "box_dict",
    "load_task_file",
    "nesting_depth",
    "parse_task_dict",
    "task_dict",
]

#: Largest task file read (bytes), checked before reading it.
MAX_TASK_FILE_BYTES = 1 << 20
#: Deepest nesting of arrays, tables and dotted keys, checked before parsing (a valid file
#: needs 4: a task's obstacles list, a box, a corner).
MAX_NESTING = 16
#: Longest task name (ASCII letters, digits, ``_``, ``-``, ``.``; it names export files).
MAX_NAME_LEN = 64
#: Most obstacle boxes per task.
MAX_OBSTACLES = 1000

#: A task's start: ``"guard"`` (the dataset's guard frame), a grid state index, or a latent
#: point (2 or 3 numbers; the first ``Q`` are used).
Start = str | int | tuple[float, ...]

_TOP_KEYS = frozenset(
    {
        "seeds",
        "effector",
        "start",
        "frame",
        "units",
        "offset",
        "learner",
        "reward",
        "data",
        "task",
        "tasks",
    }
)
_TASK_KEYS = frozenset({"name", "target", "obstacles", "effector", "start"})


def box_dict(box: Box) -> dict:
    """A box as the task file writes it: ``{"min": [x, y, z], "max": [x, y, z]}``."""
    return {"min": list(box.lo), "max": list(box.hi)}


def task_dict(task: Task, start: Start) -> dict:
    """A task (and its start) as the task file writes it (``min``/``max`` boxes)."""
    return {
        "name": task.name,
        "target": box_dict(task.target),
        "obstacles": [box_dict(b) for b in task.obstacles],
        "effector": task.effector,
        "start": list(start) if isinstance(start, tuple) else start,
    }


def _shifted(box: Box, offset) -> Box:
    return Box(
        tuple(a + o for a, o in zip(box.lo, offset)), tuple(a + o for a, o in zip(box.hi, offset))
    )


@dataclasses.dataclass(frozen=True)
class TaskFile:
    """A parsed task file.

    Attributes:
      tasks: the tasks, boxes already shifted by ``offset`` (``rl.Task.start`` holds the
        state index when the file gives one, else ``None``).
      starts: each task's start as written (``"guard"``, a state index or a latent point).
      seeds: learners per task (``None``: the run config's).
      offset: shift applied to every box (in the reading's units), stated in outputs.
      reading: the boxes' origin and units (:class:`jaxlrl.pipeline.coords.Reading`).
      learner: overrides of :class:`jaxlrl.rl.LearnerConfig` fields.
      reward: overrides of :class:`jaxlrl.rl.RewardConfig` fields.
      source: the file name (for messages).
      data: the ``[data]`` table's :class:`~jaxlrl.motion.DataSource` (``None``: none).
    """

    tasks: tuple[Task, ...]
    starts: tuple[Start, ...] = ()
    seeds: int | None = None
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    reading: Reading = PAPER_READING
    learner: dict = dataclasses.field(default_factory=dict)
    reward: dict = dataclasses.field(default_factory=dict)
    source: str | None = None
    data: DataSource | None = None

    def __post_init__(self):
        if not self.starts:
            object.__setattr__(
                self,
                "starts",
                tuple("guard" if t.start is None else int(t.start) for t in self.tasks),
            )
        if len(self.starts) != len(self.tasks):
            raise JaxlrlError(
                f"expected one start per task ({len(self.tasks)}), got {len(self.starts)}",
                file=self.source,
                field="start",
            )

    def to_dict(self) -> dict:
        """The file's content as a dict (boxes already shifted; ``offset`` is only stated:
        reset it to zero before parsing the dict again; ``data`` only when the file has it)."""
        out = {
            "seeds": self.seeds,
            **self.reading.to_dict(),
            "offset": list(self.offset),
            "learner": dict(self.learner),
            "reward": dict(self.reward),
            "task": [task_dict(t, s) for t, s in zip(self.tasks, self.starts)],
        }
        if self.data is not None:
            out["data"] = self.data.to_dict()
        return out

    def with_seeds(self, seeds: int | None) -> TaskFile:
        """The same file with ``seeds`` replaced."""
        return dataclasses.replace(self, seeds=seeds)


def _err(msg: str, file: str | None, field: str) -> JaxlrlError:
    return JaxlrlError(msg, file=file, field=field)


def _number(value: Any, file, field) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _err(f"expected a number, got {value!r}", file, field)
    value = float(value)
    if not math.isfinite(value):
        raise _err(f"expected a finite number, got {value!r}", file, field)
    return value


def _box(value: Any, file, field) -> Box:
    if not isinstance(value, dict):
        raise _err(
            f"expected a table {{min = [x, y, z], max = [x, y, z]}}, got {value!r}", file, field
        )
    unknown = set(value) - {"min", "max"}
    if unknown:
        raise _err(f"unknown key(s) {sorted(unknown)}; expected 'min' and 'max'", file, field)
    for key in ("min", "max"):
        if key not in value:
            raise _err(f"missing '{key}' corner", file, field)
    lo = vec3(value["min"], f"{field}.min", file=file)
    hi = vec3(value["max"], f"{field}.max", file=file)
    for i, axis in enumerate("xyz"):
        if lo[i] > hi[i]:
            raise _err(
                f"min.{axis} = {lo[i]} is greater than max.{axis} = {hi[i]}; expected "
                "min <= max on every axis",
                file,
                field,
            )
    return Box(lo, hi)


def _start(value: Any, file, field):
    if isinstance(value, str):
        if value != "guard":
            raise _err(
                f'expected "guard", a grid state index or a latent point [x, y]; got {value!r}',
                file,
                field,
            )
        return value
    if isinstance(value, bool):
        raise _err(f"expected a grid state index or a latent point, got {value!r}", file, field)
    if isinstance(value, int):
        if value < 0:
            raise _err(f"grid state index must be >= 0, got {value}", file, field)
        return value
    if isinstance(value, (list, tuple)) and len(value) in (2, 3):
        return tuple(_number(v, file, f"{field}[{i}]") for i, v in enumerate(value))
    raise _err(
        f'expected "guard", a grid state index or a latent point [x, y]; got {value!r}', file, field
    )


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


def _reading(data: dict, file) -> Reading:
    """The file's ``frame`` and ``units`` (defaults: the paper's reading)."""
    frame = data.get("frame", PAPER_READING.frame)
    units = data.get("units", PAPER_READING.units)
    for key, value, options in (("frame", frame, FRAMES), ("units", units, UNITS)):
        if value not in options:
            raise _err(f"expected one of {list(options)}, got {value!r}", file, key)
    return Reading(frame, units)


def _task_list(data: dict, file) -> tuple[str, list]:
    """The ``task`` (or ``tasks``) list and its key."""
    if "task" in data and "tasks" in data:
        raise _err("give either 'task' or 'tasks', not both", file, "tasks")
    key = "task" if "task" in data else "tasks"
    raw = data.get(key)
    if not isinstance(raw, list) or not raw:
        raise _err("expected a non-empty list of tasks ([[task]] tables)", file, key)
    return key, raw


def _name(value: Any, file, field: str) -> str:
    if (
        not isinstance(value, str)
        or not value
        or len(value) > MAX_NAME_LEN
        or not value.isascii()
        or not value.replace("-", "_").replace(".", "_").isidentifier()
    ):
        raise _err(
            f"expected a name of at most {MAX_NAME_LEN} ASCII letters, digits, '_', '-', "
            f"'.' (not starting with a digit), got {value!r:.100}",
            file,
            field,
        )
    return value


def _obstacles(value: Any, offset, file, field: str) -> tuple[Box, ...]:
    if not isinstance(value, list):
        raise _err(f"expected a list of boxes, got {value!r}", file, field)
    if len(value) > MAX_OBSTACLES:
        raise _err(
            f"{len(value)} obstacles, more than the limit of {MAX_OBSTACLES} per task",
            file,
            field,
        )
    return tuple(_shifted(_box(b, file, f"{field}[{j}]"), offset) for j, b in enumerate(value))


def _task(t: Any, i: int, key: str, defaults: dict, file) -> tuple[Task, Start]:
    """One ``[[task]]`` table: the task (boxes shifted by the file's offset) and its start."""
    f = f"{key}[{i}]"
    if not isinstance(t, dict):
        raise _err(f"expected a table, got {t!r}", file, f)
    unknown = set(t) - _TASK_KEYS
    if unknown:
        raise _err(
            f"unknown key(s) {sorted(unknown)}; expected some of {sorted(_TASK_KEYS)}", file, f
        )
    name = _name(t.get("name", f"task{i}"), file, f"{f}.name")
    if "target" not in t:
        raise _err("missing 'target' box", file, f"{f}.target")
    offset = defaults["offset"]
    start = _start(t.get("start", defaults["start"]), file, f"{f}.start")
    task = Task(
        name=name,
        target=_shifted(_box(t["target"], file, f"{f}.target"), offset),
        obstacles=_obstacles(t.get("obstacles", []), offset, file, f"{f}.obstacles"),
        effector=_effector(t.get("effector", defaults["effector"]), file, f"{f}.effector"),
        start=start if isinstance(start, int) else None,
    )
    return task, start


def _data(value: Any, file, base: str | os.PathLike | None) -> DataSource | None:
    """The ``[data]`` table as a :class:`~jaxlrl.motion.DataSource`; relative file names are
    read from ``base`` (the task file's folder)."""
    if value is None:
        return None
    if not isinstance(value, dict):
        raise _err(f"expected a table of data settings, got {value!r:.80}", file, "data")
    value = dict(value)
    if base is not None:
        for key in ("asf", "amc", "bvh"):
            v = value.get(key)
            if isinstance(v, str):
                value[key] = str(Path(base) / v)
            elif isinstance(v, list) and all(isinstance(p, str) for p in v):
                value[key] = [str(Path(base) / p) for p in v]
    return DataSource.from_dict(value, file=file)


def _seeds(value: Any, file) -> int | None:
    if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
        raise _err(f"expected a positive integer, got {value!r}", file, "seeds")
    return value


def parse_task_dict(
    data: Any, *, file: str | None = None, base: str | os.PathLike | None = None
) -> TaskFile:
    """Validates a decoded task file (``dict``) and returns a :class:`TaskFile`.

    Args:
      data: the decoded file.
      file: its name (for messages).
      base: the folder relative file names of a ``[data]`` table are read from (``None``:
        as written).
    """
    if not isinstance(data, dict):
        raise _err("expected a table at the top level", file, "<root>")
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise _err(
            f"unknown key(s) {sorted(unknown)}; expected some of {sorted(_TOP_KEYS)}",
            file,
            "<root>",
        )
    key, raw_tasks = _task_list(data, file)
    seeds = _seeds(data.get("seeds"), file)
    defaults = {
        "effector": _effector(data.get("effector", "left_fist"), file, "effector"),
        "start": _start(data.get("start", "guard"), file, "start"),
        "offset": vec3(data.get("offset", [0.0, 0.0, 0.0]), "offset", file=file),
    }
    reading = _reading(data, file)
    tasks, starts, names = [], [], set()
    for i, t in enumerate(raw_tasks):
        task, start = _task(t, i, key, defaults, file)
        if task.name in names:
            raise _err(f"duplicate task name {task.name!r}", file, f"{key}[{i}].name")
        names.add(task.name)
        tasks.append(task)
        starts.append(start)
    return TaskFile(
        tasks=tuple(tasks),
        starts=tuple(starts),
        seeds=seeds,
        offset=defaults["offset"],
        reading=reading,
        learner=_settings(data.get("learner", {}), file, "learner"),
        reward=_settings(data.get("reward", {}), file, "reward"),
        source=file,
        data=_data(data.get("data"), file, base),
    )


def _skip(text: str, i: int, toml: bool) -> int | None:
    """The index past a string or a TOML comment starting at ``text[i]`` (``None``: neither
    starts there)."""
    c = text[i]
    if toml and c == "#":
        j = text.find("\n", i)
        return len(text) if j < 0 else j
    if not (c == '"' or (toml and c == "'")):
        return None
    quote = c * 3 if toml and text.startswith(c * 3, i) else c
    i += len(quote)
    while i < len(text):
        if text[i] == "\\" and quote in ('"', '"""'):
            i += 2
        elif text.startswith(quote, i):
            return i + len(quote)
        else:
            i += 1
    return i


def nesting_depth(text: str, *, toml: bool) -> int:
    """Deepest nesting of ``[`` / ``{`` (plus, in TOML, the dots of a key or table header)
    outside strings and comments: a linear scan, no recursion, run before any parser."""
    depth = best = 0
    i, n = 0, len(text)
    key_dots = 0  # dots in the current TOML key / header (outside strings)
    in_key = True  # TOML: before the '=' of the line
    while i < n:
        past = _skip(text, i, toml)
        if past is not None:
            i = past
            continue
        c = text[i]
        if c in "[{":
            depth += 1
            in_key = in_key or depth == 1 or c == "{"  # a header, or an inline table's key
        elif c in "]}":
            depth = max(0, depth - 1)
        elif toml and c in ".=,":
            key_dots += c == "." and in_key
            in_key = (c != "=" and in_key) or (c == "," and depth > 0)
            key_dots = 0 if c == "," and depth else key_dots
        elif c == "\n":
            in_key, key_dots = depth == 0, 0 if depth == 0 else key_dots
        best = max(best, depth + key_dots)
        i += 1
    return best


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict:
    seen: dict = {}
    for key, value in pairs:
        if key in seen:
            raise ValueError(key)
        seen[key] = value
    return seen


def load_task_file(path: str | os.PathLike) -> TaskFile:
    """Reads and validates a ``.toml`` or ``.json`` task file.

    The file's size (:data:`MAX_TASK_FILE_BYTES`) and nesting depth (:data:`MAX_NESTING`) are
    checked before it is parsed; JSON objects with a duplicate key are refused (as TOML
    refuses them); a UTF-8 byte-order mark is accepted.
    """
    path = Path(path)
    file = str(path)
    suffix = path.suffix.lower()
    if suffix not in (".toml", ".json"):
        raise JaxlrlError(f"expected a .toml or .json task file, got suffix {suffix!r}", file=file)
    text = read_text(path, "task file", max_bytes=MAX_TASK_FILE_BYTES)
    depth = nesting_depth(text, toml=suffix == ".toml")
    if depth > MAX_NESTING:
        raise JaxlrlError(
            f"task file nests {depth} levels deep, more than the limit of {MAX_NESTING}", file=file
        )
    try:
        if suffix == ".toml":
            data = _load_toml(text, file)
        else:
            data = _load_json(text, file)
    except RecursionError:
        raise JaxlrlError("task file nests too deeply", file=file) from None
    return parse_task_dict(data, file=file, base=path.parent)


def _load_toml(text: str, file: str) -> Any:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        line = getattr(err, "lineno", None)
        if line is None:
            m = re.search(r"line (\d+)", str(err))
            line = int(m.group(1)) if m else None
        raise JaxlrlError(f"invalid TOML: {err}", file=file, line=line) from None


def _load_json(text: str, file: str) -> Any:
    try:
        return json.loads(text, parse_constant=lambda c: float(c), object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as err:
        raise JaxlrlError(f"invalid JSON: {err.msg}", file=file, line=err.lineno) from None
    except ValueError as err:  # _unique_keys
        raise JaxlrlError(
            f"invalid JSON: duplicate key {str(err)!r} (every key once, as in TOML)", file=file
        ) from None
