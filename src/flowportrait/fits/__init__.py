"""Stage 4: phase-portrait fits of windows, ``v = A p + b``, behind one registry.

Methods: ``lsq`` (direct affine least squares, closed form), ``irls`` (its
robust, iteratively reweighted variant), and the thesis's ``linear``, ``lm``
and ``cmaes`` where present. Every method is
``get_method(name)(data: WindowData, **options) -> FitResult``.
"""

from ._data import (
    MIN_CELLS,
    STATUS_MESSAGES,
    STATUS_NAMES,
    FitResult,
    WindowData,
    critical_points,
)
from .interface import get_method, methods, register

__all__ = [
    "WindowData", "FitResult", "MIN_CELLS", "STATUS_NAMES", "STATUS_MESSAGES",
    "critical_points", "get_method", "methods", "register",
]
