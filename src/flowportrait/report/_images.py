"""Raster pictures for the report: the input frame at a given index, as a data URI.

A still is re-read from the run's input when it is still where ``summary.json``
says: a video file (seeked), a folder of frames, or a folder of flows (shown
as the flow colour wheel). Anything else (a camera, a moved or deleted input)
gives ``None`` and the report draws the windows on a plain background instead.
"""

from __future__ import annotations

import base64
from pathlib import Path

import cv2
import numpy as np

__all__ = ["FrameReader", "data_uri", "figure_uri"]

#: Longest side of an embedded still, in pixels (larger frames are shrunk).
MAX_STILL_SIDE = 480
_JPEG_QUALITY = 82


def data_uri(img: np.ndarray, *, fmt: str = ".jpg") -> str:
    """An image (BGR or gray uint8) encoded as a ``data:`` URI (JPEG by default)."""
    params = [cv2.IMWRITE_JPEG_QUALITY, _JPEG_QUALITY] if fmt == ".jpg" else []
    ok, buf = cv2.imencode(fmt, img, params)
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
        raise ValueError("could not encode the image")
    mime = "image/jpeg" if fmt == ".jpg" else "image/png"
    return f"data:{mime};base64,{base64.b64encode(buf.tobytes()).decode('ascii')}"


#: PNG figures larger than this are embedded as JPEG when that is smaller.
_RECODE_BYTES = 250_000


def figure_uri(path: Path) -> str:
    """A PNG figure as a data URI: as it is, or as a JPEG when the PNG is large (photos, overlays)."""
    raw = Path(path).read_bytes()
    if len(raw) > _RECODE_BYTES:
        img = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
        if img is not None:
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 88])
            if ok and buf.size < len(raw):
                return "data:image/jpeg;base64," + base64.b64encode(buf.tobytes()).decode("ascii")
    return "data:image/png;base64," + base64.b64encode(raw).decode("ascii")


def shrink(img: np.ndarray, max_side: int = MAX_STILL_SIDE) -> np.ndarray:
    h, w = img.shape[:2]
    s = max(h, w)
    if s <= max_side:
        return img
    f = max_side / s
    return cv2.resize(img, (max(1, round(w * f)), max(1, round(h * f))), interpolation=cv2.INTER_AREA)


class FrameReader:
    """Reads frame ``i`` of a run's input at the analysed size; ``kind`` says what it shows.

    Parameters
    ----------
    summary : dict
        The run's ``summary.json``.

    Attributes
    ----------
    kind : {"video", "frames", "flow", None}
        None when the input cannot be read back (``reason`` says why).
    """

    def __init__(self, summary: dict):
        self.size = tuple(summary.get("frame_size") or ()) or None
        self.kind: str | None = None
        self.reason = ""
        self._cap = None
        self._files: list[Path] = []
        spec = summary.get("input")
        if summary.get("input_kind") == "camera":
            self.reason = "the input was a camera"
            return
        if not spec:
            self.reason = "summary.json names no input"
            return
        p = Path(str(spec))
        try:
            if p.is_file():
                cap = cv2.VideoCapture(str(p))
                if cap.isOpened():
                    self._cap, self.kind = cap, "video"
                else:
                    cap.release()
                    self.reason = f"OpenCV cannot open {p.name}"
            elif p.is_dir():
                from ..io.video import open_source

                src = open_source(p, kind="flow" if summary.get("input_kind") == "flow" else None)
                self._files = list(getattr(src, "files", []))
                self.kind = "flow" if src.kind == "flow" else "frames"
                src.close()
            else:
                self.reason = "the input named in summary.json is no longer there"
        except Exception as exc:  # an unreadable input only costs the still
            self.kind = None
            self.reason = f"the input cannot be read ({exc})"

    def read(self, i: int) -> np.ndarray | None:
        """BGR uint8 picture of frame ``i`` at the analysed size, or None."""
        img = None
        try:
            if self.kind == "video":
                self._cap.set(cv2.CAP_PROP_POS_FRAMES, int(i))
                ok, img = self._cap.read()
                img = img if ok else None
            elif self.kind == "frames" and 0 <= i < len(self._files):
                img = cv2.imread(str(self._files[i]), cv2.IMREAD_COLOR)
            elif self.kind == "flow" and 1 <= i <= len(self._files):  # frame i comes from flow i - 1
                from ..io.flowfile import read_flow
                from ..viz.colorwheel import flow_to_color

                rgb = flow_to_color(np.asarray(read_flow(self._files[i - 1]), dtype=np.float32))
                img = np.ascontiguousarray(rgb[..., ::-1])
        except Exception:
            img = None
        if img is None:
            return None
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        if self.size and (img.shape[1], img.shape[0]) != tuple(self.size):
            img = cv2.resize(img, tuple(int(v) for v in self.size), interpolation=cv2.INTER_AREA)
        return img

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None
