"""The batched passes of the orientation fits against plain per-window computations.

``linear``'s k-means runs every ``k`` of every window in one Lloyd loop; the
orientation fits build their normal equations from weighted moments and
invert their covariances by a plain inverse where it is well conditioned.
Each is checked here against a direct computation written out window by
window (a k-means run per window and ``k``, an explicit Jacobian, an eigen-
decomposition), and ``linear`` against analytic fields of known ``A``; with
numba (the ``fast`` extra) the compiled path against the numpy path.
"""

from __future__ import annotations

import numpy as np
import pytest

from flowportrait import _jit
from flowportrait.classify import classify
from flowportrait.field import dominant_orientation, make_windows
from flowportrait.fits import get_method
from flowportrait.fits._linear import _draws, _kmeans_batched, kmeans_orientations
from flowportrait.fits._objective import _floored_inverse, _ml_objective, _normal_equations, prepare
from flowportrait.synthetic.fields import random_portrait_field

KINDS = ("node", "saddle", "star_node", "improper_node", "center", "spiral")


def _kmeans_one(X, w, u, k, n_iter):
    """Weighted k-means++ / Lloyd of one point set, the textbook way (loops over points and centres)."""
    P = len(w)
    sw = w.sum()
    prob = w / (sw if sw > 0 else 1.0)
    d2 = np.full(P, np.inf)
    cent = np.zeros((k, 2))
    for j in range(k):
        cdf = np.cumsum(prob)
        pick = min(int((cdf < u[j] * cdf[-1]).sum()), P - 1)
        cent[j] = X[pick]
        d2 = np.minimum(d2, ((X - cent[j]) ** 2).sum(1))
        prob = w * d2 if (w * d2).sum() > 0 else w
    labels = np.full(P, -1)
    for _ in range(n_iter):
        new = np.array([int(np.argmin([(c[0] * c[0] + c[1] * c[1]) - 2.0 * (x[0] * c[0] + x[1] * c[1]) for c in cent]))
                    for x in X])
        for j in range(k):
            mine = new == j
            if w[mine].sum() > 0:
                cent[j] = [np.sum(w[mine] * X[mine, 0]) / w[mine].sum(), np.sum(w[mine] * X[mine, 1]) / w[mine].sum()]
        if np.array_equal(new, labels):
            break
        labels = new
    return labels, float(np.sum(w * ((X - cent[labels]) ** 2).sum(1)))


@pytest.fixture(scope="module")
def noisy_windows():
    rng = np.random.default_rng(31)
    flow = np.zeros((32, 48, 2))
    for j in range(6):
        f = random_portrait_field(KINDS[j], rng, size=16, critical_point="inside").flow
        flow[(j % 2) * 16:(j % 2 + 1) * 16, (j // 2) * 16:(j // 2 + 1) * 16] = f
    flow += 0.1 * np.abs(flow).mean() * rng.normal(size=flow.shape)
    return make_windows(dominant_orientation(flow.astype(np.float32), block=1), 8, 4)


def test_batched_kmeans_is_a_kmeans_run_per_window_and_k(noisy_windows):
    th, w = noisy_windows.orientation[::3], noisy_windows.weights[::3]
    n = th.shape[0]
    X = np.stack([np.cos(2 * th), np.sin(2 * th)], -1)
    k_max = 5
    U = _draws(np.random.default_rng(4), n, k_max)
    labels, J = _kmeans_batched(X, w, U, 20)
    for k in range(1, k_max + 1):
        off = k * (k - 1) // 2
        for i in range(n):
            lab, Jk = _kmeans_one(X[i], w[i], U[off:off + k, i], k, 20)
            assert np.array_equal(labels[k - 1, i], lab), (k, i)
            assert J[i, k - 1] == pytest.approx(Jk, rel=1e-12, abs=1e-12)
    assert (np.diff(J, axis=1) < -1e-6).any()  # more clusters explain more: there was something to cluster


def test_kmeans_of_distinct_orientation_groups_finds_the_groups():
    # three groups of orientations 0.2, 1.1, 2.4 rad: k = 3 separates them exactly
    th = np.repeat([0.2, 1.1, 2.4], 12)[None] + np.linspace(-0.02, 0.02, 36)[None]
    labels, J = kmeans_orientations(np.repeat(th, 4, 0), np.ones((4, 36)), k_max=4, rng=0, n_bins=None)
    for i in range(4):
        groups = labels[2, i].reshape(3, 12)
        assert all(len(set(g)) == 1 for g in groups) and len({g[0] for g in groups}) == 3
    assert (J[:, 2] < 0.01 * J[:, 0]).all()


def test_linear_recovers_known_systems_of_every_type():
    rng = np.random.default_rng(8)
    fields = [random_portrait_field(k, rng, size=16, critical_point="inside") for k in KINDS for _ in range(4)]
    flow = np.zeros((16, 16 * len(fields), 2))
    for j, f in enumerate(fields):
        flow[:, 16 * j:16 * (j + 1)] = f.flow
    data = make_windows(dominant_orientation(flow.astype(np.float32), block=1), 16, 16)
    res = get_method("linear")(data, rng=0)
    assert classify(res).names == [f.kind for f in fields]
    truth = np.array([f.critical_point for f in fields]) + np.array([[16.0 * j, 0.0] for j in range(len(fields))])
    np.testing.assert_allclose(res.critical_point, truth, atol=1e-4)
    # A up to the orientation fits' arbitrary scale and sign
    for j, f in enumerate(fields):
        A = np.asarray(f.A, dtype=float) / np.linalg.norm(f.A)
        got = res.A[j] / np.linalg.norm(res.A[j])
        assert min(np.abs(got - A).max(), np.abs(got + A).max()) < 1e-5, j


def test_normal_equations_are_those_of_the_explicit_jacobian(noisy_windows):
    prep = prepare(noisy_windows)
    x = np.random.default_rng(1).normal(size=(prep.w.shape[0], 6))
    f, r, gx, gy, rho = _ml_objective(x, prep.pn, *prep.cs, prep.w)
    W = prep.w * rho
    H, g = _normal_equations(W, r, gx, gy, prep.monomials)
    X, Y = prep.pn[..., 0], prep.pn[..., 1]
    Jac = np.stack([gx * X, gx * Y, gy * X, gy * Y, gx, gy], -1)  # (n, M, 6)
    np.testing.assert_allclose(H, np.einsum("nm,nmi,nmj->nij", W, Jac, Jac), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(g, np.einsum("nm,nmi,nm->ni", W, Jac, r), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(f, (W * r * r).sum(1), rtol=1e-12)
    # r is sin(theta - theta_pred)
    vx = x[:, 0, None] * X + x[:, 1, None] * Y + x[:, 4, None]
    vy = x[:, 2, None] * X + x[:, 3, None] * Y + x[:, 5, None]
    np.testing.assert_allclose(r, np.sin(prep.theta - np.arctan2(vy, vx)), atol=1e-12)


def test_floored_inverse_is_the_eigen_inverse():
    rng = np.random.default_rng(2)
    B = rng.normal(size=(40, 6, 6))
    H = B @ np.swapaxes(B, 1, 2)
    H[5] = np.outer(B[5, 0], B[5, 0])  # rank one: eigenvalues floored
    H[6] = 0.0  # zero matrix
    H[7] = np.diag([1.0, 1.0, 1.0, 1.0, 1.0, 1e-14])  # just below the floor
    lam, V = np.linalg.eigh(H)
    lam = np.maximum(lam, np.maximum(1e-12 * lam[:, -1:], 1e-280))
    ref = np.einsum("nik,nk,njk->nij", V, 1.0 / lam, V)
    got = _floored_inverse(H)
    scale = np.abs(ref).max((1, 2), keepdims=True)
    np.testing.assert_allclose(got / scale, ref / scale, atol=1e-9)


@pytest.mark.skipif(not _jit.available(), reason="numba (the fast extra) not installed")
def test_compiled_path_gives_the_numpy_numbers(monkeypatch, noisy_windows):
    out = {}
    for on in (True, False):
        monkeypatch.setattr(_jit, "USE", on)
        out[on] = get_method("linear")(noisy_windows, rng=0), get_method("cmaes")(noisy_windows, rng=0)
    for fast, slow in zip(out[True], out[False]):
        assert np.array_equal(fast.status, slow.status) and np.array_equal(fast.uniform, slow.uniform)
        ok = slow.ok
        np.testing.assert_allclose(fast.A[ok], slow.A[ok], rtol=1e-7, atol=1e-10)
        np.testing.assert_allclose(fast.cov[ok], slow.cov[ok], rtol=1e-5, atol=1e-12)
        assert classify(fast).names == classify(slow).names


def test_binned_isocline_lines_are_those_of_the_cells(noisy_windows):
    # the lines' moments summed by orientation bin, then by cluster, against the sums over the cells
    from flowportrait.fits._linear import _kmeans_points, _tls, _tls_binned, elbow

    prep = prepare(noisy_windows)
    w = prep.w
    lab, binning, J = _kmeans_points(prep.theta, w, 6, np.random.default_rng(0), 20, 16)
    k = elbow(J, w.sum(1))
    blab = lab[k - 1, np.arange(len(k))]
    K = int(k.max())
    cells = _tls(prep.pn, w, np.take_along_axis(blab, binning[0], 1), K)
    bins = _tls_binned(prep.pn, w, blab, binning, K)
    for got, ref in zip(bins[2:], cells[2:]):  # spread, length, weights, cell counts
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-7)
    # the direction where the cluster has one (a point or a round blob has none)
    line = (cells[5] >= 3) & (cells[3] - cells[2] > 1e-3)
    assert line.sum() > len(k)  # several lines to compare
    sign = np.where((cells[0] * bins[0]).sum(-1) < 0, -1.0, 1.0)  # a line's normal is known up to sign
    np.testing.assert_allclose((bins[0] * sign[..., None])[line], cells[0][line], atol=1e-9)
    np.testing.assert_allclose((bins[1] * sign)[line], cells[1][line], atol=1e-9)


def test_orientation_result_from_the_polish_state_is_the_recomputed_one(noisy_windows):
    from flowportrait.fits._linear import algebraic_solution
    from flowportrait.fits._objective import orientation_result, polish_best, translation_start

    prep = prepare(noisy_windows)
    starts = [algebraic_solution(prep.pn, prep.theta, prep.w), translation_start(prep)]
    params, state, has = polish_best(prep, starts, prep.good, 8, full=True)
    assert has[prep.good].all()
    assert np.array_equal(params, polish_best(prep, starts, prep.good, 8))
    a = orientation_result("x", prep, params, state=(state, has))
    b = orientation_result("x", prep, params)
    ok = b.ok
    assert np.array_equal(a.status, b.status) and np.array_equal(a.uniform, b.uniform)
    np.testing.assert_allclose(a.A[ok], b.A[ok], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(a.fit[ok], b.fit[ok], rtol=1e-12)
    np.testing.assert_allclose(a.cov[ok], b.cov[ok], rtol=1e-8, atol=1e-14)
    assert (b.cov[ok] != 0).any()  # noisy windows: covariances to compare
