"""Tests for the phase-portrait classification (METHOD 5) with the ``lsq`` fit.

Truth: generated fields of known type (``random_portrait_field``), matrices
built by hand, eigenvalues from ``np.linalg.eigvals``, and the on-screen
rotation sense of a field constructed by hand (y points down).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flowportrait.classify import PORTRAIT_TYPES, Tolerances, classify, classify_matrices
from flowportrait.errors import FlowPortraitError, InputError
from flowportrait.fits import WindowData, get_method
from flowportrait.pipeline import fit_field
from flowportrait.synthetic.fields import PORTRAIT_KINDS, affine_field, random_portrait_field, random_system

lsq = get_method("lsq")


def _grid(n):
    ys, xs = np.mgrid[0:n, 0:n].astype(float)
    return np.stack([xs.ravel(), ys.ravel()], -1)


def _fit_fields(fields, size):
    p = _grid(size)
    V = np.stack([f.flow.reshape(-1, 2) for f in fields])
    data = WindowData.from_points(np.broadcast_to(p, V.shape), V, np.ones(V.shape[:2]))
    r = lsq(data)
    return r, classify(r)


# --------------------------------------------------------------------------- accuracy on generated fields


@pytest.fixture(scope="module")
def generated():
    """Every kind x window size x noise x critical-point mode, 16 fields each, fitted by lsq."""
    rng = np.random.default_rng(20240611)
    rows = []
    for size, noise, mode in itertools.product((8, 10, 16), (0.0, 0.02, 0.05), ("inside", "edge", "outside")):
        fields = [random_portrait_field(kind, rng, size=size, critical_point=mode, noise=noise)
                  for kind in PORTRAIT_KINDS for _ in range(16)]
        r, pt = _fit_fields(fields, size)
        for k, f in enumerate(fields):
            rows.append(dict(size=size, noise=noise, mode=mode, truth=f, type=pt.names[k],
                             stability=pt.stability_names[k], rotation=pt.rotation_names[k],
                             cp=pt.critical_point[k]))
    return rows


def test_type_accuracy_over_the_lot(generated):
    right = np.array([r["type"] == r["truth"].kind for r in generated])
    assert len(right) == 3 * 3 * 3 * 7 * 16
    assert right.mean() >= 0.98, right.mean()


def test_every_type_exact_without_noise(generated):
    wrong = [(r["truth"].kind, r["type"], r["size"], r["mode"]) for r in generated
             if r["noise"] == 0 and r["type"] != r["truth"].kind]
    assert wrong == []


@pytest.mark.parametrize("kind", PORTRAIT_KINDS)
def test_accuracy_per_kind(generated, kind):
    right = np.array([r["type"] == kind for r in generated if r["truth"].kind == kind])
    assert right.mean() >= 0.95, (kind, right.mean())


@pytest.mark.parametrize("noise", [0.0, 0.02, 0.05])
def test_accuracy_per_noise(generated, noise):
    right = np.array([r["type"] == r["truth"].kind for r in generated if r["noise"] == noise])
    assert right.mean() >= 0.98, (noise, right.mean())


def test_critical_point_within_half_a_pixel_when_inside(generated):
    errs = [np.hypot(*(r["cp"] - np.array(r["truth"].critical_point))) for r in generated
            if r["mode"] == "inside" and r["truth"].kind != "uniform"]
    errs = np.array(errs)
    assert np.isfinite(errs).all()
    assert errs.max() <= 0.5, errs.max()


def test_critical_point_exact_without_noise_anywhere(generated):
    for r in generated:
        if r["noise"] == 0 and r["truth"].kind != "uniform":
            np.testing.assert_allclose(r["cp"], r["truth"].critical_point, atol=1e-6 * (1 + r["size"] * 3))


def test_uniform_has_no_critical_point(generated):
    for r in generated:
        if r["type"] == "uniform":
            assert np.isnan(r["cp"]).all()


def test_stability_and_rotation_right_where_defined(generated):
    n_stab = n_rot = 0
    for r in generated:
        t = r["truth"]
        if r["type"] != t.kind:
            continue
        assert r["stability"] == (t.stability if t.kind != "center" else "neutral")
        assert r["rotation"] == t.rotation
        n_stab += t.stability is not None
        n_rot += t.rotation is not None
    assert n_stab > 500 and n_rot > 300


# --------------------------------------------------------------------------- hand-built fields and the sign convention


def test_hand_built_clockwise_center_on_screen():
    # v = (-(y - y0), x - x0): at the point right of the centre (x > x0) the flow
    # points down (+y on screen), below it (y > y0) it points left: clockwise as seen.
    x0, y0 = 4.3, 5.1
    ys, xs = np.mgrid[0:10, 0:10].astype(float)
    flow = np.stack([-(ys - y0), xs - x0], -1)
    ff = fit_field(flow)
    assert ff.portraits.names == ["center"]
    assert ff.portraits.rotation_names == ["cw"]
    assert ff.portraits.stability_names == ["neutral"]
    np.testing.assert_allclose(ff.portraits.critical_point[0], [x0, y0], atol=1e-9)
    # reversed: counter-clockwise
    ff = fit_field(-flow)
    assert ff.portraits.rotation_names == ["ccw"]


def test_hand_built_spiral_sink_and_source():
    x0, y0 = 3.0, 6.0
    ys, xs = np.mgrid[0:10, 0:10].astype(float)
    dx, dy = xs - x0, ys - y0
    inward = np.stack([-0.5 * dx - dy, dx - 0.5 * dy], -1)  # cw and contracting
    ff = fit_field(inward)
    assert ff.portraits.names == ["spiral"]
    assert ff.portraits.stability_names == ["stable"]
    assert ff.portraits.rotation_names == ["cw"]
    outward = np.stack([0.5 * dx + dy, -dx + 0.5 * dy], -1)  # ccw and expanding
    ff = fit_field(outward)
    assert (ff.portraits.names, ff.portraits.stability_names, ff.portraits.rotation_names) == (
        ["spiral"], ["unstable"], ["ccw"])


def test_hand_built_expansion_is_unstable_star():
    ys, xs = np.mgrid[0:12, 0:12].astype(float)
    flow = 0.1 * np.stack([xs - 5.5, ys - 2.0], -1)  # everything flows away from (5.5, 2)
    ff = fit_field(flow)
    assert ff.portraits.names == ["star_node"]
    assert ff.portraits.stability_names == ["unstable"]
    np.testing.assert_allclose(ff.portraits.critical_point[0], [5.5, 2.0], atol=1e-9)
    assert fit_field(-flow).portraits.stability_names == ["stable"]


# --------------------------------------------------------------------------- still, degenerate


def test_still_for_zero_and_nan_windows():
    flow = np.ones((10, 30, 2))
    flow[:, :10] = 0.0
    flow[:, 10:20] = np.nan
    ff = fit_field(flow, window=10)
    assert ff.portraits.names == ["still", "still", "uniform"]
    assert np.isnan(ff.portraits.critical_point[:2]).all()


def test_all_nan_field_is_an_input_error():
    with pytest.raises(InputError):
        fit_field(np.full((10, 10, 2), np.nan))


@pytest.mark.parametrize(
    "A, b",
    [
        ([[0.0, 1.0], [0.0, 0.0]], [0.0, 0.0]),  # shear
        ([[0.0, 0.3], [0.0, 0.0]], [1.0, 0.0]),  # shear with a drift along it
        ([[1.0, 0.0], [0.0, 0.0]], [-4.0, 0.0]),  # line of fixed points x = 4
        ([[0.2, 0.4], [0.1, 0.2]], [-1.0, -0.5]),  # rank one, oblique line of fixed points
    ],
)
def test_degenerate(A, b):
    flow = affine_field(A, b, (10, 10))
    ff = fit_field(flow)
    assert ff.portraits.names == ["degenerate"]
    assert np.isnan(ff.portraits.critical_point[0]).all()
    assert ff.to_dict()["windows"][0]["critical_point"] is None


# --------------------------------------------------------------------------- classify_matrices by hand


HAND = [
    ([[-1.0, 0.0], [0.0, -3.0]], "node", "stable", None),
    ([[1.0, 0.0], [0.0, 3.0]], "node", "unstable", None),
    ([[2.0, 1.0], [0.0, -1.0]], "saddle", None, None),
    ([[0.0, 1.0], [1.0, 0.0]], "saddle", None, None),
    ([[2.0, 0.0], [0.0, 2.0]], "star_node", "unstable", None),
    ([[-0.5, 0.0], [0.0, -0.5]], "star_node", "stable", None),
    ([[-1.0, 1.0], [0.0, -1.0]], "improper_node", "stable", None),
    ([[1.0, 0.0], [-2.0, 1.0]], "improper_node", "unstable", None),
    ([[0.0, -1.0], [1.0, 0.0]], "center", "neutral", "cw"),
    ([[0.0, 2.0], [-0.5, 0.0]], "center", "neutral", "ccw"),
    ([[-0.5, -1.0], [1.0, -0.5]], "spiral", "stable", "cw"),
    ([[0.5, 1.0], [-1.0, 0.5]], "spiral", "unstable", "ccw"),
    ([[0.0, 0.0], [0.0, 0.0]], "uniform", None, None),
    ([[0.0, 1.0], [0.0, 0.0]], "degenerate", None, None),
    ([[1.0, 2.0], [2.0, 4.0]], "degenerate", None, None),
]


def test_classify_matrices_by_hand():
    A = np.array([h[0] for h in HAND])
    pt = classify_matrices(A)
    assert pt.names == [h[1] for h in HAND]
    assert pt.stability_names == [h[2] for h in HAND]
    assert pt.rotation_names == [h[3] for h in HAND]
    for k in range(len(HAND)):
        np.testing.assert_allclose(np.sort_complex(pt.eigenvalues[k]), np.sort_complex(np.linalg.eigvals(A[k])),
                                   atol=1e-12)


@pytest.mark.parametrize("s", [1e-8, 1e-3, 1.0, 1e4, 1e8])
def test_classify_matrices_is_scale_free(s):
    A = np.array([h[0] for h in HAND])
    assert classify_matrices(s * A).names == [h[1] for h in HAND]


def test_classify_matrices_critical_points_and_shapes():
    A = np.array([h[0] for h in HAND]).reshape(3, 5, 2, 2)
    p0 = np.arange(30.0).reshape(3, 5, 2)
    b = -np.einsum("...ij,...j->...i", A, p0)
    pt = classify_matrices(A, b)
    assert pt.type.shape == (15,)
    cp = pt.critical_point
    names = pt.names
    for k in range(15):
        if names[k] in ("uniform", "degenerate", "still"):
            assert np.isnan(cp[k]).all()
        else:
            np.testing.assert_allclose(cp[k], p0.reshape(15, 2)[k], atol=1e-9)
    assert np.isnan(classify_matrices(A).critical_point).all()  # no b: no critical point


def test_classify_matrices_unsigned_knows_no_sign():
    A = np.array([h[0] for h in HAND])
    pt = classify_matrices(A, signed=False)
    assert pt.names == [h[1] for h in HAND]
    assert set(pt.stability_names) == {None}
    assert set(pt.rotation_names) == {None}


def test_classify_matrices_ok_and_uniform_masks():
    A = np.array([[[1.0, 0.0], [0.0, 3.0]]] * 3)
    pt = classify_matrices(A, ok=[True, False, True], uniform=[False, False, True])
    assert pt.names == ["node", "still", "uniform"]
    # non-finite A is still
    assert classify_matrices(np.full((1, 2, 2), np.nan)).names == ["still"]


def test_classify_matrices_bad_shape():
    with pytest.raises(ValueError):
        classify_matrices(np.zeros((3, 3)))


def test_tolerances_validated():
    with pytest.raises(FlowPortraitError):
        Tolerances(star=-0.1)
    with pytest.raises(FlowPortraitError):
        Tolerances(z=float("nan"))
    # a looser star tolerance turns a near-star node into a star
    A = np.array([[[1.0, 0.0], [0.0, 1.6]]])
    assert classify_matrices(A).names == ["node"]
    assert classify_matrices(A, tolerances=Tolerances(star=0.3)).names == ["star_node"]


def test_type_names_are_the_documented_ones():
    assert set(PORTRAIT_TYPES) == {"node", "saddle", "star_node", "improper_node", "center", "spiral",
                                   "still", "uniform", "degenerate"}


# --------------------------------------------------------------------------- invariances


def _rot(phi):
    return np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])


KINDS_WITH_CP = [k for k in PORTRAIT_KINDS if k != "uniform"]


@settings(max_examples=40, deadline=None)
@given(kind=st.sampled_from(KINDS_WITH_CP), seed=st.integers(0, 2**31 - 1), phi=st.floats(0, 2 * np.pi),
       noise=st.sampled_from([0.0, 0.01]))
def test_rotating_grid_and_vectors_keeps_type(kind, seed, phi, noise):
    f = random_portrait_field(kind, seed, size=10, critical_point="inside", noise=noise)
    p = _grid(10)
    v = f.flow.reshape(-1, 2)
    R = _rot(phi)
    base = classify(lsq(WindowData.from_points(p, v)))
    rot = classify(lsq(WindowData.from_points(p @ R.T, v @ R.T)))
    assert base.names == [kind]
    assert rot.names == [kind]
    # a proper rotation keeps stability and rotation sense
    assert rot.stability_names == base.stability_names
    assert rot.rotation_names == base.rotation_names
    np.testing.assert_allclose(rot.critical_point[0], R @ base.critical_point[0], atol=1e-6 + 0.05 * noise * 100)


@settings(max_examples=40, deadline=None)
@given(kind=st.sampled_from(KINDS_WITH_CP), seed=st.integers(0, 2**31 - 1), phi=st.floats(0, 2 * np.pi))
def test_conjugating_A_by_a_rotation_keeps_type(kind, seed, phi):
    A = random_system(kind, seed)
    R = _rot(phi)
    pt = classify_matrices(np.stack([A, R @ A @ R.T]))
    assert pt.names == [kind, kind]
    assert pt.stability_names[0] == pt.stability_names[1]
    assert pt.rotation_names[0] == pt.rotation_names[1]


@settings(max_examples=40, deadline=None)
@given(kind=st.sampled_from(KINDS_WITH_CP), seed=st.integers(0, 2**31 - 1), s=st.floats(0.05, 20.0),
       vec_scale=st.booleans())
def test_scaling_the_coordinates_keeps_type(kind, seed, s, vec_scale):
    f = random_portrait_field(kind, seed, size=8, critical_point="inside")
    p = _grid(8)
    v = f.flow.reshape(-1, 2)
    # positions scaled by s; vectors either kept (A -> A / s) or scaled along (A kept)
    pt = classify(lsq(WindowData.from_points(s * p, s * v if vec_scale else v)))
    assert pt.names == [kind]
    np.testing.assert_allclose(pt.critical_point[0], s * np.array(f.critical_point), rtol=1e-6, atol=1e-6 * s)


@settings(max_examples=40, deadline=None)
@given(kind=st.sampled_from(KINDS_WITH_CP), seed=st.integers(0, 2**31 - 1),
       t=st.tuples(st.floats(-500, 500), st.floats(-500, 500)))
def test_translating_moves_the_critical_point(kind, seed, t):
    f = random_portrait_field(kind, seed, size=10, critical_point="edge")
    p = _grid(10)
    v = f.flow.reshape(-1, 2)
    pt = classify(lsq(WindowData.from_points(p + np.array(t), v)))
    assert pt.names == [kind]
    np.testing.assert_allclose(pt.critical_point[0], np.array(f.critical_point) + np.array(t), atol=1e-6)


def test_translation_through_the_pipeline_moves_the_critical_point():
    # The same portrait cut at a different place of a bigger field: the critical
    # point moves with it, in input pixels.
    A = np.array([[-0.3, 0.1], [0.05, -0.1]])
    for x0, y0 in ((5.0, 7.0), (25.0, 17.0)):
        flow = affine_field(A, -A @ [x0, y0], (30, 40))
        ff = fit_field(flow, window=10)
        cps = ff.portraits.critical_point
        assert set(ff.portraits.names) == {"node"}
        np.testing.assert_allclose(cps, np.broadcast_to([x0, y0], cps.shape), atol=1e-8)


def test_float32_pipeline_accuracy():
    # The path a user takes: a float32 field file -> fit_field with the defaults
    # (block 1, whole field one window, threshold 0).
    rng = np.random.default_rng(77)
    right = total = 0
    cp_err = []
    for kind, mode, noise in itertools.product(PORTRAIT_KINDS, ("inside", "outside"), (0.0, 0.05)):
        for _ in range(8):
            f = random_portrait_field(kind, rng, size=10, critical_point=mode, noise=noise)
            ff = fit_field(f.flow.astype(np.float32))
            total += 1
            right += ff.portraits.names[0] == kind
            if noise == 0:
                assert ff.portraits.names[0] == kind
            if mode == "inside" and kind != "uniform":
                cp_err.append(np.hypot(*(ff.portraits.critical_point[0] - f.critical_point)))
    assert right / total >= 0.98
    assert max(cp_err) <= 0.5
