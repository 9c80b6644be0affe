"""Stage 5: phase-portrait classification of fitted linear systems."""

from ._types import PORTRAIT_TYPES, ROTATION_NAMES, STABILITY_NAMES, UNDETERMINED_NAME, type_code, type_name
from .portrait import Portraits, PortraitTypes, Tolerances, classify, classify_matrices, classify_types

__all__ = [
    "PORTRAIT_TYPES", "STABILITY_NAMES", "ROTATION_NAMES", "UNDETERMINED_NAME", "type_code", "type_name",
    "Portraits", "PortraitTypes", "Tolerances", "classify", "classify_matrices", "classify_types",
]
