"""Camera motion from optical flow: rotation rates and the focus of expansion (METHOD 7).

For a moving camera the whole frame is one portrait whose critical point is
the focus of expansion (FOE), but only once the camera's rotation is taken
out: a turn adds a depth-free, nearly uniform field that moves the raw
whole-frame critical point far from the FOE. :func:`estimate_egomotion` fits
the rotation (3 rates) jointly with the FOE (2 coordinates) robustly and
returns an :class:`EgoMotion`.
"""

from ._estimate import EGOMOTION_STATUS, EgoMotion, estimate_egomotion
from ._model import ASSUMED_HFOV_DEG, assumed_focal, derotate, rotation_basis, rotation_matrix, rotational_flow

__all__ = [
    "EgoMotion",
    "estimate_egomotion",
    "EGOMOTION_STATUS",
    "rotational_flow",
    "rotation_basis",
    "rotation_matrix",
    "derotate",
    "assumed_focal",
    "ASSUMED_HFOV_DEG",
]
