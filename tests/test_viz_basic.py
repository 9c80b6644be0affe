"""Middlebury colour coding (hand-computed colours) and the first plots."""

from __future__ import annotations

from dataclasses import dataclass

import matplotlib.image as mpimg
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from matplotlib.axes import Axes

from flowportrait.errors import FlowPortraitError, InputError
from flowportrait.viz import (
    COLORWHEEL,
    color_wheel_image,
    flow_to_color,
    new_axes,
    plot_flow_color,
    plot_timeline,
    save_figure,
)


def one(dx, dy, max_flow=1.0):
    return flow_to_color(np.array([[[dx, dy]]], dtype=float), max_flow)[0, 0].tolist()


# ----------------------------------------------------------------------------- wheel


def test_wheel_table():
    # Baker et al.: RY=15, YG=6, GC=4, CB=11, BM=13, MR=6, starting at pure red
    assert COLORWHEEL.shape == (55, 3) and COLORWHEEL.dtype == np.uint8
    for row, rgb in [(0, (255, 0, 0)), (15, (255, 255, 0)), (21, (0, 255, 0)),
                     (25, (0, 255, 255)), (36, (0, 0, 255)), (49, (255, 0, 255))]:
        assert tuple(COLORWHEEL[row]) == rgb
    # RY ramp: green = floor(255 * i / 15)
    assert COLORWHEEL[7, 1] == 119 and COLORWHEEL[54].tolist() == [255, 0, 43]


def test_hand_checked_colours():
    assert one(1.0, 0.0) == [255, 0, 0]  # rightward at max: the wheel's first colour
    assert one(-0.0, -0.0) == [255, 255, 255]  # zero flow: white
    assert one(0.0, 0.0) == [255, 255, 255]
    assert one(np.nan, 0.0) == [0, 0, 0] and one(0.0, np.nan) == [0, 0, 0]
    assert one(0.5, 0.0) == [255, 127, 127]  # half saturation: 1 - 0.5 (1 - c)
    assert one(2.0, 0.0) == [191, 0, 0]  # beyond max: 0.75 * c
    # leftward: a = 0 -> wheel position 27 = CB row 2: (0, 255 - floor(510 / 11), 255)
    assert one(-1.0, 0.0) == [0, 209, 255]
    # downward (+y): a = -1/2 -> position 13.5 between RY rows 13 and 14 (G 221, 238)
    r, g, b = one(0.0, 1.0)
    assert r == 255 and abs(g - 229) <= 1 and b == 0
    # upward: a = +1/2 -> position 40.5 between BM rows 40 and 41 (R 78, 98)
    r, g, b = one(0.0, -1.0)
    assert abs(r - 88) <= 1 and g == 0 and b == 255


def test_max_flow_scaling():
    rng = np.random.default_rng(0)
    f = rng.normal(0, 3, (20, 30, 2))
    # the same field at twice the speed with twice the max looks the same
    np.testing.assert_array_equal(flow_to_color(f, 5.0), flow_to_color(2 * f, 10.0))
    # None = the image's own largest flow
    top = np.hypot(f[..., 0], f[..., 1]).max()
    np.testing.assert_array_equal(flow_to_color(f), flow_to_color(f, top))
    # a fixed max: the slower field is paler (closer to white) everywhere
    slow, fast = flow_to_color(0.5 * f, 20.0), flow_to_color(f, 20.0)
    assert (slow.astype(int).sum(-1) >= fast.astype(int).sum(-1)).all()
    # all-zero field with max_flow=None is white, not a division error
    assert (flow_to_color(np.zeros((3, 4, 2))) == 255).all()


@settings(max_examples=40, deadline=None)
@given(
    arrays(
        np.float64,
        (4, 5, 2),
        elements=st.one_of(st.just(0.0), st.floats(1e-3, 50), st.floats(-50, -1e-3)),
    ),
    st.integers(-4, 4),
)
def test_per_image_max_is_scale_free(f, k):
    # scaling by a power of two is exact in floating point
    assert np.array_equal(flow_to_color(f), flow_to_color(f * 2.0**k))


def test_flow_to_color_shape_and_errors():
    out = flow_to_color(np.zeros((7, 9, 2), np.float32))
    assert out.shape == (7, 9, 3) and out.dtype == np.uint8
    with pytest.raises(InputError, match=r"\(H, W, 2\)"):
        flow_to_color(np.zeros((7, 9)))
    with pytest.raises(InputError, match=r"\(H, W, 2\)"):
        flow_to_color(np.zeros((7, 9, 3)))
    for bad in (0, -1.0, np.nan, np.inf, "2"):
        with pytest.raises(FlowPortraitError, match="max_flow"):
            flow_to_color(np.zeros((2, 2, 2)), bad)


def test_color_wheel_image():
    img = color_wheel_image(101)
    assert img.shape == (101, 101, 3) and img.dtype == np.uint8
    assert img[50, 50].tolist() == [255, 255, 255]  # centre: zero flow
    assert img[0, 0].tolist() == [255, 255, 255]  # outside the disc
    assert img[50, 100].tolist() == [255, 0, 0]  # right edge: red
    r, g, b = img[100, 50]
    assert r == 255 and g > 200 and b == 0  # bottom: yellow (dy down)
    assert img[50, 0].tolist() == [0, 209, 255]  # left: cyan-blue
    with pytest.raises(FlowPortraitError, match="size"):
        color_wheel_image(3)


# ----------------------------------------------------------------------------- plots


def xspan(patch):
    """Data x-extent of an axvspan patch (Rectangle in mpl >= 3.9, Polygon before)."""
    if hasattr(patch, "get_width"):
        return patch.get_x(), patch.get_x() + patch.get_width()
    xy = np.asarray(patch.get_xy())
    return xy[:, 0].min(), xy[:, 0].max()


def by_gid(artists, gid):
    return [a for a in artists if a.get_gid() == gid]


@dataclass
class Event:
    start: int
    end: int


def test_timeline_artists():
    t = 100
    scores = np.linspace(0, 1, t)
    scores[5] = np.nan
    labels = np.zeros(t, int)
    labels[20:30] = 1
    labels[60:] = 1
    anomaly = np.zeros(t, bool)
    anomaly[25:40] = True
    ax = plot_timeline(scores, anomaly=anomaly, threshold=0.7, labels=labels,
                       events=[(25, 40), Event(70, 80)])
    assert isinstance(ax, Axes)
    (line,) = by_gid(ax.lines, "score")
    np.testing.assert_array_equal(line.get_xdata(), np.arange(t))
    np.testing.assert_array_equal(line.get_ydata(), scores)
    spans = by_gid(ax.patches, "label-span")
    assert [xspan(p) for p in spans] == [(19.5, 29.5), (59.5, 99.5)]
    assert [xspan(p) for p in by_gid(ax.patches, "anomaly-span")] == [(24.5, 39.5)]
    assert [xspan(p) for p in by_gid(ax.patches, "event-span")] == [(24.5, 39.5), (69.5, 79.5)]
    assert len(by_gid(ax.lines, "event-start")) == 2
    (thr,) = by_gid(ax.lines, "threshold")
    assert thr.get_ydata()[0] == 0.7
    assert ax.get_xlim() == (-0.5, 99.5)
    lo, hi = ax.get_ylim()
    assert lo < 0 and hi > 1
    assert ax.get_xlabel() == "frame"
    assert "labelled abnormal" in [tx.get_text() for tx in ax.get_legend().get_texts()]


def test_timeline_seconds_and_given_axes():
    ax0 = new_axes()
    labels = np.r_[np.zeros(30), np.ones(30)]
    ax = plot_timeline(np.arange(60.0), labels=labels, fps=30, ax=ax0)
    assert ax is ax0
    (line,) = by_gid(ax.lines, "score")
    np.testing.assert_allclose(line.get_xdata(), np.arange(60) / 30)
    (span,) = by_gid(ax.patches, "label-span")
    np.testing.assert_allclose(xspan(span), (29.5 / 30, 59.5 / 30))
    assert ax.get_xlabel() == "time (s)"
    assert by_gid(ax.patches, "anomaly-span") == []


def test_timeline_errors():
    with pytest.raises(InputError, match="one per frame"):
        plot_timeline(np.zeros((3, 3)))
    with pytest.raises(InputError, match="`labels` must be a 1-D array of 5"):
        plot_timeline(np.zeros(5), labels=np.zeros(4))
    with pytest.raises(FlowPortraitError, match="fps"):
        plot_timeline(np.zeros(5), fps=0)
    with pytest.raises(FlowPortraitError, match="event"):
        plot_timeline(np.zeros(5), events=[3])
    with pytest.raises(FlowPortraitError, match="Axes"):
        plot_timeline(np.zeros(5), ax="not an axes")


def test_flow_color_plot():
    yy, xx = np.mgrid[0:30, 0:40]
    flow = np.dstack([xx - 20.0, yy - 15.0]).astype(np.float32)
    ax = plot_flow_color(flow, max_flow=10.0)
    (im,) = ax.images
    assert im.get_gid() == "flow-image"
    np.testing.assert_array_equal(np.asarray(im.get_array()), flow_to_color(flow, 10.0))
    assert ax.get_xlim() == (-0.5, 39.5) and ax.get_ylim() == (29.5, -0.5)  # y down
    assert "10" in ax.get_title()
    insets = [a for a in ax.child_axes if a.get_gid() == "colorwheel"]
    assert len(insets) == 1
    ax2 = plot_flow_color(flow, legend=False)
    assert [a for a in ax2.child_axes if a.get_gid() == "colorwheel"] == []
    assert "25" in ax2.get_title()  # per-image max: |(20, 15)| = 25


def test_save_figure_png_not_blank(tmp_path):
    rng = np.random.default_rng(1)
    ax = plot_timeline(rng.random(50), labels=rng.random(50) > 0.7, threshold=0.5)
    out = save_figure(ax, tmp_path / "sub" / "timeline.png", dpi=50)
    assert out.exists()
    img = mpimg.imread(out)
    assert img.shape[:2] == (150, 400)  # figsize (8, 3) inches at 50 dpi
    assert img[..., :3].std() > 0.05  # not a blank page
    fig_out = save_figure(plot_flow_color(rng.normal(size=(12, 16, 2))).figure, tmp_path / "flow.png")
    img = mpimg.imread(fig_out)
    assert img[..., :3].std() > 0.05
    with pytest.raises(FlowPortraitError, match="suffix must be one of"):
        save_figure(ax, tmp_path / "timeline.xyz")
    with pytest.raises(FlowPortraitError, match="Figure or Axes"):
        save_figure(np.zeros(3), tmp_path / "a.png")
