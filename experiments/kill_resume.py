"""Kill-and-resume harness for ``jaxlrl fit`` and ``jaxlrl plan``.

For each command: one uninterrupted reference run, then kill points, each a fresh run that
is SIGKILLed at an event (JAX compiling the main loop, mid-optimisation / mid-learning, a
checkpoint step being written, the final model / policy being written), resumed with
``--resume`` (killed again if the point lists several events) until it completes. Checks:

* the resumed run exits 0;
* its final arrays (``model.arrays`` / ``BatchResult``) equal the reference bit for bit;
* every checkpoint step in every checkpoint folder restores (right after each kill and at
  the end), and no orbax temporary folder is left behind at the end;
* a damaged newest step (a truncated or a removed file) gives a warning naming it and
  ``--resume`` falls back to the previous step, still ending bit-identical.

Kill points are event-driven (stderr lines from ``JAX_LOG_COMPILES`` and polling the
checkpoint folders every millisecond), not fixed sleeps, because the machine is shared.
A persistent compilation cache is shared by the children to keep the run short, except
for the compile kill points, which use an empty cache so the kill lands in XLA compilation.

Usage: ``python experiments/kill_resume.py [--quick] [--signal KILL|INT|TERM] [--out FILE]``
(``--signal INT``: every kill point is a Ctrl-C instead).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "experiments" / "results" / "kill_resume.json"

#: the jitted function whose compilation a "compile" kill point interrupts
MAIN_JIT = {"fit": "jit(run)", "plan": "jit(_block_step)"}


# ---------------------------------------------------------------------------------------
# running children


def _env(cache: Path | None) -> dict:
    env = dict(os.environ, JAX_LOG_COMPILES="1", PYTHONUNBUFFERED="1")
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    if cache is not None:
        env.update(
            JAX_COMPILATION_CACHE_DIR=str(cache),
            JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
            JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="-1",
        )
    return env


#: The signal a kill point sends (``--signal``): SIGKILL by default; SIGINT / SIGTERM check
#: that Ctrl-C and a polite stop leave the same resumable folders as a kill (issue 14).
KILL_SIGNAL = [signal.SIGKILL]


class Child:
    """A ``jaxlrl`` subprocess whose stderr is collected by a thread."""

    def __init__(self, argv: list[str], cache: Path | None):
        self.t0 = time.perf_counter()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "jaxlrl.cli", *argv],
            cwd=ROOT,
            env=_env(cache),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.err: list[str] = []
        self.out = ""
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self):
        for line in self.proc.stderr:
            self.err.append(line)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait(self, timeout: float = 600) -> int:
        self.out = self.proc.stdout.read()
        rc = self.proc.wait(timeout)
        self._t.join(5)
        return rc

    def kill(self) -> None:
        os.kill(self.proc.pid, KILL_SIGNAL[0])
        self.proc.wait()
        self._t.join(5)

    def stderr_has(self, s: str) -> bool:
        return any(s in line for line in list(self.err))

    def tail(self, n: int = 3) -> str:
        lines = [ln.strip() for ln in self.err if ln.strip() and "compil" not in ln.lower()]
        return " | ".join(lines[-n:])[-600:]


def _steps(d: Path) -> list[int]:
    """The complete steps in ``d``: numbered folders holding their manifest. A kill between
    orbax's commit (the folder renamed into place) and the manifest leaves a numbered folder
    that is not a step (``checkpoint.all_steps``); counting it made the damage check pick a
    folder the library does not list, whose error then named only the checkpoint folder."""
    from jaxlrl.checkpoint import MANIFEST_FILE

    if not d.is_dir():
        return []
    return sorted(
        int(p.name) for p in d.iterdir() if p.name.isdigit() and (p / MANIFEST_FILE).exists()
    )


def _tmp_dirs(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir() if "tmp" in p.name) if d.is_dir() else []


def _wait_until(child: Child, pred, timeout: float = 300, poll: float = 0.001) -> bool:
    end = time.perf_counter() + timeout
    while time.perf_counter() < end:
        if pred():
            return True
        if not child.alive():
            return False
        time.sleep(poll)
    return False


# ---------------------------------------------------------------------------------------
# kill events: each returns a description of where the kill landed, or None when the
# child finished before the event happened


def kill_at(child: Child, event: str, ckpt: Path, final: Path, kind: str) -> dict | None:
    """Waits for ``event`` in ``child`` and SIGKILLs it there."""
    info = {"event": event}
    if event == "compile":
        name = MAIN_JIT[kind]
        ok = _wait_until(child, lambda: child.stderr_has(f"Compiling {name}"))
        time.sleep(0.3)  # well inside the (seconds-long) XLA compilation
        landed = ok and not child.stderr_has(f"Finished XLA compilation of {name}")
        info["landed_in_compilation"] = bool(landed)
    elif event.startswith("mid"):  # "mid" / "mid2": during the chunk after step 1 / 2
        k = 2 if event == "mid2" else 1
        n0 = len(_steps(ckpt))
        ok = _wait_until(child, lambda: len(_steps(ckpt)) >= n0 + k and not _tmp_dirs(ckpt))
        time.sleep(0.05)
    elif event == "save":  # while an orbax tmp step folder exists in the checkpoint dir
        start = set(_tmp_dirs(ckpt)) | {str(s) for s in _steps(ckpt)}
        ok = _wait_until(child, lambda: bool(set(_tmp_dirs(ckpt)) - start))
        info["tmp_seen"] = sorted(set(_tmp_dirs(ckpt)) - start)
    elif event == "final_save":  # while the final model / policy is being written
        ok = _wait_until(
            child, lambda: final.is_dir() and (bool(_tmp_dirs(final)) or any(final.iterdir()))
        )
        info["tmp_seen"] = _tmp_dirs(final)
    else:
        raise ValueError(event)
    if not ok or not child.alive():
        return None
    child.kill()
    info["t_s"] = round(time.perf_counter() - child.t0, 2)
    info["steps_after_kill"] = _steps(ckpt)
    info["tmp_after_kill"] = _tmp_dirs(ckpt) + [f"{final.name}/{t}" for t in _tmp_dirs(final)]
    info["restorable_after_kill"] = check_dirs([ckpt])
    return info


# ---------------------------------------------------------------------------------------
# checks


def check_dirs(dirs: list[Path]) -> dict:
    """Restores every step of every folder; ``{"ok": bool, "errors": [...], "steps": n}``."""
    from jaxlrl import checkpoint

    errors, n = [], 0
    for d in dirs:
        if not d.is_dir():
            continue
        for s in checkpoint.all_steps(d):
            n += 1
            try:
                checkpoint.restore(d, None, step=s)
            except Exception as err:  # noqa: BLE001 -- reported, not raised
                errors.append(f"{d.name}/{s}: {type(err).__name__}: {str(err)[:200]}")
        try:
            if checkpoint.all_steps(d):
                checkpoint.restore(d, None, fallback=False)
        except Exception as err:  # noqa: BLE001
            errors.append(f"{d.name} newest: {type(err).__name__}: {str(err)[:200]}")
    return {"ok": not errors, "errors": errors, "steps": n}


def _flat(tree) -> dict[str, np.ndarray]:
    import jax

    leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    return {jax.tree_util.keystr(p): np.asarray(v) for p, v in leaves}


def final_arrays(kind: str, out: Path) -> dict[str, np.ndarray]:
    """Every array of the final model (``model.arrays``) or policy (``BatchResult``)."""
    if kind == "fit":
        from jaxlrl import latent

        model, _ = latent.load_model(out / "model")
        return _flat(model.arrays)
    from jaxlrl import rl

    res, _, _ = rl.load_policy(out / "policy")
    return _flat(res)


def bit_equal(a: dict, b: dict) -> tuple[bool, list[str]]:
    bad = [
        k
        for k in a
        if k not in b
        or a[k].dtype != b[k].dtype
        or a[k].shape != b[k].shape
        or a[k].tobytes() != b[k].tobytes()
    ]
    return not bad, bad


def final_checks(kind: str, out: Path, ref: dict) -> dict:
    from jaxlrl import latent, rl

    ckpts = (
        [out / "fit_state", out / "model"] if kind == "fit" else [out / "policies", out / "policy"]
    )
    restore = check_dirs(ckpts)
    try:  # the high-level loaders too
        latent.load_model(out / "model") if kind == "fit" else rl.load_policy(out / "policy")
    except Exception as err:  # noqa: BLE001
        restore["ok"] = False
        restore["errors"].append(f"loader: {err}")
    leftover = [f"{d.name}/{t}" for d in ckpts for t in _tmp_dirs(d)]
    same, differing = bit_equal(ref, final_arrays(kind, out))
    return {
        "bit_identical": same,
        "differing_fields": differing,
        "restorable": restore,
        "leftover_tmp": leftover,
    }


# ---------------------------------------------------------------------------------------
# one kill point


def argv_for(kind: str, case: dict, out: Path, resume: bool) -> list[str]:
    a = list(case["fit_args"] if kind == "fit" else case["plan_args"])
    return [kind, *a, "--out", str(out), "--json"] + (["--resume"] if resume else [])


def paths(kind: str, out: Path) -> tuple[Path, Path]:
    return (
        (out / "fit_state", out / "model") if kind == "fit" else (out / "policies", out / "policy")
    )


def kill_point(
    kind: str, case: dict, events: list[str], work: Path, cache: Path, ref: dict, name: str
) -> dict:
    """Runs, kills at each of ``events`` in turn (resuming in between), then resumes to the end."""
    out = work / name
    ckpt, final = paths(kind, out)
    cold = events[0] == "compile"
    run_cache = work / f"cache-{name}" if cold else cache
    kills, resume = [], False
    t0 = time.perf_counter()
    for ev in events:
        child = Child(argv_for(kind, case, out, resume), run_cache)
        info = kill_at(child, ev, ckpt, final, kind)
        if info is None:  # finished (or failed) before the event
            rc = child.wait()
            kills.append({"event": ev, "missed": True, "rc": rc, "stderr": child.tail()})
            if rc != 0:
                return {
                    "name": name,
                    "kind": kind,
                    "events": events,
                    "kills": kills,
                    "completed": False,
                    "resumed_cleanly": False,
                }
            break
        kills.append(info)
        resume = True
    resumes, rc, child = 0, None, None
    while resume and resumes < 3:  # the final resume(s), no kill
        child = Child(argv_for(kind, case, out, True), run_cache)
        rc = child.wait()
        resumes += 1
        if rc == 0:
            break
    completed = (rc == 0) if resume else True
    rec = {
        "name": name,
        "kind": kind,
        "events": events,
        "kills": kills,
        "resume_runs": resumes,
        "completed": completed,
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    if not completed:
        rec.update(resumed_cleanly=False, stderr=child.tail() if child else "")
        return rec
    rec.update(final_checks(kind, out, ref))
    landed = all(not k.get("missed") for k in kills)
    rec["all_kills_landed"] = landed
    rec["resumed_cleanly"] = bool(
        completed
        and rec["bit_identical"]
        and rec["restorable"]["ok"]
        and not rec["leftover_tmp"]
        and all(k.get("restorable_after_kill", {"ok": True})["ok"] for k in kills)
    )
    if cold:
        shutil.rmtree(run_cache, ignore_errors=True)
    return rec


# ---------------------------------------------------------------------------------------
# damaged checkpoints


def _damage(step_dir: Path, how: str) -> str:
    files = sorted(
        (p for p in (step_dir / "state").rglob("*") if p.is_file()), key=lambda p: -p.stat().st_size
    )
    if how == "truncate":  # the biggest array data file, cut in half
        f = files[0]
        f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    elif how == "remove_state_file":
        f = files[0]
        f.unlink()
    elif how == "remove_meta":
        f = next(p for p in (step_dir / "meta").rglob("*") if p.is_file())
        f.unlink()
    else:
        raise ValueError(how)
    return str(f.relative_to(step_dir.parent.parent))


def damage_point(
    kind: str, case: dict, how: str, work: Path, cache: Path, ref: dict, name: str
) -> dict:
    """Kills mid-run, damages the newest complete step, checks the error names it and that
    ``--resume`` falls back to the previous step and ends bit-identical."""
    from jaxlrl import checkpoint
    from jaxlrl.errors import JaxlrlError

    out = work / name
    ckpt, final = paths(kind, out)
    child = Child(argv_for(kind, case, out, False), cache)
    info = kill_at(child, "mid2", ckpt, final, kind)
    rec = {"name": name, "kind": kind, "events": ["mid2", f"damage:{how}"], "kills": [info]}
    if info is None:
        rec.update(completed=False, resumed_cleanly=False, stderr=child.tail())
        child.wait()
        return rec
    steps = _steps(ckpt)
    newest = steps[-1]
    rec["damaged_file"] = _damage(ckpt / str(newest), how)
    try:
        checkpoint.restore(ckpt, None, step=newest)
        rec["direct_error"] = None
    except JaxlrlError as err:
        rec["direct_error"] = str(err)[:400]
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        _, _, got = checkpoint.restore(ckpt, None)
    rec["fallback_step"] = got
    rec["expected_fallback_step"] = steps[-2] if len(steps) > 1 else None
    rec["warning"] = next((str(x.message)[:400] for x in w), None)
    rec["error_names_step"] = bool(rec["direct_error"]) and str(ckpt / str(newest)) in (
        rec["direct_error"] + (rec["warning"] or "")
    )
    child = Child(argv_for(kind, case, out, True), cache)
    rc = child.wait()
    rec["resume_runs"] = 1
    rec["completed"] = rc == 0
    rec["resume_stderr_warns"] = child.stderr_has("skipped damaged checkpoint step")
    if rc != 0:
        rec.update(resumed_cleanly=False, stderr=child.tail())
        return rec
    rec.update(final_checks(kind, out, ref))
    rec["resumed_cleanly"] = bool(
        rec["bit_identical"]
        and rec["restorable"]["ok"]
        and got == rec["expected_fallback_step"]
        and rec["error_names_step"]
        and not rec["leftover_tmp"]
    )
    return rec


# ---------------------------------------------------------------------------------------
# setup


def make_case(quick: bool, optimizer: str = "lbfgs") -> dict:
    iters, chunk = (20, 4) if quick else (40, 5)
    fit_args = [
        "--synthetic",
        "--variations",
        "2",
        "--frames",
        "20",
        "--iters",
        str(iters),
        "--chunk-iters",
        str(chunk),
        "--seed",
        "0",
        "--optimizer",
        optimizer,
    ]
    episodes = 60 if quick else 120
    return {"fit_args": fit_args, "episodes": episodes, "seeds": 2, "grid": (12, 10)}


def write_task_file(fit_dir: Path, case: dict, path: Path) -> None:
    """A reach task whose target box is around the fist of the grid state farthest in z."""
    from jaxlrl import pipeline as P
    from jaxlrl.pipeline.fitting import load_model_and_dataset

    model, ds, _ = load_model_and_dataset(fit_dir)
    cfg = P.PlanConfig(
        model=model.spec.model,
        seeds=case["seeds"],
        grid_shape=tuple(case["grid"]),
        max_move_step=None,
    )
    grid = P.build_grid(model, ds, cfg)
    fist = np.asarray(grid.fist)
    far = int(np.argmax(fist[:, 2]))
    box = {"min": [float(v) for v in fist[far] - 0.6], "max": [float(v) for v in fist[far] + 0.6]}
    path.write_text(
        json.dumps(
            {
                "seeds": case["seeds"],
                "frame": "ground",  # the box is around a grid fist, in the data's frame
                "units": "data",
                "learner": {"episodes": case["episodes"]},
                "task": [{"name": "reach", "target": box}],
            }
        )
    )


def reference(kind: str, case: dict, work: Path, cache: Path) -> tuple[dict, float]:
    out = work / f"ref-{kind}"
    child = Child(argv_for(kind, case, out, False), cache)
    rc = child.wait()
    if rc != 0:
        raise RuntimeError(f"reference {kind} failed: {child.tail()}")
    return final_arrays(kind, out), time.perf_counter() - child.t0


def setup(work: Path, case: dict, cache: Path) -> dict:
    """Reference fit, the task file, reference plan; fills ``case['plan_args']``."""
    ref_fit, t_fit = reference("fit", case, work, cache)
    tasks = work / "tasks.json"
    write_task_file(work / "ref-fit", case, tasks)
    case["plan_args"] = [
        "--model",
        str(work / "ref-fit"),
        "--tasks",
        str(tasks),
        "--grid",
        *map(str, case["grid"]),
        "--max-move-step",  # the cases' small grids and short fits: long moves
        "none",
        "--no-animate",
    ]
    ref_plan, t_plan = reference("plan", case, work, cache)
    return {
        "fit": ref_fit,
        "plan": ref_plan,
        "ref_wall_s": {"fit": round(t_fit, 1), "plan": round(t_plan, 1)},
    }


def rerun_identical(case: dict, work: Path, cache: Path, refs: dict) -> dict:
    """Uninterrupted reruns compared with the references (process-to-process determinism)."""
    out = {}
    for kind in ("fit", "plan"):
        (work / "rerun").mkdir(exist_ok=True)
        again, _ = reference(kind, case, work / "rerun", cache)
        same, bad = bit_equal(refs[kind], again)
        out[kind] = {"identical": same, "differing_fields": bad}
    return out


# kill points: (kind, events); several events = kill, resume, kill again, ..., resume
FULL_POINTS = [
    ("fit", ["compile"]),
    ("fit", ["mid"]),
    ("fit", ["save"]),
    ("fit", ["mid2"]),
    ("fit", ["final_save"]),
    ("fit", ["mid", "save", "mid"]),
    ("plan", ["compile"]),
    ("plan", ["mid"]),
    ("plan", ["save"]),
    ("plan", ["mid2"]),
    ("plan", ["final_save"]),
    ("plan", ["mid", "save", "mid"]),
]
FULL_DAMAGE = [
    ("fit", "truncate"),
    ("fit", "remove_state_file"),
    ("plan", "truncate"),
    ("plan", "remove_meta"),
]
QUICK_POINTS = [("fit", ["compile"]), ("fit", ["save"]), ("plan", ["mid"]), ("plan", ["save"])]
QUICK_DAMAGE = [("plan", "truncate")]


def run_all(
    quick: bool, work: Path, points=None, damage=None, case=None, check_rerun: bool = True
) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    case = case or make_case(quick)
    cache = work / "jax-cache"
    t0 = time.perf_counter()
    refs = setup(work, case, cache)
    points = points if points is not None else (QUICK_POINTS if quick else FULL_POINTS)
    damage = damage if damage is not None else (QUICK_DAMAGE if quick else FULL_DAMAGE)
    details = []
    for i, (kind, events) in enumerate(points):
        rec = kill_point(kind, case, events, work, cache, refs[kind], f"{kind}-k{i}")
        details.append(rec)
        print(
            f"{rec['name']:10s} {'+'.join(events):18s} completed={rec['completed']} "
            f"bit_identical={rec.get('bit_identical')} clean={rec['resumed_cleanly']}",
            flush=True,
        )
    for i, (kind, how) in enumerate(damage):
        rec = damage_point(kind, case, how, work, cache, refs[kind], f"{kind}-d{i}")
        details.append(rec)
        print(
            f"{rec['name']:10s} {'damage:' + how:18s} completed={rec['completed']} "
            f"fallback={rec.get('fallback_step')}/{rec.get('expected_fallback_step')} "
            f"bit_identical={rec.get('bit_identical')} clean={rec['resumed_cleanly']}",
            flush=True,
        )
    rerun = rerun_identical(case, work, cache, refs) if check_rerun else None
    n_kills = sum(sum(1 for k in r["kills"] if k and not k.get("missed")) for r in details)
    return {
        "quick": quick,
        "case": dict(case.items()),
        "kill_points_tried": len(details),
        "kills_landed": n_kills,
        "resumed_cleanly": sum(bool(r["resumed_cleanly"]) for r in details),
        "bit_identical": sum(bool(r.get("bit_identical")) for r in details),
        "restorable": sum(bool(r.get("restorable", {}).get("ok")) for r in details),
        "reference_wall_s": refs["ref_wall_s"],
        "uninterrupted_rerun_identical": rerun,
        "wall_s": round(time.perf_counter() - t0, 1),
        "determinism": (
            "fit (float64 L-BFGS) and plan (integer-keyed learners) run as the "
            "same XLA CPU executables in the reference and resumed runs, and "
            "resume restores the exact loop state (params, optimiser state, "
            "PRNG keys, counters), so results are compared bit for bit"
        ),
        "details": details,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a small case, few kill points")
    ap.add_argument("--out", default=str(RESULTS), help="result JSON")
    ap.add_argument("--keep", action="store_true", help="keep the work folder")
    ap.add_argument(
        "--signal",
        choices=("KILL", "INT", "TERM"),
        default="KILL",
        help="what a kill point sends (default SIGKILL)",
    )
    args = ap.parse_args(argv)
    KILL_SIGNAL[0] = getattr(signal, f"SIG{args.signal}")
    work = Path(tempfile.mkdtemp(prefix="kill_resume-"))
    try:
        res = run_all(args.quick, work)
        res["signal"] = f"SIG{args.signal}"
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
        else:
            print(f"work folder: {work}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2, default=str).replace(str(work), "<work>"))
    print(
        f"kill points tried {res['kill_points_tried']}, resumed cleanly "
        f"{res['resumed_cleanly']}, bit-identical {res['bit_identical']} "
        f"({res['wall_s']} s); wrote {out}"
    )
    return 0 if res["resumed_cleanly"] == res["kill_points_tried"] else 1


if __name__ == "__main__":
    sys.exit(main())
