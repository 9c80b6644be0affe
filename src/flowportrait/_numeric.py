"""Small numeric kernels shared across stages."""

from __future__ import annotations

import numpy as np

__all__ = ["norm2"]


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
