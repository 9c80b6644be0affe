"""Compiled per-window passes of the orientation fits (numba, the ``fast`` extra).

Each kernel does, window by window and in one loop over the cells, what its
numpy counterpart in :mod:`flowportrait.fits._objective` or
:mod:`flowportrait.fits._linear` does in many whole-array passes; the numbers
agree up to the order of floating-point summation and fused multiply-adds
(:mod:`flowportrait._jit`). The callers choose with :func:`flowportrait._jit.use`.
"""

from __future__ import annotations

import numpy as np

from .._jit import njit

__all__ = ["objective_kernel", "moments_kernel", "area_kernel", "cluster_moments_kernel"]


@njit
def objective_kernel(x, pn, c, sn, w, r, gx, gy, rho, f):  # pragma: no cover - compiled
    """Residuals ``r = sin(theta - theta_pred)``, ``dr/dv``, precisions ``rho`` and ``f = sum w rho r^2``.

    ``x`` (n, 6) parameters, ``pn`` (n, M, 2), ``c, sn`` (n, M) ``cos, sin
    theta``, ``w`` (n, M); fills ``r, gx, gy, rho`` (n, M) and ``f`` (n,)
    (:func:`flowportrait.fits._objective._ml_objective`).
    """
    n, M = w.shape
    v2 = np.empty(M)
    for i in range(n):
        a, b, cc, d, e, g = x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], x[i, 5]
        vmax = 0.0
        for m in range(M):
            X = pn[i, m, 0]
            Y = pn[i, m, 1]
            vx = a * X + b * Y + e
            vy = cc * X + d * Y + g
            q = vx * vx + vy * vy
            v2[m] = q
            if q > vmax:
                vmax = q
            nrm = np.sqrt(max(q, 1e-300))
            rr = (vx * sn[i, m] - vy * c[i, m]) / nrm
            r[i, m] = rr
            gx[i, m] = (sn[i, m] - rr * vx / nrm) / nrm
            gy[i, m] = (-c[i, m] - rr * vy / nrm) / nrm
        floor = max(1e-12 * vmax, 1e-300)
        sw = 0.0
        lg = 0.0
        for m in range(M):
            q = max(v2[m], floor)
            v2[m] = q
            sw += w[i, m]
            lg += w[i, m] * np.log(q)
        scale = np.exp(-lg / sw) if sw > 0 else 1.0
        acc = 0.0
        for m in range(M):
            rh = v2[m] * scale
            rho[i, m] = rh
            acc += w[i, m] * rh * r[i, m] * r[i, m]
        f[i] = acc


@njit
def moments_kernel(W, gx, gy, r, pn, S):  # pragma: no cover - compiled
    """``S[i, a, k] = sum_m W z_a q_k``: ``z = (gx gx, gx gy, gy gy[, r gx, r gy])``, ``q = (1, x, y, x^2, xy, y^2)``.

    ``S`` (n, 3 or 5, 6); with 3 rows ``r`` is not read
    (:func:`flowportrait.fits._objective._normal_equations`).
    """
    n, M = W.shape
    rows = S.shape[1]
    z = np.empty(5)
    q = np.empty(6)
    acc = np.empty((5, 6))
    for i in range(n):
        acc[:] = 0.0
        for m in range(M):
            X = pn[i, m, 0]
            Y = pn[i, m, 1]
            q[0] = 1.0
            q[1] = X
            q[2] = Y
            q[3] = X * X
            q[4] = X * Y
            q[5] = Y * Y
            wgx = W[i, m] * gx[i, m]
            wgy = W[i, m] * gy[i, m]
            z[0] = wgx * gx[i, m]
            z[1] = wgx * gy[i, m]
            z[2] = wgy * gy[i, m]
            if rows == 5:
                wr = W[i, m] * r[i, m]
                z[3] = wr * gx[i, m]
                z[4] = wr * gy[i, m]
            for a in range(rows):
                za = z[a]
                for k in range(6):
                    acc[a, k] += za * q[k]
        for a in range(rows):
            for k in range(6):
                S[i, a, k] = acc[a, k]


@njit
def area_kernel(params, pn, c, s, w, out):  # pragma: no cover - compiled
    """``out[i, l] = 1/2 sum_m w |sin(theta - angle(A p + b))|`` of the candidates ``params`` (n, L, 6)."""
    n, L, _ = params.shape
    M = w.shape[1]
    for i in range(n):
        for l in range(L):
            a, b, cc, d, e, g = (params[i, l, 0], params[i, l, 1], params[i, l, 2],
                                 params[i, l, 3], params[i, l, 4], params[i, l, 5])
            acc = 0.0
            for m in range(M):
                X = pn[i, m, 0]
                Y = pn[i, m, 1]
                vx = a * X + b * Y + e
                vy = cc * X + d * Y + g
                cross = abs(vx * s[i, m] - vy * c[i, m])
                acc += w[i, m] * cross / max(np.sqrt(vx * vx + vy * vy), 1e-300)
            out[i, l] = 0.5 * acc


@njit
def cluster_moments_kernel(pn, w, labels, out):  # pragma: no cover - compiled
    """Per window and cluster ``k < K``: weight, cells with weight, centroid and centred second moments.

    ``out`` (n, K, 7): ``sum w``, ``#(w > 0)``, ``cx, cy`` (weighted means),
    ``sxx, sxy, syy`` (weighted means of the centred products); the clusters
    are ``labels`` (n, M) (:func:`flowportrait.fits._linear._tls`).
    """
    n, M = w.shape
    K = out.shape[1]
    for i in range(n):
        for k in range(K):
            for t in range(7):
                out[i, k, t] = 0.0
        for m in range(M):
            k = labels[i, m]
            wm = w[i, m]
            out[i, k, 0] += wm
            if wm > 0:
                out[i, k, 1] += 1.0
            out[i, k, 2] += wm * pn[i, m, 0]
            out[i, k, 3] += wm * pn[i, m, 1]
        for k in range(K):
            cnt = out[i, k, 0]
            safe = cnt if cnt > 0 else 1.0
            out[i, k, 2] /= safe
            out[i, k, 3] /= safe
        for m in range(M):
            k = labels[i, m]
            wm = w[i, m]
            xc = pn[i, m, 0] - out[i, k, 2]
            yc = pn[i, m, 1] - out[i, k, 3]
            out[i, k, 4] += wm * xc * xc
            out[i, k, 5] += wm * xc * yc
            out[i, k, 6] += wm * yc * yc
        for k in range(K):
            cnt = out[i, k, 0]
            safe = cnt if cnt > 0 else 1.0
            out[i, k, 4] /= safe
            out[i, k, 5] /= safe
            out[i, k, 6] /= safe
