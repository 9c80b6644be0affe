"""The moving-camera scorer (preset ``vehicle``): turns and flow that breaks the camera's portrait.

For a camera on a vehicle the whole frame is one portrait: the rotational
flow of the camera plus a translational flow radiating from the focus of
expansion (FOE) (METHOD 7). Every analysed frame gets an
:class:`~flowportrait.egomotion.EgoMotion` (estimated from the frame's
dominant orientation field, :func:`egomotion_of`), and three criteria, each
1 at its threshold:

* ``turn``: ``|yaw rate|`` in degrees per second over ``turn_rate``
  (the camera's own rotation, measured, not the raw flow's shift), frame by
  frame: smoothing it over time would delay the turn's start and end (on
  KITTI 00 a median over 3 frames lowers the turn AUC from 1.000 to 0.999);
* ``foe_shift``: distance of the FOE from its median over the last
  ``reference_s`` seconds, in frame diagonals, over ``cp_shift`` (the
  heading changes against the direction of travel: a skid, a lane change),
  also the median of the last ``smooth_s`` seconds;
* ``portrait_break``: the largest fraction, over the windows, of cells
  whose flow the camera's motion cannot explain (:func:`breaking_cells`:
  flow across the lines from the FOE, or towards the FOE while the camera
  moves forward, i.e. negative depth), over
  ``break_fraction``: an overtaking car, a crossing pedestrian. Each
  window's fraction is averaged over the last ``smooth_s`` seconds (causal),
  so a one-frame flow failure (a fast, repetitive facade at the frame's
  edge) does not count, while a car that stays in view does.

``score`` is the largest criterion, ``anomaly`` is ``score >= 1``. Frames
where the camera does not translate have no FOE: ``foe_shift`` is 0 and
only rotation and the perpendicular residual count.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from .criteria import FrameScore
from .presets import DetectorConfig

__all__ = ["VehicleScorer", "egomotion_of", "vehicle_flow_params", "BREAK_Z", "EGOMOTION_COLUMNS"]

#: A cell breaks the portrait when its residual is this many robust standard deviations.
BREAK_Z = 4.0
#: ... plus this fraction of the flow's length (sin 30 degrees).
BREAK_REL = 0.5
#: The residual scale is never taken below this (px / frame): flow noise of a good backend.
MIN_SIGMA = 0.1
#: Windows with fewer cells than this are not judged.
MIN_WINDOW_CELLS = 4
#: DIS preset of the vehicle preset unless one is given: ``fast`` misses some of a turn's large displacements.
VEHICLE_DIS_PRESET = "medium"
#: Per-frame columns the vehicle preset adds to ``frames.csv``.
EGOMOTION_COLUMNS = ("foe_x", "foe_y", "yaw_rate", "pitch_rate", "roll_rate", "global_fit")


def vehicle_flow_params(config: DetectorConfig, flow_name: str, params=None) -> dict:
    """The flow parameters of a run: with the vehicle scorer and DIS, the ``medium`` preset unless one is given."""
    p = dict(params or {})
    if config.scorer == "vehicle" and flow_name == "dis":
        p.setdefault("preset", VEHICLE_DIS_PRESET)
    return p


def egomotion_of(fld, config: DetectorConfig):
    """The camera motion of one orientation field, with the config's focal length (0: assumed)."""
    from ..egomotion import estimate_egomotion

    focal = config.focal if config.focal > 0 else None
    return estimate_egomotion(fld, focal, min_flow=max(config.noise_threshold, 1e-6))


class VehicleScorer:
    """Scores turns and portrait breaks of a moving camera (see the module notes).

    Parameters
    ----------
    config : DetectorConfig
    fps : float, optional
        Frame rate (30 when unknown) for ``turn_rate`` and ``reference_s``.
    """

    component_names = ("turn", "foe_shift", "portrait_break")

    def __init__(self, config: DetectorConfig, fps: float | None = None):
        self.config = config
        self.fps = float(fps) if fps else 30.0
        self._foes: deque = deque(maxlen=config.frames(config.reference_s, fps))
        k = config.frames(config.smooth_s, fps)
        self._breaks: deque = deque(maxlen=k)
        self._shifts: deque = deque(maxlen=k)

    def reset(self) -> None:
        for buf in (self._foes, self._breaks, self._shifts):
            buf.clear()

    def update(self, features) -> FrameScore:
        cfg = self.config
        n = features.n_windows
        ego = getattr(features, "egomotion", None)
        if ego is None or not np.isfinite(ego.omega).all():
            return FrameScore(0.0, 0, {k: 0.0 for k in self.component_names}, np.zeros(n, bool))
        turn = abs(math.degrees(ego.yaw_rate) * self.fps) / cfg.turn_rate
        shift = 0.0
        if np.isfinite(ego.foe).all():
            if self._foes:
                ref = np.median(np.asarray(self._foes), axis=0)
                w, h = features.frame_size
                shift = float(np.hypot(*(ego.foe - ref)) / np.hypot(w, h)) / cfg.cp_shift
            self._foes.append(np.asarray(ego.foe, float))
        self._shifts.append(shift)
        shift = float(np.median(self._shifts))
        frac = window_break_fractions(features.window_rects, ego, features.frame_size, cfg.block)
        if self._breaks and self._breaks[-1].shape != frac.shape:
            self._breaks.clear()
        self._breaks.append(np.nan_to_num(frac, nan=0.0))
        frac = np.where(np.isfinite(frac), np.mean(np.asarray(self._breaks), axis=0), np.nan)
        changed = frac >= cfg.break_fraction
        brk = float(np.nanmax(frac)) / cfg.break_fraction if np.isfinite(frac).any() else 0.0
        comps = {"turn": float(turn), "foe_shift": float(shift), "portrait_break": brk}
        score = max(comps.values())
        return FrameScore(float(score), int(score >= 1.0), comps, changed)


def breaking_cells(ego) -> np.ndarray:
    """(n,) bool: cells whose flow the estimated camera motion does not explain.

    The nearest flow the camera's motion can make at a cell points away from
    the FOE (towards it when the camera reverses) with any length; a cell
    breaks when its distance ``d`` from it exceeds ``BREAK_Z * sigma +
    BREAK_REL * |flow|`` (an angular tolerance of 30 degrees on top of the
    noise: flow errors grow with the displacement). Without translation the
    nearest flow is zero: the whole derotated flow counts.
    """
    sigma = max(float(ego.sigma), MIN_SIGMA)
    perp, radial = ego.residual[:, 0], ego.residual[:, 1]
    if ego.translating:
        sign = 1.0 if ego.forward else -1.0
        d = np.hypot(perp, np.minimum(sign * radial, 0.0))
    else:
        d = np.hypot(perp, radial)
    return d > BREAK_Z * sigma + BREAK_REL * np.hypot(perp, radial)


def judged_cells(ego, frame_size, margin: float) -> np.ndarray:
    """(n,) bool: cells whose flow ends inside the frame, ``margin`` px from its edges.

    Content that leaves the frame has no match in the next one, and flow
    there is unreliable; such cells are not judged.
    """
    W, H = frame_size
    end = ego.positions + (ego.vectors if ego.vectors is not None else 0.0)
    return ((end[:, 0] >= margin) & (end[:, 0] <= W - 1 - margin) & (end[:, 1] >= margin)
            & (end[:, 1] <= H - 1 - margin))


def window_break_fractions(rects, ego, frame_size, margin: float) -> np.ndarray:
    """Per window ``(x, y, w, h)`` the fraction of its judged cells that break the camera's portrait.

    Cells whose flow ends within ``margin`` px of the frame's edges are not
    judged (:func:`judged_cells`); NaN where a window has fewer than
    ``MIN_WINDOW_CELLS`` judged cells.
    """
    rects = np.asarray(rects, float).reshape(-1, 4)
    if ego.positions.shape[0] == 0:
        return np.full(rects.shape[0], np.nan)
    keep = judged_cells(ego, frame_size, margin)
    bad = breaking_cells(ego)[keep]
    px, py = ego.positions[keep, 0], ego.positions[keep, 1]
    inside = ((px[None] >= rects[:, :1]) & (px[None] < rects[:, :1] + rects[:, 2:3])
              & (py[None] >= rects[:, 1:2]) & (py[None] < rects[:, 1:2] + rects[:, 3:4]))
    cnt = inside.sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = (inside & bad[None]).sum(1) / cnt
    return np.where(cnt >= MIN_WINDOW_CELLS, frac, np.nan)
