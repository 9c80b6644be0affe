"""Does the flow explain the image change? The photometric check of one flow.

A dense flow ``f`` from frame ``P`` to frame ``N`` claims ``P(y, x) ~ N(y + dy, x + dx)``.
:func:`flow_residual` warps ``N`` back by the flow and compares the residual it
leaves, ``|P - N(p + f)|``, with the residual of no motion at all, ``|P - N|``,
both at a coarse resolution (each field cell of ``B x B`` pixels becomes
``COARSE_CELL x COARSE_CELL`` pixels, so the check costs a fraction of the flow)
and over the pixels with a valid (unmasked, finite) flow. It returns three
numbers per frame (:data:`RESIDUAL_NAMES`):

``change``
    The mean absolute grey-level change ``|P - N|``.
``unexplained``
    The mean absolute residual after the warp ``|P - N(p + f)|``: the part of
    the change the flow does not explain. A shot cut (two unrelated views)
    leaves almost all of a large change unexplained; no physical motion makes
    this jump for one frame and fall back the next (:mod:`.scene`, the cut rule).
``unexplained_share``
    ``unexplained / change`` over the pixels that changed clearly (more than
    ``CHANGED_K`` times the frame's mean residual after the warp, at least
    one grey level); 0 when none did.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .._numeric import fixed, mean

__all__ = ["flow_residual", "CutRule", "RESIDUAL_NAMES", "COARSE_CELL", "NO_RESIDUAL", "CUT_RATIO", "CUT_MIN_GREY"]

#: The three numbers :func:`flow_residual` returns, in order.
RESIDUAL_NAMES = ("change", "unexplained", "unexplained_share")
#: Coarse pixels per field cell side (a cell of 8 x 8 pixels becomes 2 x 2).
COARSE_CELL = 2
#: A pixel changed clearly when its change is this many times the frame's residual noise.
CHANGED_K = 4.0
#: A shot cut: the unexplained change of one frame is this many times that of both its neighbours ...
CUT_RATIO = 4.0
#: ... and at least this many grey levels (two unrelated views differ by tens of grey levels; codec
#: noise, a keyframe's refresh of a still view, by one or two).
CUT_MIN_GREY = 10.0
#: What a frame without images (a flow or field input) reports.
NO_RESIDUAL = np.full(3, np.nan)


def flow_residual(prev: np.ndarray, nxt: np.ndarray, flow: np.ndarray, block: int = 8, mask=None) -> np.ndarray:
    """``(change, unexplained, unexplained_share)`` of a flow between two grey frames (module docstring).

    Parameters
    ----------
    prev, nxt : (H, W) uint8
        The frames the flow goes from and to.
    flow : (H, W, 2) float
        ``prev(y, x) ~ nxt(y + dy, x + dx)``; NaN vectors (masked pixels) are left out.
    block : int
        Field block size; the check runs at ``COARSE_CELL / block`` of the resolution.
    mask : (H, W) bool, optional
        True where pixels have no flow (as if their flow were NaN).

    Returns
    -------
    (3,) float64, grey levels (the share in [0, inf)); NaN where no pixel has a valid flow.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> a = rng.integers(0, 255, (64, 64)).astype(np.uint8)
    >>> b = np.roll(a, 4, axis=1)                     # the content moves 4 px right
    >>> right = np.zeros((64, 64, 2), np.float32); right[..., 0] = 4
    >>> c, u, s = flow_residual(a, b, right)
    >>> bool(u < 0.5 * c), bool(s < 0.5)
    (True, True)
    >>> c, u, s = flow_residual(a, b, np.zeros_like(right))   # no motion explains nothing
    >>> bool(abs(u - c) < 1e-6), round(float(s), 2)
    (True, 1.0)
    """
    import cv2

    H, W = prev.shape
    k = max(1, int(block) // COARSE_CELL)
    w, h = max(1, W // k), max(1, H // k)
    P = _coarse(prev, w, h)
    N = _coarse(nxt, w, h)
    F = cv2.resize(np.asarray(flow, np.float32), (w, h), interpolation=cv2.INTER_AREA)
    ok = None
    if mask is not None and np.isfinite(float(np.add.reduce(F, None))):
        # a finite flow: the coarse pixels left out are the mask's own, the same every frame
        nanmask = _coarse_mask(mask, w, h)
        _rescale(F, _scale(w, h, W, H))
        kept = _coarse_keep(nanmask)
        if kept is not None:
            keep, drop = kept
            if drop is None:  # no pixel kept
                return NO_RESIDUAL.copy()
            np.copyto(F, np.float32(0.0), where=drop)
            ok = keep
    else:
        if mask is not None:  # NaN where a masked pixel enters the coarse flow (as a NaN flow there would)
            F += _coarse_mask(mask, w, h)[..., None]
        _rescale(F, _scale(w, h, W, H))
        if not np.isfinite(float(np.add.reduce(F, None))):  # masked pixels: left out
            ok = np.isfinite(F[..., 0]) & np.isfinite(F[..., 1])
            if not ok.any():
                return NO_RESIDUAL.copy()
            F[~ok] = 0.0
    # one (x, y) map of two channels: OpenCV rounds it to its fixed-point grid as it does two maps
    warped = cv2.remap(N, np.add(_grid(w, h), F, out=F), None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    r0 = cv2.absdiff(P, N)
    r1 = cv2.absdiff(P, warped)
    if ok is not None:
        r0, r1 = r0[ok], r1[ok]
    u = float(mean(r1))
    changed = r0 > CHANGED_K * max(u, 1.0)
    changed = changed.ravel()  # the changed pixels in order, by compress (the boolean subscript's values, faster)
    c0 = float(np.add.reduce(r0.ravel().compress(changed), None))
    share = float(np.add.reduce(r1.ravel().compress(changed), None)) / c0 if c0 > 0 else 0.0
    return np.array([float(mean(r0)), u, share], dtype=np.float64)


_LAST: list = [None, None]  # (the last frame reduced, its coarse copy): each frame is reduced once


def _coarse(img: np.ndarray, w: int, h: int) -> np.ndarray:
    import cv2

    last, small = _LAST
    if last is img and small is not None and small.shape == (h, w):
        return small
    small = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32)
    _LAST[:] = [img, small]
    return small


_MASK: list = [None, None, None]  # (the stream's mask, a copy of it, its coarse NaN pattern)


def _coarse_mask(mask: np.ndarray, w: int, h: int) -> np.ndarray:
    """``(h, w)`` float32: NaN where the coarse resize of a flow NaN at ``mask`` is NaN, else 0 (cached)."""
    import cv2

    last, copy, small = _MASK
    if last is mask and small is not None and small.shape == (h, w) and (fixed(mask) or np.array_equal(copy, mask)):
        return small  # (a read-only mask that owns its data cannot have changed)
    small = cv2.resize(np.where(mask, np.float32(np.nan), np.float32(0.0)), (w, h), interpolation=cv2.INTER_AREA)
    small = np.where(np.isfinite(small), np.float32(0.0), np.float32(np.nan))
    small.setflags(write=False)
    _MASK[:] = [mask, None if fixed(mask) else np.array(mask, copy=True), small]
    return small


_KEEP: list = [None]  # (the last coarse mask pattern, its kept pixels or None), one tuple: safe across threads


def _coarse_keep(nanmask: np.ndarray):
    """``(keep, drop)``: the coarse pixels a mask pattern of :func:`_coarse_mask` keeps (bool) and the flow
    entries it drops (``(h, w, 2)`` bool, None when it keeps none), read-only; None when it keeps all.

    None exactly where adding the pattern to a finite coarse flow leaves it
    finite (the check then reads every pixel); cached for the last pattern.
    """
    c = _KEEP[0]
    if c is None or c[0] is not nanmask:
        keep = np.isfinite(nanmask)
        keep.setflags(write=False)
        # the mask of both components, not one broadcast over them: a masked copy runs along the whole
        # array instead of calling its inner loop pixel by pixel
        drop = np.repeat(~keep[..., None], 2, axis=-1)
        drop.setflags(write=False)
        c = _KEEP[0] = (nanmask, None if keep.all() else (keep, drop if keep.any() else None))
    return c[1]


def _rescale(F: np.ndarray, scale: np.ndarray) -> None:
    """``F *= scale`` of an (h, w, 2) flow: by one scalar where both factors are one (the usual aspect ratio;
    a product broadcast over the two components runs pixel by pixel), else per component."""
    if scale[0] == scale[1]:
        F *= scale[0]
    else:
        F *= scale


@lru_cache(maxsize=8)
def _scale(w: int, h: int, W: int, H: int) -> np.ndarray:
    """The factors ``(w / W, h / H)`` (float32, read-only) that bring a flow to the coarse resolution."""
    s = np.array([w / W, h / H], np.float32)
    s.setflags(write=False)
    return s


@lru_cache(maxsize=8)
def _grid(w: int, h: int):
    """(h, w, 2) float32 pixel coordinates ``(x, y)`` (read-only)."""
    gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    g = np.stack([gx, gy], axis=-1)
    g.setflags(write=False)
    return g


class CutRule:
    """Shot cuts from the flow's photometric check, one frame late.

    Frame ``t - 1`` was a cut when its unexplained change is at least
    ``CUT_MIN_GREY`` grey levels and ``CUT_RATIO`` times that of frames ``t - 2``
    and ``t``: the flow between two unrelated views explains nothing of a large
    change, and no physical motion leaves the image unexplained for one frame
    only. A one-frame glitch (a damaged frame, a flash) passes the same test and
    is, like a cut, no evidence of motion.

    Examples
    --------
    >>> rule = CutRule()
    >>> [rule.update(np.array([20.0, u, 0.9])) for u in (2.0, 2.5, 45.0, 3.0, 2.0)]
    [False, False, False, True, False]
    """

    def __init__(self):
        self._last: list[float] = []

    def reset(self) -> None:
        self._last = []

    def update(self, residual) -> bool:
        """Feed the next frame's residual; True when the frame before it was a cut."""
        u = float(np.asarray(residual, float)[1])
        if not np.isfinite(u):
            self._last = []
            return False
        last = self._last
        cut = bool(len(last) == 2 and last[1] >= CUT_MIN_GREY and last[1] > CUT_RATIO * max(last[0], u))
        self._last = [*last[-1:], u]
        return cut

