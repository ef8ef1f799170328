"""The one exception type the library raises for bad input, and the helper that re-raises a
lower error with the caller's context (the file it came from)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator


class JaxlrlError(Exception):
    """A user-facing error: names the file, line and/or field and what was expected.

    Args:
      message: what is wrong and what was expected.
      file: the offending file (path), if any.
      line: 1-based line number in ``file``, if known.
      field: the offending field / argument name, if any.
      column: 1-based column (a cell of a table row) on ``line``, if known.

    The text reads ``file:line:column [field]: message``, each part only where known.
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | os.PathLike | None = None,
        line: int | None = None,
        field: str | None = None,
        column: int | None = None,
    ):
        self.message = message
        self.file = None if file is None else str(file)
        self.line = line
        self.field = field
        self.column = column
        super().__init__(self._format())

    def _format(self) -> str:
        where = ""
        if self.file is not None:
            where = self.file
            if self.line is not None:
                where += f":{self.line}"
                if self.column is not None:
                    where += f":{self.column}"
        if self.field is not None:
            where = f"{where} [{self.field}]" if where else f"[{self.field}]"
        return f"{where}: {self.message}" if where else self.message


def relocated(
    err: JaxlrlError, *, file: str | os.PathLike, field: str | None = None
) -> JaxlrlError:
    """``err``'s message named at ``file`` (and ``field``; else ``err``'s own field): a lower
    error re-raised with the caller's context. Raise it ``from None``; its line and column,
    which belonged to another file or to none, are not kept."""
    return JaxlrlError(err.message, file=file, field=err.field if field is None else field)


@contextlib.contextmanager
def in_file(file: str | os.PathLike | None) -> Iterator[None]:
    """Inside the block, a :class:`JaxlrlError` that names no file is re-raised naming
    ``file`` (:func:`relocated`); one that names a file, or any error when ``file`` is
    ``None``, passes unchanged."""
    try:
        yield
    except JaxlrlError as err:
        if file is None or err.file is not None:
            raise
        raise relocated(err, file=file) from None
