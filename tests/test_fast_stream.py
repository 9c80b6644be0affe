"""The streaming analysis's fast paths against their plain definitions, on real flow.

The flow is OpenCV's Farneback flow of a scikit-image photograph moved by a
known motion; the references are written here the plain way: the masked
flow's photometric check computed on the NaN-masked flow itself, the robust
camera-motion fit as an explicit reweighted ``np.linalg.lstsq`` with
``np.median`` and ``np.hypot``, and the rolling medians as ``np.median`` of
the last rows.
"""

from __future__ import annotations

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")
pytest.importorskip("skimage")

from flowportrait.detect._reliability import flow_residual  # noqa: E402
from flowportrait.detect.ego import INLIER_TOLERANCE, ITERATIONS, estimate_ego_motion  # noqa: E402
from flowportrait.field import dominant_orientation  # noqa: E402
from flowportrait.synthetic.warps import texture, warp_image  # noqa: E402


@pytest.fixture(scope="module")
def pair():
    """A real texture, the same texture under a known zoom-and-pan, and the Farneback flow between them."""
    img = texture("astronaut", 320, 5, zoom=1.5)[:240]
    A = np.array([[0.012, -0.006], [0.006, 0.012]])
    moved = warp_image(img, A, np.array([1.5, -0.8]) - A @ np.array([160.0, 120.0]))
    flow = cv2.calcOpticalFlowFarneback(img, moved, None, 0.5, 3, 15, 3, 5, 1.2, 0)
    return img, moved, flow


@pytest.mark.parametrize("rect", [(0, 0, 173, 33), (37, 51, 90, 77), (0, 0, 320, 240)])
def test_masked_photometric_check_is_the_check_of_the_nan_masked_flow(pair, rect):
    img, moved, flow = pair
    mask = np.zeros(img.shape, bool)
    x, y, w, h = rect
    mask[y:y + h, x:x + w] = True  # not aligned with the coarse cells
    nan_masked = np.where(mask[..., None], np.float32(np.nan), flow)
    for block in (8, 6):
        np.testing.assert_array_equal(flow_residual(img, moved, flow, block, mask=mask),
                                      flow_residual(img, moved, nan_masked, block))
    plain = flow_residual(img, moved, flow, 8)
    if rect[2] * rect[3] < 0.5 * mask.size:  # the true flow explains most of the change
        assert plain[1] < 0.5 * plain[0]


def _plain_ego(fld):
    """The robust affine fit the plain way: sqrt-weighted lstsq, Cauchy weights from np.median of np.hypot."""
    moving = fld.weights > 0
    pos, U = fld.positions()[moving], fld.vectors[moving]
    X = np.column_stack([pos, np.ones(len(pos))])
    w = np.ones(len(pos))
    for it in range(ITERATIONS + 1):
        sw = np.sqrt(w)[:, None]
        P = np.linalg.lstsq(X * sw, U * sw, rcond=None)[0]
        r = np.hypot(*(U - X @ P).T)
        if it < ITERATIONS:
            scale = max(1.4826 * np.median(r), fld.noise_threshold, 1e-6)
            w = 1.0 / (1.0 + (r / (2.385 * scale)) ** 2)
    model = X @ P
    inliers = (r <= INLIER_TOLERANCE * np.hypot(*model.T) + fld.noise_threshold).sum() / fld.valid.sum()
    return P[:2].T, P[2], inliers, np.hypot(*model.T).mean()


def test_camera_motion_fit_is_the_plain_reweighted_least_squares(pair):
    _, _, flow = pair
    fld = dominant_orientation(flow, 8, 0.05)
    ego = estimate_ego_motion(fld)
    A, b, inliers, speed = _plain_ego(fld)
    np.testing.assert_allclose(ego.A, A, rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(ego.b, b, rtol=1e-7, atol=1e-7)
    assert ego.inliers == pytest.approx(inliers, abs=2.0 / fld.valid.sum())
    assert ego.speed == pytest.approx(speed, rel=1e-7)  # (the fit regularises its normal equations by 1e-9)
    np.testing.assert_allclose(ego.A, [[0.012, -0.006], [0.006, 0.012]], atol=2e-3)  # and it is the true motion


def test_median_and_quantile_of_long_histories_are_numpys_bit_for_bit():
    from flowportrait._numeric import PARTITION_MIN, median, quantile

    rng = np.random.default_rng(11)
    for trial in range(300):
        n = int(rng.integers(PARTITION_MIN - 2, 700))
        shape = [(n,), (n, int(rng.integers(1, 13))), (int(rng.integers(1, 5)), n)][trial % 3]
        a = rng.normal(size=shape) * 10 ** rng.uniform(-3, 3)
        if trial % 4 == 0:
            a = np.round(a, 1)  # ties
        if trial % 5 == 0:
            a.ravel()[rng.integers(a.size, size=int(rng.integers(1, 4)))] = np.nan
        axis = {0: None, 1: 0, 2: -1}[trial % 3]
        q = float(rng.choice([0.0, 0.1, 0.5, 0.9, 1.0, rng.random()]))
        np.testing.assert_array_equal(median(a, axis=axis), np.median(a, axis=axis))
        np.testing.assert_array_equal(quantile(a, q, axis=axis), np.quantile(a, q, axis=axis))


def test_mean_is_numpys_bit_for_bit():
    from flowportrait._numeric import mean

    rng = np.random.default_rng(4)
    for _ in range(300):
        shape = tuple(int(k) for k in rng.integers(1, 30, int(rng.integers(1, 4))))
        for dt in ("f4", "f8", "bool", "i8", "u1"):
            a = rng.random(shape) < 0.4 if dt == "bool" else (rng.standard_normal(shape) * 1e3).astype(dt)
            if a.shape[-1] > 1 and rng.random() < 0.3:
                a = a[..., ::2]  # not contiguous
            for axis in (None, *range(a.ndim)):
                want, got = np.mean(a, axis=axis), mean(a, axis=axis)
                assert type(got) is type(want) and np.asarray(got).dtype == np.asarray(want).dtype
                assert np.asarray(got).tobytes() == np.asarray(want).tobytes()
    with pytest.warns(RuntimeWarning):
        assert np.isnan(mean(np.zeros(0)))


def test_solve_is_numpys_bit_for_bit_and_raises_as_it_does():
    from flowportrait._numeric import solve

    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(1, 5))
        G = rng.standard_normal((n, n))
        B = rng.standard_normal((n, 2))
        assert solve(G, B).tobytes() == np.linalg.solve(G, B).tobytes()
        S = rng.standard_normal((6, 3, 3))
        t = rng.standard_normal((6, 3, 1))
        assert solve(S, t).tobytes() == np.linalg.solve(S, t).tobytes()
        T = rng.standard_normal((3, 6)).T[:3]  # not contiguous
        R = rng.standard_normal((4, 2))[::-1][:3]
        assert solve(T, R).tobytes() == np.linalg.solve(T, R).tobytes()
    with pytest.raises(np.linalg.LinAlgError):
        solve(np.zeros((3, 3)), np.ones((3, 2)))
    with np.errstate(all="ignore"):
        bad = np.array([[np.nan, 0.0], [0.0, 1.0]])
        np.testing.assert_array_equal(solve(bad, np.ones((2, 1))), np.linalg.solve(bad, np.ones((2, 1))))


def test_compiled_field_is_the_numpy_field_to_round_off(pair, monkeypatch):
    from flowportrait.field import orientation

    jit = orientation._jit
    if jit is None or not jit.available():
        pytest.skip("the compiled kernels need numba (the extra [fast])")
    _, _, flow = pair
    mask = np.zeros(flow.shape[:2], bool)
    mask[:33, :173] = True
    holed = flow.copy()
    holed[np.random.default_rng(3).integers(0, 240, 40), np.random.default_rng(4).integers(0, 320, 40)] = np.nan
    for f, m in ((flow, None), (flow, mask), (holed, mask), (holed, None)):
        for block in (8, 6):
            monkeypatch.setattr(jit, "use", lambda *a: False)
            want = dominant_orientation(f, block, 0.05, mask=m)
            monkeypatch.setattr(jit, "use", lambda *a: True)
            got = dominant_orientation(f, block, 0.05, mask=m)
            np.testing.assert_array_equal(got.valid, want.valid)
            np.testing.assert_allclose(got.magnitude, want.magnitude, rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(got.coherence, want.coherence, rtol=1e-5, atol=1e-6)
            clear = np.abs(want.magnitude - 0.05) > 1e-4  # cells not at the noise threshold itself
            np.testing.assert_array_equal(got.weights[clear], want.weights[clear])
            moving = want.magnitude > 0.05
            assert np.abs(np.angle(np.exp(1j * (got.direction - want.direction))))[moving].max() < 1e-3
            assert np.abs(np.angle(np.exp(2j * (got.theta - want.theta))))[moving].max() < 2e-3
