"""The persistent compilation cache lives under ``$JAXLRL_CACHE_DIR`` and can be switched off."""

import os
import subprocess
import sys

from jaxlrl.compile_cache import CACHE_SUBDIR, compile_cache_dir

SCRIPT = """
import jax, jax.numpy as jnp
from jaxlrl.compile_cache import enable_compile_cache
path = enable_compile_cache()
print(path)
if path is not None:
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.jit(lambda x: jnp.sin(x) * 2.0 + x)(jnp.arange(8.0)).block_until_ready()
"""


def _run(env):
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, check=True
    )
    return out.stdout.strip().splitlines()[-1]


def test_cache_folder_follows_the_env_var_and_is_filled(tmp_path, monkeypatch):
    monkeypatch.setenv("JAXLRL_CACHE_DIR", str(tmp_path / "c"))
    assert compile_cache_dir() == tmp_path / "c" / CACHE_SUBDIR
    env = {**os.environ, "JAXLRL_CACHE_DIR": str(tmp_path / "c")}
    env.pop("JAXLRL_COMPILE_CACHE", None)
    assert _run(env) == str(tmp_path / "c" / CACHE_SUBDIR)
    assert any((tmp_path / "c" / CACHE_SUBDIR).iterdir())  # a compiled program was stored


def test_cache_can_be_switched_off(tmp_path):
    env = {**os.environ, "JAXLRL_CACHE_DIR": str(tmp_path / "c"), "JAXLRL_COMPILE_CACHE": "0"}
    assert _run(env) == "None"
    assert not (tmp_path / "c" / CACHE_SUBDIR).exists()


def test_a_cache_folder_writable_by_others_is_not_used(tmp_path):
    # a cached program is code: a folder another user could write into is refused
    planted = tmp_path / "c" / CACHE_SUBDIR
    planted.mkdir(parents=True)
    os.chmod(planted, 0o777)
    env = {**os.environ, "JAXLRL_CACHE_DIR": str(tmp_path / "c")}
    env.pop("JAXLRL_COMPILE_CACHE", None)
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip().splitlines()[-1] == "None"
    assert (
        "compilation cache not used" in out.stderr and "writable by group or others" in out.stderr
    )
    assert not any(planted.iterdir())
    os.chmod(planted, 0o700)  # positive control: the same folder, now private, is used
    assert _run(env) == str(planted)
