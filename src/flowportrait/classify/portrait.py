"""Phase-portrait classification (METHOD 5; thesis 3.3, 4.3.3, Fig. 4.16-4.17)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import lru_cache

import numpy as np
from scipy import special

from .._numeric import einsum, solve
from .._validate import check_float_range, check_stack
from ..errors import InputError
from ..fits._data import STATUS_OK, FitResult, critical_points
from ._types import (
    CCW,
    CENTER,
    CW,
    DEGENERATE,
    IMPROPER_NODE,
    NEUTRAL,
    NODE,
    PORTRAIT_TYPES,
    ROTATION_NAMES,
    SADDLE,
    SPIRAL,
    STABILITY_NAMES,
    STABLE,
    STAR_NODE,
    STILL,
    UNIFORM,
    UNDETERMINED_NAME,
    UNKNOWN,
    UNSTABLE,
)

__all__ = ["Tolerances", "Portraits", "classify", "classify_matrices", "classify_types", "window_geometry",
           "vector_bound"]


@dataclass(frozen=True)
class Tolerances:
    """Scale-free tolerances for the exact-equality types.

    A quantity counts as zero when it is below its relative tolerance *or*
    (when the fit gives the covariance of ``A``) within ``z`` standard errors
    of zero. With ``A`` of eigenvalues ``l1, l2``:

    Attributes
    ----------
    degenerate : float
        ``|det A| <= degenerate * ||A||_F^2 / 2`` -> degenerate (for a
        symmetric ``A`` the left side is ``2|l1 l2| / (l1^2 + l2^2)``). This
        one has no significance test: a determinant that the noise cannot
        tell from zero still has a sign, and a window is called degenerate
        only when its ``A`` really is close to singular.
    star : float
        ``||A - tr(A)/2 I||_F <= star * ||A||_F`` -> star node.
    equal : float
        ``|tr^2 - 4 det| <= equal * ||A||_F^2`` -> repeated eigenvalue
        (improper node when not a star).
    center : float
        ``|Re l| <= center * |l|`` for complex ``l`` -> center.
    z : float
        Standard errors for the significance tests (2: about 95 %).
    determined : float
        Radius, in standard errors, of the stability check that decides
        ``undetermined`` (see :func:`classify_matrices`): the type must not
        change when ``A`` moves by this many standard errors along any
        principal axis of its covariance.
    uniform : float
        A ``uniform`` verdict is determined only where the largest linear
        part the data admit (``z + determined`` standard errors) changes the
        flow across the window by at most this fraction of its mean (needs
        the window geometry; see :func:`classify_matrices`).
    """

    degenerate: float = 0.02
    star: float = 0.15
    equal: float = 0.08
    center: float = 0.15
    z: float = 2.0
    determined: float = 1.0
    uniform: float = 0.1

    def __post_init__(self):
        for f in fields(self):
            check_float_range(f.name, getattr(self, f.name), 0.0, np.inf, hi_open=True)


@dataclass(frozen=True)
class Portraits:
    """Per-window classification.

    Attributes
    ----------
    type : (n,) int8
        Code into :data:`PORTRAIT_TYPES`.
    stability : (n,) int8
        ``STABLE`` (sink), ``UNSTABLE`` (source), ``NEUTRAL`` (center) or
        ``UNKNOWN`` (saddle, degenerate, still, uniform, or a fit that does not
        know the sign of ``A``).
    rotation : (n,) int8
        ``CW``/``CCW`` (on screen, y down) for centers and spirals of signed
        fits, else ``UNKNOWN``.
    critical_point : (n, 2) float64
        ``-A^-1 b``; NaN for still, uniform and degenerate windows.
    eigenvalues : (n, 2) complex128
    determined : (n,) bool or None
        False where the data cannot tell the type: moving ``A`` by one
        standard error changes it (see :func:`classify_matrices`); ``type``
        then holds the best guess. None: all determined (no check made).
    """

    type: np.ndarray
    stability: np.ndarray
    rotation: np.ndarray
    critical_point: np.ndarray
    eigenvalues: np.ndarray
    determined: np.ndarray | None = None

    @property
    def names(self) -> list[str]:
        """Type name of every window (the best guess where undetermined; see :attr:`labels`)."""
        return [PORTRAIT_TYPES[int(t)] for t in self.type]

    @property
    def labels(self) -> list[str]:
        """Type names with ``"undetermined"`` where the data cannot tell the type."""
        if self.determined is None:
            return self.names
        return [PORTRAIT_TYPES[int(t)] if k else UNDETERMINED_NAME for t, k in zip(self.type, self.determined)]

    @property
    def stability_names(self) -> list[str | None]:
        return [STABILITY_NAMES[int(s)] for s in self.stability]

    @property
    def rotation_names(self) -> list[str | None]:
        return [ROTATION_NAMES[int(r)] for r in self.rotation]


def _type_table(*codes) -> np.ndarray:
    t = np.zeros(len(PORTRAIT_TYPES), bool)
    t[list(codes)] = True
    return t


_DEFAULT_TOLERANCES = Tolerances()
_TRACE_GRADIENT = np.array([1.0, 0.0, 0.0, 1.0])  # d tr(A) / d A.ravel()
_TRACELESS = np.array([[0.5, 0, 0, -0.5], [0, 1.0, 0, 0], [0, 0, 1.0, 0]])  # A.ravel() -> its traceless part
_TINY_EYE3 = 1e-300 * np.eye(3)
_HAS_STABILITY = _type_table(NODE, STAR_NODE, IMPROPER_NODE, SPIRAL)
_HAS_ROTATION = _type_table(CENTER, SPIRAL)
_NO_CRITICAL_POINT = _type_table(STILL, UNIFORM, DEGENERATE)
_EQUALITY = _type_table(STAR_NODE, IMPROPER_NODE, CENTER)


@lru_cache(maxsize=8)
def _chi2_crit(z: float) -> float:
    """chi^2(3) quantile at the two-sided level of ``z`` standard errors."""
    return float(special.chdtri(3, 2 * special.ndtr(-z)))


def _se(g: np.ndarray, cov: np.ndarray | None) -> np.ndarray:
    if cov is None:
        return np.zeros(g.shape[:-1])
    v = einsum("ni,nij,nj->n", g, cov, g)
    v[~(v > 0)] = 0.0  # NaN (failed fits) and round-off negatives
    return np.sqrt(v)


@lru_cache(maxsize=64)
def _trace_gradients(n: int) -> np.ndarray:
    """:data:`_TRACE_GRADIENT` broadcast to (n, 4) (a read-only view, one per stack size)."""
    return np.broadcast_to(_TRACE_GRADIENT, (n, 4))


def _rule(A: np.ndarray, cov, ok: np.ndarray, uni: np.ndarray, tol: "Tolerances", z=None):
    """Type codes of stacked ``A`` (n, 2, 2) by the rule of :func:`classify_matrices`; also ``p, q, D``.

    ``z`` (scalar or (n,)): standard errors of the equality tests, default ``tol.z``.
    """
    n = A.shape[0]
    if z is None:  # one level for all (the usual case)
        z, one_z = float(tol.z), True
    else:
        z = np.broadcast_to(np.asarray(z, dtype=np.float64), (n,))
        one_z = n == 0 or bool((z == z[0]).all())
    a, bb, c, d = A[:, 0, 0], A[:, 0, 1], A[:, 1, 0], A[:, 1, 1]
    p = a + d
    q = a * d - bb * c
    D = p * p - 4.0 * q
    nrm2 = a * a + bb * bb + c * c + d * d
    zero = nrm2 == 0.0

    se_p = _se(_trace_gradients(n), cov)
    amd = a - d
    g = np.empty((n, 4))  # the gradient of D in A.ravel()
    np.multiply(amd, 2, out=g[:, 0])
    np.multiply(c, 4, out=g[:, 1])
    np.multiply(bb, 4, out=g[:, 2])
    np.multiply(amd, -2, out=g[:, 3])
    se_D = _se(g, cov)
    q_zero = np.abs(q) <= tol.degenerate * nrm2 / 2.0
    # Star: the traceless part t = ((a-d)/2, b, c) is zero: relative size or chi^2(3) test.
    t_rel = np.sqrt(amd ** 2 / 2.0 + bb * bb + c * c) <= tol.star * np.sqrt(nrm2)
    if cov is not None:
        t = np.empty((n, 3))
        np.divide(amd, 2.0, out=t[:, 0])
        t[:, 1] = bb
        t[:, 2] = c
        J = _TRACELESS
        St = einsum("ij,njk,lk->nil", J, np.where(np.isfinite(cov), cov, 0.0), J) + _TINY_EYE3
        with np.errstate(all="ignore"):
            chi2 = einsum("ni,ni->n", t, solve(St, t[..., None])[..., 0])
        zf = z if np.ndim(z) == 0 else float(z[0])
        crit = _chi2_crit(float(zf)) if one_z and n else np.vectorize(_chi2_crit, otypes=[np.float64])(z)
        t_stat = np.isfinite(chi2) & (chi2 <= crit)
        star = t_rel | t_stat
    else:
        star = t_rel
    D_zero = np.abs(D) <= np.maximum(tol.equal * nrm2, z * se_D)
    sq = np.sqrt(np.maximum(q, 0.0))
    p_zero = np.abs(p) <= np.maximum(tol.center * 2.0 * sq, z * se_p)

    # the rule's tests in order, the first that holds decides: assigned from the last to the first
    typ = np.full(n, SPIRAL, dtype=np.int8)
    typ[p_zero] = CENTER
    typ[D > 0] = NODE
    typ[D_zero] = IMPROPER_NODE
    typ[star] = STAR_NODE
    typ[q < 0] = SADDLE
    typ[q_zero] = DEGENERATE
    typ[uni | zero] = UNIFORM
    typ[~ok] = STILL

    return typ, p, q, D


def classify_matrices(
    A,
    b=None,
    *,
    cov=None,
    uniform=None,
    ok=None,
    signed: bool = True,
    tolerances: Tolerances | None = None,
    undetermined: bool | None = None,
    geometry=None,
) -> Portraits:
    """Classify stacked linear systems ``v = A p + b`` into phase portraits.

    Parameters
    ----------
    A : (..., 2, 2) array_like
    b : (..., 2) array_like, optional
        Needed for the critical points (NaN without it).
    cov : (..., 4, 4) array_like, optional
        Covariance of ``A.ravel()``; enables the significance tests.
    uniform : (...,) bool, optional
        The fit's model-selection verdict that a translation suffices.
    ok : (...,) bool, optional
        Windows whose fit succeeded; the others are ``still``.
    signed : bool
        Whether the sign of ``A`` is known (stability, rotation).
    tolerances : Tolerances, optional
    undetermined : bool or None
        Check whether the data determine the type (needs ``cov``); default:
        for unsigned (orientation-only) fits.
    geometry : ((..., 2), (..., 2, 2)) array_like, optional
        Each window's cell centroid and the covariance of its cell positions
        (:func:`window_geometry`); with ``b``, enables the check of the
        ``uniform`` verdicts (see Notes).

    Returns
    -------
    Portraits
        Arrays of shape ``(...,)`` flattened to ``(n,)``.

    Notes
    -----
    The rule, in order, with ``p = tr A``, ``q = det A``,
    ``D = p^2 - 4q`` (Fig. 4.16-4.17) and "~ 0" meaning below the relative
    tolerance or within ``z`` standard errors (see :class:`Tolerances`):

    1. fit failed (too few cells, collinear cells) -> ``still``;
    2. ``uniform`` (model selection in the fit) or ``A = 0`` -> ``uniform``;
    3. ``|q| <= degenerate ||A||^2 / 2`` (relative tolerance only) ->
       ``degenerate`` (a line of fixed points, a shear);
    4. ``q < 0`` -> ``saddle``;
    5. traceless part ``A - p/2 I ~ 0`` -> ``star_node``;
    6. ``D ~ 0`` -> ``improper_node``;
    7. ``D > 0`` -> ``node``;
    8. ``D < 0``: ``p ~ 0`` -> ``center``, else ``spiral``.

    Stability (signed fits only): ``p < 0`` stable (sink), ``p > 0``
    unstable (source) for nodes and spirals, ``neutral`` for centers.
    Rotation: ``A[1,0] - A[0,1] > 0`` is clockwise on screen (y points down).

    *Standard errors.* The fits' covariances account for spatially
    correlated errors: they are the independent-cell covariances multiplied
    by the variance inflation ``f = sum_h rho(h)`` of the residuals'
    autocorrelation, i.e. computed with ``M_eff = M / f`` independent cells
    (:mod:`flowportrait.fits._ncells`). Real flow methods smooth, so ``f``
    is large (of the order of 100 for Farneback on a 64 x 64 px window) and
    the exact-equality classes (star node, improper node, center) are kept
    when the data are consistent with them; with independent-cell errors they
    would be rejected by estimates a few percent off.

    *Undetermined.* Where the data cannot tell the type, the best guess is
    not reported as a fact. With ``Sigma = sum_k l_k e_k e_k^T`` the
    eigen-decomposition of ``cov``, the rule is applied again at the eight
    points ``A +- r sqrt(l_k) e_k`` (``r = tolerances.determined``, one
    standard error): if any of them gets another type, the window is
    ``undetermined`` (``Portraits.determined`` False, :attr:`Portraits.labels`
    ``"undetermined"``). An equality type (star node, improper node, center)
    is the verdict of its test at ``z`` standard errors: a point ``r``
    standard errors away moves the test statistic by up to ``r``, so there
    the test's band is taken ``z + r`` wide (otherwise only the estimates
    within ``z - r`` standard errors of the equality, 68 % of the true ones
    at ``z = 2, r = 1``, would count as determined). It must also have had
    power: the window is undetermined where the ``z + r`` acceptance region
    reaches the rule's next boundary (improper node: ``(z + r) se_D >= p^2``,
    which would accept every node down to a degenerate one and every spiral
    up to a center; center: ``(z + r) se_p >= 2 sqrt(q)``, every spiral;
    star node: ``z + r`` times the largest standard error of the traceless
    part reaching ``|p| / 2``, every node). An orientation-only fit of a window far from its
    critical point knows the component of ``A`` across the flow direction
    (the orientation's first-order change) much better than the component
    along it (second order), and this check is what turns its wrong types
    into an honest ``undetermined``.

    *Uniform.* ``uniform`` is the fit's model-selection verdict that the
    linear part is not significant; that is a verdict only where the test
    could have seen a linear part that matters. With ``geometry`` (centroid
    ``c`` and position covariance ``S`` of each window's cells) the linear
    parts ``A'`` within ``z + r`` standard errors of the estimate change the
    flow across the window by up to ``sqrt(tr(A S A^T)) + (z + r)
    sqrt(lambda_max(K^1/2 Sigma K^1/2))`` (rms over the cells; ``K`` the
    metric of ``tr(A' S A'^T)``); a uniform window is ``undetermined`` where
    that exceeds ``tolerances.uniform`` (10 %) of the mean flow ``|A c +
    b|``: a critical point a few window sizes away changes the flow by about
    ``L / distance`` across the window, and a flow method that smooths can
    hide that.

    Examples
    --------
    >>> import numpy as np
    >>> classify_matrices(np.array([[[0., 1.], [1., 0.]], [[-1., -2.], [2., -1.]]])).names
    ['saddle', 'spiral']
    """
    tol = tolerances or _DEFAULT_TOLERANCES
    A = check_stack("A", A, (2, 2)).reshape(-1, 2, 2)
    n = A.shape[0]
    if b is not None:
        b = check_stack("b", b, (2,), n)
    if cov is not None:
        cov = check_stack("cov", cov, (4, 4), n)
    for name, arr in (("ok", ok), ("uniform", uniform)):
        if arr is not None and np.size(arr) != n:
            raise InputError(f"`{name}` must hold {n} value(s), one per system, got shape {np.shape(arr)}")
    a, bb, c, d = A[:, 0, 0], A[:, 0, 1], A[:, 1, 0], A[:, 1, 1]
    if cov is not None:
        cov = np.asarray(cov, dtype=np.float64).reshape(n, 4, 4)
    ok = np.ones(n, bool) if ok is None else np.asarray(ok, bool).reshape(n)
    uni = np.zeros(n, bool) if uniform is None else np.asarray(uniform, bool).reshape(n)
    ok = ok & np.isfinite(A).all(axis=(1, 2))

    geo = None
    if geometry is not None and b is not None:
        geo = (check_stack("centroid", geometry[0], (2,), n).reshape(n, 2),
               check_stack("spread", geometry[1], (2, 2), n).reshape(n, 2, 2))
        bb2 = np.asarray(b, dtype=np.float64).reshape(n, 2)
    typ, p, q, D = _rule(A, cov, ok, uni, tol)
    determined = np.ones(n, bool)
    if undetermined is None:
        undetermined = not signed
    if undetermined and cov is not None:
        determined = _stable(A, cov, ok, uni, tol, typ)
        if geo is not None:
            determined &= _uniform_determined(A, bb2, cov, geo, ok & (typ == UNIFORM), tol)
    stability = np.full(n, UNKNOWN, dtype=np.int8)
    rotation = np.full(n, UNKNOWN, dtype=np.int8)
    if signed:
        has_stab = _HAS_STABILITY[typ]
        stability[has_stab & (p < 0)] = STABLE
        stability[has_stab & (p > 0)] = UNSTABLE
        stability[typ == CENTER] = NEUTRAL
        rot = _HAS_ROTATION[typ]
        curl = c - bb
        rotation[rot & (curl > 0)] = CW
        rotation[rot & (curl < 0)] = CCW

    cp = _type_critical_points(A, b, typ)
    eig = np.stack([(p + np.sqrt(D + 0j)) / 2.0, (p - np.sqrt(D + 0j)) / 2.0], -1)
    return Portraits(type=typ, stability=stability, rotation=rotation, critical_point=cp, eigenvalues=eig,
                     determined=None if not (undetermined and cov is not None) else determined)


def _type_critical_points(A, b, typ) -> np.ndarray:
    """``-A^-1 b`` (n, 2), NaN for the types without a critical point (and without ``b``)."""
    n = A.shape[0]
    if b is None:
        cp = np.full((n, 2), np.nan)
    else:
        cp = critical_points(A, np.asarray(b, dtype=np.float64).reshape(n, 2))
    cp[_NO_CRITICAL_POINT[typ]] = np.nan
    return cp


class PortraitTypes:
    """The types and critical points of :func:`classify_types` (the first fields of :class:`Portraits`)."""

    __slots__ = ("type", "critical_point")

    def __init__(self, type, critical_point):
        self.type = type
        self.critical_point = critical_point


def classify_types(result: FitResult) -> PortraitTypes:
    """``classify(result)``'s ``type`` and ``critical_point`` alone, for a signed fit (``lsq``, ``irls``).

    The same rule and numbers, without stability, rotation and eigenvalues
    (a streaming detector reads only the types and critical points of its
    fits every frame). Needs ``result.signed``.
    """
    if not result.signed:
        raise InputError("classify_types needs a signed fit (lsq, irls); use classify for orientation-only fits")
    A = np.asarray(result.A, dtype=np.float64).reshape(-1, 2, 2)
    n = A.shape[0]
    cov = None if result.cov is None else np.asarray(result.cov, dtype=np.float64).reshape(n, 4, 4)
    ok = (np.asarray(result.status).reshape(n) == STATUS_OK) & np.logical_and.reduce(np.isfinite(A), (1, 2))
    uni = np.zeros(n, bool) if result.uniform is None else np.asarray(result.uniform, bool).reshape(n)
    typ = _rule(A, cov, ok, uni, _DEFAULT_TOLERANCES)[0]
    return PortraitTypes(typ, _type_critical_points(A, result.b, typ))


def _stable(A, cov, ok, uni, tol, typ) -> np.ndarray:
    """True where the type does not change at ``A +- r sqrt(l_k) e_k`` (principal axes of ``cov``)."""
    n = A.shape[0]
    C = np.where(np.isfinite(cov), cov, 0.0)
    C = (C + np.swapaxes(C, 1, 2)) / 2.0
    lam, V = np.linalg.eigh(C)
    step = tol.determined * np.sqrt(np.clip(lam, 0.0, None))  # (n, 4)
    D4 = np.swapaxes(V * step[:, None, :], 1, 2)  # (n, 4, 4): row k = step_k e_k
    out = np.ones(n, bool)
    live = ok & ~uni & (step.max(1) > 0)
    if not live.any():
        return out
    idx = np.flatnonzero(live)
    a0 = A[idx].reshape(-1, 4)
    k = idx.size
    pts = np.concatenate([a0[:, None, :] + D4[idx], a0[:, None, :] - D4[idx]], 1).reshape(-1, 2, 2)  # (8k, 2, 2)
    rep = np.repeat(np.arange(k), 8)
    # An equality type (star node, improper node, center) is the verdict of its
    # test at z standard errors; a point r standard errors away moves the test
    # statistic by up to r, so there its band is taken r wider: what is checked
    # is that no *other* boundary lies within r standard errors.
    z = np.where(_EQUALITY[typ[idx]], tol.z + tol.determined, tol.z)[rep]
    t8, _, _, _ = _rule(pts, C[idx][rep], np.ones(8 * k, bool), np.zeros(8 * k, bool), tol, z)
    out[idx] = (t8.reshape(k, 8) == typ[idx, None]).all(1)
    out[idx] &= _has_power(A[idx], C[idx], typ[idx], tol.z + tol.determined)
    return out


def window_geometry(data) -> tuple[np.ndarray, np.ndarray]:
    """Centroid (n, 2) and covariance (n, 2, 2) of the positions of every window's cells with weight > 0."""
    w = (np.asarray(data.weights) > 0).astype(np.float64)
    P = np.asarray(data.positions, dtype=np.float64)
    sw = np.maximum(w.sum(1), 1.0)
    c = einsum("nm,nmi->ni", w, P) / sw[:, None]
    Q = P - c[:, None, :]
    S = einsum("nm,nmi,nmj->nij", w, Q, Q) / sw[:, None, None]
    return c, S


def _linear_metric(S: np.ndarray) -> np.ndarray:
    """``K`` (n, 4, 4) with ``A.ravel() K A.ravel() = tr(A S A^T)``: the mean squared flow change of ``A`` over the window."""
    K = np.zeros(S.shape[:1] + (4, 4))
    K[:, :2, :2] = S
    K[:, 2:, 2:] = S
    return K


def _uniform_determined(A, b, C, geo, uni, tol) -> np.ndarray:
    """False where a ``uniform`` verdict lacked power: the data admit a linear part that matters.

    The linear parts ``A'`` within ``z + r`` standard errors of the estimate
    ``A`` change the flow across the window (rms over its cells,
    ``sqrt(tr(A' S A'^T))``) by up to ``sqrt(tr(A S A^T)) + (z + r)
    sqrt(lambda_max(K^1/2 C K^1/2))``; the verdict is a translation only if
    that is at most ``tol.uniform`` times the mean flow ``|A c + b|``.
    """
    out = np.ones(A.shape[0], bool)
    if not uni.any():
        return out
    idx = np.flatnonzero(uni)
    c, S = geo[0][idx], geo[1][idx]
    Cs = np.where(np.isfinite(C[idx]), C[idx], 0.0)
    lam, V = np.linalg.eigh(_linear_metric(S))
    Kh = einsum("nik,nk,njk->nij", V, np.sqrt(np.clip(lam, 0.0, None)), V)
    top = np.linalg.eigvalsh(Kh @ Cs @ Kh)[:, -1]
    delta = (tol.z + tol.determined) * np.sqrt(np.clip(top, 0.0, None))
    Ai = np.where(np.isfinite(A[idx]), A[idx], 0.0)
    est = np.sqrt(np.clip(einsum("nij,njk,nik->n", Ai, S, Ai), 0.0, None))
    vbar = einsum("nij,nj->ni", Ai, c) + b[idx]
    out[idx] = est + delta <= tol.uniform * np.linalg.norm(vbar, axis=1)
    return out


def _has_power(A, C, typ, zr) -> np.ndarray:
    """False where an equality type's acceptance region (``zr`` standard errors) reaches the next boundary.

    An accepted equality is a verdict only if the test could have rejected
    it: its acceptance region must stop short of the rule's next boundaries.
    Improper node (``D = 0``, so ``q = p^2 / 4``): ``D`` runs from ``+p^2``
    (``q = 0``, degenerate, on the node side) to ``-p^2`` (``p = 0``,
    center, on the spiral side); the test is void when ``zr se_D >= p^2``.
    Center (``p = 0``): ``|p|`` runs to ``2 sqrt(q)`` (``D = 0``, the
    spiral's far boundary); void when ``zr se_p >= 2 sqrt(q)``. Star node
    (traceless part ``t = 0``): ``q = p^2 / 4 - |t|^2``-like terms reach
    ``q = 0`` at ``|t| ~ |p| / 2``; void when ``zr`` times the largest
    standard error of ``t`` reaches ``|p| / 2``.
    """
    n = A.shape[0]
    a, bb, c, d = A[:, 0, 0], A[:, 0, 1], A[:, 1, 0], A[:, 1, 1]
    p = a + d
    q = a * d - bb * c
    se_p = _se(np.broadcast_to(np.array([1.0, 0.0, 0.0, 1.0]), (n, 4)), C)
    se_D = _se(np.stack([2 * (a - d), 4 * c, 4 * bb, -2 * (a - d)], -1), C)
    J = np.array([[0.5, 0, 0, -0.5], [0, 1.0, 0, 0], [0, 0, 1.0, 0]])
    se_t = np.sqrt(np.clip(np.linalg.eigvalsh(einsum("ij,njk,lk->nil", J, C, J))[:, -1], 0.0, None))
    ok = np.ones(n, bool)
    ok[typ == IMPROPER_NODE] = (zr * se_D < p * p)[typ == IMPROPER_NODE]
    ok[typ == CENTER] = (zr * se_p < 2.0 * np.sqrt(np.clip(q, 0.0, None)))[typ == CENTER]
    ok[typ == STAR_NODE] = (zr * se_t < np.abs(p) / 2.0)[typ == STAR_NODE]
    return ok


def vector_bound(A, cov, A_vec, cov_vec) -> np.ndarray:
    """The covariance of an orientation-only fit's ``A``, raised to the vector fit's where that is larger.

    The orientations are a function of the vectors, so no estimate from the
    orientations alone is more precise than the best one from the vectors:
    on the directions that the type depends on (the complement of ``A``
    itself, the scale the orientation fits do not know) the covariance of
    ``A`` is at least that of the vector fit ``A_vec`` brought to the same
    scale (``A_vec ~ k A``, ``cov_vec / k^2``). Where the orientation fit's
    own covariance is smaller (it is overconfident: the smooth errors of a
    real flow method imitate the second-order turning of the orientations
    that it reads far from the critical point), the difference's positive
    part is added: ``cov + (P cov_vec P / k^2 - P cov P)_+``, ``P`` the
    projection off ``A``. On fields with independent errors the orientation
    fit's covariance is already the larger (its bound is) and nothing changes.

    Parameters
    ----------
    A, cov : (n, 2, 2), (n, 4, 4)
        The orientation-only fit (any scale).
    A_vec, cov_vec : (n, 2, 2), (n, 4, 4)
        The vector fit of the same windows (``lsq``).

    Returns
    -------
    (n, 4, 4) float64
    """
    a = np.asarray(A, dtype=np.float64).reshape(-1, 4)
    al = np.asarray(A_vec, dtype=np.float64).reshape(-1, 4)
    C = np.asarray(cov, dtype=np.float64).reshape(-1, 4, 4)
    Cl = np.asarray(cov_vec, dtype=np.float64).reshape(-1, 4, 4)
    out = C.copy()
    aa = (a * a).sum(1)
    k = np.divide((a * al).sum(1), aa, out=np.zeros(len(aa)), where=aa > 0)
    live = (np.isfinite(a).all(1) & np.isfinite(al).all(1) & np.isfinite(C).all((1, 2)) & np.isfinite(Cl).all((1, 2))
            & (aa > 0) & (k != 0))
    if not live.any():
        return out
    i = np.flatnonzero(live)
    u = a[i] / np.sqrt(aa[i])[:, None]
    P = np.eye(4) - u[:, :, None] * u[:, None, :]
    D = P @ (Cl[i] / (k[i] ** 2)[:, None, None]) @ P - P @ C[i] @ P
    D = (D + np.swapaxes(D, 1, 2)) / 2.0
    ok = np.isfinite(D).all((1, 2))
    lam, V = np.linalg.eigh(np.where(ok[:, None, None], D, 0.0))
    new = C[i] + einsum("nik,nk,njk->nij", V, np.clip(lam, 0.0, None), V)
    # keep it positive definite: the tests solve with it
    new += (1e-9 * np.trace(new, axis1=1, axis2=2) / 4.0)[:, None, None] * np.eye(4)
    out[i] = np.where(ok[:, None, None], new, C[i])
    return out


def classify(result: FitResult, tolerances: Tolerances | None = None, undetermined: bool | None = None,
             windows=None) -> Portraits:
    """Classify every window of a :class:`~flowportrait.fits.FitResult`.

    Uses the fit's covariance (significance tests), its uniform verdict, its
    status (failed fits are ``still``) and whether it knows the sign of ``A``
    (orientation-only fits report stability and rotation as unknown). See
    :func:`classify_matrices` for the rule and for ``undetermined`` (by
    default checked for orientation-only fits, whose types can be
    undetermined when the critical point is far from the window).
    ``windows`` (the fit's :class:`~flowportrait.fits.WindowData`) gives the
    geometry that the check of the ``uniform`` verdicts needs
    (:func:`window_geometry`); for an orientation-only fit it also raises the
    covariance of ``A`` to that of the vector fit (``lsq``) of the same
    windows where that is larger (:func:`vector_bound`).
    """
    cov = result.cov
    if windows is not None and cov is not None and not result.signed:
        from ..fits._lsq import fit_lsq

        vec = fit_lsq(windows)
        cov = vector_bound(result.A, cov, vec.A, vec.cov)
    return classify_matrices(
        result.A,
        result.b,
        cov=cov,
        uniform=result.uniform,
        ok=result.status == STATUS_OK,
        signed=result.signed,
        tolerances=tolerances,
        undetermined=undetermined,
        geometry=None if windows is None else window_geometry(windows),
    )
