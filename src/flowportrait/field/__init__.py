"""Stage 2-3: the dominant orientation field and its windows."""

from .compare import fields_fit
from .orientation import OrientationField, dominant_orientation
from .windows import make_windows, window_grid

__all__ = ["OrientationField", "dominant_orientation", "make_windows", "window_grid", "fields_fit"]
