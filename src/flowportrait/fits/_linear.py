"""The linear phase-portrait algorithm of the thesis (4.3), after Shu & Jain.

The isoclines of a linear field ``v = A p + b`` (the loci of one orientation) are
straight lines through the critical point ``p0``. So, per window:

1. cluster the cells by orientation with k-means on ``(cos 2theta, sin 2theta)``
   (orientations near 0 and pi fall together), ``k`` by the elbow of the
   distortion curve (:func:`kmeans_orientations`, :func:`elbow`);
2. fit a total-least-squares line to each cluster's cell positions (or a
   least-median-of-squares line) and reject the lines that are not line-like
   (:func:`fit_lines`);
3. take as ``p0`` the least-median-of-squares point closest to the kept lines
   (eq. 4.15), refined by least squares on its inlier lines
   (:func:`lines_point`);
4. shift the origin to ``p0`` and solve ``A`` from the homogeneous orientation
   condition ``n_perp . (A p') = 0`` by SVD (or, with vectors, by least squares
   ``v ~ A p'``); ``b = -A p0``.

Every step is batched over windows (arrays of shape ``(n, ...)``); only the
optional least-median-of-squares line fit loops over clusters.
"""

from __future__ import annotations

import time

import numpy as np

from .. import _jit
from .._validate import check_int as _check_int
from .._validate import check_positive_float as _check_pos
from .._validate import check_rng as _rng
from ..errors import FlowPortraitError
from ._data import STATUS_OK, FitResult, WindowData
from ._objective import ORIENTATION_NOISE_FLOOR, orientation_result, prepare, to_pixels
from ._objective import _ml_eval, every_cell, polish_best, translation_start, unit_rows
from .interface import register

__all__ = ["fit_linear", "kmeans_orientations", "elbow", "fit_lines", "lines_point", "solve_A_homogeneous"]


# --------------------------------------------------------------------------- k-means


def _draws(gen, n, k_max):
    """The uniform draws of the k-means++ initialisations, (k_max (k_max + 1) / 2, n): ``k = 1 .. k_max``, centre ``j < k``."""
    return np.stack([gen.random(n) for k in range(1, k_max + 1) for _ in range(k)])


def _kmeans_batched(X, w, U, n_iter):
    """Weighted k-means with k-means++ init for every ``k = 1 .. k_max`` of every window at once.

    X (n, P, 2), w (n, P), ``U`` from :func:`_draws`. The problems ``(k, i)``
    (``k`` clusters, window ``i``) are stacked in the order of ``k``, so those
    with more than ``j`` centres form a suffix; each problem iterates until its
    labels stop changing (or ``n_iter``). Per problem the operations are
    those of a plain k-means run on that window alone (centre ``j`` drawn with
    probability ``~ w`` then ``~ w D^2``; squared distances ``|c|^2 - 2 x . c``,
    the first nearest centre; centroids by weighted means), so the numbers do
    not depend on the batch. Returns labels (k_max, n, P) (int8 for ``k_max <
    127``) and the distortion ``sum w |x - c|^2`` (n, k_max).
    """
    n, P, _ = X.shape
    k_max = int(round((np.sqrt(8 * U.shape[0] + 1) - 1) / 2))
    Q = k_max * n
    x0, x1 = np.ascontiguousarray(X[..., 0]), np.ascontiguousarray(X[..., 1])
    sw = w.sum(1)
    c0 = np.zeros((Q, k_max))
    c1 = np.zeros((Q, k_max))

    def blocks(arr, lo):
        """Rows ``lo..`` of a per-problem array as (blocks, n, ...): problem row ``q`` is window ``q % n``."""
        return arr.reshape((-1, n) + arr.shape[1:])[lo // n:]

    # k-means++: the probabilities of the problems with more than j centres
    # (centre 0: ~ w, the same for every k of a window; where w D^2 is zero
    # everywhere, ~ w again). The per-problem buffers hold the problems k >= 2
    # (rows n..); the windows' data enter by broadcasting, block by block
    cdf0 = np.cumsum(w / np.where(sw > 0, sw, 1.0)[:, None], axis=1)
    prob = np.empty((Q - n, P))
    d2 = np.empty((Q - n, P))
    a = np.empty((Q, P))
    b = np.empty((Q, P))
    win = P * np.arange(n)  # each window's first point in the flattened (n, P) arrays
    for j in range(k_max):
        lo = j * n
        u = U[[k * (k - 1) // 2 + j for k in range(j + 1, k_max + 1)]]  # (k_max - j, n)
        if j == 0:
            pick = (cdf0[None] < (u * cdf0[:, -1])[..., None]).sum(2)
        else:
            cdf = np.cumsum(prob[lo - n:], axis=1)
            zero = np.flatnonzero(~(cdf[:, -1] > 0))  # the sum of w D^2 >= 0 is 0 where every term is
            if zero.size:
                cdf[zero] = np.cumsum(w[zero % n], axis=1)
            pick = (cdf < (u.ravel() * cdf[:, -1])[:, None]).sum(1).reshape(k_max - j, n)
        np.minimum(pick, P - 1, out=pick)
        pick += win
        c0[lo:, j] = x0.ravel()[pick.ravel()]
        c1[lo:, j] = x1.ravel()[pick.ravel()]
        if j + 1 == k_max:
            break
        nxt = lo + n  # the problems of the next centre
        dd = blocks(d2, nxt - n)
        da = dd if j == 0 else blocks(a[n:], nxt - n)
        db = blocks(b[n:], nxt - n)
        np.subtract(x0, blocks(c0, nxt)[..., j, None], out=da)
        np.subtract(x1, blocks(c1, nxt)[..., j, None], out=db)
        da *= da
        db *= db
        da += db
        if j:
            np.minimum(dd, da, out=dd)
        np.multiply(w, dd, out=blocks(prob, nxt - n))
    # Lloyd iterations on a working set: the problems whose labels still change
    # (a problem whose labels did not change has converged: its centroids from
    # the same labels are the same numbers), with their own copies of the data
    lt_type = np.int8 if k_max < 127 else np.int64
    labels = np.full((Q, P), -1, dtype=lt_type)
    first = n if n_iter >= 1 else 0
    wx0, wx1 = w * x0, w * x1
    if first:
        # k = 1: the first iteration puts every point in the one cluster, whose
        # centroid (the points' sums in their order, as the iterations sum them)
        # the second confirms
        labels[:n] = 0
        cnt = np.cumsum(w, axis=1)[:, -1]
        pos = cnt > 0
        sc = np.where(pos, cnt, 1.0)
        c0[:n, 0] = np.where(pos, np.cumsum(wx0, axis=1)[:, -1] / sc, c0[:n, 0])
        c1[:n, 0] = np.where(pos, np.cumsum(wx1, axis=1)[:, -1] / sc, c1[:n, 0])
    ws = np.arange(first, Q)
    rowoff = (k_max * np.arange(Q))[:, None]
    flat = np.empty((Q, P), dtype=np.intp)
    if ws.size and n_iter >= 1:
        # the working set's data, one slab per quantity, compacted in place:
        # -2 x0, -2 x1 (exact: |c|^2 - 2 x.c = |c|^2 + ((-2 x0) c0 + (-2 x1) c1)), w, w x0, w x1
        D = np.empty((5, Q - first, P))
        for r, v in enumerate((x0 * -2.0, x1 * -2.0, w, wx0, wx1)):
            blocks(D[r], 0)[:] = v
        C0, C1, LAB = c0[first:], c1[first:], labels[first:]
        CC = C0 * C0 + C1 * C1
        starts = np.searchsorted(ws, np.arange(k_max) * n)  # the problems with more than j centres: rows starts[j]:
        dj, tmp, bd = prob, d2, a  # the init's buffers
        less = np.empty((Q, P), dtype=bool)
        lt8 = np.empty((Q, P), dtype=lt_type)
    for _ in range(n_iter if ws.size else 0):
        A = ws.size
        Y0, Y1 = D[0, :A], D[1, :A]
        best = np.zeros((A, P), dtype=lt_type)
        # centre 0 (every problem has it) is the nearest so far
        d = np.multiply(Y0, C0[:, 0, None], out=bd[:A])
        d += np.multiply(Y1, C1[:, 0, None], out=tmp[:A])
        d += CC[:, 0, None]
        for j in range(1, k_max):
            s = int(starts[j])
            if s >= A:
                break
            d, t, lt, bj = dj[s:A], tmp[s:A], less[s:A], bd[s:A]
            np.multiply(Y0[s:], C0[s:, j, None], out=d)
            np.multiply(Y1[s:], C1[s:, j, None], out=t)
            d += t
            d += CC[s:, j, None]
            np.less(d, bj, out=lt)
            # the first nearest centre: the last j that is nearer than every earlier one
            np.maximum(best[s:], np.multiply(lt.view(np.int8), j, out=lt8[s:A]), out=best[s:])
            np.minimum(bj, d, out=bj)
        changed = (best != LAB).any(1)
        if not changed.all():
            # converged: the same labels give the same centroids, so their
            # current ones are the result and they leave the working set
            done = ~changed
            out = ws[done]
            c0[out], c1[out], labels[out] = C0[done], C1[done], best[done]
            if not changed.any():
                ws = ws[:0]
                break
            ws = ws[changed]
            for r in range(5):
                D[r, :ws.size] = D[r, :A][changed]
            A = ws.size
            C0, C1, best = C0[changed], C1[changed], best[changed]
            starts = np.searchsorted(ws, np.arange(k_max) * n)
        LAB = best
        fl = np.add(best, rowoff[:A], out=flat[:A]).ravel()
        size = A * k_max
        cnt = np.bincount(fl, D[2, :A].ravel(), size).reshape(A, k_max)
        s0 = np.bincount(fl, D[3, :A].ravel(), size).reshape(A, k_max)
        s1 = np.bincount(fl, D[4, :A].ravel(), size).reshape(A, k_max)
        pos = cnt > 0
        sc = np.where(pos, cnt, 1.0)
        C0 = np.where(pos, s0 / sc, C0)
        C1 = np.where(pos, s1 / sc, C1)
        CC = C0 * C0 + C1 * C1
    if ws.size and n_iter >= 1:  # the problems still changing after n_iter
        c0[ws], c1[ws], labels[ws] = C0, C1, LAB
    # the distortion of every problem's points about the centres of their labels
    # (without iterations the labels are -1: the last centre, as index -1 takes it)
    fl = np.add(labels if first else labels % k_max, rowoff, out=flat).ravel()
    np.take(c0.ravel(), fl, out=a.reshape(-1))
    np.take(c1.ravel(), fl, out=b.reshape(-1))
    ga, gb = blocks(a, 0), blocks(b, 0)
    np.subtract(x0, ga, out=ga)
    np.subtract(x1, gb, out=gb)
    ga *= ga
    gb *= gb
    ga += gb
    J = np.multiply(w, ga, out=ga).reshape(Q, P).sum(1)
    return labels.reshape(k_max, n, P), J.reshape(k_max, n).T


@_jit.njit(exact=True)
def _kmeans_kernel(X, w, U, n_iter, labels, J):  # pragma: no cover - compiled
    """:func:`_kmeans_fixed_k` for ``k = 1 .. k_max`` window by window, the same operations in the same order.

    ``U`` (k_max (k_max + 1) / 2, n): the uniform draws of the k-means++
    initialisations in the order :func:`_kpp_init` takes them; ``labels``
    (k_max, n, P) and ``J`` (n, k_max) are filled.
    """
    k_max, n, P = labels.shape
    prob = np.empty(P)
    d2 = np.empty(P)
    cdf = np.empty(P)
    lab = np.empty(P, dtype=np.int64)
    c0 = np.empty(k_max)
    c1 = np.empty(k_max)
    cnt = np.empty(k_max)
    s0 = np.empty(k_max)
    s1 = np.empty(k_max)
    for i in range(n):
        sw = 0.0
        for p in range(P):
            sw += w[i, p]
        safe = sw if sw > 0 else 1.0
        for k in range(1, k_max + 1):
            off = k * (k - 1) // 2
            # k-means++ centres
            for p in range(P):
                prob[p] = w[i, p] / safe
                d2[p] = np.inf
            for j in range(k):
                acc = 0.0
                for p in range(P):
                    acc += prob[p]
                    cdf[p] = acc
                u = U[off + j, i] * cdf[P - 1]
                pick = 0
                for p in range(P):
                    if cdf[p] < u:
                        pick += 1
                pick = min(pick, P - 1)
                c0[j] = X[i, pick, 0]
                c1[j] = X[i, pick, 1]
                tot = 0.0
                for p in range(P):
                    a = X[i, p, 0] - c0[j]
                    b = X[i, p, 1] - c1[j]
                    dd = a * a + b * b
                    if dd < d2[p]:
                        d2[p] = dd
                    prob[p] = w[i, p] * d2[p]
                    tot += prob[p]
                if not tot > 0:
                    for p in range(P):
                        prob[p] = w[i, p]
            # Lloyd iterations until the labels stop changing
            for p in range(P):
                lab[p] = -1
            for _ in range(n_iter):
                changed = False
                for j in range(k):
                    cnt[j] = 0.0
                    s0[j] = 0.0
                    s1[j] = 0.0
                for p in range(P):
                    x0 = X[i, p, 0]
                    x1 = X[i, p, 1]
                    best = 0
                    bd = np.inf
                    for j in range(k):
                        dj = (c0[j] * c0[j] + c1[j] * c1[j]) - 2.0 * (x0 * c0[j] + x1 * c1[j])
                        if dj < bd:
                            bd = dj
                            best = j
                    if best != lab[p]:
                        changed = True
                    lab[p] = best
                    wp = w[i, p]
                    cnt[best] += wp
                    s0[best] += wp * x0
                    s1[best] += wp * x1
                for j in range(k):
                    if cnt[j] > 0:
                        c0[j] = s0[j] / cnt[j]
                        c1[j] = s1[j] / cnt[j]
                if not changed:
                    break
            Jk = 0.0
            for p in range(P):
                j = lab[p]
                a = X[i, p, 0] - c0[j]
                b = X[i, p, 1] - c1[j]
                Jk += w[i, p] * (a * a + b * b)
                labels[k - 1, i, p] = j
            J[i, k - 1] = Jk


def kmeans_orientations(theta, w, k_max=8, rng=None, n_iter=20, n_bins=64):
    """Batched weighted k-means of orientations on the doubled-angle circle, k = 1..k_max.

    Parameters
    ----------
    theta : (n, M) float
        Orientations modulo pi.
    w : (n, M) float
        Weights (0 = ignored cell).
    k_max : int
        Largest ``k`` tried.
    rng : None, int or numpy.random.Generator
        Seed of the k-means++ initialisation.
    n_iter : int
        Lloyd iterations at most (stops earlier when no label changes).
    n_bins : int or None
        The cells of a window are first pooled into ``n_bins`` bins of the
        doubled angle (``2 pi / n_bins`` wide, i.e. 2.8 degrees of orientation
        for 64); each bin enters k-means as one point at the weighted mean of its
        cells' unit vectors with their total weight, so a bin is assigned as a
        whole. The centroid updates are then exact and the distortion ``J`` is
        exact (the within-bin scatter ``w_b (1 - |mean_b|^2)`` is added); the only
        approximation is that cells of one bin share a cluster. ``None``: plain
        k-means on the cells.

    Returns
    -------
    labels : (k_max, n, M) int
        Cluster of each cell for each ``k`` (``labels[k-1]``).
    distortion : (n, k_max) float
        Weighted sum of squared distances of the cells to their centroids, ``J(k)``.

    Notes
    -----
    Points ``x = (cos 2theta, sin 2theta)``; one Lloyd loop runs on every ``k``
    of every window at once, each ``(k, window)`` until its labels stop changing
    (:func:`_kmeans_batched`).
    """
    lab, binning, J = _kmeans_points(theta, w, k_max, _rng(rng), n_iter, n_bins)
    lab = lab.astype(np.int64, copy=False)
    return (lab if binning is None else np.stack([np.take_along_axis(lb, binning[0], 1) for lb in lab])), J


def _kmeans_points(theta, w, k_max, gen, n_iter, n_bins, cs2=None):
    """:func:`kmeans_orientations` before the labels are spread to the cells.

    Returns the labels of the k-means points (k_max, n, P) (the bins, or the
    cells when the binning is None), the binning ``(bins, flat, wb)``: the bin
    of each cell (n, M), the same as indices into ``(n, P)`` arrays flattened
    (n M,) and the bin weights (n, P), and the monotone distortion (n, k_max). ``cs2``: ``(cos 2 theta, sin 2
    theta)`` when at hand.
    """
    th = np.asarray(theta, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    n, M = th.shape
    th2 = 2 * th
    X0, X1 = (np.cos(th2), np.sin(th2)) if cs2 is None else cs2
    if n_bins is not None and n_bins < M:
        # the doubled angle in [0, 2 pi) (orientations in [0, pi) already are)
        a = th2 if M == 0 or (th2.min() >= 0 and th2.max() < 2 * np.pi) else np.mod(th2, 2 * np.pi)
        t = a / (2 * np.pi)
        t *= n_bins
        bins = t.astype(np.int64)
        np.minimum(bins, n_bins - 1, out=bins)
        flat = bins + n_bins * np.arange(n)[:, None]
        flat = flat.ravel()
        size = n * n_bins
        wb = np.bincount(flat, w.ravel(), size).reshape(n, n_bins)
        sx = np.bincount(flat, (w * X0).ravel(), size).reshape(n, n_bins)
        sy = np.bincount(flat, (w * X1).ravel(), size).reshape(n, n_bins)
        safe = np.where(wb > 0, wb, 1.0)
        Xb = np.stack([sx / safe, sy / safe], -1)
        within = (wb - (sx * sx + sy * sy) / safe).sum(1)
        binning = bins, flat, wb
    else:
        binning = None
        Xb, wb, within = np.stack([X0, X1], -1), w, np.zeros(n)
    # the k-means++ draws in the order a loop over k = 1 .. k_max, centre by centre, takes them
    U = _draws(gen, n, k_max)
    if _jit.use():
        lab = np.empty((k_max, n, Xb.shape[1]), dtype=np.int64)
        Jb = np.empty((n, k_max))
        _kmeans_kernel(np.ascontiguousarray(Xb), np.ascontiguousarray(wb, dtype=np.float64), U, int(n_iter), lab, Jb)
    else:
        lab, Jb = _kmeans_batched(Xb, wb, U, int(n_iter))
    J = Jb + within[:, None]
    # k-means is a local method: J(k) can exceed J(k-1); the curve is made monotone
    J = np.minimum.accumulate(np.maximum(J, 0.0), axis=1)
    return lab, binning, J


def elbow(J, sw, rtol=1e-9):
    """The elbow ``k`` of distortion curves (the "kneedle" rule).

    Parameters
    ----------
    J : (n, k_max) float
        Distortion for ``k = 1..k_max`` (non-increasing).
    sw : (n,) float
        Total weight of each window (scale of ``J``).

    Returns
    -------
    k : (n,) int
        ``1`` where ``J(1) <= rtol * sw`` (one orientation: a uniform field);
        else the ``k`` whose normalised point ``(x_k, y_k)``, ``x = (k-1)/(k_max-1)``,
        ``y = (J_k - J_kmax) / (J_1 - J_kmax)``, lies farthest below the chord from
        ``(0, 1)`` to ``(1, 0)``, i.e. maximises ``1 - x_k - y_k`` (Fig. 3.12).
    """
    J = np.asarray(J, dtype=np.float64)
    n, kmax = J.shape
    if kmax == 1:
        return np.ones(n, dtype=np.int64)
    x = np.arange(kmax) / (kmax - 1)
    span = J[:, :1] - J[:, -1:]
    y = np.divide(J - J[:, -1:], span, out=np.zeros_like(J), where=span > 0)
    k = (1.0 - x[None] - y).argmax(1) + 1
    k = np.where(span[:, 0] > 0, k, kmax)
    return np.where(J[:, 0] <= rtol * np.maximum(sw, 1e-300), 1, k).astype(np.int64)


# --------------------------------------------------------------------------- lines


def _tls(pn, w, labels, K):
    """Weighted TLS lines of the clusters of cells ``labels`` (n, M) in ``0 .. K-1``, pn (n, M, 2), w (n, M).

    Returns normal, d, spread, length, the cluster weights and cell counts (n, K)
    (per-cell sums by cluster: one pass over the cells, not one per cluster).
    """
    n, M = w.shape
    flat = (labels + K * np.arange(n)[:, None]).ravel()
    size = n * K

    def by_cluster(v):
        return np.bincount(flat, v.ravel(), size).reshape(n, K)

    x, y = pn[..., 0], pn[..., 1]
    cnt = by_cluster(w)
    ncell = by_cluster((w > 0).astype(np.float64))
    safe = np.where(cnt > 0, cnt, 1.0)
    cen = np.stack([by_cluster(w * x), by_cluster(w * y)], -1) / safe[..., None]  # (n, K, 2)
    rows = np.arange(n)[:, None]
    xc = x - cen[rows, labels, 0]
    yc = y - cen[rows, labels, 1]
    wx = w * xc
    sxx = by_cluster(wx * xc) / safe
    sxy = by_cluster(wx * yc) / safe
    syy = by_cluster(w * yc * yc) / safe
    return _line_of_moments(cen, sxx, sxy, syy) + (cnt, ncell)


def _tls_binned(pn, w, blab, binning, K):
    """:func:`_tls` where the cells' clusters are those of their bins: ``blab`` (n, P) the bins' clusters.

    The cells' weighted moments are summed by bin (one pass over the cells),
    then the bins' by cluster; the second moments about each centroid follow
    from the raw ones (the positions are normalised to ``[-1, 1]``).
    """
    bins, flat, wb = binning
    n, P = wb.shape
    size = n * P

    def by_bin(v):
        return np.bincount(flat, v.ravel(), size).reshape(n, P)

    every = every_cell(w)
    nb = np.bincount(flat, minlength=size) if every else np.bincount(flat, (w > 0).ravel(), size)
    x, y = pn[..., 0], pn[..., 1]
    wx = w * x  # one cell product at a time
    bx, bxx, bxy = by_bin(wx), by_bin(wx * x), by_bin(wx * y)
    del wx
    wy = w * y
    by, byy = by_bin(wy), by_bin(wy * y)
    del wy
    per_bin = (wb, nb.reshape(n, P), bx, by, bxx, bxy, byy)
    fl = (blab + K * np.arange(n)[:, None]).ravel()
    cnt, ncell, sx, sy, sxx, sxy, syy = (np.bincount(fl, v.ravel(), n * K).reshape(n, K) for v in per_bin)
    safe = np.where(cnt > 0, cnt, 1.0)
    cen = np.stack([sx / safe, sy / safe], -1)  # (n, K, 2)
    cx, cy = cen[..., 0], cen[..., 1]
    return _line_of_moments(cen, sxx / safe - cx * cx, sxy / safe - cx * cy, syy / safe - cy * cy) + (cnt, ncell)


def _line_of_moments(cen, sxx, sxy, syy):
    """Normal, ``d``, spread and length of the TLS lines of centroids ``cen`` (n, K, 2) and central moments (n, K)."""
    # closed-form eigen-decomposition of [[sxx, sxy], [sxy, syy]]
    half_tr = (sxx + syy) / 2
    rad = np.sqrt(((sxx - syy) / 2) ** 2 + sxy**2)
    lmax, lmin = half_tr + rad, np.maximum(half_tr - rad, 0.0)
    # direction of the major axis: angle phi with tan 2phi = 2 sxy / (sxx - syy)
    phi = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    normal = np.stack([-np.sin(phi), np.cos(phi)], -1)
    d = (normal * cen).sum(-1)
    return normal, d, np.sqrt(lmin), np.sqrt(np.maximum(lmax, 0.0))


def _lms_line(pts, gen, n_pairs=60):
    """Least-median-of-squares line of a small point set, refined by TLS on its inliers."""
    m = pts.shape[0]
    if m < 3:
        return None
    if m * (m - 1) // 2 <= n_pairs:
        i, j = np.triu_indices(m, 1)
    else:
        i = gen.integers(0, m, n_pairs)
        j = (i + 1 + gen.integers(0, m - 1, n_pairs)) % m
    dirs = pts[j] - pts[i]
    ln = np.hypot(dirs[:, 0], dirs[:, 1])
    ok = ln > 0
    if not ok.any():
        return None
    nrm = np.stack([-dirs[ok, 1], dirs[ok, 0]], -1) / ln[ok, None]
    dd = (nrm * pts[i[ok]]).sum(-1)
    r2 = (pts @ nrm.T - dd) ** 2  # (m, pairs)
    med = np.median(r2, axis=0)
    best = med.argmin()
    scale = 1.4826 * (1 + 5.0 / max(m - 2, 1)) * np.sqrt(med[best])
    inl = r2[:, best] <= (2.5 * scale) ** 2 + 1e-18
    q = pts[inl]
    c = q.mean(0)
    u, s, vt = np.linalg.svd(q - c, full_matrices=False)
    normal = vt[-1]
    spread = s[-1] / np.sqrt(q.shape[0]) if s.size > 1 else 0.0
    length = s[0] / np.sqrt(q.shape[0])
    return normal, float(normal @ c), float(spread), float(length), c


def fit_lines(pn, w, labels, k, *, max_spread=0.35, min_cells=3, lms=False, rng=None):
    """One line per orientation cluster, with rejection of the lines that are not line-like.

    Parameters
    ----------
    pn : (n, M, 2) float
        Cell positions (normalised).
    w : (n, M) float
        Weights.
    labels : (n, M) int
        Cluster of each cell (``0..k-1``).
    k : (n,) int
        Clusters per window; ``K = max(k)`` line slots are returned.
    max_spread : float
        A line is rejected when its residual spread (RMS orthogonal distance of
        its cells) exceeds ``max_spread`` times its length (RMS extent along the
        line): the cluster is a blob, not a line.
    min_cells : int
        Clusters with fewer weighted cells give no line.
    lms : bool
        Fit each line by least median of squares (pairs of cells as candidate
        lines, the one with the smallest median squared residual, then TLS on
        its inliers) instead of TLS on all cells.

    Returns
    -------
    normal : (n, K, 2), d : (n, K)
        Lines ``normal . p = d``, ``|normal| = 1``.
    spread, length : (n, K)
    keep : (n, K) bool
        Lines that passed the rejection rule.
    """
    n, M = w.shape
    return _fit_lines(pn, w, labels, k, max_spread, min_cells, lms, rng)[:5]


def _fit_lines(pn, w, labels, k, max_spread, min_cells, lms, rng, binned=None):
    """:func:`fit_lines`, and the weight of each cluster (n, K).

    ``binned``: ``(bin labels (n, P), binning)`` where the cells' clusters are
    those of their orientation bins (:func:`_kmeans_points`).
    """
    n, M = w.shape
    K = int(max(1, np.max(k)))
    if binned is None:
        normal, d, spread, length, cnt, ncell = _tls(pn, w, labels, K)
    else:
        normal, d, spread, length, cnt, ncell = _tls_binned(pn, w, *binned, K)
    if lms:
        gen = _rng(rng)
        for i in range(n):
            for j in range(int(k[i])):
                sel = (labels[i] == j) & (w[i] > 0)
                out = _lms_line(pn[i, sel], gen)
                if out is not None:
                    normal[i, j], d[i, j], spread[i, j], length[i, j], _ = out
    keep = (ncell >= min_cells) & (np.arange(K)[None] < k[:, None]) & (spread <= max_spread * length)
    return normal, d, spread, length, keep, cnt


def _masked_median(x, mask):
    """Median along the last axis of the entries where ``mask``; NaN where none."""
    big = np.where(mask, x, np.inf)
    s = np.sort(big, -1)
    c = mask.sum(-1)
    lo = np.clip((c - 1) // 2, 0, None)
    hi = np.clip(c // 2, 0, None)
    a = np.take_along_axis(s, lo[..., None], -1)[..., 0]
    b = np.take_along_axis(s, np.minimum(hi, s.shape[-1] - 1)[..., None], -1)[..., 0]
    return np.where(c > 0, (a + b) / 2, np.nan)


def _ls_point(normal, d, wl):
    """Weighted least-squares point of lines; returns point (n, 2) and ok (n,)."""
    G = np.einsum("nk,nki,nkj->nij", wl, normal, normal)
    r = np.einsum("nk,nki,nk->ni", wl, normal, d)
    det = G[:, 0, 0] * G[:, 1, 1] - G[:, 0, 1] ** 2
    tr = G[:, 0, 0] + G[:, 1, 1]
    ok = det > 1e-10 * np.maximum(tr * tr, 1e-300)
    sd = np.where(ok, det, 1.0)
    x = (G[:, 1, 1] * r[:, 0] - G[:, 0, 1] * r[:, 1]) / sd
    y = (G[:, 0, 0] * r[:, 1] - G[:, 0, 1] * r[:, 0]) / sd
    return np.stack([x, y], -1), ok


def lines_point(normal, d, keep, weight=None, *, inlier_factor=2.5):
    """The least-median-of-squares point closest to a set of lines (eq. 4.15).

    Parameters
    ----------
    normal : (n, K, 2), d : (n, K)
        Lines ``normal . p = d`` (unit normals).
    keep : (n, K) bool
        Lines that take part.
    weight : (n, K) float, optional
        Weights of the least-squares refinement (default 1).
    inlier_factor : float
        Inlier lines are those with ``dist^2 <= (inlier_factor * 1.4826)^2 *
        median dist^2 + 1e-12`` from the LMS point.

    Returns
    -------
    point : (n, 2) float
        NaN where fewer than two non-parallel lines are kept.
    median_d2 : (n,) float
        Median squared distance of the kept lines to the LMS candidate.
    inliers : (n, K) bool

    Notes
    -----
    Candidates: every pairwise intersection of kept lines plus their
    least-squares point; the LMS point is the candidate with the smallest
    median of ``(normal . p - d)^2`` (eq. 4.15) over the kept lines; it is then
    refined by weighted least squares on its inlier lines.
    """
    n, K, _ = normal.shape
    wl = np.ones((n, K)) if weight is None else np.asarray(weight, dtype=np.float64)
    wl = np.where(keep, wl, 0.0)
    i, j = np.triu_indices(K, 1)
    a1, a2 = normal[:, i], normal[:, j]
    det = a1[..., 0] * a2[..., 1] - a1[..., 1] * a2[..., 0]  # sin of the angle between
    pair_ok = keep[:, i] & keep[:, j] & (np.abs(det) > 1e-6)
    sd = np.where(pair_ok, det, 1.0)
    px = (d[:, i] * a2[..., 1] - d[:, j] * a1[..., 1]) / sd
    py = (a1[..., 0] * d[:, j] - a2[..., 0] * d[:, i]) / sd
    cand = np.stack([px, py], -1)  # (n, P, 2)
    ls, ls_ok = _ls_point(normal, d, wl)
    cand = np.concatenate([cand, ls[:, None]], 1)
    cand_ok = np.concatenate([pair_ok, ls_ok[:, None]], 1)
    cand = np.where(cand_ok[..., None], cand, 0.0)
    # (n, P+1, K): the squared distances of the candidates to the lines, n . p - d
    r2 = cand[..., 0, None] * normal[:, None, :, 0]
    r2 += cand[..., 1, None] * normal[:, None, :, 1]
    r2 -= d[:, None, :]
    r2 *= r2
    med = _masked_median(r2, np.broadcast_to(keep[:, None, :], r2.shape))
    med = np.where(cand_ok, med, np.inf)
    best = med.argmin(1)
    rows = np.arange(n)
    pbest = cand[rows, best]
    mbest = med[rows, best]
    r2b = r2[rows, best]
    thr = (inlier_factor * 1.4826) ** 2 * mbest + 1e-12
    inl = keep & (r2b <= thr[:, None])
    ref, ref_ok = _ls_point(normal, d, np.where(inl, wl, 0.0))
    found = cand_ok.any(1)
    point = np.where((ref_ok & found)[:, None], ref, pbest)
    point[~found] = np.nan
    return point, np.where(found, mbest, np.nan), inl


# --------------------------------------------------------------------------- A


def algebraic_solution(pn, theta, w) -> np.ndarray:
    """(n, 6) unit ``(a, b, c, d, e, f)`` minimising ``sum w (n_perp . (A p + b))^2``.

    The closed-form (smallest-eigenvector) solution of the orientation
    condition: ``linear``'s joint fallback, and the start of ``lm`` and ``cmaes``.
    """
    return np.linalg.eigh(_normal6(pn, theta, w))[1][..., 0]


def _normal6(pn, theta, w):
    """(n, 6, 6) normal matrix of the orientation condition ``n_perp . (A p + b) = 0``.

    Rows ``r = (nx x, nx y, ny x, ny y, nx, ny)`` with ``n_perp = (nx, ny) =
    (-sin theta, cos theta)``, so that ``r . (a, b, c, d, e, f) = n_perp . (A p + b)``;
    returns ``sum_i w_i r_i r_i^T``. Every later step (``A`` for a given ``p0``,
    ``b`` for a given ``A``, the joint solution) is a small function of it.
    """
    return _normal6_cs(pn, np.cos(theta), np.sin(theta), w)


def _normal6_cs(pn, c, s, w, Q=None):
    """:func:`_normal6` from ``cos theta``, ``sin theta`` (and the monomials ``Q`` of ``pn``, when at hand).

    The rows are those of the Jacobian of :func:`flowportrait.fits._objective._normal_equations`
    with ``(gx, gy) = n_perp``: the matrix is built from the weighted moments
    of ``n_perp n_perp^T`` times the monomials.
    """
    from ._objective import _monomials, _normal_equations

    return _normal_equations(w, None, -s, c, _monomials(pn) if Q is None else Q)[0]


def _A_given_p0(M6, p0):
    """Unit ``A`` minimising ``sum w (n_perp . A (p - p0))^2`` from the 6x6 normal matrix."""
    n = M6.shape[0]
    # (a, b) = T vec(A) with b = -A p0:  T = [I4; -(I2 kron p0^T)]
    T = np.zeros((n, 6, 4))
    T[:, :4, :4] = np.eye(4)
    T[:, 4, 0], T[:, 4, 1] = -p0[:, 0], -p0[:, 1]
    T[:, 5, 2], T[:, 5, 3] = -p0[:, 0], -p0[:, 1]
    Mn = np.matmul(np.swapaxes(T, 1, 2), np.matmul(M6, T))
    _, V = np.linalg.eigh(Mn)
    return V[..., 0].reshape(n, 2, 2)


def solve_A_homogeneous(pn, theta, w, p0):
    """``A`` from ``n_perp . (A (p - p0)) = 0`` by SVD (unit Frobenius norm, sign arbitrary).

    Parameters
    ----------
    pn : (n, M, 2), theta : (n, M), w : (n, M)
    p0 : (n, 2)

    Returns
    -------
    A : (n, 2, 2)
        The right singular vector of the smallest singular value of the
        weighted rows ``[-s x', -s y', c x', c y']`` (``c, s = cos, sin theta``,
        ``p' = p - p0``), computed as the smallest eigenvector of their 4x4
        normal matrix.
    """
    return _A_given_p0(_normal6(pn, theta, w), np.asarray(p0, dtype=np.float64))


def _refine_p0(M6, A, p0):
    """``b`` minimising ``sum w (n_perp . (A p + b))^2`` for fixed ``A``; returns ``-A^-1 b``."""
    n = A.shape[0]
    a = A.reshape(n, 4)
    G = M6[:, 4:, 4:]
    r = -np.einsum("nij,nj->ni", M6[:, 4:, :4], a)
    G00, G01, G11 = G[:, 0, 0], G[:, 0, 1], G[:, 1, 1]
    det = G00 * G11 - G01 * G01
    okG = det > 1e-12 * np.maximum((G00 + G11) ** 2, 1e-300)
    sd = np.where(okG, det, 1.0)
    b = np.stack([(G11 * r[:, 0] - G01 * r[:, 1]) / sd, (G00 * r[:, 1] - G01 * r[:, 0]) / sd], -1)
    detA = A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] * A[:, 1, 0]
    okA = np.abs(detA) > 1e-9 * np.einsum("nij,nij->n", A, A)
    sa = np.where(okA, detA, 1.0)
    p = -np.stack([A[:, 1, 1] * b[:, 0] - A[:, 0, 1] * b[:, 1], -A[:, 1, 0] * b[:, 0] + A[:, 0, 0] * b[:, 1]], -1) / sa[:, None]
    moved = okG & okA & np.isfinite(p).all(1)
    return np.where(moved[:, None], p, p0), moved


@register("linear")
def fit_linear(
    data: WindowData,
    *,
    rng=None,
    k="elbow",
    k_max: int = 6,
    max_spread: float = 0.35,
    lms_lines: bool = False,
    refine: int = 10,
    n_bins: int | None = 36,
    use_vectors: bool = False,
    alpha: float = 0.01,
    polish: int = 8,
) -> FitResult:
    """The thesis's linear algorithm (4.3, after Shu & Jain): isoclines -> critical point -> ``A``.

    Parameters
    ----------
    data : WindowData
        ``n`` windows. Orientations, positions and weights; with
        ``use_vectors=True`` also the restored vectors.
    rng : None, int or numpy.random.Generator
        Seed of the k-means++ initialisation (and of the LMS line fit).
    k : "elbow" or int
        Number of orientation clusters: the elbow of the distortion curve over
        ``k = 1..k_max`` (default), or a fixed number.
    k_max : int
        Largest ``k`` tried by the elbow rule (default 6).
    max_spread : float
        Line rejection: a cluster's line is dropped when the RMS orthogonal
        distance of its cells exceeds ``max_spread`` times their RMS extent
        along the line (see :func:`fit_lines`).
    lms_lines : bool
        Least-median-of-squares line fits instead of total least squares.
    refine : int
        **(beyond the thesis)** Alternating refinements of the critical point
        after step 4: ``b`` by least squares from the orientation condition
        ``n_perp . (A p + b) = 0`` with ``A`` fixed, ``p0 = -A^-1 b``, then ``A``
        again in the new shifted coordinates. Each step lowers the algebraic
        orientation residual; it removes the bias of the isocline lines (a
        cluster of a finite orientation range is a wedge, not a line). 0 gives
        the thesis's algorithm as it is. Default 10. With ``refine > 0`` the
        limit of this alternation, the joint solution of the orientation
        condition for ``(A, b)`` (smallest eigenvector of its 6x6 normal
        matrix), replaces the result where its mean ``|sin|`` residual is
        lower (``extras["joint"]``); where it fits exactly (mean ``|sin|``
        at most ``ORIENTATION_NOISE_FLOOR``) the alternation is skipped and it
        is the result.
    n_bins : int or None
        Doubled-angle bins pooled before k-means (see
        :func:`kmeans_orientations`); None clusters the cells themselves.
    use_vectors : bool
        Solve ``A`` by ordinary least squares ``v ~ A (p - p0)`` on the
        restored vectors (then ``signed=True``) instead of the orientation-only
        homogeneous condition (default, as in the thesis; ``signed=False``).
    alpha : float
        Significance level of the uniform-vs-affine model selection.
    polish : int
        **(beyond the thesis)** With ``refine > 0`` and orientations only:
        batched Levenberg-Marquardt steps on ``sum w sin^2(theta -
        theta_pred)`` from the result and from the pure translation along the
        mean orientation, keeping the lower (:func:`flowportrait.fits._objective.polish_best`),
        so that the system is the orientation least-squares optimum. The
        isocline lines fix the critical point poorly when it is far from the
        window (the lines are nearly parallel); the orientation residuals
        still carry the slow rotation of the field across the window, and the
        steps use it. 0 turns it off.

    Returns
    -------
    FitResult
        ``extras``: ``k`` (n,), ``labels`` (n, M), ``distortion`` (n, k_max),
        ``lines`` (n, K, 3) as ``(nx, ny, d)`` with ``nx x + ny y = d`` in input
        pixels, ``lines_kept`` (n, K), ``line_inliers`` (n, K),
        ``critical_point_lines`` (n, 2) px (NaN where the lines fix none),
        ``fallback`` (n,) bool, ``joint`` (n,) bool.

    Notes
    -----
    Steps 1-4 of the module docstring, in each window's normalised coordinates.
    ``uniform`` is True when the elbow finds a single orientation (``k = 1``,
    all isoclines parallel) or by the orientation model selection
    (:func:`flowportrait.fits._objective.uniform_test`). When the kept lines do
    not fix a point (fewer than two non-parallel lines), ``A`` and ``b`` come
    from the same homogeneous condition solved for ``(A, b)`` jointly
    (``extras["fallback"]``). Orientation-only results are scaled to
    ``||(A_n, b_n)|| = 1`` in normalised coordinates and signed to agree with
    the data's restored directions; ``signed`` stays False.

    References
    ----------
    C.-F. Shu and R. C. Jain, "Vector field analysis for oriented patterns",
    IEEE PAMI 16(9), 1994.
    """
    if isinstance(k, str):
        if k != "elbow":
            raise FlowPortraitError(f"`k` must be 'elbow' or a positive int, got {k!r}")
        k_fixed = None
    else:
        k_fixed = _check_int("k", k, 1)
    k_max = _check_int("k_max", k_max, 1)
    refine = _check_int("refine", refine, 0)
    polish = _check_int("polish", polish, 0)
    if n_bins is not None:
        n_bins = _check_int("n_bins", n_bins, 2)
    max_spread = _check_pos("max_spread", max_spread)
    t0 = time.perf_counter()
    gen = _rng(rng)
    prep = prepare(data)
    n, M = prep.w.shape
    good = prep.good
    every = bool(good.all())
    w = prep.w if every else np.where(good[:, None], prep.w, 0.0)
    pn, th = prep.pn, prep.theta
    sw = w.sum(1)
    if k_fixed is None:
        lab_all, binning, J = _kmeans_points(th, w, k_max, gen, 20, n_bins, prep.cs2)
        kk = elbow(J, sw)
    else:
        lab_all, binning, J = _kmeans_points(th, w, k_fixed, gen, 20, n_bins, prep.cs2)
        kk = np.full(n, k_fixed, dtype=np.int64)
        J1 = J[:, 0]
        kk[J1 <= 1e-9 * np.maximum(sw, 1e-300)] = 1
    labels = lab_all[kk - 1, np.arange(n)].astype(np.int64, copy=False)
    binned = None
    if binning is not None:
        binned = labels, binning  # the clusters of bins: the lines' sums from the bins' sums
        labels = labels.ravel()[binning[1]].reshape(n, M)  # each cell's bin's cluster
    # the cluster weight is the weight of a line in the least-squares refinement
    normal, d, spread, length, keep, wline = _fit_lines(pn, w, labels, kk, max_spread, 3, lms_lines, gen, binned)
    p0n, _, inl = lines_point(normal, d, keep, wline)
    single = kk == 1
    fallback = good & ~single & ~np.isfinite(p0n).all(1)
    params = np.zeros((n, 6))
    M6 = _normal6_cs(pn, *prep.cs, w, prep.monomials)
    joint_used = np.zeros(n, dtype=bool)
    joint = None
    have = good & ~single & ~fallback
    polished = bool(refine and polish and not use_vectors)
    start_state = None  # the residuals of the polish's first start, where at hand
    if have.any():
        p0s = np.where(have[:, None], p0n, 0.0)
        exact = np.zeros(n, dtype=bool)
        if refine and not use_vectors:
            # the limit of the alternation below: the joint solution of the
            # orientation condition; where it fits exactly no refinement of
            # the isocline solution can fit better, and the windows skip it
            joint = _joint(M6, joint)
            if polished:  # its residuals are those the polish starts from
                st_joint = _ml_eval(unit_rows(joint), prep.pn, *prep.cs, prep.w, prep.n_cells)
                r_joint = _mean_abs(st_joint[1], w)
            else:
                r_joint = _mean_abs_sin(joint[:, None], pn, *prep.cs, w)[:, 0]
            exact = have & (r_joint <= ORIENTATION_NOISE_FLOOR)
        act = np.flatnonzero(have & ~exact)  # windows whose critical point still moves
        An = np.zeros((n, 2, 2))
        An[act] = _A_given_p0(M6[act], p0s[act])
        for _ in range(refine):
            if act.size == 0:
                break
            p_new, moved = _refine_p0(M6[act], An[act], p0s[act])
            step = np.abs(p_new - p0s[act]).max(1)
            p0s[act] = p_new
            mv = act[moved]
            An[mv] = _A_given_p0(M6[mv], p0s[mv])
            act = act[moved & (step > 1e-8 * (1.0 + np.abs(p_new).max(1)))]
        if use_vectors:
            An = _ols_A(prep, p0s)
        bn = -np.einsum("nij,nj->ni", An, p0s)
        params[have] = np.concatenate([An.reshape(n, 4), bn], 1)[have]
        if refine and not use_vectors:
            # the joint solution kept where its orientation residual is lower
            rest = np.flatnonzero(have & ~exact)
            r_pipe = np.full(n, np.inf)
            st_pipe = None
            if rest.size:
                ct, st = prep.cs
                if polished:
                    st_pipe = _ml_eval(unit_rows(params[rest]), prep.pn[rest], ct[rest], st[rest], prep.w[rest])
                    r_pipe[rest] = _mean_abs(st_pipe[1], w[rest])
                else:
                    r_pipe[rest] = _mean_abs_sin(params[rest, None], pn[rest], ct[rest], st[rest], w[rest])[:, 0]
            take = have & (exact | (r_joint < r_pipe))
            params[take] = joint[take]
            joint_used = take
            if polished:
                # the state of the polish's first start: the joint solution's, the pipeline's where it is kept
                start_state = st_joint
                if st_pipe is not None:
                    keep_pipe = ~take[rest]
                    for a, v in zip(start_state, st_pipe):
                        a[rest[keep_pipe]] = v[keep_pipe]
    if fallback.any():
        params[fallback] = _joint(M6, joint)[fallback]
    final_state = None
    if polished:
        # from the pipeline's result and from the translation along the mean
        # orientation (the start that suits a far critical point)
        params, st_final, has_state = polish_best(prep, [params, translation_start(prep)], have | fallback, polish,
                                                  state=start_state, full=True)
        final_state = None if st_final is None else (st_final, has_state & ~single)
    if single.any():
        ws, ths = w[single], th[single]
        thc = 0.5 * np.arctan2((ws * np.sin(2 * ths)).sum(1), (ws * np.cos(2 * ths)).sum(1))
        params[single, 4] = np.cos(thc)
        params[single, 5] = np.sin(thc)
    # lines and critical point in input pixels: n . (p - c)/s = d  ->  n . p = s d + n . c
    s_, c_ = prep.s, prep.c
    d_px = s_[:, None] * d + np.einsum("nki,ni->nk", normal, c_)
    p0_px = p0n * s_[:, None] + c_
    extras = dict(
        k=kk,
        labels=labels if every_cell(w) else np.where(w > 0, labels, -1),
        distortion=J,
        lines=np.concatenate([normal, d_px[..., None]], -1),
        lines_kept=keep,
        line_inliers=inl,
        critical_point_lines=p0_px,
        fallback=fallback,
        joint=joint_used,
    )
    if use_vectors:
        res = _signed_result(prep, params, have, single, fallback, alpha, extras)
    else:
        res = orientation_result("linear", prep, params, uniform=single & good, alpha=alpha, extras=extras,
                                 state=final_state)
    res.extras["time_s"] = time.perf_counter() - t0
    return res


def _joint(M6, joint=None):
    """The joint solution of the orientation condition (smallest eigenvector of ``M6``), unless already at hand."""
    return np.linalg.eigh(M6)[1][..., 0] if joint is None else joint


def _mean_abs(r, w):
    """(n,) weighted mean ``|r|`` of residuals ``r`` (n, M)."""
    sw = w.sum(1)
    return (w * np.abs(r)).sum(1) / np.where(sw > 0, sw, 1.0)


def _mean_abs_sin(params, pn, c, s, w):
    """(n, L) weighted mean ``|sin|`` residual of the candidates ``params`` (n, L, 6)."""
    from ._objective import _area_sum

    sw = w.sum(1)
    return 2 * _area_sum(params, pn, c, s, w) / np.where(sw > 0, sw, 1.0)[:, None]


def _ols_A(prep, p0n):
    """Least squares ``v ~ A_n (p_n - p0_n)`` on the restored vectors (normalised coords)."""
    v = np.where(np.isfinite(prep.data.vectors), prep.data.vectors, 0.0)
    w = prep.w
    q = prep.pn - p0n[:, None, :]
    G = np.einsum("nm,nmi,nmj->nij", w, q, q)
    R = np.einsum("nm,nmi,nmj->nij", w, v, q)
    det = G[:, 0, 0] * G[:, 1, 1] - G[:, 0, 1] ** 2
    sd = np.where(np.abs(det) > 0, det, 1.0)
    Ginv = np.stack([np.stack([G[:, 1, 1], -G[:, 0, 1]], -1), np.stack([-G[:, 1, 0], G[:, 0, 0]], -1)], 1) / sd[:, None, None]
    return R @ Ginv


def _signed_result(prep, params, have, single, fallback, alpha, extras):
    """FitResult of the vector variant: A, b keep their scale and sign (px/frame)."""
    from dataclasses import replace

    n = params.shape[0]
    good = prep.good
    v = np.where(np.isfinite(prep.data.vectors), prep.data.vectors, 0.0)
    w = prep.w
    sw = w.sum(1)
    safe = np.where(sw > 0, sw, 1.0)
    vbar = np.einsum("nm,nmk->nk", w, v) / safe[:, None]
    An = params[:, :4].reshape(n, 2, 2).copy()
    bn = params[:, 4:].copy()
    # single orientation: a pure translation with the mean vector
    An[single] = 0.0
    bn[single] = vbar[single]
    # fallback: the orientation-only system rescaled to the vectors by least squares
    if fallback.any():
        pred = np.einsum("nij,nmj->nmi", An, prep.pn) + bn[:, None, :]
        num = (w * (pred * v).sum(-1)).sum(1)
        den = (w * (pred * pred).sum(-1)).sum(1)
        scale = np.divide(num, den, out=np.zeros_like(num), where=den > 0)
        An[fallback] *= scale[fallback, None, None]
        bn[fallback] *= scale[fallback, None]
    base = orientation_result("linear", prep, params, uniform=single & good, alpha=alpha, extras=extras)
    A, b = to_pixels(An, bn, prep.c, prep.s)
    pred = np.einsum("nij,nmj->nmi", A, prep.p) + b[:, None, :]
    rms = np.sqrt(np.divide((w * ((v - pred) ** 2).sum(-1)).sum(1), safe))
    ok = base.status == STATUS_OK
    A[~ok] = np.nan
    b[~ok] = np.nan
    from ._objective import fit_quality

    fit = np.where(ok, fit_quality(prep.data, A, b), np.nan)
    return replace(base, A=A, b=b, fit=fit, signed=True, residual=np.where(ok, rms, np.nan), cov=None, n_effective=None)
