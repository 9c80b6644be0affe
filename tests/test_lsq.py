"""Tests for the direct affine least squares fits ``lsq`` and ``irls``.

Truth: analytic fields ``v = A p + b`` (noise-free -> exact recovery), and a
plain per-window ``np.linalg.lstsq`` on the weighted design matrix as the
reference for noisy windows.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flowportrait.classify import classify
from flowportrait.errors import FlowPortraitError
from flowportrait.field import dominant_orientation, make_windows
from flowportrait.fits import STATUS_NAMES, WindowData, get_method, methods
from flowportrait.pipeline import fit_field

lsq = get_method("lsq")
irls = get_method("irls")


def _grid(h, w, origin=(0.0, 0.0), spacing=1.0):
    ys, xs = np.mgrid[0:h, 0:w].astype(float)
    return np.stack([origin[0] + spacing * xs.ravel(), origin[1] + spacing * ys.ravel()], -1)


def _affine(A, b, p):
    return p @ np.asarray(A, float).T + np.asarray(b, float)


def _lstsq_reference(p, v, w):
    """Weighted affine fit by np.linalg.lstsq of sqrt(w) * [x y 1] theta = sqrt(w) * v."""
    X = np.column_stack([p, np.ones(len(p))]) * np.sqrt(w)[:, None]
    coef, *_ = np.linalg.lstsq(X, v * np.sqrt(w)[:, None], rcond=None)
    return coef[:2].T, coef[2]


def _pixel_flow_piecewise(A, b, h, w, B):
    """An (h*B, w*B) flow, constant on each BxB block, equal to A p + b at the block centre."""
    centres = _grid(h, w, origin=((B - 1) / 2, (B - 1) / 2), spacing=B).reshape(h, w, 2)
    vals = centres @ np.asarray(A).T + b
    return np.repeat(np.repeat(vals, B, 0), B, 1)


# Rounded to 1e-3 so that no vector is a round-off-sized number with a random orientation.
matrices = st.lists(st.floats(-2.0, 2.0).map(lambda x: round(x, 3)), min_size=4, max_size=4).map(
    lambda a: np.array(a).reshape(2, 2)
)
offsets = st.lists(st.floats(-20.0, 20.0).map(lambda x: round(x, 3)), min_size=2, max_size=2).map(np.array)


# --------------------------------------------------------------------------- exact recovery


@settings(max_examples=60, deadline=None)
@given(A=matrices, b=offsets, h=st.integers(3, 12), w=st.integers(3, 12))
def test_exact_recovery_block_1(A, b, h, w):
    p = _grid(h, w)
    flow = _affine(A, b, p).reshape(h, w, 2)
    ff = fit_field(flow, block=1)
    r = ff.result
    n_moving = int((np.hypot(flow[..., 0], flow[..., 1]) > 0).sum())
    if n_moving < 3:  # cannot be fitted (an A, b that vanish almost everywhere)
        return
    assert STATUS_NAMES[int(r.status[0])] == "ok"
    scale = 1.0 + np.abs(A).max() * max(h, w) + np.abs(b).max()
    np.testing.assert_allclose(r.A[0], A, atol=1e-9 * scale)
    np.testing.assert_allclose(r.b[0], b, atol=1e-8 * scale)
    assert r.fit[0] == pytest.approx(1.0, abs=1e-6)


@settings(max_examples=40, deadline=None)
@given(A=matrices, b=offsets, h=st.integers(3, 8), w=st.integers(3, 8), B=st.sampled_from([1, 2, 4]))
def test_exact_recovery_in_input_pixels_for_any_block(A, b, h, w, B):
    # Each block holds the field's value at its centre, so the reduced field is
    # exactly A p + b at the cell centres (in input px) and the fit must recover
    # A, b in input-pixel coordinates, whatever B.
    flow = _pixel_flow_piecewise(A, b, h, w, B)
    mov = np.hypot(flow[::B, ::B, 0], flow[::B, ::B, 1]) > 0
    if mov.sum() < 3 or np.abs(flow).max() < 1e-6:
        return
    r = fit_field(flow, block=B).result
    if STATUS_NAMES[int(r.status[0])] != "ok":
        # only legitimate when the moving cells are collinear
        ys, xs = np.nonzero(mov)
        pts = np.column_stack([xs, ys]).astype(float)
        assert np.linalg.matrix_rank(pts - pts.mean(0), tol=1e-9) < 2
        return
    scale = 1.0 + np.abs(A).max() * B * max(h, w) + np.abs(b).max()
    np.testing.assert_allclose(r.A[0], A, atol=1e-8 * scale)
    np.testing.assert_allclose(r.b[0], b, atol=1e-7 * scale)


@pytest.mark.parametrize("B", [2, 4, 8])
def test_true_affine_field_with_blocks_keeps_type_and_critical_point(B):
    # A real (not piecewise constant) affine field reduced by B: the projected
    # magnitude is not exactly the mean vector, but for a saddle and a center the
    # type and the critical point (input px) must survive.
    H = W = 8 * B
    p = _grid(H, W)
    for A, kind in (([[0.3, 0.1], [0.2, -0.25]], "saddle"), ([[0.0, -0.2], [0.2, 0.0]], "center")):
        p0 = np.array([0.55 * W, 0.4 * H])
        b = -np.asarray(A) @ p0
        flow = _affine(A, b, p).reshape(H, W, 2)
        ff = fit_field(flow, block=B)
        assert ff.portraits.names == [kind]
        np.testing.assert_allclose(ff.portraits.critical_point[0], p0, atol=0.05 * B)
        np.testing.assert_allclose(ff.result.A[0], A, atol=0.01)


def test_critical_point_is_minus_A_inverse_b():
    rng = np.random.default_rng(1)
    p = _grid(6, 7)
    As = rng.normal(size=(20, 2, 2))
    bs = rng.normal(size=(20, 2)) * 5
    V = np.stack([_affine(A, b, p) + 0.01 * rng.normal(size=p.shape) for A, b in zip(As, bs)])
    r = lsq(WindowData.from_points(np.broadcast_to(p, V.shape), V, np.ones(V.shape[:2])))
    for k in range(20):
        np.testing.assert_allclose(r.critical_point[k], np.linalg.solve(r.A[k], -r.b[k]), rtol=1e-9, atol=1e-9)


def test_noisy_windows_match_lstsq_reference():
    rng = np.random.default_rng(2)
    n, h, w = 30, 5, 6
    p = _grid(h, w, origin=(10.0, 4.0), spacing=3.0)
    P = np.broadcast_to(p, (n,) + p.shape)
    V = rng.normal(size=P.shape)
    W = rng.uniform(0.0, 2.0, size=P.shape[:2])
    W[W < 0.3] = 0.0
    r = lsq(WindowData.from_points(P, V, W))
    for k in range(n):
        A_ref, b_ref = _lstsq_reference(p, V[k], W[k])
        np.testing.assert_allclose(r.A[k], A_ref, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(r.b[k], b_ref, rtol=1e-8, atol=1e-10)


def test_tables_saddle_recovered_at_every_window_size():
    A = np.array([[0.0, 1.0], [1.0, 0.0]])
    b = -A @ np.array([-30.0, -30.0])
    for N in (4, 8, 16):
        p = _grid(N, N)
        r = lsq(WindowData.from_points(p, _affine(A, b, p)))
        np.testing.assert_allclose(r.A[0], A, atol=1e-9)
        np.testing.assert_allclose(r.critical_point[0], [-30, -30], atol=1e-6)
        assert not r.uniform[0]
        assert classify(r).names == ["saddle"]


# --------------------------------------------------------------------------- weights, statuses


def test_zero_weight_outliers_ignored():
    A = np.array([[0.2, -0.5], [0.4, 0.1]])
    b = np.array([1.0, -2.0])
    p = _grid(6, 6)
    v = _affine(A, b, p)
    w = np.ones(len(p))
    bad = [0, 7, 20, 35]
    v[bad] = [[100.0, -300.0], [55.0, 12.0], [-1e3, 0.0], [0.0, 9e2]]
    w[bad] = 0.0
    r = lsq(WindowData.from_points(p, v, w))
    np.testing.assert_allclose(r.A[0], A, atol=1e-10)
    np.testing.assert_allclose(r.b[0], b, atol=1e-9)
    assert int(r.n_cells[0]) == 32
    # and the same outliers with weight 1 would have spoiled the fit
    r1 = lsq(WindowData.from_points(p, v, np.ones(len(p))))
    assert np.abs(r1.A[0] - A).max() > 1.0


def test_noise_threshold_weights_reach_the_fit():
    # cells below the threshold carry garbage of small magnitude; with the
    # threshold they are ignored and the fit is exact
    A = np.array([[0.0, 0.1], [0.1, 0.0]])
    b = np.array([2.0, 3.0])
    flow = _affine(A, b, _grid(10, 10)).reshape(10, 10, 2)
    flow[2:5, 3:7] = (0.01, -0.02)
    r = fit_field(flow, block=1, noise_threshold=0.05).result
    np.testing.assert_allclose(r.A[0], A, atol=1e-10)
    assert int(r.n_cells[0]) == 100 - 12
    r0 = fit_field(flow, block=1, noise_threshold=0.0).result
    assert np.abs(r0.A[0] - A).max() > 1e-3


def test_weight_scale_does_not_matter():
    rng = np.random.default_rng(5)
    p = _grid(5, 5)
    v = rng.normal(size=p.shape)
    r1 = lsq(WindowData.from_points(p, v, np.ones(25)))
    r2 = lsq(WindowData.from_points(p, v, np.full(25, 7.5)))
    np.testing.assert_allclose(r1.A, r2.A, rtol=1e-10)
    np.testing.assert_allclose(r1.b, r2.b, rtol=1e-10)


@pytest.mark.parametrize("n_cells", [0, 1, 2])
def test_too_few_cells(n_cells):
    p = _grid(4, 4)
    v = np.ones_like(p)
    w = np.zeros(16)
    w[:n_cells] = 1.0
    for method in (lsq, irls):
        r = method(WindowData.from_points(p, v, w))
        assert r.status_name(0) == "too_few_cells"
        assert not r.ok[0]
        assert np.isnan(r.critical_point[0]).all()
        assert classify(r).names == ["still"]


def test_collinear_cells_singular():
    p = _grid(5, 5)
    v = _affine([[0.1, 0.2], [0.3, 0.4]], [1, 1], p)
    for w_mask in (p[:, 1] == 2, p[:, 0] == 3, p[:, 0] == p[:, 1]):  # a row, a column, a diagonal
        r = lsq(WindowData.from_points(p, v, w_mask.astype(float)))
        assert r.status_name(0) == "singular"
        assert "collinear" in r.message(0)
        assert classify(r).names == ["still"]


def test_zero_and_nan_windows_are_still():
    p = _grid(4, 4)
    data = WindowData.from_points(np.stack([p, p]), np.stack([np.zeros_like(p), np.full_like(p, np.nan)]),
                                  np.zeros((2, 16)))
    for method in (lsq, irls):
        r = method(data)
        assert [r.status_name(i) for i in range(2)] == ["too_few_cells", "too_few_cells"]
        assert classify(r).names == ["still", "still"]


@pytest.mark.parametrize("method", ["lsq", "irls"])
@pytest.mark.parametrize("empty", [0.0, np.nan])
def test_still_windows_emit_no_runtime_warning(method, empty):
    # A field whose left window has no motion (zeros) or no data (NaN): the user
    # should get "still", not a numpy RuntimeWarning on stderr.
    flow = np.ones((8, 16, 2))
    flow[:, :8] = empty
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        ff = fit_field(flow, window=8, method=method)
    assert ff.portraits.names == ["still", "uniform"]


def test_mixed_batch_is_independent_per_window():
    rng = np.random.default_rng(8)
    p = _grid(5, 5)
    A = np.array([[0.5, 0.0], [0.0, -0.5]])
    good = _affine(A, [1, 2], p)
    V = np.stack([good, np.zeros_like(p), good + 0.1 * rng.normal(size=p.shape), good])
    W = np.ones((4, 25))
    W[1] = 0.0  # no motion
    W[3, 5:] = 0.0  # only the first row (collinear) left
    r = lsq(WindowData.from_points(np.broadcast_to(p, V.shape), V, W))
    assert [r.status_name(i) for i in range(4)] == ["ok", "too_few_cells", "ok", "singular"]
    np.testing.assert_allclose(r.A[0], A, atol=1e-10)
    A2, b2 = _lstsq_reference(p, V[2], W[2])
    np.testing.assert_allclose(r.A[2], A2, atol=1e-10)


# --------------------------------------------------------------------------- uniform model selection


def test_exact_translation_is_uniform():
    p = _grid(10, 10)
    for vec in ([1.0, 0.0], [-0.3, 2.0], [1e-3, 1e-3], [500.0, -20.0]):
        v = np.broadcast_to(vec, p.shape)
        r = lsq(WindowData.from_points(p, v))
        assert r.uniform[0]
        np.testing.assert_allclose(r.A[0], 0.0, atol=1e-9 * max(np.abs(vec)))
        np.testing.assert_allclose(r.b[0], vec, rtol=1e-9)
        assert classify(r).names == ["uniform"]
        assert np.isnan(classify(r).critical_point[0]).all()


@pytest.mark.parametrize("N", [4, 8, 16])
def test_tables_saddle_is_not_uniform_through_the_pipeline(N):
    A = np.array([[0.0, 1.0], [1.0, 0.0]])
    b = -A @ np.array([-30.0, -30.0])
    flow = _affine(A, b, _grid(N, N)).reshape(N, N, 2).astype(np.float32)
    ff = fit_field(flow)
    assert ff.portraits.names == ["saddle"]
    np.testing.assert_allclose(ff.portraits.critical_point[0], [-30, -30], atol=1e-3)


def test_tiny_linear_part_far_away_still_detected_without_noise():
    # A critical point 1000 windows away: noise-free, the linear part is exact
    A = np.array([[0.0, 1e-3], [1e-3, 0.0]])
    b = -A @ np.array([-5000.0, -5000.0])
    p = _grid(5, 5)
    r = lsq(WindowData.from_points(p, _affine(A, b, p)))
    assert not r.uniform[0]
    assert classify(r).names == ["saddle"]


def test_uniform_with_noise_is_uniform_most_of_the_time():
    rng = np.random.default_rng(11)
    n, N = 300, 10
    p = _grid(N, N)
    phi = rng.uniform(0, 2 * np.pi, n)
    mag = rng.uniform(0.5, 2.0, n)
    vec = np.stack([mag * np.cos(phi), mag * np.sin(phi)], -1)
    V = vec[:, None, :] + 0.05 * mag[:, None, None] * rng.normal(size=(n, N * N, 2))
    r = lsq(WindowData.from_points(np.broadcast_to(p, V.shape), V, np.ones((n, N * N))))
    frac = np.mean(np.array(classify(r).names) == "uniform")
    assert frac >= 0.97, frac
    # whereas a saddle with its critical point inside the window, same noise, is not uniform
    A = np.array([[0.0, 0.2], [0.2, 0.0]])
    V2 = _affine(A, -A @ [4.5, 4.5], p)[None] + 0.05 * 0.9 * rng.normal(size=(50, N * N, 2))
    r2 = lsq(WindowData.from_points(np.broadcast_to(p, V2.shape), V2, np.ones((50, N * N))))
    assert not r2.uniform.any()


# --------------------------------------------------------------------------- irls


def test_irls_ignores_a_block_of_outliers():
    A = np.array([[-0.2, 0.3], [-0.3, -0.2]])  # stable spiral
    p0 = np.array([6.2, 4.7])
    b = -A @ p0
    N = 12
    flow = _affine(A, b, _grid(N, N)).reshape(N, N, 2)
    flow[0:4, 8:12] = (3.0, -2.5)  # another object crossing the corner (16 of 144 cells)
    fr = fit_field(flow, method="irls")
    np.testing.assert_allclose(fr.result.A[0], A, atol=1e-6)
    np.testing.assert_allclose(fr.portraits.critical_point[0], p0, atol=1e-4)
    assert fr.portraits.names == ["spiral"]
    assert fr.result.method == "irls"
    # the plain fit is pulled away by the outliers
    fl = fit_field(flow, method="lsq")
    assert np.abs(fl.result.A[0] - A).max() > 0.02


def test_irls_equals_lsq_on_clean_data():
    rng = np.random.default_rng(4)
    p = _grid(8, 8)
    V = np.stack([_affine(rng.normal(size=(2, 2)), rng.normal(size=2), p) for _ in range(5)])
    d = WindowData.from_points(np.broadcast_to(p, V.shape), V, np.ones((5, 64)))
    np.testing.assert_allclose(irls(d).A, lsq(d).A, atol=1e-8)


def test_irls_options_validated():
    d = WindowData.from_points(_grid(4, 4), np.ones((16, 2)))
    with pytest.raises(FlowPortraitError):
        irls(d, iterations=0)
    with pytest.raises(FlowPortraitError):
        irls(d, c=-1.0)
    with pytest.raises(FlowPortraitError):
        lsq(d, alpha=1.5)


# --------------------------------------------------------------------------- registry


def test_registry():
    assert {"lsq", "irls"} <= set(methods())
    with pytest.raises(FlowPortraitError) as exc:
        get_method("nope")
    assert "lsq" in str(exc.value) and "irls" in str(exc.value)


def test_result_fields_and_shapes():
    f = dominant_orientation(np.ones((40, 60, 2)) + np.random.default_rng(0).normal(size=(40, 60, 2)) * 0.1, block=4)
    d = make_windows(f, 5)
    r = lsq(d)
    n = d.n_windows
    assert n == 6
    assert r.A.shape == (n, 2, 2) and r.b.shape == (n, 2) and r.status.shape == (n,)
    assert r.fit.shape == (n,) and r.uniform.shape == (n,) and r.cov.shape == (n, 4, 4)
    assert r.signed is True
    assert ((r.fit >= 0) & (r.fit <= 1)).all()


def test_three_moving_cells_of_a_translation_are_not_a_portrait():
    # With exactly 3 moving cells the affine fit (6 unknowns, 6 equations) has no
    # residual to judge the model by: a slightly noisy translation must not come out
    # as a saddle / node / spiral with a critical point (expected: uniform or still).
    rng = np.random.default_rng(1)
    bad = []
    for _ in range(50):
        flow = np.zeros((10, 10, 2))
        idx = rng.choice(100, 3, replace=False)
        flow.reshape(-1, 2)[idx] = np.array([1.0, 0.5]) + 0.05 * rng.normal(size=(3, 2))
        name = fit_field(flow).portraits.names[0]
        if name not in ("uniform", "still"):
            bad.append(name)
    assert bad == [], f"{len(bad)}/50 noisy 3-cell translations classified as {sorted(set(bad))}"
