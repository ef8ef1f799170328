"""The one data-source seam: a DataSource names embedded, ASF/AMC or BVH data, every reader
goes through load_dataset / load_takes, and a run config can name a BVH source."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from jaxlrl import pipeline as P
from jaxlrl.errors import JaxlrlError
from jaxlrl.motion import (
    DataSource,
    fk_numpy,
    load_amc,
    load_asf,
    load_cmu_punches,
    load_dataset,
    load_takes,
    make_punching_dataset,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
from _rerig import write_rerigged_bvh  # noqa: E402


@pytest.fixture(scope="module")
def bvh_file(cmu_path, tmp_path_factory):
    sk = load_asf(cmu_path / "13.asf")
    path = tmp_path_factory.mktemp("src") / "13_17.bvh"
    write_rerigged_bvh(path, sk, load_amc(cmu_path / "13_17.amc", sk)[:2400])
    return path


def test_embedded_source_is_the_generator():
    ds = load_dataset(DataSource(seed=3, variations=2, frames=20))
    ref = make_punching_dataset(seed=3, n_variations=2, n_frames=20)
    np.testing.assert_array_equal(ds.Y, ref.Y)
    assert ds.capture_fps == 30.0 and ds.notes == ()


def test_generator_proportions_and_speed():
    base = make_punching_dataset(seed=1, n_variations=2)
    big = make_punching_dataset(seed=1, n_variations=2, scale=1.15)
    fast = make_punching_dataset(seed=1, n_variations=2, speed=2.0)
    X, Xb = fk_numpy(base.skeleton, base.Y), fk_numpy(big.skeleton, big.Y)
    np.testing.assert_allclose(Xb, 1.15 * X, rtol=1e-9, atol=1e-9)  # the whole body scales
    assert fast.n_frames == pytest.approx(base.n_frames / 2, rel=0.1)
    with pytest.raises(JaxlrlError) as err:
        make_punching_dataset(speed=0.0)
    assert err.value.field == "speed"


def test_asf_source_equals_the_cmu_loader(cmu_path):
    src = DataSource(
        kind="asf_amc", asf=str(cmu_path / "13.asf"), amc=(str(cmu_path / "13_17.amc"),)
    )
    ds = load_dataset(src)
    ref = load_cmu_punches(cmu_path / "13.asf", [cmu_path / "13_17.amc"])
    np.testing.assert_array_equal(ds.Y, ref.Y)
    assert ds.source_fps == 120.0 and ds.fps == 30.0


def test_bvh_source_reads_takes_and_punches_with_notes(bvh_file):
    src = DataSource(kind="bvh", bvh=(str(bvh_file),), units="cm")
    sk, takes, notes = load_takes(src)
    assert sk.source_format == "bvh" and takes[0][2] == pytest.approx(60.0)
    ds = load_dataset(src)
    assert ds.n_sequences >= 3 and ds.source_fps == pytest.approx(60.0)
    assert any(n.startswith("unit: cm (declared") for n in ds.notes)


def test_source_round_trip_and_named_errors(tmp_path):
    src = DataSource(kind="bvh", bvh=("a.bvh", "b.bvh"), units="m", facing="-y")
    assert DataSource.from_dict(src.to_dict()) == src and hash(src) == hash(
        DataSource.from_dict(src.to_dict())
    )
    for bad, field in (
        ({"kind": "csv"}, "data.kind"),
        ({"kind": "bvh"}, "data.bvh"),
        ({"kind": "asf_amc", "asf": "x.asf"}, "data.asf/amc"),
        ({"kind": "bvh", "bvh": ["a.bvh"], "units": "furlong"}, "data.units"),
        ({"kind": "embedded", "units": "cm"}, "data.kind"),
        ({"kind": "embedded", "speed": -1.0}, "data.speed"),
        ({"kind": "embedded", "variations": 0}, "data.variations"),
        ({"kind": "bvh", "bvh": "a.bvh"}, "data.bvh"),
        ({"colour": "red"}, "data"),
    ):
        with pytest.raises(JaxlrlError) as err:
            DataSource.from_dict(bad, file="cfg.json")
        assert err.value.field == field and err.value.file == "cfg.json"
    with pytest.raises(JaxlrlError, match="file not found") as err:
        load_dataset(DataSource(kind="bvh", bvh=(str(tmp_path / "none.bvh"),)))
    assert err.value.file.endswith("none.bvh")
    with pytest.raises(JaxlrlError, match="is a folder; expected a file") as err:
        load_dataset(DataSource(kind="bvh", bvh=(str(tmp_path),)))
    assert err.value.field == "--bvh"


def test_plan_config_names_a_bvh_source_and_reads_old_configs(bvh_file, tmp_path):
    src = DataSource(kind="bvh", bvh=(str(bvh_file),))
    cfg = P.PlanConfig(data=src, fit_iters=5)
    assert cfg.source == src
    d = cfg.to_dict()
    assert d["data"]["kind"] == "bvh" and P.PlanConfig.from_dict(d) == cfg
    # through the run folder's config.json, as demo / plan / render read it back
    run = P.RunDir.create(tmp_path / "run", default_name="run")
    run.write_config(cfg, P.demo_task_file())
    back, _, _ = P.RunDir.open(run.path).read_config()
    assert back == cfg
    ds = P.load_dataset(cfg)
    assert ds.skeleton.source_format == "bvh" and ds.n_sequences >= 3
    # config.json of older runs: the names "synthetic" / "cmu"
    old = P.PlanConfig.from_dict({"data": "synthetic", "data_seed": 2, "data_variations": 3})
    assert old.source == DataSource(seed=2, variations=3) and old.to_dict()["data"] == "synthetic"
    cmu = P.PlanConfig.from_dict({"data": "cmu", "asf": "13.asf", "amc": ["13_17.amc"]})
    assert cmu.source == DataSource(kind="asf_amc", asf="13.asf", amc=("13_17.amc",))
    with pytest.raises(JaxlrlError) as err:
        P.PlanConfig.from_dict({"data": {"kind": "bvh"}})
    assert err.value.field == "data.bvh"
