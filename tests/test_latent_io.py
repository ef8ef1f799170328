"""Model checkpoints: bit-identical predictions after restore; clear errors when damaged."""

import shutil

import numpy as np
import pytest

from jaxlrl.errors import JaxlrlError
from jaxlrl.latent import FitConfig, fit, load_model, predict, save_model
from jaxlrl.latent.synthetic import cycles_dataset


@pytest.fixture(scope="module")
def fitted():
    y, s, _ = cycles_dataset(3, 2, 20, 10, seed=0)
    cfg = FitConfig(model="gpdm", iters=60)
    m, info = fit(y, s, cfg)
    return y, s, cfg, m


def test_roundtrip_bit_identical(fitted, tmp_path):
    y, s, cfg, m = fitted
    save_model(tmp_path / "m", m, config=cfg, dataset_meta={"name": "cycles"}, extra={"rmse": 0.1})
    m2, meta = load_model(tmp_path / "m")
    assert m2.spec == m.spec
    assert meta["config"] == cfg.to_dict() and meta["dataset"] == {"name": "cycles"}
    assert meta["extra"]["rmse"] == 0.1
    pts = np.random.default_rng(0).normal(size=(17, 2))
    a, b = predict(m, pts), predict(m2, pts)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert type(m2.params).__name__ == "GPParams"


def test_missing_and_corrupted(fitted, tmp_path):
    y, s, cfg, m = fitted
    with pytest.raises(JaxlrlError, match="does not exist"):
        load_model(tmp_path / "nope")
    save_model(tmp_path / "m", m, config=cfg, dataset_meta=None)
    step = tmp_path / "m" / "0"
    for f in (step / "state").rglob("*"):
        if f.is_file() and f.stat().st_size > 0:
            f.write_bytes(b"garbage")
    with pytest.raises(JaxlrlError):
        load_model(tmp_path / "m")
    shutil.rmtree(step / "meta")
    with pytest.raises(JaxlrlError):
        load_model(tmp_path / "m")


def test_checkpoints_written_before_named_hyperparameters_still_load(fitted, tmp_path):
    """Older model checkpoints stored ``log_ky`` / ``log_kx`` as ``[4]`` vectors (the same
    order as the named fields); they load into the named NamedTuples."""
    from jaxlrl import checkpoint
    from jaxlrl.latent import DynParams, RBFParams

    y, s, cfg, m = fitted
    save_model(tmp_path / "new", m, config=cfg)
    state, meta, _ = checkpoint.restore(tmp_path / "new", None)
    p = state["params"]
    old = {
        "x": p["x"],
        "log_w": p["log_w"],
        "log_ky": np.stack([p["ky"][k] for k in RBFParams._fields]),
        "log_kx": np.stack([p["kx"][k] for k in DynParams._fields]),
    }
    meta["spec"].pop("likelihood")  # older specs had no route
    checkpoint.save(tmp_path / "old", 0, {**state, "params": old}, meta)
    m2, _ = load_model(tmp_path / "old")
    assert isinstance(m2.params.ky, RBFParams) and isinstance(m2.params.kx, DynParams)
    np.testing.assert_array_equal(
        np.asarray(m2.params.ky.log_beta), np.asarray(m.params.ky.log_beta)
    )
    pts = np.random.default_rng(1).normal(size=(5, 2))
    np.testing.assert_array_equal(predict(m2, pts)[0], predict(m, pts)[0])
