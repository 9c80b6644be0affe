"""Figures of ``evaluate kitti``: the FOE track and the yaw rate against the poses."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..viz.plots import save_figure

__all__ = ["plot_foe_track", "plot_yaw_rate"]


def _shade_turns(ax, turn) -> None:
    t = np.asarray(turn, bool)
    d = np.diff(np.concatenate([[0], t.astype(np.int8), [0]]))
    for s, e in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)):
        ax.axvspan(s - 0.5, e - 0.5, color="#ffe0b2", lw=0, zorder=0)


def plot_foe_track(fr, gt, path) -> Path:
    """FOE x and y per frame: the poses' truth, ours and the raw whole-frame lsq critical point."""
    fig = Figure(figsize=(9.0, 5.0), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 1, sharex=True)
    n = gt["foe"].shape[0]
    f = np.arange(n)
    for k, (ax, name) in enumerate(zip(axes, ("foe_x", "foe_y"))):
        _shade_turns(ax, gt["turn"])
        ax.plot(f, gt["foe"][:, k], color="black", lw=1.6, label="truth (poses)")
        ax.plot(f, fr["foe"][:, k], color="#1565c0", lw=1.1, label="ours")
        ax.plot(f, fr["cp_lsq"][:, k], color="#c62828", lw=0.8, ls=":", label="raw lsq critical point")
        lo, hi = np.nanmin(gt["foe"][:, k]), np.nanmax(gt["foe"][:, k])
        pad = max(100.0, hi - lo)
        ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(f"{name} (px)")
    axes[0].legend(loc="upper left", fontsize=8, ncol=3)
    axes[1].set_xlabel("frame (turn frames shaded)")
    return save_figure(fig, path)


def plot_yaw_rate(fr, gt, path) -> Path:
    """Estimated against true yaw rate (degrees per frame), with the essential-matrix baseline."""
    fig = Figure(figsize=(9.0, 3.2), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    n = gt["omega"].shape[0]
    f = np.arange(n)
    _shade_turns(ax, gt["turn"])
    ax.plot(f, np.degrees(gt["omega"][:, 1]), color="black", lw=1.6, label="truth (poses)")
    ax.plot(f, np.degrees(fr["omega"][:, 1]), color="#1565c0", lw=1.1, label="ours")
    if np.isfinite(fr["omega_essential"][:, 1]).any():
        ax.plot(f, np.degrees(fr["omega_essential"][:, 1]), color="#2e7d32", lw=0.8, ls="--",
                label="essential matrix")
    ax.set_xlabel("frame (turn frames shaded)")
    ax.set_ylabel("yaw rate (deg / frame)")
    ax.legend(loc="upper left", fontsize=8, ncol=3)
    return save_figure(fig, path)
