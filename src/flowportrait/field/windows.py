"""Windows over the reduced field (METHOD 3; thesis 4.1 "Flow classification by region")."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .._validate import check_positive_int
from ..errors import FlowPortraitError
from ..fits._data import WindowData
from .orientation import OrientationField

__all__ = ["make_windows", "window_grid"]


def _pair(name: str, value) -> tuple[int, int]:
    if isinstance(value, (tuple, list)):
        if len(value) != 2:
            raise FlowPortraitError(f"`{name}` must be an int or a (rows, cols) pair, got {value!r}")
        r, c = value
    else:
        r = c = value
    r = check_positive_int(name, r)
    c = check_positive_int(name, c)
    return r, c


def _starts(length: int, size: int, step: int, cover: bool) -> np.ndarray:
    starts = np.arange(0, length - size + 1, step)
    if cover and starts[-1] + size < length:
        starts = np.append(starts, length - size)
    return starts


def window_grid(shape: tuple[int, int], size, stride=None, cover: bool = False) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """Top-left cell indices of the windows scanned over a field of ``shape``.

    Parameters
    ----------
    shape : (h, w)
        Reduced field shape in cells.
    size : int or (rows, cols) or None
        Window size ``N`` in cells; None = the whole field is one window.
    stride : int or (rows, cols) or None
        Step between windows in cells; None = the window size
        (non-overlapping). Windows that would run past the field are not made,
        so a remainder smaller than a window at the bottom/right is unused...
    cover : bool
        ... unless ``cover`` is true: then one more row/column of windows is
        placed flush with the bottom/right edge, overlapping its neighbour, so
        that every cell lies in some window.

    Returns
    -------
    rows, cols : (n,) int64
        Top-left cell of each window, row-major order.
    (nr, nc) : grid shape of the windows.
    """
    h, w = shape
    if size is None:
        size = (h, w)
    nr_, nc_ = _pair("window", size)
    if nr_ > h or nc_ > w:
        raise FlowPortraitError(
            f"`window` must be a positive int no larger than the field ({w}x{h} cells), got {nr_}x{nc_}"
            if nr_ != nc_ else
            f"`window` must be a positive int no larger than the field ({w}x{h} cells), got {nr_}"
        )
    sr, sc = (nr_, nc_) if stride is None else _pair("stride", stride)
    r0 = _starts(h, nr_, sr, cover)
    c0 = _starts(w, nc_, sc, cover)
    R, C = np.meshgrid(r0, c0, indexing="ij")
    return R.ravel().astype(np.int64), C.ravel().astype(np.int64), (len(r0), len(c0))


def make_windows(field: OrientationField, size=None, stride=None, cover: bool = False) -> WindowData:
    """Cut the orientation field into windows of ``size`` cells.

    Parameters
    ----------
    field : OrientationField
    size, stride, cover : see :func:`window_grid`.

    Returns
    -------
    WindowData
        ``n`` windows, ``M = rows * cols`` cells each (row-major inside the
        window), positions in input-frame pixels, windows' rectangles in input
        pixels.

    Examples
    --------
    >>> import numpy as np
    >>> from flowportrait.field import dominant_orientation
    >>> f = dominant_orientation(np.ones((240, 320, 2), np.float32), block=8)
    >>> d = make_windows(f, 10)
    >>> d.n_windows, d.n_cells, int(d.x[1]), int(d.width[0])
    (12, 100, 80, 80)
    """
    g = _geometry(tuple(field.shape), _key(size), _key(stride), bool(cover), int(field.block))
    if g.whole:  # one window of the whole field: views, no gather
        def take(a, k=()):
            return a.reshape((1, -1) + k)
    else:
        flat = g.flat

        def take(a, k=()):  # rows of k values by take (an index of rows costs several times more)
            return a.reshape((-1,) + k).take(flat, axis=0) if k else a.reshape(-1)[flat]
    return WindowData(
        positions=g.positions,
        vectors=take(field.vectors, (2,)),
        orientation=take(field.theta),
        weights=take(field.weights),
        x=g.x,
        y=g.y,
        width=g.width,
        height=g.height,
        cell_size=float(field.block),
        grid_shape=g.grid,
        offsets=g.offsets,
        layout=g.layout,
    )


def _key(v):
    return tuple(v) if isinstance(v, (tuple, list)) else v


class _Geometry:
    """Index arrays and rectangles of one window layout (cached: fields repeat their shape)."""

    __slots__ = ("flat", "whole", "positions", "x", "y", "width", "height", "grid", "offsets", "layout")


@lru_cache(maxsize=64)
def _geometry(shape, size, stride, cover, block) -> _Geometry:
    from .orientation import _positions

    rows, cols, grid = window_grid(shape, size, stride, cover)
    nr, nc = shape if size is None else ((size, size) if not isinstance(size, tuple) else size)
    dr, dc = np.meshgrid(np.arange(nr), np.arange(nc), indexing="ij")
    ri = rows[:, None] + dr.ravel()[None, :]
    ci = cols[:, None] + dc.ravel()[None, :]
    allpos = _positions(shape, block)
    g = _Geometry()
    g.flat = ri * shape[1] + ci
    g.whole = g.flat.shape[0] == 1 and np.array_equal(g.flat[0], np.arange(shape[0] * shape[1]))
    g.positions = allpos[ri, ci]
    g.x, g.y = cols * block, rows * block
    g.width = np.full(rows.shape, nc * block, dtype=np.int64)
    g.height = np.full(rows.shape, nr * block, dtype=np.int64)
    g.grid = grid
    g.offsets = allpos[rows, cols]
    g.layout = np.stack([dc.ravel() * float(block), dr.ravel() * float(block)], axis=-1)
    for a in (g.flat, g.positions, g.x, g.y, g.width, g.height, g.offsets, g.layout):
        a.flags.writeable = False
    return g
