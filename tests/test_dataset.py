"""The Dataset value."""

import json

import numpy as np
import pytest

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion import Dataset, make_punching_dataset


@pytest.fixture(scope="module")
def ds():
    return make_punching_dataset(seed=3, n_variations=3, n_frames=30)


def test_layout(ds):
    assert ds.n_sequences == 9 and ds.seq_starts[0] == 0 and ds.seq_starts.dtype == np.int64
    assert ds.seq_lengths.sum() == ds.n_frames
    ids = ds.seq_ids()
    assert ids.shape == (ds.n_frames,) and np.all(np.diff(ids) >= 0)
    for p, seq in enumerate(ds.sequences()):
        np.testing.assert_array_equal(seq, ds.Y[ids == p])
    assert ds.guard_frame in set(ds.seq_starts.tolist())


def test_standardise(ds):
    Z = ds.standardise(ds.Y)
    live = ds.Y.std(0) > 1e-3
    np.testing.assert_allclose(Z.mean(0)[live], 0.0, atol=1e-9)
    np.testing.assert_allclose(Z.std(0)[live], 1.0, atol=1e-9)
    assert np.all(np.isfinite(Z)) and np.all(ds.std > 0)
    np.testing.assert_allclose(ds.unstandardise(Z), ds.Y, atol=1e-9)


def test_subset_and_meta(ds):
    sub = ds.subset([0, 4])
    assert sub.n_sequences == 2 and sub.labels == (ds.labels[0], ds.labels[4])
    np.testing.assert_array_equal(sub.sequences()[1], ds.sequences()[4])
    with pytest.raises(JaxlrlError):
        ds.subset([99])
    meta = json.loads(json.dumps(ds.meta_dict()))
    back = Dataset.from_parts(ds.arrays(), meta)
    np.testing.assert_array_equal(back.Y, ds.Y)
    assert (
        back.skeleton == ds.skeleton
        and back.labels == ds.labels
        and back.guard_frame == ds.guard_frame
    )
    assert back.fps == ds.fps and back.channel_names == ds.channel_names


def test_bad_sequences(ds):
    with pytest.raises(JaxlrlError, match="shape"):
        Dataset.from_sequences(ds.skeleton, [np.zeros((3, 5))], fps=30.0, labels=[{}])
    bad = ds.sequences()[0].copy()
    bad[1, 7] = np.nan
    with pytest.raises(JaxlrlError, match="NaN"):
        Dataset.from_sequences(ds.skeleton, [bad], fps=30.0, labels=[{}])


@pytest.mark.parametrize(
    ("damage", "field"),
    [
        (lambda m: m.pop("fps"), "dataset.fps"),
        (lambda m: m["skeleton"].pop("bones"), "dataset.bones"),
        (lambda m: m.update(labels=7), "dataset"),
        (lambda m: m.update(guard_frame="x"), "dataset"),
    ],
)
def test_damaged_meta_is_a_named_error(ds, damage, field):
    meta = json.loads(json.dumps(ds.meta_dict()))
    Dataset.from_parts(ds.arrays(), meta)  # positive control: the undamaged meta reads
    damage(meta)
    with pytest.raises(JaxlrlError) as err:
        Dataset.from_parts(ds.arrays(), meta)
    assert err.value.field == field
