"""Synthetic ground truth for tests and benchmarks: analytic linear fields."""

from .fields import (
    PORTRAIT_KINDS,
    ROTATIONS,
    STABILITIES,
    SyntheticField,
    affine_field,
    random_portrait_field,
    random_system,
)

__all__ = [
    "PORTRAIT_KINDS",
    "ROTATIONS",
    "STABILITIES",
    "SyntheticField",
    "affine_field",
    "random_portrait_field",
    "random_system",
]
