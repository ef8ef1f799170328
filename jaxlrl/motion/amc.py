"""AMC (Acclaim motion capture) reader and writer.

Poses are ``[N, D]`` float64 in the channel order of ``skeleton.channel_names`` (root
channels first, then bone dofs in bone file order), in the file's units (degrees for CMU).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion.skeleton import Skeleton
from jaxlrl.textio import check_motion_range, read_text


def _layout(skeleton: Skeleton) -> dict[str, tuple[int, int]]:
    """bone name -> (first channel, number of channels), root included; only bones with dofs."""
    out = {"root": (0, len(skeleton.root_order))}
    k = len(skeleton.root_order)
    for b in skeleton.bones:
        if b.dofs:
            out[b.name] = (k, len(b.dofs))
            k += len(b.dofs)
    return out


def load_amc(path: str | os.PathLike, skeleton: Skeleton) -> np.ndarray:
    """Read the AMC file at ``path`` for ``skeleton``.

    Returns:
      poses [N, D] float64.
    """
    path = Path(path)
    text = read_text(path, "AMC file")
    return parse_amc(text, skeleton, file=str(path))


def parse_amc(text: str, skeleton: Skeleton, file: str = "<amc>") -> np.ndarray:
    """Parse AMC ``text`` (see :func:`load_amc`)."""
    layout = _layout(skeleton)
    names_with_dofs = set(layout)
    all_bones = {b.name for b in skeleton.bones}
    D = skeleton.n_channels
    lines = text.splitlines()
    frames: list[np.ndarray] = []
    frame_start_lines: list[int] = []
    cur: np.ndarray | None = None
    seen: set[str] = set()
    expected_frame = None

    def close(at_line: int):
        missing = [b for b in layout if b not in seen]
        if missing:
            raise JaxlrlError(
                f"frame {expected_frame - 1} is missing bone(s) {', '.join(missing)}; "
                f"expected one line per bone with dofs",
                file=file,
                line=at_line,
                field=missing[0],
            )
        frames.append(cur)

    for idx, raw in enumerate(lines):
        ln = idx + 1
        t = raw.split()
        if not t or t[0][0] in "#:":
            continue
        if len(t) == 1 and t[0].lstrip("-").isdigit():
            if cur is not None:
                close(ln)
            k = int(t[0])
            if expected_frame is None:
                expected_frame = k
            elif k != expected_frame:
                raise JaxlrlError(
                    f"expected frame number {expected_frame}, got {k}",
                    file=file,
                    line=ln,
                    field="frame",
                )
            expected_frame += 1
            cur = np.zeros(D)
            seen = set()
            frame_start_lines.append(ln)
            continue
        if cur is None:
            raise JaxlrlError(
                f"expected a frame number before bone data, got {t[0]!r}", file=file, line=ln
            )
        bone = t[0]
        if bone not in names_with_dofs:
            what = "has no dofs in the skeleton" if bone in all_bones else "is not in the skeleton"
            raise JaxlrlError(
                f"bone {bone!r} {what}; expected one of the skeleton's bones with dofs",
                file=file,
                line=ln,
                field=bone,
            )
        if bone in seen:
            raise JaxlrlError(
                f"bone {bone!r} given twice in frame {expected_frame - 1}",
                file=file,
                line=ln,
                field=bone,
            )
        off, cnt = layout[bone]
        vals = t[1:]
        if len(vals) != cnt:
            raise JaxlrlError(
                f"bone {bone!r}: expected {cnt} values, got {len(vals)}",
                file=file,
                line=ln,
                field=bone,
            )
        try:
            cur[off : off + cnt] = list(map(float, vals))
        except ValueError:
            bad = next(tok for tok in vals if not _is_float(tok))
            raise JaxlrlError(
                f"bone {bone!r}: expected a number, got {bad!r}", file=file, line=ln, field=bone
            ) from None
        seen.add(bone)
    if cur is None:
        raise JaxlrlError(
            "no frames found; expected frame numbers followed by bone lines",
            file=file,
            line=max(1, len(lines)),
        )
    close(len(lines))
    out = np.stack(frames).astype(np.float64)
    if not np.all(np.isfinite(out)):
        _raise_non_finite(lines, file)
    check_motion_range(out, lines, file)
    return out


def _is_float(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def _raise_non_finite(lines, file):
    for idx, raw in enumerate(lines):
        t = raw.split()
        if len(t) > 1 and not raw.lstrip().startswith(("#", ":")):
            for tok in t[1:]:
                if _is_float(tok) and not math.isfinite(float(tok)):
                    raise JaxlrlError(
                        f"bone {t[0]!r}: expected a finite number, got {tok!r}",
                        file=file,
                        line=idx + 1,
                        field=t[0],
                    )
    raise JaxlrlError("non-finite value", file=file)  # pragma: no cover


def save_amc(path: str | os.PathLike, skeleton: Skeleton, poses) -> None:
    """Write ``poses [N, D]`` as an AMC file (``repr``-exact floats: reading it back is exact)."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != skeleton.n_channels:
        raise JaxlrlError(
            f"expected poses of shape [N, {skeleton.n_channels}], got {poses.shape}", field="poses"
        )
    if not np.all(np.isfinite(poses)):
        raise JaxlrlError("poses contain NaN or inf", field="poses")
    layout = _layout(skeleton)
    out = [
        "# AMC written by jaxlrl",
        ":FULLY-SPECIFIED",
        ":DEGREES" if skeleton.angle_unit == "deg" else ":RADIANS",
    ]
    order = list(layout)
    for n, row in enumerate(poses):
        out.append(str(n + 1))
        for b in order:
            off, cnt = layout[b]
            out.append(b + " " + " ".join(repr(float(v)) for v in row[off : off + cnt]))
    Path(path).write_text("\n".join(out) + "\n")
