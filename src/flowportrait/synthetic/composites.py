"""Labelled datasets composited over real footage: a known anomaly added to real video.

Three scenes, each a set of clips cut from real footage of ordinary pedestrians
(e.g. the CUHK Avenue training videos), with one object of known motion added:

``"walkway"`` (a bike among walkers)
    A real texture patch (a crop of a scikit-image sample photograph, with two
    dark wheels) crosses the clip at 2-3 times the walking speed measured in
    the footage, in a straight line. In every other clip it is in view from
    the first frame (as in 7 of the 12 UCSD Ped2 test clips); in the others it
    enters from an edge at a random frame.
``"counterflow"`` (a walker against the flow)
    A lane of textured walkers crosses the footage in one direction at walking
    speed; one walker walks the lane the other way, at the same speed. In every
    other clip it is in view from the first frame. The lane's row and direction
    are the camera's, one for all the clips, chosen from the footage's own flow
    (:func:`quiet_lane`): the band its walkers cover is one that the footage's
    own pedestrians do not walk against, so the premise holds (one walker
    against the lane, everyone else in its band with it). Recipe version 4;
    before it (version 3) the lane's row was drawn at 45-75 % of the height and
    its direction at random for each clip, and in most clips the footage's own
    pedestrians walked against the lane in its band through the normal frames
    (in Avenue they walk along those rows both ways), labelled normal.
``"walker_uturn"`` (a walker turning back, the thesis's U-turn on a walkway)
    Two lanes of textured walkers cross the footage at walking speed, one each
    way, ``UTURN_LANE_GAP`` = 40 px apart (a tall walker, 35 px, and room).
    One walker of the first lane turns back into the other lane on a half
    circle of radius 20 px (half the gap, as the vehicle of ``synth uturn``)
    at its own walking speed, then walks on with the other lane. The label
    follows ``synth uturn``: a frame is abnormal while the walker moves on its
    arc (its motion from the frame before lies on the arc, frames
    ``[turn_start + 1, turn_end + 1)``); before and after it walks with a
    lane, as everyone does. In every other clip the clip starts with the
    walker on its arc (a turn in progress, a random 10-50 % of it done); in
    the others the arc starts at a random frame of 30-55 % of the clip.

Frames are abnormal while at least a quarter of the added object is in view
(``walker_uturn``: and while it is on its arc).
The walking speed ``v`` of a clip is measured on its own background frames:
the 90th percentile of the Farneback flow magnitude over the pixels that move
(more than 0.25 px/frame), the median over 8 frame pairs (about 1.2 px/frame
for Avenue at 320x180 and 25 fps). Nothing is fitted to a detector.

The footage is never shipped: the scenes read it from a path (a video file,
a folder of videos, or a folder of frames), and refuse to run without one.

Coordinates follow METHOD.md: ``x`` = column, ``y`` = row, in frame pixels.

Examples
--------
>>> from flowportrait.synthetic.composites import make_composite  # doctest: +SKIP
>>> ds = make_composite("walkway", "../shared/data/avenue-normal", n_clips=4, seed=0)  # doctest: +SKIP
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from numbers import Integral, Real
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .._validate import MAX_FPS
from ..errors import FlowPortraitError, InputError
from .scenes import (
    MIN_FRAMES,
    VIDEO_CODECS,
    Scene,
    _composite,
    _dump_json,
    _soft,
    _texture_patch,
    _walker_sprite,
)

__all__ = [
    "COMPOSITES",
    "CompositeDataset",
    "make_composite",
    "write_composite",
    "walking_speed",
    "quiet_lane",
    "VIDEO_SUFFIXES",
]

#: Names accepted by :func:`make_composite`.
COMPOSITES: tuple[str, ...] = ("walkway", "counterflow", "walker_uturn")

#: Version of the scenes' recipe, written to ``scene.json``: a change of it changes the frames or the labels.
COMPOSITE_VERSION = 4

#: Default clips per dataset and frames per clip.
DEFAULT_CLIPS = 6
DEFAULT_FRAMES = 150

#: Width the footage is resized to by default (aspect kept), the project's working size.
DEFAULT_WIDTH = 320

#: Suffixes of the video files a background folder may hold.
VIDEO_SUFFIXES = (".avi", ".mp4", ".mov", ".mkv", ".mpg", ".mpeg", ".m4v", ".wmv")

#: A frame is abnormal while at least this fraction of the added object is in view.
VISIBLE_FRACTION = 0.25

#: Speed of the walkway's patch in walking speeds.
BIKE_SPEED_RATIO = (2.0, 3.0)
#: Height of the walkway's patch as a fraction of the frame height (a cyclist seen from a
#: high camera, about as tall as a walker: 27 px at 320x180).
BIKE_HEIGHT = 0.15
#: Distance between the two lanes of ``walker_uturn`` in px (walkers are 22-35 px tall); the U-turn's
#: radius is half of it.
UTURN_LANE_GAP = 40.0
#: Half the height of the counterflow lane's band in px: the counter-flow walker walks 6-10 px off the lane's
#: row and walkers are at most 38 px tall (19 px each side), so the walkers' motion lies within 29 px of it.
LANE_MARGIN = 29
#: Frame pairs whose flow chooses the counterflow lane (a walker takes 200 frames or more to cross a clip at the
#: working size: every 5th pair of a 150-frame clip sees each one several times).
LANE_PAIRS = 30
#: A frame pair holds a walker against the counterflow lane where at least this many pixels of the lane's band
#: move against it (an 8 x 8 px cell, a quarter of the smallest walker's box, 26 x 11 px).
LANE_OBJECT_PX = 64

_LABEL_CONVENTION = {
    "walkway": "1 while at least a quarter of the fast patch (the bike) is in view",
    "counterflow": "1 while at least a quarter of the counter-flow walker is in view (the lane's band chosen where "
                   "the footage's own pedestrians do not walk against it)",
    "walker_uturn": "1 while the turning walker moves on its half-circle arc (its motion from the frame before "
                    "lies on the arc), frames [turn_start + 1, turn_end + 1), and at least a quarter of it is in view",
}


@dataclass(frozen=True, eq=False)
class CompositeDataset:
    """Clips of one composite scene.

    Attributes
    ----------
    name : str
        One of :data:`COMPOSITES`.
    clips : tuple of Scene
        One labelled clip each (``info``: its source, walking speed, the object's
        track and speed, ``present_from_start``, ``onset``).
    fps : float
    info : dict
        ``params`` (the arguments), ``label_convention``, ``background`` (the sources).
    """

    name: str
    clips: tuple[Scene, ...]
    fps: float
    info: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(sum(c.n_frames for c in self.clips))


# --------------------------------------------------------------------------- footage
def _background_sources(background) -> list[Path]:
    if background is None:
        raise InputError(
            "this scene is composited onto real footage: give a background video, a folder of videos "
            "or a folder of frames (--background PATH), e.g. the CUHK Avenue training videos"
        )
    p = Path(background).expanduser()
    if not p.exists():
        raise InputError(f"background {str(p)!r} does not exist")
    if p.is_file():
        return [p]
    videos = sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in VIDEO_SUFFIXES)
    return videos or [p]


def _read_windows(sources: list[Path], n_clips: int, T: int, size, rng) -> tuple[list, float, tuple, list]:
    """Pick ``n_clips`` non-overlapping windows of ``T`` frames and decode them (uint8, resized)."""
    from ..io.video import open_source

    counts, fps, in_size = [], None, None
    for s in sources:
        with open_source(s, kind="frames") as src:
            n = src.n_frames
            if n is None:
                n = sum(1 for _ in src)
            counts.append(int(n))
            fps = fps or src.fps
            in_size = in_size or src.input_size
    cands = [(k, start) for k, n in enumerate(counts) for start in range(0, n - T + 1, T)]
    if len(cands) < n_clips:
        raise InputError(
            f"the background ({', '.join(str(s) for s in sources)}) has {sum(counts)} frames: too few for "
            f"{n_clips} clips of {T} frames that do not overlap; ask for fewer or shorter clips"
        )
    pick = sorted(cands[i] for i in rng.choice(len(cands), size=n_clips, replace=False))
    if size is None:
        w = min(DEFAULT_WIDTH, in_size[0])
        size = (w, max(2, int(round(in_size[1] * w / in_size[0] / 2)) * 2))
    clips = []
    for k, start in pick:
        frames = []
        with open_source(sources[k], kind="frames", resize=size) as src:
            for i, f in enumerate(src):
                if i >= start + T:
                    break
                if i >= start:
                    frames.append(f)
        if len(frames) < T:
            raise InputError(
                f"{str(sources[k])!r} decoded fewer frames than it reports ({start + len(frames)} of "
                f"{counts[k]}); cannot cut a clip of {T} frames at frame {start}"
            )
        clips.append(np.stack(frames))
    return clips, float(fps or 25.0), size, [(str(sources[k]), int(s)) for k, s in pick]


def walking_speed(frames: np.ndarray, pairs: int = 8) -> float:
    """The walking speed of footage in px/frame (see the module docstring).

    The 90th percentile of the Farneback flow magnitude over moving pixels
    (> 0.25 px/frame), the median over ``pairs`` frame pairs spread over the
    clip; 0.5 px/frame when nothing moves.
    """
    T = frames.shape[0]
    vals = []
    for t in np.linspace(0, T - 2, min(pairs, T - 1)).astype(int):
        fl = cv2.calcOpticalFlowFarneback(frames[t], frames[t + 1], None, 0.5, 3, 15, 3, 5, 1.2, 0)
        m = np.hypot(fl[..., 0], fl[..., 1])
        moving = m[m > 0.25]
        if moving.size >= 20:
            vals.append(float(np.percentile(moving, 90)))
    return max(0.5, float(np.median(vals))) if vals else 0.5


# --------------------------------------------------------------------------- sprites
def _gray_sample(name: str) -> np.ndarray:
    from skimage import data

    img = getattr(data, name)().astype(np.float32)
    return img.mean(axis=2) if img.ndim == 3 else img


def _bike_sprite(rng, h: int, w: int) -> np.ndarray:
    """A textured rounded box (rider and frame) over two dark wheels, (h, w, 2) premultiplied."""
    H, W = h + 4, w + 4
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    cx, cy = (W - 1) / 2, 2 + 0.4 * h
    hx, hy, rc = w / 2 - 3, 0.4 * h - 2, 4.0
    qx = np.maximum(np.abs(xx - cx) - hx, 0)
    qy = np.maximum(np.abs(yy - cy) - hy, 0)
    body = _soft(rc - np.hypot(qx, qy))
    r = 0.2 * h
    wy = H - 3 - r
    wheels = np.maximum(_soft(r - np.hypot(xx - (cx - 0.3 * w), yy - wy)),
                        _soft(r - np.hypot(xx - (cx + 0.3 * w), yy - wy)))
    src = _gray_sample(str(rng.choice(["astronaut", "coffee", "chelsea"])))
    tex = _texture_patch(rng, src, H, W, rng.choice([rng.uniform(40, 90), rng.uniform(160, 215)]),
                         rng.uniform(22, 32))
    tyre = _texture_patch(rng, src, H, W, 35.0, 8.0)
    tex = np.where(wheels > body, tyre, tex)
    alpha = np.maximum(body, wheels)
    return np.dstack([tex * alpha, alpha]).astype(np.float32)


def _visible(track: np.ndarray, w: float, h: float, W: int, H: int) -> np.ndarray:
    """Fraction of a ``w x h`` box centred on each track point that lies in the frame."""
    x, y = track[:, 0], track[:, 1]
    ox = np.clip(np.minimum(x + w / 2, W - 0.5) - np.maximum(x - w / 2, -0.5), 0, None)
    oy = np.clip(np.minimum(y + h / 2, H - 0.5) - np.maximum(y - h / 2, -0.5), 0, None)
    return ox * oy / (w * h)


def _crossing(rng, T, W, H, speed, w, present: bool, y_range, heading_sd=0.2):
    """A straight track across the frame: in view at frame 0 when ``present``, else entering at an onset."""
    sign = float(rng.choice([-1.0, 1.0]))
    ang = rng.uniform(-heading_sd, heading_sd)
    v = speed * np.array([sign * math.cos(ang), math.sin(ang)])
    y0 = rng.uniform(*y_range) * H
    if present:
        onset = 0
        along = rng.uniform(0.15, 0.55) * W
        x0 = along if sign > 0 else W - 1 - along
    else:
        onset = int(rng.integers(int(0.15 * T), int(0.45 * T) + 1))
        x0 = -w / 2 if sign > 0 else W - 1 + w / 2
    t = np.arange(T, dtype=float) - onset
    track = np.column_stack([x0 + v[0] * t, y0 + v[1] * t])
    return track, v, onset


def _finish(frames: np.ndarray, rng) -> np.ndarray:
    frames += 1.0 * rng.standard_normal(frames.shape, dtype=np.float32)
    return np.clip(np.rint(frames), 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------- scenes
def _walkway_clip(bg: np.ndarray, present: bool, rng) -> tuple[np.ndarray, np.ndarray, dict]:
    T, H, W = bg.shape
    v_walk = walking_speed(bg)
    ratio = rng.uniform(*BIKE_SPEED_RATIO)
    h = max(12, int(round(BIKE_HEIGHT * H)))
    w = int(round(1.3 * h))
    sprite = _bike_sprite(rng, h, w)
    track, v, onset = _crossing(rng, T, W, H, ratio * v_walk, w, present, (0.4, 0.75))
    heading = math.atan2(v[1], v[0]) if v[0] > 0 else math.atan2(-v[1], -v[0])  # the sprite stays upright
    frames = bg.astype(np.float32)
    gains = 1.0 + 0.02 * rng.standard_normal(T)
    for t in range(T):
        _composite(frames[t], sprite, track[t, 0], track[t, 1], heading, gains[t])
    labels = (_visible(track, w, h, W, H) >= VISIBLE_FRACTION).astype(np.int8)
    info = {"walking_speed": v_walk, "speed_ratio": ratio, "speed": float(np.hypot(*v)),
            "velocity": v.tolist(), "object_size": [w, h], "present_from_start": bool(present),
            "onset": onset, "track": track.astype(np.float32)}
    return _finish(frames, rng), labels, info


def _lane(rng, src, T, W, y, direction, v_walk, jitter, keep=None) -> tuple[list, list]:
    """Walkers crossing the frame along row ``y`` (+- ``jitter`` px) at walking speed, never an empty lane.

    ``keep(track, sprite)``, when given, says whether a walker may join (e.g. it never overlaps the
    added object); the spacing is drawn for every walker alike.
    """
    tracks, sprites = [], []
    t0 = -(W + 40) / (0.8 * v_walk)
    while t0 < T:
        sp = _walker_sprite(rng, src)
        speed = v_walk * rng.uniform(0.85, 1.15)
        x_start = -sp.shape[1] if direction > 0 else W - 1 + sp.shape[1]
        t = np.arange(T, dtype=float) - t0
        track = np.column_stack([x_start + direction * speed * t, np.full(T, y + rng.uniform(-jitter, jitter))])
        if keep is None or keep(track, sp):
            tracks.append(track)
            sprites.append(sp)
        t0 += (sp.shape[1] + rng.uniform(10, 40)) / speed
    return tracks, sprites


def quiet_lane(clips, speeds, rng, pairs: int = LANE_PAIRS) -> tuple[float, float, list[float]]:
    """The row and direction of a lane whose band the footage's own walkers do not walk against.

    For each clip (``(T, H, W)`` uint8 frames of one camera, its walking speed
    in ``speeds``), the horizontal Farneback flow of ``pairs`` frame pairs spread
    over it (the parameters of :func:`walking_speed`); a pixel moves against a
    lane going ``d`` (+1 right, -1 left) where ``-d dx`` exceeds half the
    walking speed. Candidates: every row ``y`` at least ``LANE_MARGIN`` px from
    the top and the bottom, both directions; the lane's band is the rows within
    ``LANE_MARGIN`` px of ``y`` (where its walkers and the counter-flow walker
    are drawn). A pair *holds a walker against the lane* where at least
    ``LANE_OBJECT_PX`` pixels of the band move against it. The lane is drawn at
    random among the candidates with the fewest such pairs over all the clips:
    one lane for the camera, as a walkway is. Nothing is fitted to a detector.

    Returns
    -------
    (row, direction, against)
        ``against``: per clip, the share of its pairs that hold a walker against the lane.
    """
    H = int(clips[0].shape[1])
    m = int(LANE_MARGIN)
    if H <= 2 * m:
        return (H - 1) / 2.0, float(rng.choice([-1.0, 1.0])), [float("nan")] * len(clips)
    y = np.arange(m, H - m)
    dirty = []
    for frames, v_walk in zip(clips, speeds):
        T = frames.shape[0]
        ts = np.linspace(0, T - 2, min(pairs, T - 1)).astype(int)
        d = np.zeros((2, len(y)))
        for t in ts:
            dx = cv2.calcOpticalFlowFarneback(frames[t], frames[t + 1], None, 0.5, 3, 15, 3, 5, 1.2, 0)[..., 0]
            rows = np.stack([np.count_nonzero(-dx > 0.5 * v_walk, axis=1),  # against a lane going right
                             np.count_nonzero(dx > 0.5 * v_walk, axis=1)])  # against a lane going left
            cs = np.concatenate([np.zeros((2, 1)), np.cumsum(rows, axis=1)], axis=1)
            d += (cs[:, y + m + 1] - cs[:, y - m]) >= LANE_OBJECT_PX
        dirty.append(d / len(ts))
    total = np.sum(dirty, axis=0)
    best = np.flatnonzero(total.ravel() == total.min())
    k, i = divmod(int(rng.choice(best)), len(y))
    return float(y[i]), (1.0, -1.0)[k], [float(d[k, i]) for d in dirty]


def _counterflow_clip(bg: np.ndarray, present: bool, rng, lane=None, v_walk=None) -> tuple[np.ndarray, np.ndarray, dict]:
    """``lane``: ``(row, direction, against)`` of :func:`quiet_lane` (default: from this clip alone); ``v_walk``:
    the clip's :func:`walking_speed` when already measured."""
    T, H, W = bg.shape
    v_walk = walking_speed(bg) if v_walk is None else v_walk
    src = _gray_sample("camera")
    if lane is None:
        y, d, against = quiet_lane([bg], [v_walk], rng)
        lane = (y, d, against[0])
    lane_y, lane_dir, against = lane
    tracks, sprites = _lane(rng, src, T, W, lane_y, lane_dir, v_walk, 6.0)
    counter = _walker_sprite(rng, src)
    h, w = counter.shape[:2]
    c_speed = v_walk * rng.uniform(0.9, 1.1)
    while True:  # the counter walker goes against the lane
        track, v, onset = _crossing(rng, T, W, H, c_speed, w, present, (0.0, 1.0), heading_sd=0.0)
        if np.sign(v[0]) != lane_dir:
            break
    track[:, 1] = lane_y + rng.choice([-1.0, 1.0]) * rng.uniform(6, 10)
    frames = bg.astype(np.float32)
    for t in range(T):
        for tr, sp in zip(tracks, sprites):
            _composite(frames[t], sp, tr[t, 0], tr[t, 1], 0.0, 1.0)
        _composite(frames[t], counter, track[t, 0], track[t, 1], 0.0, 1.0)
    labels = (_visible(track, w, h, W, H) >= VISIBLE_FRACTION).astype(np.int8)
    info = {"walking_speed": v_walk, "lane_y": lane_y, "lane_direction": lane_dir, "lane_against": against,
            "lane_walkers": len(tracks), "speed": float(c_speed), "velocity": v.tolist(),
            "object_size": [w, h], "present_from_start": bool(present), "onset": onset,
            "track": track.astype(np.float32)}
    return _finish(frames, rng), labels, info


def _uturn_clip(bg: np.ndarray, present: bool, rng) -> tuple[np.ndarray, np.ndarray, dict]:
    T, H, W = bg.shape
    v_walk = walking_speed(bg)
    src = _gray_sample("camera")
    r = UTURN_LANE_GAP / 2
    yc = rng.uniform(0.45, 0.7) * H
    side = float(rng.choice([-1.0, 1.0]))  # the first lane below (+1) or above (-1) the second
    y_a, y_b = yc + side * r, yc - side * r
    dir_a = float(rng.choice([-1.0, 1.0]))
    turner = _walker_sprite(rng, src)
    h, w = turner.shape[:2]
    speed = v_walk * rng.uniform(0.9, 1.1)
    n_arc = math.pi * r / speed  # frames on the half circle
    if present:
        turn_start = -int(round(rng.uniform(0.1, 0.5) * n_arc))
    else:
        turn_start = int(rng.integers(int(0.3 * T), int(0.55 * T) + 1))
    turn_end = turn_start + int(math.ceil(n_arc))
    x_apex = rng.uniform(0.3, 0.7) * W  # the arc's far point, in view
    x_turn = x_apex - dir_a * r
    t = np.arange(T, dtype=float)
    theta = np.clip(math.pi * (t - turn_start) / n_arc, 0.0, math.pi)
    before, after = t < turn_start, t >= turn_start + n_arc
    x = np.where(before, x_turn - dir_a * speed * (turn_start - t),
                 np.where(after, x_turn - dir_a * speed * (t - turn_start - n_arc), x_turn + dir_a * r * np.sin(theta)))
    y = yc + (y_a - yc) * np.cos(theta)
    track = np.column_stack([x, y])

    def clear(tr, sp):  # a lane walker never overlaps the turning walker
        gx = np.abs(tr[:, 0] - track[:, 0]) < (sp.shape[1] + w) / 2 + 2
        gy = np.abs(tr[:, 1] - track[:, 1]) < (sp.shape[0] + h) / 2 - 4
        return not np.any(gx & gy)

    lanes = [_lane(rng, src, T, W, y_a, dir_a, v_walk, 3.0, clear),
             _lane(rng, src, T, W, y_b, -dir_a, v_walk, 3.0, clear)]
    frames = bg.astype(np.float32)
    for k in range(T):
        for tracks, sprites in lanes:
            for tr, sp in zip(tracks, sprites):
                _composite(frames[k], sp, tr[k, 0], tr[k, 1], 0.0, 1.0)
        _composite(frames[k], turner, track[k, 0], track[k, 1], 0.0, 1.0)
    on_arc = (t >= turn_start + 1) & (t < turn_end + 1)  # by motion: the step from frame t - 1 lies on the arc
    labels = (on_arc & (_visible(track, w, h, W, H) >= VISIBLE_FRACTION)).astype(np.int8)
    info = {"walking_speed": v_walk, "speed": float(speed), "lane_y": [float(y_a), float(y_b)],
            "lane_direction": dir_a, "lane_walkers": [len(lanes[0][0]), len(lanes[1][0])],
            "turn_start": turn_start, "turn_end": turn_end, "turn_center": [float(x_turn), float(yc)],
            "turn_radius": float(r), "angular_velocity": float(-dir_a * side * speed / r),
            "object_size": [w, h], "present_from_start": bool(present), "onset": max(turn_start, 0),
            "track": track.astype(np.float32)}
    return _finish(frames, rng), labels, info


def make_composite(
    name: str,
    background,
    *,
    n_clips: int = DEFAULT_CLIPS,
    n_frames: int | None = None,
    size: tuple[int, int] | None = None,
    seed: int | None = 0,
    fps: float | None = None,
) -> CompositeDataset:
    """Composite a labelled dataset over real footage.

    Parameters
    ----------
    name : {"walkway", "counterflow", "walker_uturn"}
    background : path-like
        A video file, a folder of video files (all are used) or a folder of frames.
    n_clips : int
        Number of clips (>= 1), cut from non-overlapping stretches of the footage;
        clips 1, 3, 5, ... have the object in view (``walker_uturn``: on its arc) from their
        first frame.
    n_frames : int, optional
        Frames per clip (>= 60; default 150).
    size : (int, int), optional
        Frame size (width, height); default the footage resized to 320 px wide.
    seed : int, optional
        Same seed and footage, same dataset.
    fps : float, optional
        Frame rate written; default the footage's.

    Returns
    -------
    CompositeDataset

    Raises
    ------
    FlowPortraitError
        An unknown name or an invalid option.
    InputError
        No background, a missing one, or one too short for the clips asked for.
    """
    if not isinstance(name, str) or name not in COMPOSITES:
        raise FlowPortraitError(f"unknown composite scene {name!r}; valid names are: {', '.join(COMPOSITES)}")
    n_frames = DEFAULT_FRAMES if n_frames is None else n_frames
    if isinstance(n_frames, bool) or not isinstance(n_frames, Integral) or n_frames < MIN_FRAMES:
        raise FlowPortraitError(f"`n_frames` must be an int >= {MIN_FRAMES}, got {n_frames!r}")
    if isinstance(n_clips, bool) or not isinstance(n_clips, Integral) or n_clips < 1:
        raise FlowPortraitError(f"`n_clips` must be an int >= 1, got {n_clips!r}")
    if size is not None:
        ok = (isinstance(size, (tuple, list)) and len(size) == 2
              and all(isinstance(s, Integral) and not isinstance(s, bool) for s in size))
        if not ok or size[0] < 128 or size[1] < 96:
            raise FlowPortraitError(f"`size` must be (width, height) ints of at least (128, 96), got {size!r}")
        size = (int(size[0]), int(size[1]))
    if fps is not None and (isinstance(fps, bool) or not isinstance(fps, Real) or not math.isfinite(fps)
                            or not 0 < fps <= MAX_FPS):
        raise FlowPortraitError(f"`fps` must be a positive number up to {MAX_FPS:g}, got {fps!r}")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, Integral) or seed < 0):
        raise FlowPortraitError(f"`seed` must be a non-negative int or None, got {seed!r}")
    rng = np.random.default_rng(seed)
    sources = _background_sources(background)
    windows, src_fps, size, picked = _read_windows(sources, int(n_clips), int(n_frames), size, rng)
    fps = float(fps) if fps is not None else src_fps
    maker = {"walkway": _walkway_clip, "counterflow": _counterflow_clip, "walker_uturn": _uturn_clip}[name]
    extra = [{} for _ in windows]
    if name == "counterflow":  # one lane for the camera, chosen from the footage of every clip
        speeds = [walking_speed(bg) for bg in windows]
        y, d, against = quiet_lane(windows, speeds, rng)
        extra = [{"lane": (y, d, a), "v_walk": v} for a, v in zip(against, speeds)]
    clips = []
    for k, (bg, (src, start)) in enumerate(zip(windows, picked)):
        frames, labels, info = maker(bg, k % 2 == 0, rng, **extra[k])
        info.update({"background": src, "background_start": start, "clip": k + 1})
        frames.setflags(write=False)
        labels.setflags(write=False)
        clips.append(Scene(name=f"{name}{k + 1:02d}", frames=frames, labels=labels, fps=fps, info=info))
    info = {
        "params": {"name": name, "version": COMPOSITE_VERSION, "background": [str(s) for s in sources], "n_clips": int(n_clips),
                   "n_frames": int(n_frames), "size": list(size), "seed": seed, "fps": fps},
        "label_convention": _LABEL_CONVENTION[name],
        "visible_fraction": VISIBLE_FRACTION,
    }
    return CompositeDataset(name=name, clips=tuple(clips), fps=fps, info=info)


def _ucsd_ranges(labels: np.ndarray) -> str:
    """0/1 labels -> the 1-based inclusive MATLAB list of a UCSD ``.m`` file, e.g. ``[5:90, 140:150]``."""
    padded = np.r_[0, np.asarray(labels, np.int8), 0]
    d = np.diff(padded)
    starts, ends = np.flatnonzero(d == 1) + 1, np.flatnonzero(d == -1)
    return "[" + ", ".join(f"{a}:{b}" for a, b in zip(starts, ends)) + "]"


def write_composite(ds: CompositeDataset, out_dir, *, codec: str = "MJPG", layout: str = "csv") -> dict[str, Any]:
    """Write a composite as a dataset folder that ``flowportrait evaluate`` reads.

    ``layout="csv"`` (default, for ``evaluate csv``): ``clipNN.avi`` (one per
    clip) and ``labels.csv`` (``video,frame,label,scene``, every frame of every
    clip; ``scene`` = the composite's name, so ``evaluate --continuous`` runs
    the clips as one stream). ``layout="ucsd"`` (for ``evaluate ucsd``): the UCSD
    Anomaly Dataset's layout, ``Test/TestNNN/001.tif ...`` (lossless frames) and
    ``Test/<name>.m`` in the official form, one ``TestVideoFile{end+1}.gt_frame
    = [a:b, ...];`` line per clip. Both write ``scene.json`` (the parameters and
    each clip's ground truth).

    Returns
    -------
    dict
        ``"videos"`` (list of Path: the videos or the frame folders), ``"labels"``
        (the table or the ``.m`` file), ``"json"``.
    """
    if not isinstance(ds, CompositeDataset):
        raise FlowPortraitError(f"`ds` must be a CompositeDataset, got {type(ds).__name__}")
    if codec not in VIDEO_CODECS:
        raise FlowPortraitError(f"unknown codec {codec!r}; valid codecs are: {', '.join(VIDEO_CODECS)}")
    if layout not in ("csv", "ucsd"):
        raise FlowPortraitError(f"unknown layout {layout!r}; valid layouts are: csv, ucsd")
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create output folder {str(out)!r}: {exc.strerror}") from exc
    if layout == "ucsd":
        return _write_ucsd(ds, out)
    videos = []
    rows = []
    for k, clip in enumerate(ds.clips, start=1):
        path = out / f"clip{k:02d}{VIDEO_CODECS[codec][0]}"
        w, h = clip.size
        vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*codec), float(clip.fps), (w, h), isColor=False)
        if not vw.isOpened():
            raise InputError(f"OpenCV cannot write {codec} video to {str(path)!r}")
        try:
            for f in clip.frames:
                vw.write(np.ascontiguousarray(f))
        finally:
            vw.release()
        videos.append(path)
        rows += [(path.name, i, int(v), ds.name) for i, v in enumerate(clip.labels.tolist())]
    labels = out / "labels.csv"
    with labels.open("w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["video", "frame", "label", "scene"])
        wr.writerows(rows)
    return {"videos": videos, "labels": labels, "json": _write_meta(ds, out, videos, labels, codec)}


def _write_meta(ds: CompositeDataset, out: Path, videos: list[Path], labels: Path, codec: str) -> Path:
    meta = out / "scene.json"
    doc = {
        "name": ds.name,
        "clips": len(ds.clips),
        "n_frames": ds.n_frames,
        "fps": ds.fps,
        "codec": codec,
        "labels": str(labels.relative_to(out)),
        "n_abnormal": int(sum(int(np.count_nonzero(c.labels)) for c in ds.clips)),
        "info": ds.info,
        "per_clip": {videos[k].name: {"n_frames": c.n_frames, "n_abnormal": int(np.count_nonzero(c.labels)),
                                      **c.info} for k, c in enumerate(ds.clips)},
    }
    meta.write_text(_dump_json(doc))
    return meta


def _write_ucsd(ds: CompositeDataset, out: Path) -> dict[str, Any]:
    test = out / "Test"
    folders = []
    lines = ["TestVideoFile = {};"]
    for k, clip in enumerate(ds.clips, start=1):
        d = test / f"Test{k:03d}"
        d.mkdir(parents=True, exist_ok=True)
        for i, f in enumerate(clip.frames, start=1):
            if not cv2.imwrite(str(d / f"{i:03d}.tif"), np.ascontiguousarray(f)):
                raise InputError(f"OpenCV cannot write {str(d / f'{i:03d}.tif')!r}")
        folders.append(d)
        lines.append(f"TestVideoFile{{end+1}}.gt_frame = {_ucsd_ranges(clip.labels)};")
    gt = test / f"{ds.name}.m"
    gt.write_text("\n".join(lines) + "\n")
    return {"videos": folders, "labels": gt, "json": _write_meta(ds, out, folders, gt, "tif")}
