"""Building the native CPU kernels (``latent/gp_ffi.cc``, ``rl/sarsa_ffi.cc``) once per machine.

Both kernels are compiled the same way: with ``$CXX`` (default ``c++``) against the XLA FFI
headers that ship with jaxlib, into a cache folder (``$JAXLRL_CACHE_DIR``, else
``$XDG_CACHE_HOME/jaxlrl``, else ``~/.cache/jaxlrl``; a per-user temporary folder when that
one is not writable), under a name keyed by a hash of the source, the compiler command and
the jaxlib version, and published atomically so that concurrent builders each leave a
complete file. ``$JAXLRL_NATIVE=0`` switches both kernels off. This module is the one place
of that logic (``latent`` and ``rl`` do not import each other).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

__all__ = ["NativeUnavailable", "build_library", "build_folders", "cache_dir", "native_disabled"]

DISABLE_ENV = "JAXLRL_NATIVE"
CACHE_ENV = "JAXLRL_CACHE_DIR"
BUILD_TIMEOUT_S = 300


class NativeUnavailable(Exception):
    """A native kernel cannot be built or loaded here (the message says why)."""


def cache_dir() -> Path:
    """``$JAXLRL_CACHE_DIR``, else ``$XDG_CACHE_HOME/jaxlrl``, else ``~/.cache/jaxlrl``."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "jaxlrl"


def build_folders() -> list[Path]:
    """The cache folder, then a per-user temporary one (read-only homes, sandboxes)."""
    uid = getattr(os, "getuid", lambda: 0)()
    return [cache_dir(), Path(tempfile.gettempdir()) / f"jaxlrl-{uid}"]


def native_disabled() -> bool:
    """Whether ``$JAXLRL_NATIVE`` switches the native kernels off (0, false, no, off)."""
    return os.environ.get(DISABLE_ENV, "1").strip().lower() in ("0", "false", "no", "off")


def build_library(source: Path, command: Callable[[Path], list[str]], key: Sequence[bytes]) -> Path:
    """The shared library of ``source``: from a build folder, else compiled into one.

    Args:
      source: the C++ file.
      command: the compiler command that writes the library to its argument.
      key: further bytes the library depends on (jaxlib version, platform).

    Raises:
      NativeUnavailable: no writable folder, no compiler, or the compiler failed (the
        message has the last lines of its output).
    """
    digest = hashlib.sha256()
    for part in (source.read_bytes(), " ".join(command(Path("OUT"))).encode(), *key):
        digest.update(part + b"\0")
    name = f"{source.stem}-{digest.hexdigest()[:16]}.so"
    folders = build_folders()
    for folder in folders:
        if (folder / name).is_file():
            return folder / name
    errors = []
    for folder in folders:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd, tmp_name = tempfile.mkstemp(prefix=f".{source.stem}-", suffix=".so", dir=folder)
            os.close(fd)
            break
        except OSError as e:
            errors.append(f"{folder}: {e}")
    else:
        raise NativeUnavailable(f"no writable build folder ({'; '.join(errors)}; set {CACHE_ENV})")
    tmp = Path(tmp_name)
    cmd = command(tmp)
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    except (OSError, subprocess.TimeoutExpired) as e:
        tmp.unlink(missing_ok=True)
        raise NativeUnavailable(f"cannot run the C++ compiler {cmd[0]!r}: {e} (set CXX)") from e
    if proc.returncode != 0:
        tmp.unlink(missing_ok=True)
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
        raise NativeUnavailable(
            f"{cmd[0]} failed on {source.name} (exit {proc.returncode}): " + " | ".join(tail)
        )
    path = folder / name
    os.replace(tmp, path)  # atomic: concurrent builders each publish a complete file
    return path
