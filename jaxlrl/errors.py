"""The one exception type the library raises for bad input."""

from __future__ import annotations

import os


class JaxlrlError(Exception):
    """A user-facing error: names the file, line and/or field and what was expected.

    Args:
      message: what is wrong and what was expected.
      file: the offending file (path), if any.
      line: 1-based line number in ``file``, if known.
      field: the offending field / argument name, if any.
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | os.PathLike | None = None,
        line: int | None = None,
        field: str | None = None,
    ):
        self.message = message
        self.file = None if file is None else str(file)
        self.line = line
        self.field = field
        super().__init__(self._format())

    def _format(self) -> str:
        where = ""
        if self.file is not None:
            where = self.file
            if self.line is not None:
                where += f":{self.line}"
        if self.field is not None:
            where = f"{where} [{self.field}]" if where else f"[{self.field}]"
        return f"{where}: {self.message}" if where else self.message
