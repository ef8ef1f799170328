"""ASF (Acclaim skeleton file) parser.

Reads units, root order/axis/position/orientation, every bone (id, name, direction,
length, axis with its rotation order, dofs, limits) and the hierarchy. Any malformed input
raises :class:`jaxlrl.errors.JaxlrlError` naming the file, the line and what was expected.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from pathlib import Path
from typing import NamedTuple

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion.skeleton import Bone, Skeleton
from jaxlrl.textio import parse_number as _num
from jaxlrl.textio import read_text

_DOFS = ("tx", "ty", "tz", "rx", "ry", "rz")

#: Most bones a skeleton may have (ASF and BVH input): forward kinematics is compiled one
#: level of the bone tree at a time, so the limit bounds its compile time (CMU: 30 bones).
MAX_BONES = 256


def load_asf(path: str | os.PathLike) -> Skeleton:
    """Parse the ASF file at ``path``."""
    path = Path(path)
    text = read_text(path, "ASF file")
    return parse_asf(text, file=str(path))


def parse_asf(text: str, file: str = "<asf>") -> Skeleton:
    """Parse ASF ``text``; ``file`` names the source in error messages.

    Each section has its own reader: ``:units`` (:func:`_units_line`), ``:root``
    (:func:`_root_line`), ``:bonedata`` (:func:`_parse_bone`, one bone per ``begin``/``end``)
    and ``:hierarchy`` (:func:`_hierarchy_line`); other sections are skipped.
    """
    lines = text.splitlines()
    st = _Asf()
    i, section = 0, None
    while i < len(lines):
        t = _tokens(lines[i])
        ln = i + 1
        if not t:
            i += 1
            continue
        if t[0].startswith(":"):
            section = t[0][1:].lower()
            st.seen.add(section)
            if section == "name" and len(t) > 1:
                st.name = t[1]
        elif section == "bonedata":
            if t[0] != "begin":
                raise JaxlrlError(
                    f"expected 'begin' of a bone, got {t[0]!r}",
                    file=file,
                    line=ln,
                    field="bonedata",
                )
            i = _parse_bone(lines, i + 1, file, st.bones, st.bone_order)
            continue
        elif section == "hierarchy":
            section = _hierarchy_line(st, t, ln, file)
        elif section in _SECTION_LINE:
            _SECTION_LINE[section](st, t, ln, file)
        i += 1
    _check_complete(st, file, len(lines))
    return _skeleton(st)


@dataclasses.dataclass
class _Asf:
    """What :func:`parse_asf` has read so far (the defaults: what a file without the line
    means)."""

    name: str = "skeleton"
    length_unit: float = 1.0
    angle_unit: str = "deg"
    root_order: tuple[str, ...] = _DOFS
    root_axis: str = "XYZ"
    root_position: tuple[float, ...] = (0.0, 0.0, 0.0)
    root_orientation: tuple[float, ...] = (0.0, 0.0, 0.0)
    bones: dict[str, dict] = dataclasses.field(default_factory=dict)
    bone_order: list[str] = dataclasses.field(default_factory=list)
    parent_of: dict[str, str] = dataclasses.field(default_factory=dict)
    seen: set[str] = dataclasses.field(default_factory=set)


def _tokens(line: str) -> list[str]:
    return line.split("#", 1)[0].split()


def _units_line(st: _Asf, t: list[str], ln: int, file: str) -> None:
    """One line of ``:units`` (``length``, ``angle``; others, such as ``mass``, ignored)."""
    if t[0] == "length":
        if len(t) != 2:
            raise JaxlrlError("expected 'length <value>'", file=file, line=ln, field="units.length")
        st.length_unit = _num(t[1], file=file, line=ln, field="units.length")
        if st.length_unit <= 0:
            raise JaxlrlError(
                "expected a positive length unit", file=file, line=ln, field="units.length"
            )
    elif t[0] == "angle":
        if len(t) != 2 or t[1].lower() not in ("deg", "rad"):
            raise JaxlrlError(
                "expected 'angle deg' or 'angle rad'",
                file=file,
                line=ln,
                field="units.angle",
            )
        st.angle_unit = t[1].lower()


def _root_line(st: _Asf, t: list[str], ln: int, file: str) -> None:
    """One line of ``:root`` (``order``, ``axis``, ``position``, ``orientation``)."""
    key = t[0].lower()
    if key == "order":
        order = tuple(x.lower() for x in t[1:])
        if not order or any(x not in _DOFS[:6] for x in order) or len(set(order)) != len(order):
            raise JaxlrlError(
                f"expected root order of distinct TX TY TZ RX RY RZ, got {' '.join(t[1:])!r}",
                file=file,
                line=ln,
                field="root.order",
            )
        st.root_order = order
    elif key == "axis":
        if len(t) != 2 or sorted(t[1].upper()) != ["X", "Y", "Z"]:
            raise JaxlrlError(
                "expected 'axis' with a permutation of XYZ",
                file=file,
                line=ln,
                field="root.axis",
            )
        st.root_axis = t[1].upper()
    elif key in ("position", "orientation"):
        if len(t) != 4:
            raise JaxlrlError(
                f"expected 3 numbers after '{key}', got {len(t) - 1}",
                file=file,
                line=ln,
                field=f"root.{key}",
            )
        v = tuple(_num(x, file=file, line=ln, field=f"root.{key}") for x in t[1:])
        setattr(st, f"root_{key}", v)


_SECTION_LINE = {"units": _units_line, "root": _root_line}


def _hierarchy_line(st: _Asf, t: list[str], ln: int, file: str) -> str | None:
    """One line of ``:hierarchy`` (``parent child ...``); returns the section that goes on
    (``None`` after the closing ``end``)."""
    if t[0] == "begin":
        return "hierarchy"
    if t[0] == "end":
        st.seen.add("hierarchy_end")
        return None
    par = t[0]
    if par != "root" and par not in st.bones:
        raise JaxlrlError(
            f"hierarchy names unknown bone {par!r}; expected a bone defined in :bonedata",
            file=file,
            line=ln,
            field="hierarchy",
        )
    for child in t[1:]:
        if child not in st.bones:
            raise JaxlrlError(
                f"hierarchy names unknown bone {child!r}; expected a bone defined in :bonedata",
                file=file,
                line=ln,
                field="hierarchy",
            )
        if child in st.parent_of:
            raise JaxlrlError(
                f"bone {child!r} has two parents", file=file, line=ln, field="hierarchy"
            )
        st.parent_of[child] = par
    return "hierarchy"


def _check_complete(st: _Asf, file: str, n: int) -> None:
    """Every section present, every bone in the hierarchy, at most :data:`MAX_BONES`, and
    no cycle."""
    if "bonedata" not in st.seen:
        raise JaxlrlError("expected a :bonedata section", file=file, line=n)
    if "hierarchy" not in st.seen:
        raise JaxlrlError("truncated file: expected a :hierarchy section", file=file, line=n)
    if "hierarchy_end" not in st.seen:
        raise JaxlrlError(
            "truncated file: expected 'end' closing the :hierarchy", file=file, line=n
        )
    for b in st.bone_order:
        if b not in st.parent_of:
            raise JaxlrlError(
                f"bone {b!r} (line {st.bones[b]['line']}) is missing from the hierarchy",
                file=file,
                line=st.bones[b]["line"],
                field="hierarchy",
            )
    if len(st.bone_order) > MAX_BONES:
        raise JaxlrlError(
            f"{len(st.bone_order)} bones, more than the limit of {MAX_BONES} (a human skeleton "
            "has about 30)",
            file=file,
            field="bonedata",
        )
    for b in st.bone_order:  # cycles: every bone must reach the root
        seen = set()
        p = b
        while p != "root":
            if p in seen:
                raise JaxlrlError(
                    f"hierarchy has a cycle through {b!r}",
                    file=file,
                    line=st.bones[b]["line"],
                    field="hierarchy",
                )
            seen.add(p)
            p = st.parent_of[p]


def _skeleton(st: _Asf) -> Skeleton:
    out = tuple(
        Bone(
            id=st.bones[b]["id"],
            name=b,
            parent=st.parent_of[b],
            direction=st.bones[b]["direction"],
            length=st.bones[b]["length"],
            axis=st.bones[b]["axis"],
            axis_order=st.bones[b]["axis_order"],
            dofs=st.bones[b]["dofs"],
            limits=st.bones[b]["limits"],
        )
        for b in st.bone_order
    )
    return Skeleton(
        name=st.name,
        length_unit=st.length_unit,
        angle_unit=st.angle_unit,
        root_order=st.root_order,
        root_axis=st.root_axis,
        root_position=st.root_position,
        root_orientation=st.root_orientation,
        bones=out,
    )


_LIMIT_RE = re.compile(r"\(\s*([^\s()]+)\s+([^\s()]+)\s*\)")


def _parse_limit(s: str, *, file, line, field) -> tuple[float, float]:
    m = _LIMIT_RE.fullmatch(s.strip())
    if not m:
        raise JaxlrlError(
            f"expected a limit '(lo hi)', got {s.strip()!r}", file=file, line=line, field=field
        )
    vals = []
    for tok in m.groups():
        low = tok.lower()
        if low in ("inf", "+inf"):
            vals.append(math.inf)
        elif low == "-inf":
            vals.append(-math.inf)
        else:
            vals.append(_num(tok, file=file, line=line, field=field))
    if vals[0] > vals[1]:
        raise JaxlrlError(
            f"expected lo <= hi in limit {s.strip()!r}", file=file, line=line, field=field
        )
    return vals[0], vals[1]


class _BoneLine(NamedTuple):
    """One line of a bone: its tokens, the raw text (comment cut), 1-based number, the
    bone's name so far (the field of its errors), and what the handler may need."""

    t: list[str]
    raw: str
    ln: int
    where: str
    file: str
    lines: list[str]
    bones: dict[str, dict]


def _bone_id(info: dict, b: _BoneLine) -> int:
    if len(b.t) != 2:
        raise JaxlrlError("expected 'id <int>'", file=b.file, line=b.ln, field=f"{b.where}.id")
    try:
        info["id"] = int(b.t[1])
    except ValueError:
        raise JaxlrlError(
            f"expected an integer id, got {b.t[1]!r}", file=b.file, line=b.ln, field=f"{b.where}.id"
        ) from None
    return b.ln - 1


def _bone_name(info: dict, b: _BoneLine) -> int:
    if len(b.t) != 2:
        raise JaxlrlError("expected 'name <bone>'", file=b.file, line=b.ln, field="name")
    if b.t[1] in b.bones or b.t[1] == "root":
        raise JaxlrlError(f"duplicate bone name {b.t[1]!r}", file=b.file, line=b.ln, field="name")
    info["name"] = b.t[1]
    info["line"] = b.ln
    return b.ln - 1


def _bone_direction(info: dict, b: _BoneLine) -> int:
    field = f"{b.where}.direction"
    if len(b.t) != 4:
        raise JaxlrlError(
            f"expected 3 numbers after 'direction', got {len(b.t) - 1}",
            file=b.file,
            line=b.ln,
            field=field,
        )
    info["direction"] = tuple(_num(x, file=b.file, line=b.ln, field=field) for x in b.t[1:])
    return b.ln - 1


def _bone_length(info: dict, b: _BoneLine) -> int:
    field = f"{b.where}.length"
    if len(b.t) != 2:
        raise JaxlrlError(
            f"expected 1 number after 'length', got {len(b.t) - 1}",
            file=b.file,
            line=b.ln,
            field=field,
        )
    info["length"] = _num(b.t[1], file=b.file, line=b.ln, field=field)
    if info["length"] < 0:
        raise JaxlrlError("expected a non-negative length", file=b.file, line=b.ln, field=field)
    return b.ln - 1


def _bone_axis(info: dict, b: _BoneLine) -> int:
    field = f"{b.where}.axis"
    if len(b.t) != 5 or sorted(b.t[4].upper()) != ["X", "Y", "Z"]:
        raise JaxlrlError(
            "expected 'axis <a> <b> <c> <order>' with order a permutation of XYZ",
            file=b.file,
            line=b.ln,
            field=field,
        )
    info["axis"] = tuple(_num(x, file=b.file, line=b.ln, field=field) for x in b.t[1:4])
    info["axis_order"] = b.t[4].upper()
    return b.ln - 1


def _bone_dof(info: dict, b: _BoneLine) -> int:
    dofs = tuple(x.lower() for x in b.t[1:])
    bad = [x for x in dofs if x not in ("rx", "ry", "rz")]
    if not dofs or bad or len(set(dofs)) != len(dofs):
        raise JaxlrlError(
            f"expected distinct rotational dofs among rx ry rz, got {' '.join(b.t[1:])!r}",
            file=b.file,
            line=b.ln,
            field=f"{b.where}.dof",
        )
    info["dofs"] = dofs
    return b.ln - 1


def _bone_limits(info: dict, b: _BoneLine) -> int:
    """``limits (lo hi)`` and one more ``(lo hi)`` line per further dof; returns the index of
    the last line read."""
    field, i, n = f"{b.where}.limits", b.ln - 1, len(b.lines)
    if not info["dofs"]:
        raise JaxlrlError("'limits' before 'dof'", file=b.file, line=b.ln, field=field)
    parts = b.raw.split(None, 1)
    if len(parts) < 2:
        raise JaxlrlError(
            "expected '(min max)' after 'limits'", file=b.file, line=b.ln, field=field
        )
    lims = [_parse_limit(parts[1], file=b.file, line=b.ln, field=field)]
    for _ in range(len(info["dofs"]) - 1):
        i += 1
        if i >= n:
            raise JaxlrlError(
                f"truncated file: expected {len(info['dofs'])} limits",
                file=b.file,
                line=n,
                field=field,
            )
        lims.append(_parse_limit(b.lines[i].split("#", 1)[0], file=b.file, line=i + 1, field=field))
    info["limits"] = tuple(lims)
    return i


#: Readers of a bone's lines by key (other keys, such as bodymass and cofmass, are ignored).
_BONE_KEYS = {
    "id": _bone_id,
    "name": _bone_name,
    "direction": _bone_direction,
    "length": _bone_length,
    "axis": _bone_axis,
    "dof": _bone_dof,
    "limits": _bone_limits,
}


def _parse_bone(lines, i, file, bones, bone_order) -> int:
    """One ``begin`` ... ``end`` block of ``:bonedata`` from line index ``i`` (after
    ``begin``); adds the bone to ``bones``/``bone_order`` and returns the index after
    ``end``."""
    info: dict = {"line": i, "dofs": (), "limits": ()}
    n = len(lines)
    while i < n:
        raw = lines[i].split("#", 1)[0]
        t = raw.split()
        if not t:
            i += 1
            continue
        key = t[0].lower()
        if key == "end":
            break
        if key.startswith(":"):
            raise JaxlrlError(
                f"truncated bone: expected 'end' before {t[0]!r}",
                file=file,
                line=i + 1,
                field=info.get("name", "bone"),
            )
        if key in _BONE_KEYS:
            where = info.get("name", "bone")
            i = _BONE_KEYS[key](info, _BoneLine(t, raw, i + 1, where, file, lines, bones))
        i += 1
    else:
        raise JaxlrlError(
            "truncated file: expected 'end' closing the bone",
            file=file,
            line=n,
            field=info.get("name", "bonedata"),
        )
    _finish_bone(info, i, file, bones, bone_order)
    return i + 1


def _finish_bone(info: dict, i: int, file: str, bones: dict, bone_order: list) -> None:
    for req in ("id", "name", "direction", "length", "axis"):
        if req not in info:
            raise JaxlrlError(
                f"bone is missing its '{req}' line",
                file=file,
                line=i + 1,
                field=info.get("name", "bonedata"),
            )
    if not info["limits"]:
        info["limits"] = tuple((-math.inf, math.inf) for _ in info["dofs"])
    bones[info["name"]] = info
    bone_order.append(info["name"])
