"""The annotated video: what the detector saw, frame by frame.

:class:`OverlayWriter` is called with every :class:`~flowportrait.detect.detector.FrameResult`
and its input frame (``flowportrait detect --overlay`` and ``flowportrait
demo`` pass it as ``on_frame`` to :func:`~flowportrait.detect.run.run_detection`)
and writes one annotated colour frame per input frame. :func:`render_overlay`
draws one frame and returns it as an image, for stills and tests.

What a frame shows (input upscaled ``scale`` times, OpenCV drawing, BGR):

* the **window grid**: each window outlined and lightly tinted in the colour of
  its portrait type (:data:`TYPE_COLORS`; still windows are outlined in grey
  and not tinted); windows the change criteria flagged at this frame get a
  thicker outline;
* each window's **critical point**, a filled circle of its type colour with a
  black rim, when it lies inside the frame;
* the **dominant orientation field** as white arrows (black-edged), one per
  cell with motion; an arrow of 1 px/frame is ``arrow_scale`` cells long
  (capped at 1.5 cells), the same gain for every frame so lengths compare;
* the **global critical point** (whole-frame fit, METHOD 7) as a magenta
  track over its last ``track_length`` positions and a ring at the latest;
* a **score bar** across the top: the frame number, the score, a bar scaled by
  the largest score seen so far, at least 1 (or a fixed ``score_max``), green while normal
  and red with the word ``ANOMALY`` while the detector flags the frame;
* a **legend** of the type colours in the bottom-right corner.

Frame 0 (no flow yet, so no features) is the plain upscaled input. For
flow-only inputs (``frame`` is None) the background is the reduced flow field
in the Middlebury colour coding (:func:`~flowportrait.viz.colorwheel.flow_to_color`).

The video is MPEG-4 Part 2 (fourcc ``mp4v``) in ``.mp4``, which OpenCV's
bundled FFmpeg writes and reads back; where it cannot open that codec the
writer falls back to Motion JPEG in ``.avi`` and :attr:`OverlayWriter.path`
says so.
"""

from __future__ import annotations

import math
from collections import deque
from numbers import Integral, Real
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..classify._types import PORTRAIT_TYPES
from ..errors import FlowPortraitError, InputError

__all__ = ["TYPE_COLORS", "TRACK_COLOR", "ANOMALY_COLOR", "NORMAL_COLOR", "OverlayWriter", "render_overlay"]

#: One fixed colour per portrait type, RGB uint8 (the matplotlib plots use the
#: same ones): the Tableau-10 palette without its red, which is kept for
#: anomalies.
TYPE_COLORS: dict[str, tuple[int, int, int]] = {
    "still": (127, 127, 127),  # grey
    "uniform": (31, 119, 180),  # blue
    "degenerate": (140, 86, 75),  # brown
    "node": (44, 160, 44),  # green
    "saddle": (255, 127, 14),  # orange
    "star_node": (188, 189, 34),  # olive
    "improper_node": (23, 190, 207),  # cyan
    "center": (148, 103, 189),  # purple
    "spiral": (227, 119, 194),  # pink
}
assert tuple(TYPE_COLORS) == PORTRAIT_TYPES

#: Colour of the global critical point track (RGB).
TRACK_COLOR = (255, 0, 255)
#: Colour of the score bar while the frame is anomalous (RGB).
ANOMALY_COLOR = (214, 39, 40)
#: Colour of the score bar while the frame is normal (RGB).
NORMAL_COLOR = (44, 160, 44)

_FONT = cv2.FONT_HERSHEY_SIMPLEX
_TINT = 0.22  # opacity of the window tint
_DEFAULT_FPS = 30.0


def _bgr(rgb: tuple[int, int, int]) -> tuple[int, int, int]:
    return (int(rgb[2]), int(rgb[1]), int(rgb[0]))


#: Type colours as BGR, indexed by type code.
_TYPE_BGR = [_bgr(TYPE_COLORS[name]) for name in PORTRAIT_TYPES]


def _check_scale(scale: Any) -> int:
    if isinstance(scale, bool) or not isinstance(scale, Integral) or not 1 <= scale <= 8:
        raise FlowPortraitError(f"`scale` must be an int from 1 to 8, got {scale!r}")
    return int(scale)


def _check_positive(name: str, value: Any, *, optional: bool = True) -> float | None:
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value) or value <= 0:
        raise FlowPortraitError(f"`{name}` must be a positive finite number{' or None' if optional else ''}, got {value!r}")
    return float(value)


# --------------------------------------------------------------------------- #
# Drawing
# --------------------------------------------------------------------------- #


def _background(result, frame, scale: int) -> np.ndarray | None:
    """The upscaled BGR background, or None when its size is not known yet."""
    if frame is not None:
        f = np.asarray(frame)
        if f.ndim == 3 and f.shape[2] == 3 and f.dtype == np.uint8:
            img = f
        elif f.ndim == 2 and f.dtype == np.uint8:
            img = cv2.cvtColor(f, cv2.COLOR_GRAY2BGR)
        else:
            raise InputError(f"overlay frames must be uint8 grayscale (H, W) or BGR (H, W, 3), got {f.dtype} {f.shape}")
    else:
        fld = getattr(result, "field", None)
        if fld is None:
            return None
        from .colorwheel import flow_to_color

        H, W = fld.input_shape
        vec = np.where(fld.valid[..., None], fld.vectors, np.nan)
        rgb = flow_to_color(vec, None)
        h, w = fld.shape
        big = np.zeros((H, W, 3), np.uint8)
        big[: h * fld.block, : w * fld.block] = np.repeat(np.repeat(rgb, fld.block, 0), fld.block, 1)
        img = cv2.cvtColor(big, cv2.COLOR_RGB2BGR)
    if scale == 1:
        return np.ascontiguousarray(img).copy()
    return cv2.resize(img, (img.shape[1] * scale, img.shape[0] * scale), interpolation=cv2.INTER_NEAREST)


def _window_boxes(feats, scale: int):
    rects = np.asarray(feats.window_rects, dtype=np.int64).reshape(-1, 4)
    x0 = rects[:, 0] * scale
    y0 = rects[:, 1] * scale
    x1 = (rects[:, 0] + rects[:, 2]) * scale - 1
    y1 = (rects[:, 1] + rects[:, 3]) * scale - 1
    return x0, y0, x1, y1, np.asarray(feats.type, dtype=np.int64)


def _tint_windows(img: np.ndarray, feats, scale: int) -> None:
    """Fill the windows with moving portraits in their type colour, at ``_TINT`` opacity."""
    x0, y0, x1, y1, types = _window_boxes(feats, scale)
    moving = np.flatnonzero(types != 0)
    if not moving.size:
        return
    tint = img.copy()
    for i in moving:
        cv2.rectangle(tint, (int(x0[i]), int(y0[i])), (int(x1[i]), int(y1[i])), _TYPE_BGR[types[i]], -1)
    cv2.addWeighted(tint, _TINT, img, 1 - _TINT, 0, dst=img)


def _outline_windows(img: np.ndarray, feats, changed, scale: int) -> None:
    """Outline every window in its type colour (3 px where the criteria flagged it)."""
    x0, y0, x1, y1, types = _window_boxes(feats, scale)
    ch = np.zeros(len(types), bool) if changed is None else np.asarray(changed, bool).reshape(-1)
    if ch.shape[0] != len(types):
        ch = np.zeros(len(types), bool)
    for i in range(len(types)):
        cv2.rectangle(img, (int(x0[i]), int(y0[i])), (int(x1[i]), int(y1[i])), _TYPE_BGR[types[i]],
                      3 if ch[i] else 1)


def _draw_critical_points(img: np.ndarray, feats, scale: int) -> None:
    cp = np.asarray(feats.critical_point, dtype=np.float64)
    W, H = feats.frame_size
    ok = np.isfinite(cp).all(1) & (cp[:, 0] >= -0.5) & (cp[:, 0] <= W - 0.5) & (cp[:, 1] >= -0.5) & (cp[:, 1] <= H - 0.5)
    r = max(3, 2 * scale)
    for i in np.flatnonzero(ok):
        c = (int(round((cp[i, 0] + 0.5) * scale)), int(round((cp[i, 1] + 0.5) * scale)))
        cv2.circle(img, c, r + 1, (0, 0, 0), -1, cv2.LINE_AA)
        cv2.circle(img, c, r, _TYPE_BGR[int(feats.type[i])], -1, cv2.LINE_AA)


def _draw_arrows(img: np.ndarray, fld, scale: int, arrow_scale: float) -> None:
    wts = np.asarray(fld.weights) > 0
    if not wts.any():
        return
    pos = fld.positions()[wts]  # (k, 2) input px
    vec = fld.vectors[wts]
    cell = fld.block * scale
    mag = np.hypot(vec[:, 0], vec[:, 1])
    length = np.minimum(mag * arrow_scale * cell, 1.5 * cell)  # output px
    keep = length >= 1.5
    if not keep.any():
        return
    pos, vec, mag, length = pos[keep], vec[keep], mag[keep], length[keep]
    u = vec / mag[:, None]
    start = (pos + 0.5) * scale - 0.5 * length[:, None] * u
    tip = start + length[:, None] * u
    head = np.maximum(2.0, 0.35 * length)[:, None]
    c, s = math.cos(math.radians(25)), math.sin(math.radians(25))
    back = -u
    left = tip + head * np.stack([c * back[:, 0] - s * back[:, 1], s * back[:, 0] + c * back[:, 1]], -1)
    right = tip + head * np.stack([c * back[:, 0] + s * back[:, 1], -s * back[:, 0] + c * back[:, 1]], -1)
    shafts = np.stack([start, tip], 1)
    heads = np.stack([left, tip, right], 1)
    polys = [p for p in np.rint(shafts).astype(np.int32)] + [p for p in np.rint(heads).astype(np.int32)]
    thick = max(1, scale // 2)
    cv2.polylines(img, polys, False, (0, 0, 0), thick + 2, cv2.LINE_AA)
    cv2.polylines(img, polys, False, (255, 255, 255), thick, cv2.LINE_AA)


def _draw_track(img: np.ndarray, track, frame_size, scale: int) -> None:
    if not track:
        return
    W, H = frame_size
    pts = np.asarray(track, dtype=np.float64)
    inside = np.isfinite(pts).all(1) & (pts[:, 0] >= -0.5) & (pts[:, 0] <= W - 0.5) & (pts[:, 1] >= -0.5) & (pts[:, 1] <= H - 0.5)
    q = np.rint(np.where(inside[:, None], pts + 0.5, 0.0) * scale).astype(np.int32)
    col = _bgr(TRACK_COLOR)
    # polyline pieces over consecutive in-view positions
    seg: list[np.ndarray] = []
    run: list[int] = []
    for i, ok in enumerate(inside):
        if ok:
            run.append(i)
        elif run:
            seg.append(q[run])
            run = []
    if run:
        seg.append(q[run])
    seg = [s for s in seg if len(s) > 1]
    if seg:
        cv2.polylines(img, seg, False, col, max(1, scale // 2) + 1, cv2.LINE_AA)
    if inside[-1]:
        r = max(5, 4 * scale)
        cv2.circle(img, tuple(int(v) for v in q[-1]), r, (0, 0, 0), 4, cv2.LINE_AA)
        cv2.circle(img, tuple(int(v) for v in q[-1]), r, col, 2, cv2.LINE_AA)


def _draw_score_bar(img: np.ndarray, result, score_max: float, scale: int) -> None:
    h = 9 * scale + 4
    W = img.shape[1]
    band = img[:h]
    cv2.addWeighted(band, 0.35, np.zeros_like(band), 0.65, 0, dst=band)
    anomalous = bool(result.anomaly)
    col = _bgr(ANOMALY_COLOR if anomalous else NORMAL_COLOR)
    fs = 0.3 * scale
    score = float(result.score)
    text = f"frame {int(result.frame)}  score {score:.3g}"
    cv2.putText(img, text, (4, h - 5), _FONT, fs, (255, 255, 255), 1, cv2.LINE_AA)
    (tw, _), _ = cv2.getTextSize(text, _FONT, fs, 1)
    label = "ANOMALY" if anomalous else "normal"
    (lw, _), _ = cv2.getTextSize(label, _FONT, fs, 1)
    bx0 = 4 + tw + 8
    bx1 = W - lw - 12
    if bx1 - bx0 > 10:
        frac = 0.0 if not math.isfinite(score) or score_max <= 0 else min(max(score / score_max, 0.0), 1.0)
        y0, y1 = 3, h - 4
        cv2.rectangle(img, (bx0, y0), (bx1, y1), (90, 90, 90), -1)
        if frac > 0:
            cv2.rectangle(img, (bx0, y0), (bx0 + int(round(frac * (bx1 - bx0))), y1), col, -1)
        cv2.rectangle(img, (bx0, y0), (bx1, y1), (200, 200, 200), 1)
    cv2.putText(img, label, (W - lw - 5, h - 5), _FONT, fs, col if anomalous else (255, 255, 255),
                2 if anomalous else 1, cv2.LINE_AA)


def _legend(scale: int) -> np.ndarray:
    """The type legend as a BGR image."""
    fs = 0.27 * scale
    row = int(7 * scale) + 2
    names = [n.replace("_", " ") for n in PORTRAIT_TYPES]
    tw = max(cv2.getTextSize(n, _FONT, fs, 1)[0][0] for n in names)
    sw = row - 4
    w = 6 + sw + 4 + tw + 6
    h = 4 + row * len(names) + 2
    img = np.full((h, w, 3), 30, np.uint8)
    for k, n in enumerate(names):
        y = 4 + k * row
        cv2.rectangle(img, (6, y + 1), (6 + sw, y + sw), _TYPE_BGR[k], -1)
        cv2.putText(img, n, (6 + sw + 4, y + sw), _FONT, fs, (255, 255, 255), 1, cv2.LINE_AA)
    return img


_LEGENDS: dict[int, np.ndarray] = {}


def _draw_legend(img: np.ndarray, scale: int) -> None:
    leg = _LEGENDS.get(scale)
    if leg is None:
        leg = _LEGENDS[scale] = _legend(scale)
    h, w = leg.shape[:2]
    H, W = img.shape[:2]
    if h + 4 > H or w + 4 > W:
        return
    roi = img[H - h - 2 : H - 2, W - w - 2 : W - 2]
    cv2.addWeighted(leg, 0.8, roi, 0.2, 0, dst=roi)
    # the swatches in their exact colours
    row = int(7 * scale) + 2
    sw = row - 4
    for k in range(len(PORTRAIT_TYPES)):
        y = 4 + k * row
        cv2.rectangle(roi, (6, y + 1), (6 + sw, y + sw), _TYPE_BGR[k], -1)


def render_overlay(
    result,
    frame: np.ndarray | None,
    *,
    scale: int = 2,
    track: list | None = None,
    score_max: float | None = None,
    arrow_scale: float = 0.6,
    legend: bool = True,
) -> np.ndarray | None:
    """Draw one annotated overlay frame.

    Parameters
    ----------
    result : FrameResult
        The detector's result for this frame.
    frame : ndarray of uint8, shape (H, W) or (H, W, 3), or None
        The input frame (grayscale, or BGR); None for flow-only inputs, which
        are drawn on the colour-coded reduced flow.
    scale : int
        Upscaling factor (1-8); the output is ``(scale H, scale W, 3)``.
    track : list of (x, y), optional
        Past global critical points (input px), oldest first, drawn as a track.
        Default: only this frame's.
    score_max : float, optional
        Score drawn as a full bar; default ``max(1, score)``.
    arrow_scale : float
        Arrow length, in cells per px/frame of dominant flow.
    legend : bool
        Draw the type legend.

    Returns
    -------
    ndarray of uint8, shape (scale H, scale W, 3) or None
        BGR image; None only for frame 0 of a flow-only input (size unknown).
        Frames without features (frame 0) are the plain upscaled input.
    """
    scale = _check_scale(scale)
    arrow_scale = _check_positive("arrow_scale", arrow_scale, optional=False)
    img = _background(result, frame, scale)
    if img is None:
        return None
    feats = getattr(result, "features", None)
    if feats is None:
        return img
    _tint_windows(img, feats, scale)
    fld = getattr(result, "field", None)
    if fld is not None:
        _draw_arrows(img, fld, scale, arrow_scale)
    _outline_windows(img, feats, getattr(result, "window_changed", None), scale)
    _draw_critical_points(img, feats, scale)
    if track is None:
        track = [np.asarray(result.global_critical_point, dtype=np.float64)]
    _draw_track(img, track, feats.frame_size, scale)
    smax = score_max if score_max is not None else max(1.0, float(result.score) if math.isfinite(result.score) else 1.0)
    _draw_score_bar(img, result, smax, scale)
    if legend:
        _draw_legend(img, scale)
    return img


# --------------------------------------------------------------------------- #
# Writer
# --------------------------------------------------------------------------- #


class OverlayWriter:
    """Write the annotated overlay video, one frame per detector result.

    Parameters
    ----------
    path : str or Path
        Output file, normally ``DIR/overlay.mp4``; parent folders are created
        when the first frame is written. When OpenCV cannot write ``mp4v`` the
        suffix becomes ``.avi`` (Motion JPEG): read :attr:`path` afterwards.
    fps : float, optional
        Frame rate of the video. None: the input's, taken from the results'
        ``time_s`` (``1 / time_s`` of frame 1), else 30.
    scale : int
        Upscaling factor of the input frame (1-8, default 2), so that the
        annotations stay legible on 320x240 video.
    track_length : int
        Number of past global critical points drawn as the track (default 30).
    score_max : float, optional
        Score drawn as a full bar. None: the largest score seen so far, at
        least 1 (the ``default`` preset enters its anomalous state above 1),
        so quiet frames show a short bar and the bar never overflows.
    arrow_scale : float
        Arrow length in cells per px/frame (default 0.6).
    snapshots : iterable of int
        Frame indices whose rendered image is also kept in
        :attr:`snapshots` (``{frame: BGR image}``), e.g. for a still.

    Examples
    --------
    >>> from flowportrait.detect.run import run_detection   # doctest: +SKIP
    >>> with OverlayWriter("out/overlay.mp4") as ov:         # doctest: +SKIP
    ...     run_detection("video.avi", "out", on_frame=ov)

    Notes
    -----
    Call it as ``writer(result, frame)`` with every result in order (it is a
    valid ``on_frame`` hook); :meth:`close` finishes the file (also on leaving
    a ``with`` block). Drawing costs a few milliseconds per 640x480 frame.
    """

    def __init__(
        self,
        path: str | Path,
        fps: float | None = None,
        *,
        scale: int = 2,
        track_length: int = 30,
        score_max: float | None = None,
        arrow_scale: float = 0.6,
        snapshots=(),
    ) -> None:
        self.path = Path(path)
        try:
            keep = {int(i) for i in snapshots}
        except (TypeError, ValueError):
            raise FlowPortraitError(f"`snapshots` must be an iterable of frame indices, got {snapshots!r}") from None
        self._keep = keep
        #: Rendered images (BGR) of the frames named in ``snapshots``, by frame index.
        self.snapshots: dict[int, np.ndarray] = {}
        self.fps = _check_positive("fps", fps)
        self.scale = _check_scale(scale)
        if isinstance(track_length, bool) or not isinstance(track_length, Integral) or track_length < 1:
            raise FlowPortraitError(f"`track_length` must be a positive int, got {track_length!r}")
        self.score_max = _check_positive("score_max", score_max)
        self.arrow_scale = _check_positive("arrow_scale", arrow_scale, optional=False)
        self.frames_written = 0
        self.fourcc: str | None = None
        self._writer: cv2.VideoWriter | None = None
        self._size: tuple[int, int] | None = None  # (width, height) of the output
        self._pending: list[np.ndarray | None] = []
        self._track: deque = deque(maxlen=int(track_length))
        self._peak = 0.0
        self._closed = False

    # -------------------------------------------------------------- context
    def __enter__(self) -> "OverlayWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -------------------------------------------------------------- writing
    def _open(self, width: int, height: int) -> None:
        fps = self.fps or _DEFAULT_FPS
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"cannot create the folder of {str(self.path)!r}: {exc.strerror}") from exc
        for fourcc, suffix in (("mp4v", None), ("MJPG", ".avi")):
            path = self.path if suffix is None else self.path.with_suffix(suffix)
            w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), float(fps), (width, height), True)
            if w.isOpened():
                self._writer, self.path, self.fourcc = w, path, fourcc
                self._size = (width, height)
                return
            w.release()
        raise InputError(f"OpenCV cannot write an overlay video to {str(self.path)!r} (tried mp4v .mp4 and MJPG .avi)")

    def _render(self, result, frame) -> np.ndarray | None:
        feats = getattr(result, "features", None)
        if feats is not None and getattr(result, "predicted", True):
            ego = getattr(feats, "egomotion", None)  # a moving camera: track its focus of expansion
            cp = ego.foe if ego is not None else result.global_critical_point
            self._track.append(np.asarray(cp, dtype=np.float64).copy())
        s = float(result.score)
        if math.isfinite(s):
            self._peak = max(self._peak, s)
        smax = self.score_max if self.score_max is not None else max(self._peak, 1.0)
        return render_overlay(result, frame, scale=self.scale, track=list(self._track) or None,
                              score_max=smax, arrow_scale=self.arrow_scale)

    def _emit(self, img: np.ndarray) -> None:
        if self._writer is None:
            self._open(img.shape[1], img.shape[0])
        if (img.shape[1], img.shape[0]) != self._size:
            raise InputError(
                f"overlay frame {self.frames_written} is {img.shape[1]}x{img.shape[0]} px but the video "
                f"started at {self._size[0]}x{self._size[1]} px"
            )
        self._writer.write(img)
        self.frames_written += 1

    def __call__(self, result, frame: np.ndarray | None = None) -> None:
        """Draw and write the overlay frame of one result (``frame`` = its input frame or None)."""
        if self._closed:
            raise FlowPortraitError("this OverlayWriter is closed")
        if self.fps is None:
            t = float(getattr(result, "time_s", float("nan")))
            if int(result.frame) > 0 and math.isfinite(t) and t > 0:
                self.fps = int(result.frame) / t
        img = self._render(result, frame)
        if img is not None and int(result.frame) in self._keep:
            self.snapshots[int(result.frame)] = img.copy()
        if self._writer is None:
            # hold frame 0 until the frame rate (from frame 1) and the size are known
            self._pending.append(img)
            if img is not None and (self.fps is not None or len(self._pending) >= 2):
                self._flush()
            return
        self._emit(img if img is not None else np.zeros((self._size[1], self._size[0], 3), np.uint8))

    def _flush(self) -> None:
        """Write the held frames (black where the size was not known yet)."""
        ref = next((im for im in self._pending if im is not None), None)
        if ref is None:
            return
        pending, self._pending = self._pending, []
        for im in pending:
            self._emit(im if im is not None else np.zeros_like(ref))

    def close(self) -> None:
        """Write any held frames and finish the video file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self._pending:
            self._flush()
        if self._writer is not None:
            self._writer.release()
            self._writer = None
