"""The optical-flow registry: one object per backend, one call signature.

A flow method is built by :func:`get_method` and called on two frames::

    method = get_method("farneback", winsize=21)
    flow = method(prev, next)          # float32 (H, W, 2), prev(y, x) ~ next(y+dy, x+dx)
    method.name, method.params         # "farneback", {"pyr_scale": 0.5, ...}

Every method has

- ``__call__(prev, next) -> float32 (H, W, 2)`` for two ``uint8`` grayscale
  frames of one shape (``[..., 0]`` = dx, +right; ``[..., 1]`` = dy, +down);
- ``iter_flows(source)``: flows of a whole source (``n - 1`` flows for ``n``
  frames; for the ``file`` method, the source's own precomputed flows);
- ``.name`` and ``.params`` (every parameter used, JSON-serialisable, so a
  run can be reproduced from its log);
- ``from_source``: ``True`` only for ``file``, which does not compute flow
  from frames (see :class:`flowportrait.flow._file.FileFlow`).

:data:`PARAMS` holds one table of parameter specs per backend (default, type,
allowed range, help) and :data:`DEFAULT_PARAMS` the defaults alone; the
library, the config file and the CLI help all read these tables.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import FlowPortraitError, InputError

__all__ = [
    "FlowMethod",
    "Param",
    "PARAMS",
    "DEFAULT_PARAMS",
    "DEFAULT_METHOD",
    "get_method",
    "methods",
    "register",
    "check_frames",
]

#: The method used when none is named (the thesis uses Farneback).
DEFAULT_METHOD = "farneback"


@dataclass(frozen=True)
class Param:
    """Spec of one backend parameter.

    Attributes
    ----------
    default : Any
        Default value; ``None`` means "leave the backend's own value"
        (e.g. a DIS preset's), and is always accepted.
    type : type
        ``int``, ``float``, ``bool`` or ``str``.
    low, high : float, optional
        Inclusive bounds (``low_open``/``high_open`` make them exclusive).
    choices : tuple, optional
        Allowed values, instead of bounds.
    help : str
        One line for the CLI/config help.
    """

    default: Any
    type: type
    help: str = ""
    low: float | None = None
    high: float | None = None
    choices: tuple | None = None
    low_open: bool = False
    high_open: bool = False

    def allowed(self) -> str:
        """Human-readable allowed values, for error messages and help."""
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.type is bool:
            return "True or False"
        kind = {int: "an int", float: "a number", str: "a string"}.get(self.type, str(self.type))
        parts = []
        if self.low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {self.low:g}")
        if self.high is not None:
            parts.append(f"{'<' if self.high_open else '<='} {self.high:g}")
        return kind + (" " + " and ".join(parts) if parts else "")

    def check(self, method: str, name: str, value: Any) -> Any:
        """Return ``value`` converted to the parameter's type, or raise."""
        if value is None and self.default is None:
            return None
        bad = FlowPortraitError(
            f"flow method {method!r}: `{name}` must be {self.allowed()}, got {value!r}"
        )
        if self.type is bool:
            if isinstance(value, (bool, np.bool_)):
                value = bool(value)
            else:
                raise bad
        elif self.type is int:
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
                if isinstance(value, (float, np.floating)) and float(value).is_integer():
                    value = int(value)
                else:
                    raise bad
            value = int(value)
        elif self.type is float:
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
                raise bad
            value = float(value)
            if not math.isfinite(value):
                raise bad
        elif self.type is str:
            if not isinstance(value, str):
                raise bad
        if self.choices is not None:
            if value not in self.choices:
                raise bad
            return value
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            raise bad
        if self.high is not None and (value > self.high or (self.high_open and value == self.high)):
            raise bad
        return value


#: Parameter specs per backend name, filled by :func:`register`.
PARAMS: dict[str, dict[str, Param]] = {}
#: Default parameter values per backend name (derived from :data:`PARAMS`).
DEFAULT_PARAMS: dict[str, dict[str, Any]] = {}

_METHODS: dict[str, type[FlowMethod]] = {}


def check_frames(prev: np.ndarray, next: np.ndarray, method: str = "flow") -> None:
    """Raise :class:`InputError` unless both are uint8 (H, W) frames of one shape."""
    for label, f in (("prev", prev), ("next", next)):
        if not isinstance(f, np.ndarray) or f.dtype != np.uint8 or f.ndim != 2:
            desc = f"{f.dtype} {f.shape}" if isinstance(f, np.ndarray) else type(f).__name__
            raise InputError(
                f"{method}: `{label}` must be a uint8 grayscale frame (H, W), got {desc}"
            )
    if prev.shape != next.shape:
        raise InputError(
            f"{method}: `prev` and `next` must have one shape, got {prev.shape} and {next.shape}"
        )


class FlowMethod:
    """Base class of the flow backends.

    Subclasses set ``name`` and ``DEFAULTS`` (a ``{param: Param}`` table) and
    implement ``_setup()`` and ``_compute(prev, next)``. Construct them through
    :func:`get_method`, which validates the parameters.
    """

    name: str = ""
    DEFAULTS: dict[str, Param] = {}
    #: True for methods that read flows from their source instead of computing them.
    from_source: bool = False

    def __init__(self, **params: Any):
        allowed = self.DEFAULTS
        unknown = sorted(set(params) - set(allowed))
        if unknown:
            raise FlowPortraitError(
                f"unknown parameter(s) {', '.join(unknown)} for flow method {self.name!r}; "
                f"allowed: {', '.join(allowed) or '(none)'}"
            )
        values = {k: p.default for k, p in allowed.items()}
        for k, v in params.items():
            values[k] = allowed[k].check(self.name, k, v)
        self._given = values
        #: Every parameter used, JSON-serialisable (filled in by ``_setup``).
        self.params: dict[str, Any] = dict(values)
        self._setup()

    def _setup(self) -> None:
        """Build backend objects; may complete ``self.params`` with resolved values."""

    def _compute(self, prev: np.ndarray, next: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def __call__(self, prev: np.ndarray, next: np.ndarray) -> np.ndarray:
        """Dense flow from ``prev`` to ``next``.

        Parameters
        ----------
        prev, next : uint8 ndarray (H, W)

        Returns
        -------
        flow : float32 ndarray (H, W, 2)
            ``[..., 0]`` = dx (+right), ``[..., 1]`` = dy (+down), px/frame,
            such that ``prev(y, x) ~ next(y + dy, x + dx)``.
        """
        check_frames(prev, next, f"flow method {self.name!r}")
        import cv2

        try:
            flow = self._compute(prev, next)
        except cv2.error as exc:
            msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else "OpenCV error"
            raise InputError(
                f"flow method {self.name!r} failed on {prev.shape[1]}x{prev.shape[0]} frames: {msg}"
            ) from None
        return np.asarray(flow, dtype=np.float32)

    def iter_flows(self, source) -> Iterator[np.ndarray]:
        """Yield the flow between each pair of consecutive frames of ``source``.

        Gives ``n - 1`` flows for ``n`` frames; flow ``i`` is from frame ``i``
        to frame ``i + 1``.
        """
        if getattr(source, "kind", "frames") == "flow":
            raise FlowPortraitError(
                f"the source yields precomputed flows; use flow method 'file', not {self.name!r}"
            )
        prev = None
        for frame in source:
            if prev is not None:
                yield self(prev, frame)
            prev = frame

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"<flow method {self.name}({args})>"


def register(name: str) -> Callable[[type[FlowMethod]], type[FlowMethod]]:
    """Class decorator adding a flow backend to the registry under ``name``."""

    def deco(cls: type[FlowMethod]) -> type[FlowMethod]:
        cls.name = name
        _METHODS[name] = cls
        PARAMS[name] = dict(cls.DEFAULTS)
        DEFAULT_PARAMS[name] = {k: p.default for k, p in cls.DEFAULTS.items()}
        return cls

    return deco


def _load_builtin() -> None:
    from . import _file, _opencv  # noqa: F401  (importing registers them)


def methods() -> list[str]:
    """Names of the registered flow methods (``tvl1`` is listed even when
    opencv-contrib is missing; requesting it then raises
    :class:`~flowportrait.errors.MissingOptionalDependency`)."""
    _load_builtin()
    return sorted(_METHODS)


def get_method(name: str = DEFAULT_METHOD, **params: Any) -> FlowMethod:
    """Build the flow method registered as ``name`` with the given parameters.

    Parameters
    ----------
    name : str
        One of :func:`methods`: ``"farneback"`` (default), ``"dis"``,
        ``"tvl1"``, ``"file"``.
    **params
        Backend parameters; see ``PARAMS[name]`` / ``DEFAULT_PARAMS[name]``.

    Returns
    -------
    FlowMethod

    Raises
    ------
    FlowPortraitError
        Unknown name (the message lists the valid ones), unknown parameter or a
        value out of range (the message lists what is allowed).
    MissingOptionalDependency
        ``tvl1`` without opencv-contrib.

    Examples
    --------
    >>> m = get_method("farneback")
    >>> m.params["winsize"]
    15
    """
    _load_builtin()
    try:
        cls = _METHODS[name]
    except (KeyError, TypeError):
        raise FlowPortraitError(
            f"unknown flow method {name!r}; choose one of: {', '.join(sorted(_METHODS))}"
        ) from None
    return cls(**params)
