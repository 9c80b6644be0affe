"""Fits and classification on real flow: real textures warped by known linear motions.

The truth comes from outside the code under test: scikit-image textures moved
by a known ``v = A p + b`` through ``cv2.remap`` with the exact inverse map; the
flow is estimated by OpenCV (Farneback, DIS) and the type compared with that of
``A``. The effective-cell estimator is checked on noise of known correlation.
"""

from __future__ import annotations

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")
pytest.importorskip("skimage")

from flowportrait.classify import classify  # noqa: E402
from flowportrait.fits import WindowData, get_method  # noqa: E402
from flowportrait.fits._ncells import inflation  # noqa: E402
from flowportrait.flow import get_method as flow_method  # noqa: E402
from flowportrait.pipeline import fit_field  # noqa: E402
from flowportrait.synthetic.warps import random_warp, warp_image  # noqa: E402

KINDS = ("node", "saddle", "star_node", "improper_node", "center", "spiral")


def _grid(n):
    y, x = np.mgrid[0:n, 0:n].astype(np.float64)
    return np.stack([x.ravel(), y.ravel()], -1)


def test_warp_moves_every_pixel_by_the_known_flow():
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.uniform(0, 255, (64, 64)).astype(np.float32), (0, 0), 2.0)
    A = np.array([[0.02, -0.01], [0.015, -0.01]])
    b = np.array([0.7, -0.4])
    out = warp_image(img, A, b)
    # out(p + A p + b) must be img(p): sample out there with an independent bilinear lookup
    p = _grid(64)[(_grid(64) >= 8).all(1) & (_grid(64) <= 55).all(1)]
    q = p + p @ A.T + b
    got = cv2.remap(out, q[:, 0].astype(np.float32).reshape(1, -1), q[:, 1].astype(np.float32).reshape(1, -1),
                    cv2.INTER_LINEAR)[0]
    want = img[p[:, 1].astype(int), p[:, 0].astype(int)]
    assert np.median(np.abs(got - want)) < 0.02 * img.std()


def test_inflation_is_one_for_independent_errors_and_the_correlation_sum_for_smooth_ones():
    rng = np.random.default_rng(1)
    n, side = 24, 48
    L = _grid(side)
    white = rng.normal(size=(n, side * side, 2))
    mask = np.ones((n, side * side), bool)
    f_white = inflation(white, mask, L)
    assert np.median(f_white) < 1.3
    # white noise smoothed by a Gaussian of sigma s has a Gaussian autocorrelation
    # of variance 2 s^2, whose sum over the lattice is about 4 pi s^2
    s = 2.0
    sm = np.stack([np.stack([cv2.GaussianBlur(rng.normal(size=(side, side)), (0, 0), s) for _ in range(2)], -1)
                   for _ in range(n)]).reshape(n, -1, 2)
    f_smooth = inflation(sm, mask, L)
    assert 0.6 * 4 * np.pi * s * s < np.median(f_smooth) < 1.4 * 4 * np.pi * s * s
    # not a grid: no correction
    assert np.all(inflation(sm, mask, None) == 1.0)


def _cases(critical_point, reps, seed):
    rng = np.random.default_rng(seed)
    return [random_warp(k, rng, size=64, critical_point=critical_point) for k in KINDS for _ in range(reps)]


@pytest.fixture(scope="module")
def inside_flows():
    cases = _cases("inside", 3, 11)
    return cases, {name: [flow_method(name)(c.frames[0], c.frames[1]) for c in cases] for name in ("farneback", "dis")}


@pytest.mark.parametrize("flow", ["farneback", "dis"])
def test_lsq_types_on_real_flow_with_the_critical_point_inside(inside_flows, flow):
    cases, flows = inside_flows
    got = [fit_field(f).portraits.labels[0] for f in flows[flow]]
    right = np.array([g == c.kind for g, c in zip(got, cases)])
    assert right.mean() >= 0.85, list(zip([c.kind for c in cases], got))
    for k in ("star_node", "improper_node"):  # the boundary classes are kept
        assert sum(r for r, c in zip(right, cases) if c.kind == k) >= 2


def test_lsq_standard_errors_on_real_flow_account_for_correlation(inside_flows):
    cases, flows = inside_flows
    res = [fit_field(f).result for f in flows["farneback"]]
    assert np.median([r.n_effective[0] for r in res]) < 0.2 * 64 * 64
    z2 = []
    for r, c in zip(res, cases):
        s = np.sum(r.A[0] * c.A) / np.sum(c.A * c.A)  # the flow method's overall shrinkage
        z2.append(((r.A[0] - s * c.A).ravel() ** 2 / np.diag(r.cov[0])).mean())
    assert np.median(z2) < 4.0  # errors of A within their standard errors, typically


@pytest.mark.parametrize("method", ["linear", "cmaes"])
def test_orientation_fits_on_real_flow_with_the_critical_point_inside(inside_flows, method):
    cases, flows = inside_flows
    # 64 x 64 px in blocks of 4: one window of 16 x 16 cells
    got = [fit_field(f, method=method, block=4, rng=0).portraits.labels[0] for f in flows["farneback"]]
    right = np.mean([g == c.kind for g, c in zip(got, cases)])
    wrong = np.mean([g not in (c.kind, "undetermined") for g, c in zip(got, cases)])
    assert right >= 0.8 and wrong <= 0.15, list(zip([c.kind for c in cases], got))


def test_orientation_fit_keeps_star_and_improper_nodes_on_real_flow(inside_flows):
    # the whole 64 x 64 px field as one window, as `flowportrait fit FIELD --method linear`
    cases, flows = inside_flows
    got = [fit_field(f, method="linear", rng=0).portraits.labels[0] for f in flows["farneback"]]
    right = np.array([g == c.kind for g, c in zip(got, cases)])
    assert right.mean() >= 0.85, list(zip([c.kind for c in cases], got))
    for k in ("star_node", "improper_node"):  # the boundary classes are kept and determined
        assert sum(r for r, c in zip(right, cases) if c.kind == k) >= 2, list(zip([c.kind for c in cases], got))


@pytest.mark.parametrize("critical_point", ["edge", "outside"])
def test_real_flow_edge_and_far_critical_points_are_mostly_right_or_undetermined(critical_point):
    cases = _cases(critical_point, 2, 21)
    flows = [flow_method("farneback")(c.frames[0], c.frames[1]) for c in cases]
    for method in ("lsq", "linear"):
        got = [fit_field(f, method=method, rng=0).portraits.labels[0] for f in flows]
        right = np.mean([g == c.kind for g, c in zip(got, cases)])
        wrong = np.mean([g not in (c.kind, "undetermined") for g, c in zip(got, cases)])
        und = np.mean([g == "undetermined" for g in got])
        if critical_point == "edge":
            assert right >= 0.75, (method, list(zip([c.kind for c in cases], got)))
        # far: what the data cannot tell is undetermined, not wrong (20 % wrong for linear, 30 % for lsq
        # on the benchmark's warps before the uniform check and the vector bound)
        assert wrong <= 0.1 and (wrong < und or wrong == 0), (method, list(zip([c.kind for c in cases], got)))


def test_orientation_fit_far_from_the_critical_point_says_undetermined_rather_than_wrong():
    from flowportrait.synthetic.fields import random_portrait_field

    rng = np.random.default_rng(4)
    fields = [random_portrait_field(k, rng, size=16, critical_point="outside", noise=0.05) for k in KINDS for _ in range(6)]
    v = np.stack([f.flow.reshape(-1, 2) for f in fields])
    data = WindowData.from_points(_grid(16), v)
    for method in ("linear", "cmaes"):
        pt = classify(get_method(method)(data, rng=0))
        got = np.array(pt.labels)
        truth = np.array([f.kind for f in fields])
        und = np.mean(got == "undetermined")
        wrong = np.mean((got != truth) & (got != "undetermined"))
        assert wrong < und, (method, wrong, und)
        # undetermined windows still carry their best guess
        assert set(np.array(pt.names)[got == "undetermined"]) <= set(KINDS)
    # noise-free: every type is determined and right
    clean = [random_portrait_field(k, rng, size=16, critical_point="outside") for k in KINDS]
    d = WindowData.from_points(_grid(16), np.stack([f.flow.reshape(-1, 2) for f in clean]))
    assert classify(get_method("linear")(d, rng=0)).labels == list(KINDS)


def test_fit_command_json_carries_undetermined(tmp_path):
    import json

    from click.testing import CliRunner

    import flowportrait.cli.commands  # noqa: F401  (registers the subcommands)
    from flowportrait.cli.main import cli
    from flowportrait.synthetic.fields import random_portrait_field

    rng = np.random.default_rng(8)
    tiles = [random_portrait_field(k, rng, size=16, critical_point="outside", noise=0.05).flow for k in KINDS * 2]
    flow = np.concatenate([np.concatenate(tiles[:6], 1), np.concatenate(tiles[6:], 1)], 0).astype(np.float32)
    path = tmp_path / "far.npy"
    np.save(path, flow)
    out = CliRunner().invoke(cli, ["fit", str(path), "--method", "linear", "--window", "16", "--json"])
    assert out.exit_code == 0, out.output
    wins = json.loads(out.output)["windows"]
    assert len(wins) == 12
    for w in wins:
        assert w["determined"] == (w["type"] != "undetermined")
        assert w["best_type"] in KINDS + ("uniform", "degenerate")
        if w["determined"]:
            assert w["best_type"] == w["type"]
    assert any(not w["determined"] for w in wins)
    # a vector fit is checked too; what it determines is right (the tiles are in KINDS order, twice)
    out = CliRunner().invoke(cli, ["fit", str(path), "--method", "lsq", "--window", "16", "--json"])
    assert out.exit_code == 0, out.output
    wins = json.loads(out.output)["windows"]
    truth = {(w["x"], w["y"]): KINDS[(w["x"] // 16) % 6] for w in wins}
    for w in wins:
        assert w["determined"] == (w["type"] != "undetermined")
        assert w["type"] in (truth[w["x"], w["y"]], "undetermined"), (w, truth[w["x"], w["y"]])


@pytest.mark.slow
@pytest.mark.parametrize("method", ["cmaes", "lm"])
def test_searching_fits_keep_improper_and_star_nodes_of_real_flow(method):
    # the inside warps of the real-texture benchmark (seed 2025, 20 per type): improper nodes 13 and 17
    # lay, for the likelihood, outside the basin of the area sum's optimum (cmaes typed them uniform and
    # undetermined); the whole 64 x 64 px field is one window, as `flowportrait fit FIELD --method M`
    rng = np.random.default_rng(2025)
    cases = [random_warp(k, rng, size=64, critical_point="inside") for k in KINDS[:4] for _ in range(20)]
    pick = [cases[KINDS.index(k) * 20 + i] for k, i in
            (("improper_node", 13), ("improper_node", 17), ("improper_node", 0), ("star_node", 0), ("star_node", 1))]
    fm = flow_method("farneback")
    pts = [fit_field(fm(c.frames[0], c.frames[1]), method=method, rng=0).portraits for c in pick]
    assert [p.names[0] for p in pts] == [c.kind for c in pick]  # the best guess: the likelihood's basin
    # and determined, but where the vector fit's covariance (the bound on theirs) leaves it open
    got = [p.labels[0] for p in pts]
    assert all(g in (c.kind, "undetermined") for g, c in zip(got, pick)) and got.count("undetermined") <= 1, got


def test_uniform_verdict_is_undetermined_where_the_data_admit_a_linear_part_that_matters():
    from flowportrait.classify.portrait import classify_matrices, window_geometry

    rng = np.random.default_rng(12)
    L = _grid(16)
    # a node 3 window sizes away: the flow changes by ~ L / distance across the window
    A = np.array([[-0.02, 0.0], [0.0, -0.03]])
    p0 = np.array([7.5 + 48.0, 7.5])
    b = -A @ p0
    v = L @ A.T + b
    rel = np.sqrt(((v - v.mean(0)) ** 2).sum(1).mean()) / np.linalg.norm(v.mean(0))
    assert rel > 0.15  # not a translation by the 10 % rule
    n = 40
    noisy = v + rng.normal(scale=2.0 * np.abs(v).mean(), size=(n,) + v.shape)  # the linear part drowns
    data = WindowData.from_points(L, noisy)
    res = get_method("lsq")(data)
    assert res.uniform.mean() > 0.8  # the F-test cannot see it
    pt = classify(res, undetermined=True, windows=data)
    uni = np.array(pt.names) == "uniform"
    assert not pt.determined[uni].any()  # ... and says so
    # without the geometry the verdicts stand (the detector's classification is unchanged)
    assert classify(res).determined is None and (np.array(classify(res).names) == np.array(pt.names)).all()
    # an exact translation seen with small noise is a determined uniform
    t = np.array([1.0, -0.5]) + rng.normal(scale=0.02, size=(n,) + v.shape)
    dt = WindowData.from_points(L, t)
    pt = classify(get_method("lsq")(dt), undetermined=True, windows=dt)
    assert (np.array(pt.labels) == "uniform").mean() > 0.9
    # the geometry: centroid and covariance of the cell positions
    c, S = window_geometry(dt)
    assert np.allclose(c, 7.5) and np.allclose(S[0], np.eye(2) * (16 ** 2 - 1) / 12.0)
    # classify_matrices takes the same geometry
    r = get_method("lsq")(data)
    pm = classify_matrices(r.A, r.b, cov=r.cov, uniform=r.uniform, geometry=window_geometry(data), undetermined=True)
    assert (pm.determined == classify(r, undetermined=True, windows=data).determined).all()


@pytest.mark.parametrize("flow", ["farneback", "dis"])
def test_real_translations_are_uniform_and_far_portraits_not_wrongly_uniform(flow):
    from flowportrait.synthetic.warps import TEXTURES, texture

    rng = np.random.default_rng(31)
    fm = flow_method(flow)
    got = []
    for i in range(12):  # known translations of real textures
        img = texture(TEXTURES[i % len(TEXTURES)], 64, rng)
        ang, mag = rng.uniform(0, 2 * np.pi), rng.uniform(0.3, 2.0)
        b = mag * np.array([np.cos(ang), np.sin(ang)])
        got.append(fit_field(fm(img, warp_image(img, np.zeros((2, 2)), b))).portraits.labels[0])
    assert np.mean([g == "uniform" for g in got]) >= 0.5, got  # 80 % on 60 other translations
    assert sum(g not in ("uniform", "undetermined") for g in got) <= 1, got
    # far critical points (3 window sizes away): lsq's uniform verdicts there are undetermined, not wrong
    cases = _cases("outside", 3, 32)
    labels = [fit_field(fm(c.frames[0], c.frames[1])).portraits.labels[0] for c in cases]
    wrong = np.mean([g not in (c.kind, "undetermined") for g, c in zip(labels, cases)])
    und = np.mean([g == "undetermined" for g in labels])
    assert wrong <= 0.15 and wrong < und, list(zip([c.kind for c in cases], labels))
    assert "uniform" not in labels


def test_vector_bound_raises_an_overconfident_orientation_covariance_and_nothing_else():
    from flowportrait.classify.portrait import classify_matrices, vector_bound, window_geometry

    rng = np.random.default_rng(41)
    n = 20
    # random SPD covariances: the raised one is at least both on the complement of A
    A = rng.normal(size=(n, 2, 2))
    M = rng.normal(size=(n, 4, 4))
    Co = M @ np.swapaxes(M, 1, 2) * 0.01
    M = rng.normal(size=(n, 4, 4))
    Cl = M @ np.swapaxes(M, 1, 2) * 0.04
    k = rng.uniform(0.5, 2.0, n) * rng.choice([-1, 1], n)
    Al = A * k[:, None, None]
    C = vector_bound(A, Co, Al, Cl)
    a = A.reshape(n, 4)
    u = a / np.linalg.norm(a, axis=1)[:, None]
    P = np.eye(4) - u[:, :, None] * u[:, None, :]
    assert (np.linalg.eigvalsh(C - Co) > -1e-12).all()
    assert (np.linalg.eigvalsh(P @ (C - Cl / (k ** 2)[:, None, None]) @ P) > -1e-12).all()
    # a larger orientation covariance is kept as it is
    big = Cl / (k ** 2)[:, None, None] * 10 + 1e-3 * np.eye(4)
    assert np.allclose(vector_bound(A, big, Al, Cl), big, rtol=1e-6)
    # analytic fields with independent noise: the orientation fit's covariance is already the larger
    from flowportrait.synthetic.fields import random_portrait_field

    fields = [random_portrait_field(kd, rng, size=16, critical_point=cp, noise=0.05)
              for kd in KINDS for cp in ("inside", "outside") for _ in range(3)]
    data = WindowData.from_points(_grid(16), np.stack([f.flow.reshape(-1, 2) for f in fields]))
    res = get_method("linear")(data, rng=0)
    plain = classify_matrices(res.A, res.b, cov=res.cov, uniform=res.uniform, ok=res.status == 0, signed=False,
                              geometry=window_geometry(data))
    with_bound = classify(res, windows=data)
    assert with_bound.labels == plain.labels


def test_orientation_fits_far_on_dis_flow_are_undetermined_rather_than_wrong():
    cases = _cases("outside", 2, 43)
    fm = flow_method("dis")
    flows = [fm(c.frames[0], c.frames[1]) for c in cases]
    got = [fit_field(f, method="linear", rng=0).portraits.labels[0] for f in flows]
    wrong = np.mean([g not in (c.kind, "undetermined") for g, c in zip(got, cases)])
    und = np.mean([g == "undetermined" for g in got])
    assert wrong <= 0.1 and und > wrong, list(zip([c.kind for c in cases], got))


def test_uniform_windows_are_drawn_with_their_best_type_at_opacity_one_minus_p():
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.colors import to_rgba

    from flowportrait.classify.portrait import classify_matrices
    from flowportrait.synthetic.fields import random_portrait_field
    from flowportrait.viz.portraits import plot_portrait_field, type_color, uniform_p_values

    rng = np.random.default_rng(44)
    tiles = [random_portrait_field(k, rng, size=16, critical_point="outside", noise=nz).flow
             for nz in (2.0, 0.01) for k in KINDS]
    flow = np.concatenate([np.concatenate(tiles[:6], 1), np.concatenate(tiles[6:], 1)], 0).astype(np.float32)
    ff = fit_field(flow, window=16)
    res = ff.result
    p = uniform_p_values(res)
    # the p-values are those of the fit's own verdict (alpha = 1e-3)
    assert np.array_equal(res.uniform, p >= 1e-3)
    uni = np.flatnonzero(np.array(ff.portraits.names) == "uniform")
    assert uni.size and uni.size < len(p)
    ax = plot_portrait_field(ff, streamlines=False, labels=False, legend=False)
    wins = [a for a in ax.patches if a.get_gid() == "window"]
    best = classify_matrices(res.A[uni], cov=res.cov[uni]).names
    assert any(b != "uniform" for b in best)
    for i, name in zip(uni, best):
        fc = to_rgba(wins[i].get_facecolor())
        assert fc[:3] == pytest.approx(type_color(name), abs=1e-6)
        assert fc[3] == pytest.approx(0.16 * (1 - p[i]), abs=1e-6)
        assert to_rgba(wins[i].get_edgecolor())[:3] == pytest.approx(type_color("uniform"), abs=1e-6)
