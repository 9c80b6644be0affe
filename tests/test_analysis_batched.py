"""The analysis's batched steps against the plain computations they replace, bit for bit.

Each fast step of the detector's per-frame analysis must give exactly the
numbers of the straightforward computation: the effective cells' lag sums
written from the residuals straight into their stack against the sums of the
residual planes; the inflation of stacked groups of windows (one pass, the
radial sums per group) against one call per group; a stacked fit of groups on
a grid and off one against the separate fits; the windows' vectors, the
camera-motion fit's moving cells and the photometric check's changed pixels
gathered by ``take``/``compress`` against a plain index. Inputs vary: masked
and NaN cells, every cell used and none, float32 and float64 fields.
"""

from __future__ import annotations

import numpy as np
import pytest

from flowportrait.detect._reliability import flow_residual
from flowportrait.detect.ego import estimate_ego_motion
from flowportrait.field import dominant_orientation, make_windows
from flowportrait.fits import WindowData
from flowportrait.fits import _ncells


def _field(rng, h, w, dtype, nan=0.0, thr=0.05):
    """The orientation field of a noisy affine flow (``nan``: the share of NaN pixels)."""
    H, W = 8 * h, 8 * w
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    A = rng.normal(size=(2, 2)) * 0.02
    flow = np.stack([A[0, 0] * (x - W / 2) + A[0, 1] * (y - H / 2), A[1, 0] * (x - W / 2) + A[1, 1] * (y - H / 2)], -1)
    flow += rng.normal(size=flow.shape) * 0.3
    flow = flow.astype(dtype)
    if nan:
        flow[rng.random((H, W)) < nan] = np.nan
    return dominant_orientation(flow, 8, thr)


def _same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("share", [0.0, 0.4, 1.0])
def test_residual_lag_statistics_equal_those_of_the_residual_planes(share):
    rng = np.random.default_rng(3)
    for (R, C), n in (((10, 10), 12), ((30, 40), 1), ((5, 7), 4)):
        m = R * C
        L = np.stack(np.meshgrid(np.arange(C) * 8.0, np.arange(R) * 8.0), -1).reshape(m, 2)
        grid = _ncells.grid_of(L)
        u, px, v, py = (rng.normal(size=(n, m)) for _ in range(4))
        mask = rng.random((n, m)) >= share  # share: the share of cells left out
        mask[0] = True  # a window with every cell
        planes = np.stack([u - px, v - py])
        want = _ncells._lag_statistics_planes(planes, mask, grid)
        assert _same(_ncells._residual_statistics(u, px, v, py, mask, grid), want)
    # cells not in grid order take the general path and give its numbers
    perm = np.random.default_rng(4).permutation(100)
    L = np.stack(np.meshgrid(np.arange(10) * 8.0, np.arange(10) * 8.0), -1).reshape(100, 2)[perm]
    grid = _ncells.grid_of(L)
    u, px, v, py = (rng.normal(size=(3, 100)) for _ in range(4))
    mask = rng.random((3, 100)) > 0.3
    assert _same(_ncells._residual_statistics(u, px, v, py, mask, grid),
                 _ncells._lag_statistics_planes(np.stack([u - px, v - py]), mask, grid))


def test_inflation_of_stacked_groups_is_each_groups_own():
    rng = np.random.default_rng(5)
    parts, grids = [], []
    for (R, C), n in (((10, 10), 12), ((30, 40), 1), ((6, 9), 5), ((3, 3), 2)):
        m = R * C
        L = np.stack(np.meshgrid(np.arange(C) * 8.0, np.arange(R) * 8.0), -1).reshape(m, 2)
        res = rng.normal(size=(n, m, 2))
        res += np.roll(res, 1, axis=1)  # positive lag-1 correlation
        mask = rng.random((n, m)) > 0.25
        mask[-1] = False  # a window without cells: f = 1
        S = _ncells.lag_statistics(res, mask, _ncells.grid_of(L))
        parts.append((S, R, C))
        grids.append((n, R, C))
    want = np.concatenate([_ncells.inflation_from_statistics(S, R, C) for S, R, C in parts])
    got = _ncells.inflation_from_groups(np.concatenate([p[0] for p in parts]), grids)
    assert _same(got, want)
    assert (got[[11, 12, 17, 19]] == 1.0).all() and (got > 1.0).any()


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_stacked_fit_of_grid_and_scattered_groups_is_the_separate_fits(dtype, assert_stacked_is_separate):
    rng = np.random.default_rng(6)
    fld = _field(rng, 30, 40, dtype, nan=0.03)
    grid = make_windows(fld, 10, 10, cover=True)
    whole = make_windows(fld, None)
    # the same cells without a shared layout (points, no grid): the inflation is 1 there
    pts = WindowData.from_points(grid.positions[3].copy(), grid.vectors[3].copy(), weights=grid.weights[3].copy())
    stacked = assert_stacked_is_separate([grid, pts, whole, make_windows(fld, (7, 9), 4)])
    assert (stacked.extras["inflation"][grid.n_windows] == 1.0) and (stacked.extras["inflation"] > 1.0).any()


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_window_vectors_are_the_fields_cells_indexed(dtype):
    rng = np.random.default_rng(8)
    fld = _field(rng, 30, 40, dtype, nan=0.05)
    for size, stride in ((10, 10), (10, 5), ((7, 9), 4), (3, 2)):
        d = make_windows(fld, size, stride, cover=True)
        cells = np.arange(30 * 40).reshape(30, 40)
        flat = make_windows(fld.__class__(theta=cells.astype(float), direction=fld.direction, magnitude=fld.magnitude,
                                          coherence=fld.coherence, weights=fld.weights, valid=fld.valid,
                                          block=8, input_shape=fld.input_shape, noise_threshold=0.0),
                            size, stride, cover=True).orientation.astype(np.int64)
        assert _same(d.vectors, fld.vectors.reshape(-1, 2)[flat])
        assert _same(d.weights, fld.weights.reshape(-1)[flat])


def test_camera_motion_fit_reads_the_moving_cells_in_order():
    rng = np.random.default_rng(9)
    fld = _field(rng, 30, 40, np.float32, thr=0.0)
    moving = fld.weights > 0
    pos, U = fld.positions()[moving], fld.vectors[moving]
    # the reference: the same robust fit from the boolean subscripts
    c = pos.mean(0)
    s = max(float(np.abs(pos - c).max()), 1.0)
    X = np.column_stack([(pos - c) / s, np.ones(len(pos))])
    P = np.linalg.lstsq(X, U, rcond=None)[0]
    ego = estimate_ego_motion(fld, min_inliers=0.0)
    assert moving.mean() > 0.5 and ego.inliers > 0.3
    np.testing.assert_allclose(ego.A, P[:2].T / s, rtol=0.2, atol=2e-3)  # the robust fit is near the plain one


def test_photometric_check_with_a_mask_equals_the_check_of_a_nan_flow():
    rng = np.random.default_rng(10)
    import cv2

    a = cv2.GaussianBlur(rng.integers(0, 255, (240, 320)).astype(np.uint8), (0, 0), 4)
    a = cv2.normalize(a, None, 0, 255, cv2.NORM_MINMAX)  # a smooth texture: the coarse check resolves its motion
    b = np.roll(a, 3, axis=1)
    flow = np.zeros((240, 320, 2), np.float32)
    flow[..., 0] = 3.0
    flow += rng.normal(size=flow.shape).astype(np.float32) * 0.3
    mask = np.zeros((240, 320), bool)
    mask[:33, :173] = True
    mask[100:160, 200:260] = True
    nan = flow.copy()
    nan[mask] = np.nan
    got = flow_residual(a, b, flow, 8, mask=mask)
    assert _same(got, flow_residual(a, b, nan, 8))
    assert got[1] < 0.5 * got[0]


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_field_from_vectors_is_the_plain_computation(dtype):
    from flowportrait.field import OrientationField

    rng = np.random.default_rng(11)
    v = rng.normal(size=(30, 40, 2)).astype(dtype)
    v[rng.random((30, 40)) < 0.1, rng.integers(0, 2)] = np.nan
    valid = rng.random((30, 40)) > 0.2
    for val in (None, valid):
        f = OrientationField.from_vectors(v, block=8, input_shape=(240, 320), noise_threshold=0.3, valid=val)
        w = np.asarray(v, np.float64)
        ok = np.isfinite(w).all(-1) if val is None else (val & np.isfinite(w).all(-1))
        w = np.where(ok[..., None], w, 0.0)
        mag = np.sqrt(w[..., 0] * w[..., 0] + w[..., 1] * w[..., 1])
        d = np.arctan2(w[..., 1], w[..., 0])
        assert _same(f.valid, ok) and _same(f.magnitude, mag) and _same(f.direction, d)
        assert _same(f.theta, np.mod(d, np.pi)) and _same(f.weights, (ok & (mag > 0.3)).astype(np.float64))


def test_camera_motion_compensation_is_the_plain_computation():
    from flowportrait.detect.ego import INLIER_TOLERANCE, EgoMotion, compensate

    rng = np.random.default_rng(12)
    fld = _field(rng, 30, 40, np.float32, nan=0.02, thr=0.0)
    fit = estimate_ego_motion(fld, min_inliers=0.0)  # the field's own affine motion: most cells follow it
    A, b = fit.A, fit.b
    ego = EgoMotion(A=A, b=b, applied=True, moving=0.9, inliers=0.8)
    got = compensate(fld, ego)
    model = fld.positions() @ A.T + b
    resid = fld.vectors - model
    follows = np.hypot(resid[..., 0], resid[..., 1]) <= INLIER_TOLERANCE * np.hypot(model[..., 0], model[..., 1])
    resid = np.where(((fld.weights > 0) & ~follows)[..., None], resid, 0.0)
    assert _same(got.magnitude, np.sqrt(resid[..., 0] ** 2 + resid[..., 1] ** 2))
    assert _same(got.direction, np.arctan2(resid[..., 1], resid[..., 0]))
    assert _same(got.valid, fld.valid) and 0 < (got.weights > 0).sum() < (fld.weights > 0).sum()
