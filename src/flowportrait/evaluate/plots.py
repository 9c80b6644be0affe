"""Figures of an evaluation: ROC curves, confusion matrices, per-sequence timelines.

Same pattern as :mod:`flowportrait.viz.plots`: each function takes ``ax=None``,
draws on an Agg-backed figure (no pyplot, no display) and returns the axes;
:func:`write_evaluation_plots` writes every figure of an
:class:`~flowportrait.evaluate.runner.EvaluationResult`.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes

from ..errors import FlowPortraitError
from ..viz.plots import new_axes, plot_timeline, save_figure
from .metrics import roc_curve

__all__ = ["plot_roc", "plot_confusion", "plot_sequence_timeline", "write_evaluation_plots"]


def plot_roc(curves, *, ax: Axes | None = None) -> Axes:
    """ROC curves with their AUCs in the legend.

    Parameters
    ----------
    curves : iterable of (name, labels, scores) or (name, fpr, tpr, auc)
        Either raw ``(n,)`` labels and scores (the curve is computed with
        :func:`~flowportrait.evaluate.metrics.roc_curve`), or a precomputed curve.
    ax : Axes, optional

    Returns
    -------
    Axes
        Each curve's line has gid ``"roc"``; the chance diagonal ``"chance"``.
    """
    from .metrics import auc as _auc

    if ax is None:
        ax = new_axes((4.8, 4.4))
    ax.plot([0, 1], [0, 1], color="#9e9e9e", ls="--", lw=0.8, gid="chance")
    n = 0
    for c in curves:
        if len(c) == 3:
            name, y, s = c
            fpr, tpr, _ = roc_curve(y, s)
            a = _auc(y, s)
        elif len(c) == 4:
            name, fpr, tpr, a = c
        else:
            raise FlowPortraitError(
                "each curve must be (name, labels, scores) or (name, fpr, tpr, auc), "
                f"got {len(c)} items"
            )
        ax.plot(fpr, tpr, lw=1.6 if n == 0 else 1.1, gid="roc", label=f"{name} (AUC {a:.3f})")
        n += 1
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.01)
    ax.set_xlabel("false positive rate")
    ax.set_ylabel("true positive rate")
    ax.set_aspect("equal")
    if n:
        ax.legend(loc="lower right", fontsize="small", frameon=False)
    return ax


def plot_confusion(matrix, *, counts=None, title: str | None = None, ax: Axes | None = None) -> Axes:
    """A 2x2 confusion matrix normalised per true class (thesis Fig. 5.3).

    Parameters
    ----------
    matrix : (2, 2) array_like
        Rows true normal / abnormal, columns predicted normal / abnormal; rows sum to 1
        (NaN for a class with no block).
    counts : (2, 2) array_like of int, optional
        Raw block counts, printed under the rates.
    title : str, optional
    ax : Axes, optional

    Returns
    -------
    Axes
        The image has gid ``"confusion"``; each cell's text ``"cell"``.
    """
    m = np.asarray(matrix, dtype=float)
    if m.shape != (2, 2):
        raise FlowPortraitError(f"`matrix` must be 2x2, got shape {m.shape}")
    if ax is None:
        ax = new_axes((3.8, 3.6))
    ax.imshow(np.nan_to_num(m, nan=0.0), cmap="Blues", vmin=0, vmax=1, gid="confusion")
    c = None if counts is None else np.asarray(counts)
    for i in range(2):
        for j in range(2):
            v = m[i, j]
            txt = "n/a" if not np.isfinite(v) else f"{v:.2f}"
            if c is not None:
                txt += f"\n({int(c[i, j])})"
            ax.text(j, i, txt, ha="center", va="center", gid="cell",
                    color="white" if np.isfinite(v) and v > 0.6 else "black")
    ax.set_xticks([0, 1], ["normal", "abnormal"])
    ax.set_yticks([0, 1], ["normal", "abnormal"])
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    if title:
        ax.set_title(title, fontsize="medium")
    return ax


def plot_sequence_timeline(r, *, ax: Axes | None = None) -> Axes:
    """Score, decisions and labelled spans (shaded) of one sequence, file boundaries dotted.

    Parameters
    ----------
    r : SequenceResult
    ax : Axes, optional
    """
    if ax is None:
        ax = new_axes((9.0, 3.0))
    plot_timeline(r.scores, anomaly=r.anomaly, labels=r.labels, ax=ax)
    for off in np.cumsum(r.segments)[:-1]:
        ax.axvline(off - 0.5, color="k", ls=":", lw=1, gid="source-boundary")
    if ax.get_legend() is not None:  # inside the axes: the outside legend gets clipped when saved
        ax.legend(loc="upper left", fontsize="small", framealpha=0.85)
    a = r.auc
    ax.set_title(f"{r.name}" + (f" ({r.scene})" if r.scene else "")
                 + (f": AUC {a:.3f}" if np.isfinite(a) else ""), fontsize="medium")
    return ax


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "seq"


def write_evaluation_plots(res, out_dir) -> dict[str, Any]:
    """Write ``roc.png``, ``timelines/<seq>.png`` and ``confusion_K<k>.png``; returns their paths."""
    out = Path(out_dir)
    paths: dict[str, Any] = {}
    y = np.concatenate([r.labels for r in res.sequences])
    if 0 < y.sum() < y.size:
        s = np.concatenate([r.scores for r in res.sequences])
        b = np.concatenate([r.baseline for r in res.sequences])
        ax = plot_roc([("flowportrait", y, s), ("baseline: mean flow magnitude", y, b)])
        ax.set_title(f"{res.dataset}, {res.labels} labels, all frames pooled", fontsize="medium")
        paths["roc"] = save_figure(ax, out / "roc.png")
    tl = {}
    for r in res.sequences:
        ax = plot_sequence_timeline(r)
        tl[r.name] = save_figure(ax, out / "timelines" / f"{_safe(r.name)}.png")
    paths["timelines"] = tl
    for k, c in res.metrics["confusion"].items():
        ax = plot_confusion(c["matrix"], counts=c["counts"],
                            title=f"one prediction every {k} frames\n({c['blocks']} blocks)")
        paths[f"confusion_K{k}"] = save_figure(ax, out / f"confusion_K{k}.png")
    return paths
