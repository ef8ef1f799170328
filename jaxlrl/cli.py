"""The ``jaxlrl`` command line.

Each sub-command lives in ``jaxlrl/commands/<name>.py`` and exposes
``add_parser(subparsers)`` (registers its arguments, sets ``func``) and is imported lazily so
``jaxlrl --help`` stays fast. Entry points enable float64 (library import never does).
Any :class:`jaxlrl.errors.JaxlrlError` is printed as one line on stderr and the process exits
with status 2 — no traceback.

Run as a process (the ``jaxlrl`` script, ``python -m jaxlrl.cli``: ``argv`` is ``None``),
:func:`main` owns the process's signals: SIGINT and SIGTERM are blocked in every thread and
taken by one watcher thread (``signal.sigwait``), which prints ``interrupted`` (exit 130) or
``terminated (SIGTERM)`` (exit 143) and ends the process at once with ``os._exit`` — at any
moment (import, compilation, learning, saving), with no ``KeyboardInterrupt`` raised into
XLA or orbax threads and no interpreter teardown racing them. Checkpoint steps and run files
are written atomically (a temporary folder or file, then a rename), so an interrupted run
resumes with ``--resume`` as after a kill. A closed stdout (``| head``) ends quietly (exit 0);
``MemoryError`` is one line (exit 2) and any other exception, a bug, one line naming it
(exit 1; ``JAXLRL_DEBUG=1`` shows its traceback);
and the process leaves through ``os._exit`` after flushing, so no exit-time handler of a
library (orbax's event loop, XLA's threads) can print a traceback; the tensorstore callbacks
that reach orbax's closed event loop after a failed restore are dropped
(:func:`_quiet_closed_loops`).
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import importlib
import os
import signal
import sys
import threading

#: Sub-commands, in the order ``--help`` lists them.
COMMANDS = ("demo", "fit", "plan", "render", "inspect", "sweep")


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


#: Exit status and message per signal (128 + the signal number).
_SIGNALS = {signal.SIGINT: (130, "interrupted"), signal.SIGTERM: (143, "terminated (SIGTERM)")}
_command = ["jaxlrl"]  # the running command's name, for the watcher's message


def _flush() -> None:
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):
            stream.flush()


def _watch_signals() -> None:
    """Blocks SIGINT/SIGTERM in this thread (and so in every thread it starts later) and
    starts the watcher that ends the process on either (see the module docstring)."""
    signals = set(_SIGNALS)
    signal.pthread_sigmask(signal.SIG_BLOCK, signals)

    def watch() -> None:
        sig = signal.sigwait(signals)
        code, what = _SIGNALS[signal.Signals(sig)]
        with contextlib.suppress(OSError):
            os.write(2, f"{_command[0]}: {what}\n".encode())
        os._exit(code)

    threading.Thread(target=watch, name="jaxlrl-signals", daemon=True).start()


def _quiet_closed_loops() -> None:
    """Drops the one harmless unraisable exception orbax leaves behind: after a restore fails,
    tensorstore completes the step's other reads and calls back into orbax's event loop,
    already closed (``RuntimeError: Event loop is closed``, printed once per array). Every
    other unraisable exception goes to the default hook."""
    default = sys.unraisablehook

    def hook(unraisable) -> None:
        err = unraisable.exc_value
        if isinstance(err, RuntimeError) and str(err) == "Event loop is closed":
            return
        default(unraisable)

    sys.unraisablehook = hook


def _quiet_stdout() -> None:
    """After a broken pipe: further writes (and the final flush) go nowhere."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def _discard_refused() -> None:
    """A refused run leaves no folder behind (:func:`jaxlrl.pipeline.rundir.discard_refused`;
    only when the run-folder module was loaded at all)."""
    rundir = sys.modules.get("jaxlrl.pipeline.rundir")
    if rundir is not None:
        rundir.discard_refused()


def main(argv: list[str] | None = None) -> int:
    """Runs one command; returns its exit status (see the module docstring).

    Args:
      argv: the arguments (``None``: ``sys.argv[1:]``, and the process's signals and exit
        are handled here: the call ends the process).
    """
    if argv is not None:
        return _main(argv)
    _watch_signals()
    _quiet_closed_loops()
    try:
        code = _main(None)
    except BrokenPipeError:
        _quiet_stdout()
        code = 0
    except MemoryError:
        print(f"{_command[0]}: error: out of memory; use smaller sizes", file=sys.stderr)
        code = 2
    except Exception as err:  # a full disk, a failed write, else a bug
        code = _environment_error(err)
        if code is None:
            code = _internal_error(err)
    except SystemExit as err:  # argparse: --help, usage errors
        code = err.code if isinstance(err.code, int) else (0 if err.code is None else 2)
        if not isinstance(err.code, int) and err.code is not None:
            print(err.code, file=sys.stderr)
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        _quiet_stdout()
    _flush()
    os._exit(code)


#: ``errno`` values of a failed write that are the machine's state, not a bug.
_WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EACCES, errno.EPERM}


def _environment_error(err: BaseException) -> int | None:
    """One line (exit 2) for a full disk or a failed write anywhere in ``err``'s chain
    (orbax and tensorstore wrap them); ``None`` for anything else."""
    seen = err
    while seen is not None:
        no = getattr(seen, "errno", None)
        text = str(seen)
        full = no in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG) or any(
            s in text for s in ("No space left on device", "File too large", "Disk quota")
        )
        if full or (isinstance(seen, OSError) and no in _WRITE_ERRNOS):
            where = getattr(seen, "filename", None)
            where = f"{where}: " if where else ""
            what = (
                "disk full while writing; free some space or choose another --out"
                if full
                else f"cannot write ({getattr(seen, 'strerror', None) or text}); "
                "choose another --out"
            )
            print(f"{_command[0]}: error: {where}{what}", file=sys.stderr)
            _discard_refused()
            return 2
        seen = seen.__cause__ or seen.__context__
    return None


def _internal_error(err: BaseException) -> int:
    """A bug: one line (``JAXLRL_DEBUG=1`` shows the traceback); exit 1."""
    if os.environ.get("JAXLRL_DEBUG"):
        raise err
    first = (str(err).strip().splitlines() or [""])[0][:300]
    print(
        f"{_command[0]}: internal error (please report; JAXLRL_DEBUG=1 shows the "
        f"traceback): {type(err).__name__}: {first}",
        file=sys.stderr,
    )
    return 1


#: Largest seed accepted (NumPy's and JAX's seeds are 64-bit signed integers here).
MAX_SEED = 2**63 - 1


def _check_seeds(args: argparse.Namespace) -> None:
    """Every ``*seed`` argument within ``[0, MAX_SEED]`` (before any work)."""
    from jaxlrl.errors import JaxlrlError

    for name, value in vars(args).items():
        if name.endswith("seed") and isinstance(value, int) and not 0 <= value <= MAX_SEED:
            raise JaxlrlError(
                f"expected an integer in [0, 2^63 - 1], got {value}",
                field="--" + name.replace("_", "-"),
            )


def _main(argv: list[str] | None) -> int:
    os.environ.setdefault("MPLBACKEND", "Agg")  # figures are written to files, never shown
    from jaxlrl import runtime
    from jaxlrl.errors import JaxlrlError

    try:
        runtime.check_environment()  # before XLA or matplotlib can abort on them
    except JaxlrlError as err:
        print(f"jaxlrl: error: {err}", file=sys.stderr)
        return 2
    runtime.configure()  # before the first computation initialises the XLA backend
    import logging

    # orbax logs through absl (e.g. "Metadata file does not exist" for a damaged step, which
    # the JaxlrlError names anyway): stderr keeps one line per error
    logging.getLogger("absl").setLevel(logging.CRITICAL)
    import jax

    jax.config.update("jax_enable_x64", True)

    parser = _build_parser()
    args = parser.parse_args(argv)
    _command[0] = f"jaxlrl {args.command}"
    try:
        runtime.check_backend()
        _check_seeds(args)
        code = args.func(args)
    except JaxlrlError as err:
        print(f"jaxlrl {args.command}: error: {err}", file=sys.stderr)
        _discard_refused()
        return 2
    except KeyboardInterrupt:
        print(f"jaxlrl {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(code or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
