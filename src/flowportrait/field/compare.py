"""The fit between two orientation fields (thesis 4.4.3, eq. 4.27)."""

from __future__ import annotations

import numpy as np

from ..errors import FlowPortraitError
from .orientation import OrientationField
from .windows import make_windows

__all__ = ["fields_fit"]


def fields_fit(a: OrientationField, b: OrientationField, size=None, stride=None, cover: bool = False) -> np.ndarray:
    """Fit ``C`` between two orientation fields, window by window.

    Parameters
    ----------
    a, b : OrientationField
        Two fields of one shape and block size (e.g. the same scene at two
        times).
    size, stride, cover
        Windows as in :func:`~flowportrait.field.make_windows`; None = one
        window over the whole field.

    Returns
    -------
    C : (n,) float64
        ``1 - sum_w |sin(theta_a - theta_b)| / sum_w`` per window, in ``[0, 1]``
        (1: identical orientations), over the cells with motion in both fields
        (``w = w_a w_b``); NaN for a window with no such cell.

    Notes
    -----
    Eq. 4.27, ``C = 1 - S / (N^2 / 2)`` with ``S`` the sum of the triangle areas
    ``|sin| / 2`` spanned by the two unit orientation vectors of each cell
    (eq. 4.5), generalised to cell weights. Orientations, not directions: a
    reversed flow fits perfectly, as in the thesis.

    Examples
    --------
    >>> import numpy as np
    >>> from flowportrait.field import dominant_orientation
    >>> f = np.zeros((8, 8, 2)); f[..., 0] = 1.0
    >>> g = np.zeros((8, 8, 2)); g[..., 0] = 1.0; g[:, 4:, :] = (0.0, 1.0)
    >>> fields_fit(dominant_orientation(f, 1), dominant_orientation(g, 1)).round(3).tolist()
    [0.5]
    """
    if a.shape != b.shape or a.block != b.block:
        raise FlowPortraitError(
            f"the fields must have one shape and block size, got {a.shape} (block {a.block}) "
            f"and {b.shape} (block {b.block})"
        )
    wa = make_windows(a, size, stride, cover)
    wb = make_windows(b, size, stride, cover)
    ua, ub = wa.unit, wb.unit
    sin = np.abs(ua[..., 0] * ub[..., 1] - ua[..., 1] * ub[..., 0])
    w = wa.weights * wb.weights
    sw = w.sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(sw > 0, 1.0 - (w * sin).sum(1) / np.where(sw > 0, sw, 1.0), np.nan)
