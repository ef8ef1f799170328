"""The slab test against hand-computed cases and a dense point-sampling reference."""

import numpy as np
import pytest

from jaxlrl.rl import geometry

LO, HI = np.array([0.0, 0.0, 0.0]), np.array([1.0, 2.0, 3.0])


@pytest.mark.parametrize(
    ("p0", "p1", "hit"),
    [
        # both ends outside, the segment passes straight through the box's middle
        ((-1.0, 1.0, 1.5), (2.0, 1.0, 1.5), True),
        # both joints outside on either side in x and y: the diagonal crosses the corner region
        ((-0.5, 0.5, 1.0), (0.5, -0.5, 1.0), True),  # touches the edge x=0,y=0 at t=0.5
        ((-0.6, 0.5, 1.0), (0.5, -0.6, 1.0), False),  # passes the corner at distance > 0
        # one end inside
        ((0.5, 1.0, 1.0), (5.0, 5.0, 5.0), True),
        # entirely inside
        ((0.2, 0.2, 0.2), (0.8, 1.8, 2.8), True),
        # stops short of the box (the infinite line would hit it)
        ((-3.0, 1.0, 1.0), (-1.0, 1.0, 1.0), False),
        # parallel to a face, outside that slab
        ((-1.0, 2.5, 1.0), (2.0, 2.5, 1.0), False),
        # parallel to a face, on the face itself (closed box)
        ((-1.0, 2.0, 1.0), (2.0, 2.0, 1.0), True),
        # degenerate segment: a point inside and a point outside
        ((0.5, 0.5, 0.5), (0.5, 0.5, 0.5), True),
        ((0.5, 0.5, 3.5), (0.5, 0.5, 3.5), False),
    ],
)
def test_hand_computed_cases(p0, p1, hit):
    assert bool(geometry.segments_hit_box(p0, p1, LO, HI)) is hit
    assert bool(geometry.segments_hit_box(p1, p0, LO, HI)) is hit  # direction does not matter


def test_joints_outside_segment_inside():
    """The arm case the joint test misses: elbow and wrist outside, the forearm through it."""
    arm = np.array([[[0.5, 1.0, -2.0], [0.5, 1.0, -1.0], [0.5, 1.0, 4.0], [0.5, 1.0, 5.0]]])
    inside = (arm >= LO) & (arm <= HI)
    assert not inside.all(axis=-1).any()  # no joint inside
    assert geometry.chain_hits_box(arm, LO, HI).tolist() == [True]


def test_against_dense_sampling():
    rng = np.random.default_rng(0)
    p0 = rng.uniform(-2, 4, size=(4000, 3))
    p1 = rng.uniform(-2, 4, size=(4000, 3))
    got = geometry.segments_hit_box(p0, p1, LO, HI)
    t = np.linspace(0.0, 1.0, 2001)[:, None, None]
    pts = p0[None] + t * (p1 - p0)[None]
    want = ((pts >= LO) & (pts <= HI)).all(axis=-1).any(axis=0)
    # sampling can only miss grazing hits: every sampled hit is a hit, and misses agree
    assert np.all(got[want])
    disagree = got & ~want
    assert disagree.mean() < 0.005


def test_batched_shapes():
    chains = np.zeros((7, 5, 3)) + np.array([10.0, 10.0, 10.0])
    assert geometry.chain_hits_box(chains, LO, HI).shape == (7,)
    assert not geometry.chain_hits_box(chains, LO, HI).any()
    assert geometry.chain_hits_box(chains[:, :1] * 0 + 0.5, LO, HI).all()
