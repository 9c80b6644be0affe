"""Tests for flowportrait.synthetic.fields: analytic linear fields of known type.

The eigen-structure is checked with np.linalg.eig / trace-determinant closed
forms, and the rotation sense and stability by propagating trajectories with
the matrix exponential (scipy), independently of how the generator builds A.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from flowportrait.errors import FlowPortraitError
from flowportrait.synthetic import (
    PORTRAIT_KINDS,
    SyntheticField,
    affine_field,
    random_portrait_field,
    random_system,
)

TOL = 1e-9


def _check_structure(kind: str, A: np.ndarray, scale: float = 1.0) -> None:
    """Assert that A has the eigen-structure promised for `kind`."""
    ev = np.linalg.eig(A).eigenvalues
    tr, det = np.trace(A), np.linalg.det(A)
    if kind == "uniform":
        np.testing.assert_array_equal(A, 0.0)
        return
    s = scale  # round-off tolerances scale with the matrix
    assert 0.5 * s - TOL * s <= np.abs(ev).max() <= s + TOL * s
    if kind == "node":
        assert np.abs(ev.imag).max() == 0
        lam = ev.real
        assert lam[0] * lam[1] > 0
        assert np.abs(lam).max() / np.abs(lam).min() >= 2.5 - TOL
    elif kind == "saddle":
        assert np.abs(ev.imag).max() == 0
        lam = ev.real
        assert lam[0] * lam[1] < 0
        ratio = abs(lam[0] / lam[1])
        assert 0.25 - TOL <= ratio <= 4 + TOL
    elif kind == "star_node":
        assert A[0, 1] == 0 and A[1, 0] == 0 and A[0, 0] == A[1, 1] != 0
    elif kind == "improper_node":
        lam = tr / 2
        assert abs(tr * tr - 4 * det) < 1e-12 * s * s  # repeated eigenvalue
        np.testing.assert_allclose(ev, [lam, lam], atol=1e-6 * s)
        N = A - lam * np.eye(2)
        nrm = np.linalg.norm(N, 2)
        assert nrm >= 0.8 * abs(lam) - TOL * s  # non-zero, with margin
        assert np.abs(N @ N).max() < 1e-12 * s * s  # nilpotent
        # not diagonalisable: rank(A - lam I) == 1
        assert np.linalg.matrix_rank(N, tol=1e-6 * s) == 1
    elif kind == "center":
        assert tr == 0.0  # exactly
        assert det > 0
        assert np.abs(ev.real).max() < 1e-12 * s and np.abs(ev.imag).min() > 0
    elif kind == "spiral":
        assert np.abs(ev.imag).min() > 0
        assert abs(ev[0].real) / abs(ev[0].imag) >= 0.35 - TOL
    else:  # pragma: no cover
        raise AssertionError(kind)


def _screen_sense(A: np.ndarray) -> str:
    """Rotation sense from a trajectory: with y down, clockwise = polar angle grows."""
    r0 = np.array([1.0, 0.3])
    ts = np.linspace(0.0, 1.0, 50)
    path = np.array([expm(A * t) @ r0 for t in ts])
    ang = np.unwrap(np.arctan2(path[:, 1], path[:, 0]))
    assert abs(ang[-1] - ang[0]) > 0.1
    return "cw" if ang[-1] > ang[0] else "ccw"


def _trajectory_decays(A: np.ndarray) -> bool:
    r0 = np.array([1.0, -0.7])
    return np.linalg.norm(expm(A * 40.0) @ r0) < np.linalg.norm(r0)


# --------------------------------------------------------------------------- affine_field


def test_affine_field_hand_values():
    A = np.array([[1.0, 2.0], [-3.0, 0.5]])
    b = np.array([0.25, -1.0])
    v = affine_field(A, b, (3, 4), origin=(3.5, 3.5), spacing=8.0)
    assert v.shape == (3, 4, 2) and v.dtype == np.float64
    for row in range(3):
        for col in range(4):
            x, y = 3.5 + 8.0 * col, 3.5 + 8.0 * row
            assert v[row, col, 0] == pytest.approx(1.0 * x + 2.0 * y + 0.25)
            assert v[row, col, 1] == pytest.approx(-3.0 * x + 0.5 * y - 1.0)


def test_affine_field_default_grid_is_pixels():
    v = affine_field(np.eye(2), np.zeros(2), (2, 3))
    np.testing.assert_array_equal(v[..., 0], [[0, 1, 2], [0, 1, 2]])  # x = col
    np.testing.assert_array_equal(v[..., 1], [[0, 0, 0], [1, 1, 1]])  # y = row


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(A=np.eye(3)), "`A`"),
        (dict(A=[[np.nan, 0], [0, 1]]), "`A`"),
        (dict(b=[1, 2, 3]), "`b`"),
        (dict(shape=(0, 3)), "`shape`"),
        (dict(shape=(2.5, 3)), "`shape`"),
        (dict(shape=5), "`shape`"),
        (dict(spacing=0), "`spacing`"),
        (dict(spacing=np.inf), "`spacing`"),
        (dict(origin=(1, 2, 3)), "`origin`"),
    ],
)
def test_affine_field_validation(kwargs, match):
    args = dict(A=np.eye(2), b=np.zeros(2), shape=(2, 2))
    extra = {k: kwargs.pop(k) for k in ("spacing", "origin") if k in kwargs}
    args.update(kwargs)
    with pytest.raises(FlowPortraitError, match=match):
        affine_field(args["A"], args["b"], args["shape"], **extra)


# --------------------------------------------------------------------------- random_system


@pytest.mark.parametrize("kind", PORTRAIT_KINDS)
def test_random_system_structure_many_seeds(kind):
    gen = np.random.default_rng(7)
    for _ in range(200):
        _check_structure(kind, random_system(kind, gen))


@settings(max_examples=150, deadline=None)
@given(
    kind=st.sampled_from(PORTRAIT_KINDS),
    seed=st.integers(0, 2**32 - 1),
    scale=st.floats(0.01, 100.0),
)
def test_random_system_structure_property(kind, seed, scale):
    _check_structure(kind, random_system(kind, seed, scale=scale), scale)


def test_center_is_not_always_a_rotation_matrix():
    gen = np.random.default_rng(3)
    As = [random_system("center", gen) for _ in range(20)]
    skew = [abs(A[0, 0]) > 1e-3 or abs(A[0, 1] + A[1, 0]) > 1e-3 for A in As]
    assert sum(skew) >= 15


def test_node_orientation_is_random():
    gen = np.random.default_rng(4)
    vecs = []
    for _ in range(30):
        w, V = np.linalg.eig(random_system("node", gen))
        v = V[:, np.argmax(np.abs(w))]
        vecs.append(np.arctan2(v[1], v[0]) % np.pi)
    assert np.ptp(vecs) > 2.0  # fast directions spread over the half circle


@pytest.mark.parametrize("kind", ["node", "star_node", "improper_node", "spiral"])
@pytest.mark.parametrize("stability", ["stable", "unstable"])
def test_stability_control(kind, stability):
    gen = np.random.default_rng(11)
    for _ in range(20):
        A = random_system(kind, gen, stability=stability)
        re = np.linalg.eigvals(A).real
        assert (re < 0).all() if stability == "stable" else (re > 0).all()
        assert _trajectory_decays(A) == (stability == "stable")


@pytest.mark.parametrize("kind", ["center", "spiral"])
@pytest.mark.parametrize("rotation", ["cw", "ccw"])
def test_rotation_control(kind, rotation):
    gen = np.random.default_rng(12)
    for _ in range(20):
        A = random_system(kind, gen, rotation=rotation)
        assert _screen_sense(A) == rotation
        assert (A[1, 0] - A[0, 1] > 0) == (rotation == "cw")  # METHOD.md convention


def test_random_choices_cover_both_signs():
    gen = np.random.default_rng(13)
    signs = {np.sign(np.trace(random_system("spiral", gen))) for _ in range(40)}
    senses = {_screen_sense(random_system("center", gen)) for _ in range(40)}
    assert signs == {-1.0, 1.0} and senses == {"cw", "ccw"}


def test_random_system_validation():
    with pytest.raises(FlowPortraitError, match="node, saddle, star_node"):
        random_system("vortex", 0)
    with pytest.raises(FlowPortraitError, match="`stability`.*'saddle'"):
        random_system("saddle", 0, stability="stable")
    with pytest.raises(FlowPortraitError, match="`rotation`.*'node'"):
        random_system("node", 0, rotation="cw")
    with pytest.raises(FlowPortraitError, match="'stable', 'unstable'"):
        random_system("node", 0, stability="neutral")
    with pytest.raises(FlowPortraitError, match="'cw', 'ccw'"):
        random_system("spiral", 0, rotation="clockwise")
    with pytest.raises(FlowPortraitError, match="`scale`"):
        random_system("node", 0, scale=-1)
    with pytest.raises(FlowPortraitError, match="`rng`"):
        random_system("node", "seed")


# --------------------------------------------------------------------------- random_portrait_field


@pytest.mark.parametrize("kind", PORTRAIT_KINDS)
def test_field_matches_linear_system(kind):
    f = random_portrait_field(kind, 21, size=9)
    assert isinstance(f, SyntheticField) and f.kind == kind
    assert f.flow.shape == (9, 9, 2) and f.flow.dtype == np.float64
    _check_structure(kind, f.A)
    for row in range(9):
        for col in range(9):
            expected = f.A @ np.array([col, row], dtype=float) + f.b
            np.testing.assert_allclose(f.flow[row, col], expected, rtol=1e-12, atol=1e-12)
    if kind == "uniform":
        assert f.critical_point is None
        assert 0.5 <= np.linalg.norm(f.b) <= 2.0
        assert np.ptp(f.flow[..., 0]) == 0 and np.ptp(f.flow[..., 1]) == 0
    else:
        p0 = np.linalg.solve(f.A, -f.b)
        np.testing.assert_allclose(p0, f.critical_point, atol=1e-9)


def test_result_is_immutable():
    f = random_portrait_field("saddle", 0)
    with pytest.raises(ValueError):
        f.flow[0, 0, 0] = 1.0
    with pytest.raises(AttributeError):
        f.kind = "node"  # type: ignore[misc]


@pytest.mark.parametrize("kind", ["node", "saddle", "center", "spiral", "improper_node"])
def test_critical_point_placement(kind):
    gen = np.random.default_rng(5)
    size = 12
    hi = size - 1
    centre = np.array([hi / 2, hi / 2])
    inside = []
    for _ in range(30):
        f = random_portrait_field(kind, gen, size=size, critical_point="inside")
        p = np.array(f.critical_point)
        assert (p >= 0).all() and (p <= hi).all()
        inside.append(p)
        f = random_portrait_field(kind, gen, size=size, critical_point="edge")
        p = np.array(f.critical_point)
        assert (p >= -TOL).all() and (p <= hi + TOL).all()
        assert min(p[0], p[1], hi - p[0], hi - p[1]) == pytest.approx(0.0, abs=1e-12)
        f = random_portrait_field(kind, gen, size=size, critical_point="outside")
        p = np.array(f.critical_point)
        assert np.linalg.norm(p - centre) == pytest.approx(3 * size)
        np.testing.assert_allclose(np.linalg.solve(f.A, -f.b), p, atol=1e-8)
    inside = np.array(inside)
    assert np.ptp(inside[:, 0]) > hi / 2 and np.ptp(inside[:, 1]) > hi / 2  # spread out
    f = random_portrait_field(kind, gen, size=size, critical_point=(2.5, -4.0))
    assert f.critical_point == (2.5, -4.0)
    assert np.abs(f.A @ np.array([2.5, -4.0]) + f.b).max() < 1e-12


def test_default_critical_point_is_inside():
    for seed in range(20):
        p = random_portrait_field("spiral", seed, size=6).critical_point
        assert 0 <= p[0] <= 5 and 0 <= p[1] <= 5


@pytest.mark.parametrize("kind", ["saddle", "uniform"])
@pytest.mark.parametrize("noise", [0.05, 0.3])
def test_noise_sigma(kind, noise):
    seed = 99
    clean = random_portrait_field(kind, seed, size=64)
    noisy = random_portrait_field(kind, seed, size=64, noise=noise)
    np.testing.assert_array_equal(noisy.A, clean.A)  # noise drawn after the system
    # sigma from the spec, computed here from the clean field
    sigma = noise * np.mean(np.hypot(clean.flow[..., 0], clean.flow[..., 1]))
    assert noisy.noise_sigma == pytest.approx(sigma)
    resid = noisy.flow - affine_field(noisy.A, noisy.b, (64, 64))
    for c in range(2):  # 4096 samples per component: std within ~1.1 % (1 sd)
        assert np.std(resid[..., c]) == pytest.approx(sigma, rel=0.05)
        assert abs(np.mean(resid[..., c])) < 4 * sigma / 64
    corr = np.corrcoef(resid[..., 0].ravel(), resid[..., 1].ravel())[0, 1]
    assert abs(corr) < 0.06


def test_zero_noise_is_exact():
    f = random_portrait_field("node", 1, size=5, noise=0.0)
    assert f.noise_sigma == 0.0
    np.testing.assert_array_equal(f.flow, affine_field(f.A, f.b, (5, 5)))


def test_reproducible():
    kw = dict(size=8, noise=0.1, critical_point="edge")
    a = random_portrait_field("spiral", 42, **kw)
    b = random_portrait_field("spiral", np.random.default_rng(42), **kw)
    c = random_portrait_field("spiral", 43, **kw)
    np.testing.assert_array_equal(a.flow, b.flow)
    np.testing.assert_array_equal(a.A, b.A)
    assert a.critical_point == b.critical_point
    assert not np.array_equal(a.flow, c.flow)


def test_global_state_untouched():
    np.random.seed(0)
    before = np.random.random()
    np.random.seed(0)
    random_portrait_field("center", 5, noise=0.2)
    assert np.random.random() == before


def test_reported_stability_and_rotation():
    gen = np.random.default_rng(8)
    for kind in PORTRAIT_KINDS:
        for _ in range(10):
            f = random_portrait_field(kind, gen)
            if kind in ("node", "star_node", "improper_node", "spiral"):
                assert f.stability == ("stable" if _trajectory_decays(f.A) else "unstable")
            else:
                assert f.stability is None
            if kind in ("center", "spiral"):
                assert f.rotation == _screen_sense(f.A)
            else:
                assert f.rotation is None
    f = random_portrait_field("spiral", 0, stability="stable", rotation="ccw")
    assert (f.stability, f.rotation) == ("stable", "ccw")
    assert _screen_sense(f.A) == "ccw" and _trajectory_decays(f.A)


def test_uniform_ignores_modes_but_rejects_points():
    for mode in (None, "inside", "edge", "outside"):
        assert random_portrait_field("uniform", 0, critical_point=mode).critical_point is None
    with pytest.raises(FlowPortraitError, match="no critical point"):
        random_portrait_field("uniform", 0, critical_point=(1.0, 2.0))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(size=1), "`size`"),
        (dict(size=4.0), "`size`"),
        (dict(noise=-0.1), "`noise`"),
        (dict(noise=np.nan), "`noise`"),
        (dict(critical_point="middle"), "'inside', 'edge', 'outside'"),
        (dict(critical_point=(1.0,)), "`critical_point`"),
        (dict(critical_point=(np.nan, 1.0)), "`critical_point`"),
        (dict(critical_point=("a", "b")), "`critical_point`"),
        (dict(stability="stable"), "`stability`"),  # saddle has no stability choice
    ],
)
def test_random_portrait_field_validation(kwargs, match):
    with pytest.raises(FlowPortraitError, match=match):
        random_portrait_field("saddle", 0, **kwargs)
