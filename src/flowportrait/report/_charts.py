"""Chart geometry for the report: numbers in, pixel coordinates out.

The templates draw the SVG (``_macros.html.j2``); this module only maps data
to pixels, so nothing here builds markup and every label the templates print
goes through Jinja's autoescaping. A long series is reduced to the minimum and
maximum of each pixel column (an envelope), so a 10-minute run at 30 fps draws
as a few thousand points and its peaks survive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Chart", "nice_ticks", "envelope", "runs", "clock"]

#: Most points a polyline gets per pixel of plot width (min and max per column).
_POINTS_PER_PX = 2


def nice_ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    """About ``n`` round tick values covering ``[lo, hi]`` (1, 2, 2.5, 5 x 10^k steps)."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo] if math.isfinite(lo) else []
    raw = (hi - lo) / max(n, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * mag >= raw)
    first = math.ceil(lo / step - 1e-9) * step
    ticks = []
    t = first
    while t <= hi + 1e-9 * step:
        ticks.append(round(t, 12))
        t += step
    return ticks


def _fmt_tick(v: float) -> str:
    if v == 0:
        return "0"
    if abs(v) >= 1000 or float(v).is_integer():
        return f"{v:.0f}"
    return f"{v:.3g}"


_CLOCK_STEPS = (10, 15, 30, 60, 120, 300, 600, 900, 1800, 3600, 7200, 14400, 28800)


def clock(t: float) -> str:
    """Seconds as ``m:ss`` (``h:mm:ss`` from an hour)."""
    t = int(round(t))
    h, rem = divmod(t, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


def envelope(x: np.ndarray, y: np.ndarray, columns: int) -> tuple[np.ndarray, np.ndarray]:
    """At most ``2 * columns`` points that keep each column's minimum and maximum of ``y``."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    if x.size <= _POINTS_PER_PX * columns:
        return x, y
    edges = np.linspace(x[0], x[-1], columns + 1)
    col = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, columns - 1)
    starts = np.flatnonzero(np.r_[True, col[1:] != col[:-1]])
    ends = np.r_[starts[1:], x.size]
    xs, ys = [], []
    for s, e in zip(starts, ends):
        seg = y[s:e]
        i, j = s + int(np.argmin(seg)), s + int(np.argmax(seg))
        for k in sorted({i, j}):
            xs.append(x[k])
            ys.append(y[k])
    return np.asarray(xs), np.asarray(ys)


def runs(mask) -> list[tuple[int, int]]:
    """Contiguous runs of True as ``(start, end)`` index pairs, end inclusive."""
    m = np.asarray(mask, dtype=bool)
    if m.size == 0:
        return []
    d = np.diff(np.concatenate([[0], m.astype(np.int8), [0]]))
    return [(int(s), int(e) - 1) for s, e in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1))]


@dataclass
class Chart:
    """An x-y chart in pixels: axes, ticks, polylines, shaded spans and reference lines.

    Parameters
    ----------
    x_range, y_range : (float, float)
        Data limits of the axes.
    width, height : int
        Size of the whole SVG in pixels (the plot area leaves room for labels).
    xlabel, ylabel, title : str
    """

    x_range: tuple[float, float]
    y_range: tuple[float, float]
    width: int = 900
    height: int = 220
    xlabel: str = ""
    ylabel: str = ""
    title: str = ""
    left: int = 56
    right: int = 16
    top: int = 24
    bottom: int = 40
    lines: list[dict[str, Any]] = field(default_factory=list)
    spans: list[dict[str, Any]] = field(default_factory=list)
    hlines: list[dict[str, Any]] = field(default_factory=list)
    markers: list[dict[str, Any]] = field(default_factory=list)
    legend: list[dict[str, Any]] = field(default_factory=list)
    clock: bool = False  # x in seconds, ticked on whole minutes and labelled m:ss

    def __post_init__(self):
        x0, x1 = (float(v) for v in self.x_range)
        y0, y1 = (float(v) for v in self.y_range)
        if not x1 > x0:
            x1 = x0 + 1.0
        if not y1 > y0:
            y1 = y0 + 1.0
        self.x_range, self.y_range = (x0, x1), (y0, y1)

    # ------------------------------------------------------------ geometry
    @property
    def plot_w(self) -> float:
        return float(self.width - self.left - self.right)

    @property
    def plot_h(self) -> float:
        return float(self.height - self.top - self.bottom)

    def px(self, x) -> np.ndarray:
        x0, x1 = self.x_range
        return self.left + (np.asarray(x, dtype=float) - x0) / (x1 - x0) * self.plot_w

    def py(self, y) -> np.ndarray:
        y0, y1 = self.y_range
        yy = np.clip(np.asarray(y, dtype=float), y0, y1)
        return self.top + (1.0 - (yy - y0) / (y1 - y0)) * self.plot_h

    @property
    def x_ticks(self) -> list[tuple[float, str]]:
        if self.clock:
            x0, x1 = self.x_range
            step = next((s for s in _CLOCK_STEPS if (x1 - x0) / s <= 10), _CLOCK_STEPS[-1])
            ticks = np.arange(math.ceil(x0 / step) * step, x1 + 1e-9, step)
            return [(round(float(self.px(t)), 1), clock(t)) for t in ticks]
        return [(round(float(self.px(t)), 1), _fmt_tick(t)) for t in nice_ticks(*self.x_range, n=8)]

    @property
    def y_ticks(self) -> list[tuple[float, str]]:
        return [(round(float(self.py(t)), 1), _fmt_tick(t)) for t in nice_ticks(*self.y_range, n=4)]

    # ------------------------------------------------------------- content
    def add_line(self, x, y, *, color: str, label: str = "", width: float = 1.2, dash: str = "") -> None:
        """A polyline (reduced to the min/max envelope per pixel column)."""
        xs, ys = envelope(x, y, int(self.plot_w))
        if xs.size == 0:
            return
        pts = " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(self.px(xs), self.py(ys)))
        self.lines.append({"points": pts, "color": color, "width": width, "dash": dash, "label": label})
        if label:
            self.legend.append({"color": color, "label": label, "kind": "line", "dash": dash})

    def add_span(self, x0: float, x1: float, *, color: str, opacity: float = 0.25, title: str = "",
                 band: tuple[float, float] = (0.0, 1.0)) -> None:
        """A shaded vertical span ``[x0, x1]``; ``band`` is its vertical extent as plot fractions."""
        a, b = float(self.px(x0)), float(self.px(x1))
        w = max(b - a, 1.0)
        top = self.top + (1.0 - band[1]) * self.plot_h
        self.spans.append({"x": round(a, 1), "w": round(w, 1), "y": round(top, 1),
                           "h": round((band[1] - band[0]) * self.plot_h, 1),
                           "color": color, "opacity": opacity, "title": title})

    def add_hline(self, y: float, *, label: str = "", color: str = "#555") -> None:
        self.hlines.append({"y": round(float(self.py(y)), 1), "label": label, "color": color})

    def add_marker(self, x: float, y: float, *, label: str = "", color: str = "#c00", title: str = "") -> None:
        self.markers.append({"x": round(float(self.px(x)), 1), "y": round(float(self.py(y)), 1),
                             "label": label, "color": color, "title": title})

    def add_legend(self, label: str, color: str, kind: str = "box") -> None:
        self.legend.append({"color": color, "label": label, "kind": kind, "dash": ""})
