"""Reading user files with errors that name the file: regular files only (FIFOs, devices and
folders refused before open), a byte limit that holds whatever ``stat`` says, UTF-8 text."""

from __future__ import annotations

import math
import os
import stat
from pathlib import Path

import numpy as np

from jaxlrl.errors import JaxlrlError

#: The most bytes :func:`read_bytes` reads from one input file unless told otherwise.
DEFAULT_MAX_BYTES = 256 * 2**20


def _open_regular(path: Path, what: str) -> int:
    """A read-only descriptor of ``path``, which must be a regular file: a FIFO, device,
    socket or folder is refused before it is opened (a FIFO would block the open), and the
    opened file is checked again (it may have been swapped in between)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise JaxlrlError(f"cannot read {what}: not found", file=path) from None
    except OSError as err:
        raise JaxlrlError(f"cannot read {what}: {err.strerror}", file=path) from None
    if not stat.S_ISREG(st.st_mode):
        raise JaxlrlError(f"{what} must be a regular file, got {_kind(st.st_mode)}", file=path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY)
    except OSError as err:
        raise JaxlrlError(f"cannot read {what}: {err.strerror}", file=path) from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise JaxlrlError(f"{what} must be a regular file (it changed while opened)", file=path)
    return fd


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "a special file"


def read_bytes(path: str | os.PathLike, what: str, *, max_bytes: int | None = None) -> bytes:
    """The bytes of the regular file ``path``, at most ``max_bytes`` of them (the limit holds
    whatever ``stat`` says: the read itself stops one byte past it); a :class:`JaxlrlError`
    naming the file otherwise.

    Args:
      path: the file.
      what: what the file should be ("ASF file", "task file", ...), for the message.
      max_bytes: refuse a larger file (``None``: :data:`DEFAULT_MAX_BYTES`).
    """
    path = Path(path)
    limit = DEFAULT_MAX_BYTES if max_bytes is None else int(max_bytes)
    fd = _open_regular(path, what)
    chunks, total = [], 0
    try:
        while total <= limit:
            block = os.read(fd, min(1 << 20, limit + 1 - total))
            if not block:
                break
            chunks.append(block)
            total += len(block)
    except OSError as err:
        raise JaxlrlError(f"cannot read {what}: {err.strerror}", file=path) from None
    finally:
        os.close(fd)
    if total > limit:
        raise JaxlrlError(f"{what} is more than the limit of {limit} bytes", file=path)
    return b"".join(chunks)


def read_text(path: str | os.PathLike, what: str, *, max_bytes: int | None = None) -> str:
    """The UTF-8 text of the regular file ``path`` (a leading byte-order mark dropped); a
    :class:`JaxlrlError` naming it otherwise (missing, unreadable, a FIFO/device/folder,
    larger than ``max_bytes``, not UTF-8).

    Args:
      path: the file.
      what: what the file should be ("ASF file", "task file", ...), for the message.
      max_bytes: refuse a larger file (``None``: :data:`DEFAULT_MAX_BYTES`).
    """
    path = Path(path)
    data = read_bytes(path, what, max_bytes=max_bytes)
    if data.startswith(b"\xef\xbb\xbf"):  # a UTF-8 byte-order mark (some editors write one)
        data = data[3:]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data[: err.start].count(b"\n") + 1
        raise JaxlrlError(
            f"{what} is not UTF-8 text (byte {err.start})", file=path, line=line
        ) from None


def parse_number(tok: str, *, file, line: int, field: str) -> float:
    """A finite float from a text token; a :class:`JaxlrlError` at ``file:line`` otherwise."""
    try:
        v = float(tok)
    except ValueError:
        raise JaxlrlError(
            f"expected a number, got {tok!r}", file=file, line=line, field=field
        ) from None
    if not math.isfinite(v):
        raise JaxlrlError(
            f"expected a finite number, got {tok!r}", file=file, line=line, field=field
        )
    return v


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Writes ``text`` to ``path`` through a new temporary file beside it and a rename: a
    kill or a full disk mid-write leaves the old file or none, never half of one, and a
    symbolic link at ``path`` is replaced, never followed.

    Raises:
      JaxlrlError: the write failed (disk full, permission denied), naming the file.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    data = text.encode("utf-8")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
    except FileExistsError:
        os.unlink(tmp)  # a leftover of this PID's earlier, killed write
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
    except OSError as err:
        raise JaxlrlError(f"cannot write: {err.strerror}", file=path) from None
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view) :]
        os.fsync(fd)
    except OSError as err:
        os.close(fd)
        os.unlink(tmp)
        raise JaxlrlError(f"cannot write: {err.strerror}", file=path) from None
    os.close(fd)
    os.replace(tmp, path)
    return path


#: The physical range of a motion-capture number: every AMC/BVH channel (a joint angle in
#: degrees, or a position or offset in the capture's length unit) lies within ±10⁶ — a
#: larger value is a damaged or hostile file, and would overflow the fit's statistics.
MAX_MOTION_VALUE = 1e6
#: Per-field ranges that differ (BVH ``Frame Time``, seconds: 100 kHz to one frame a minute).
MOTION_RANGES = {"Frame Time": (1e-5, 60.0)}


def parse_motion_number(tok: str, *, file, line: int, field: str) -> float:
    """:func:`parse_number` within the physical range of motion data (:data:`MAX_MOTION_VALUE`,
    :data:`MOTION_RANGES`); a :class:`JaxlrlError` at ``file:line`` otherwise."""
    v = parse_number(tok, file=file, line=line, field=field)
    lo, hi = MOTION_RANGES.get(field, (-MAX_MOTION_VALUE, MAX_MOTION_VALUE))
    if not lo <= v <= hi:
        raise JaxlrlError(
            f"{tok} is outside the physical range [{lo:g}, {hi:g}] of a motion value",
            file=file,
            line=line,
            field=field,
        )
    return v


def check_motion_range(values, lines: list[str], file) -> None:
    """Raises at the first line of ``lines`` holding a number outside ±:data:`MAX_MOTION_VALUE`
    when any of ``values`` (the parsed frames) lies outside it."""
    if np.all(np.abs(values) <= MAX_MOTION_VALUE):
        return
    for ln, raw in enumerate(lines, 1):
        for tok in raw.split()[1:]:
            try:
                v = float(tok)
            except ValueError:
                continue
            if abs(v) > MAX_MOTION_VALUE:
                parse_motion_number(tok, file=file, line=ln, field=raw.split()[0])
    raise JaxlrlError(
        f"a value is outside the physical range ±{MAX_MOTION_VALUE:g} of a motion value", file=file
    )
