"""The detector's fast analysis path against straightforward reference computations on real flow.

The flow is OpenCV's Farneback flow of a scikit-image texture moved by a known
linear motion (plus a masked rectangle); the references are written here the
plain way: per-block angles for the orientation field, one weighted
``np.linalg.lstsq`` per window for the fits, explicit lag loops for the
effective number of cells.
"""

from __future__ import annotations

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")
pytest.importorskip("skimage")

from flowportrait.detect import Detector  # noqa: E402
from flowportrait.field import dominant_orientation, make_windows  # noqa: E402
from flowportrait.fits import get_method  # noqa: E402
from flowportrait.fits._ncells import MIN_EFFECTIVE_CELLS, inflation  # noqa: E402
from flowportrait.synthetic.warps import texture, warp_image  # noqa: E402

MASK = np.zeros((240, 320), bool)
MASK[:33, :173] = True


@pytest.fixture(scope="module")
def real_flows():
    """Farneback flows of a real texture under two known motions (a spiral and a saddle), 240 x 320."""
    img = texture("astronaut", 320, 5, zoom=1.5)[:240]
    c = np.array([160.0, 120.0])
    out = []
    for A in (np.array([[0.008, -0.012], [0.012, 0.008]]), np.array([[0.01, 0.004], [0.004, -0.012]])):
        moved = warp_image(img, A, -A @ c)
        out.append(cv2.calcOpticalFlowFarneback(img, moved, None, 0.5, 3, 15, 3, 5, 1.2, 0))
    return out


def _reference_field(flow, block, mask):
    """Per-block dominant orientation the plain way: angles, float64 sums."""
    f = flow.astype(np.float64)
    H, W = f.shape[:2]
    h, w = H // block, W // block
    rho, direction, valid = np.zeros((h, w)), np.zeros((h, w)), np.zeros((h, w), bool)
    for i in range(h):
        for j in range(w):
            sl = (slice(i * block, (i + 1) * block), slice(j * block, (j + 1) * block))
            ok = ~mask[sl]
            if not ok.any():
                continue
            u, v = f[sl][..., 0][ok], f[sl][..., 1][ok]
            G, th = np.hypot(u, v), np.arctan2(v, u)
            t = 0.5 * np.arctan2((G**2 * np.sin(2 * th)).sum(), (G**2 * np.cos(2 * th)).sum())
            rho[i, j] = np.abs(G * np.cos(th - t)).sum() / block**2 / ok.mean()
            d = t if (G * np.cos(th - t)).sum() >= 0 else t + np.pi
            direction[i, j] = np.arctan2(np.sin(d), np.cos(d))
            valid[i, j] = True
    return rho, direction, valid


def test_float32_field_matches_the_plain_per_block_computation(real_flows):
    for flow in real_flows:
        fld = dominant_orientation(flow, 8, 0.05, MASK)
        rho, direction, valid = _reference_field(flow, 8, MASK)
        np.testing.assert_array_equal(fld.valid, valid)
        np.testing.assert_allclose(fld.magnitude, rho, rtol=2e-5, atol=1e-6)
        moving = rho > 0.05
        dd = np.angle(np.exp(1j * (fld.direction - direction)))[moving]
        assert np.abs(dd).max() < 1e-3


def _lstsq_windows(data):
    """Weighted ``np.linalg.lstsq`` per window: (A, b, rms residual, fit C)."""
    n = data.n_windows
    A, b, rms, C = np.zeros((n, 2, 2)), np.zeros((n, 2)), np.zeros(n), np.zeros(n)
    for i in range(n):
        p, v, w = data.positions[i], data.vectors[i], data.weights[i]
        X = np.column_stack([p, np.ones(len(p))])
        sw = np.sqrt(w)[:, None]
        beta = np.linalg.lstsq(X * sw, v * sw, rcond=None)[0]  # (3, 2): v = p @ A.T + b
        A[i], b[i] = beta[:2].T, beta[2]
        pred = X @ beta
        rms[i] = np.sqrt((w * ((v - pred) ** 2).sum(1)).sum() / w.sum())
        dth = np.arctan2(v[:, 1], v[:, 0]) - np.arctan2(pred[:, 1], pred[:, 0])
        C[i] = 1.0 - (w * np.abs(np.sin(dth))).sum() / w.sum()
    return A, b, rms, C


@pytest.mark.parametrize("size,stride", [(10, 10), (10, 1), (None, None)])
def test_lsq_matches_per_window_lstsq_on_real_flow(real_flows, size, stride):
    fld = dominant_orientation(real_flows[0], 8, 0.05, MASK)
    data = make_windows(fld, size, stride, cover=True)
    res = get_method("lsq")(data)
    ok = res.ok
    assert ok.sum() >= 0.8 * data.n_windows
    A, b, rms, C = _lstsq_windows(data.subset(ok))
    # relative to each window's own scale (an element of A near 0 has no relative precision of its own)
    assert (np.abs(res.A[ok] - A).max((1, 2)) <= 1e-9 * np.abs(A).max((1, 2))).all()
    assert (np.abs(res.b[ok] - b).max(1) <= 1e-9 * np.abs(b).max(1)).all()
    np.testing.assert_allclose(res.residual[ok], rms, rtol=1e-9)
    np.testing.assert_allclose(res.fit[ok], C, rtol=1e-9)


def _reference_inflation(res_grid, mask_grid):
    """``f`` of one window the plain way: lag-1 and lag-2 correlations over explicit cell pairs."""
    R, C = mask_grid.shape
    e = np.where(mask_grid[..., None], res_grid, 0.0)
    gam0 = (e**2).sum() / mask_grid.sum()
    if gam0 == 0:
        return 1.0

    def corr(h):
        out = []
        for dr, dc in ((0, h), (h, 0)):
            s = cnt = 0.0
            for r in range(R - dr):
                for c in range(C - dc):
                    if mask_grid[r, c] and mask_grid[r + dr, c + dc]:
                        s += float(e[r, c] @ e[r + dr, c + dc])
                        cnt += 1
            out.append(s / cnt / gam0 if cnt else 0.0)
        return sum(out) / 2.0

    r1, r2 = corr(1), corr(2)
    if r1 <= 0:
        f = 1.0
    else:
        r1c = min(max(r1, 1e-12), 1 - 1e-9)
        r2c = min(max(r2, 1e-300), r1c)
        kappa = min(max(np.log2(np.log(r2c) / np.log(r1c)), 1.0), 2.0)
        r = np.arange(1, max(1, min(R, C) // 2) + 1)
        f = 1.0 + (2 * np.pi * r * np.exp(np.log(r1c) * r**kappa)).sum()
    return float(np.clip(f, 1.0, max(mask_grid.sum() / MIN_EFFECTIVE_CELLS, 1.0)))


def test_effective_cells_match_explicit_lag_loops(real_flows):
    fld = dominant_orientation(real_flows[1], 8, 0.05, MASK)
    data = make_windows(fld, 10, 5, cover=True)
    rng = np.random.default_rng(2)
    resid = rng.normal(size=data.vectors.shape)
    resid = resid + np.roll(resid, 1, axis=1)  # correlated along the flat index: positive lag-1 correlations
    mask = data.weights > 0
    got = inflation(resid, mask, data.layout)
    want = [_reference_inflation(resid[i].reshape(10, 10, 2), mask[i].reshape(10, 10)) for i in range(data.n_windows)]
    np.testing.assert_allclose(got, want, rtol=1e-9)
    full = np.ones_like(mask)
    got = inflation(resid, full, data.layout)
    want = [_reference_inflation(resid[i].reshape(10, 10, 2), full[i].reshape(10, 10)) for i in range(data.n_windows)]
    np.testing.assert_allclose(got, want, rtol=1e-9)


def test_stacked_fit_is_the_separate_fits_row_for_row(real_flows, assert_stacked_is_separate):
    fld = dominant_orientation(real_flows[0], 8, 0.05, MASK)
    assert_stacked_is_separate([make_windows(fld, 10, 10, cover=True), make_windows(fld, None),
                                make_windows(fld, (7, 9), 4)])


def test_detector_features_equal_its_separate_window_and_whole_frame_fits(real_flows):
    det = Detector("reference", masks=[(0, 0, 173, 33)], fps=30)  # no camera-motion compensation
    det.zero_frame()
    for flow in real_flows:
        r = det.update_flow(flow)
        ff = det.field_fit(r.field)
        _, gres, gpt = det._whole_frame(r.field)
        np.testing.assert_array_equal(r.features.A, ff.result.A)
        np.testing.assert_array_equal(r.features.fit, ff.result.fit)
        np.testing.assert_array_equal(r.features.type, ff.portraits.type)
        assert r.features.global_fit == gres.fit[0]
        assert r.global_type == gpt.names[0]


def test_median_and_quantile_are_numpys_bit_for_bit():
    from flowportrait._numeric import median, quantile

    rng = np.random.default_rng(7)
    for trial in range(600):
        shape = [(int(rng.integers(1, 40)),), (int(rng.integers(1, 30)), int(rng.integers(1, 13)))][trial % 2]
        a = rng.normal(size=shape) * 10 ** rng.uniform(-3, 3)
        if trial % 5 == 0:
            a = np.round(a, 1)  # ties
        if trial % 7 == 0:
            a.ravel()[rng.integers(a.size)] = np.nan
        axis = [None, 0, -1][trial % 3] if a.ndim > 1 else None
        q = float(rng.choice([0.0, 0.05, 0.5, 0.9, 1.0, rng.random()]))
        np.testing.assert_array_equal(median(a, axis=axis), np.median(a, axis=axis))
        np.testing.assert_array_equal(quantile(a, q, axis=axis), np.quantile(a, q, axis=axis))
