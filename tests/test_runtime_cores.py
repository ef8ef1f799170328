"""A sweep worker's core claim (jaxlrl.runtime.claim_cores): each process pinned to cores
no other claimant holds, every thread included, released when the process ends."""

import os
import subprocess
import sys
import textwrap

import pytest

from jaxlrl import runtime

CORES = len(os.sched_getaffinity(0))

#: Claims one core, reports it and every thread's mask, then waits for a line on stdin.
CLAIM = textwrap.dedent(
    """
    import os, sys, threading
    from jaxlrl import runtime
    t = threading.Thread(target=sys.stdin.readline)  # a thread started before the claim
    t.start()
    got = runtime.claim_cores(1)
    masks = sorted({tuple(sorted(os.sched_getaffinity(int(tid))))
                    for tid in os.listdir("/proc/self/task")})
    print(repr((got, masks)), flush=True)
    t.join()
    """
)


def _start(env_extra=None):
    env = {**os.environ, **(env_extra or {})}
    return subprocess.Popen(
        [sys.executable, "-c", CLAIM],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )


def _report(proc):
    import ast

    return ast.literal_eval(proc.stdout.readline())


def _end(*procs):
    for p in procs:
        p.stdin.write("\n")
        p.stdin.flush()
        p.wait(timeout=60)


@pytest.mark.skipif(CORES < 2, reason="needs 2 cores to pin one")
def test_claims_are_distinct_pin_every_thread_and_end_with_the_process(tmp_path):
    env = {"TMPDIR": str(tmp_path), runtime.PIN_ENV: "1"}
    first, second = _start(env), _start(env)
    try:
        (a, masks_a), (b, masks_b) = _report(first), _report(second)
        assert a is not None and b is not None and len(a) == len(b) == 1
        assert a != b  # two claimants never share a core
        assert masks_a == [a] and masks_b == [b]  # every thread, the early one included
        if CORES == 2:  # both cores held: a third claimant runs unpinned
            third = _start(env)
            got, _ = _report(third)
            assert got is None
            _end(third)
    finally:
        _end(first, second)
    again = _start(env)  # the claims went with their processes
    got, _ = _report(again)
    _end(again)
    assert got is not None and len(got) == 1


def test_no_pinning_by_default_or_when_all_cores_are_asked(tmp_path, monkeypatch):
    for setting in (None, "0"):  # the default, and turned off
        env = {"TMPDIR": str(tmp_path)}
        env.update({} if setting is None else {runtime.PIN_ENV: setting})
        if setting is None:
            monkeypatch.delenv(runtime.PIN_ENV, raising=False)
        p = _start(env)
        got, masks = _report(p)
        _end(p)
        assert got is None and masks == [tuple(sorted(os.sched_getaffinity(0)))]
    monkeypatch.setenv(runtime.PIN_ENV, "1")
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    assert runtime.claim_cores(CORES) is None  # all of them: nothing to pin
    assert runtime.claim_cores(0) is None
