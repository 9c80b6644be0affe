"""Direct affine least squares (METHOD 4, "(beyond)"): closed form for all windows at once."""

from __future__ import annotations

import numpy as np
from scipy import stats

from .._validate import check_float_range, check_positive_int
from ._data import (
    MIN_CELLS,
    STATUS_OK,
    STATUS_SINGULAR,
    STATUS_TOO_FEW_CELLS,
    FitResult,
    WindowData,
)
from .interface import register

__all__ = ["fit_lsq", "fit_irls", "affine_lsq"]

#: Relative noise floor: residuals below ``NOISE_FLOOR * rms|v|`` count as exact.
NOISE_FLOOR = 1e-6
#: Collinearity: the smaller principal spread of the cells' positions below this
#: fraction of the larger one makes the system singular.
COLLINEAR_RTOL = 1e-8


def _solve_weighted(p, v, w):
    """Weighted LSQ of ``v ~ A p + b`` for stacks; returns A, b, Minv, scale, status, sums."""
    n = p.shape[0]
    sw = w.sum(1)
    m = (w > 0).sum(1)
    safe_sw = np.where(sw > 0, sw, 1.0)
    c = np.einsum("nm,nmk->nk", w, p) / safe_sw[:, None]
    q = p - c[:, None, :]
    # Position spread (weighted covariance) and its scale for conditioning.
    S = np.einsum("nm,nmi,nmj->nij", w, q, q) / safe_sw[:, None, None]
    tr = S[:, 0, 0] + S[:, 1, 1]
    s = np.sqrt(np.where(tr > 0, tr / 2.0, 1.0))
    qn = q / s[:, None, None]
    Sn = S / (s * s)[:, None, None]
    det_n = Sn[:, 0, 0] * Sn[:, 1, 1] - Sn[:, 0, 1] * Sn[:, 1, 0]
    status = np.full(n, STATUS_OK, dtype=np.int8)
    status[m < MIN_CELLS] = STATUS_TOO_FEW_CELLS
    # det of the normalised covariance = product of its eigenvalues, whose sum is 2.
    status[(status == STATUS_OK) & (det_n <= COLLINEAR_RTOL)] = STATUS_SINGULAR
    good = status == STATUS_OK
    # With centred positions the slope and the mean decouple:
    #   G = (sum w v q^T) (sum w q q^T)^-1,   h = weighted mean of v.
    Cvq = np.einsum("nm,nmi,nmj->nij", w, v, qn) / safe_sw[:, None, None]
    Sn_safe = np.where(good[:, None, None], Sn, np.eye(2)[None])
    det_safe = np.where(good, det_n, 1.0)
    Sinv = np.stack(
        [np.stack([Sn_safe[:, 1, 1], -Sn_safe[:, 0, 1]], -1), np.stack([-Sn_safe[:, 1, 0], Sn_safe[:, 0, 0]], -1)],
        axis=1,
    ) / det_safe[:, None, None]
    G = Cvq @ Sinv
    vbar = np.einsum("nm,nmk->nk", w, v) / safe_sw[:, None]
    A = G / s[:, None, None]
    b = vbar - np.einsum("nij,nj->ni", A, c)
    A[~good] = 0.0
    b[~good] = np.where(sw[~good, None] > 0, vbar[~good], 0.0)
    return A, b, Sinv, s, sw, status, m


def affine_lsq(p, v, w):
    """Weighted least-squares affine fits ``v ~ A p + b`` of stacked point sets.

    Parameters
    ----------
    p, v : (n, M, 2) float
        Positions and vectors.
    w : (n, M) float
        Non-negative weights.

    Returns
    -------
    A : (n, 2, 2), b : (n, 2), status : (n,) int8
    """
    A, b, _, _, _, status, _ = _solve_weighted(np.asarray(p, float), np.asarray(v, float), np.asarray(w, float))
    return A, b, status


def _finish(name, data, w, A, b, Sinv, s, sw, status, m, alpha, extras):
    from ._objective import fit_quality

    p, v = data.positions, data.vectors
    good = status == STATUS_OK
    pred = np.einsum("nij,nmj->nmi", A, p) + b[:, None, :]
    r2 = ((v - pred) ** 2).sum(-1)
    rss_a = (w * r2).sum(1)
    safe_sw = np.where(sw > 0, sw, 1.0)
    vbar = np.einsum("nm,nmk->nk", w, v) / safe_sw[:, None]
    rss_t = (w * ((v - vbar[:, None, :]) ** 2).sum(-1)).sum(1)
    ms_v = (w * (v**2).sum(-1)).sum(1) / safe_sw
    # Weights are normalised to the number of cells so that they act as
    # counts in the F-test (binary weights: exactly the cell counts).
    scale_w = m / safe_sw
    rss_a_c, rss_t_c = rss_a * scale_w, rss_t * scale_w
    df2 = 2 * m - 6
    floor = (NOISE_FLOOR**2) * ms_v * np.maximum(m, 1)
    denom = np.maximum(rss_a_c, floor) / np.maximum(df2, 1)
    denom = np.where(denom > 0, denom, np.finfo(float).tiny)  # windows without motion
    F = np.maximum(rss_t_c - rss_a_c, 0.0) / 4.0 / denom
    fcrit = stats.f.isf(alpha, 4, np.maximum(df2, 1))
    uniform = good & (F < fcrit)
    sigma2 = denom  # RSS over 2m scalar observations / (2m - 6): per-component variance
    cov = np.zeros((A.shape[0], 4, 4))
    blk = (sigma2 / np.maximum(m, 1))[:, None, None] * Sinv / (s * s)[:, None, None]
    cov[:, 0:2, 0:2] = blk
    cov[:, 2:4, 2:4] = blk
    cov[~good] = np.nan
    fit = fit_quality(data, A, b)
    fit = np.where(good, fit, np.nan)
    residual = np.where(good, np.sqrt(rss_a / safe_sw), np.nan)
    extras = dict(extras, F=F, rss_affine=rss_a, rss_translation=rss_t)
    return FitResult(
        method=name,
        A=A,
        b=b,
        fit=fit,
        status=status,
        signed=True,
        uniform=uniform,
        n_cells=m.astype(np.int64),
        residual=residual,
        cov=cov,
        extras=extras,
    )


@register("lsq")
def fit_lsq(data: WindowData, *, rng=None, alpha: float = 1e-3) -> FitResult:
    """Direct affine least squares ``v ~ A p + b``, closed form, all windows at once.

    Parameters
    ----------
    data : WindowData
        ``n`` windows of ``M`` cells; zero-weight cells are ignored.
    rng : ignored
        Accepted for the common registry signature.
    alpha : float
        Significance level of the uniform-vs-affine model selection.

    Returns
    -------
    FitResult
        ``signed=True``; ``cov`` holds the covariance of ``A.ravel()``.

    Notes
    -----
    With weighted centroid ``c`` and centred positions ``q = p - c`` the normal
    equations decouple: ``A = (sum w v q^T)(sum w q q^T)^{-1}`` and
    ``b = vbar - A c``. Each window's 2x2 system is inverted in closed form,
    so the cost is a handful of ``einsum`` passes over the stacked data.

    *Uniform* is a model-selection decision: a pure translation (2
    parameters) against the affine system (6) by the F-test

    .. math:: F = \\frac{(RSS_t - RSS_a)/4}{RSS_a / (2m - 6)}

    with ``m`` cells; the window is uniform when ``F`` is below the
    ``1 - alpha`` quantile of ``F(4, 2m - 6)``, i.e. the linear part is not
    significant given the residual noise. ``RSS_a`` is floored at
    ``(1e-6 rms|v|)^2`` per cell so that a noise-free window is judged by
    machine precision: a noise-free saddle far from its critical point stays a
    saddle, an exact translation is uniform.

    Examples
    --------
    >>> import numpy as np
    >>> from flowportrait.fits import WindowData
    >>> y, x = np.mgrid[0:5, 0:5]
    >>> p = np.stack([x.ravel(), y.ravel()], -1).astype(float)
    >>> A = np.array([[0.0, 1.0], [1.0, 0.0]]); b = np.array([30.0, 30.0])
    >>> r = fit_lsq(WindowData.from_points(p, p @ A.T + b))
    >>> np.round(r.A[0], 6).tolist(), np.round(r.critical_point[0], 6).tolist()
    ([[0.0, 1.0], [1.0, 0.0]], [-30.0, -30.0])
    """
    alpha = check_float_range("alpha", alpha, 0.0, 1.0, lo_open=True, hi_open=True)
    w = data.weights
    A, b, Sinv, s, sw, status, m = _solve_weighted(data.positions, data.vectors, w)
    return _finish("lsq", data, w, A, b, Sinv, s, sw, status, m, alpha, {})


@register("irls")
def fit_irls(data: WindowData, *, rng=None, alpha: float = 1e-3, iterations: int = 10, c: float = 4.685) -> FitResult:
    """Robust affine least squares by iteratively reweighted least squares.

    Tukey's biweight on the residual length, scaled by ``1.4826 * median``
    residual (MAD) per window, ``iterations`` reweighting steps starting from
    :func:`fit_lsq`; cell weights multiply the data's noise-threshold weights.
    Outlying cells (another object crossing the window) lose their influence.

    Parameters
    ----------
    iterations : int
        Number of reweighting steps (>= 1).
    c : float
        Biweight tuning constant in robust-sigma units (4.685: 95 % Gaussian
        efficiency).
    """
    alpha = check_float_range("alpha", alpha, 0.0, 1.0, lo_open=True, hi_open=True)
    iterations = check_positive_int("iterations", iterations, maximum=100)
    c = check_float_range("c", c, 0.0, np.inf, lo_open=True, hi_open=True)
    p, v, w0 = data.positions, data.vectors, data.weights
    w = w0.copy()
    for _ in range(iterations):
        A, b, Sinv, s, sw, status, m = _solve_weighted(p, v, w)
        r = np.sqrt((((v - (np.einsum("nij,nmj->nmi", A, p) + b[:, None, :])) ** 2).sum(-1)))
        r_masked = np.where(w0 > 0, r, np.nan)
        with np.errstate(all="ignore"):
            med = np.nanmedian(np.where((w0 > 0).any(1)[:, None], r_masked, 0.0), axis=1)
        rms = np.sqrt((w0 * (v**2).sum(-1)).sum(1) / np.maximum(w0.sum(1), 1e-300))
        sigma = np.maximum(1.4826 * med, NOISE_FLOOR * rms + 1e-300)
        u = np.minimum(r / (c * sigma[:, None]), 1.0)
        w_new = w0 * (1.0 - u**2) ** 2
        # Keep the plain fit where reweighting would leave too few cells.
        keep = (w_new > 0).sum(1) >= MIN_CELLS
        w = np.where(keep[:, None], w_new, w0)
    A, b, Sinv, s, sw, status, m = _solve_weighted(p, v, w)
    status = np.where((data.weights > 0).sum(1) < MIN_CELLS, STATUS_TOO_FEW_CELLS, status).astype(np.int8)
    return _finish("irls", data, w, A, b, Sinv, s, sw, status, m, alpha, {"iterations": iterations})
