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


def test_compile_task_flags_a_forearm_through_an_obstacle():
    """compile_task sweeps the arm chain (+ effector): state 1's joints all lie outside the
    obstacle but its forearm (elbow → wrist) crosses it, so it is an obstacle state; the
    same arm shifted clear of the box (state 0) and the target state 2 are not."""
    from jaxlrl import rl

    S = 3
    eff = np.array([[5.0, 0.0, 0.0], [5.0, 1.0, 5.0], [9.0, 0.0, 0.0]])
    shoulder = np.array([0.5, 1.0, -3.0])
    elbow, wrist = np.array([0.5, 1.0, -1.0]), np.array([0.5, 1.0, 4.0])
    body = np.stack([shoulder, elbow, wrist])[None].repeat(S, axis=0)
    body[0, :, 0] += 5.0  # state 0: the same arm, 5 units along x (clear of the box)
    body[2, :, 0] += 8.5
    mdp = rl.make_grid_mdp((S, 1), np.ones(S), eff, body)
    joints = np.concatenate([body, eff[:, None]], axis=1)
    assert not ((joints >= LO) & (joints <= HI)).all(axis=-1).any()  # no joint inside
    task = rl.Task("t", rl.Box((8.5, -1, -1), (9.5, 1, 1)), obstacles=(rl.Box(LO, HI),))
    ta = rl.compile_task(mdp, task, rl.RewardConfig(obstacle_penalty=2.0))
    assert np.asarray(ta.obstacle).tolist() == [False, True, False]
    assert np.asarray(ta.terminal).tolist() == [False, True, True]
    # with no arm the effector alone is a point test: none of the fists is inside
    bare = rl.compile_task(rl.make_grid_mdp((S, 1), np.ones(S), eff), task)
    assert not np.asarray(bare.obstacle).any()
