"""Phase-portrait type, stability and rotation codes."""

from __future__ import annotations

__all__ = [
    "PORTRAIT_TYPES",
    "STILL", "UNIFORM", "DEGENERATE", "NODE", "SADDLE", "STAR_NODE",
    "IMPROPER_NODE", "CENTER", "SPIRAL",
    "STABILITY_NAMES", "ROTATION_NAMES", "UNKNOWN",
    "STABLE", "UNSTABLE", "NEUTRAL", "CW", "CCW",
    "type_name", "type_code", "UNDETERMINED_NAME",
]

STILL = 0
UNIFORM = 1
DEGENERATE = 2
NODE = 3
SADDLE = 4
STAR_NODE = 5
IMPROPER_NODE = 6
CENTER = 7
SPIRAL = 8

#: Type names by code (index = code).
PORTRAIT_TYPES = (
    "still", "uniform", "degenerate", "node", "saddle",
    "star_node", "improper_node", "center", "spiral",
)

#: Label of a window whose type the data cannot tell (``Portraits.labels``);
#: not a type code: ``Portraits.type`` keeps the best guess there.
UNDETERMINED_NAME = "undetermined"

UNKNOWN = -1
STABLE = 0
UNSTABLE = 1
NEUTRAL = 2
STABILITY_NAMES = {UNKNOWN: None, STABLE: "stable", UNSTABLE: "unstable", NEUTRAL: "neutral"}

CW = 0
CCW = 1
ROTATION_NAMES = {UNKNOWN: None, CW: "cw", CCW: "ccw"}


def type_name(code: int) -> str:
    return PORTRAIT_TYPES[int(code)]


def type_code(name: str) -> int:
    try:
        return PORTRAIT_TYPES.index(name)
    except ValueError:
        raise ValueError(f"unknown portrait type {name!r}; one of {', '.join(PORTRAIT_TYPES)}") from None
