"""Building and loading the native CPU kernels (``latent/gp_ffi.cc``, ``rl/sarsa_ffi.cc``).

Both kernels are compiled the same way: with ``$CXX`` (default ``c++``) against the XLA FFI
headers that ship with jaxlib, into a build folder (``$JAXLRL_CACHE_DIR``, else
``$XDG_CACHE_HOME/jaxlrl``, else ``~/.cache/jaxlrl``; a per-user temporary folder when that
one cannot be used), under a name keyed by a hash of the source, the compiler command and
the jaxlib version, and published atomically so that concurrent builders each leave a
complete file. ``$JAXLRL_NATIVE=0`` switches both kernels off.

A library is loaded only from a trusted place: its folder must be owned by this user and
not writable by group or others (folders this module creates are made ``0700``), the file
likewise, and its SHA-256 must equal the one recorded beside it (``<name>.sha256``) when it
was built. A folder that fails is skipped (the next one is tried); a file that fails is
rebuilt; when no folder can be trusted the kernel is unavailable and the reason is one line
(the slower route is used). This module is the one place of that logic (``latent`` and
``rl`` do not import each other).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import stat
import subprocess
import tempfile
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import jax

__all__ = [
    "NativeUnavailable",
    "build_folders",
    "build_library",
    "cache_dir",
    "load_library",
    "native_disabled",
    "trust_problem",
]

DISABLE_ENV = "JAXLRL_NATIVE"
CACHE_ENV = "JAXLRL_CACHE_DIR"
BUILD_TIMEOUT_S = 300
#: Suffix of the file that records a library's SHA-256 at build time.
HASH_SUFFIX = ".sha256"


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
    return [cache_dir(), Path(tempfile.gettempdir()) / f"jaxlrl-{os.getuid()}"]


def native_disabled() -> bool:
    """Whether ``$JAXLRL_NATIVE`` switches the native kernels off (0, false, no, off)."""
    return os.environ.get(DISABLE_ENV, "1").strip().lower() in ("0", "false", "no", "off")


def trust_problem(path: Path, *, folder: bool) -> str | None:
    """Why ``path`` may not be trusted (``None``: it may): it must be a real folder (or
    regular file), not a symbolic link, owned by this user, not writable by group/others."""
    try:
        st = os.lstat(path)
    except OSError as err:
        return f"{path}: {err.strerror}"
    kind_ok = stat.S_ISDIR(st.st_mode) if folder else stat.S_ISREG(st.st_mode)
    if not kind_ok:
        return f"{path} is not a {'folder' if folder else 'regular file'}"
    if st.st_uid != os.getuid():
        return f"{path} is owned by uid {st.st_uid}, not by this user (uid {os.getuid()})"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"{path} is writable by group or others (mode {stat.S_IMODE(st.st_mode):04o})"
    return None


def _safe_folder(folder: Path) -> str | None:
    """Creates ``folder`` (0700) if missing; returns why it cannot be used, or ``None``."""
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as err:
        return f"{folder}: {err.strerror or err}"
    return trust_problem(folder, folder=True)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    with os.fdopen(fd, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _verified(lib: Path) -> str | None:
    """Why the built ``lib`` may not be loaded (``None``: it may): both it and its recorded
    hash are trusted files, and the hash matches."""
    record = lib.with_name(lib.name + HASH_SUFFIX)
    for p in (lib, record):
        why = trust_problem(p, folder=False)
        if why:
            return why
    try:
        expected = record.read_text().strip()
        actual = _sha256(lib)
    except OSError as err:
        return f"{lib}: {err.strerror}"
    return None if actual == expected else f"{lib} does not match its recorded SHA-256"


def _publish(folder: Path, name: str, tmp: Path) -> Path:
    """Records ``tmp``'s hash and renames both into place (atomic: concurrent builders
    each publish a complete pair)."""
    os.chmod(tmp, 0o700)
    fd, rec_name = tempfile.mkstemp(prefix=f".{name}-", suffix=HASH_SUFFIX, dir=folder)
    with os.fdopen(fd, "w") as fh:
        fh.write(_sha256(tmp) + "\n")
    path = folder / name
    os.replace(rec_name, folder / (name + HASH_SUFFIX))
    os.replace(tmp, path)
    return path


def build_library(source: Path, command: Callable[[Path], list[str]], key: Sequence[bytes]) -> Path:
    """The shared library of ``source``: from a trusted build folder, else compiled into one.

    Args:
      source: the C++ file.
      command: the compiler command that writes the library to its argument.
      key: further bytes the library depends on (jaxlib version, platform).

    Raises:
      NativeUnavailable: no trusted folder, no compiler, or the compiler failed (the
        message has the last lines of its output, or why each folder was refused).
    """
    digest = hashlib.sha256()
    for part in (source.read_bytes(), " ".join(command(Path("OUT"))).encode(), *key):
        digest.update(part + b"\0")
    name = f"{source.stem}-{digest.hexdigest()[:16]}.so"
    problems, usable = [], []
    for folder in build_folders():
        why = _safe_folder(folder)
        if why:
            problems.append(why)
            continue
        usable.append(folder)
        if (folder / name).exists() or (folder / name).is_symlink():
            why = _verified(folder / name)
            if why is None:
                _say(problems, folder / name)
                return folder / name
            problems.append(f"{why}; not loaded")
    if not usable:
        raise NativeUnavailable(f"no trusted build folder ({'; '.join(problems)}; set {CACHE_ENV})")
    folder = usable[0]
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{source.stem}-", suffix=".so", dir=folder)
        os.close(fd)
    except OSError as e:
        raise NativeUnavailable(f"cannot write in {folder}: {e.strerror}") from e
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
    path = _publish(folder, name, tmp)
    _say(problems, path)
    return path


def _say(problems: list[str], path: Path) -> None:
    """One line naming what was refused, when anything was, and what is used instead."""
    if problems:
        warnings.warn(
            f"jaxlrl: untrusted native-kernel files skipped ({'; '.join(problems)}); using {path}",
            RuntimeWarning,
            stacklevel=3,
        )


def load_library(
    source: Path,
    command: Callable[[str, Path], list[str]],
    key: Sequence[bytes],
    targets: Sequence[str],
) -> tuple[Path, ctypes.CDLL]:
    """Builds (or finds) the library of ``source``, loads it and registers its FFI
    ``targets`` with XLA on the CPU; call on the host, outside any trace.

    Args:
      source: the C++ file.
      command: ``command(include_dir, out)``, the compiler command.
      key: further bytes the library depends on.
      targets: exported handler names to register.

    Returns:
      ``(path, library)``.

    Raises:
      NativeUnavailable: switched off, no FFI headers, not buildable or not loadable.
    """
    if native_disabled():
        raise NativeUnavailable(f"{DISABLE_ENV}={os.environ[DISABLE_ENV]}")
    include_dir = jax.ffi.include_dir()
    if not (Path(include_dir) / "xla" / "ffi" / "api" / "ffi.h").is_file():
        raise NativeUnavailable(f"no XLA FFI headers under {include_dir}")
    path = build_library(source, lambda out: command(include_dir, out), key)
    try:
        cdll = ctypes.CDLL(str(path))
    except OSError as e:
        raise NativeUnavailable(f"cannot load {path}: {e}") from e
    for target in targets:
        jax.ffi.register_ffi_target(
            target, jax.ffi.pycapsule(getattr(cdll, target)), platform="cpu"
        )
    return path, cdll
