"""Tests for the windows over the reduced field (METHOD 3).

Counts and rectangles are computed by hand from the thesis's layout
(320x240 px, B = 8 -> 40x30 cells, N = 10 -> 4 x 3 = 12 windows).
"""

from __future__ import annotations

import numpy as np
import pytest

from flowportrait.errors import FlowPortraitError
from flowportrait.field import dominant_orientation, make_windows, window_grid
from flowportrait.fits import WindowData


def _thesis_field(B=8):
    """A 240x320 px flow whose value encodes its own pixel: v = (x, y) / 100 + 1."""
    ys, xs = np.mgrid[0:30 * B, 0:40 * B]
    flow = np.zeros((30 * B, 40 * B, 2))
    # piecewise constant per block so the reduced vector is known exactly
    flow[..., 0] = (xs // B) + 1.0
    flow[..., 1] = (ys // B) + 1.0
    return dominant_orientation(flow, block=B)


def test_thesis_layout_12_windows():
    f = _thesis_field()
    assert f.shape == (30, 40)
    d = make_windows(f, 10, 10)
    assert isinstance(d, WindowData)
    assert d.n_windows == 12
    assert d.n_cells == 100
    assert d.grid_shape == (3, 4)
    # row-major order: window k at grid (k // 4, k % 4), rectangle in input px
    for k in range(12):
        r, c = divmod(k, 4)
        assert (int(d.x[k]), int(d.y[k]), int(d.width[k]), int(d.height[k])) == (80 * c, 80 * r, 80, 80)
    assert d.cell_size == 8.0


def test_stride_5_counts():
    f = _thesis_field()
    d = make_windows(f, 10, 5)
    # columns: 0, 5, ..., 30 -> 7; rows: 0, 5, 10, 15, 20 -> 5
    assert d.grid_shape == (5, 7)
    assert d.n_windows == 35
    assert sorted(set(d.x.tolist())) == [0, 40, 80, 120, 160, 200, 240]
    assert sorted(set(d.y.tolist())) == [0, 40, 80, 120, 160]
    assert (d.width == 80).all() and (d.height == 80).all()


def test_stride_that_does_not_divide():
    rows, cols, grid = window_grid((30, 40), 10, 7)
    # 0, 7, 14, 21, 28 fit in 40 columns (28 + 10 = 38), 35 would not; rows 0, 7, 14 (14 + 10 = 24)
    assert grid == (3, 5)
    assert sorted(set(cols.tolist())) == [0, 7, 14, 21, 28]
    assert sorted(set(rows.tolist())) == [0, 7, 14]
    assert len(rows) == len(cols) == 15


def test_stride_1_count():
    _, _, grid = window_grid((30, 40), 10, 1)
    assert grid == (21, 31)


def test_positions_and_vectors_of_cells():
    B = 8
    f = _thesis_field(B)
    d = make_windows(f, 10, 5)
    # window 8 = grid (1, 1): top-left cell (row 5, col 5)
    k = 1 * 7 + 1
    assert (int(d.x[k]), int(d.y[k])) == (40, 40)
    # its cells row-major: cell m at (row 5 + m // 10, col 5 + m % 10)
    for m in (0, 1, 9, 10, 57, 99):
        row, col = 5 + m // 10, 5 + m % 10
        assert d.positions[k, m].tolist() == pytest.approx([3.5 + 8 * col, 3.5 + 8 * row])
        # the reduced vector was (col + 1, row + 1) by construction
        assert d.vectors[k, m].tolist() == pytest.approx([col + 1.0, row + 1.0])
        assert d.weights[k, m] == 1.0
    # every position lies inside its window's rectangle
    x, y = d.positions[..., 0], d.positions[..., 1]
    assert (x >= d.x[:, None]).all() and (x < (d.x + d.width)[:, None]).all()
    assert (y >= d.y[:, None]).all() and (y < (d.y + d.height)[:, None]).all()


def test_orientation_and_weights_carried():
    flow = np.zeros((4, 6, 2))
    flow[:, :2] = (0.0, 1.0)
    flow[:, 2:4] = (0.01, 0.0)
    flow[:, 4:] = (-1.0, 1.0)
    f = dominant_orientation(flow, block=2, noise_threshold=0.05)
    d = make_windows(f)
    assert d.n_windows == 1 and d.n_cells == 6
    np.testing.assert_allclose(d.orientation[0], [np.pi / 2, 0, 3 * np.pi / 4] * 2, atol=1e-12)
    assert d.weights[0].tolist() == [1.0, 0.0, 1.0] * 2


def test_whole_field_default():
    f = dominant_orientation(np.ones((30, 45, 2)), block=4)  # 7 x 11 cells, remainder dropped
    d = make_windows(f)
    assert d.n_windows == 1
    assert d.n_cells == 7 * 11
    assert (int(d.x[0]), int(d.y[0]), int(d.width[0]), int(d.height[0])) == (0, 0, 44, 28)
    np.testing.assert_allclose(d.positions[0], f.positions().reshape(-1, 2))


def test_block_1_windows_are_pixels():
    f = dominant_orientation(np.ones((6, 9, 2)), block=1)
    d = make_windows(f, 3)
    assert d.grid_shape == (2, 3)
    assert d.positions[4, 0].tolist() == [3.0, 3.0]
    assert (int(d.x[4]), int(d.y[4]), int(d.width[4])) == (3, 3, 3)


def test_rectangular_window():
    f = dominant_orientation(np.ones((30, 40, 2)), block=1)
    d = make_windows(f, (10, 20))
    assert d.grid_shape == (3, 2)
    assert d.n_cells == 200
    assert (int(d.width[0]), int(d.height[0])) == (20, 10)


def test_window_equal_to_field_is_one_window():
    f = dominant_orientation(np.ones((30, 40, 2)), block=1)
    d = make_windows(f, 30)  # default stride = 30: the columns 30..39 are unused
    assert d.grid_shape == (1, 1)
    assert make_windows(f, 30, 1).grid_shape == (1, 11)


@pytest.mark.parametrize("size", [31, 64, (31, 10), (10, 41)])
def test_window_larger_than_field_raises(size):
    f = dominant_orientation(np.ones((30, 40, 2)), block=1)
    with pytest.raises(FlowPortraitError) as exc:
        make_windows(f, size)
    msg = str(exc.value)
    assert "window" in msg and "40x30" in msg and "\n" not in msg


@pytest.mark.parametrize("size", [0, -3, 2.5, "10", (10,), (1, 2, 3), True])
def test_bad_window_raises(size):
    f = dominant_orientation(np.ones((30, 40, 2)), block=1)
    with pytest.raises(FlowPortraitError):
        make_windows(f, size)


@pytest.mark.parametrize("stride", [0, -1, 1.5, "2"])
def test_bad_stride_raises(stride):
    f = dominant_orientation(np.ones((30, 40, 2)), block=1)
    with pytest.raises(FlowPortraitError) as exc:
        make_windows(f, 10, stride)
    assert "stride" in str(exc.value)


def test_cover_adds_edge_flush_windows_so_every_cell_is_used():
    # 29 x 19 cells (a 238x158 frame at B = 8) with 10 x 10 windows, stride 10:
    # without cover, columns 20-28 and rows 10-18 lie in no window.
    rows, cols, grid = window_grid((19, 29), 10, 10)
    assert grid == (1, 2)
    rows_c, cols_c, grid_c = window_grid((19, 29), 10, 10, cover=True)
    assert grid_c == (2, 3)
    assert sorted(set(rows_c.tolist())) == [0, 9]
    assert sorted(set(cols_c.tolist())) == [0, 10, 19]
    covered = np.zeros((19, 29), bool)
    for r, c in zip(rows_c, cols_c):
        covered[r:r + 10, c:c + 10] = True
    assert covered.all()
    # An exact tiling is unchanged.
    assert window_grid((30, 40), 10, 10, cover=True)[2] == (3, 4)
