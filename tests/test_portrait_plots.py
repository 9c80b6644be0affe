"""Portrait plots (viz.portraits): the artists match the analytic fields they draw.

Truth: fields built from known systems ``v = A (p - c)`` (a center on the left,
a saddle on the right; a single center window), whose types and critical points
are known without the code under test.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from matplotlib.colors import to_rgb

from flowportrait.errors import FlowPortraitError
from flowportrait.fits._data import WindowData
from flowportrait.pipeline import fit_field
from flowportrait.synthetic.fields import affine_field
from flowportrait.viz.overlay import TYPE_COLORS
from flowportrait.viz.plots import new_axes, save_figure
from flowportrait.viz.portraits import plot_fit, plot_linear_steps, plot_portrait_field, type_color

H, W = 160, 320
CENTER_CP = np.array([79.5, 79.5])
SADDLE_CP = np.array([239.5, 79.5])


def by_gid(artists, gid):
    return [a for a in artists if a.get_gid() == gid]


@pytest.fixture(scope="module")
def two_field():
    """Left half: clockwise center about CENTER_CP; right half: saddle about SADDLE_CP."""
    Ac = np.array([[0.0, -0.05], [0.05, 0.0]])
    As = np.array([[0.05, 0.0], [0.0, -0.05]])
    f = np.empty((H, W, 2))
    f[:, : W // 2] = affine_field(Ac, -Ac @ CENTER_CP, (H, W))[:, : W // 2]
    f[:, W // 2 :] = affine_field(As, -As @ SADDLE_CP, (H, W))[:, W // 2 :]
    return f.astype(np.float32)


@pytest.fixture(scope="module")
def two_fit(two_field):
    # block 8 -> 40 x 20 cells, windows of 20 cells: 2 windows (left = center, right = saddle)
    return fit_field(two_field, method="lsq", block=8, window=20)


@pytest.fixture(scope="module")
def center_window():
    c = np.array([37.0, 41.0])
    A = np.array([[0.0, -0.08], [0.08, 0.0]])
    f = affine_field(A, -A @ c, (80, 80)).astype(np.float32)
    return c, fit_field(f, method="linear", block=8, rng=0)


def _png_stats(path):
    img = cv2.imread(str(path))
    assert img is not None
    return img, float(img.std()), len(np.unique(img.reshape(-1, 3), axis=0))


def test_type_color_matches_overlay_palette():
    for name, rgb in TYPE_COLORS.items():
        assert type_color(name) == pytest.approx(tuple(v / 255 for v in rgb))
    assert type_color(4) == type_color("saddle")
    with pytest.raises(FlowPortraitError):
        type_color("vortex")


def test_portrait_field_artists(two_fit):
    assert two_fit.portraits.names == ["center", "saddle"]  # the analytic truth
    ax = plot_portrait_field(two_fit)
    wins = by_gid(ax.patches, "window")
    assert len(wins) == 2
    for patch, name in zip(wins, ["center", "saddle"]):
        assert to_rgb(patch.get_edgecolor()) == pytest.approx(tuple(v / 255 for v in TYPE_COLORS[name]))
    # window rectangles in pixel-edge coordinates: [x - 0.5, x + w - 0.5)
    assert wins[1].get_x() == pytest.approx(159.5) and wins[1].get_width() == pytest.approx(160)
    cps = by_gid(ax.collections, "critical-points")
    assert len(cps) == 1
    np.testing.assert_allclose(cps[0].get_offsets(), [CENTER_CP, SADDLE_CP], atol=0.5)
    assert len(by_gid(ax.collections, "fit-streamlines")) == 2
    assert len(by_gid(ax.collections, "field-arrows")) == 1
    labels = [t.get_text() for t in by_gid(ax.texts, "window-label")]
    assert labels == ["center", "saddle"]
    # image orientation: y down
    assert ax.get_ylim()[0] > ax.get_ylim()[1]


def test_portrait_field_png_not_blank(tmp_path, two_fit):
    path = save_figure(plot_portrait_field(two_fit), tmp_path / "field.png", dpi=60)
    img, std, ncol = _png_stats(path)
    assert std > 20 and ncol > 50
    # both type colours appear in the picture
    for name in ("center", "saddle"):
        r, g, b = TYPE_COLORS[name]
        close = (np.abs(img.astype(int) - [b, g, r]).sum(-1) < 30).sum()
        assert close > 100, name


def test_linear_steps_on_a_center(center_window):
    c, ff = center_window
    axes = plot_linear_steps(ff.windows, index=0, rng=0)
    assert axes.shape == (3,)
    a1, a2, a3 = axes
    n_moving = int((ff.windows.weights[0] > 0).sum())
    cells = by_gid(a1.collections, "cluster-cells")
    assert len(cells) == 1 and len(cells[0].get_offsets()) == n_moving
    # the clusters are coloured by label: as many colours as clusters
    assert 2 <= len({tuple(fc) for fc in cells[0].get_facecolors()}) <= 6
    kept = by_gid(a2.lines, "fit-line")
    assert len(kept) >= 2
    # isoclines of a center pass through its critical point (within a cell)
    for ln in kept:
        (x1, y1), (x2, y2) = ln._xy1, ln._xy2
        d = abs((x2 - x1) * (y1 - c[1]) - (x1 - c[0]) * (y2 - y1)) / np.hypot(x2 - x1, y2 - y1)
        assert d < 8
    lp = by_gid(a2.lines, "lines-point")[0].get_xydata()[0]
    np.testing.assert_allclose(lp, c, atol=4)
    cp = by_gid(a2.lines, "critical-point")[0].get_xydata()[0]
    np.testing.assert_allclose(cp, c, atol=0.5)
    assert len(by_gid(a3.collections, "portrait-streamlines")) == 1
    assert "center" in a3.get_title()


def test_linear_steps_uses_given_result_and_one_axes(center_window):
    c, ff = center_window
    ax = new_axes((4, 4))
    out = plot_linear_steps(ff.windows, ax, result=ff.result)
    assert all(a is ax for a in out)
    assert by_gid(ax.lines, "critical-point")
    assert by_gid(ax.collections, "portrait-streamlines")


def test_plot_fit_linear_has_steps_row(tmp_path, center_window, two_fit):
    _, ff = center_window
    fig = plot_fit(ff, title="center")
    assert len(fig.axes) == 4
    assert by_gid(fig.axes[0].patches, "selected-window")
    fig2 = plot_fit(two_fit)
    assert len(fig2.axes) == 1  # lsq: no steps by default
    fig3 = plot_fit(two_fit, linear_steps=True, window_index=1)
    assert len(fig3.axes) == 4
    assert "saddle" in fig3.axes[3].get_title()
    _, std, _ = _png_stats(save_figure(fig3, tmp_path / "fit.png", dpi=50))
    assert std > 20


def test_errors(two_fit, center_window):
    with pytest.raises(FlowPortraitError, match="FieldFit"):
        plot_portrait_field(np.zeros((4, 4, 2)))
    with pytest.raises(FlowPortraitError, match="index"):
        plot_linear_steps(two_fit.windows, index=2)
    with pytest.raises(FlowPortraitError, match="linear"):
        plot_linear_steps(two_fit.windows, result=two_fit.result)
    with pytest.raises(FlowPortraitError, match="window_index"):
        plot_fit(two_fit, linear_steps=True, window_index=5)
    with pytest.raises(FlowPortraitError, match="WindowData"):
        plot_linear_steps(center_window[1])
    assert isinstance(two_fit.windows, WindowData)
