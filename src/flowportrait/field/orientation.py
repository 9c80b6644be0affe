"""Dominant orientation field (METHOD 2; thesis 4.1, eq. 4.1-4.2; Rao & Jain 1992)."""

from __future__ import annotations

import threading
from dataclasses import dataclass
from functools import cached_property, lru_cache

import cv2
import numpy as np

from .._numeric import fixed, norm2
from .._validate import check_flow, check_nonneg_float, check_positive_int
from ..errors import InputError

try:  # the optional compiled kernels (numba, the extra [fast])
    from .. import _jit
except ImportError:  # pragma: no cover - a package without them
    _jit = None

__all__ = ["OrientationField", "dominant_orientation"]

_clip = getattr(np, "_core", getattr(np, "core", None)).umath.clip


@dataclass(frozen=True)
class OrientationField:
    """One dominant vector per ``B x B`` block of a dense flow field.

    Attributes
    ----------
    theta : (h, w) float64
        Dominant orientation in ``[0, pi)`` (modulo pi), eq. 4.1 with the 1/2.
    direction : (h, w) float64
        Restored direction in ``(-pi, pi]``: ``theta`` or ``theta + pi``,
        whichever the block's flow points along.
    magnitude : (h, w) float64
        ``rho``, the mean magnitude projected on the dominant orientation
        (px / frame); 0 where the block has no valid flow.
    coherence : (h, w) float64
        ``sum |G cos(theta - theta_hat)| / sum G`` in ``[0, 1]``; 0 where the
        block has no motion.
    weights : (h, w) float64
        1 where ``magnitude > noise_threshold`` and the block has valid flow,
        else 0. Every fit ignores zero-weight cells.
    valid : (h, w) bool
        The block has at least one valid (finite, unmasked) flow vector.
    block : int
        Block size ``B`` in input pixels.
    input_shape : (int, int)
        ``(H, W)`` of the flow the field was computed from.
    noise_threshold : float
        The threshold that made ``weights``.
    """

    theta: np.ndarray
    direction: np.ndarray
    magnitude: np.ndarray
    coherence: np.ndarray
    weights: np.ndarray
    valid: np.ndarray
    block: int
    input_shape: tuple[int, int]
    noise_threshold: float

    @property
    def shape(self) -> tuple[int, int]:
        """``(h, w)`` of the reduced field."""
        return tuple(self.theta.shape)  # type: ignore[return-value]

    @cached_property
    def vectors(self) -> np.ndarray:
        """(h, w, 2) reduced vector field ``rho * (cos, sin)(direction)``, px / frame."""
        return np.stack(
            [self.magnitude * np.cos(self.direction), self.magnitude * np.sin(self.direction)], axis=-1
        )

    def with_threshold(self, noise_threshold: float) -> "OrientationField":
        """The same field with weights recomputed for another noise threshold."""
        from dataclasses import replace

        t = check_nonneg_float("noise_threshold", noise_threshold)
        w = (self.valid & (self.magnitude > t)).astype(np.float64)
        return replace(self, weights=w, noise_threshold=t)

    @classmethod
    def from_vectors(cls, vectors, *, block: int, input_shape, noise_threshold: float = 0.0,
                     valid=None, coherence=None) -> "OrientationField":
        """An orientation field from a reduced vector field (e.g. a temporal average).

        Parameters
        ----------
        vectors : (h, w, 2) array_like
            One vector per cell, px / frame; NaN cells are invalid.
        block : int
            Side of a cell in input pixels.
        input_shape : (H, W)
            The input frame's shape.
        noise_threshold : float
            Cells whose length is not above it get weight 0.
        valid : (h, w) bool, optional
            Cells with data (default: finite vectors).
        coherence : (h, w) float, optional
            Carried over as is (default 1 where there is motion).
        """
        v = np.asarray(vectors, dtype=np.float64)
        shape = v.shape[:-1]
        v2 = v.reshape(-1, v.shape[-1])  # the components as columns (a test or a choice over the last axis of
        x, y = v2[:, 0], v2[:, 1]  # size 2 runs its inner loop cell by cell)
        fin = (np.isfinite(x) & np.isfinite(y)).reshape(shape)
        ok = fin if valid is None else (np.asarray(valid, bool) & fin)
        keep = ok.ravel()
        x, y = np.where(keep, x, 0.0), np.where(keep, y, 0.0)
        mag = norm2(x, y).reshape(shape)
        direction = np.arctan2(y, x).reshape(shape)
        coh = (mag > 0).astype(np.float64) if coherence is None else np.asarray(coherence, dtype=np.float64)
        return cls(
            theta=np.mod(direction, np.pi),
            direction=direction,
            magnitude=mag,
            coherence=coh,
            weights=(ok & (mag > noise_threshold)).astype(np.float64),
            valid=ok,
            block=int(block),
            input_shape=tuple(int(s) for s in input_shape),
            noise_threshold=float(noise_threshold),
        )

    def positions(self) -> np.ndarray:
        """(h, w, 2) block centres ``(x, y)`` in input-frame pixels."""
        return _positions(self.shape, self.block)

    @cached_property
    def unit(self) -> np.ndarray:
        """(h, w, 2) unit orientation vectors ``(cos theta, sin theta)``."""
        return np.stack([np.cos(self.theta), np.sin(self.theta)], axis=-1)


@lru_cache(maxsize=32)
def _positions_cached(shape: tuple[int, int], block: int) -> np.ndarray:
    h, w = shape
    c = (block - 1) / 2.0
    xs = np.arange(w) * block + c
    ys = np.arange(h) * block + c
    X, Y = np.meshgrid(xs, ys)
    out = np.stack([X, Y], axis=-1)
    out.flags.writeable = False
    return out


def _positions(shape, block) -> np.ndarray:
    return _positions_cached(tuple(int(s) for s in shape), int(block))


_MASK_SHARE: list = [None]  # (mask, a copy of it, key, share): the last mask's valid share per block


_MASK_BOXES: list = [None]  # (mask, (hb, wb), boxes): the last fixed mask's rectangles


def _mask_boxes(mask, hb: int, wb: int):
    """Rectangles ``(r0, r1, c0, c1)`` that together are exactly ``mask[:hb, :wb]``, for a fixed mask (cached);
    None for a mask that may change or that takes more than 16 rectangles (the ROI masks are a few)."""
    if not fixed(mask):
        return None
    c = _MASK_BOXES[0]
    if c is not None and c[0] is mask and c[1] == (hb, wb):
        return c[2]
    mk = mask[:hb, :wb]
    edges = np.diff(np.pad(mk, ((0, 0), (1, 1))).astype(np.int8), axis=1)  # +1 where a run starts, -1 past its end
    boxes, open_runs = [], {}  # runs of True per row, rows with the same runs merged
    for r in range(hb + 1):
        runs = set()
        if r < hb:
            starts, ends = np.flatnonzero(edges[r] == 1), np.flatnonzero(edges[r] == -1)
            runs = set(zip(starts.tolist(), ends.tolist()))
        for run in list(open_runs):
            if run not in runs:
                boxes.append((open_runs.pop(run), r) + run)
        for run in runs:
            open_runs.setdefault(run, r)
        if len(boxes) + len(open_runs) > 16:
            boxes = None
            break
    _MASK_BOXES[0] = (mask, (hb, wb), boxes)
    return boxes


def _mask_share(mask, mk, bmean, key) -> np.ndarray:
    """Share of unmasked pixels per block, kept for the stream's one mask (checked unchanged)."""
    c = _MASK_SHARE[0]
    if c is not None and c[0] is mask and c[2] == key and (fixed(mask) or np.array_equal(c[1], mask)):
        return c[3]
    share = bmean((~mk).astype(key[-1]))
    share.flags.writeable = False
    _MASK_SHARE[0] = (mask, None if fixed(mask) else mask.copy(), key, share)
    return share


def _zero_nonfinite(u, v, planes, mk):
    """Zero, in each of ``planes``, the pixels where the flow ``u, v`` is not finite.

    Returns the pixels left out (those and the mask's ``mk``), or None where
    every pixel is finite (then nothing is changed).
    """
    nonfinite = ~np.isfinite(u + v)
    if not nonfinite.any():
        return None
    for p in planes:
        np.copyto(p, 0.0, where=nonfinite)
    return nonfinite if mk is None else (nonfinite | mk)


def _block_result(theta, ct, st, mu, mv, mean_abs, mean_g, bad, mask, mk, bmean, key):
    """The block statistics' tuple from the block means (both paths): the signed mean, ``valid`` and ``rho``
    (and ``cos theta``, ``sin theta`` last: the direction reuses them where it is ``theta`` itself).

    ``bad``: the pixels left out (None: none; ``mk``: the mask's alone, whose
    per-block share is the same every frame); ``bmean`` the path's block mean.
    """
    signed = ct * mu
    signed += st * mv                          # mean G cos(theta - theta_hat)
    if bad is None:  # every pixel valid: rho is the mean itself
        valid = np.ones(theta.shape, bool)
        rho = mean_abs
    else:
        frac = _mask_share(mask, mk, bmean, key) if bad is mk else bmean((~bad).astype(key[-1]))
        valid = frac > 0
        rho = np.where(valid, mean_abs / np.where(valid, frac, 1.0), 0.0)
    return theta, mean_abs, mean_g, signed, valid, rho, ct, st


def _area_means(planes: np.ndarray, h: int, w: int) -> np.ndarray:
    """Block means of ``k`` stacked float32 planes ``(k, h B, w B)``: ``(k, h, w)`` float64.

    OpenCV's INTER_AREA resize by an integer factor is the ``B x B`` mean (and
    far faster than numpy reductions over short axes); a block never spans two
    planes stacked on top of each other, so one resize of the stack gives every
    plane's means (each block's sum is the same as the plane's own resize).
    """
    k, hb, wb = planes.shape
    small = cv2.resize(planes.reshape(k * hb, wb), (w, k * h), interpolation=cv2.INTER_AREA)
    return small.reshape(k, h, w).astype(np.float64)


_SCRATCH = threading.local()  # per thread: the float32 work planes of the last frame size


def _scratch(hb: int, wb: int):
    """Float32 planes ``(5, hb, wb)`` and ``(hb, wb)`` reused from frame to frame (per thread).

    Fresh pages of the size of a frame cost the kernel a page fault each on
    their first write, every frame; reused ones are also still in cache.
    """
    got = getattr(_SCRATCH, "planes", None)
    if got is None or got[1].shape != (hb, wb):
        got = (np.empty((5, hb, wb), np.float32), np.empty((hb, wb), np.float32))
        _SCRATCH.planes = got
    return got


@lru_cache(maxsize=32)
def _stacked_nearest(h: int, w: int, block: int) -> bool:
    """Whether OpenCV's nearest upsampling by ``block`` of one ``(h, w)`` plane and of two stacked ones
    is the exact replication of each cell into its block (checked once per geometry on an index image)."""
    idx = np.arange(2 * h * w, dtype=np.float32).reshape(2 * h, w)
    want = np.repeat(np.repeat(idx, block, 0), block, 1)
    one = cv2.resize(idx[:h], (w * block, h * block), interpolation=cv2.INTER_NEAREST)
    two = cv2.resize(idx, (w * block, 2 * h * block), interpolation=cv2.INTER_NEAREST)
    return bool(np.array_equal(one, want[: h * block]) and np.array_equal(two, want))


def _block_stats_f32(flow, block, h, w, mask):
    """:func:`_block_stats_numpy` of every flow but a float64 one, reduced in float32.

    Block means by OpenCV's INTER_AREA resize by an integer factor: the
    ``B x B`` mean, far faster than numpy reductions over short axes (it
    scales by a float32 ``1/B^2``, so float64 input takes numpy's exact sums).
    Six reused planes: both components copied in by one de-interleave, the
    moments ``u^2 - v^2``, ``u v``, ``u``, ``v`` and the length ``G`` reduced by
    one resize of their stack, the orientation's ``cos`` and ``sin`` upsampled
    together.
    """
    hb, wb = h * block, w * block
    dt = np.float32
    P, S = _scratch(hb, wb)  # P: u^2 - v^2, u v, u, v, G; S: scratch
    uv = P[2:4]
    u, v = P[2], P[3]
    src = flow[:hb, :wb]
    if src.dtype == np.float32 and src.strides[1:] == (8, 4):
        cv2.split(src, [u, v])  # OpenCV's de-interleave, into the planes
    else:
        np.copyto(uv, np.moveaxis(src, -1, 0), casting="unsafe")

    def moments():
        np.multiply(u, u, out=S)
        np.multiply(v, v, out=P[0])
        np.add(S, P[0], out=P[4])
        np.sqrt(P[4], out=P[4])  # G
        np.subtract(S, P[0], out=P[0])
        np.multiply(u, v, out=P[1])
        m = _area_means(P, h, w)  # the five planes' block means in one resize
        # mean G^2 cos 2theta, mean G^2 sin 2theta, the mean vector, mean G
        return m[0], 2.0 * m[1], m[2], m[3], m[4]

    mk = None
    if mask is not None:
        mk = mask[:hb, :wb]
        boxes = _mask_boxes(mask, hb, wb)
        if boxes is None:
            np.copyto(uv, 0.0, where=mk)
        else:  # the same zeros, written where they go
            for r0, r1, c0, c1 in boxes:
                uv[:, r0:r1, c0:c1] = 0.0
    bad = mk
    with np.errstate(over="ignore", invalid="ignore"):
        c2, s2, mu, mv, mean_g = moments()
        # as in _block_stats_numpy: the pixels to drop are looked for only when a block's sums are not finite
        finite = np.isfinite(c2 + mu + mv).all()
    if not finite and (dropped := _zero_nonfinite(u, v, (uv,), mk)) is not None:
        bad = dropped
        c2, s2, mu, mv, mean_g = moments()
    theta = 0.5 * np.arctan2(s2, c2)
    ct, st = np.cos(theta), np.sin(theta)
    if _stacked_nearest(h, w, block):  # cos and sin upsampled together, both products in one pass
        cs = np.empty((2, h, w), dt)
        cs[0], cs[1] = ct, st
        up = P[:2]
        cv2.resize(cs.reshape(2 * h, w), (wb, 2 * hb), dst=up.reshape(2 * hb, wb), interpolation=cv2.INTER_NEAREST)
        np.multiply(uv, up, out=up)
        proj = np.add(P[0], P[1], out=S)
    else:
        size = (wb, hb)
        proj = np.multiply(u, cv2.resize(ct.astype(dt), size, interpolation=cv2.INTER_NEAREST), out=S)
        proj += np.multiply(v, cv2.resize(st.astype(dt), size, interpolation=cv2.INTER_NEAREST), out=P[0])
    mean_abs = _area_means(np.abs(proj, out=proj)[None], h, w)[0]  # mean |G cos(theta - theta_hat)|

    def bmean(a):
        return cv2.resize(a, (w, h), interpolation=cv2.INTER_AREA).astype(np.float64)

    return _block_result(theta, ct, st, mu, mv, mean_abs, mean_g, bad, mask, mk, bmean, (h, w, block, dt))


def _block_stats_numpy(flow, block, h, w, mask):
    """Per block: ``theta_hat``, mean ``|G cos(theta - theta_hat)|``, mean ``G``, mean ``G cos(theta - theta_hat)``,
    valid, ``rho`` (numpy and OpenCV; see :func:`dominant_orientation`)."""
    if flow.dtype != np.float64:  # reduced in float32
        return _block_stats_f32(flow, block, h, w, mask)
    dt = np.float64
    u = np.array(flow[: h * block, : w * block, 0], dtype=dt, order="C")
    v = np.array(flow[: h * block, : w * block, 1], dtype=dt, order="C")

    def bmean(a):
        # Block means by numpy's sums (OpenCV's resize, which _block_stats_f32 uses,
        # scales by a float32 1/B^2).
        return a.reshape(h, block, w, block).sum(axis=(1, 3)) / (block * block)

    # two scratch images: one pass each for u^2, v^2, u^2 - v^2, u v; nothing else allocated per pixel
    uu, vv, t = np.empty_like(u), np.empty_like(u), np.empty_like(u)

    def moments():
        np.multiply(u, u, out=uu)
        np.multiply(v, v, out=vv)
        # mean G^2 cos 2theta, mean G^2 sin 2theta, the mean vector
        c2 = bmean(np.subtract(uu, vv, out=t))
        s2 = 2.0 * bmean(np.multiply(u, v, out=t))
        return c2, s2, bmean(u), bmean(v)

    mk = None
    if mask is not None:
        mk = mask[: h * block, : w * block]
        np.copyto(u, 0.0, where=mk)
        np.copyto(v, 0.0, where=mk)
    bad = mk
    with np.errstate(over="ignore", invalid="ignore"):
        c2, s2, mu, mv = moments()
        # A non-finite vector (NaN, inf, or one whose square overflows) makes its
        # block's sums non-finite: only then are the pixels to drop looked for
        # (a sum of finite means that overflows only makes the search find nothing).
        finite = np.isfinite(c2 + mu + mv).all()
    if not finite and (dropped := _zero_nonfinite(u, v, (u, v), mk)) is not None:
        bad = dropped
        c2, s2, mu, mv = moments()
    theta = 0.5 * np.arctan2(s2, c2)
    ct, st = np.cos(theta), np.sin(theta)
    size = (w * block, h * block)
    np.add(uu, vv, out=uu)
    mean_g = bmean(np.sqrt(uu, out=uu))        # mean G
    proj = np.multiply(u, cv2.resize(ct.astype(dt), size, interpolation=cv2.INTER_NEAREST), out=t)
    proj += np.multiply(v, cv2.resize(st.astype(dt), size, interpolation=cv2.INTER_NEAREST), out=vv)
    mean_abs = bmean(np.abs(proj, out=proj))   # mean |G cos(theta - theta_hat)|
    return _block_result(theta, ct, st, mu, mv, mean_abs, mean_g, bad, mask, mk, bmean, (h, w, block, dt))


def _block_sums(flow, mask, use_mask, y0, x0, block, skip):
    """A block's moment sums ``(c2, s2, mu, mv, g, k)`` in float64: ``sum(u^2 - v^2)``, ``sum(u v)``, ``sum(u)``,
    ``sum(v)``, ``sum(|(u, v)|)`` and the number of pixels summed; with ``skip``, leaving out the masked
    (``use_mask``) and non-finite pixels."""
    c2 = 0.0
    s2 = 0.0
    mu = 0.0
    mv = 0.0
    g = 0.0
    k = 0
    for y in range(y0, y0 + block):
        for x in range(x0, x0 + block):
            if skip and ((use_mask and mask[y, x]) or not abs(flow[y, x, 0] + flow[y, x, 1]) < np.inf):
                continue
            u = np.float64(flow[y, x, 0])
            v = np.float64(flow[y, x, 1])
            c2 += u * u - v * v
            s2 += u * v
            mu += u
            mv += v
            g += np.sqrt(u * u + v * v)
            k += 1
    return c2, s2, mu, mv, g, k


def _block_stats(flow, mask, use_mask, block, h, w, noise_threshold):
    """The whole reduction compiled, float64 sums: ``(theta, direction, rho, coherence, weights, valid)``.

    Block by block: a pass for the moments and the mean length, the
    orientation, a pass for the projections on it. A block with a masked
    pixel, or whose sums are not finite (a NaN or infinite vector), is summed
    again leaving those pixels out.
    """
    theta = np.zeros((h, w))
    direction = np.zeros((h, w))
    rho = np.zeros((h, w))
    coherence = np.zeros((h, w))
    weights = np.zeros((h, w))
    valid = np.zeros((h, w), np.bool_)
    inv = 1.0 / (block * block)
    for i in range(h):
        y0 = i * block
        for j in range(w):
            x0 = j * block
            checked = False
            if use_mask:
                for y in range(y0, y0 + block):
                    for x in range(x0, x0 + block):
                        checked |= mask[y, x]
            if not checked:
                c2, s2, mu, mv, g, k = _block_sums(flow, mask, False, y0, x0, block, False)
                checked = not abs(c2 + s2 + mu + mv + g) < np.inf
            if checked:
                c2, s2, mu, mv, g, k = _block_sums(flow, mask, use_mask, y0, x0, block, True)
            th = 0.5 * np.arctan2(2.0 * s2 * inv, c2 * inv)
            c = np.cos(th)
            s = np.sin(th)
            d = th + np.pi if c * (mu * inv) + s * (mv * inv) < 0 else th
            direction[i, j] = np.arctan2(np.sin(d), np.cos(d))
            t = th % np.pi
            theta[i, j] = 0.0 if t >= np.pi else t
            sa = 0.0
            for y in range(y0, y0 + block):
                for x in range(x0, x0 + block):
                    if checked and ((use_mask and mask[y, x]) or not abs(flow[y, x, 0] + flow[y, x, 1]) < np.inf):
                        continue
                    sa += abs(np.float64(flow[y, x, 0]) * c + np.float64(flow[y, x, 1]) * s)
            sa *= inv
            sg = g * inv
            if k > 0:
                valid[i, j] = True
                rho[i, j] = sa / (k * inv)
                weights[i, j] = 1.0 if rho[i, j] > noise_threshold else 0.0
            if sg > 0:
                coherence[i, j] = min(max(sa / sg, 0.0), 1.0)
    return theta, direction, rho, coherence, weights, valid


if _jit is not None:
    _block_sums = _jit.njit(_block_sums)
    _block_stats = _jit.njit(_block_stats)


def dominant_orientation(flow, block: int = 8, noise_threshold: float = 0.0, mask=None) -> OrientationField:
    """Reduce a dense flow field to its dominant orientation field.

    Parameters
    ----------
    flow : (H, W, 2) array_like
        Dense flow, ``[..., 0] = dx``, ``[..., 1] = dy`` (px / frame). NaN or
        infinite vectors are masked cells and contribute nothing.
    block : int
        Block size ``B``. The field has ``(H // B, W // B)`` cells; the last
        ``H % B`` rows and ``W % B`` columns, which do not fill a block, are
        dropped (as 320x240 -> 40x30 with ``B = 8`` in the thesis).
    noise_threshold : float
        Blocks whose projected magnitude ``rho`` is not above this
        (px / frame) get weight 0 (Table 5.1 uses 0.05).
    mask : (H, W) bool array_like, optional
        True where pixels contribute no flow (ROI masks), as if they were NaN.

    Returns
    -------
    OrientationField

    Notes
    -----
    With ``G``, ``theta`` the magnitude and angle of each valid flow vector in a
    block (METHOD 2):

    .. math::
        \\hat\\theta = \\tfrac12 \\operatorname{atan2}\\Big(\\sum G^2 \\sin 2\\theta,
        \\sum G^2 \\cos 2\\theta\\Big), \\qquad
        \\rho = \\frac{1}{n}\\sum |G \\cos(\\theta - \\hat\\theta)|

    where ``n`` is the number of valid pixels in the block (``B^2`` without
    masking). The coherence is ``sum |G cos(theta - theta_hat)| / sum G`` and
    the direction is ``theta_hat`` flipped by pi where
    ``sum G cos(theta - theta_hat) < 0``. ``G^2 cos 2theta = dx^2 - dy^2`` and
    ``G^2 sin 2theta = 2 dx dy``, so no angle is computed per pixel.

    References
    ----------
    A. R. Rao, R. C. Jain, "Computerized flow field analysis: oriented texture
    fields", IEEE TPAMI 14(7), 1992.

    Examples
    --------
    >>> import numpy as np
    >>> flow = np.zeros((16, 16, 2), np.float32); flow[..., 0] = -2.0
    >>> f = dominant_orientation(flow, block=8)
    >>> f.shape, float(f.magnitude[0, 0]), round(float(f.direction[0, 0]), 6)
    ((2, 2), 2.0, 3.141593)
    """
    flow = check_flow(flow, allow_nan=True)
    block = check_positive_int("block", block, maximum=min(flow.shape[:2]),
                               context=f"the flow ({flow.shape[1]}x{flow.shape[0]})")
    noise_threshold = check_nonneg_float("noise_threshold", noise_threshold)
    H, W = flow.shape[:2]
    h, w = H // block, W // block
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (H, W):
            raise InputError(f"`mask` must have the flow's shape {(H, W)}, got {mask.shape}")
    # Contiguous components in the input's precision: float32 flow (all of OpenCV's)
    # is reduced in float32, float64 fields (analytic ones) in float64.
    if _jit is not None and flow.dtype == np.float32 and _jit.use():  # the compiled reduction (float64 sums)
        theta, direction, rho, coherence, weights, valid = _block_stats(
            flow, np.zeros((1, 1), np.bool_) if mask is None else mask, mask is not None, block, h, w, noise_threshold)
        return OrientationField(theta=theta, direction=direction, magnitude=rho, coherence=coherence, weights=weights,
                                valid=valid, block=block, input_shape=(H, W), noise_threshold=noise_threshold)
    theta, mean_abs, mean_g, signed, valid, rho, ct, st = _block_stats_numpy(flow, block, h, w, mask)
    moving = mean_g > 0
    coherence = np.divide(mean_abs, mean_g, out=np.zeros((h, w)), where=moving)
    _clip(coherence, 0.0, 1.0, out=coherence)  # the ufunc behind np.clip
    # the direction: theta, or theta + pi where the block's flow points the other way, wrapped to (-pi, pi]
    # by atan2(sin, cos); where it is theta, its sine and cosine are those of the reduction
    flip = signed < 0
    if flip.any():
        d = theta[flip] + np.pi
        st, ct = st.copy(), ct.copy()
        st[flip], ct[flip] = np.sin(d), np.cos(d)
    direction = np.arctan2(st, ct)
    theta = np.mod(theta, np.pi, out=theta)
    theta[theta >= np.pi] = 0.0
    weights = (valid & (rho > noise_threshold)).astype(np.float64)
    return OrientationField(
        theta=theta,
        direction=direction,
        magnitude=rho,
        coherence=coherence,
        weights=weights,
        valid=valid,
        block=block,
        input_shape=(H, W),
        noise_threshold=noise_threshold,
    )
