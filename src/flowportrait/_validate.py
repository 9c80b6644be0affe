"""Boundary validation helpers: each raises a one-line FlowPortraitError."""

from __future__ import annotations

import numbers

import numpy as np

from .errors import FlowPortraitError, InputError

__all__ = [
    "check_flow", "check_positive_int", "check_nonneg_float", "check_choice", "check_float_range",
    "check_int", "check_positive_float", "check_rng", "check_stack",
]


def check_flow(flow, *, allow_nan: bool = True, name: str = "flow") -> np.ndarray:
    """Return ``flow`` as a float array of shape (H, W, 2), or raise InputError."""
    arr = np.asarray(flow)
    if arr.ndim != 3 or arr.shape[-1] != 2:
        raise InputError(f"{name} must have shape (H, W, 2) (dx, dy per pixel), got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.floating):
        raise InputError(f"{name} must be a float array (float16/32/64), got dtype {arr.dtype}")
    if arr.shape[0] < 1 or arr.shape[1] < 1:
        raise InputError(f"{name} is empty: shape {arr.shape}")
    if not allow_nan and not np.isfinite(arr).all():
        raise InputError(f"{name} contains NaN or infinite values; mask them or fill them first")
    return arr


def check_positive_int(name: str, value, *, maximum: int | None = None, minimum: int = 1, context: str = "") -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise FlowPortraitError(f"`{name}` must be an integer >= {minimum}, got {value!r}")
    value = int(value)
    if value < minimum or (maximum is not None and value > maximum):
        allowed = f">= {minimum}" if maximum is None else f"from {minimum} to {maximum}"
        where = f" ({context})" if context else ""
        raise FlowPortraitError(f"`{name}` must be an integer {allowed}{where}, got {value}")
    return value


def check_nonneg_float(name: str, value) -> float:
    return check_float_range(name, value, 0.0, np.inf)


def check_float_range(name: str, value, lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False) -> float:
    if isinstance(value, (str, bytes)):  # "0.5" would pass float() here and fail far downstream
        raise FlowPortraitError(f"`{name}` must be a number, got the string {value!r}"[:300])
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise FlowPortraitError(f"`{name}` must be a number, got {value!r}") from None
    bad = not np.isfinite(x) and not (hi == np.inf and x == np.inf and not hi_open)
    bad = bad or (x < lo or (lo_open and x == lo)) or (x > hi or (hi_open and x == hi))
    if bad:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise FlowPortraitError(f"`{name}` must be in {lb}{lo:g}, {hi:g}{rb}, got {value!r}")
    return x


def check_choice(name: str, value, choices) -> str:
    if value not in choices:
        raise FlowPortraitError(f"`{name}` must be one of {', '.join(map(str, choices))}; got {value!r}")
    return value


def check_int(name: str, value, lo: int) -> int:
    """An integer ``>= lo`` (bools refused)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < lo:
        raise FlowPortraitError(f"`{name}` must be an int >= {lo}, got {value!r}")
    return int(value)


def check_positive_float(name: str, value) -> float:
    """A finite number ``> 0`` (bools refused)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not np.isfinite(value) or value <= 0:
        raise FlowPortraitError(f"`{name}` must be a finite number > 0, got {value!r}")
    return float(value)


def check_rng(rng) -> np.random.Generator:
    """A ``numpy.random.Generator`` from None, an int seed or a Generator (global state untouched)."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or (isinstance(rng, numbers.Integral) and not isinstance(rng, bool)):
        return np.random.default_rng(rng)
    raise FlowPortraitError(f"`rng` must be None, an int seed or a numpy Generator, got {type(rng).__name__}")


def check_stack(name: str, value, tail: tuple[int, ...], n: int | None = None) -> np.ndarray:
    """``value`` as a float64 array of shape ``(..., *tail)`` (``n`` stacked items when given)."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"`{name}` must be a numeric array, got {type(value).__name__}") from None
    want = "(..., " + ", ".join(map(str, tail)) + ")" if tail else "(...)"
    if tuple(arr.shape[arr.ndim - len(tail):]) != tuple(tail) or arr.ndim < len(tail):
        raise InputError(f"`{name}` must have shape {want}, got {arr.shape}")
    if n is not None and arr.size != n * int(np.prod(tail, dtype=np.int64)):
        raise InputError(f"`{name}` must hold {n} item(s) of shape {tuple(tail)}, got shape {arr.shape}")
    return arr
