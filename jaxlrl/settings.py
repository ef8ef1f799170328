"""Config dataclasses from plain dicts (JSON, task files, checkpoints): the one reader every
package uses, so unknown keys are refused the same way everywhere."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from jaxlrl.errors import JaxlrlError

__all__ = ["config_from_dict"]


def config_from_dict(cls: type, data: Mapping[str, Any], *, file: str | None = None) -> Any:
    """Builds the frozen config dataclass ``cls`` from ``data``, refusing unknown keys.

    Args:
      cls: a dataclass (e.g. :class:`jaxlrl.rl.LearnerConfig`).
      data: field name -> value; missing fields keep their defaults.
      file: where ``data`` came from (named in errors).

    Returns:
      ``cls(**data)`` (its ``__post_init__`` validates the values).

    Raises:
      JaxlrlError: ``data`` is not a mapping or has keys that are not fields of ``cls``.
    """
    if not isinstance(data, Mapping):
        raise JaxlrlError(
            f"expected a table of {cls.__name__} settings, got {type(data).__name__}",
            file=file,
            field=cls.__name__,
        )
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(str(k) for k in data if k not in names)
    if unknown:
        raise JaxlrlError(
            f"unknown {cls.__name__} key(s) {unknown}; expected some of {names}",
            file=file,
            field=", ".join(unknown),
        )
    return cls(**dict(data))
