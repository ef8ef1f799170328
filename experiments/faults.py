"""Fault harness (issue 24): what a hostile user and a faulty machine do to jaxlrl, each case
classified by its outcome.

Families: byte flips across every file of every checkpoint kind (model, fit state, policy,
policies) and of ``config.json`` / ``summary.json``; hand-edited configs; symbolic links
and folder swaps; ``--overwrite`` of folders that are not ours; special files as inputs;
motion values out of range; environment junk; concurrency (a second owner); disk full (a
size-limited filesystem when root, else ``RLIMIT_FSIZE``); kill points of ``fit``, ``plan``
and ``demo`` (SIGKILL and SIGTERM at compilation, mid-fit / mid-learning, a checkpoint step
being written, the final policy being written, the figures / exports after it), resumed
with ``--resume`` and compared with an uninterrupted run: arrays bit for bit and
``summary.json`` without its clocks (the quick mode runs one ``plan`` kill point).

Each case ends as one of

* ``clean_error`` — a :class:`jaxlrl.JaxlrlError` (or, for a process, exit 2 and one line
  on stderr, no traceback);
* ``correct`` — the result equals the expected one (an intact step used after a damaged one
  was named, a valid setting accepted, an outside folder untouched);
* ``resumed_identical`` — a killed run resumed to arrays equal bit for bit to an
  uninterrupted one;

and anything else is a ``failure`` (silent wrong result, internal error, traceback, hang,
data lost, a write outside the run folder), with the reason.

Usage: ``python experiments/faults.py [--quick] [--out FILE]``; ``--quick`` (run by
``tests/test_faults.py``) uses tiny checkpoints written directly and one small fit and plan
for its kill point; the full mode writes ``experiments/results/faults.json``; ``--only kill``
reruns the kill families and replaces their rows.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from jaxlrl import runtime

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "experiments" / "results" / "faults.json"
OUTCOMES = ("clean_error", "correct", "resumed_identical")
BOX = "target = { min = [-2, 12, 18], max = [2, 15, 23] }"
TASK = f'[[task]]\nname = "a"\n{BOX}\n'


class Failure(Exception):
    """The case ended in an outcome that is not allowed (the message says which)."""


def _env() -> dict:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("MPLBACKEND", "Agg")
    return env


def _cli(*args: str, timeout: float = 600, env: dict | None = None, cwd=None, pre=None):
    return subprocess.run(
        [sys.executable, "-m", "jaxlrl.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env or _env(),
        cwd=cwd,
        preexec_fn=pre,
    )


def _clean_process(res: subprocess.CompletedProcess, needle: str = "") -> str:
    """``clean_error`` for exit 2 with one ``jaxlrl ...: error:`` line (containing
    ``needle``); raises :class:`Failure` otherwise."""
    lines = [ln for ln in res.stderr.splitlines() if ln.strip() and "%|" not in ln]
    if res.returncode != 2 or len(lines) != 1 or " error: " not in lines[0]:
        raise Failure(f"exit {res.returncode}, stderr {res.stderr.strip()[-400:]!r}")
    if needle not in lines[0]:
        raise Failure(f"expected {needle!r} in {lines[0]!r}")
    return "clean_error"


def _expect_error(fn: Callable[[], object], needle: str = "") -> str:
    """``clean_error`` when ``fn`` raises a JaxlrlError (containing ``needle``)."""
    from jaxlrl.errors import JaxlrlError

    try:
        fn()
    except JaxlrlError as err:
        if needle not in str(err):
            raise Failure(f"expected {needle!r} in {err}") from None
        if "\n" in str(err):
            raise Failure(f"error of several lines: {err!r}") from None
        return "clean_error"
    raise Failure("accepted without a word (silent)")


def _flip(path: Path, offset: int) -> bytes:
    data = path.read_bytes()
    b = bytearray(data)
    b[offset] ^= 0x5A
    path.write_bytes(bytes(b))
    return data


def _step_files(folder: Path) -> list[tuple[int, Path]]:
    out = []
    for step in sorted(int(p.name) for p in folder.iterdir() if p.name.isdigit()):
        out += [(step, p) for p in sorted((folder / str(step)).rglob("*")) if p.is_file()]
    return out


def _offsets(path: Path) -> list[int]:
    size = path.stat().st_size
    return sorted({0, size // 2, max(size - 1, 0)}) if size else []


# ---------------------------------------------------------------------------------------
# families


def flip_cases(kind: str, folder: Path, load: Callable[[], object]) -> list[tuple[str, Callable]]:
    """One byte flipped at the start, middle and end of every file of every step of the
    checkpoint ``folder``; ``load()`` restores it (the loader of that kind)."""
    from jaxlrl import checkpoint

    steps = sorted({s for s, _ in _step_files(folder)})
    cases = []
    for step, path in _step_files(folder):
        for offset in _offsets(path):

            def case(step=step, path=path, offset=offset):
                original = _flip(path, offset)
                try:
                    with warnings.catch_warnings(record=True) as caught:
                        warnings.simplefilter("always")
                        try:
                            load()
                        except Exception as err:
                            from jaxlrl.errors import JaxlrlError

                            if isinstance(err, JaxlrlError):
                                return "clean_error"
                            raise Failure(f"{type(err).__name__}: {err}") from None
                    named = [
                        w
                        for w in caught
                        if issubclass(w.category, checkpoint.CheckpointWarning)
                        and f"step {step}" in str(w.message)
                    ]
                    if step != steps[-1]:
                        # an older step, not the one loaded: refused when asked for by name
                        return _expect_error(lambda: checkpoint.restore(folder, step=step))
                    if len(steps) > 1 and named:
                        return "correct"  # fell back to an intact older step, naming this one
                    raise Failure("damaged step loaded without a word (silent)")
                finally:
                    path.write_bytes(original)

            rel = path.relative_to(folder)
            cases.append((f"flip {kind} {rel} @{offset}", case))
    return cases


def run_file_cases(run: Path) -> list[tuple[str, Callable]]:
    """Byte flips and hand edits of ``config.json`` / ``summary.json`` of a run folder."""
    from jaxlrl.pipeline.rundir import RunDir

    cases = []
    for name, read in (
        ("config.json", lambda: RunDir.open(run).read_config()),
        ("summary.json", lambda: RunDir.open(run).read_summary()),
    ):
        path = run / name
        if not path.is_file():
            continue
        size = path.stat().st_size
        for offset in sorted({0, 1, size // 4, size // 2, 3 * size // 4, size - 2, size - 1}):

            def case(path=path, offset=offset, read=read):
                original = _flip(path, offset)
                try:
                    return _expect_error(read)
                finally:
                    path.write_bytes(original)

            cases.append((f"flip {name} @{offset}", case))
    edits = {
        "grid_shape swapped": lambda c: c["config"].update(
            grid_shape=c["config"]["grid_shape"][::-1]
        ),
        "gamma": lambda c: c["config"]["learner"].update(gamma=0.5),
        "target_reward": lambda c: c["config"]["reward"].update(
            target_reward=c["config"]["reward"]["target_reward"] + 1
        ),
        "seeds": lambda c: c["config"].update(seeds=c["config"]["seeds"] + 1),
        "model folder": lambda c: c.update(model="/elsewhere/model"),
        "task box": lambda c: c["tasks"]["task"][0]["target"].update(min=[-3, 12, 18]),
        "fit_iters": lambda c: c["config"].update(fit_iters=7),
        "unknown key": lambda c: c["config"].update(banana=1),
    }
    for what, edit in edits.items():

        def case(edit=edit):
            path = run / "config.json"
            original = path.read_bytes()
            content = json.loads(original)
            try:
                edit(content)
            except (KeyError, IndexError, TypeError):
                return "correct"  # the field is not in this config: nothing to edit
            path.write_text(json.dumps(content, indent=2))
            try:
                return _expect_error(lambda: RunDir.open(run).read_config())
            finally:
                path.write_bytes(original)

        cases.append((f"edit config.json {what}", case))
    return cases


def link_cases(base: Path) -> list[tuple[str, Callable]]:
    """Symbolic links planted in a run folder, the folder replaced mid-run, ``--overwrite``
    of folders that are not ours: refused, and nothing outside written or deleted."""
    return _symlink_cases(base) + _swap_cases(base) + _overwrite_cases(base)


def _config_and_tasks():
    from jaxlrl.pipeline import PlanConfig, demo_task_file

    return PlanConfig(seeds=2, grid_shape=(10, 8)), demo_task_file(seeds=2)


def _symlink_cases(base: Path) -> list[tuple[str, Callable]]:
    """Each sub-folder of a run folder replaced by a link to an outside folder."""
    from jaxlrl.pipeline import RunDir

    cfg, tf = _config_and_tasks()
    cases = []
    for entry in ("exports", "policy", "policies", "figures", "model", "fit_state", "compare"):

        def case(entry=entry):
            work = Path(tempfile.mkdtemp(dir=base))
            outside = work / "outside"
            outside.mkdir()
            (outside / "keep").write_text("mine")
            run = RunDir.create(work / "run", default_name="t")
            run.write_config(cfg, tf)
            (run.path / entry).symlink_to(outside)
            out = _expect_error(lambda: RunDir.create(run.path, default_name="t", resume=True))
            if entry != "compare":
                _expect_error(lambda: getattr(run, f"{entry}_dir"))
            if sorted(p.name for p in outside.iterdir()) != ["keep"]:
                raise Failure("wrote outside the run folder")
            return out

        cases.append((f"symlinked {entry}/ on resume", case))
    return cases


def _swap_cases(base: Path) -> list[tuple[str, Callable]]:
    """The run folder replaced by another, or deleted, under a running owner."""
    from jaxlrl.pipeline import RunDir

    cfg, tf = _config_and_tasks()

    def replaced():
        work = Path(tempfile.mkdtemp(dir=base))
        run = RunDir.create(work / "run", default_name="t")
        run.write_config(cfg, tf)
        shutil.rmtree(run.path)
        run.path.mkdir()
        out = _expect_error(lambda: run.write_json("fit.json", {"a": 1}), "deleted or replaced")
        if list(run.path.iterdir()):
            raise Failure("wrote into the replacement folder")
        return out

    def deleted():
        work = Path(tempfile.mkdtemp(dir=base))
        run = RunDir.create(work / "run", default_name="t")
        shutil.rmtree(run.path)
        out = _expect_error(lambda: run.policies_dir, "deleted or replaced")
        if run.path.exists():
            raise Failure("re-created the deleted run folder")
        return out

    return [("run folder replaced mid-run", replaced), ("run folder deleted mid-run", deleted)]


def _overwrite_target(what: str, work: Path, other: Path) -> str:
    """The ``--out`` a ``--overwrite`` case names (``what``), made under ``work``."""
    from jaxlrl.pipeline import RunDir

    if what == "a symlink":
        RunDir.create(work / "real", default_name="t")
        (work / "link").symlink_to(work / "real")
        return str(work / "link")
    return {"''": "", ".": ".", "..": ".."}.get(what, str(other))


def _overwrite_cases(base: Path) -> list[tuple[str, Callable]]:
    """``--overwrite`` of the empty path, ``.``, ``..``, the home folder, a folder with files
    and a link: refused, every canary file kept."""
    from jaxlrl.pipeline import RunDir

    cases = []
    for what in ("''", ".", "..", "the home folder", "a folder with files", "a symlink"):

        def case(what=what):
            work = Path(tempfile.mkdtemp(dir=base))
            cwd, other = work / "cwd", work / "other"
            for folder in (cwd, other):
                folder.mkdir()
            for folder in (work, cwd, other):
                (folder / "canary").write_text("alive")
            target = _overwrite_target(what, work, other)
            old_cwd, old_home = os.getcwd(), os.environ.get("HOME")
            os.chdir(cwd)
            if what == "the home folder":
                os.environ["HOME"] = str(other)
            try:
                out = _expect_error(lambda: RunDir.create(target, default_name="t", overwrite=True))
            finally:
                os.chdir(old_cwd)
                if old_home is not None:
                    os.environ["HOME"] = old_home
            if any((f / "canary").read_text() != "alive" for f in (work, cwd, other)):
                raise Failure("data lost")
            return out

        cases.append((f"--overwrite {what}", case))
    return cases


def special_file_cases(base: Path, cmu: Path | None) -> list[tuple[str, Callable]]:
    """FIFOs, devices, folders and huge files as every kind of input file."""
    from jaxlrl import motion
    from jaxlrl.pipeline.taskfile import load_task_file
    from jaxlrl.textio import read_text

    fifo = base / "fifo"
    if not fifo.exists():
        os.mkfifo(fifo)
    sock_dir = base / "adir"
    sock_dir.mkdir(exist_ok=True)
    skeleton = motion.load_asf(cmu / "13.asf") if cmu else None
    readers = {
        "task file": lambda p: load_task_file(p),
        "ASF": lambda p: motion.load_asf(p),
        "BVH": lambda p: motion.load_bvh(p),
        "run JSON": lambda p: read_text(p, "run config", max_bytes=1024),
    }
    if skeleton is not None:
        readers["AMC"] = lambda p: motion.load_amc(p, skeleton)
    cases = []
    for what, read in readers.items():
        for path in (fifo, Path("/dev/zero"), Path("/dev/null"), Path("/dev/urandom"), sock_dir):

            def case(read=read, path=path):
                t0 = time.perf_counter()
                out = _expect_error(lambda: read(path))
                if time.perf_counter() - t0 > 5:
                    raise Failure("took more than 5 s (a hang in the making)")
                return out

            cases.append((f"{what} = {path.name}", case))
    return cases


def motion_range_cases(base: Path, cmu: Path | None) -> list[tuple[str, Callable]]:
    """Motion values outside their physical range, with the line named."""
    from jaxlrl import motion

    cases = []
    bvh_head = (
        "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Xposition Yposition Zposition\n"
        "  End Site\n  {\n    OFFSET 0 1 0\n  }\n}\nMOTION\nFrames: 1\n"
    )
    for ft, row in (
        ("5e-324", "0 0 0"),
        ("0", "0 0 0"),
        ("1e9", "0 0 0"),
        ("0.033", "1e308 0 0"),
        ("0.033", "0 -1e7 0"),
        ("0.033", "0 nan 0"),
    ):

        def case(ft=ft, row=row):
            p = base / f"r{abs(hash((ft, row)))}.bvh"
            p.write_text(bvh_head + f"Frame Time: {ft}\n{row}\n")
            return _expect_error(lambda: motion.load_bvh(p), ":13" if row == "0 0 0" else ":14")

        cases.append((f"BVH Frame Time {ft} row {row}", case))
    if cmu is not None:
        sk = motion.load_asf(cmu / "13.asf")
        lines = (cmu / "13_17.amc").read_text().splitlines()
        lines = lines[: lines.index("4")]
        for value in ("1e308", "-1e7", "inf", "nan", "1e6", "1e300"):

            def case(value=value):
                rows = list(lines)
                k = next(i for i, ln in enumerate(rows) if ln.startswith("rtibia"))
                rows[k] = f"rtibia {value}"
                p = base / f"v{value}.amc"
                p.write_text("\n".join(rows) + "\n")
                if value == "1e6":  # the edge of the range: accepted
                    y = motion.load_amc(p, sk)
                    if not np.all(np.isfinite(y)):
                        raise Failure("non-finite frames accepted")
                    return "correct"
                return _expect_error(lambda: motion.load_amc(p, sk), f":{k + 1}")

            cases.append((f"AMC value {value}", case))
    return cases


def env_cases(*, probe_xla: bool) -> list[tuple[str, Callable]]:
    """Environment junk refused by name; valid settings accepted."""
    junk = [
        ("MPLBACKEND", "banana"),
        ("MPLBACKEND", "../../etc"),
        ("JAX_PLATFORMS", "banana"),
        ("JAX_PLATFORMS", "cpu,banana"),
    ]
    fine = [("MPLBACKEND", "Agg"), ("MPLBACKEND", "svg"), ("JAX_PLATFORMS", "cpu")]
    if probe_xla:
        junk += [("XLA_FLAGS", "--xla_bogus_flag=1"), ("XLA_FLAGS", "--xla_cpu_bogus")]
    cases = []
    for var, value in junk + fine:

        def case(var=var, value=value, ok=(var, value) in fine):
            old = os.environ.get(var)
            os.environ[var] = value
            try:
                if ok:
                    runtime.check_environment()
                    return "correct"
                return _expect_error(runtime.check_environment, var)
            finally:
                if old is None:
                    os.environ.pop(var, None)
                else:
                    os.environ[var] = old

        cases.append((f"env {var}={value}", case))
    return cases


def _hold(folder: Path):
    """A forked first owner of ``folder`` (file operations only, no JAX in the child): returns
    ``(pid, release)`` once it holds the lock; ``release()`` ends it."""
    from jaxlrl.pipeline.rundir import RunDir

    ready_r, ready_w = os.pipe()
    stop_r, stop_w = os.pipe()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # "fork() with threads": no JAX here
        pid = os.fork()
    if pid == 0:  # the child
        try:
            os.close(ready_r)
            os.close(stop_w)
            RunDir.create(folder, default_name="t")
            os.write(ready_w, b"r")
            os.read(stop_r, 1)
        finally:
            os._exit(0)
    os.close(ready_w)
    os.close(stop_r)
    ok = os.read(ready_r, 1) == b"r"
    os.close(ready_r)

    def release():
        os.close(stop_w)
        os.waitpid(pid, 0)

    if not ok:
        release()
        raise Failure("the owner did not start")
    return pid, release


def concurrency_cases(base: Path) -> list[tuple[str, Callable]]:
    """A second owner of a run folder is refused, naming the first's PID, in every mode."""
    from jaxlrl.pipeline.rundir import RunDir

    cases = []
    for mode in ("fresh", "resume", "overwrite"):

        def case(mode=mode):
            folder = Path(tempfile.mkdtemp(dir=base)) / "run"
            pid, release = _hold(folder)
            try:
                if mode != "fresh":
                    (folder / "config.json").write_text("{}")
                kw = {"resume": mode == "resume", "overwrite": mode != "resume"}
                return _expect_error(
                    lambda: RunDir.create(folder, default_name="t", **kw), f"PID {pid}"
                )
            finally:
                release()

        cases.append((f"second owner ({mode})", case))
    return cases


@contextlib.contextmanager
def _tmpfs(at: Path, options: str):
    """A tmpfs mounted at ``at`` for the block (root only), unmounted after."""
    at.mkdir(parents=True, exist_ok=True)
    subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(at)], check=True)
    try:
        yield at
    finally:
        _unmount(at)


def disk_full_cases(base: Path, *, full: bool) -> list[tuple[str, Callable]]:
    """A full disk: a 300 kB tmpfs when root (else ``RLIMIT_FSIZE``): one clean line; a
    read-only working folder for ``inspect --out``."""
    from jaxlrl.textio import write_text_atomic

    cases = []
    root = os.geteuid() == 0 and shutil.which("mount") is not None

    def limit_fsize():
        resource.setrlimit(resource.RLIMIT_FSIZE, (1 << 20, 1 << 20))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    if root:

        def atomic():
            with _tmpfs(base / "small_a", "size=300k") as mount:
                return _expect_error(lambda: write_text_atomic(mount / "big.json", "x" * 2**22))

        cases.append(("disk full: atomic write (tmpfs 300 kB)", atomic))
    if root and full:

        def fit_cli():
            with _tmpfs(base / "small_f", "size=300k") as mount:
                res = _cli(
                    *("fit", "--synthetic", "--variations", "3", "--iters", "4"),
                    *("--out", str(mount / "fit")),
                )
                return _clean_process(res, "disk full")

        cases.append(("disk full: jaxlrl fit (tmpfs 300 kB)", fit_cli))

        def read_only_cwd():
            with _tmpfs(base / "ro", "size=1m,ro") as ro:
                res = _cli("inspect", "--synthetic", "--out", "figs", cwd=ro)
                return _clean_process(res, "Read-only file system")

        cases.append(("inspect --out in a read-only working folder", read_only_cwd))
    elif full:

        def fit_ulimit():
            res = _cli(
                *("fit", "--synthetic", "--variations", "3", "--iters", "4"),
                *("--out", str(base / "fit_fsize")),
                pre=limit_fsize,
            )
            return _clean_process(res, "disk full")

        cases.append(("disk full: jaxlrl fit (ulimit -f 1 MiB)", fit_ulimit))
    return cases


def _unmount(mount: Path) -> str:
    subprocess.run(["umount", str(mount)], capture_output=True)
    return "correct"


def kill_cases(base: Path) -> list[tuple[str, Callable]]:
    """``fit`` SIGKILLed after its first / second checkpoint step, resumed with
    ``--resume``, compared bit for bit with an uninterrupted fit."""
    import jax

    from jaxlrl import latent

    args = ("fit", "--synthetic", "--variations", "3", "--iters", "40", "--chunk-iters", "10")
    ref_dir = base / "kill_ref"

    def reference():
        if not ref_dir.exists():
            res = _cli(*args, "--out", str(ref_dir))
            if res.returncode != 0:
                raise Failure(f"reference fit failed: {res.stderr[-300:]}")
        return latent.load_model(ref_dir / "model")[0]

    cases = []
    for after in (1, 2):

        def case(after=after):
            ref = reference()
            out = base / f"kill_{after}"
            proc = subprocess.Popen(
                [sys.executable, "-m", "jaxlrl.cli", *args, "--out", str(out)],
                env=_env(),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            state = out / "fit_state"
            t0 = time.perf_counter()
            while proc.poll() is None and time.perf_counter() - t0 < 600:
                steps = [p for p in state.iterdir() if p.name.isdigit()] if state.is_dir() else []
                if len(steps) >= min(after, 2) and (after < 4 or (out / "model").exists()):
                    break
                time.sleep(0.002)
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
            res = _cli(*args, "--out", str(out), "--resume")
            if res.returncode != 0:
                raise Failure(f"resume failed: {res.stderr[-300:]}")
            got = latent.load_model(out / "model")[0]
            for name, a in ref.arrays._asdict().items():
                pairs = zip(
                    jax.tree_util.tree_leaves(a),
                    jax.tree_util.tree_leaves(getattr(got.arrays, name)),
                )
                if not all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in pairs):
                    raise Failure(f"resumed model differs in {name}")
            return "resumed_identical"

        cases.append((f"kill fit after checkpoint event {after}", case))
    return cases


#: summary / fit.json keys that are clocks (or the folder's own path): left out of the
#: bit-identical comparison of a resumed run with the uninterrupted one
CLOCK_KEYS = ("wall_s", "plan_wall_s", "fit_s", "fit_seconds", "timings", "out")


def _clockless(value, run: Path):
    """``value`` (a JSON tree) without its clocks, the run folder's path made relative."""
    if isinstance(value, dict):
        return {k: _clockless(v, run) for k, v in value.items() if k not in CLOCK_KEYS}
    if isinstance(value, list):
        return [_clockless(v, run) for v in value]
    if isinstance(value, str):
        return value.replace(str(run), "<run>")
    return value


def _same_json(name: str, got: Path, ref: Path) -> None:
    """Raises :class:`Failure` unless ``got/name`` equals ``ref/name`` minus the clocks."""
    a = _clockless(json.loads((got / name).read_text()), got)
    b = _clockless(json.loads((ref / name).read_text()), ref)
    if a != b:
        diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        raise Failure(f"resumed {name} differs from the uninterrupted run's in {diff}")


class KillBench:
    """The reference runs of the ``plan`` / ``demo`` kill cases, made on first use and shared:
    a small fit, a task file, an uninterrupted plan and demo (``experiments/kill_resume.py``'s
    setup; a JAX compilation cache shared by the children keeps them short)."""

    def __init__(self, base: Path):
        import kill_resume as K  # experiments/ is this script's folder

        self.K, self.work, self.case = K, base / "kills", K.make_case(True)
        self.cache, self._refs = self.work / "jax-cache", None

    def refs(self) -> dict:
        if self._refs is None:
            self.work.mkdir(exist_ok=True)
            self._refs = self.K.setup(self.work, self.case, self.cache)
        return self._refs

    def argv(self, kind: str, out: Path, resume: bool) -> list[str]:
        if kind != "demo":
            return self.K.argv_for(kind, self.case, out, resume)
        demo = ("demo", "--fit-iters", "30", "--variations", "2", "--seeds", "2")
        demo += ("--episodes", "60", "--grid", "12", "10", "--max-move-step", "none")
        return [*demo, "--no-animate", "--json", "--out", str(out)] + ["--resume"] * resume

    def demo_ref(self) -> Path:
        out = self.work / "ref-demo"
        if not (out / "summary.json").is_file():
            child = self.K.Child(self.argv("demo", out, False), self.cache)
            if child.wait() != 0:
                raise Failure(f"reference demo failed: {child.tail()}")
        return out


def _after_policy(child, out: Path, timeout: float = 300) -> bool:
    """Waits until the final policy is written and the figures / exports stage has begun
    (``summary.json`` not yet there); ``False`` when the child ended first."""
    end = time.perf_counter() + timeout
    while time.perf_counter() < end and child.alive():
        if any(p.name.isdigit() for p in (out / "policy").glob("*")):
            return not (out / "summary.json").exists()
        time.sleep(0.001)
    return False


#: the jitted learner block a plan compiles first (its ``JAX_LOG_COMPILES`` line)
PLAN_JIT = "_block_step"


def _in_compilation(child, out: Path, timeout: float = 300) -> bool:
    """Waits until XLA compiles the plan's learner block and lets 0.3 s of that compilation
    pass (an empty compilation cache: seconds long); ``False`` when the child ended first."""
    end = time.perf_counter() + timeout
    while time.perf_counter() < end and child.alive():
        if any("Compiling" in ln and PLAN_JIT in ln for ln in list(child.err)):
            time.sleep(0.3)
            return True
        time.sleep(0.001)
    return False


def _kill_once(bench: KillBench, kind: str, event: str, out: Path, resume: bool) -> None:
    """One run of ``kind`` killed at ``event`` (``Failure`` when it ended before it). Events
    of :func:`kill_resume.kill_at` on the policy checkpoints, or on the fit's with ``-fit``
    (``demo``); ``compile``: in the learner block's XLA compilation; ``exports``: after the
    final policy, in the figures / exports stage."""
    K = bench.K
    cache = out.parent / f"cache-{out.name}" if event == "compile" else bench.cache
    child = K.Child(bench.argv(kind, out, resume), cache)
    if event in ("exports", "compile"):
        landed = (_after_policy if event == "exports" else _in_compilation)(child, out)
        landed = landed and child.alive()
        if landed:
            child.kill()
    else:
        stage = "fit" if event.endswith("-fit") else "plan"
        ckpt, final = K.paths(stage, out)
        landed = K.kill_at(child, event.removesuffix("-fit"), ckpt, final, stage) is not None
    if event == "compile":
        shutil.rmtree(cache, ignore_errors=True)
    if not landed:
        rc = child.wait()
        raise Failure(f"the run ended (exit {rc}) before the kill point {event}: {child.tail()}")
    if child.proc.returncode not in (-signal.SIGKILL, -signal.SIGTERM, 143):
        raise Failure(f"killed run exit {child.proc.returncode}: {child.tail()}")


def _resumed_identical(bench: KillBench, kind: str, out: Path, ref: Path) -> str:
    """Resumes ``out`` to the end and compares it with ``ref``: every array of the policy
    (and, for ``demo``, the model) bit for bit, ``summary.json`` minus its clocks."""
    K = bench.K
    child = K.Child(bench.argv(kind, out, True), bench.cache)
    if child.wait() != 0:
        raise Failure(f"resume failed: {child.tail()}")
    for what in ("plan", "fit") if kind == "demo" else ("plan",):
        same, bad = K.bit_equal(K.final_arrays(what, ref), K.final_arrays(what, out))
        if not same:
            raise Failure(f"resumed {what} arrays differ: {bad[:5]}")
    checked = K.check_dirs([out / "policies", out / "policy", out / "fit_state", out / "model"])
    if not checked["ok"]:
        raise Failure(f"a checkpoint step does not restore: {checked['errors'][:2]}")
    _same_json("summary.json", out, ref)
    return "resumed_identical"


#: (command, kill events in turn, signal): stage boundaries (compilation, a checkpoint step
#: being written, the final policy being written, the figures / exports after it) and
#: mid-learning / mid-fit, by SIGKILL and by SIGTERM
PLAN_KILLS = [
    ("plan", ev, sig)
    for sig in ("KILL", "TERM")
    for ev in (("compile",), ("mid",), ("save",), ("final_save",), ("exports",), ("mid", "mid2"))
]
DEMO_KILLS = [
    ("demo", ("mid-fit",), "KILL"),
    ("demo", ("save-fit", "mid"), "TERM"),
    ("demo", ("exports",), "KILL"),
]
QUICK_KILLS = [("plan", ("mid",), "TERM")]


def plan_kill_cases(base: Path, points) -> list[tuple[str, Callable]]:
    """``plan`` / ``demo`` killed at each point (resumed in between), resumed to the end,
    compared with the uninterrupted run (:func:`_resumed_identical`)."""
    bench = KillBench(base)
    cases = []
    for i, (kind, events, sig) in enumerate(points):

        def case(kind=kind, events=events, sig=sig, i=i):
            bench.refs()
            ref = bench.demo_ref() if kind == "demo" else bench.work / "ref-plan"
            out = bench.work / f"{kind}-{i}"
            bench.K.KILL_SIGNAL[0] = getattr(signal, f"SIG{sig}")
            try:
                for k, event in enumerate(events):
                    _kill_once(bench, kind, event, out, resume=k > 0)
            finally:
                bench.K.KILL_SIGNAL[0] = signal.SIGKILL
            return _resumed_identical(bench, kind, out, ref)

        cases.append((f"kill {kind} SIG{sig} at {'+'.join(events)}", case))
    return cases


# ---------------------------------------------------------------------------------------
# fixtures: tiny checkpoints (quick) or a real fit + plan (full)


def quick_fixtures(base: Path) -> list[tuple[str, Callable]]:
    """A small checkpoint of two steps and a run folder with config and summary."""
    from jaxlrl import checkpoint
    from jaxlrl.pipeline import PlanConfig, RunDir, demo_task_file

    ck = base / "ck"
    for step in (1, 2):
        checkpoint.save(ck, step, {"q": np.arange(12.0).reshape(3, 4) * step}, {"step": step})
    one = base / "one"
    checkpoint.save(one, 0, {"x": np.ones(5)}, {"n": 1})
    run = RunDir.create(base / "run", default_name="t")
    run.write_config(PlanConfig(seeds=2, grid_shape=(10, 8)), demo_task_file(seeds=2))
    run.write_summary({"tasks": [{"name": "a", "success_rate": 1.0}], "wall_s": 1.0})
    return (
        flip_cases("checkpoint(2 steps)", ck, lambda: checkpoint.restore(ck))
        + flip_cases("checkpoint(1 step)", one, lambda: checkpoint.restore(one))
        + run_file_cases(run.path)
    )


def full_fixtures(base: Path) -> list[tuple[str, Callable]]:
    """A real ``jaxlrl fit`` and ``jaxlrl plan`` (SARSA with checkpoints) and their loaders."""
    from jaxlrl import checkpoint, latent
    from jaxlrl.pipeline import load_run

    fit = base / "fit"
    res = _cli(
        *("fit", "--synthetic", "--variations", "3", "--iters", "30", "--chunk-iters", "10"),
        *("--out", str(fit)),
    )
    if res.returncode != 0:
        raise RuntimeError(f"fixture fit failed: {res.stderr[-400:]}")
    tasks = base / "t.toml"
    tasks.write_text(TASK)
    run = base / "run"
    res = _cli(
        *("plan", "--model", str(fit), "--tasks", str(tasks), "--grid", "30", "24"),
        *("--seeds", "2", "--episodes", "60", "--max-move-step", "none", "--no-animate"),
        *("--out", str(run)),
    )
    if res.returncode != 0:
        raise RuntimeError(f"fixture plan failed: {res.stderr[-400:]}")
    cases = flip_cases("model", fit / "model", lambda: latent.load_model(fit / "model"))
    cases += flip_cases(
        "fit_state", fit / "fit_state", lambda: checkpoint.restore(fit / "fit_state")
    )
    cases += flip_cases("policy", run / "policy", lambda: load_run(run))
    if (run / "policies").is_dir():
        cases += flip_cases(
            "policies", run / "policies", lambda: checkpoint.restore(run / "policies")
        )
    cases += run_file_cases(run)
    return cases


# ---------------------------------------------------------------------------------------


def run_cases(cases: list[tuple[str, Callable]]) -> list[dict]:
    rows = []
    for name, case in cases:
        t0 = time.perf_counter()
        try:
            outcome, detail = case(), ""
        except Failure as err:
            outcome, detail = "failure", str(err)
        except Exception as err:  # an internal error of jaxlrl (or of the harness)
            outcome, detail = "failure", f"internal: {type(err).__name__}: {str(err)[:300]}"
        if outcome not in OUTCOMES:
            outcome, detail = "failure", detail or f"unexpected outcome {outcome!r}"
        if name.startswith("_"):
            continue
        rows.append(
            {"case": name, "outcome": outcome, "detail": detail, "s": time.perf_counter() - t0}
        )
    return rows


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="the small mode (CI): no fits")
    p.add_argument("--out", type=Path, default=None, help=f"JSON written (default {RESULTS})")
    p.add_argument(
        "--only",
        choices=("kill",),
        default=None,
        help="rerun one family and replace its rows in the existing JSON (the rest kept)",
    )
    args = p.parse_args(argv)
    os.environ.setdefault("MPLBACKEND", "Agg")
    runtime.configure()
    import logging

    logging.getLogger("absl").setLevel(logging.CRITICAL)  # orbax's own lines on damage
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxlrl.paths import cmu_dir

    cmu = cmu_dir() if (cmu_dir() / "13.asf").is_file() else None
    t0 = time.perf_counter()
    if args.only == "kill":
        return _rerun_kill(args.out or RESULTS, t0)
    with tempfile.TemporaryDirectory(prefix="jaxlrl-faults-") as tmp:
        base = Path(tmp)
        cases = quick_fixtures(base) if args.quick else full_fixtures(base)
        cases += link_cases(base)
        cases += special_file_cases(base, cmu)
        cases += motion_range_cases(base, cmu)
        cases += env_cases(probe_xla=not args.quick)
        cases += concurrency_cases(base)
        cases += disk_full_cases(base, full=not args.quick)
        if not args.quick:
            cases += kill_cases(base)
        cases += plan_kill_cases(base, QUICK_KILLS if args.quick else PLAN_KILLS + DEMO_KILLS)
        rows = run_cases(cases)
    counts = {k: sum(r["outcome"] == k for r in rows) for k in (*OUTCOMES, "failure")}
    result = {
        "mode": "quick" if args.quick else "full",
        "cases": len(rows),
        "counts": counts,
        "failures": [r for r in rows if r["outcome"] == "failure"],
        "wall_s": time.perf_counter() - t0,
        "loadavg": Path("/proc/loadavg").read_text().split()[:3],
        "rows": rows,
    }
    out = args.out or (None if args.quick else RESULTS)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=1))
    print(json.dumps({k: result[k] for k in ("mode", "cases", "counts", "wall_s")}))
    for r in result["failures"]:
        print(f"FAILURE {r['case']}: {r['detail']}")
    return result


def _summary(rows: list[dict]) -> dict:
    counts = {k: sum(r["outcome"] == k for r in rows) for k in (*OUTCOMES, "failure")}
    return {
        "cases": len(rows),
        "counts": counts,
        "failures": [r for r in rows if r["outcome"] == "failure"],
    }


def _rerun_kill(path: Path, t0: float) -> dict:
    """``--only kill``: the kill family run again, its rows replaced in ``path``."""
    result = json.loads(path.read_text())
    with tempfile.TemporaryDirectory(prefix="jaxlrl-faults-") as tmp:
        kills = kill_cases(Path(tmp)) + plan_kill_cases(Path(tmp), PLAN_KILLS + DEMO_KILLS)
        fresh = run_cases(kills)
    rows = [r for r in result["rows"] if not r["case"].startswith("kill ")] + fresh
    result.update(_summary(rows), rows=rows)
    result.setdefault("reruns", []).append(
        {
            "family": "kill",
            "wall_s": time.perf_counter() - t0,
            "loadavg": Path("/proc/loadavg").read_text().split()[:3],
        }
    )
    path.write_text(json.dumps(result, indent=1))
    print(json.dumps({k: result[k] for k in ("mode", "cases", "counts")}))
    for r in result["failures"]:
        print(f"FAILURE {r['case']}: {r['detail']}")
    return result


if __name__ == "__main__":
    sys.exit(1 if main()["failures"] else 0)
