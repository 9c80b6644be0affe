"""The Middlebury optical-flow colour coding (Baker et al. 2011).

Hue encodes the flow direction and saturation its magnitude relative to
``max_flow``: zero flow is white, a flow of length ``max_flow`` has the full
wheel colour, longer flow is drawn darker (the wheel colour times 0.75), and
cells without flow (NaN) are black. A rightward flow is red, downward (+y, as
``dy`` is down in image coordinates) is yellow, down-left green, leftward cyan,
upward blue and up-right magenta, as in the Middlebury benchmark's images.

Pass one fixed ``max_flow`` to every frame of a video so colours compare
across frames; ``None`` scales each image by its own largest flow.

This is a port of ``computeColor.m`` / ``flowToColor.m`` from the Middlebury
flow code (``atan2(-v, -u) / pi`` onto the 55-colour wheel RY=15, YG=6, GC=4,
CB=11, BM=13, MR=6), vectorised over the whole image.

References
----------
.. [1] S. Baker, D. Scharstein, J. P. Lewis, S. Roth, M. J. Black, R. Szeliski,
   "A Database and Evaluation Methodology for Optical Flow", IJCV 92(1), 2011.
"""

from __future__ import annotations

import math
from numbers import Real

import numpy as np

from ..errors import FlowPortraitError, InputError

__all__ = ["COLORWHEEL", "make_colorwheel", "flow_to_color", "color_wheel_image"]


def make_colorwheel() -> np.ndarray:
    """The Middlebury colour wheel.

    Returns
    -------
    ndarray of uint8, shape (55, 3)
        RGB colours, starting at red and turning through yellow, green, cyan,
        blue and magenta (segments RY=15, YG=6, GC=4, CB=11, BM=13, MR=6).
    """
    ry, yg, gc, cb, bm, mr = 15, 6, 4, 11, 13, 6
    wheel = np.zeros((ry + yg + gc + cb + bm + mr, 3), dtype=np.int64)
    col = 0
    wheel[col : col + ry, 0] = 255
    wheel[col : col + ry, 1] = np.floor(255 * np.arange(ry) / ry)
    col += ry
    wheel[col : col + yg, 0] = 255 - np.floor(255 * np.arange(yg) / yg)
    wheel[col : col + yg, 1] = 255
    col += yg
    wheel[col : col + gc, 1] = 255
    wheel[col : col + gc, 2] = np.floor(255 * np.arange(gc) / gc)
    col += gc
    wheel[col : col + cb, 1] = 255 - np.floor(255 * np.arange(cb) / cb)
    wheel[col : col + cb, 2] = 255
    col += cb
    wheel[col : col + bm, 2] = 255
    wheel[col : col + bm, 0] = np.floor(255 * np.arange(bm) / bm)
    col += bm
    wheel[col : col + mr, 2] = 255 - np.floor(255 * np.arange(mr) / mr)
    wheel[col : col + mr, 0] = 255
    return wheel.astype(np.uint8)


#: The 55 wheel colours, RGB uint8 (55, 3); read-only.
COLORWHEEL = make_colorwheel()
COLORWHEEL.setflags(write=False)


def flow_to_color(flow: np.ndarray, max_flow: float | None = None) -> np.ndarray:
    """Colour-code a flow field with the Middlebury wheel.

    Parameters
    ----------
    flow : array_like of float, shape (H, W, 2)
        ``[..., 0]`` = dx (+right), ``[..., 1]`` = dy (+down), px/frame. NaN (in
        either component) marks a cell without flow. Reduced fields (one vector
        per block) work the same way.
    max_flow : float, optional
        Flow length drawn at full saturation; longer vectors are darkened.
        Give the same value for every frame to compare colours across frames.
        ``None`` uses this image's largest finite flow length (and 1 when the
        image has no motion at all, so zero flow is white).

    Returns
    -------
    ndarray of uint8, shape (H, W, 3)
        RGB image.

    Raises
    ------
    InputError
        If ``flow`` is not a real (H, W, 2) array.
    FlowPortraitError
        If ``max_flow`` is not a positive finite number.

    Notes
    -----
    With ``(u, v) = flow / max_flow``, ``r = |(u, v)|``, the angle is
    ``a = atan2(-v, -u) / pi`` in ``[-1, 1]``, mapped to the wheel position
    ``(a + 1) / 2 * (ncols - 1)`` and linearly interpolated between neighbouring
    wheel colours ``c``; the colour is ``1 - r (1 - c)`` for ``r <= 1`` and
    ``0.75 c`` beyond, scaled to ``floor(255 * .)``.

    Examples
    --------
    >>> import numpy as np
    >>> f = np.array([[[1.0, 0.0], [0.0, 0.0], [np.nan, 0.0]]])
    >>> flow_to_color(f, max_flow=1.0).tolist()
    [[[255, 0, 0], [255, 255, 255], [0, 0, 0]]]
    """
    f = np.asarray(flow)
    if f.ndim != 3 or f.shape[2] != 2 or not np.issubdtype(f.dtype, np.number) or np.iscomplexobj(f):
        raise InputError(
            f"`flow` must be a real array of shape (H, W, 2), got {f.dtype} array of shape {f.shape}"
        )
    f = f.astype(np.float64)
    # +0.0 turns -0.0 into +0.0 so that atan2(-v, -u) of a rightward flow is -pi (red)
    u = f[..., 0] + 0.0
    v = f[..., 1] + 0.0
    nan = ~(np.isfinite(u) & np.isfinite(v))
    u[nan] = 0.0
    v[nan] = 0.0
    rad = np.hypot(u, v)
    if max_flow is None:
        top = float(rad.max()) if rad.size else 0.0
        scale = top if top > 0 else 1.0
    else:
        if isinstance(max_flow, bool) or not isinstance(max_flow, Real) or not math.isfinite(max_flow) or max_flow <= 0:
            raise FlowPortraitError(f"`max_flow` must be a positive finite number or None, got {max_flow!r}")
        scale = float(max_flow)
    u = u / scale
    v = v / scale
    rad = rad / scale

    ncols = COLORWHEEL.shape[0]
    a = np.arctan2(-v, -u) / np.pi
    fk = (a + 1) / 2 * (ncols - 1)  # 0 .. ncols-1
    k0 = np.floor(fk).astype(np.int64)
    k1 = k0 + 1
    k1[k1 == ncols] = 0
    frac = (fk - k0)[..., None]
    wheel = COLORWHEEL.astype(np.float64) / 255
    col = (1 - frac) * wheel[k0] + frac * wheel[k1]
    inside = (rad <= 1)[..., None]
    col = np.where(inside, 1 - rad[..., None] * (1 - col), col * 0.75)
    img = np.floor(255 * col)
    img[nan] = 0
    return img.astype(np.uint8)


def color_wheel_image(size: int = 151) -> np.ndarray:
    """A legend for :func:`flow_to_color`: the wheel as a disc.

    Parameters
    ----------
    size : int
        Width and height in pixels (at least 8).

    Returns
    -------
    ndarray of uint8, shape (size, size, 3)
        RGB image. Pixel ``(y, x)`` shows the colour of the flow pointing from
        the centre to it, with the disc's radius as ``max_flow`` (so right is
        red and down is yellow, in image axes); outside the disc is white.
    """
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 8:
        raise FlowPortraitError(f"`size` must be an int of at least 8, got {size!r}")
    c = (size - 1) / 2
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float64)
    flow = np.dstack([(xx - c) / c, (yy - c) / c])
    img = flow_to_color(flow, max_flow=1.0)
    img[np.hypot(flow[..., 0], flow[..., 1]) > 1] = 255
    return img
