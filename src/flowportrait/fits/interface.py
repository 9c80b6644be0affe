"""The fit-method registry: one signature for every phase-portrait fit.

A method is a callable ``method(data: WindowData, **options) -> FitResult``.
Options every method accepts: ``rng`` (seed or ``numpy.random.Generator``, used
by stochastic methods, ignored by the others). Unknown option names raise.
"""

from __future__ import annotations

from collections.abc import Callable

from ..errors import FlowPortraitError
from ._data import FitResult, WindowData

__all__ = ["get_method", "register", "methods"]

FitMethod = Callable[..., FitResult]

_METHODS: dict[str, FitMethod] = {}


def register(name: str) -> Callable[[FitMethod], FitMethod]:
    """Decorator adding a fit method to the registry under ``name``."""

    def deco(func: FitMethod) -> FitMethod:
        _METHODS[name] = func
        func.method_name = name  # type: ignore[attr-defined]
        return func

    return deco


def methods() -> list[str]:
    """Names of the registered fit methods."""
    _load_builtin()
    return sorted(_METHODS)


def get_method(name: str) -> FitMethod:
    """Return the fit method registered as ``name``.

    Raises
    ------
    FlowPortraitError
        For an unknown name; the message lists the valid ones.
    """
    _load_builtin()
    try:
        return _METHODS[name]
    except KeyError:
        raise FlowPortraitError(
            f"unknown fit method {name!r}; choose one of: {', '.join(sorted(_METHODS))}"
        ) from None


def _load_builtin() -> None:
    # Importing the implementation modules registers them.
    from . import _lsq  # noqa: F401

    for mod in ("_linear", "_nonlinear"):
        try:
            __import__(f"{__package__}.{mod}")
        except ModuleNotFoundError as exc:  # not written yet / optional
            if exc.name != f"{__package__}.{mod}":
                raise
