"""Direct affine least squares (METHOD 4, "(beyond)"): closed form for all windows at once."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy import special

from .._numeric import by_identity, einsum, norm2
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
from .. import _jit
from .._jit import njit
from ._ncells import (N_LAG_STATS, _lag_weights_padded, _lag_window, _residual_statistics, grid_of, grid_positions,
                      inflation_from_groups, lag_statistics)
from .interface import register

__all__ = ["fit_lsq", "fit_irls", "fit_lsq_stacked"]

#: Relative noise floor: residuals below ``NOISE_FLOOR * rms|v|`` count as exact.
NOISE_FLOOR = 1e-6

_TINY = np.finfo(float).tiny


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


@by_identity
def _layout_monomials(L: np.ndarray):
    """:func:`_monomials` of the layout ``L`` (M, 2) (cached per fixed layout array)."""
    return _monomials(L.shape[0], np.ascontiguousarray(L, dtype=np.float64).tobytes())


class _Moments:
    """Weighted first and second moments of every window, in window-local coordinates.

    ``q = p - o`` with ``o`` each window's first cell. With a shared cell
    layout every moment is one matrix product with the layout's monomials
    (both vector components stacked into one product); otherwise they are
    per-cell sums.
    """

    def __init__(self, data: WindowData, w: np.ndarray):
        self.o, self.L = _layout(data)
        # the components contiguous (one copy): the passes over the cells below then run on plain arrays
        u, v = np.moveaxis(data.vectors, -1, 0).copy()
        self.u, self.v = u, v
        uu = u * u
        uu += v * v
        self.uu = uu  # |v|^2 per cell
        n, m = w.shape
        if self.L is not None:
            Q, self.X = _layout_monomials(self.L)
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
        self.vv = einsum("nm,nm->n", w, uu)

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
    n = len(sw)
    safe = np.where(sw > 0, sw, 1.0)
    per = safe[:, None]
    c = M.Mw[:, 1:3] / per
    W = M.Mw[:, 3:6] / per  # E[x^2], E[xy], E[y^2]
    Un, Vn = M.Mu / per, M.Mv / per  # E[u], E[u x], E[u y] and the same of v
    vbar = np.empty((n, 2))
    vbar[:, 0] = Un[:, 0]
    vbar[:, 1] = Vn[:, 0]
    # the spread S of the positions, written where the residual sums read it
    S = np.empty((n, 2, 2))
    Sxx = np.subtract(W[:, 0], c[:, 0] ** 2, out=S[:, 0, 0])
    Sxy = np.subtract(W[:, 1], c[:, 0] * c[:, 1], out=S[:, 0, 1])
    Syy = np.subtract(W[:, 2], c[:, 1] ** 2, out=S[:, 1, 1])
    S[:, 1, 0] = Sxy
    tr = Sxx + Syy
    s2 = np.where(tr > 0, tr / 2.0, 1.0)
    det_n = (Sxx * Syy - Sxy * Sxy) / (s2 * s2)
    # det of the normalised spread = product of its eigenvalues, whose sum is 2.
    status = np.where(m < MIN_CELLS, STATUS_TOO_FEW_CELLS,
                      np.where(det_n > COLLINEAR_RTOL, STATUS_OK, STATUS_SINGULAR)).astype(np.int8)
    good = status == STATUS_OK
    bad = ~good
    dsafe = np.where(good, det_n * s2 * s2, 1.0)
    # Sqq^-1 in pixel units and the cross moments Cvq = E[v q^T] - vbar c^T.
    Sinv = np.empty((n, 2, 2))
    np.divide(Syy, dsafe, out=Sinv[:, 0, 0])
    np.divide(Sxx, dsafe, out=Sinv[:, 1, 1])
    np.divide(-Sxy, dsafe, out=Sinv[:, 0, 1])
    Sinv[:, 1, 0] = Sinv[:, 0, 1]
    Cvq = np.empty((n, 2, 2))
    np.subtract(Un[:, 1:3], vbar[:, 0, None] * c, out=Cvq[:, 0])
    np.subtract(Vn[:, 1:3], vbar[:, 1, None] * c, out=Cvq[:, 1])
    G = Cvq @ Sinv
    G[bad] = 0.0
    # Local model v = G (q - c) + vbar = G q + e; in pixels p = o + q.
    e = vbar - einsum("nij,nj->ni", G, c)
    A = G
    b = e - einsum("nij,nj->ni", G, M.o)
    np.copyto(b, np.where(sw[:, None] > 0, vbar, 0.0), where=bad[:, None])
    # Residual sums without per-cell predictions: RSS_t = sum w |v - vbar|^2,
    # RSS_a = RSS_t - sw tr(G S G^T).
    rss_t = np.maximum(M.vv - sw * np.add.reduce(vbar**2, 1), 0.0)
    explained = sw * einsum("nij,njk,nik->n", G, S, G)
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
    sw = np.add.reduce(w, 1)
    return 1.0 - einsum("nm,nm->n", w, cross) / np.where(sw > 0, sw, 1.0)


@lru_cache(maxsize=4096)
def _f_crit_one(alpha: float, df2: int) -> float:
    return float(special.fdtri(4, df2, 1.0 - alpha))  # F(4, df2) upper-alpha quantile


def _f_critical(alpha: float, df2: np.ndarray, top: int) -> np.ndarray:
    """Upper ``alpha`` quantiles of ``F(4, df2)`` for integer ``df2`` in ``1 .. top`` (a cached table)."""
    top = max(int(np.maximum.reduce(df2)) if df2.size else 1, int(top), 1)
    return _f_table(alpha, top)[df2 - 1]


@lru_cache(maxsize=256)
def _f_table(alpha: float, top: int) -> np.ndarray:
    """:func:`_f_crit_one` of ``df2 = 1 .. top`` (index ``df2 - 1``)."""
    out = np.array([_f_crit_one(alpha, k) for k in range(1, top + 1)])
    out.flags.writeable = False
    return out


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
    denom = np.where(denom > 0, denom, _TINY)  # windows without motion
    fit = np.empty(n)
    stats, grids, covered = [], [], 0  # the lag statistics of the groups on a grid, their grids
    start = 0
    for data, w, M in groups:
        sl = slice(start, start + data.n_windows)
        start = sl.stop
        px, py = M.predict(sol.G[sl], sol.e[sl])
        # Spatially correlated errors: variance inflation f, M_eff = m / f cells.
        grid = grid_of(M.L) if effective_cells and data.n_windows else None
        if grid is not None:
            used = (w > 0) & good[sl][:, None]
            if _jit.use():
                res = np.empty(px.shape + (2,))
                np.subtract(M.u, px, out=res[..., 0])
                np.subtract(M.v, py, out=res[..., 1])
                stats.append(lag_statistics(res, used, grid))
            else:
                stats.append(_residual_statistics(M.u, px, M.v, py, used, grid))
            grids.append((sl, grid[0], grid[1]))
            covered += data.n_windows
        fit[sl] = _fit_quality(M, data.weights, px, py)
    infl = np.ones(n)
    if stats:  # one pass of the inflation's steps over the groups' rows (the radial sums per group)
        f = inflation_from_groups(stats[0] if len(stats) == 1 else np.concatenate(stats),
                                  [(sl.stop - sl.start, R, C) for sl, R, C in grids])
        if covered == n:  # every row, in order
            infl = np.where(good & ~exact, f, 1.0)
        else:
            start = 0
            for sl, _, _ in grids:
                k = sl.stop - sl.start
                infl[sl] = np.where(good[sl] & ~exact[sl], f[start:start + k], 1.0)
                start += k
    m_eff = m / infl
    df2_eff = np.maximum(np.floor(2 * m_eff - 6), 1).astype(np.int64)
    F = np.maximum(rss_t_c - rss_a_c, 0.0) / 4.0 / denom
    fcrit = _f_critical(alpha, df2_eff, 2 * max(g[0].n_cells for g in groups))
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


# --------------------------------------------------------------------------- compiled path
#
# The same numbers as ``_Moments`` -> ``_solve_moments`` -> ``_finish_groups``
# (up to the order of summation), window by window in two passes over the
# cells: the moments, then the predictions (fit quality, residual lag sums).


@njit
def _lsq_kernel(vec, w, wd, Lx, Ly, o, pos, ident, lw, C, rmax, infl_on, min_cells, collinear, floor2,
                min_eff, A, b, cov, Sinv, status, m_out, fl):  # pragma: no cover - compiled
    """Direct LSQ of every window of a shared layout; ``fl`` (n, 8): fit, residual, F, rss_a, rss_t, f, m_eff, df2_eff."""
    n, m = w.shape
    res = np.zeros((2, m + 2 * C))  # zero-padded: see _lag_window
    mk = np.zeros(m + 2 * C)
    buf = np.zeros((2, m + 2 * C))
    mb = np.zeros(m + 2 * C)
    lag = np.empty(10)
    ub = np.empty(m)
    vb = np.empty(m)
    for i in range(n):
        for j in range(m):  # the components apart: the loops below vectorise
            ub[j] = vec[i, j, 0]
            vb[j] = vec[i, j, 1]
        # moments in window-local coordinates
        s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = s8 = s9 = s10 = s11 = vv = 0.0
        cnt = 0.0
        for j in range(m):
            wj = w[i, j]
            x = Lx[j]
            y = Ly[j]
            u = ub[j]
            v = vb[j]
            s0 += wj
            s1 += wj * x
            s2 += wj * y
            s3 += wj * (x * x)
            s4 += wj * (x * y)
            s5 += wj * (y * y)
            s6 += wj * u
            s7 += wj * u * x
            s8 += wj * u * y
            s9 += wj * v
            s10 += wj * v * x
            s11 += wj * v * y
            vv += wj * (u * u + v * v)
            cnt += 1.0 if wj > 0 else 0.0
        sw = s0
        safe = sw if sw > 0 else 1.0
        cx = s1 / safe
        cy = s2 / safe
        vb0 = s6 / safe
        vb1 = s9 / safe
        sxx = s3 / safe - cx * cx
        sxy = s4 / safe - cx * cy
        syy = s5 / safe - cy * cy
        tr = sxx + syy
        sn = tr / 2.0 if tr > 0 else 1.0
        det_n = (sxx * syy - sxy * sxy) / (sn * sn)
        st = 0
        if cnt < min_cells:
            st = 1
        elif not det_n > collinear:
            st = 2
        good = st == 0
        status[i] = st
        m_out[i] = int(cnt)
        dsafe = det_n * sn * sn if good else 1.0
        i00 = syy / dsafe
        i01 = -sxy / dsafe
        i11 = sxx / dsafe
        Sinv[i, 0, 0] = i00
        Sinv[i, 0, 1] = i01
        Sinv[i, 1, 0] = i01
        Sinv[i, 1, 1] = i11
        c00 = s7 / safe - vb0 * cx
        c01 = s8 / safe - vb0 * cy
        c10 = s10 / safe - vb1 * cx
        c11 = s11 / safe - vb1 * cy
        if good:
            g00 = c00 * i00 + c01 * i01
            g01 = c00 * i01 + c01 * i11
            g10 = c10 * i00 + c11 * i01
            g11 = c10 * i01 + c11 * i11
        else:
            g00 = g01 = g10 = g11 = 0.0
        e0 = vb0 - (g00 * cx + g01 * cy)
        e1 = vb1 - (g10 * cx + g11 * cy)
        A[i, 0, 0] = g00
        A[i, 0, 1] = g01
        A[i, 1, 0] = g10
        A[i, 1, 1] = g11
        if good:
            b[i, 0] = e0 - (g00 * o[i, 0] + g01 * o[i, 1])
            b[i, 1] = e1 - (g10 * o[i, 0] + g11 * o[i, 1])
        else:
            b[i, 0] = vb0 if sw > 0 else 0.0
            b[i, 1] = vb1 if sw > 0 else 0.0
        rss_t = max(vv - sw * (vb0 * vb0 + vb1 * vb1), 0.0)
        explained = sw * (g00 * (sxx * g00 + sxy * g01) + g01 * (sxy * g00 + syy * g01)
                          + g10 * (sxx * g10 + sxy * g11) + g11 * (sxy * g10 + syy * g11))
        rss_a = max(rss_t - explained, 0.0)
        # significance and the effective number of cells
        mf = cnt
        ms_v = vv / safe
        scale_w = mf / safe
        rss_a_c = rss_a * scale_w
        rss_t_c = rss_t * scale_w
        df2 = 2.0 * cnt - 6.0
        floor = floor2 * ms_v * max(mf, 1.0)
        exact = rss_a_c <= floor
        denom = max(rss_a_c, floor) / max(df2, 1.0)
        if not denom > 0:
            denom = 2.2250738585072014e-308  # windows without motion
        todo = good and infl_on and not exact
        acc = 0.0
        swd = 0.0
        for j in range(m):
            x = Lx[j]
            y = Ly[j]
            px = g00 * x + g01 * y + e0
            py = g10 * x + g11 * y + e1
            u = ub[j]
            v = vb[j]
            cr = abs(u * py - v * px)
            den = np.sqrt((px * px + py * py) * (u * u + v * v))
            wj = wd[i, j]
            swd += wj
            acc += wj * (cr / den) if den > 0 else 0.0
            use = 1.0 if w[i, j] > 0 else 0.0
            mk[j] = use
            res[0, j] = (u - px) * use
            res[1, j] = (v - py) * use
        f = 1.0
        if todo:
            if ident:
                _lag_window(res, mk, lw, m, C, cnt == m, lag)
            else:
                for t in range(m):
                    j = pos[t]
                    mb[t] = mk[j]
                    buf[0, t] = res[0, j]
                    buf[1, t] = res[1, j]
                _lag_window(buf, mb, lw, m, C, cnt == m, lag)
            f = _inflation_one(lag, rmax, min_eff)
        m_eff = mf / f
        fl[i, 0] = 1.0 - acc / (swd if swd > 0 else 1.0) if good else np.nan
        fl[i, 1] = np.sqrt(rss_a / safe) if good else np.nan
        fl[i, 2] = max(rss_t_c - rss_a_c, 0.0) / 4.0 / denom
        fl[i, 3] = rss_a
        fl[i, 4] = rss_t
        fl[i, 5] = f
        fl[i, 6] = m_eff if good else np.nan
        fl[i, 7] = max(np.floor(2 * m_eff - 6), 1.0)
        # cov = sigma^2 f / m Sinv on the blocks of A's two rows
        for r in range(4):
            for c in range(4):
                cov[i, r, c] = 0.0 if good else np.nan
        if good:
            k = denom * f / max(mf, 1.0)
            for r0 in (0, 2):
                cov[i, r0, r0] = k * i00
                cov[i, r0, r0 + 1] = k * i01
                cov[i, r0 + 1, r0] = k * i01
                cov[i, r0 + 1, r0 + 1] = k * i11


@njit
def _inflation_one(S, rmax, min_eff):  # pragma: no cover - compiled
    """:func:`flowportrait.fits._ncells.inflation_from_statistics` of one window."""
    g0 = S[0]
    cnt0 = S[1]
    if not g0 > 0:
        return 1.0
    gam0 = g0 / max(cnt0, 1.0)
    rh = np.empty(2)
    for h in range(2):
        o = 2 + 4 * h
        cc = S[o + 1]
        cr = S[o + 3]
        a = S[o] / cc if cc > 0 else 0.0
        z = S[o + 2] / cr if cr > 0 else 0.0
        rh[h] = (a + z) / (2.0 * gam0)
    r1, r2 = rh[0], rh[1]
    f = 1.0
    if r1 > 0:
        r1 = min(max(r1, 1e-12), 1.0 - 1e-9)
        r2 = min(max(r2, 1e-300), r1)
        l1 = np.log(r1)
        kappa = min(max(np.log2(np.log(r2) / l1), 1.0), 2.0)
        tot = 0.0
        for r in range(1, rmax + 1):
            tot += 2.0 * np.pi * r * np.exp(l1 * float(r) ** kappa)
        f = 1.0 + tot
    cap = max(cnt0 / min_eff, 1.0)
    return min(max(f, 1.0), cap)


@lru_cache(maxsize=64)
def _layout_columns(m: int, layout_bytes: bytes):
    """The x and y columns (M,) of a shared layout, contiguous (for the kernel)."""
    L = np.frombuffer(layout_bytes, dtype=np.float64).reshape(m, 2)
    x, y = np.ascontiguousarray(L[:, 0]), np.ascontiguousarray(L[:, 1])
    x.flags.writeable = False
    y.flags.writeable = False
    return x, y


def _lsq_compiled(data: WindowData, effective_cells: bool):
    """The per-window arrays of :func:`fit_lsq` of one shared-layout group, by :func:`_lsq_kernel`."""
    from ._ncells import MIN_EFFECTIVE_CELLS, _radial_rmax

    o, L = _layout(data)
    n, m = data.weights.shape
    g = grid_of(L) if n else None
    if g is None:
        C, rmax, infl_on = 1, 1, False
        pos = np.arange(m, dtype=np.int64)
        lw = np.zeros((2, m))
    else:
        R, C, flat = g
        rmax, infl_on = _radial_rmax(R, C), bool(effective_cells)
        pos = grid_positions(flat)
        lw = _lag_weights_padded(R, C)
    ident = _identity(pos)
    Lx, Ly = _layout_columns(m, np.ascontiguousarray(L, dtype=np.float64).tobytes())
    if o.shape != (n, 2) or not o.flags.c_contiguous:
        o = np.ascontiguousarray(np.broadcast_to(o, (n, 2)), dtype=np.float64)
    w = np.ascontiguousarray(data.weights, dtype=np.float64)
    A, b, cov, Sinv = np.empty((n, 2, 2)), np.empty((n, 2)), np.empty((n, 4, 4)), np.empty((n, 2, 2))
    status, cnt, fl = np.empty(n, dtype=np.int8), np.empty(n, dtype=np.int64), np.empty((n, 8))
    _lsq_kernel(np.ascontiguousarray(data.vectors, dtype=np.float64), w, w, Lx, Ly,
                o, pos, ident, lw, C, rmax,
                infl_on, MIN_CELLS, COLLINEAR_RTOL, NOISE_FLOOR**2, MIN_EFFECTIVE_CELLS,
                A, b, cov, Sinv, status, cnt, fl)
    return A, b, cov, status, cnt, fl


_IDENTITY: dict = {}


def _identity(pos: np.ndarray) -> bool:
    """Whether the (cached, read-only) grid order ``pos`` is the identity."""
    hit = _IDENTITY.get(id(pos))
    if hit is None or hit[0] is not pos:
        if len(_IDENTITY) >= 128:
            _IDENTITY.clear()
        hit = _IDENTITY[id(pos)] = (pos, bool(np.array_equal(pos, np.arange(pos.size))))
    return hit[1]


def _fit_lsq_compiled(datas, alpha: float, effective_cells: bool) -> FitResult:
    parts = [_lsq_compiled(d, effective_cells) for d in datas]
    A, b, cov, status, m, fl = (np.concatenate(x) for x in zip(*parts)) if len(parts) > 1 else parts[0]
    fcrit = _f_critical(alpha, fl[:, 7].astype(np.int64), 2 * max(d.n_cells for d in datas))
    F, infl = fl[:, 2], fl[:, 5]
    good = status == STATUS_OK
    return FitResult(
        method="lsq", A=A, b=b, fit=fl[:, 0], status=status, signed=True,
        uniform=good & (F / infl < fcrit), n_cells=m, residual=fl[:, 1], cov=cov,
        extras=dict(F=F, rss_affine=fl[:, 3], rss_translation=fl[:, 4], inflation=infl),
        n_effective=fl[:, 6],
    )


def fit_lsq_stacked(datas, *, alpha: float = 1e-3, effective_cells: bool = True) -> FitResult:
    """:func:`fit_lsq` of several groups of windows (any cell counts) in one pass, rows stacked in order.

    Row for row the numbers of separate :func:`fit_lsq` calls: every
    per-window step is elementwise, so one stack pays the steps' call
    overhead once (the streaming detector fits its windows and the whole
    frame together).
    """
    if not (type(alpha) is float and 0.0 < alpha < 1.0):  # (the usual float in range needs no more checks)
        alpha = check_float_range("alpha", alpha, 0.0, 1.0, lo_open=True, hi_open=True)
    if _jit.use() and all(_layout(d)[1] is not None for d in datas):
        return _fit_lsq_compiled(datas, alpha, bool(effective_cells))
    parts = [_Moments(d, d.weights) for d in datas]
    m = np.concatenate([np.add.reduce(d.weights > 0, 1) for d in datas])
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
