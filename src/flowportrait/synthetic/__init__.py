"""Synthetic ground truth for tests, benchmarks and the demo.

``fields``: analytic linear fields of every portrait type; ``scenes``: short
labelled videos over real texture (escape, U-turn, turning camera).
"""

from .fields import (
    PORTRAIT_KINDS,
    ROTATIONS,
    STABILITIES,
    SyntheticField,
    affine_field,
    random_portrait_field,
    random_system,
)
from .scenes import SCENES, Scene, make_scene, write_scene

__all__ = [
    "SCENES", "Scene", "make_scene", "write_scene",
    "PORTRAIT_KINDS",
    "ROTATIONS",
    "STABILITIES",
    "SyntheticField",
    "affine_field",
    "random_portrait_field",
    "random_system",
]
