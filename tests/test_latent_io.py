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
