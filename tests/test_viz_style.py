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
