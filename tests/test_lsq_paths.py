"""The batched ``lsq`` against a straightforward per-window computation, on every code path.

Truth: for each window a plain ``np.linalg.lstsq`` of the weighted design
``[x y 1]``, its residual sums, the orientation error of eq. 4.27 from
``arctan2`` angles, and the residual autocorrelation at lags 1 and 2 from the
window's residuals laid out as a 2-D grid (the module notes of
:mod:`flowportrait.fits._ncells`). The data: a real texture moved by a known
affine motion seen through Farneback flow (correlated errors), and a noisy
analytic field with a hole of cells without motion (masked cells). The
compiled path (numba, the ``fast`` extra) must give the numbers of the numpy
path to round-off; its tests skip without numba.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special

from flowportrait import _jit
from flowportrait.field import dominant_orientation, make_windows
from flowportrait.fits import WindowData, get_method
from flowportrait.fits import _ncells
from flowportrait.fits._lsq import fit_lsq_stacked
from flowportrait.synthetic.fields import affine_field
from flowportrait.synthetic.warps import warp_image

try:
    import numba  # noqa: F401

    HAVE_NUMBA = True
except ImportError:
    HAVE_NUMBA = False

PATHS = ["numpy", pytest.param("compiled", marks=pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed"))]


@pytest.fixture
def path(request, monkeypatch):
    """Run the test on the numpy or the compiled path."""
    on = request.param == "compiled"
    if on and not _jit.available():
        pytest.skip("compiled kernels disabled (FLOWPORTRAIT_NO_JIT)")
    _compiled(monkeypatch, on)
    return request.param


def _compiled(monkeypatch, on):
    monkeypatch.setattr(_jit, "USE", on)


@pytest.fixture(scope="module")
def farneback_windows(texture):
    import cv2

    img = cv2.resize(texture, (256, 192)).astype(np.float32)
    A = np.array([[0.012, -0.02], [0.018, 0.008]])
    b = -A @ np.array([120.0, 90.0])
    moved = warp_image(img, A, b)
    flow = cv2.calcOpticalFlowFarneback(img.astype(np.uint8), moved.astype(np.uint8), None,
                                        0.5, 3, 15, 3, 5, 1.2, 0)
    return make_windows(dominant_orientation(flow, block=8), 8, 2)


@pytest.fixture(scope="module")
def noisy_windows():
    rng = np.random.default_rng(7)
    A = np.array([[0.01, -0.03], [0.03, 0.01]])
    f = affine_field(A, -A @ np.array([100.0, 70.0]), (160, 200))
    f = f + 0.05 * np.abs(f).mean() * rng.normal(size=f.shape)
    f[40:120, 40:130] = 0.0  # cells without motion: zero weights
    return make_windows(dominant_orientation(f.astype(np.float32), block=8), 7, 1)


def _reference(data: WindowData, alpha=1e-3):
    """Per window, by hand: A, b, RSS, the fit C, the inflation f, cov, the uniform verdict."""
    out = {k: [] for k in ("A", "b", "rss_a", "rss_t", "fit", "f", "cov", "uniform", "ok")}
    rows = np.rint((data.positions[..., 1] - data.positions[:, :1, 1]) / data.cell_size).astype(int)
    cols = np.rint((data.positions[..., 0] - data.positions[:, :1, 0]) / data.cell_size).astype(int)
    for i in range(data.n_windows):
        p, v, w = data.positions[i], data.vectors[i], data.weights[i]
        used = w > 0
        m = int(used.sum())
        X = np.column_stack([p, np.ones(len(p))])
        if m < 4 or np.linalg.matrix_rank(X[used]) < 3:  # too few cells, or collinear: nothing to compare
            for k, val in zip(out, (np.zeros((2, 2)), np.zeros(2), 0.0, 0.0, 0.0, 1.0, np.zeros((4, 4)), False, False)):
                out[k].append(val)
            continue
        sq = np.sqrt(w)[:, None]
        coef = np.linalg.lstsq(X * sq, v * sq, rcond=None)[0]
        A, b = coef[:2].T, coef[2]
        r = v - p @ A.T - b
        rss_a = float((w * (r**2).sum(1)).sum())
        vbar = (w[:, None] * v).sum(0) / w.sum()
        rss_t = float((w * ((v - vbar) ** 2).sum(1)).sum())
        pred = p @ A.T + b
        dth = np.arctan2(v[:, 1], v[:, 0]) - np.arctan2(pred[:, 1], pred[:, 0])
        fit = 1.0 - (w * np.abs(np.sin(dth))).sum() / w.sum()
        # residual autocorrelation on the window's grid, lags 1 and 2 along rows and columns
        R, C = rows[i].max() + 1, cols[i].max() + 1
        E = np.zeros((R, C, 2))
        K = np.zeros((R, C))
        E[rows[i][used], cols[i][used]] = r[used]
        K[rows[i][used], cols[i][used]] = 1.0
        gam0 = (E**2).sum() / m
        rho = []
        for h in (1, 2):
            pairs_c, pairs_r = (K[:, h:] * K[:, :-h]).sum(), (K[h:] * K[:-h]).sum()
            along_c = (E[:, h:] * E[:, :-h]).sum() / pairs_c if pairs_c else 0.0
            along_r = (E[h:] * E[:-h]).sum() / pairs_r if pairs_r else 0.0
            rho.append((along_c + along_r) / (2 * gam0))
        r1 = min(max(rho[0], 1e-12), 1 - 1e-9)
        r2 = min(max(rho[1], 1e-300), r1)
        kappa = min(max(np.log2(np.log(r2) / np.log(r1)), 1.0), 2.0)
        lags = np.arange(1, max(1, min(R, C) // 2) + 1)
        f = 1.0 + (2 * np.pi * lags * r1 ** (lags**kappa)).sum() if rho[0] > 0 else 1.0
        f = min(max(f, 1.0), max(m / 7.0, 1.0))
        # binary weights: counts; sigma^2 per component over 2m - 6 degrees of freedom
        sigma2 = rss_a / (2 * m - 6)
        cov = np.zeros((4, 4))
        blk = sigma2 * f * np.linalg.inv(X[used].T @ X[used])[:2, :2]
        cov[:2, :2] = cov[2:, 2:] = blk
        F = (rss_t - rss_a) / 4 / sigma2
        df2 = max(int(np.floor(2 * m / f - 6)), 1)
        for k, val in zip(out, (A, b, rss_a, rss_t, fit, f, cov, F / f < special.fdtri(4, df2, 1 - alpha), m >= 4)):
            out[k].append(val)
    return {k: np.array(v) for k, v in out.items()}


_REFERENCES: dict = {}


def _cached_reference(data):
    """:func:`_reference` once per data set (the paths share it)."""
    if id(data) not in _REFERENCES:
        _REFERENCES[id(data)] = (data, _reference(data))
    return _REFERENCES[id(data)][1]


def _check_against_reference(res, ref):
    assert np.all(res.ok == ref["ok"])
    ok = ref["ok"]
    scale_A = np.abs(ref["A"]).max()
    np.testing.assert_allclose(res.A[ok], ref["A"][ok], rtol=0, atol=1e-10 * scale_A)
    np.testing.assert_allclose(res.b[ok], ref["b"][ok], rtol=1e-9, atol=1e-9 * np.abs(ref["b"]).max())
    tot = ref["rss_t"][ok]
    np.testing.assert_allclose(res.extras["rss_translation"][ok], tot, rtol=1e-9)
    np.testing.assert_allclose(res.extras["rss_affine"][ok], ref["rss_a"][ok], rtol=1e-7, atol=1e-11 * tot.max())
    np.testing.assert_allclose(res.fit[ok], ref["fit"][ok], rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.extras["inflation"][ok], ref["f"][ok], rtol=1e-8)
    np.testing.assert_allclose(res.cov[ok], ref["cov"][ok], rtol=1e-7, atol=1e-9 * np.abs(ref["cov"]).max())
    assert np.array_equal(res.uniform[ok], ref["uniform"][ok])


@pytest.mark.parametrize("path", PATHS, indirect=True)
def test_lsq_matches_a_per_window_lstsq_on_real_farneback_flow(path, farneback_windows):
    data = farneback_windows
    res = get_method("lsq")(data)
    ref = _cached_reference(data)
    assert ref["ok"].all() and np.median(ref["f"]) > 3  # real flow: correlated errors, a real correction
    _check_against_reference(res, ref)


@pytest.mark.parametrize("path", PATHS, indirect=True)
def test_lsq_matches_a_per_window_lstsq_on_a_noisy_field_with_masked_cells(path, noisy_windows):
    data = noisy_windows
    res = get_method("lsq")(data)
    ref = _cached_reference(data)
    partly = ((data.weights == 0).any(1) & ref["ok"]).sum()
    assert partly > 10 and (res.status == 1).sum() > 5  # windows with holes and windows with too few cells
    _check_against_reference(res, ref)


def _fields(res):
    keys = ("A", "b", "fit", "residual", "cov", "n_effective", "n_cells", "status", "uniform")
    out = {k: np.asarray(getattr(res, k)) for k in keys}
    out.update({k: np.asarray(v) for k, v in res.extras.items()})
    return out


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_compiled_and_numpy_paths_agree_to_round_off(monkeypatch, farneback_windows, noisy_windows):
    if not _jit.available():
        pytest.skip("compiled kernels disabled (FLOWPORTRAIT_NO_JIT)")
    rng = np.random.default_rng(3)
    perm = rng.permutation(noisy_windows.n_cells)  # a layout not in row-major order
    shuffled = WindowData.from_points(noisy_windows.layout[perm],
                                      noisy_windows.vectors[:, perm], noisy_windows.weights[:, perm], cell_size=8.0)
    whole = make_windows(dominant_orientation(np.zeros((64, 64, 2), np.float32), block=8), None)  # no motion at all
    groups = [farneback_windows, noisy_windows, shuffled, whole]
    got = {}
    for on in (True, False):
        _compiled(monkeypatch, on)
        got[on] = [_fields(fit_lsq_stacked(groups)), _fields(get_method("lsq")(shuffled, effective_cells=False))]
    for fast, slow in zip(got[True], got[False]):
        assert fast.keys() == slow.keys()
        for k in slow:
            a, b = fast[k], slow[k]
            assert a.shape == b.shape and np.array_equal(np.isnan(a), np.isnan(b)), k
            if a.dtype.kind in "biu":
                assert np.array_equal(a, b), k
                continue
            fin = np.isfinite(b)
            scale = np.abs(np.where(fin, b, 0)).reshape(len(b), -1).max(1).reshape((-1,) + (1,) * (b.ndim - 1))
            if k == "residual":  # sqrt of a difference of sums: round-off relative to the total
                scale = np.sqrt(slow["rss_translation"] / np.maximum(slow["n_cells"], 1))
            tol = 1e-9 if k in ("F", "rss_affine", "residual", "cov") else 1e-12
            assert np.all(np.abs(a - b)[fin] <= (tol * (scale + 1e-300) * np.ones_like(b))[fin]), k


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_compiled_lag_statistics_match_numpy(monkeypatch):
    if not _jit.available():
        pytest.skip("compiled kernels disabled (FLOWPORTRAIT_NO_JIT)")
    rng = np.random.default_rng(5)
    L = np.stack(np.meshgrid(np.arange(9.0), np.arange(7.0)), -1).reshape(-1, 2)
    perm = rng.permutation(len(L))
    res = rng.normal(size=(20, len(L), 1))
    mask = rng.random((20, len(L))) > 0.2
    mask[:5] = True
    for layout, r, mk in ((L, res, mask), (L[perm], res[:, perm], mask[:, perm])):
        g = _ncells.grid_of(layout)
        _compiled(monkeypatch, True)
        fast = _ncells.lag_statistics(r, mk, g)
        _compiled(monkeypatch, False)
        slow = _ncells.lag_statistics(r, mk, g)
        np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=1e-12 * np.abs(slow).max())
