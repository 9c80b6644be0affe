"""The Rao-Jain orientation objective and the helpers shared by the orientation fits.

The fit ``C`` (thesis eq. 4.27) and the triangle-area sum ``S`` (eq. 4.5-4.6) are
computed here with *unit* vectors: at every cell the observed orientation
``theta_obs`` (modulo pi) and the orientation ``theta_pred`` of the predicted
vector ``A p + b`` span a triangle of area ``|sin(theta_obs - theta_pred)| / 2``.
With weights ``w``::

    S = 1/2 * sum_i w_i |sin(theta_obs_i - theta_pred_i)|
    C = 1 - S / (sum_i w_i / 2) = 1 - sum_i w_i |sin(.)| / sum_i w_i

which is eq. 4.27 (``C = 1 - S / (N^2 / 2)``) for ``N x N`` windows with unit
weights. ``C`` is in ``[0, 1]``; 1 is a perfect fit. A cell where the prediction
is exactly zero (the critical point itself) has no predicted orientation and
contributes ``|sin| = 0``.

The remaining helpers implement the conventions every orientation-only method
(``linear``, ``lm``, ``cmaes``) shares:

* positions are normalised per window, ``p_n = (p - c) / s`` with ``c`` the
  centre of the window's cells and ``s`` half their larger extent, so that the
  optimisers see coordinates in ``[-1, 1]``; results are converted back with
  :func:`to_pixels`;
* the orientation field fixes ``(A, b)`` only up to a non-zero factor of either
  sign, so the returned system is normalised to ``||(A_n, b_n)||_F = 1`` *in the
  normalised coordinates* (then converted to pixels) with its sign chosen to
  agree with the cells' restored directions where the data carry them
  (:func:`normalise_scale`); the methods still report ``signed=False``;
* the ``uniform`` verdict is a model selection on orientations
  (:func:`uniform_test`).
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
from scipy import special

from .._numeric import norm2
from ..errors import FlowPortraitError
from ._data import (
    COLLINEAR_RTOL,
    MIN_CELLS,
    STATUS_OK,
    STATUS_SINGULAR,
    STATUS_TOO_FEW_CELLS,
    FitResult,
    WindowData,
)

__all__ = [
    "fit_quality",
    "abs_sin",
    "area_sum",
    "Prepared",
    "prepare",
    "to_pixels",
    "normalise_scale",
    "uniform_test",
    "orientation_result",
    "orientation_covariance",
    "polish",
    "polish_best",
    "translation_start",
    "noise_weights",
    "orientation_crb",
    "COLLINEAR_RTOL",
    "ORIENTATION_NOISE_FLOOR",
]

#: Orientation residuals below this (radians, per cell) count as exact in the
#: uniform-vs-affine model selection.
ORIENTATION_NOISE_FLOOR = 1e-6


def abs_sin(theta: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """``|sin(theta - angle(pred))|`` for orientations ``theta`` and vectors ``pred``.

    Parameters
    ----------
    theta : (..., M) float
        Observed orientations (any representative modulo pi).
    pred : (..., M, 2) float
        Predicted vectors.

    Returns
    -------
    (..., M) float
        In ``[0, 1]``; 0 where ``pred`` is exactly zero.
    """
    cross = pred[..., 0] * np.sin(theta) - pred[..., 1] * np.cos(theta)
    norm = norm2(pred[..., 0], pred[..., 1])
    return np.divide(np.abs(cross), norm, out=np.zeros_like(norm), where=norm > 0)


def every_cell(w: np.ndarray) -> bool:
    """Whether weights ``w`` use every cell (all positive; true where there are none)."""
    return w.size == 0 or bool(w.min() > 0)


def _clean(data: WindowData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, orientations and weights with non-finite cells given zero weight."""
    p = np.asarray(data.positions, dtype=np.float64)
    th = np.asarray(data.orientation, dtype=np.float64)
    w = np.asarray(data.weights, dtype=np.float64)
    if w.size and w.min() > 0 and w.max() < np.inf and np.isfinite(th.sum()) and np.isfinite(p.sum()):
        return p, th, w  # every cell usable (a finite sum has no NaN or infinite term)
    ok = np.isfinite(p[..., 0])
    ok &= np.isfinite(p[..., 1])
    ok &= np.isfinite(th)
    ok &= w > 0  # False for NaN
    ok &= w < np.inf
    if ok.all():
        return p, th, w
    return np.where(ok[..., None], p, 0.0), np.where(ok, th, 0.0), np.where(ok, w, 0.0)


def fit_quality(data: WindowData, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Fit ``C`` (eq. 4.27) of the systems ``v = A p + b`` to the windows' orientations.

    Parameters
    ----------
    data : WindowData
        ``n`` windows; uses ``positions``, ``orientation`` and ``weights``.
    A : (n, 2, 2) float
        Linear parts, input pixel coordinates.
    b : (n, 2) float
        Offsets.

    Returns
    -------
    C : (n,) float64
        ``1 - sum_w |sin(theta_obs - theta_pred)| / sum_w`` in ``[0, 1]``;
        NaN for windows with no weight or a non-finite system.

    Notes
    -----
    Eq. 4.27 of the thesis, ``C = 1 - S / (N^2 / 2)``, with ``S`` the sum of the
    triangle areas ``|sin| / 2`` between unit observed and unit predicted
    vectors (eq. 4.5-4.6), generalised to cell weights. Independent of the sign
    and scale of ``(A, b)``.

    Examples
    --------
    >>> import numpy as np
    >>> from flowportrait.fits._data import WindowData
    >>> xy = np.stack(np.meshgrid(np.arange(3.0), np.arange(3.0)), -1).reshape(1, 9, 2)
    >>> A = np.array([[[1.0, 0.0], [0.0, -1.0]]]); b = np.array([[-1.0, 1.0]])
    >>> d = WindowData.from_points(xy, xy @ A[0].T + b[0])
    >>> float(fit_quality(d, A, b)[0])
    1.0
    """
    p, th, w = _clean(data)
    A = np.asarray(A, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    pred = np.einsum("nij,nmj->nmi", A, p) + b[:, None, :]
    s = abs_sin(th, pred)
    sw = w.sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = 1.0 - (w * s).sum(1) / sw
    finite = np.isfinite(A).all((1, 2)) & np.isfinite(b).all(1)
    return np.where((sw > 0) & finite, c, np.nan)


def area_sum(params: np.ndarray, pn: np.ndarray, theta: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Rao-Jain area objective ``S`` (eq. 4.5-4.6, unit vectors) for stacks of parameters.

    Parameters
    ----------
    params : (n, L, 6) float
        ``L`` candidate parameter vectors ``(a, b, c, d, e, f)`` per window
        (``A = [[a, b], [c, d]]``, offset ``(e, f)``), in the coordinates of ``pn``.
    pn : (n, M, 2) float
        Cell positions (normalised).
    theta : (n, M) float
        Observed orientations.
    w : (n, M) float
        Weights.

    Returns
    -------
    S : (n, L) float
        ``1/2 sum_i w_i |sin(theta_i - angle(A p_i + b))|``; invariant to a
        non-zero rescaling of each parameter vector.
    """
    return _area_sum(params, pn, np.cos(theta), np.sin(theta), w)


def _area_sum(params, pn, cos_t, sin_t, w):
    """:func:`area_sum` from ``cos theta``, ``sin theta`` (n, M)."""
    n, L, _ = params.shape
    ratio = np.empty((n, L, w.shape[1]))
    for l in range(L):
        vx, vy = _field(params[:, l], pn)
        r = ratio[:, l]
        np.multiply(vx, sin_t, out=r)
        r -= vy * cos_t
        np.abs(r, out=r)
        vx *= vx
        vy *= vy
        vx += vy
        np.sqrt(vx, out=vx)
        r /= np.maximum(vx, 1e-300, out=vx)  # |cross| <= |v|: 0 where v = 0
    return 0.5 * np.matmul(ratio, w[:, :, None])[..., 0]


class Prepared:
    """Per-window normalised data shared by the orientation fits.

    Attributes
    ----------
    p : (n, M, 2)  positions in input pixels (zero where the cell is unusable)
    pn : (n, M, 2) normalised positions ``(p - c) / s``
    c : (n, 2), s : (n,)  the normalisation
    theta : (n, M), w : (n, M)  orientations and weights (0 for unusable cells)
    n_cells : (n,) int64  cells with non-zero weight
    status : (n,) int8  ok / too few cells / singular
    """

    def __init__(self, data: WindowData):
        if not isinstance(data, WindowData):
            raise FlowPortraitError(f"`data` must be a WindowData, got {type(data).__name__}")
        raw_w = np.asarray(data.weights, dtype=np.float64)
        if not (raw_w.size == 0 or raw_w.min() >= 0) and np.any(raw_w[np.isfinite(raw_w)] < 0):
            raise FlowPortraitError("`data.weights` must be non-negative, got negative values")
        p, th, w = _clean(data)
        self.data = data
        self.p, self.theta, self.w = p, th, w
        n, m = w.shape
        every = every_cell(w)
        used = None if every else w > 0
        self.n_cells = np.full(n, m, dtype=np.int64) if every else used.sum(1).astype(np.int64)
        # normalisation by the extent of the window's finite cells
        L, o = data.layout, data.offsets
        if L is not None and o is not None and np.isfinite(L).all() and np.isfinite(o).all():
            # one shared layout: positions = offsets + layout, all finite
            lo = np.asarray(o, dtype=np.float64) + np.asarray(L, dtype=np.float64).min(0)
            hi = np.asarray(o, dtype=np.float64) + np.asarray(L, dtype=np.float64).max(0)
        else:
            finite = np.isfinite(np.asarray(data.positions, dtype=np.float64)).all(-1)
            big = np.where(finite[..., None], p, np.nan)
            with np.errstate(invalid="ignore"):
                lo = np.nanmin(np.where(np.isnan(big), np.inf, big), axis=1)
                hi = np.nanmax(np.where(np.isnan(big), -np.inf, big), axis=1)
            empty = ~finite.any(1)
            lo[empty] = 0.0
            hi[empty] = 0.0
        self.c = (lo + hi) / 2.0
        half = (hi - lo).max(1) / 2.0
        self.s = np.where(half > 0, half, 1.0)
        pn = np.empty_like(p)
        for i in range(2):  # by component: the centre a scalar along each window's cells
            np.subtract(p[..., i], self.c[:, i, None], out=pn[..., i])
        pn /= self.s[:, None, None]
        self.pn = pn if every else np.where(used[..., None], pn, 0.0)
        # status: too few cells, collinear cells
        status = np.full(n, STATUS_OK, dtype=np.int8)
        status[self.n_cells < MIN_CELLS] = STATUS_TOO_FEW_CELLS
        sw = w.sum(1)
        safe = np.where(sw > 0, sw, 1.0)
        # the weighted position covariance from the raw moments (positions normalised to [-1, 1])
        x, y = self.pn[..., 0], self.pn[..., 1]
        wx, wy = w * x, w * y
        mx, my = wx.sum(1) / safe, wy.sum(1) / safe
        Sxx = (wx * x).sum(1) / safe - mx * mx
        Sxy = (wx * y).sum(1) / safe - mx * my
        Syy = (wy * y).sum(1) / safe - my * my
        tr = Sxx + Syy
        det = Sxx * Syy - Sxy**2
        # det / (tr/2)^2 = 4 l1 l2 / (l1 + l2)^2: 0 for collinear, 1 for isotropic
        iso = np.divide(4.0 * det, tr * tr, out=np.zeros_like(tr), where=tr > 0)
        status[(status == STATUS_OK) & (iso <= COLLINEAR_RTOL)] = STATUS_SINGULAR
        self.status = status
        self.good = status == STATUS_OK


    @cached_property
    def cs(self) -> tuple[np.ndarray, np.ndarray]:
        """``(cos theta, sin theta)``, each (n, M)."""
        return np.cos(self.theta), np.sin(self.theta)

    @cached_property
    def cs2(self) -> tuple[np.ndarray, np.ndarray]:
        """``(cos 2 theta, sin 2 theta)``, each (n, M)."""
        c, s = self.cs
        c2 = c * c
        c2 -= s * s
        s2 = 2.0 * c
        s2 *= s
        return c2, s2

    @cached_property
    def doubled_sums(self) -> tuple[np.ndarray, np.ndarray]:
        """``(sum w cos 2 theta, sum w sin 2 theta)``, each (n,)."""
        c2, s2 = self.cs2
        return (self.w * c2).sum(1), (self.w * s2).sum(1)

    @cached_property
    def monomials(self) -> np.ndarray:
        """(n, 6, M) ``(1, x, y, x^2, xy, y^2)`` of the normalised positions."""
        return _monomials(self.pn)


def prepare(data: WindowData) -> Prepared:
    """Validate ``data`` and build the per-window normalisation (see :class:`Prepared`)."""
    return Prepared(data)


def to_pixels(An: np.ndarray, bn: np.ndarray, c: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Convert systems fitted in normalised coordinates ``p_n = (p - c) / s`` to pixels.

    ``A_n p_n + b_n = (A_n / s) p + (b_n - A_n c / s)``.
    """
    A = An / s[:, None, None]
    b = bn - np.einsum("nij,nj->ni", A, c)
    return A, b


def normalise_scale(params: np.ndarray, prep: Prepared) -> np.ndarray:
    """Fix the arbitrary scale and sign of orientation-only parameter vectors.

    Parameters
    ----------
    params : (n, 6) float
        ``(a, b, c, d, e, f)`` in normalised coordinates.
    prep : Prepared

    Returns
    -------
    (n, 6) float
        Unit Euclidean norm; the sign makes ``sum_i w_i (A p_i + b) . v_i >= 0``
        for the cells' restored vectors ``v_i`` (the direction the data carry),
        and where that sum is zero (no vectors) makes the largest-magnitude
        entry positive.
    """
    return _normalise_scale(params, prep)[0]


def unit_rows(x) -> np.ndarray:
    """A copy of parameter vectors ``x`` (n, 6) scaled to unit Euclidean norm (zero rows stay zero)."""
    x = np.array(x, dtype=np.float64, copy=True)
    nrm = np.linalg.norm(x, axis=1)
    x /= np.where(nrm > 0, nrm, 1.0)[:, None]
    return x


def _scale_sign(out, px, py, prep) -> np.ndarray:
    """(n,) the sign of :func:`normalise_scale` for unit-norm ``out`` (n, 6) whose predicted field is ``px, py``."""
    v = np.asarray(prep.data.vectors, dtype=np.float64)
    if not np.isfinite(v.sum()):  # (a finite sum has no NaN or infinite term)
        v = np.where(np.isfinite(v), v, 0.0)
    agree = px * v[..., 0]
    agree += py * v[..., 1]
    agree *= prep.w
    agree = agree.sum(1)
    big = out[np.arange(out.shape[0]), np.abs(out).argmax(1)]
    return np.where(agree != 0, np.sign(agree), np.where(big < 0, -1.0, 1.0))


def _normalise_scale(params, prep):
    """:func:`normalise_scale`, and the predicted field ``(vx, vy)`` (n, M) of the result at ``prep.pn``."""
    out = unit_rows(params)
    px, py = _field(out, prep.pn)
    sign = _scale_sign(out, px, py, prep)
    # a sign flip is exact: the field of -x is -(the field of x)
    return out * sign[:, None], px * sign[:, None], py * sign[:, None]


def _normalise_state(params, prep, st, has, ok):
    """:func:`_normalise_scale` and the residuals of :func:`orientation_result` with a state ``st`` for the windows ``has``.

    Those windows' parameters are unit-norm, so their predicted field is
    taken from the state (the field of the sign-normalised result is the
    same up to rounding, and exactly its negative where the sign flips:
    ``r`` changes sign, its gradient ``gx, gy`` does not); the other
    windows are evaluated.
    """
    has = has & ok
    out = unit_rows(params)
    _, r, gx, gy, rho, v2, vx, vy = st
    rest = np.flatnonzero(~has)
    if rest.size:
        r, gx, gy, rho, v2, vx, vy = (a.copy() for a in (r, gx, gy, rho, v2, vx, vy))
        c, sn = prep.cs
        vx[rest], vy[rest] = _field(out[rest], prep.pn[rest])
        r[rest], gx[rest], gy[rest], v2[rest], _ = _residuals(vx[rest], vy[rest], c[rest], sn[rest])
        rho[rest] = _rho(v2[rest], prep.w[rest])
    sign = _scale_sign(out, vx, vy, prep)
    flip = np.flatnonzero(sign < 0)
    if flip.size:
        r = r.copy()
        r[flip] *= -1.0  # r is odd in the field, its gradient even
    return out * sign[:, None], r, gx, gy, v2, rho


def _field(x, pn):
    """The predicted field ``(vx, vy)`` (n, M) of parameters ``x`` (n, 6) at positions ``pn`` (n, M, 2)."""
    X, Y = pn[..., 0], pn[..., 1]
    vx = x[:, 0, None] * X
    vx += x[:, 1, None] * Y
    vx += x[:, 4, None]
    vy = x[:, 2, None] * X
    vy += x[:, 3, None] * Y
    vy += x[:, 5, None]
    return vx, vy


def uniform_test(prep: Prepared, sin_affine: np.ndarray, alpha: float = 0.01, inflation=None) -> tuple[np.ndarray, np.ndarray]:
    """Model selection: is a single orientation as good as the affine orientation model?

    Parameters
    ----------
    prep : Prepared
    sin_affine : (n, M) float
        ``sin(theta_obs - theta_pred)`` (or its absolute value) of the affine fit.
    alpha : float
        Significance level.
    inflation : (n,) float, optional
        Variance inflation ``f`` of spatially correlated residuals
        (:mod:`flowportrait.fits._ncells`): the test then uses ``F / f``
        against ``F(4, 2 m / (f + 1) - 5)``. Default 1 (independent cells).

    Returns
    -------
    uniform : (n,) bool
    F : (n,) float
        The F statistic (before the inflation correction).

    Notes
    -----
    The constant model is the weighted doubled-angle mean orientation
    ``theta_c = 1/2 atan2(sum w sin 2theta, sum w cos 2theta)``, which minimises
    ``RSS_0 = sum w sin^2(theta - theta_c)`` (1 parameter). The affine model
    has 5 free parameters (6 up to scale), ``RSS_1 = sum w sin^2(theta -
    theta_pred)``. Weights are rescaled to count as cells (``m`` cells with
    weight). With ``RSS_1`` floored at ``(m - 5) * ORIENTATION_NOISE_FLOOR^2``
    (exact fits), the window is uniform when::

        F = ((RSS_0 - RSS_1) / 4) / (RSS_1 / (m - 5)) < F_{1 - alpha}(4, m - 5)

    i.e. when the affine model does not explain significantly more of the
    orientation variation than a translation. With spatially correlated
    residuals (inflation ``f``) the numerator's four squared projections each
    carry ``f`` times the variance, so ``F / f`` is tested; the residual
    variance in the denominator is estimated from ``m / sum_h rho(h)^2``
    effective cells, ``sum_h rho^2 = 1 + (f - 1) / 2`` for a Gaussian
    correlation (``1 + (f - 1) / 4`` for an exponential one: the Gaussian,
    the fewest degrees of freedom of the family, is taken), so ``df2 = 2 m /
    (f + 1) - 5`` (``m - 5`` for independent cells). With ``m <= 5`` cells the
    affine model fits exactly and the window is uniform only when ``RSS_0`` is
    itself below the floor. A noise-free window far from its critical point
    (Tables 4.1-4.2: the saddle at (-30, -30) seen through a 4x4 window) has
    ``RSS_1 ~ 0 < RSS_0`` and is not uniform.
    """
    w = prep.w
    m = prep.n_cells.astype(np.float64)
    sw = w.sum(1)
    scale = np.divide(m, sw, out=np.zeros_like(sw), where=sw > 0)
    C2, S2 = prep.doubled_sums
    # sin^2(theta - theta_c) = (1 - cos 2(theta - theta_c)) / 2, cos 2 theta_c = C2 / R, sin 2 theta_c = S2 / R
    R = np.hypot(C2, S2)
    rss0 = np.maximum(0.5 * (sw - R), 0.0) * scale
    rss1 = (w * np.asarray(sin_affine) ** 2).sum(1) * scale
    df2 = m - 5
    floor2 = ORIENTATION_NOISE_FLOOR**2
    denom = np.maximum(rss1, np.maximum(df2, 1) * floor2) / np.maximum(df2, 1)
    F = np.maximum(rss0 - rss1, 0.0) / 4.0 / denom
    f = np.ones_like(m) if inflation is None else np.asarray(inflation, dtype=np.float64)
    # degrees of freedom of the residual variance from correlated cells: m / sum_h rho(h)^2,
    # with sum_h rho^2 = 1 + (f - 1) / 2 for a Gaussian correlation (the largest of the
    # exponential-to-Gaussian family of the inflation estimate; 1 + (f - 1) / 4 exponential)
    df2_eff = np.where(df2 >= 1, np.maximum(2.0 * m / (f + 1.0) - 5, 1), 1)
    # F_{1 - alpha}(4, df2): scipy.stats.f.isf(alpha, 4, df2), once per distinct df2 (windows of
    # one size with independent residuals share it)
    dfs, which = np.unique(df2_eff, return_inverse=True)
    fcrit = special.fdtri(4, dfs, 1.0 - alpha)[which.reshape(df2_eff.shape)]
    uniform = np.where(df2 >= 1, F / f < fcrit, rss0 <= np.maximum(m, 1) * floor2)
    return uniform & prep.good, F


def orientation_result(
    name: str,
    prep: Prepared,
    params: np.ndarray,
    *,
    status: np.ndarray | None = None,
    uniform: np.ndarray | None = None,
    alpha: float = 0.01,
    extras: dict | None = None,
    state=None,
) -> FitResult:
    """Assemble the :class:`FitResult` of an orientation-only fit.

    ``params`` (n, 6) are in normalised coordinates; they are scale/sign
    normalised (:func:`normalise_scale`), converted to pixels, and the fit
    ``C``, residual (weighted mean ``|sin|``) and uniform verdict computed.
    Windows whose status is not ok get NaN ``A``, ``b``, fit and residual.
    ``state``: ``(state, has)`` from :func:`polish_best` (``full=True``) when
    ``params`` is its result: the windows ``has`` reuse its predicted field
    and residuals (those of unit-norm parameters) instead of evaluating them again.
    """
    status = prep.status.copy() if status is None else status
    good = status == STATUS_OK
    finite = np.isfinite(params).all(1)
    params = np.where(good[:, None] & finite[:, None], params, 0.0)
    if state is None:
        params, vx, vy = _normalise_scale(params, prep)
        # one evaluation of the predicted field for the fit, the covariance and the uniform test
        r, gx, gy, v2, nrm = _residuals(vx, vy, *prep.cs)
        rho = _rho(v2, prep.w)
    else:
        params, r, gx, gy, v2, rho = _normalise_state(params, prep, state[0], state[1], good & finite)
    An = params[:, :4].reshape(-1, 2, 2)
    bn = params[:, 4:]
    A, b = to_pixels(An, bn, prep.c, prep.s)
    s = np.abs(r)
    s[v2 <= 0] = 0.0  # no predicted orientation at a zero prediction
    sw = prep.w.sum(1)
    resid = np.divide((prep.w * s).sum(1), sw, out=np.full_like(sw, np.nan), where=sw > 0)
    fit = 1.0 - resid
    cov, infl = _orientation_covariance(prep, params, good, r, gx, gy, rho)
    # the affine model's residuals weighted by their precisions (a translation has rho = 1)
    uni_test, F = uniform_test(prep, s * np.sqrt(rho), alpha, infl)
    uniform = uni_test if uniform is None else (uniform | uni_test)
    A[~good] = np.nan
    b[~good] = np.nan
    fit = np.where(good, fit, np.nan)
    resid = np.where(good, resid, np.nan)
    extras = dict(extras or {})
    extras.setdefault("F_uniform", F)
    return FitResult(
        method=name,
        A=A,
        b=b,
        fit=fit,
        status=status.astype(np.int8),
        signed=False,
        uniform=np.asarray(uniform & good, dtype=bool),
        n_cells=prep.n_cells,
        residual=resid,
        cov=cov,
        extras=extras,
        n_effective=np.where(good, prep.n_cells / infl, np.nan),
    )


def _sin_grad(params, pn, c, sn):
    """Residuals ``r = sin(theta - theta_pred)`` and ``dr/dv`` (``gx, gy``), each (n, M).

    The Jacobian in the parameters is ``(gx x, gx y, gy x, gy y, gx, gy)``;
    it is never formed (see :func:`_normal_equations`).
    """
    return _residuals(*_field(params, pn), c, sn)[:3]


def _residuals(vx, vy, c, sn):
    """``r = sin(theta - theta_pred)``, ``dr/dv`` (``gx, gy``), ``|v|^2`` and ``max(|v|, 1e-150)`` of a predicted field."""
    r, v2, nrm = _sin_residuals(vx, vy, c, sn)
    return (r,) + _sin_gradient(r, vx, vy, nrm, c, sn) + (v2, nrm)


def _sin_residuals(vx, vy, c, sn):
    """:func:`_residuals` without the gradient: ``r``, ``|v|^2`` and ``max(|v|, 1e-150)``."""
    v2 = vx * vx
    v2 += vy * vy
    nrm = np.sqrt(np.maximum(v2, 1e-300))
    r = vx * sn
    r -= vy * c
    r /= nrm
    return r, v2, nrm


def _sin_gradient(r, vx, vy, nrm, c, sn):
    """``dr/dv`` (``gx, gy``) of :func:`_residuals` from its residuals ``r`` and norms."""
    gx = r * vx
    gx /= nrm
    np.subtract(sn, gx, out=gx)
    gx /= nrm
    gy = r * vy
    gy /= nrm
    np.add(c, gy, out=gy)
    np.negative(gy, out=gy)
    gy /= nrm
    return gx, gy


def noise_weights(params, pn, w):
    """(n, M) relative precisions ``rho_i = |v_i|^2 / G`` of the orientations under isotropic vector noise.

    A vector ``v`` seen with isotropic errors of standard deviation ``sigma``
    has an orientation error of standard deviation ``sigma / |v|``: the cells
    where the predicted field is slow (near the critical point) carry noisier
    orientations. The likelihood of the orientations, with ``sigma`` profiled
    out, is maximised by minimising ``sum w rho sin^2(theta - theta_pred)``
    with ``rho = |v_pred|^2 / G`` and ``G`` the weighted *geometric* mean of
    ``|v_pred|^2`` (the log-likelihood is ``-(m/2) log sum w (n_obs . v)^2 +
    sum w log |v|``, invariant to the arbitrary scale of ``(A, b)``); with
    ``G`` geometric, ``sum w log rho = 0`` and re-weighting iterations at fixed
    ``rho`` have the maximum-likelihood estimating equation (the derivative of
    ``rho`` averages out). ``|v|^2`` is floored at ``1e-12`` of its window
    maximum.
    """
    vx, vy = _field(params, pn)
    return _rho(vx * vx + vy * vy, w)


def _rho(v2, w):
    """``v2 / G`` with ``G`` the ``w``-weighted geometric mean of ``v2`` (floored at 1e-12 of the maximum)."""
    v2 = np.maximum(v2, np.maximum(1e-12 * v2.max(1, keepdims=True), 1e-300))
    sw = w.sum(1)
    lg = np.divide((w * np.log(v2)).sum(1), sw, out=np.zeros_like(sw), where=sw > 0)
    return v2 * np.exp(-lg)[:, None]


def _ml_objective(x, pn, c, sn, w):
    """``sum w rho r^2``, the residuals ``r``, ``dr/dv`` and ``rho`` (one pass over the predicted field)."""
    return _ml_eval(x, pn, c, sn, w)[:5]


def _ml_eval(x, pn, c, sn, w, n_cells=None):
    """The state of ``x``: :func:`_ml_objective`, then ``|v|^2`` and the predicted field ``vx``, ``vy``, a list of (n, ...) arrays.

    ``n_cells`` (n,): where given, the gradient ``gx, gy`` is computed only in
    the rows that the polish or the covariance can read it from, those whose
    objective is not at the noise floor of either (with a margin of 2), and
    is NaN in the others.
    """
    vx, vy = _field(x, pn)
    if n_cells is None:
        r, gx, gy, v2, _ = _residuals(vx, vy, c, sn)
        rho = _rho(v2, w)
        return [(w * rho * r * r).sum(1), r, gx, gy, rho, v2, vx, vy]
    r, v2, nrm = _sin_residuals(vx, vy, c, sn)
    rho = _rho(v2, w)
    f = (w * rho * r * r).sum(1)
    # the floors of _polish (live: f > n floor^2) and _orientation_covariance
    # (exact: (m / sum w) f <= max(m, 1) floor^2), halved; NaN needs the gradient
    m = n_cells.astype(np.float64)
    sw = w.sum(1)
    scale = np.divide(m, sw, out=np.zeros_like(sw), where=sw > 0)
    floor2 = ORIENTATION_NOISE_FLOOR**2
    rows = np.flatnonzero(~((f <= 0.5 * m * floor2) & (scale * f <= 0.5 * np.maximum(m, 1) * floor2)))
    if rows.size == f.size:
        gx, gy = _sin_gradient(r, vx, vy, nrm, c, sn)
    else:
        gx, gy = np.full_like(r, np.nan), np.full_like(r, np.nan)
        if rows.size:
            gx[rows], gy[rows] = _sin_gradient(r[rows], vx[rows], vy[rows], nrm[rows], c[rows], sn[rows])
    return [f, r, gx, gy, rho, v2, vx, vy]


# (row of J, monomial of (x, y, 1)) of the six parameters; monomials (1, x, y, x^2, xy, y^2)
_COMP = np.array([0, 0, 1, 1, 0, 1])  # gx or gy
_MONO = np.array([1, 2, 1, 2, 0, 0])  # x, y or 1 (index into (1, x, y))
_PROD = np.array([[0, 1, 2], [1, 3, 4], [2, 4, 5]])  # monomial index of (1, x, y)_i (1, x, y)_j
_PAIR = np.array([[0, 1], [1, 2]])  # (comp_i, comp_j) -> moment row: xx, xy, yy


def _monomials(pn):
    """(n, 6, M) ``(1, x, y, x^2, xy, y^2)`` of positions ``pn`` (n, M, 2), each monomial contiguous."""
    x, y = pn[..., 0], pn[..., 1]
    Q = np.empty((x.shape[0], 6, x.shape[1]))
    Q[:, 0] = 1.0
    Q[:, 1] = x
    Q[:, 2] = y
    np.multiply(x, x, out=Q[:, 3])
    np.multiply(x, y, out=Q[:, 4])
    np.multiply(y, y, out=Q[:, 5])
    return Q


def _normal_equations(w, r, gx, gy, Q):
    """``J^T W J`` (n, 6, 6) and ``J^T W r`` (n, 6) from weighted moments, without the (n, M, 6) Jacobian.

    The Jacobian rows are ``(gx x, gx y, gy x, gy y, gx, gy)``; ``Q`` (n, 6, M)
    the monomials ``(1, x, y, x^2, xy, y^2)`` (:func:`_monomials`). ``r=None``: ``J^T W J`` only.
    """
    n, m = w.shape
    Z = np.empty((n, 5 if r is not None else 3, m))
    wgx, wgy = w * gx, w * gy
    np.multiply(wgx, gx, out=Z[:, 0])
    np.multiply(wgx, gy, out=Z[:, 1])
    np.multiply(wgy, gy, out=Z[:, 2])
    if r is not None:
        wr = w * r
        np.multiply(wr, gx, out=Z[:, 3])
        np.multiply(wr, gy, out=Z[:, 4])
    S = np.matmul(Z, np.swapaxes(Q, 1, 2))  # (n, 5, 6): the xx, xy, yy moments, then those of r gx and r gy
    H = S[:, _PAIR[_COMP[:, None], _COMP[None, :]], _PROD[_MONO[:, None], _MONO[None, :]]]
    if r is None:
        return H, None
    g = S[:, 3 + _COMP, _MONO]
    return H, g


def polish(prep: Prepared, params: np.ndarray, good: np.ndarray, iterations: int = 8) -> np.ndarray:
    """Batched Levenberg-Marquardt steps on the orientation likelihood from ``params``.

    Minimises ``sum w rho sin^2(theta - theta_pred)`` with the precisions
    ``rho`` of :func:`noise_weights` (recomputed at every iterate: the
    maximum-likelihood orientation fit under isotropic vector noise), for all
    windows at once: each step solves the 6 x 6 damped normal equations at
    fixed ``rho`` on the unit sphere's tangent space (the scale is not a
    parameter) and is kept only where it lowers the objective (else the
    damping grows); a window stops when its objective is at the noise floor or
    no longer falls. Returns unit-norm parameters; windows not ``good`` are
    returned unchanged.
    """
    x = unit_rows(params)
    idx = np.flatnonzero(good)
    if idx.size:
        c, sn = prep.cs
        x[idx] = _polish(prep.pn[idx], c[idx], sn[idx], prep.w[idx], prep.monomials[idx], prep.n_cells[idx],
                         x[idx], iterations)[0]
    return x


def _polish(pn, c, sn, w, Q, n_cells, x, iterations, state=None):
    """:func:`polish` of every window given (unit-norm or zero ``x``); returns ``x`` and its state (:func:`_ml_eval`).

    ``state``: the state of ``x`` when at hand (its arrays are updated in place).
    """
    x = x.copy()
    nrm = np.linalg.norm(x, axis=1)
    st = _ml_eval(x, pn, c, sn, w) if state is None else state
    f, r, gx, gy, rho = st[:5]
    floor = n_cells * ORIENTATION_NOISE_FLOOR**2
    live = (nrm > 0) & (f > floor)
    lam = np.full(x.shape[0], 1e-3)
    eye = np.eye(6)
    for _ in range(iterations):
        idx = np.flatnonzero(live)
        if idx.size == 0:
            break
        xi = x[idx]
        H, g = _normal_equations(w[idx] * rho[idx], r[idx], gx[idx], gy[idx], Q[idx])
        uu = xi[:, :, None] * xi[:, None, :]
        scale = np.maximum(np.trace(H, axis1=1, axis2=2) / 6.0, 1e-12)
        Hd = H + ((lam[idx] + 1e-12) * scale)[:, None, None] * eye + uu * scale[:, None, None]
        with np.errstate(all="ignore"):
            step = -np.linalg.solve(Hd, g[..., None])[..., 0]
        step -= (step * xi).sum(1)[:, None] * xi
        xn = xi + step
        xn /= np.maximum(np.linalg.norm(xn, axis=1), 1e-300)[:, None]
        new = _ml_eval(xn, pn[idx], c[idx], sn[idx], w[idx])
        fn = new[0]
        better = np.isfinite(fn) & (fn < f[idx])
        b = idx[better]
        gain = (f[b] - fn[better]) / np.maximum(f[b], 1e-300)
        x[b] = xn[better]
        for a, v in zip(st, new):
            a[b] = v[better]
        lam[idx] = np.where(better, lam[idx] / 10.0, lam[idx] * 10.0)
        live[b[(gain < 1e-9) | (fn[better] <= floor[b])]] = False
        live &= lam < 1e8
    return x, st


def translation_start(prep: Prepared) -> np.ndarray:
    """(n, 6) unit parameters of the pure translation along each window's mean orientation.

    The start that suits a far critical point: there the field is nearly a
    translation and the first Gauss-Newton step from it solves the
    first-order problem ``theta - theta_c ~ n_c . A p`` directly.
    """
    C2, S2 = prep.doubled_sums
    thc = 0.5 * np.arctan2(S2, C2)
    x = np.zeros((C2.shape[0], 6))
    x[:, 4], x[:, 5] = np.cos(thc), np.sin(thc)
    return x


def polish_best(prep: Prepared, starts, good: np.ndarray, iterations: int = 8, state=None, full: bool = False):
    """:func:`polish` from every start in ``starts`` ((n, 6) each); the lowest objective per window.

    A window that a start already fits exactly (at the noise floor) is not
    polished from the later starts. ``state``: the state (:func:`_ml_eval`,
    arrays over every window) of the first start once normalised to unit
    norm, where the caller has it (its arrays are updated in place). ``full=True`` also returns the state of
    the result and the windows (n,) bool that have one (for
    :func:`orientation_result`; None and no windows when none was polished).
    """
    c, sn = prep.cs
    n = prep.w.shape[0]
    floor = prep.n_cells * ORIENTATION_NOISE_FLOOR**2
    best, best_f, best_st = None, None, None
    todo = good.copy()
    for t, x0 in enumerate(starts):
        x = unit_rows(x0)
        idx = np.flatnonzero(todo)  # only these are polished and compared
        if best is None:
            best, best_f = x, np.full(x.shape[0], np.inf)
        if idx.size == 0:
            continue
        st0 = None
        if t == 0 and state is not None:  # the caller's arrays, updated in place
            st0 = list(state) if idx.size == n else [a[idx] for a in state]
        if idx.size == n:
            xs, st = _polish(prep.pn, c, sn, prep.w, prep.monomials, prep.n_cells, x, iterations, st0)
        else:
            xs, st = _polish(prep.pn[idx], c[idx], sn[idx], prep.w[idx], prep.monomials[idx], prep.n_cells[idx],
                             x[idx], iterations, st0)
        f = st[0]
        take = f < best_f[idx]
        best[idx[take]] = xs[take]
        best_f[idx[take]] = f[take]
        if full:
            if best_st is None and idx.size == n and take.all():
                best_st = st
            else:
                if best_st is None:
                    best_st = [np.zeros((n,) + a.shape[1:]) for a in st]
                rows = idx[take]
                for a, v in zip(best_st, st):
                    a[rows] = v[take]
        todo = todo & (best_f > floor)
    if not full:
        return best
    return best, best_st, np.isfinite(best_f)


def orientation_covariance(prep: Prepared, params: np.ndarray, good: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Covariance of ``A`` (pixels, up to the fit's scale) of orientation-only fits.

    Parameters
    ----------
    prep : Prepared
    params : (n, 6) float
        Unit-norm ``(a, b, c, d, e, f)`` in normalised coordinates.
    good : (n,) bool

    Returns
    -------
    cov : (n, 4, 4) float64
        Covariance of ``A.ravel()`` in input pixels, NaN where not ``good``.
    inflation : (n,) float64
        Variance inflation ``f`` of the orientation residuals.

    Notes
    -----
    Gauss-Newton on the residuals ``r_i = sin(theta_i - theta_pred_i)`` at the
    solution, weighted by their precisions ``rho_i`` (:func:`noise_weights`):
    with the Jacobian ``J`` (``m x 6``) of ``r``, ``W = diag(w rho)`` and
    ``sigma^2 = sum w rho r^2 / (m - 5)`` (weights as counts; 5 free
    parameters, the scale is not one), ``Cov = f sigma^2 (J^T W J)^+``. ``r`` does not change along
    ``params`` itself (the scale), so ``J^T W J`` is singular in that
    direction and the pseudo-inverse is the inverse on the unit sphere's
    tangent space, ``(H + u u^T)^-1 - u u^T``. ``f`` is the variance
    inflation of the residuals' spatial autocorrelation
    (:mod:`flowportrait.fits._ncells`). ``A = A_n / s`` gives the pixel
    covariance ``Cov(A_n) / s^2``. A window that the system fits exactly (mean
    ``|sin|`` below ``ORIENTATION_NOISE_FLOOR``) gets a zero covariance.
    """
    r, gx, gy, v2, _ = _residuals(*_field(params, prep.pn), *prep.cs)
    return _orientation_covariance(prep, params, good, r, gx, gy, _rho(v2, prep.w))


def _orientation_covariance(prep, P, good, r, gx, gy, rho):
    """:func:`orientation_covariance` from the residuals ``r``, their gradients and precisions at ``P``."""
    from ._lsq import _layout
    from ._ncells import inflation

    w = prep.w
    n = w.shape[0]
    m = prep.n_cells.astype(np.float64)
    sw = w.sum(1)
    scale = np.divide(m, sw, out=np.zeros_like(sw), where=sw > 0)
    ws = w * rho * scale[:, None]
    rss = (ws * r * r).sum(1)
    exact = rss <= np.maximum(m, 1) * ORIENTATION_NOISE_FLOOR**2
    # an exact fit has a zero covariance and no inflation: only the others are computed
    cov = np.zeros((n, 4, 4))
    infl = np.ones(n)
    idx = np.flatnonzero(good & ~exact)
    if idx.size:
        sub = slice(None) if idx.size == n else idx
        ws, r, gx, gy, rho, P = ws[sub], r[sub], gx[sub], gy[sub], rho[sub], P[sub]
        H, _ = _normal_equations(ws, None, gx, gy, prep.monomials[sub])
        _, layout = _layout(prep.data)
        infl[idx] = inflation((r * np.sqrt(rho))[..., None], w[sub] > 0, layout)
        sigma2 = rss[idx] / np.maximum(m[idx] - 5, 1)
        uu = P[:, :, None] * P[:, None, :]
        # inverse on the tangent space; a direction the data do not fix (a
        # near-zero eigenvalue) gets a huge variance, not a pseudo-inverse's zero
        Hs = np.where(np.isfinite(H).all((1, 2))[:, None, None], H, 0.0)
        tr = np.trace(Hs, axis1=1, axis2=2) / 6.0
        Hi = _floored_inverse(Hs + uu * np.where(tr > 0, tr, 1.0)[:, None, None])
        Hi -= uu / np.where(tr > 0, tr, 1.0)[:, None, None]
        cov[idx] = (sigma2 * infl[idx])[:, None, None] * Hi[:, :4, :4] / (prep.s[idx] ** 2)[:, None, None]
    cov[~good] = np.nan
    return cov, infl


def _floored_inverse(H):
    """Inverses of symmetric positive semi-definite matrices (n, k, k), eigenvalues floored at 1e-12 of the largest.

    Where the 1-norm condition bound ``||H||_1 ||H^-1||_1`` (at least the
    2-norm condition number) is below 1e10 no eigenvalue reaches the floor and
    the plain inverse is the floored one; the other matrices go through their
    eigen-decomposition.
    """
    out = np.empty_like(H)
    todo = np.ones(H.shape[0], dtype=bool)
    easy = np.flatnonzero((np.diagonal(H, axis1=1, axis2=2) > 0).all(1))
    if easy.size:
        try:
            with np.errstate(all="ignore"):
                inv = np.linalg.inv(H[easy])
                bound = np.abs(H[easy]).sum(1).max(1) * np.abs(inv).sum(1).max(1)
        except np.linalg.LinAlgError:  # an exactly singular matrix among them
            inv = bound = None
        if inv is not None:
            ok = np.isfinite(bound) & (bound < 1e10)
            out[easy[ok]] = inv[ok]
            todo[easy[ok]] = False
    hard = np.flatnonzero(todo)
    if hard.size:
        lam, V = np.linalg.eigh(H[hard])
        lam = np.maximum(lam, np.maximum(1e-12 * lam[:, -1:], 1e-280))
        out[hard] = np.einsum("nik,nk,njk->nij", V, 1.0 / lam, V)
    return out


def orientation_crb(data: WindowData, A, b, sigma) -> np.ndarray:
    """Cramer-Rao bound on ``A`` for orientations of ``v = A p + b`` seen with isotropic vector noise.

    Parameters
    ----------
    data : WindowData
        ``n`` windows (positions and weights; the orientations are not used).
    A : (n, 2, 2), b : (n, 2)
        The true systems, input pixels.
    sigma : (n,) or float
        Standard deviation of the noise of each vector component (px / frame).

    Returns
    -------
    (n, 4, 4) float64
        The smallest covariance of ``A.ravel()`` (pixels) that an unbiased
        estimator from the orientations alone can reach, in the gauge of the
        orientation fits (``(A_n, b_n)`` of the window's normalised
        coordinates known up to scale; the scale direction removed).

    Notes
    -----
    The orientation of ``v + e``, ``e ~ N(0, sigma^2 I)``, is ``theta + n . e
    / |v|`` to first order (``n`` the unit normal of ``v``): its variance is
    ``sigma^2 / |v|^2``, and its derivative in the parameters ``beta = (a, b,
    c, d, e, f)`` is ``(n_x x, n_x y, n_y x, n_y y, n_x, n_y) / |v|``. The
    ``|v|`` cancel in the Fisher information::

        I = (1 / sigma^2) sum_i w_i r_i r_i^T,   r_i = (n_x x, n_x y, n_y x, n_y y, n_x, n_y)_i

    (the normal matrix of the orientation condition at the true
    orientations). ``I beta = 0`` (the scale is not observable); the bound is
    the pseudo-inverse of ``I`` on the complement of ``beta``, computed in the
    window's normalised coordinates and converted to pixels as the fits'
    covariances are (``Cov(A) = Cov(A_n) / s^2``). Where the critical point is
    far, ``n`` varies little over the window and the component of ``A`` along
    the flow is known only through that variation.
    """
    prep = prepare(data)
    A = np.asarray(A, dtype=np.float64).reshape(-1, 2, 2)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 2)
    n = A.shape[0]
    sig = np.broadcast_to(np.asarray(sigma, dtype=np.float64), (n,))
    An = A * prep.s[:, None, None]
    bn = b + np.einsum("nij,nj->ni", A, prep.c)
    beta = np.concatenate([An.reshape(n, 4), bn], 1)
    v = np.einsum("nij,nmj->nmi", An, prep.pn) + bn[:, None, :]
    th = np.arctan2(v[..., 1], v[..., 0])
    nx, ny = -np.sin(th), np.cos(th)
    x, y = prep.pn[..., 0], prep.pn[..., 1]
    R = np.stack([nx * x, nx * y, ny * x, ny * y, nx, ny], 1)
    info = np.matmul(R * prep.w[:, None, :], np.swapaxes(R, 1, 2)) / np.maximum(sig * sig, 1e-300)[:, None, None]
    u = beta / np.maximum(np.linalg.norm(beta, axis=1), 1e-300)[:, None]
    P = np.eye(6) - u[:, :, None] * u[:, None, :]
    C = np.linalg.pinv(P @ info @ P, rcond=1e-12, hermitian=True)
    return C[:, :4, :4] / (prep.s**2)[:, None, None]
