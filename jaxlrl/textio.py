"""Reading user text files with errors that name the file (missing, unreadable, not UTF-8)."""

from __future__ import annotations

import math
import os
from pathlib import Path

from jaxlrl.errors import JaxlrlError


def read_text(path: str | os.PathLike, what: str, *, max_bytes: int | None = None) -> str:
    """The UTF-8 text of ``path`` (a leading byte-order mark dropped); a
    :class:`JaxlrlError` naming it otherwise.

    Args:
      path: the file.
      what: what the file should be ("ASF file", "task file", ...), for the message.
      max_bytes: refuse a larger file before reading it (``None``: no limit).
    """
    path = Path(path)
    if max_bytes is not None:
        try:
            size = path.stat().st_size
        except OSError:
            size = 0  # the read below names the problem
        if size > max_bytes:
            raise JaxlrlError(
                f"{what} is {size} bytes, more than the limit of {max_bytes} bytes", file=path
            )
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise JaxlrlError(f"cannot read {what}: not found", file=path) from None
    except OSError as err:
        raise JaxlrlError(f"cannot read {what}: {err.strerror}", file=path) from None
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
