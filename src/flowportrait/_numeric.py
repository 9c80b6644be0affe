"""Small numeric kernels shared across stages."""

from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["norm2", "median", "quantile", "by_identity", "fixed", "solve", "mean", "einsum"]

try:  # the gufunc behind np.linalg.solve
    from numpy.linalg import _umath_linalg as _linalg_gufuncs
except ImportError:  # pragma: no cover - another numpy layout: np.linalg.solve itself
    _linalg_gufuncs = None

try:  # what np.einsum calls without ``optimize`` (its default): the same sums without its Python wrapper
    from numpy._core.multiarray import c_einsum as einsum
except ImportError:  # pragma: no cover - numpy 1.x
    try:
        from numpy.core.multiarray import c_einsum as einsum
    except ImportError:
        einsum = np.einsum


def fixed(a) -> bool:
    """Whether ``a`` is an array that owns its data and is read-only (its contents cannot change)."""
    return isinstance(a, np.ndarray) and a.flags.owndata and not a.flags.writeable


def by_identity(fn):
    """``fn(a, *rest)`` of a fixed array ``a`` cached per array object.

    The cache holds arrays that own their data and are read-only (the
    cached geometry of a window layout, which repeats every frame): such an
    array's identity stands for its contents, and the key costs nothing
    where hashing its bytes costs a pass over them. Other arrays are passed
    to ``fn`` every time. ``rest`` is not part of the key: it must be
    determined by ``a`` (e.g. the other arrays of the same cached layout).
    Bounded (cleared at 128 entries); the cache keeps its arrays alive, so an
    ``id`` is never reused while cached.
    """
    cache: dict = {}

    @functools.wraps(fn)
    def cached(a, *rest):
        if not fixed(a):
            return fn(a, *rest)
        hit = cache.get(id(a))
        if hit is None or hit[0] is not a:
            if len(cache) >= 128:
                cache.clear()
            hit = cache[id(a)] = (a, fn(a, *rest))
        return hit[1]

    return cached


def norm2(x, y) -> np.ndarray:
    """``sqrt(x^2 + y^2)`` elementwise.

    ``np.hypot`` guards against overflow at a cost of ~10x here; flow values
    (pixels per frame) are nowhere near float overflow.
    """
    x = np.asarray(x)
    y = np.asarray(y)
    out = x * x
    out += y * y
    return np.sqrt(out, out=out)


#: From this many values on, a partition at the order statistics needed replaces the sort.
PARTITION_MIN = 48


def _sorted(a, axis, kth=None):
    """``(sorted a, axis, n)`` along ``axis`` (None: flattened), NaN last; None for an empty axis.

    ``kth(n)`` lists the positions the caller reads: for long slices only those
    (and the last, where a NaN would be) are put in place, by a partition (the
    same values at those positions as a sort).
    """
    a = np.asarray(a, dtype=np.float64)
    if axis is None:
        a = a.ravel()
        axis = 0
    n = a.shape[axis]
    if not n:
        return None
    s = a.copy(order="K")  # np.partition's and np.sort's own steps, without their wrappers
    if kth is not None and n >= PARTITION_MIN:
        s.partition(sorted({*kth(n), n - 1}), axis=axis)
    else:
        s.sort(axis=axis)
    return s, axis, n


def _median_positions(n):
    return (n // 2 - 1, n // 2) if n > 1 else (0,)


def _nan_where_nan(s, axis, n, out):
    """``out``, NaN where the sorted slice holds a NaN (its last element), unpacked to a scalar when 0-d."""
    return np.where(np.isnan(s.take(n - 1, axis)), np.nan, out)[()]


def median(a, axis=None):
    """``np.median(a, axis)`` with the same result bit for bit, without its per-call overhead.

    NaN where a slice holds a NaN (as ``np.median``); float input. numpy's
    median and quantile cost tens of microseconds a call on the small
    reference buffers of the streaming scorers, most of it bookkeeping; one
    sort does the work here.
    """
    srt = _sorted(a, axis, _median_positions)
    if srt is None:
        return np.median(a, axis=axis)  # numpy's warning and NaN
    s, axis, n = srt
    if s.ndim == 1:  # one slice: scalar indexing
        if math.isnan(s[n - 1]):
            return np.float64(np.nan)
        return s[n // 2] if n % 2 else (s[n // 2 - 1] + s[n // 2]) / 2.0
    hi = s.take(n // 2, axis)
    out = hi if n % 2 else (s.take(n // 2 - 1, axis) + hi) / 2.0
    return _nan_where_nan(s, axis, n, out)


def quantile(a, q: float, axis=None):
    """``np.quantile(a, q, axis)`` (method ``linear``, scalar ``q``) bit for bit, without its per-call overhead."""
    q = float(q)
    srt = _sorted(a, axis, lambda n: _quantile_positions(n, q)[:2])
    if srt is None:
        return np.quantile(a, q, axis=axis)
    s, axis, n = srt
    lo, hi, gamma = _quantile_positions(n, q)
    one = s.ndim == 1  # one slice: scalar indexing
    x0, x1 = (s[lo], s[hi]) if one else (s.take(lo, axis), s.take(hi, axis))
    d = x1 - x0
    out = x1 - d * (1 - gamma) if gamma >= 0.5 else x0 + d * gamma  # numpy's lerp, both branches
    if one:
        return np.float64(np.nan) if math.isnan(s[n - 1]) else out
    return _nan_where_nan(s, axis, n, out)


def _quantile_positions(n: int, q: float):
    """numpy's ``(lo, hi, gamma)`` of quantile ``q`` of ``n`` values (method linear)."""
    vi = (n - 1) * q  # numpy's virtual index (method linear)
    if vi >= n - 1:
        lo = hi = n - 1
        gamma = vi - (-1.0)
    elif vi < 0:
        lo = hi = 0
        gamma = vi
    else:
        lo = int(np.floor(vi))
        hi = lo + 1
        gamma = vi - lo
    return lo, hi, gamma


def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.linalg.solve(a, b)`` bit for bit, for float64 ``a`` (..., n, n) and matrix right-hand sides ``b`` (..., n, k).

    The LAPACK gufunc that ``np.linalg.solve`` calls, called directly: the
    checks and wrapping around it cost several times the solve of a 3 x 3
    system. Where the solution is not finite (a singular or non-finite system)
    ``np.linalg.solve`` itself answers, with its error or its values; so does
    any other input.
    """
    if (_linalg_gufuncs is None or not isinstance(a, np.ndarray) or not isinstance(b, np.ndarray)
            or a.dtype != np.float64 or b.dtype != np.float64 or a.ndim < 2 or b.ndim < 2
            or a.shape[-1] != a.shape[-2] or b.shape[-2] != a.shape[-1]):
        return np.linalg.solve(a, b)
    with np.errstate(all="ignore"):
        x = _linalg_gufuncs.solve(a, b, signature="dd->d")
    if not np.isfinite(x).all():
        return np.linalg.solve(a, b)
    return x


def mean(a, axis=None):
    """``np.mean(a, axis)`` bit for bit, for bool, integer, float32 and float64 arrays and an int or no axis.

    numpy's own steps (the sum, in float64 for bool and integer input, divided
    by the count as a numpy integer) without its per-call bookkeeping, a few
    times the cost of the sum on the small arrays of one frame. Other input,
    and an empty slice (numpy's warning and NaN), go to ``np.mean``.
    """
    a = np.asarray(a)
    kind = a.dtype.kind
    if not (kind in "biu" or a.dtype in (np.float32, np.float64)) or not (axis is None or isinstance(axis, int)):
        return np.mean(a, axis=axis)
    n = a.size if axis is None else a.shape[axis]
    if n == 0:
        return np.mean(a, axis=axis)
    s = np.add.reduce(a, axis=axis, dtype=np.float64 if kind in "biu" else None)
    if isinstance(s, np.ndarray):
        return np.true_divide(s, np.intp(n), out=s, casting="unsafe", subok=False)
    return s.dtype.type(s / np.intp(n))
