"""The memory estimate of a fit's restarts (:func:`jaxlrl.pipeline.limits.fit_restart_resources`)
against the loop states the fit really builds, and ``jaxlrl fit --restarts`` refused before
anything is allocated."""

from __future__ import annotations

import importlib
import time

import jax
import numpy as np
import pytest

from jaxlrl import latent, motion
from jaxlrl.cli import main
from jaxlrl.errors import JaxlrlError
from jaxlrl.pipeline import limits

F = importlib.import_module("jaxlrl.latent.fit")  # the module (latent.fit is the function)


def _state_bytes(cfg: F.FitConfig, ds) -> int:
    """Bytes of the ``[R, ...]`` loop states ``initial_state`` makes (shapes only)."""
    prep = F.prepare(ds.Y, ds.seq_starts, cfg)
    fns = F.make_fit(cfg, prep.spec)
    keys = jax.random.split(jax.random.key(0), cfg.restarts)
    shapes = jax.eval_shape(fns.init_batched, keys, prep.data, jax.numpy.asarray(prep.x0))
    return sum(int(np.prod(s.shape)) * s.dtype.itemsize for s in jax.tree_util.tree_leaves(shapes))


@pytest.mark.parametrize(
    "model,optimizer,sparse",
    [("gpdm", "lbfgs", 0), ("gplvm", "adam", 0), ("bc-gplvm", "lbfgs", 0), ("gpdm", "lbfgs", 8)],
)
def test_restart_estimate_covers_the_real_loop_states(model, optimizer, sparse):
    """The estimate per restart covers the bytes of one restart's real loop state and is not
    more than 2x it (an estimate that forgot the optimiser history or the trace fails the
    first bound; one that counted the GP matrices per restart fails the second)."""
    ds = motion.load_dataset(motion.DataSource(kind="embedded", variations=2, frames=20))
    restarts = 3
    cfg = F.FitConfig(model=model, optimizer=optimizer, sparse=sparse, restarts=restarts, iters=50)
    real = _state_bytes(cfg, ds) / restarts
    n, d = ds.Y.shape
    est = limits.restarts_of(cfg, n, d, inducing=sparse)
    assert real <= est.per_restart_bytes <= 2 * real, (real, est)
    assert est.total_bytes == limits.WORKING_COPIES * restarts * est.per_restart_bytes


def test_restart_check_refuses_past_the_memory_available_and_names_the_most_that_fit():
    one = limits.fit_restart_resources(
        restarts=1, frames=1200, channels=62, latent_dim=2, iters=1000
    )
    available = 1000 * one.total_bytes + 5
    many = limits.fit_restart_resources(
        restarts=1001, frames=1200, channels=62, latent_dim=2, iters=1000
    )
    with pytest.raises(JaxlrlError) as err:
        limits.check_fit_restarts(many, available=available)
    msg = str(err.value)
    assert "--restarts" in msg and "1001 restarts" in msg and "use at most 1000 restarts" in msg
    ok = limits.fit_restart_resources(
        restarts=1000, frames=1200, channels=62, latent_dim=2, iters=1000
    )
    assert limits.check_fit_restarts(ok, available=available) is ok  # the edge passes


def test_fit_cli_refuses_100000_restarts_before_allocating(tmp_path, capsys):
    """Exit 2 at once with one line naming --restarts and the sizes; no run folder."""
    out = tmp_path / "fit"
    t0 = time.perf_counter()
    rc = main(["fit", "--synthetic", "--restarts", "100000", "--iters", "5", "--out", str(out)])
    took = time.perf_counter() - t0
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "--restarts" in err and "100000 restarts need about" in err and "GiB" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not out.exists() and took < 60


def test_fit_cli_small_restarts_still_run(tmp_path, capsys):
    """The positive control: a few restarts pass the check and fit."""
    out = tmp_path / "fit"
    argv = ["fit", "--synthetic", "--variations", "2", "--frames", "20", "--restarts", "2"]
    assert main([*argv, "--iters", "3", "--json", "--out", str(out)]) == 0
    assert (out / "model").is_dir()
    assert latent.load_model(out / "model")[0] is not None
