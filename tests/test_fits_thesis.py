"""The thesis's fits (issue 3): ``linear`` (Shu & Jain), ``lm`` and batched ``cmaes`` (Rao & Jain).

Truth comes from analytic fields ``v = A p + b`` with known ``A``, ``b`` and type,
hand-built point/line configurations, and Hansen's ``cma`` package as the
reference optimiser.
"""

from __future__ import annotations

import numpy as np
import pytest

from flowportrait.errors import FlowPortraitError
from flowportrait.fits._data import (
    STATUS_OK,
    STATUS_SINGULAR,
    STATUS_TOO_FEW_CELLS,
    WindowData,
)
from flowportrait.fits._linear import elbow, fit_lines, kmeans_orientations, lines_point, solve_A_homogeneous
from flowportrait.fits._nonlinear import cmaes_batch
from flowportrait.fits._objective import area_sum, fit_quality, prepare
from flowportrait.fits.interface import get_method, methods
from flowportrait.synthetic.fields import affine_field, random_portrait_field

try:
    from flowportrait.classify import classify
except ImportError:  # pragma: no cover - the classifier is part of the core issue
    classify = None

THESIS_METHODS = ("linear", "lm", "cmaes")
KINDS = ("node", "saddle", "star_node", "improper_node", "center", "spiral")


def grid(N):
    return np.stack(np.meshgrid(np.arange(N, dtype=float), np.arange(N, dtype=float)), -1).reshape(-1, 2)


def windows_from_flows(flows):
    """WindowData of square flows (each (N, N, 2)) sampled at p = (col, row)."""
    flows = np.stack([np.asarray(f, dtype=float).reshape(-1, 2) for f in flows])
    N = int(round(np.sqrt(flows.shape[1])))
    p = np.broadcast_to(grid(N), flows.shape).copy()
    return WindowData.from_points(p, flows)


def type_names(res):
    assert classify is not None, "flowportrait.classify is needed"
    return classify(res).names


def unit_sys(A):
    A = np.asarray(A, dtype=float)
    return A / np.linalg.norm(A)


# --------------------------------------------------------------------------- objective


def test_fit_quality_hand_computed():
    # prediction along +x everywhere (A = 0, b = (1, 0)); observed orientations
    # 0, pi/2, pi/6, pi  ->  |sin| = 0, 1, 1/2, 0  ->  C = 1 - 1.5 / 4
    p = np.array([[[0.0, 0], [1, 0], [0, 1], [1, 1]]])
    th = np.array([0.0, np.pi / 2, np.pi / 6, np.pi - 1e-15])
    v = np.stack([np.cos(th), np.sin(th)], -1)[None]
    d = WindowData.from_points(p, v)
    C = fit_quality(d, np.zeros((1, 2, 2)), np.array([[1.0, 0.0]]))
    assert C[0] == pytest.approx(1 - 1.5 / 4, abs=1e-12)
    # weights: the |sin| = 1 cell with weight 3
    d2 = WindowData.from_points(p, v, weights=np.array([[1.0, 3.0, 1.0, 1.0]]))
    assert fit_quality(d2, np.zeros((1, 2, 2)), np.array([[1.0, 0.0]]))[0] == pytest.approx(1 - 3.5 / 6)
    # sign and scale of (A, b) do not matter; no weight -> NaN
    assert fit_quality(d, np.zeros((1, 2, 2)), np.array([[-5.0, 0.0]]))[0] == pytest.approx(C[0])
    d0 = WindowData.from_points(p, v, weights=np.zeros((1, 4)))
    assert np.isnan(fit_quality(d0, np.zeros((1, 2, 2)), np.array([[1.0, 0.0]]))[0])


def test_area_sum_is_half_weighted_abs_sin():
    rng = np.random.default_rng(0)
    pn = rng.uniform(-1, 1, (3, 7, 2))
    th = rng.uniform(0, np.pi, (3, 7))
    w = rng.uniform(0, 2, (3, 7))
    x = rng.standard_normal((3, 5, 6))
    S = area_sum(x, pn, th, w)
    for i in range(3):
        for j in range(5):
            A = x[i, j, :4].reshape(2, 2)
            v = pn[i] @ A.T + x[i, j, 4:]
            ang = np.arctan2(v[:, 1], v[:, 0])
            assert S[i, j] == pytest.approx(0.5 * np.sum(w[i] * np.abs(np.sin(th[i] - ang))))
    assert np.allclose(area_sum(-3.0 * x, pn, th, w), S)  # sign/scale free


# --------------------------------------------------------------------------- recovery


@pytest.mark.parametrize("method", THESIS_METHODS)
@pytest.mark.parametrize("kind", KINDS)
def test_noise_free_recovery(method, kind):
    fields = [random_portrait_field(kind, seed, size=8, critical_point="inside") for seed in (11, 12)]
    d = windows_from_flows([f.flow for f in fields])
    res = get_method(method)(d, rng=3)
    assert (res.status == STATUS_OK).all()
    assert not res.signed
    assert type_names(res) == [kind, kind]
    assert not res.uniform.any()
    for i, f in enumerate(fields):
        u, t = unit_sys(res.A[i]), unit_sys(f.A)
        assert min(np.abs(u - t).max(), np.abs(u + t).max()) < 2e-3
        assert np.allclose(res.critical_point[i], f.critical_point, atol=0.05)
        assert res.fit[i] > 1 - 1e-4
    # orientation-only: stability and rotation unknown
    assert all(s is None for s in classify(res).stability_names)
    assert all(r is None for r in classify(res).rotation_names)


@pytest.mark.parametrize("method", THESIS_METHODS)
def test_tables_41_42_saddle_far_from_its_critical_point(method):
    # thesis Tables 4.1-4.2: A = [[0, 1], [1, 0]], critical point (-30, -30)
    A = np.array([[0.0, 1.0], [1.0, 0.0]])
    b = -A @ np.array([-30.0, -30.0])
    for N in (4, 8, 16):
        d = windows_from_flows([affine_field(A, b, (N, N))])
        res = get_method(method)(d, rng=0)
        assert not res.uniform[0], N
        assert type_names(res) == ["saddle"], N
        assert np.allclose(res.critical_point[0], (-30, -30), atol=0.5), N


@pytest.mark.parametrize("method", THESIS_METHODS)
def test_uniform_field_is_uniform(method):
    d = windows_from_flows([affine_field(np.zeros((2, 2)), [1.5, -0.7], (8, 8))])
    res = get_method(method)(d, rng=0)
    assert res.uniform[0]
    assert type_names(res) == ["uniform"]


@pytest.mark.parametrize("method", THESIS_METHODS)
def test_noisy_inside_types(method):
    # 5 % noise, critical point inside a 10x10 window
    rng = np.random.default_rng(5)
    kinds = ("node", "saddle", "center", "spiral", "star_node")
    fields = [random_portrait_field(k, rng, size=10, critical_point="inside", noise=0.05) for k in kinds]
    res = get_method(method)(windows_from_flows([f.flow for f in fields]), rng=1)
    names = type_names(res)
    assert sum(n == k for n, k in zip(names, kinds)) >= 4
    err = np.linalg.norm(res.critical_point - np.array([f.critical_point for f in fields]), axis=1)
    assert np.nanmedian(err) < 1.0


def test_linear_use_vectors_is_signed_and_exact():
    f = random_portrait_field("spiral", 4, size=10, critical_point=(3.5, 6.25))
    res = get_method("linear")(windows_from_flows([f.flow]), use_vectors=True, rng=0)
    assert res.signed
    assert np.allclose(res.A[0], f.A, atol=1e-6)
    assert np.allclose(res.b[0], f.b, atol=1e-5)
    p = classify(res)
    assert p.stability_names == [f.stability]
    assert p.rotation_names == [f.rotation]


# --------------------------------------------------------------------------- contract (whole registry)


def _contract_data():
    rng = np.random.default_rng(8)
    N = 6
    flows = [random_portrait_field(k, rng, size=N, critical_point="inside", noise=0.02).flow for k in ("saddle", "center")]
    d = windows_from_flows(flows + [flows[0], flows[1]])
    w = d.weights.copy()
    w[2] = 0.0
    w[2, :2] = 1.0  # two cells only: too few
    w[3] = 0.0
    w[3, [0, 7, 14, 21, 28]] = 1.0  # the diagonal: collinear
    return WindowData(d.positions, d.vectors, d.orientation, w, d.x, d.y, d.width, d.height)


def test_registry_lists_the_thesis_methods():
    assert {"lsq", "linear", "lm", "cmaes"} <= set(methods())


@pytest.mark.parametrize("method", sorted(set(methods())))
def test_contract_every_method(method):
    d = _contract_data()
    fn = get_method(method)
    r1 = fn(d, rng=7)
    r2 = fn(d, rng=7)
    n = d.n_windows
    assert r1.method == method
    assert r1.A.shape == (n, 2, 2) and r1.b.shape == (n, 2)
    for arr in (r1.fit, r1.status, r1.uniform, r1.n_cells, r1.residual):
        assert arr.shape == (n,)
    assert r1.status.tolist()[:2] == [STATUS_OK, STATUS_OK]
    assert r1.status[2] == STATUS_TOO_FEW_CELLS
    assert r1.status[3] == STATUS_SINGULAR
    assert r1.n_cells.tolist() == [36, 36, 2, 5]
    assert ((r1.fit[:2] >= 0) & (r1.fit[:2] <= 1)).all()
    assert np.allclose(r1.fit[:2], fit_quality(d, r1.A, r1.b)[:2])
    assert not r1.uniform[2:].any()
    # deterministic for a seed
    assert np.array_equal(r1.A, r2.A, equal_nan=True) and np.array_equal(r1.b, r2.b, equal_nan=True)
    names = classify(r1).names
    assert names[2] == "still" and names[3] == "still"
    with pytest.raises(TypeError):
        fn(d, no_such_option=1)


@pytest.mark.parametrize(
    "method, options",
    [
        ("cmaes", {"restarts": 0}),
        ("cmaes", {"sigma0": -1.0}),
        ("cmaes", {"x0": "lsq"}),
        ("lm", {"starts": 0}),
        ("linear", {"k": "knee"}),
        ("linear", {"k_max": 0}),
        ("linear", {"max_spread": 0.0}),
        ("cmaes", {"rng": "seed"}),
    ],
)
def test_bad_options_raise(method, options):
    d = _contract_data()
    with pytest.raises(FlowPortraitError):
        get_method(method)(d, **options)


def test_negative_weights_raise():
    d = _contract_data()
    w = d.weights.copy()
    w[0, 0] = -1
    bad = WindowData(d.positions, d.vectors, d.orientation, w, d.x, d.y, d.width, d.height)
    with pytest.raises(FlowPortraitError, match="non-negative"):
        get_method("linear")(bad)


def test_orientation_fits_are_scale_normalised():
    f = random_portrait_field("node", 2, size=8, critical_point="inside")
    d = windows_from_flows([f.flow])
    prep = prepare(d)
    for m in THESIS_METHODS:
        r = get_method(m)(d, rng=0)
        # back to normalised coordinates: A_n = A s, b_n = b + A c
        An = r.A[0] * prep.s[0]
        bn = r.b[0] + r.A[0] @ prep.c[0]
        assert np.sqrt((An**2).sum() + (bn**2).sum()) == pytest.approx(1.0)
        # sign agrees with the data's directions
        pred = d.positions[0] @ r.A[0].T + r.b[0]
        assert (pred * d.vectors[0]).sum() > 0


# --------------------------------------------------------------------------- batched CMA-ES vs cma


def test_batched_cmaes_matches_cma_package():
    cma = pytest.importorskip("cma")
    rng = np.random.default_rng(21)
    fields = [random_portrait_field(k, rng, size=6, critical_point=cp, noise=0.1)
              for k, cp in (("saddle", "inside"), ("spiral", "edge"), ("node", "outside"))]
    d = windows_from_flows([f.flow for f in fields])
    prep = prepare(d)
    res = get_method("cmaes")(d, rng=0)
    ours = res.extras["objective"]
    for i in range(d.n_windows):
        pn, th, w = prep.pn[i : i + 1], prep.theta[i : i + 1], prep.w[i : i + 1]
        sw = w.sum()

        def f(x):
            x = np.asarray(x, dtype=float)
            return float(area_sum(x[None, None], pn, th, w)[0, 0] + 0.5 * sw * (np.linalg.norm(x) - 1) ** 2)

        best = np.inf
        for seed in (1, 2):
            x0 = np.random.default_rng(seed).standard_normal(6)
            es = cma.CMAEvolutionStrategy(x0 / np.linalg.norm(x0), 0.3,
                                          {"seed": seed, "verbose": -9, "tolfun": 1e-11, "tolx": 1e-11})
            es.optimize(f)
            xb = np.asarray(es.result.xbest)
            best = min(best, area_sum(xb[None, None], pn, th, w)[0, 0])
        assert ours[i] <= best + 1e-4 * sw, (i, ours[i], best)


def test_cmaes_batch_is_deterministic_and_freezes_finished_windows():
    rng = np.random.default_rng(1)
    fields = [random_portrait_field("center", rng, size=6, critical_point="inside") for _ in range(3)]
    prep = prepare(windows_from_flows([f.flow for f in fields]))
    x0 = np.tile(np.eye(6)[4], (3, 1))
    a = cmaes_batch(prep.pn, prep.theta, prep.w, x0, np.random.default_rng(5), maxiter=400)
    b = cmaes_batch(prep.pn, prep.theta, prep.w, x0, np.random.default_rng(5), maxiter=400)
    assert np.array_equal(a["x"], b["x"])
    # the noise-free objective is 0 at the truth; CMA-ES reaches it
    assert (a["f"] < 1e-6 * prep.w.sum(1)).all()
    assert (a["iterations"] <= 400).all()
    assert (a["stop"] > 0).all()


# --------------------------------------------------------------------------- the linear algorithm's steps


def test_kmeans_groups_orientations_across_pi_and_elbow_finds_three():
    # three tight orientation groups, one straddling 0 == pi
    th = np.r_[np.full(10, 0.02), np.full(10, np.pi - 0.02), np.full(12, 1.0), np.full(9, 2.0)]
    w = np.ones_like(th)
    for n_bins in (None, 36):
        labels, J = kmeans_orientations(th[None], w[None], k_max=6, rng=0, n_bins=n_bins)
        k = elbow(J, w.sum()[None])
        assert k.tolist() == [3]
        lab = labels[2, 0]
        assert len(set(lab[:20])) == 1  # 0.02 and pi - 0.02 together
        assert len({lab[0], lab[20], lab[32]}) == 3
        # J(1): doubled-angle points at 0.04 (x20), 2.0 (x12), 4.0 (x9) about their mean
        X = np.stack([np.cos(2 * th), np.sin(2 * th)], -1)
        assert J[0, 0] == pytest.approx(((X - X.mean(0)) ** 2).sum(), rel=1e-9)
    # a single orientation: k = 1
    _, J1 = kmeans_orientations(np.full((1, 9), 0.3), np.ones((1, 9)), k_max=4, rng=0)
    assert elbow(J1, np.array([9.0])).tolist() == [1]


def test_fit_lines_vertical_and_rejection():
    # cluster 0: cells on the vertical line x = 2; cluster 1: a compact blob
    p = np.array([[2.0, 0], [2, 1], [2, 2], [2, 5], [0, 0], [1, 0], [0, 1], [1, 1]])[None]
    labels = np.array([[0, 0, 0, 0, 1, 1, 1, 1]])
    normal, d, spread, length, keep = fit_lines(p, np.ones((1, 8)), labels, np.array([2]))
    assert np.allclose(np.abs(normal[0, 0]), [1, 0])
    assert d[0, 0] * np.sign(normal[0, 0, 0]) == pytest.approx(2.0)
    assert spread[0, 0] == pytest.approx(0.0, abs=1e-12)
    assert keep[0].tolist() == [True, False]  # the blob is not a line
    # least median of squares ignores one outlier
    p2 = np.array([[0.0, 0], [1, 1], [2, 2], [3, 3], [4, 4], [5, 5], [1, 4]])[None]
    nrm, dd, *_ = fit_lines(p2, np.ones((1, 7)), np.zeros((1, 7), int), np.array([1]), lms=True, rng=0)
    assert np.allclose(np.abs(nrm[0, 0]), [np.sqrt(0.5)] * 2)
    assert dd[0, 0] == pytest.approx(0.0, abs=1e-9)


def test_lines_point_robust_to_an_outlier_line():
    p0 = np.array([1.0, 2.0])
    ang = np.array([0.1, 0.9, 1.7, 2.5])
    normal = np.stack([np.cos(ang), np.sin(ang)], -1)
    d = normal @ p0
    d[3] += 4.0  # one line far off
    pt, med, inl = lines_point(normal[None], d[None], np.ones((1, 4), bool))
    assert np.allclose(pt[0], p0, atol=1e-9)
    assert inl[0].tolist() == [True, True, True, False]
    # parallel lines fix no point
    n2 = np.array([[[0.0, 1.0], [0.0, 1.0]]])
    pt2, _, _ = lines_point(n2, np.array([[0.0, 1.0]]), np.ones((1, 2), bool))
    assert np.isnan(pt2).all()


def test_linear_center_lines_pass_through_the_critical_point():
    p0 = (3.3, 4.1)
    f = random_portrait_field("center", 9, size=10, critical_point=p0)
    res = get_method("linear")(windows_from_flows([f.flow]), rng=0, refine=0)
    ex = res.extras
    kept = ex["lines_kept"][0]
    assert kept.sum() >= 2
    lines = ex["lines"][0][kept]
    dist = np.abs(lines[:, :2] @ np.array(p0) - lines[:, 2])
    assert dist.max() < 1.0
    # the thesis's algorithm as it is (refine=0) is within a pixel, refined is exact
    assert np.linalg.norm(ex["critical_point_lines"][0] - p0) < 1.0
    refined = get_method("linear")(windows_from_flows([f.flow]), rng=0)
    assert np.allclose(refined.critical_point[0], p0, atol=1e-3)


def test_solve_A_homogeneous_given_the_critical_point():
    A = np.array([[1.0, -2.0], [0.5, 0.3]])
    p0 = np.array([0.2, -0.4])
    pn = np.random.default_rng(3).uniform(-1, 1, (1, 30, 2))
    v = (pn[0] - p0) @ A.T
    th = np.mod(np.arctan2(v[:, 1], v[:, 0]), np.pi)[None]
    An = solve_A_homogeneous(pn, th, np.ones((1, 30)), p0[None])[0]
    assert min(np.abs(An - unit_sys(A)).max(), np.abs(An + unit_sys(A)).max()) < 1e-9
