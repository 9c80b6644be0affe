"""Per-frame window features: what the change criteria see of one frame.

The :class:`~flowportrait.detect.detector.Detector` builds one
:class:`FrameFeatures` per analysed frame (orientation field -> window fits ->
classification) and hands it to the scorer of the chosen preset
(``scorer.update(features) -> FrameScore``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["FrameFeatures"]


@dataclass(frozen=True)
class FrameFeatures:
    """Features of the ``n`` windows of one frame, plus the whole-frame fit.

    Attributes
    ----------
    frame : int
        0-based index of the input frame (scored from the flow between frames
        ``frame - 1`` and ``frame``).
    type : (n,) int8
        Portrait type codes (:data:`flowportrait.classify.PORTRAIT_TYPES`).
    critical_point : (n, 2) float64
        Critical points in input-frame pixels, NaN where there is none.
    fit : (n,) float64
        Fit ``C`` (eq. 4.27) in [0, 1], NaN where not fitted.
    magnitude : (n,) float64
        Mean dominant-flow magnitude over each window's cells (px / frame),
        masked and below-threshold cells counting as 0 motion.
    active : (n,) float64
        Fraction of each window's cells with motion above the noise threshold.
    status : (n,) int8
        Fit status codes (:data:`flowportrait.fits.STATUS_NAMES`).
    A : (n, 2, 2) float64, b : (n, 2) float64
        The fitted systems (input pixels).
    divergence : (n,) float64
        ``tr A`` (1 / frame): > 0 where the flow spreads out (a source).
    curl : (n,) float64
        ``A[1,0] - A[0,1]`` (1 / frame): > 0 clockwise on screen.
    window_rects : (n, 4) int64
        ``x, y, width, height`` of each window in input pixels.
    global_type : int
        Portrait type of one fit over the whole frame (METHOD 7).
    global_critical_point : (2,) float64
        Its critical point (focus of expansion for a forward-moving camera),
        NaN when there is none.
    global_fit : float
        Its fit ``C``.
    global_magnitude : float
        Mean dominant-flow magnitude over the whole field (px / frame).
    global_A : (2, 2) float64, global_b : (2,) float64
    frame_size : (int, int)
        ``(width, height)`` of the analysed frame in pixels.
    cell_magnitude, cell_direction : (h, w) float64 or None
        The analysed field's cells (after ego-motion compensation): magnitude
        (px / frame) and direction in ``(-pi, pi]``.
    cell_moving : (h, w) bool or None
        Cells above the noise threshold.
    residual_A : (2, 2) float64 or None
        The whole-frame fit of the compensated field (``global_A`` when no
        camera motion was removed).
    ego : EgoMotion or None
        The camera motion removed from this frame (None: not estimated).
    egomotion : EgoMotion or None
        The camera's rotation and focus of expansion (vehicle preset only).
    flow_residual : (3,) float64 or None
        How well the flow explains the image change
        (:func:`~flowportrait.detect._reliability.flow_residual`: change,
        unexplained, unexplained share); None for flow and field inputs
        without their frames.
    """

    frame: int
    type: np.ndarray
    critical_point: np.ndarray
    fit: np.ndarray
    magnitude: np.ndarray
    active: np.ndarray
    status: np.ndarray
    A: np.ndarray
    b: np.ndarray
    divergence: np.ndarray
    curl: np.ndarray
    window_rects: np.ndarray
    global_type: int
    global_critical_point: np.ndarray
    global_fit: float
    global_magnitude: float
    global_A: np.ndarray
    global_b: np.ndarray
    frame_size: tuple[int, int]
    cell_magnitude: np.ndarray | None = None
    cell_direction: np.ndarray | None = None
    cell_moving: np.ndarray | None = None
    residual_A: np.ndarray | None = None
    ego: object | None = None
    egomotion: Any = None
    flow_residual: np.ndarray | None = None

    @property
    def n_windows(self) -> int:
        return int(self.type.shape[0])
