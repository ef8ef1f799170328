"""The latent-model table: each kind's own arrays type, the ``pca_dyn`` kind, checkpoints of
the older union layout (``jaxlrl.latent.model/1``) and the likelihood's shape errors."""

import numpy as np
import pytest

from jaxlrl import checkpoint
from jaxlrl.errors import JaxlrlError
from jaxlrl.latent import (
    MODELS,
    FitConfig,
    dynamics_predict,
    fit,
    gp_nll,
    load_model,
    pca,
    predict,
    project,
    rollout,
    save_model,
)
from jaxlrl.latent.model import BCArrays, GPDMArrays, GPLVMArrays, SparseGPDMArrays
from jaxlrl.latent.synthetic import cycles_dataset


@pytest.fixture(scope="module")
def data():
    y, s, _ = cycles_dataset(3, 2, 20, 10, seed=0)
    return y, s


@pytest.mark.parametrize(
    "cfg, cls",
    [
        (FitConfig(model="gplvm", iters=5), GPLVMArrays),
        (FitConfig(model="gpdm", iters=5), GPDMArrays),
        (FitConfig(model="bc-gplvm", iters=5), BCArrays),
        (FitConfig(model="pca_dyn", iters=5), GPDMArrays),
        (FitConfig(model="gpdm", iters=5, sparse=12), SparseGPDMArrays),
    ],
)
def test_each_kind_has_its_own_arrays_without_placeholders(data, cfg, cls):
    m, _ = fit(*data, cfg)
    assert type(m.arrays) is cls
    assert all(np.size(v) > 0 for k, v in m.arrays._asdict().items() if k != "params")


@pytest.fixture(scope="module")
def pca_dyn(data):
    y, s = data
    cfg = FitConfig(model="pca_dyn", iters=40)
    m, info = fit(y, s, cfg)
    return y, s, cfg, m, info


def test_pca_dyn_keeps_pca_latents_and_learns_the_dynamics(pca_dyn):
    y, s, cfg, m, info = pca_dyn
    assert "pca_dyn" in MODELS
    ystd = (y - y.mean(0)) / y.std(0)
    np.testing.assert_allclose(np.asarray(m.x), pca(ystd, 2, whiten=True), atol=1e-12)
    # the hyperparameters moved from their start (1.0 / 100.0 in log space)
    assert abs(float(m.params.kx.log_beta) - np.log(100.0)) > 0.1
    assert info.history[-1] < info.history[0]
    mean, var = dynamics_predict(m, m.x[:-1])
    assert mean.shape == (y.shape[0] - 1, 2) and np.all(np.asarray(var) >= 0)
    # the dynamics predict the next latent inside a sequence better than standing still
    nxt = np.asarray(m.x[1:20])
    err = np.abs(np.asarray(mean[:19]) - nxt).mean()
    assert err < np.abs(np.asarray(m.x[:19]) - nxt).mean()
    assert rollout(m, m.x[:1], 5).shape == (6, 2)
    # linear projection: the training poses map back onto their latents
    np.testing.assert_allclose(np.asarray(project(m, y[:7])), np.asarray(m.x[:7]), atol=1e-6)


def test_pca_dyn_checkpoint_roundtrip(pca_dyn, tmp_path):
    y, s, cfg, m, _ = pca_dyn
    save_model(tmp_path / "m", m, config=cfg)
    m2, _ = load_model(tmp_path / "m")
    assert m2.spec == m.spec and type(m2.arrays) is GPDMArrays
    pts = np.random.default_rng(0).normal(size=(6, 2))
    np.testing.assert_array_equal(predict(m, pts)[0], predict(m2, pts)[0])


def _as_union_layout(src, dst, extra_shapes, *, model=None):
    """Rewrites a checkpoint as the ``/1`` layout wrote it: every kind's array in ``shapes``
    (the unused ones zero-size, absent from the state)."""
    state, meta, _ = checkpoint.restore(src, None)
    meta["format"] = "jaxlrl.latent.model/1"
    meta["shapes"] = {**extra_shapes, **meta["shapes"]}
    if model is not None:
        meta["spec"]["model"] = meta["config"]["model"] = model
    checkpoint.save(dst, 0, state, meta)


def test_union_layout_checkpoints_load(data, tmp_path):
    y, s = data
    cfg = FitConfig(model="gplvm", iters=10)
    m, _ = fit(y, s, cfg)
    save_model(tmp_path / "new", m, config=cfg)
    zeros = {"x_in": [0, 2], "chol_x": [0, 0], "alpha_x": [0, 2], "y_bc": [0, 10]}
    zeros |= {"a_bc": [0, 2], "z_y": [0, 2], "chol_by": [0, 0], "chol_bx": [0, 0]}
    _as_union_layout(tmp_path / "new", tmp_path / "old", zeros)
    m2, meta = load_model(tmp_path / "old")
    assert meta["format"] == "jaxlrl.latent.model/1" and type(m2.arrays) is GPLVMArrays
    pts = np.random.default_rng(1).normal(size=(5, 2))
    np.testing.assert_array_equal(predict(m2, pts)[0], predict(m, pts)[0])
    # positive control: the same file relabelled as a GPDM has empty dynamics arrays
    _as_union_layout(tmp_path / "new", tmp_path / "relabelled", zeros, model="gpdm")
    with pytest.raises(JaxlrlError, match="does not match the stored arrays") as err:
        load_model(tmp_path / "relabelled")
    assert err.value.field == "spec.model"


def test_relabelled_gpdm_checkpoint_is_refused(data, tmp_path):
    y, s = data
    cfg = FitConfig(model="gpdm", iters=5)
    m, _ = fit(y, s, cfg)
    save_model(tmp_path / "m", m, config=cfg)
    _as_union_layout(tmp_path / "m", tmp_path / "as_gplvm", {}, model="gplvm")
    with pytest.raises(JaxlrlError, match="does not match the stored arrays"):
        load_model(tmp_path / "as_gplvm")


def test_gp_nll_shape_errors_name_their_field():
    k = np.eye(4)
    with pytest.raises(JaxlrlError, match="square K") as err:
        gp_nll(np.ones((4, 3)), np.ones((4, 2)))
    assert err.value.field == "K"
    with pytest.raises(JaxlrlError, match="R \\[N, D\\]") as err:
        gp_nll(k, np.ones((3, 2)))
    assert err.value.field == "R"
