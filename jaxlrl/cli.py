"""The ``jaxlrl`` command line.

Each sub-command lives in ``jaxlrl/commands/<name>.py`` and exposes
``add_parser(subparsers)`` (registers its arguments, sets ``func``) and is imported lazily so
``jaxlrl --help`` stays fast. Entry points enable float64 (library import never does).
Any :class:`jaxlrl.errors.JaxlrlError` is printed as one line on stderr and the process exits
with status 2 — no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: Sub-commands, in the order ``--help`` lists them.
COMMANDS = ("demo", "fit", "plan", "render", "inspect")


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxlrl",
        description="Reinforcement learning in the latent space of a GPDM (punch planning).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"jaxlrl.commands.{name}")
        except ModuleNotFoundError as err:  # a command not built yet
            if err.name != f"jaxlrl.commands.{name}":
                raise
            continue
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    import os

    os.environ.setdefault("MPLBACKEND", "Agg")  # figures are written to files, never shown
    from jaxlrl import runtime

    runtime.configure()  # before the first computation initialises the XLA backend
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxlrl.errors import JaxlrlError

    parser = _build_parser()
    args = parser.parse_args(argv)
    try:
        code = args.func(args)
    except JaxlrlError as err:
        print(f"jaxlrl {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"jaxlrl {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(code or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
