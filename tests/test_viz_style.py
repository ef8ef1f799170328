"""The shared visual language: light = confident, hands from the labels, one colour-bar label."""

from __future__ import annotations

import types

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from jaxlrl.viz import style  # noqa: E402
from jaxlrl.viz.latent import draw_confidence, sequence_labels  # noqa: E402


def test_confidence_is_minus_log10_variance_and_light_means_confident():
    np.testing.assert_allclose(style.confidence([1e-3, 1.0, 0.0]), [3.0, 0.0, 12.0])
    cmap = plt.get_cmap(style.CONFIDENCE_CMAP)
    lum = [np.dot(cmap(v)[:3], [0.2126, 0.7152, 0.0722]) for v in (0.0, 0.5, 1.0)]
    assert lum[0] < lum[1] < lum[2]  # high confidence is drawn light


def test_mirrored_punches_count_as_right_hand():
    ds = types.SimpleNamespace(
        labels=(
            {"pattern": "high", "hand": "left", "mirrored": False},
            {"pattern": "low", "hand": "left", "mirrored": True},
            {"pattern": "middle"},
        )
    )
    assert sequence_labels(ds, "hand", "left") == ["left", "right", "left"]
    assert sequence_labels(ds, "pattern") == ["high", "low", "middle"]


def test_confidence_image_is_smooth_light_where_variance_is_low_with_the_shared_label():
    gx, gy = np.linspace(0, 1, 3), np.linspace(0, 1, 2)
    var = np.array([1e-4, 1e-4, 1e-2, 1e-2, 1.0, 1.0])  # s = ix * ny + iy
    fig, ax = plt.subplots()
    im = draw_confidence(ax, (gx, gy, var))
    assert im.get_interpolation() == "bicubic"
    np.testing.assert_allclose(im.get_array()[0], [4.0, 2.0, 0.0])  # row iy = 0, over ix
    assert fig.axes[-1].get_ylabel() == style.CONFIDENCE_LABEL
    plt.close(fig)


def test_pattern_phrase_counts_the_datasets_patterns():
    assert style.pattern_phrase(["low", "high", "high"]) == "its 2 patterns (high, low)"
    assert style.pattern_phrase(["middle"] * 4) == "its pattern (middle)"
    assert style.pattern_phrase(["low", "middle", "high"]) == "its 3 patterns (high, middle, low)"


def test_plain_tick_labels_have_no_offset():
    fig, ax = plt.subplots()
    ax.plot([0, 1, 2], [200.0, 200.0 + 1e-11, 200.0 + 2e-11])
    style.plain_ticks(fig)
    fig.canvas.draw()
    assert ax.yaxis.get_major_formatter().get_offset() == ""
    assert all("e" not in t.get_text() for t in ax.get_yticklabels())
    plt.close(fig)


def _tree(names_parents):
    names = [n for n, _ in names_parents]
    return [names.index(p) if p else -1 for _, p in names_parents], names


def test_arm_limbs_are_found_on_any_rig_from_the_tree():
    from jaxlrl.viz.motion import limb_colours, limb_sides

    # a BVH-style rig: namespaced names, End Sites and offset helpers, fingers below the hand
    parents, names = _tree(
        [
            ("mixamorig:Hips", None),
            ("mixamorig:Spine", "mixamorig:Hips"),
            ("mixamorig:LeftShoulder@offset", "mixamorig:Spine"),
            ("mixamorig:LeftShoulder", "mixamorig:LeftShoulder@offset"),
            ("mixamorig:LeftHand", "mixamorig:LeftShoulder"),
            ("mixamorig:LeftHandIndex1", "mixamorig:LeftHand"),
            ("mixamorig:RightShoulder", "mixamorig:Spine"),
            ("mixamorig:RightHand", "mixamorig:RightShoulder"),
            ("mixamorig:RightHand@end", "mixamorig:RightHand"),
            ("mixamorig:Head", "mixamorig:Spine"),
            ("mixamorig:LeftUpLeg", "mixamorig:Hips"),
        ]
    )
    sides = limb_sides(parents, names)
    assert sides == ["", "", "left", "left", "left", "left", "right", "right", "right", "", ""]
    cols = limb_colours(parents, names)
    assert cols[4] == style.LEFT_ARM and cols[7] == style.RIGHT_ARM and cols[9] == style.BODY
    # a fist named by the user (no alias): the limb follows it, the other side by mirror name
    names2 = [n.replace("Hand", "Mitt") for n in names]
    assert limb_sides(parents, names2) == [""] * len(names)  # nothing to go by
    assert limb_sides(parents, names2, effector=4) == sides


def test_reach_figure_ranges_follow_the_reach_not_the_training_cloud():
    from jaxlrl.viz.plan import plot_reach, reach_span

    g = np.stack(np.meshgrid(np.linspace(0, 4, 5), np.linspace(10, 14, 5), indexing="ij"), -1)
    fist = np.concatenate([g[..., :1] - 2, g[..., 1:], g[..., :1] + 18], -1)  # [5, 5, 3]
    keep = np.ones((5, 5), bool)
    cloud = np.array([[-30.0, 0.0, -30.0], [55.0, 40.0, 55.0]])  # far-away training frames
    span = reach_span(fist[keep], None, [((-2, 12, 18), (2, 15, 23), "target", "t")])
    fig = plot_reach(
        fist, np.full((5, 5), 0.1), keep, threshold=15.0, units="inch", data_fist=cloud,
        boxes=[((-2, 12, 18), (2, 15, 23), "target", "t")],
    )  # fmt: skip
    side = fig.axes[1]
    assert side.get_xlim() == tuple(span[2]) and side.get_ylim() == tuple(span[1])
    assert span[2][0] > 15.0 and span[2][1] < 25.0
    plt.close(fig)
