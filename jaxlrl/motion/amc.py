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
    """Parse AMC ``text`` (see :func:`load_amc`): frame-number lines and bone lines go to
    :class:`_AmcFrames`; comments and ``:`` keywords are skipped."""
    lines = text.splitlines()
    frames = _AmcFrames(skeleton, file)
    for idx, raw in enumerate(lines):
        t = raw.split()
        if not t or t[0][0] in "#:":
            continue
        if len(t) == 1 and t[0].lstrip("-").isdigit():
            frames.number(t[0], idx + 1)
        else:
            frames.bone(t, idx + 1)
    if frames.cur is None:
        raise JaxlrlError(
            "no frames found; expected frame numbers followed by bone lines",
            file=file,
            line=max(1, len(lines)),
        )
    frames.close(len(lines))
    out = np.stack(frames.frames).astype(np.float64)
    if not np.all(np.isfinite(out)):
        _raise_non_finite(lines, file)
    check_motion_range(out, lines, file)
    return out


class _AmcFrames:
    """The frames of an AMC file as they are read: ``cur`` is the open frame's pose [D]
    (``None`` before the first frame number), ``seen`` its bones so far."""

    def __init__(self, skeleton: Skeleton, file: str):
        self.file = file
        self.layout = _layout(skeleton)
        self.all_bones = {b.name for b in skeleton.bones}
        self.D = skeleton.n_channels
        self.frames: list[np.ndarray] = []
        self.cur: np.ndarray | None = None
        self.seen: set[str] = set()
        self.expected: int | None = None

    def close(self, at_line: int) -> None:
        """End the open frame: every bone with dofs must have been given."""
        missing = [b for b in self.layout if b not in self.seen]
        if missing:
            raise JaxlrlError(
                f"frame {self.expected - 1} is missing bone(s) {', '.join(missing)}; "
                f"expected one line per bone with dofs",
                file=self.file,
                line=at_line,
                field=missing[0],
            )
        self.frames.append(self.cur)

    def number(self, tok: str, ln: int) -> None:
        """A frame-number line: closes the open frame, opens the next (numbers must count
        up by one from the first)."""
        if self.cur is not None:
            self.close(ln)
        try:
            k = int(tok)
        except ValueError:
            raise JaxlrlError(
                f"expected a frame number, got {tok!r}", file=self.file, line=ln, field="frame"
            ) from None
        if self.expected is None:
            self.expected = k
        elif k != self.expected:
            raise JaxlrlError(
                f"expected frame number {self.expected}, got {k}",
                file=self.file,
                line=ln,
                field="frame",
            )
        self.expected += 1
        self.cur = np.zeros(self.D)
        self.seen = set()

    def bone(self, t: list[str], ln: int) -> None:
        """A bone line ``<bone> <value> ...`` of the open frame."""
        file = self.file
        if self.cur is None:
            raise JaxlrlError(
                f"expected a frame number before bone data, got {t[0]!r}", file=file, line=ln
            )
        bone = t[0]
        if bone not in self.layout:
            has = "has no dofs in the skeleton" if bone in self.all_bones else None
            what = has or "is not in the skeleton"
            raise JaxlrlError(
                f"bone {bone!r} {what}; expected one of the skeleton's bones with dofs",
                file=file,
                line=ln,
                field=bone,
            )
        if bone in self.seen:
            raise JaxlrlError(
                f"bone {bone!r} given twice in frame {self.expected - 1}",
                file=file,
                line=ln,
                field=bone,
            )
        off, cnt = self.layout[bone]
        vals = t[1:]
        if len(vals) != cnt:
            raise JaxlrlError(
                f"bone {bone!r}: expected {cnt} values, got {len(vals)}",
                file=file,
                line=ln,
                field=bone,
            )
        try:
            self.cur[off : off + cnt] = list(map(float, vals))
        except ValueError:
            bad = next(tok for tok in vals if not _is_float(tok))
            raise JaxlrlError(
                f"bone {bone!r}: expected a number, got {bad!r}", file=file, line=ln, field=bone
            ) from None
        self.seen.add(bone)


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
    poses = skeleton.checked_poses(poses)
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
