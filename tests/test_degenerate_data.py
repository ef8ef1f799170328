"""Degenerate data: the fit either succeeds without NaN or stops with a clear message."""

from __future__ import annotations

import numpy as np
import pytest

from jaxlrl import latent, motion
from jaxlrl.errors import JaxlrlError

CFG = latent.FitConfig(model="gpdm", iters=4, optimizer="adam", learning_rate=0.01)


@pytest.fixture(scope="module")
def base():
    ds = motion.make_punching_dataset(seed=1, n_variations=1, n_frames=20)
    Y = ds.Y[:40].copy()  # two sequences of 20 frames
    return Y, np.array([0, 20])


def _fit_ok(Y, starts):
    model, info = latent.fit(Y, starts, CFG)
    assert np.isfinite(info.objective)
    mean, var = latent.predict(model, np.asarray(model.x))
    assert np.all(np.isfinite(np.asarray(mean))) and np.all(np.isfinite(np.asarray(var)))
    assert np.all(np.isfinite(np.asarray(model.x)))
    return model


def test_duplicated_frames(base):
    Y, starts = base
    Y = Y.copy()
    Y[5:10] = Y[5]  # five identical frames in a row
    _fit_ok(Y, starts)


def test_constant_channels(base):
    Y, starts = base
    Y = Y.copy()
    Y[:, 10:30] = 3.0  # constant channels standardise to 0 (std floor), not NaN
    _fit_ok(Y, starts)


def test_extreme_scales(base):
    Y, starts = base
    Y = Y.copy()
    Y[:, :5] *= 1e8
    Y[:, 5:10] *= 1e-8
    _fit_ok(Y, starts)


def test_single_sequence(base):
    Y, _ = base
    _fit_ok(Y, np.array([0]))


@pytest.mark.parametrize(
    "starts, text",
    [
        (np.array([0, 39]), "at least 2"),  # a sequence of one frame
        (np.array([0, 20, 20]), "seq_starts|sequence"),  # an empty sequence
    ],
)
def test_too_short_sequences_are_refused(base, starts, text):
    Y, _ = base
    with pytest.raises(JaxlrlError, match=text):
        latent.fit(Y, starts, CFG)


def test_nan_is_refused(base):
    Y, starts = base
    Y = Y.copy()
    Y[3, 7] = np.nan
    with pytest.raises(JaxlrlError):
        latent.fit(Y, starts, CFG)
