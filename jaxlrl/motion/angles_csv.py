"""Joint-angle CSV takes of an ASF skeleton: one header row naming the channels as
:attr:`~jaxlrl.motion.Skeleton.channel_names` does (``root.tx,root.ty,...,lfemur.rx,...``,
any column order, every channel once), then one row of numbers per frame, in the ASF's units
(angles in degrees unless the ASF says ``:units angle rad``; root translation in its length
units) — the values an AMC file holds, one frame to a row.

Poses come back ``[N, D]`` float64 in the skeleton's channel order, as
:func:`~jaxlrl.motion.parse_amc` returns them. Malformed input raises
:class:`~jaxlrl.errors.JaxlrlError` naming ``file:line:column`` and the channel.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion.skeleton import Skeleton
from jaxlrl.textio import MAX_MOTION_VALUE, read_text

__all__ = ["load_angles_csv", "parse_angles_csv", "save_angles_csv"]


def load_angles_csv(path: str | os.PathLike, skeleton: Skeleton) -> np.ndarray:
    """Read the joint-angle CSV file at ``path`` for ``skeleton``; returns poses [N, D]."""
    path = Path(path)
    return parse_angles_csv(read_text(path, "joint-angle CSV file"), skeleton, file=str(path))


def parse_angles_csv(text: str, skeleton: Skeleton, file: str = "<csv>") -> np.ndarray:
    """Parse joint-angle CSV ``text`` (see the module docstring); blank lines are skipped.

    Returns:
      poses [N, D] float64, channels in ``skeleton.channel_names`` order.

    Raises:
      JaxlrlError: no header, a header cell that is not one of the skeleton's channels (or
        one given twice), a channel missing, a row with another number of cells, a cell
        that is not a finite number within the range of motion data, or no frame rows.
    """
    lines = text.splitlines()
    rows = [(k + 1, line) for k, line in enumerate(lines) if line.strip()]
    if not rows:
        raise JaxlrlError(
            "empty file; expected a header row naming the channels (root.tx,...)",
            file=file,
            line=1,
        )
    (hdr_line, hdr), body = rows[0], rows[1:]
    header = [c.strip() for c in hdr.lstrip("\ufeff").split(",")]
    order = _columns(header, skeleton, file, hdr_line)
    if not body:
        raise JaxlrlError(
            "no frame rows; expected one row of numbers per frame after the header",
            file=file,
            line=len(lines),
        )
    out = np.empty((len(body), skeleton.n_channels), np.float64)
    for r, (ln, line) in enumerate(body):
        out[r, order] = _row(line, header, file, ln)
    return out


def _columns(header: list[str], skeleton: Skeleton, file: str, ln: int) -> np.ndarray:
    """The channel index of each header column."""
    names = skeleton.channel_names
    index = {name: k for k, name in enumerate(names)}
    if all(_is_number(c) for c in header):
        raise JaxlrlError(
            "expected a header row naming the channels (root.tx,...), got numbers",
            file=file,
            line=ln,
            column=1,
            field="header",
        )
    seen: dict[str, int] = {}
    for col, name in enumerate(header, 1):
        if name not in index:
            raise JaxlrlError(
                f"unknown channel {name!r}; expected one of the skeleton's channels "
                f"({names[0]}, ..., {names[-1]})",
                file=file,
                line=ln,
                column=col,
                field="header",
            )
        if name in seen:
            raise JaxlrlError(
                f"channel {name!r} given twice (first in column {seen[name]})",
                file=file,
                line=ln,
                column=col,
                field="header",
            )
        seen[name] = col
    missing = [n for n in names if n not in seen]
    if missing:
        raise JaxlrlError(
            f"missing channel(s) {', '.join(missing)}; expected every channel of the skeleton once",
            file=file,
            line=ln,
            field="header",
        )
    return np.asarray([index[name] for name in header])


def _row(line: str, header: list[str], file: str, ln: int) -> list[float]:
    """The numbers of one frame row, in header order."""
    cells = line.split(",")
    if len(cells) != len(header):
        raise JaxlrlError(
            f"expected {len(header)} cells (one per header column), got {len(cells)}",
            file=file,
            line=ln,
            field="row",
        )
    values = []
    for col, (cell, name) in enumerate(zip(cells, header), 1):
        try:
            v = float(cell)
        except ValueError:
            raise JaxlrlError(
                f"expected a number, got {cell.strip()!r}",
                file=file,
                line=ln,
                column=col,
                field=name,
            ) from None
        if not (math.isfinite(v) and abs(v) <= MAX_MOTION_VALUE):
            raise JaxlrlError(
                f"expected a finite number within ±{MAX_MOTION_VALUE:g}, got {cell.strip()!r}",
                file=file,
                line=ln,
                column=col,
                field=name,
            )
        values.append(v)
    return values


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def save_angles_csv(path: str | os.PathLike, skeleton: Skeleton, poses) -> None:
    """Write ``poses [N, D]`` as a joint-angle CSV (header: the channel names; ``repr``-exact
    floats, so reading it back is exact)."""
    poses = skeleton.checked_poses(poses)
    out = [",".join(skeleton.channel_names)]
    out += [",".join(repr(float(v)) for v in row) for row in poses]
    Path(path).write_text("\n".join(out) + "\n")
