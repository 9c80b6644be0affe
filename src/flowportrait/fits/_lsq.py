"""Direct affine least squares (METHOD 4, "(beyond)"): closed form for all windows at once."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy import special

from .._numeric import norm2
from .._validate import check_float_range, check_positive_int
from ._data import (
    COLLINEAR_RTOL,
    MIN_CELLS,
    STATUS_OK,
    STATUS_SINGULAR,
    STATUS_TOO_FEW_CELLS,
    FitResult,
    WindowData,
)
from ._ncells import inflation
from .interface import register

__all__ = ["fit_lsq", "fit_irls", "fit_lsq_stacked"]

#: Relative noise floor: residuals below ``NOISE_FLOOR * rms|v|`` count as exact.
NOISE_FLOOR = 1e-6


def _layout(data: WindowData):
    """Offsets (n, 2) and shared layout (M, 2) of the windows, or (offsets, None) if they differ."""
    if data.layout is not None and data.offsets is not None:
        return np.asarray(data.offsets, float), np.asarray(data.layout, float)
    p = data.positions
    o = p[:, 0, :]
    rel = p - o[:, None, :]
    if rel.shape[0] and np.array_equal(rel, np.broadcast_to(rel[:1], rel.shape)):
        return o, rel[0]
    return o, None


@lru_cache(maxsize=64)
def _monomials(m: int, layout_bytes: bytes):
    """Monomials ``(1, x, y, x^2, xy, y^2)`` (M, 6) and ``(x, y, 1)`` (3, M) of a shared layout."""
    L = np.frombuffer(layout_bytes, dtype=np.float64).reshape(m, 2)
    Lx, Ly = L[:, 0], L[:, 1]
    Q = np.stack([np.ones_like(Lx), Lx, Ly, Lx * Lx, Lx * Ly, Ly * Ly], axis=1)
    X = np.stack([Lx, Ly, np.ones_like(Lx)])
    Q.flags.writeable = False
    X.flags.writeable = False
    return Q, X


class _Moments:
    """Weighted first and second moments of every window, in window-local coordinates.

    ``q = p - o`` with ``o`` each window's first cell. With a shared cell
    layout every moment is one matrix product with the layout's monomials
    (both vector components stacked into one product); otherwise they are
    per-cell sums.
    """

    def __init__(self, data: WindowData, w: np.ndarray):
        self.o, self.L = _layout(data)
        vec = data.vectors
        u, v = vec[..., 0], vec[..., 1]
        self.u, self.v = u, v
        uu = u * u
        uu += v * v
        self.uu = uu  # |v|^2 per cell
        n, m = w.shape
        if self.L is not None:
            Q, self.X = _monomials(self.L.shape[0], self.L.tobytes())
            self.Mw = w @ Q
            wuv = np.empty((2, n, m))
            np.multiply(w, u, out=wuv[0])
            np.multiply(w, v, out=wuv[1])
            Muv = wuv.reshape(2 * n, m) @ Q[:, :3]
            self.Mu, self.Mv = Muv[:n], Muv[n:]
            self.q = None
        else:
            q = data.positions - self.o[:, None, :]
            qx, qy = q[..., 0], q[..., 1]
            wu, wv = w * u, w * v
            wx, wy = w * qx, w * qy
            self.Mw = np.stack([w.sum(1), wx.sum(1), wy.sum(1), (wx * qx).sum(1), (wx * qy).sum(1), (wy * qy).sum(1)], 1)
            self.Mu = np.stack([wu.sum(1), (wu * qx).sum(1), (wu * qy).sum(1)], 1)
            self.Mv = np.stack([wv.sum(1), (wv * qx).sum(1), (wv * qy).sum(1)], 1)
            self.q = q
            self.X = None
        self.vv = np.einsum("nm,nm->n", w, uu)

    def predict(self, G: np.ndarray, e: np.ndarray):
        """``G q + e`` at every cell: two (n, M) arrays."""
        n = G.shape[0]
        if self.L is not None:
            C = np.empty((2, n, 3))  # per component: the coefficients of x, y, 1
            C[:, :, :2] = np.swapaxes(G, 0, 1)
            C[:, :, 2] = e.T
            P = C.reshape(2 * n, 3) @ self.X  # X (3, M): x, y, 1
            return P[:n], P[n:]
        qx, qy = self.q[..., 0], self.q[..., 1]
        px = G[:, 0, 0, None] * qx + G[:, 0, 1, None] * qy + e[:, 0, None]
        py = G[:, 1, 0, None] * qx + G[:, 1, 1, None] * qy + e[:, 1, None]
        return px, py


def _solve(data: WindowData, w: np.ndarray):
    """Closed-form weighted LSQ of ``v ~ A p + b`` for every window."""
    M = _Moments(data, w)
    sol = _solve_moments(M, (w > 0).sum(1))
    sol.M = M
    return sol


def _solve_moments(M, m: np.ndarray):
    """The closed-form solution of every window from its moments ``M`` (``Mw, Mu, Mv, vv, o``) and cell counts ``m``."""
    sw = M.Mw[:, 0]
    safe = np.where(sw > 0, sw, 1.0)
    c = M.Mw[:, 1:3] / safe[:, None]
    vbar = np.empty((len(sw), 2))
    vbar[:, 0] = M.Mu[:, 0] / safe
    vbar[:, 1] = M.Mv[:, 0] / safe
    Sxx = M.Mw[:, 3] / safe - c[:, 0] ** 2
    Sxy = M.Mw[:, 4] / safe - c[:, 0] * c[:, 1]
    Syy = M.Mw[:, 5] / safe - c[:, 1] ** 2
    tr = Sxx + Syy
    s2 = np.where(tr > 0, tr / 2.0, 1.0)
    det_n = (Sxx * Syy - Sxy * Sxy) / (s2 * s2)
    status = np.full(len(sw), STATUS_OK, dtype=np.int8)
    status[m < MIN_CELLS] = STATUS_TOO_FEW_CELLS
    # det of the normalised spread = product of its eigenvalues, whose sum is 2.
    status[(status == STATUS_OK) & ~(det_n > COLLINEAR_RTOL)] = STATUS_SINGULAR
    good = status == STATUS_OK
    dsafe = np.where(good, det_n * s2 * s2, 1.0)
    # Sqq^-1 in pixel units and the cross moments Cvq = E[v q^T] - vbar c^T.
    Sinv = np.empty((len(sw), 2, 2))
    Sinv[:, 0, 0], Sinv[:, 0, 1], Sinv[:, 1, 0], Sinv[:, 1, 1] = Syy / dsafe, -Sxy / dsafe, -Sxy / dsafe, Sxx / dsafe
    Cvq = np.empty((len(sw), 2, 2))
    Cvq[:, 0, 0] = M.Mu[:, 1] / safe - vbar[:, 0] * c[:, 0]
    Cvq[:, 0, 1] = M.Mu[:, 2] / safe - vbar[:, 0] * c[:, 1]
    Cvq[:, 1, 0] = M.Mv[:, 1] / safe - vbar[:, 1] * c[:, 0]
    Cvq[:, 1, 1] = M.Mv[:, 2] / safe - vbar[:, 1] * c[:, 1]
    G = Cvq @ Sinv
    G[~good] = 0.0
    # Local model v = G (q - c) + vbar = G q + e; in pixels p = o + q.
    e = vbar - np.einsum("nij,nj->ni", G, c)
    A = G
    b = e - np.einsum("nij,nj->ni", G, M.o)
    b[~good] = np.where(sw[~good, None] > 0, vbar[~good], 0.0)
    # Residual sums without per-cell predictions: RSS_t = sum w |v - vbar|^2,
    # RSS_a = RSS_t - sw tr(G S G^T).
    rss_t = np.maximum(M.vv - sw * (vbar**2).sum(1), 0.0)
    S = np.empty((len(sw), 2, 2))
    S[:, 0, 0], S[:, 0, 1], S[:, 1, 0], S[:, 1, 1] = Sxx, Sxy, Sxy, Syy
    explained = sw * np.einsum("nij,njk,nik->n", G, S, G)
    rss_a = np.maximum(rss_t - explained, 0.0)
    return _Solution(None, A, b, G, e, Sinv, sw, m, status, rss_a, rss_t)


class _Stacked:
    """The moments of several groups of windows (each with its own cell count), stacked window by window."""

    def __init__(self, parts):
        for k in ("Mw", "Mu", "Mv", "vv", "o"):
            setattr(self, k, np.concatenate([getattr(p, k) if k != "o" else np.broadcast_to(p.o, (len(p.vv), 2))
                                             for p in parts]))


class _Solution:
    __slots__ = ("M", "A", "b", "G", "e", "Sinv", "sw", "m", "status", "rss_a", "rss_t")

    def __init__(self, M, A, b, G, e, Sinv, sw, m, status, rss_a, rss_t):
        self.M, self.A, self.b, self.G, self.e, self.Sinv = M, A, b, G, e, Sinv
        self.sw, self.m, self.status, self.rss_a, self.rss_t = sw, m, status, rss_a, rss_t


def _fit_quality(M: _Moments, w: np.ndarray, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """Eq. 4.27 ``C = 1 - sum w |sin(theta_obs - theta_pred)| / sum w``, from the local model.

    The observed orientation is that of the cell's vector (the data the fit
    used), so ``|sin| = |v x pred| / (|v| |pred|)`` needs no trigonometry.
    ``px, py``: the per-cell predictions (overwritten).
    """
    cross = M.u * py
    cross -= M.v * px
    np.abs(cross, out=cross)
    px *= px
    py *= py
    px += py
    px *= M.uu  # |v|^2 |pred|^2
    np.sqrt(px, out=px)
    np.divide(cross, px, out=cross, where=px > 0)  # where |v| |pred| = 0 the cross product is 0 too
    sw = w.sum(1)
    return 1.0 - np.einsum("nm,nm->n", w, cross) / np.where(sw > 0, sw, 1.0)


@lru_cache(maxsize=4096)
def _f_crit_one(alpha: float, df2: int) -> float:
    return float(special.fdtri(4, df2, 1.0 - alpha))  # F(4, df2) upper-alpha quantile


def _f_critical(alpha: float, df2: np.ndarray) -> np.ndarray:
    """Upper ``alpha`` quantiles of ``F(4, df2)`` (cached: windows share a few ``df2`` values)."""
    if df2.size <= 64:  # a few windows: the cached values one by one
        return np.array([_f_crit_one(alpha, v) for v in df2.tolist()]).reshape(df2.shape)
    values, inverse = np.unique(df2, return_inverse=True)
    return np.array([_f_crit_one(alpha, int(v)) for v in values])[inverse.reshape(df2.shape)]


def _finish(name, data, w, sol, alpha, extras, effective_cells=True):
    """The :class:`FitResult` of one group of windows from its solution."""
    return _finish_groups(name, [(data, w, sol.M)], sol, alpha, extras, effective_cells)


def _finish_groups(name, groups, sol, alpha, extras, effective_cells=True):
    """The :class:`FitResult` of the stacked windows of ``groups``, ``(data, w, moments)`` each.

    ``w``: the weights the solution used; C is measured with the data's own weights.
    """
    status, m, sw = sol.status, sol.m, sol.sw
    n = len(status)
    good = status == STATUS_OK
    safe_sw = np.where(sw > 0, sw, 1.0)
    rss_a, rss_t = sol.rss_a, sol.rss_t
    vv = groups[0][2].vv if len(groups) == 1 else np.concatenate([g[2].vv for g in groups])
    ms_v = vv / safe_sw
    # Weights are normalised to the number of cells so that they act as
    # counts in the F-test (binary weights: exactly the cell counts).
    scale_w = m / safe_sw
    rss_a_c, rss_t_c = rss_a * scale_w, rss_t * scale_w
    df2 = 2 * m - 6
    floor = (NOISE_FLOOR**2) * ms_v * np.maximum(m, 1)
    exact = rss_a_c <= floor
    denom = np.maximum(rss_a_c, floor) / np.maximum(df2, 1)
    denom = np.where(denom > 0, denom, np.finfo(float).tiny)  # windows without motion
    infl = np.ones(n)
    fit = np.empty(n)
    start = 0
    for data, w, M in groups:
        sl = slice(start, start + data.n_windows)
        start = sl.stop
        px, py = M.predict(sol.G[sl], sol.e[sl])
        # Spatially correlated errors: variance inflation f, M_eff = m / f cells.
        if effective_cells:
            g = good[sl]
            used = (w > 0) & g[:, None]
            res = np.empty((2,) + px.shape)  # the components' residuals, as a (n, M, 2) view
            np.subtract(M.u, px, out=res[0])
            np.subtract(M.v, py, out=res[1])
            infl[sl] = np.where(g & ~exact[sl], inflation(np.moveaxis(res, 0, -1), used, M.L), 1.0)
        fit[sl] = _fit_quality(M, data.weights, px, py)
    m_eff = m / infl
    df2_eff = np.maximum(np.floor(2 * m_eff - 6), 1).astype(np.int64)
    F = np.maximum(rss_t_c - rss_a_c, 0.0) / 4.0 / denom
    fcrit = _f_critical(alpha, df2_eff)
    uniform = good & (F / infl < fcrit)
    sigma2 = denom  # RSS over 2m scalar observations / (2m - 6): per-component variance
    cov = np.zeros((n, 4, 4))
    blk = (sigma2 * infl / np.maximum(m, 1))[:, None, None] * sol.Sinv
    cov[:, 0:2, 0:2] = blk
    cov[:, 2:4, 2:4] = blk
    cov[~good] = np.nan
    fit[~good] = np.nan
    residual = np.where(good, np.sqrt(rss_a / safe_sw), np.nan)
    extras = dict(extras, F=F, rss_affine=rss_a, rss_translation=rss_t, inflation=infl)
    return FitResult(
        method=name,
        A=sol.A,
        b=sol.b,
        fit=fit,
        status=status,
        signed=True,
        uniform=uniform,
        n_cells=m.astype(np.int64),
        residual=residual,
        cov=cov,
        extras=extras,
        n_effective=np.where(good, m_eff, np.nan),
    )


def fit_lsq_stacked(datas, *, alpha: float = 1e-3, effective_cells: bool = True) -> FitResult:
    """:func:`fit_lsq` of several groups of windows (any cell counts) in one pass, rows stacked in order.

    Row for row the numbers of separate :func:`fit_lsq` calls: every
    per-window step is elementwise, so one stack pays the steps' call
    overhead once (the streaming detector fits its windows and the whole
    frame together).
    """
    alpha = check_float_range("alpha", alpha, 0.0, 1.0, lo_open=True, hi_open=True)
    parts = [_Moments(d, d.weights) for d in datas]
    m = np.concatenate([(d.weights > 0).sum(1) for d in datas])
    sol = _solve_moments(parts[0] if len(parts) == 1 else _Stacked(parts), m)
    return _finish_groups("lsq", [(d, d.weights, p) for d, p in zip(datas, parts)], sol, alpha, {},
                          bool(effective_cells))


@register("lsq")
def fit_lsq(data: WindowData, *, rng=None, alpha: float = 1e-3, effective_cells: bool = True) -> FitResult:
    """Direct affine least squares ``v ~ A p + b``, closed form, all windows at once.

    Parameters
    ----------
    data : WindowData
        ``n`` windows of ``M`` cells; zero-weight cells are ignored.
    rng : ignored
        Accepted for the common registry signature.
    alpha : float
        Significance level of the uniform-vs-affine model selection.
    effective_cells : bool
        Estimate each window's effective number of independent cells from
        its residuals' spatial autocorrelation (:mod:`flowportrait.fits._ncells`)
        and use it in ``cov`` and the F-test (default). False treats the
        cells as independent (the tests are then overconfident on real flow)
        and skips the few passes over the residuals.

    Returns
    -------
    FitResult
        ``signed=True``; ``cov`` holds the covariance of ``A.ravel()``;
        ``n_effective`` the effective number of cells behind it.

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
    return fit_lsq_stacked([data], alpha=alpha, effective_cells=effective_cells)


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
    v, w0 = data.vectors, data.weights
    w = w0.copy()
    has = (w0 > 0).any(1)
    rms = np.sqrt((w0 * (v**2).sum(-1)).sum(1) / np.where(has, w0.sum(1), 1.0))
    for _ in range(iterations):
        sol = _solve(data, w)
        px, py = sol.M.predict(sol.G, sol.e)
        r = norm2(v[..., 0] - px, v[..., 1] - py)
        med = np.zeros(len(has))
        if has.any():
            med[has] = np.nanmedian(np.where(w0[has] > 0, r[has], np.nan), axis=1)
        sigma = np.maximum(1.4826 * med, NOISE_FLOOR * rms + 1e-300)
        u = np.minimum(r / (c * sigma[:, None]), 1.0)
        w_new = w0 * (1.0 - u**2) ** 2
        # Keep the plain fit where reweighting would leave too few cells.
        keep = (w_new > 0).sum(1) >= MIN_CELLS
        w = np.where(keep[:, None], w_new, w0)
    sol = _solve(data, w)
    sol.status = np.where((w0 > 0).sum(1) < MIN_CELLS, STATUS_TOO_FEW_CELLS, sol.status).astype(np.int8)
    return _finish("irls", data, w, sol, alpha, {"iterations": iterations})
