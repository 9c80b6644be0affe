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

``f`` is estimated from the fit's own residuals on the window's cell grid:
their autocorrelation ``rho(h)`` (both components pooled, normalised by the
number of cell pairs at each lag, computed with FFTs for all windows at once),
summed over rings of lag length ``r = 1, 2, ...`` up to the first ring whose
mean correlation is not positive (Geyer's initial positive sequence, which
stops the sum where the estimate is noise) and at most half the window side.
For independent errors the first ring's mean is about zero and ``f = 1``.
Windows whose cells do not lie on one regular grid get ``f = 1``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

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
    # ring of every lag of the (2R, 2C) FFT grid, -1 outside rings 1..rmax
    ly = np.fft.fftfreq(2 * R, 1.0 / (2 * R))
    rmax = max(1, min(R, C) // 2)
    hy, hx = np.meshgrid(ly, np.fft.fftfreq(2 * C, 1.0 / (2 * C)), indexing="ij")
    ring = np.rint(np.sqrt(hx * hx + hy * hy)).astype(np.int64)
    ring[(ring < 1) | (ring > rmax)] = 0
    onehot = np.zeros((ring.size, rmax))
    sel = ring.ravel() > 0
    onehot[np.flatnonzero(sel), ring.ravel()[sel] - 1] = 1.0
    flat.flags.writeable = False
    onehot.flags.writeable = False
    return R, C, flat, onehot


def grid_of(layout: np.ndarray | None):
    """``(R, C, flat_index, ring_onehot)`` when the shared layout is a regular grid, else None."""
    if layout is None:
        return None
    L = np.ascontiguousarray(layout, dtype=np.float64)
    return _grid(L.shape[0], L.tobytes())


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
    n, m = mask.shape
    g = grid_of(layout)
    if g is None or n == 0:
        return np.ones(n)
    R, C, flat, onehot = g
    k = residual.shape[-1]
    E = np.zeros((n, k, R * C))
    msk = np.zeros((n, R * C))
    mk = mask.astype(np.float64)
    E[:, :, flat] = np.moveaxis(np.where(mask[..., None], residual, 0.0), -1, 1)
    msk[:, flat] = mk
    E = E.reshape(n, k, R, C)
    msk = msk.reshape(n, R, C)
    s = (2 * R, 2 * C)
    P = np.fft.rfft2(E, s=s)
    acov = np.fft.irfft2((P.real**2 + P.imag**2).sum(1), s=s)
    Pm = np.fft.rfft2(msk, s=s)
    cnt = np.fft.irfft2(Pm.real**2 + Pm.imag**2, s=s)
    valid = cnt > 0.5
    gam = np.where(valid, acov / np.where(valid, cnt, 1.0), 0.0)
    g0 = gam[:, 0, 0]
    ok = g0 > 0
    rho = gam.reshape(n, -1) / np.where(ok, g0, 1.0)[:, None]
    ring_sum = rho @ onehot
    ring_cnt = valid.reshape(n, -1).astype(np.float64) @ onehot
    mean = np.divide(ring_sum, ring_cnt, out=np.zeros_like(ring_sum), where=ring_cnt > 0)
    keep = np.cumprod(mean > 0, axis=1)
    f = 1.0 + (ring_sum * keep).sum(1)
    m_used = mask.sum(1).astype(np.float64)
    cap = np.maximum(m_used / MIN_EFFECTIVE_CELLS, 1.0)
    return np.where(ok, np.clip(f, 1.0, cap), 1.0)
