"""Dense optical flow between two frames, behind one registry.

>>> from flowportrait.flow import get_method, methods
>>> methods()
['dis', 'farneback', 'file', 'tvl1']

See :mod:`flowportrait.flow.interface` for the method contract and
:data:`DEFAULT_PARAMS` for every backend's parameters.
"""

from __future__ import annotations

from . import _file, _opencv  # noqa: F401  (registers the built-in backends)
from .interface import (
    DEFAULT_METHOD,
    DEFAULT_PARAMS,
    PARAMS,
    FlowMethod,
    Param,
    check_frames,
    get_method,
    methods,
    register,
)

__all__ = [
    "DEFAULT_METHOD",
    "DEFAULT_PARAMS",
    "PARAMS",
    "FlowMethod",
    "Param",
    "check_frames",
    "compute_flow",
    "get_method",
    "methods",
    "register",
]


def compute_flow(prev, next, method: str = DEFAULT_METHOD, **params):
    """One-call flow between two uint8 (H, W) frames; see :func:`get_method`.

    Builds the method each call; for a sequence, build it once with
    :func:`get_method` and reuse it (DIS keeps its state between calls).
    """
    return get_method(method, **params)(prev, next)
