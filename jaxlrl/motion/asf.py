"""ASF (Acclaim skeleton file) parser.

Reads units, root order/axis/position/orientation, every bone (id, name, direction,
length, axis with its rotation order, dofs, limits) and the hierarchy. Any malformed input
raises :class:`jaxlrl.errors.JaxlrlError` naming the file, the line and what was expected.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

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
    """Parse ASF ``text``; ``file`` names the source in error messages."""
    lines = text.splitlines()
    n = len(lines)
    name = "skeleton"
    length_unit = 1.0
    angle_unit = "deg"
    root_order = ("tx", "ty", "tz", "rx", "ry", "rz")
    root_axis = "XYZ"
    root_position = (0.0, 0.0, 0.0)
    root_orientation = (0.0, 0.0, 0.0)
    bones: dict[str, dict] = {}
    bone_order: list[str] = []
    parent_of: dict[str, str] = {}
    seen_sections: set[str] = set()

    i = 0
    section = None

    def toks(k):
        return lines[k].split("#", 1)[0].split()

    while i < n:
        t = toks(i)
        ln = i + 1
        if not t:
            i += 1
            continue
        if t[0].startswith(":"):
            section = t[0][1:].lower()
            seen_sections.add(section)
            if section == "name" and len(t) > 1:
                name = t[1]
            i += 1
            continue
        if section == "units":
            if t[0] == "length":
                if len(t) != 2:
                    raise JaxlrlError(
                        "expected 'length <value>'", file=file, line=ln, field="units.length"
                    )
                length_unit = _num(t[1], file=file, line=ln, field="units.length")
                if length_unit <= 0:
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
                angle_unit = t[1].lower()
        elif section == "root":
            key = t[0].lower()
            if key == "order":
                order = tuple(x.lower() for x in t[1:])
                if (
                    not order
                    or any(x not in _DOFS[:6] for x in order)
                    or len(set(order)) != len(order)
                ):
                    raise JaxlrlError(
                        "expected root order of distinct TX TY TZ RX RY RZ, got "
                        f"{' '.join(t[1:])!r}",
                        file=file,
                        line=ln,
                        field="root.order",
                    )
                root_order = order
            elif key == "axis":
                if len(t) != 2 or sorted(t[1].upper()) != ["X", "Y", "Z"]:
                    raise JaxlrlError(
                        "expected 'axis' with a permutation of XYZ",
                        file=file,
                        line=ln,
                        field="root.axis",
                    )
                root_axis = t[1].upper()
            elif key in ("position", "orientation"):
                if len(t) != 4:
                    raise JaxlrlError(
                        f"expected 3 numbers after '{key}', got {len(t) - 1}",
                        file=file,
                        line=ln,
                        field=f"root.{key}",
                    )
                v = tuple(_num(x, file=file, line=ln, field=f"root.{key}") for x in t[1:])
                if key == "position":
                    root_position = v
                else:
                    root_orientation = v
        elif section == "bonedata":
            if t[0] != "begin":
                raise JaxlrlError(
                    f"expected 'begin' of a bone, got {t[0]!r}",
                    file=file,
                    line=ln,
                    field="bonedata",
                )
            i = _parse_bone(lines, i + 1, file, bones, bone_order)
            continue
        elif section == "hierarchy":
            if t[0] in ("begin",):
                i += 1
                continue
            if t[0] == "end":
                section = None
                seen_sections.add("hierarchy_end")
                i += 1
                continue
            par = t[0]
            if par != "root" and par not in bones:
                raise JaxlrlError(
                    f"hierarchy names unknown bone {par!r}; expected a bone defined in :bonedata",
                    file=file,
                    line=ln,
                    field="hierarchy",
                )
            for child in t[1:]:
                if child not in bones:
                    raise JaxlrlError(
                        f"hierarchy names unknown bone {child!r}; expected a bone defined in "
                        ":bonedata",
                        file=file,
                        line=ln,
                        field="hierarchy",
                    )
                if child in parent_of:
                    raise JaxlrlError(
                        f"bone {child!r} has two parents", file=file, line=ln, field="hierarchy"
                    )
                parent_of[child] = par
        i += 1

    if "bonedata" not in seen_sections:
        raise JaxlrlError("expected a :bonedata section", file=file, line=n)
    if "hierarchy" not in seen_sections:
        raise JaxlrlError("truncated file: expected a :hierarchy section", file=file, line=n)
    if "hierarchy_end" not in seen_sections:
        raise JaxlrlError(
            "truncated file: expected 'end' closing the :hierarchy", file=file, line=n
        )
    for b in bone_order:
        if b not in parent_of:
            raise JaxlrlError(
                f"bone {b!r} (line {bones[b]['line']}) is missing from the hierarchy",
                file=file,
                line=bones[b]["line"],
                field="hierarchy",
            )
    if len(bone_order) > MAX_BONES:
        raise JaxlrlError(
            f"{len(bone_order)} bones, more than the limit of {MAX_BONES} (a human skeleton "
            "has about 30)",
            file=file,
            field="bonedata",
        )
    # cycles: every bone must reach the root
    for b in bone_order:
        seen = set()
        p = b
        while p != "root":
            if p in seen:
                raise JaxlrlError(
                    f"hierarchy has a cycle through {b!r}",
                    file=file,
                    line=bones[b]["line"],
                    field="hierarchy",
                )
            seen.add(p)
            p = parent_of[p]

    out = tuple(
        Bone(
            id=bones[b]["id"],
            name=b,
            parent=parent_of[b],
            direction=bones[b]["direction"],
            length=bones[b]["length"],
            axis=bones[b]["axis"],
            axis_order=bones[b]["axis_order"],
            dofs=bones[b]["dofs"],
            limits=bones[b]["limits"],
        )
        for b in bone_order
    )
    return Skeleton(
        name=name,
        length_unit=length_unit,
        angle_unit=angle_unit,
        root_order=root_order,
        root_axis=root_axis,
        root_position=root_position,
        root_orientation=root_orientation,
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


def _parse_bone(lines, i, file, bones, bone_order) -> int:
    start = i  # line index after 'begin'
    info: dict = {"line": start, "dofs": (), "limits": ()}
    n = len(lines)
    while i < n:
        raw = lines[i].split("#", 1)[0]
        t = raw.split()
        ln = i + 1
        if not t:
            i += 1
            continue
        key = t[0].lower()
        where = info.get("name", "bone")
        if key == "end":
            break
        if key.startswith(":"):
            raise JaxlrlError(
                f"truncated bone: expected 'end' before {t[0]!r}", file=file, line=ln, field=where
            )
        if key == "id":
            if len(t) != 2:
                raise JaxlrlError("expected 'id <int>'", file=file, line=ln, field=f"{where}.id")
            try:
                info["id"] = int(t[1])
            except ValueError:
                raise JaxlrlError(
                    f"expected an integer id, got {t[1]!r}", file=file, line=ln, field=f"{where}.id"
                ) from None
        elif key == "name":
            if len(t) != 2:
                raise JaxlrlError("expected 'name <bone>'", file=file, line=ln, field="name")
            if t[1] in bones or t[1] == "root":
                raise JaxlrlError(f"duplicate bone name {t[1]!r}", file=file, line=ln, field="name")
            info["name"] = t[1]
            info["line"] = ln
        elif key == "direction":
            if len(t) != 4:
                raise JaxlrlError(
                    f"expected 3 numbers after 'direction', got {len(t) - 1}",
                    file=file,
                    line=ln,
                    field=f"{where}.direction",
                )
            info["direction"] = tuple(
                _num(x, file=file, line=ln, field=f"{where}.direction") for x in t[1:]
            )
        elif key == "length":
            if len(t) != 2:
                raise JaxlrlError(
                    f"expected 1 number after 'length', got {len(t) - 1}",
                    file=file,
                    line=ln,
                    field=f"{where}.length",
                )
            info["length"] = _num(t[1], file=file, line=ln, field=f"{where}.length")
            if info["length"] < 0:
                raise JaxlrlError(
                    "expected a non-negative length", file=file, line=ln, field=f"{where}.length"
                )
        elif key == "axis":
            if len(t) != 5 or sorted(t[4].upper()) != ["X", "Y", "Z"]:
                raise JaxlrlError(
                    "expected 'axis <a> <b> <c> <order>' with order a permutation of XYZ",
                    file=file,
                    line=ln,
                    field=f"{where}.axis",
                )
            info["axis"] = tuple(_num(x, file=file, line=ln, field=f"{where}.axis") for x in t[1:4])
            info["axis_order"] = t[4].upper()
        elif key == "dof":
            dofs = tuple(x.lower() for x in t[1:])
            bad = [x for x in dofs if x not in ("rx", "ry", "rz")]
            if not dofs or bad or len(set(dofs)) != len(dofs):
                raise JaxlrlError(
                    f"expected distinct rotational dofs among rx ry rz, got {' '.join(t[1:])!r}",
                    file=file,
                    line=ln,
                    field=f"{where}.dof",
                )
            info["dofs"] = dofs
        elif key == "limits":
            if not info["dofs"]:
                raise JaxlrlError(
                    "'limits' before 'dof'", file=file, line=ln, field=f"{where}.limits"
                )
            parts = raw.split(None, 1)
            if len(parts) < 2:
                raise JaxlrlError(
                    "expected '(min max)' after 'limits'",
                    file=file,
                    line=ln,
                    field=f"{where}.limits",
                )
            lims = [_parse_limit(parts[1], file=file, line=ln, field=f"{where}.limits")]
            for _ in range(len(info["dofs"]) - 1):
                i += 1
                if i >= n:
                    raise JaxlrlError(
                        f"truncated file: expected {len(info['dofs'])} limits",
                        file=file,
                        line=n,
                        field=f"{where}.limits",
                    )
                lims.append(
                    _parse_limit(
                        lines[i].split("#", 1)[0], file=file, line=i + 1, field=f"{where}.limits"
                    )
                )
            info["limits"] = tuple(lims)
        # other keys (bodymass, cofmass) are ignored
        i += 1
    else:
        raise JaxlrlError(
            "truncated file: expected 'end' closing the bone",
            file=file,
            line=n,
            field=info.get("name", "bonedata"),
        )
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
    return i + 1
