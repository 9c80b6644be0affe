"""The effective number of independent cells of a window, from its residuals' autocorrelation.

The significance tests of the fits and of the classifier treat the cells of a
window as independent observations. Real flow is not like that: every flow
method averages over a neighbourhood (Farneback's polynomial expansion and
averaging window, DIS's patches and variational smoothing), so neighbouring
cells carry nearly the same error and ``M`` cells hold the information of far
fewer. For a least-squares estimate ``beta = (X^T X)^-1 X^T v`` with errors of
covariance ``sigma^2 R`` (``R`` the correlation between cells)::

    Var(beta) = sigma^2 (X^T X)^-1 X^T R X (X^T X)^-1
              ~ sigma^2 (X^T X)^-1 * f,   f = sum_h rho(h)

for regressors that vary slowly compared with the correlation length (the
affine regressors ``1, x, y`` do), with ``rho(h)`` the error autocorrelation
at lag ``h`` in cells (``rho(0) = 1``). So the covariance of an estimate is the
independent-cell one multiplied by the *variance inflation* ``f``, and the
window holds ``M_eff = M / f`` independent cells: the number that belongs in
the degrees of freedom of the F-tests and in the standard errors.

``f`` is estimated from the fit's own residuals on the window's cell grid,
in a few passes: the correlations at lags 1 and 2 along rows and columns
(both residual components, rows and columns pooled: an isotropic
correlation), through which a stretched exponential
``rho(r) = exp(-a r^kappa)`` is passed (``kappa = log2(ln rho(2) / ln rho(1))``
clipped to ``[1, 2]``: exponential to Gaussian, the shapes of the flow
methods' smoothing), summed over the rings of lag length ``r = 1 ..
min(R, C) / 2`` (``2 pi r`` lags each)::

    f = 1 + sum_r 2 pi r rho(r)

For independent errors ``rho(1) ~ 0`` and ``f = 1``; for errors smoothed by a
Gaussian of width ``s`` (correlation ``exp(-r^2 / 4 s^2)``) ``f ~ 4 pi s^2``.
On Farneback and DIS flow of real textures the estimate is conservative:
about 1.5-2 times the inflation of the errors of ``A`` measured against the
truth (80-130 on a 64 x 64 px window). Windows whose cells do not lie on one
regular grid get ``f = 1``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .. import _jit
from .._jit import njit
from .._numeric import by_identity, einsum

__all__ = ["grid_of", "inflation", "MIN_EFFECTIVE_CELLS"]

#: ``M_eff`` is never taken below this (the F-tests need ``2 M_eff > 6``).
MIN_EFFECTIVE_CELLS = 7.0


@lru_cache(maxsize=64)
def _grid(m: int, layout_bytes: bytes):
    L = np.frombuffer(layout_bytes, dtype=np.float64).reshape(m, 2)
    xs = np.unique(L[:, 0])
    ys = np.unique(L[:, 1])
    C, R = xs.size, ys.size
    if R * C != m or R < 3 or C < 3:
        return None
    dx, dy = np.diff(xs), np.diff(ys)
    if not (np.allclose(dx, dx[0], rtol=1e-9, atol=0) and np.allclose(dy, dy[0], rtol=1e-9, atol=0)):
        return None
    col = np.rint((L[:, 0] - xs[0]) / dx[0]).astype(np.int64)
    row = np.rint((L[:, 1] - ys[0]) / dy[0]).astype(np.int64)
    flat = row * C + col
    if np.unique(flat).size != m:
        return None
    flat.flags.writeable = False
    return R, C, flat


_ORDERS: dict = {}


def _order(flat: np.ndarray):
    """The permutation putting the cells in row-major grid order; None when they already are (cached per grid)."""
    key = id(flat)
    hit = _ORDERS.get(key)
    if hit is None or hit[0] is not flat:
        order = None if np.array_equal(flat, np.arange(flat.size)) else np.argsort(flat)
        if len(_ORDERS) >= 128:  # bounded: the grids come from a bounded cache too
            _ORDERS.clear()
        hit = _ORDERS[key] = (flat, order)
    return hit[1]


def grid_of(layout: np.ndarray | None):
    """``(R, C, flat_index)`` when the shared layout is a regular grid, else None."""
    if layout is None:
        return None
    return _grid_of(layout)


@by_identity
def _grid_of(layout):
    L = np.ascontiguousarray(layout, dtype=np.float64)
    return _grid(L.shape[0], L.tobytes())


@lru_cache(maxsize=16)
def _rings(rmax: int) -> tuple[np.ndarray, np.ndarray]:
    """``(r, 2 pi r)`` of the lag lengths ``r = 1 .. rmax``, (1, rmax) each (read-only)."""
    r = np.arange(1, rmax + 1, dtype=np.float64)[None, :]
    two_pi_r = 2.0 * np.pi * r
    r.flags.writeable = False
    two_pi_r.flags.writeable = False
    return r, two_pi_r


def _radial_sum(r1: np.ndarray, r2: np.ndarray, rmax: int) -> np.ndarray:
    """``1 + sum_{r=1}^{rmax} 2 pi r rho(r)`` for ``rho(r) = exp(-a r^kappa)`` through ``rho(1) = r1, rho(2) = r2``.

    ``kappa = log2(ln r2 / ln r1)`` clipped to ``[1, 2]`` (exponential to
    Gaussian); the ring of lag length ``r`` holds about ``2 pi r`` lags. 1
    where ``r1 <= 0``.
    """
    pos = r1 > 0
    # (np.minimum / np.maximum: np.clip's values without its Python-level dispatch)
    r1 = np.minimum(np.maximum(r1, 1e-12), 1.0 - 1e-9)
    r2 = np.minimum(np.maximum(r2, 1e-300), r1)
    l1 = np.log(r1)
    kappa = np.log2(np.log(r2) / l1)
    np.minimum(np.maximum(kappa, 1.0, out=kappa), 2.0, out=kappa)
    r, two_pi_r = _rings(rmax)
    terms = two_pi_r * np.exp(l1[:, None] * r ** kappa[:, None])
    return np.where(pos, 1.0 + terms.sum(1), 1.0)


@lru_cache(maxsize=64)
def _lag_weights(R: int, C: int, h: int) -> np.ndarray:
    """Over the flat (row-major) cell pairs ``(i, i + h)`` of an ``R x C`` grid: 1 where both lie in one row."""
    ok = (np.arange(R * C - h) % C) < C - h
    out = ok.astype(np.float64)
    out.flags.writeable = False
    return out


def _lag_sums(E: np.ndarray, C: int, h: int) -> tuple[np.ndarray, np.ndarray]:
    """Sums of the lag-``h`` products of (k, n, R C) row-major ``E`` along columns and along rows, (k, n) each.

    A lag along the rows is a shift of ``h C`` of the flat index; a lag along
    the columns a shift of ``h`` that drops the pairs wrapping into the next row.
    """
    k, n, m = E.shape
    col = (E[:, :, h:] * E[:, :, :-h]).reshape(k * n, m - h) @ _lag_weights(m // C, C, h)
    s = h * C
    row = einsum("knm,knm->kn", E[:, :, s:], E[:, :, :-s])
    return col.reshape(k, n), row


#: Columns of the lag statistics of :func:`lag_statistics`.
N_LAG_STATS = 10


@lru_cache(maxsize=64)
def _lag_weights_padded(R: int, C: int) -> np.ndarray:
    """(2, R C): :func:`_lag_weights` of the lags 1 and 2, zero-padded to the grid's length (for the kernels)."""
    out = np.zeros((2, R * C))
    out[0, :-1] = _lag_weights(R, C, 1)
    out[1, :-2] = _lag_weights(R, C, 2)
    out.flags.writeable = False
    return out


@njit
def _lag_window(buf, mb, lw, m, C, full, out):  # pragma: no cover - compiled
    """Lag statistics of one window's grid-ordered residuals into ``out`` (:data:`N_LAG_STATS`).

    ``buf`` (k, >= M + 2 C) and ``mb`` (>= M + 2 C): the residuals and the
    mask in row-major grid order, zero beyond the first ``M`` entries (the lag
    products that run off the grid are then exact zeros); ``lw`` (2, M): the
    lags 1 and 2 along the columns (:func:`_lag_weights_padded`). ``full``:
    every cell used (the pair counts are then those of the grid).
    """
    k = buf.shape[0]
    lw1 = lw[0]
    lw2 = lw[1]
    sq = col1 = col2 = row1 = row2 = 0.0
    for c in range(k):
        # shifted views indexed by the loop counter: no negative-index checks, the loops vectorise
        e = buf[c]
        e1, e2, r1, r2 = e[1:], e[2:], e[C:], e[2 * C:]
        for t in range(m):
            et = e[t]
            sq += et * et
            col1 += et * e1[t] * lw1[t]
            col2 += et * e2[t] * lw2[t]
            row1 += et * r1[t]
            row2 += et * r2[t]
    cnt = cc1 = cc2 = cr1 = cr2 = 0.0
    if full:
        R = m // C
        cnt, cc1, cc2, cr1, cr2 = float(m), float(R * (C - 1)), float(R * (C - 2)), float((R - 1) * C), float((R - 2) * C)
    b1, b2, q1, q2 = mb[1:], mb[2:], mb[C:], mb[2 * C:]
    for t in range(0 if full else m):
        mt = mb[t]
        cnt += mt
        cc1 += mt * b1[t] * lw1[t]
        cc2 += mt * b2[t] * lw2[t]
        cr1 += mt * q1[t]
        cr2 += mt * q2[t]
    out[0] = sq
    out[1] = cnt
    out[2] = col1
    out[3] = cc1
    out[4] = row1
    out[5] = cr1
    out[6] = col2
    out[7] = cc2
    out[8] = row2
    out[9] = cr2


@njit
def _lag_kernel(res, mask, pos, lw, C, out):  # pragma: no cover - compiled
    n, m, k = res.shape
    buf = np.zeros((k, m + 2 * C))
    mb = np.zeros(m + 2 * C)
    for i in range(n):
        full = True
        for t in range(m):
            j = pos[t]
            if mask[i, j]:
                mb[t] = 1.0
                for c in range(k):
                    buf[c, t] = res[i, j, c]
            else:
                full = False
                mb[t] = 0.0
                for c in range(k):
                    buf[c, t] = 0.0
        _lag_window(buf, mb, lw, m, C, full, out[i])


_POSITIONS: dict = {}


def grid_positions(flat: np.ndarray) -> np.ndarray:
    """The cell index at each row-major grid position (int64, cached per grid)."""
    key = id(flat)
    hit = _POSITIONS.get(key)
    if hit is None or hit[0] is not flat:
        order = _order(flat)
        pos = np.arange(flat.size, dtype=np.int64) if order is None else order.astype(np.int64)
        pos.flags.writeable = False
        if len(_POSITIONS) >= 128:
            _POSITIONS.clear()
        hit = _POSITIONS[key] = (flat, pos)
    return hit[1]


def lag_statistics(residual: np.ndarray, mask: np.ndarray, grid) -> np.ndarray:
    """(n, :data:`N_LAG_STATS`) sums behind the inflation of residuals ``residual`` (n, M, k) on ``grid``.

    Columns: the sum of squares and the count of the used cells, then for the
    lags 1 and 2 the sums of the lag products along columns and their pair
    count, along rows and their pair count (the components pooled; cells off
    ``mask`` count as zero residuals and are not counted).
    """
    R, C, flat = grid
    n, m = mask.shape
    if _jit.use():
        out = np.empty((n, N_LAG_STATS))
        _lag_kernel(np.ascontiguousarray(residual, dtype=np.float64), np.ascontiguousarray(mask, dtype=np.bool_),
                    grid_positions(flat), _lag_weights_padded(R, C), C, out)
        return out
    return _lag_statistics_planes(np.moveaxis(residual, -1, 0), mask, grid)


def _lag_statistics_planes(planes: np.ndarray, mask: np.ndarray, grid) -> np.ndarray:
    """:func:`lag_statistics` of residuals given as (k, n, M) planes (each component's residuals), numpy path."""
    R, C, flat = grid
    k, n, m = planes.shape
    full = bool(mask.all())
    order = _order(flat)
    if full and order is None:
        E = np.ascontiguousarray(planes, dtype=np.float64)
    else:
        # each component's residuals contiguous, in grid order (_lag_sums_of zeroes them off the mask)
        if order is not None:
            planes, mask = planes[:, :, order], mask[:, order]
        E = np.empty((k + (not full), n, m))
        E[:k] = planes
    return _lag_sums_of(E, k, mask, full, R, C)


def _residual_statistics(u, px, v, py, mask: np.ndarray, grid) -> np.ndarray:
    """:func:`lag_statistics` of the residuals ``u - px``, ``v - py`` (n, M) each: the two components
    subtracted straight into the stack the lag sums read (the numbers of :func:`_lag_statistics_planes`)."""
    R, C, flat = grid
    n, m = mask.shape
    full = bool(np.logical_and.reduce(mask, None))
    if _order(flat) is not None:  # cells not in grid order: the general path
        res = np.empty((2, n, m))
        np.subtract(u, px, out=res[0])
        np.subtract(v, py, out=res[1])
        return _lag_statistics_planes(res, mask, grid)
    E = np.empty((2 + (not full), n, m))
    np.subtract(u, px, out=E[0])
    np.subtract(v, py, out=E[1])
    return _lag_sums_of(E, 2, mask, full, R, C)


def _lag_sums_of(E: np.ndarray, k: int, mask: np.ndarray, full: bool, R: int, C: int) -> np.ndarray:
    """The :func:`lag_statistics` columns of the stack ``E``: its ``k`` components in grid order, then,
    unless ``full`` (every cell on the mask), a row that takes the cell ``mask`` (the components are zeroed
    off it here: the mask rides along as one more component, whose lag sums are the pair counts)."""
    if not full:
        np.copyto(E[:k], 0.0, where=~mask)
        E[k] = mask
    n, m = E.shape[1:]
    out = np.empty((n, N_LAG_STATS))
    sq = einsum("knm,knm->kn", E, E)
    np.add.reduce(sq[:k], 0, out=out[:, 0])
    out[:, 1] = float(m) if full else sq[k]
    for h in (1, 2):
        col, row = _lag_sums(E, C, h)
        o = 2 + 4 * (h - 1)
        np.add.reduce(col[:k], 0, out=out[:, o])
        np.add.reduce(row[:k], 0, out=out[:, o + 2])
        if full:
            out[:, o + 1], out[:, o + 3] = float(R * (C - h)), float((R - h) * C)
        else:
            out[:, o + 1], out[:, o + 3] = col[k], row[k]
    return out


def _radial_rmax(R: int, C: int) -> int:
    """The largest lag length of the radial sum on an ``R x C`` grid."""
    return max(1, min(R, C) // 2)


def inflation_from_statistics(S: np.ndarray, R: int, C: int) -> np.ndarray:
    """The inflation ``f`` of every window from its :func:`lag_statistics` ``S`` on an ``R x C`` grid."""
    return inflation_from_groups(S, [(S.shape[0], R, C)])


def inflation_from_groups(S: np.ndarray, grids) -> np.ndarray:
    """:func:`inflation_from_statistics` of stacked groups of windows: ``grids`` lists ``(n_windows, R, C)``
    of the groups of rows of ``S`` in order. Every step is elementwise per window but the radial sum,
    which runs per group (its rings are the group's): row for row the numbers of separate calls."""
    n = S.shape[0]
    g0, cnt0 = S[:, 0], S[:, 1]
    ok = g0 > 0
    gam0 = np.where(ok, g0 / np.maximum(cnt0, 1.0), 1.0)
    # the lags 1 and 2 side by side: (n, 2, 4) of (sum along columns, its pairs, sum along rows, its pairs)
    L = S[:, 2:2 + 8].reshape(n, 2, 4)
    cc, cr = L[..., 1], L[..., 3]
    rho = np.divide(L[..., 0], cc, out=np.zeros((n, 2)), where=cc > 0)
    rho += np.divide(L[..., 2], cr, out=np.zeros((n, 2)), where=cr > 0)
    rho /= (2.0 * gam0)[:, None]
    # rows and columns pooled: an isotropic correlation
    f = np.empty(n)
    start = 0
    for k, R, C in grids:
        sl = slice(start, start + k)
        start = sl.stop
        f[sl] = _radial_sum(rho[sl, 0], rho[sl, 1], _radial_rmax(R, C))
    cap = np.maximum(cnt0 / MIN_EFFECTIVE_CELLS, 1.0)
    return np.where(ok, np.minimum(np.maximum(f, 1.0), cap), 1.0)


def inflation(residual: np.ndarray, mask: np.ndarray, layout: np.ndarray | None) -> np.ndarray:
    """Variance inflation ``f >= 1`` of every window from its residuals (see the module notes).

    Parameters
    ----------
    residual : (n, M, k) float
        Residuals of the fit at each cell (``k`` components, pooled).
    mask : (n, M) bool
        Cells the fit used.
    layout : (M, 2) float or None
        The windows' shared cell layout; ``f = 1`` when it is not a grid.

    Returns
    -------
    (n,) float64
        ``f``, capped so that ``M_eff = m / f >= MIN_EFFECTIVE_CELLS``.
    """
    return inflation_planes(np.moveaxis(residual, -1, 0), mask, layout)


def inflation_planes(planes: np.ndarray, mask: np.ndarray, layout: np.ndarray | None) -> np.ndarray:
    """:func:`inflation` of residuals given as (k, n, M) planes (each component's residuals)."""
    n = mask.shape[0]
    g = grid_of(layout)
    if g is None or n == 0:
        return np.ones(n)
    if _jit.use():
        S = lag_statistics(np.moveaxis(planes, 0, -1), mask, g)
    else:
        S = _lag_statistics_planes(planes, mask, g)
    return inflation_from_statistics(S, g[0], g[1])
