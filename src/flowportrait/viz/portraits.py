"""Matplotlib figures of fitted phase portraits (thesis Fig. 4.6 and 4.14).

* :func:`plot_portrait_field`: a reduced (dominant orientation) field with its
  windows coloured by portrait type, their critical points and the fitted
  systems ``v = A p + b`` drawn as streamlines inside each window (Fig. 4.6);
* :func:`plot_linear_steps`: the steps of the ``linear`` algorithm for one
  window (Fig. 4.14): the orientation clusters, the isocline lines fitted to
  them with the critical point they fix, and the resulting portrait;
* :func:`plot_fit`: both in one figure, as ``flowportrait plot-fit`` draws it.

Same pattern as :mod:`flowportrait.viz.plots`: ``ax=None`` makes a new
Agg-backed figure, the axes are returned, nothing calls pyplot. Portrait types
use the fixed colours of :data:`flowportrait.viz.overlay.TYPE_COLORS`, shared
with the overlay video. Artists carry gids (listed in each docstring).

Axes show input-frame pixels as in the image: x to the right, y *down*
(METHOD.md, Conventions), pixel centres at integers.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Patch, Rectangle

from ..classify._types import PORTRAIT_TYPES, UNIFORM
from ..errors import FlowPortraitError
from .overlay import TYPE_COLORS
from .plots import _axes

__all__ = ["TYPE_COLORS_MPL", "type_color", "plot_portrait_field", "plot_linear_steps", "plot_fit", "uniform_p_values"]

#: :data:`~flowportrait.viz.overlay.TYPE_COLORS` as matplotlib RGB floats in [0, 1].
TYPE_COLORS_MPL: dict[str, tuple[float, float, float]] = {
    k: (r / 255.0, g / 255.0, b / 255.0) for k, (r, g, b) in TYPE_COLORS.items()
}

#: Colours of the k-means clusters in :func:`plot_linear_steps` (matplotlib's
#: "Dark2" qualitative palette).
CLUSTER_COLORS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02", "#a6761d", "#666666")

_MAX_ARROWS_PER_SIDE = 60
_MAX_STREAMPLOTS = 64


def type_color(t: int | str) -> tuple[float, float, float]:
    """The matplotlib colour of a portrait type (code or name)."""
    name = PORTRAIT_TYPES[int(t)] if not isinstance(t, str) else t
    if name not in TYPE_COLORS_MPL:
        raise FlowPortraitError(f"unknown portrait type {t!r}; one of {', '.join(PORTRAIT_TYPES)}")
    return TYPE_COLORS_MPL[name]


def _check_field_fit(ff: Any) -> None:
    from ..pipeline import FieldFit

    if not isinstance(ff, FieldFit):
        raise FlowPortraitError(f"`field_fit` must be a FieldFit from fit_field, got {type(ff).__name__}")


def _image_axes(ax: Axes, W: float, H: float) -> None:
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px)")


def _tag_new(ax: Axes, n_patches: int, gid: str) -> None:
    for p in ax.patches[n_patches:]:
        p.set_gid(gid)


def _streamlines(ax: Axes, A: np.ndarray, b: np.ndarray, box: tuple[float, float, float, float],
                 color, gid: str, *, density: float = 0.6, n: int = 24, lw: float = 0.9) -> bool:
    """Streamlines of ``v = A p + b`` over ``box = (x0, y0, x1, y1)``; False when nothing to draw."""
    x0, y0, x1, y1 = box
    if not (np.isfinite(A).all() and np.isfinite(b).all()) or x1 <= x0 or y1 <= y0:
        return False
    xs = np.linspace(x0, x1, n)
    ys = np.linspace(y0, y1, n)
    X, Y = np.meshgrid(xs, ys)
    U = A[0, 0] * X + A[0, 1] * Y + b[0]
    V = A[1, 0] * X + A[1, 1] * Y + b[1]
    if not np.any(np.hypot(U, V) > 0):
        return False
    before = len(ax.patches)
    s = ax.streamplot(xs, ys, U, V, density=density, color=color, linewidth=lw, arrowsize=0.7,
                      broken_streamlines=True, zorder=3)
    s.lines.set_gid(gid)
    _tag_new(ax, before, gid + "-arrow")
    return True


def _field_arrows(ax: Axes, field, *, color="0.15", zorder=2, gid="field-arrows"):
    """Quiver of the reduced field's moving cells, subsampled to at most ~60 arrows a side."""
    h, w = field.shape
    step = max(1, math.ceil(max(h, w) / _MAX_ARROWS_PER_SIDE))
    pos = field.positions()[::step, ::step].reshape(-1, 2)
    vec = field.vectors[::step, ::step].reshape(-1, 2)
    keep = (field.weights[::step, ::step].reshape(-1) > 0) & np.isfinite(vec).all(1)
    if not keep.any():
        return None
    pos, vec = pos[keep], vec[keep]
    top = float(np.percentile(np.hypot(vec[:, 0], vec[:, 1]), 90))
    span = 0.9 * field.block * step  # the 90th-percentile vector spans 0.9 cells
    q = ax.quiver(pos[:, 0], pos[:, 1], vec[:, 0], vec[:, 1], angles="xy", scale_units="xy",
                  scale=top / span if top > 0 else 1.0, pivot="middle", color=color, width=0.0022,
                  headwidth=3.2, headlength=3.2, headaxislength=2.8, minlength=0.5, zorder=zorder)
    q.set_gid(gid)
    return q


def uniform_p_values(result) -> np.ndarray:
    """(n,) p-value of each window's uniform-vs-affine F-test (NaN where the fit does not report one).

    ``lsq``/``irls``: ``F / f`` against ``F(4, 2 M_eff - 6)``; the
    orientation-only fits: ``F / f`` against ``F(4, 2 m / (f + 1) - 5)``
    (``f = m / M_eff``), the tests the fits make (see
    :mod:`flowportrait.fits._ncells`). A small ``p``: the linear part is
    significant.
    """
    from scipy import stats

    ex = result.extras or {}
    n = len(result.status)
    m = np.asarray(result.n_cells, dtype=np.float64)
    m_eff = m if result.n_effective is None else np.asarray(result.n_effective, dtype=np.float64)
    with np.errstate(all="ignore"):
        f = np.where(m_eff > 0, m / m_eff, np.nan)
        if "F" in ex:
            df2 = np.maximum(np.floor(2.0 * m_eff - 6.0), 1.0)
            F = np.asarray(ex["F"], dtype=np.float64)
        elif "F_uniform" in ex:
            df2 = np.maximum(2.0 * m / (f + 1.0) - 5.0, 1.0)
            F = np.asarray(ex["F_uniform"], dtype=np.float64)
        else:
            return np.full(n, np.nan)
        ok = np.isfinite(F) & np.isfinite(f) & np.isfinite(df2)
        p = stats.f.sf(np.where(ok, F / np.where(ok, f, 1.0), 0.0), 4, np.where(ok, df2, 1.0))
    return np.where(ok, p, np.nan)


def plot_portrait_field(
    field_fit,
    ax: Axes | None = None,
    *,
    streamlines: bool = True,
    labels: bool = True,
    legend: bool = True,
    density: float = 0.6,
) -> Axes:
    """A field with its fitted phase portraits, window by window (thesis Fig. 4.6).

    Parameters
    ----------
    field_fit : FieldFit
        From :func:`flowportrait.pipeline.fit_field`.
    ax : matplotlib Axes, optional
        Axes to draw into; a new figure is made when omitted.
    streamlines : bool
        Draw the fitted ``v = A p + b`` of each window as streamlines inside
        it (with more than 64 windows, as a coarse quiver instead). Windows
        without a fit (status not ok) get none.
    labels : bool
        Write each window's type name in its top-left corner (up to 64
        windows).
    legend : bool
        A legend of the types present, right of the axes.
    density : float
        Streamline density inside a window (matplotlib ``streamplot``).

    Returns
    -------
    matplotlib.axes.Axes
        Artists: the reduced field's quiver (gid ``"field-arrows"``; cells
        with motion only, subsampled to about 60 a side), one rectangle per
        window with the colour of its type (gid ``"window"``, in window
        order; a ``uniform`` window is tinted in the colour of the type its
        ``A`` would have, at ``1 - p`` times the usual opacity, ``p`` the
        p-value of the fit's uniform test, :func:`uniform_p_values`: a
        nearly significant linear part shows), the fitted streamlines (gid ``"fit-streamlines"``, one
        collection per fitted window) or quiver (``"fit-arrows"``), the
        critical points that lie in the field (one scatter, gid
        ``"critical-points"``) and the labels (gid ``"window-label"``).
    """
    _check_field_fit(field_fit)
    fld, d, res, pt = field_fit.field, field_fit.windows, field_fit.result, field_fit.portraits
    H, W = fld.input_shape
    ax = _axes(ax, (8.5, 6.3 * H / max(W, 1) + 0.9))
    n = d.n_windows
    types = np.asarray(pt.type, dtype=np.int64)
    x0 = d.x.astype(float) - 0.5
    y0 = d.y.astype(float) - 0.5
    # uniform windows: the best type of their A (the rule without the uniform verdict), at opacity 1 - p
    best, shade = types.copy(), np.ones(n)
    uni = np.flatnonzero(types == UNIFORM)
    if uni.size:
        from ..classify.portrait import classify_matrices

        A = np.where(np.isfinite(res.A[uni]), res.A[uni], 0.0)
        cov = None if res.cov is None else np.where(np.isfinite(res.cov[uni]), res.cov[uni], 0.0)
        p = uniform_p_values(res)[uni]
        best[uni] = np.where(np.isfinite(p), classify_matrices(A, cov=cov, signed=res.signed).type, UNIFORM)
        shade[uni] = np.where(np.isfinite(p), 1.0 - p, 1.0)
    for i in range(n):
        c = type_color(types[i])
        ax.add_patch(Rectangle((x0[i], y0[i]), float(d.width[i]), float(d.height[i]),
                               facecolor=(*type_color(best[i]), 0.16 * shade[i] if best[i] != types[i] else 0.16),
                               edgecolor=c, lw=1.6, zorder=1, gid="window"))
    _field_arrows(ax, fld)
    if streamlines:
        if n <= _MAX_STREAMPLOTS:
            for i in range(n):
                box = (x0[i] + 0.5, y0[i] + 0.5, x0[i] + d.width[i] - 0.5, y0[i] + d.height[i] - 0.5)
                _streamlines(ax, res.A[i], res.b[i], box, type_color(types[i]), "fit-streamlines",
                             density=density)
        else:
            cx = d.x + d.width / 2.0 - 0.5
            cy = d.y + d.height / 2.0 - 0.5
            P = np.stack([cx, cy], -1)
            V = np.einsum("nij,nj->ni", res.A, P) + res.b
            ok = np.isfinite(V).all(1)
            if ok.any():
                L = np.hypot(V[ok, 0], V[ok, 1])
                top = float(L.max()) if L.size and L.max() > 0 else 1.0
                q = ax.quiver(cx[ok], cy[ok], V[ok, 0], V[ok, 1], angles="xy", scale_units="xy",
                              scale=top / (0.8 * float(np.min(d.width))), pivot="middle",
                              color=[type_color(t) for t in types[ok]], zorder=3)
                q.set_gid("fit-arrows")
    cp = np.asarray(pt.critical_point, dtype=float)
    inside = np.isfinite(cp).all(1) & (cp[:, 0] >= -0.5) & (cp[:, 0] <= W - 0.5) & (cp[:, 1] >= -0.5) & (cp[:, 1] <= H - 0.5)
    sc = ax.scatter(cp[inside, 0], cp[inside, 1], s=60, c=[type_color(t) for t in types[inside]] or "k",
                    edgecolors="black", linewidths=1.2, zorder=5, marker="o")
    sc.set_gid("critical-points")
    if labels and n <= _MAX_STREAMPLOTS:
        for i in range(n):
            ax.text(x0[i] + 0.02 * d.width[i], y0[i] + 0.03 * d.height[i], PORTRAIT_TYPES[types[i]].replace("_", " "),
                    fontsize="x-small", va="top", ha="left", color="black", zorder=6, gid="window-label",
                    bbox=dict(boxstyle="round,pad=0.15", fc=(*type_color(types[i]), 0.55), lw=0), clip_on=True)
    _image_axes(ax, W, H)
    ax.set_title(f"{res.method}: {n} window(s), block {fld.block}", fontsize="medium")
    if legend:
        present = [t for t in range(len(PORTRAIT_TYPES)) if np.any(types == t)]
        handles = [Patch(facecolor=type_color(t), edgecolor="black", label=PORTRAIT_TYPES[t].replace("_", " "))
                   for t in present]
        if handles:
            ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small",
                      frameon=False, title="portrait", title_fontsize="small")
    return ax


# --------------------------------------------------------------------------- #
# The linear algorithm, step by step (Fig. 4.14)
# --------------------------------------------------------------------------- #


def _steps_axes(ax) -> list[Axes]:
    if ax is None:
        fig = Figure(figsize=(12.0, 4.2), dpi=100, layout="constrained")
        FigureCanvasAgg(fig)
        return list(fig.subplots(1, 3))
    if isinstance(ax, Axes):
        return [ax, ax, ax]
    axes = list(np.asarray(ax, dtype=object).ravel())
    if len(axes) != 3 or not all(isinstance(a, Axes) for a in axes):
        raise FlowPortraitError(
            f"`ax` must be None, one Axes or 3 Axes (clusters, lines, portrait), got {type(ax).__name__}"
            f" of {len(axes)}"
        )
    return axes


def _orientation_segments(pos: np.ndarray, theta: np.ndarray, half: float) -> np.ndarray:
    u = np.stack([np.cos(theta), np.sin(theta)], -1) * half
    return np.stack([pos - u, pos + u], 1)


def plot_linear_steps(
    window_data,
    ax=None,
    *,
    index: int = 0,
    result=None,
    rng: Any = 0,
    **options,
) -> np.ndarray:
    """The steps of the ``linear`` fit for one window (thesis Fig. 4.14).

    Parameters
    ----------
    window_data : WindowData
        Windows (e.g. ``fit_field(...).windows``); window ``index`` is drawn.
    ax : None, Axes or 3 Axes
        None: a new figure with three panels; one Axes: all steps drawn
        into it; three Axes (clusters, lines, portrait).
    index : int
        Which window.
    result : FitResult, optional
        A ``linear`` result for ``window_data`` (all its windows) whose
        ``extras`` are drawn; default: the window is fitted here with
        ``fit_linear(window, rng=rng, **options)``.
    rng : int, Generator or None
        Seed of the k-means initialisation when fitting here.
    **options
        Passed to :func:`flowportrait.fits._linear.fit_linear`.

    Returns
    -------
    ndarray of Axes, shape (3,)
        Panel 1, the orientation clusters: the window's cells with motion as
        squares coloured by k-means cluster (gid ``"cluster-cells"``) and
        their orientations (``"orientations"``). Panel 2, the isoclines:
        one infinite line per cluster, kept ones solid in the cluster colour
        (gid ``"fit-line"``), rejected ones dashed grey (``"rejected-line"``),
        the lines' least-median-of-squares point (``"lines-point"``, a cross)
        and the final critical point (``"critical-point"``). Panel 3, the
        resulting portrait: streamlines of the fitted ``A p + b`` over the
        window in the colour of its type (``"portrait-streamlines"``) over the
        data orientations, with the critical point.
    """
    from ..classify import classify
    from ..fits._data import WindowData
    from ..fits._linear import fit_linear

    if not isinstance(window_data, WindowData):
        raise FlowPortraitError(f"`window_data` must be a WindowData, got {type(window_data).__name__}")
    n = window_data.n_windows
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < n:
        raise FlowPortraitError(f"`index` must be an int from 0 to {n - 1} (the data has {n} window(s)), got {index!r}")
    axes = _steps_axes(ax)
    win = window_data.subset(np.array([int(index)]))
    if result is None:
        res = fit_linear(win, rng=rng, **options)
        j = 0
    else:
        if getattr(result, "method", None) != "linear" or "labels" not in getattr(result, "extras", {}):
            raise FlowPortraitError("`result` must be a FitResult of the 'linear' method (with its extras)")
        if result.n_windows != n:
            raise FlowPortraitError(f"`result` has {result.n_windows} window(s) but `window_data` has {n}")
        res, j = result, int(index)
    ex = res.extras
    pt = classify(res)
    t = int(pt.type[j])
    cp = np.asarray(pt.critical_point[j], dtype=float)

    pos = win.positions[0]
    theta = win.orientation[0]
    w = win.weights[0]
    moving = w > 0
    lab = np.asarray(ex["labels"][j])
    x0, y0 = float(win.x[0]) - 0.5, float(win.y[0]) - 0.5
    x1, y1 = x0 + float(win.width[0]), y0 + float(win.height[0])
    half = 0.42 * float(win.cell_size)
    cols = np.array([CLUSTER_COLORS[int(c) % len(CLUSTER_COLORS)] if c >= 0 else "#bbbbbb" for c in lab], dtype=object)
    kk = int(ex["k"][j])
    marker_size = max(6.0, min(120.0, (260.0 / max(math.sqrt(win.n_cells), 1.0)) ** 2 * 0.35))

    # -- panel 1: clusters
    a1 = axes[0]
    s1 = a1.scatter(pos[moving, 0], pos[moving, 1], c=list(cols[moving]), marker="s", s=marker_size,
                    alpha=0.55, linewidths=0, zorder=1)
    s1.set_gid("cluster-cells")
    seg = LineCollection(_orientation_segments(pos[moving], theta[moving], half), colors="black", linewidths=0.8,
                         zorder=2, gid="orientations")
    a1.add_collection(seg)
    if axes[1] is not a1:
        a1.set_title(f"1. orientation clusters (k = {kk})", fontsize="medium")

    # -- panel 2: lines and their point
    a2 = axes[1]
    if a2 is not a1:
        s2 = a2.scatter(pos[moving, 0], pos[moving, 1], c=list(cols[moving]), marker="s", s=marker_size,
                        alpha=0.25, linewidths=0, zorder=1)
        s2.set_gid("cluster-cells")
    lines = np.asarray(ex["lines"][j], dtype=float)
    kept = np.asarray(ex["lines_kept"][j], dtype=bool)
    n_kept = 0
    for c in range(min(kk, lines.shape[0])):
        nx, ny, dd = lines[c]
        if not np.isfinite([nx, ny, dd]).all() or (nx == 0 and ny == 0):
            continue
        p = np.array([nx, ny]) * dd
        q = p + np.array([-ny, nx])
        if kept[c]:
            a2.axline(p, q, color=CLUSTER_COLORS[c % len(CLUSTER_COLORS)], lw=1.8, zorder=3, gid="fit-line")
            n_kept += 1
        else:
            a2.axline(p, q, color="0.55", lw=1.0, ls="--", zorder=2, gid="rejected-line")
    plc = np.asarray(ex["critical_point_lines"][j], dtype=float)
    if np.isfinite(plc).all():
        a2.plot([plc[0]], [plc[1]], marker="x", ms=11, mew=2.5, color="black", ls="none", zorder=6, gid="lines-point",
                label="point of the lines")
    if np.isfinite(cp).all():
        a2.plot([cp[0]], [cp[1]], marker="o", ms=9, mfc=type_color(t), mec="black", mew=1.3, ls="none", zorder=7,
                gid="critical-point", label="critical point")
    if axes[2] is not a2:
        a2.set_title(f"2. isoclines: {n_kept} of {kk} line(s) kept", fontsize="medium")

    # -- panel 3: the resulting portrait
    a3 = axes[2]
    if a3 is not a2:
        seg3 = LineCollection(_orientation_segments(pos[moving], theta[moving], half), colors="0.6", linewidths=0.7,
                              zorder=1, gid="orientations")
        a3.add_collection(seg3)
    _streamlines(a3, np.asarray(res.A[j]), np.asarray(res.b[j]), (x0 + 0.5, y0 + 0.5, x1 - 0.5, y1 - 0.5),
                 type_color(t), "portrait-streamlines", density=0.9, lw=1.2)
    if a3 is not a2 and np.isfinite(cp).all():
        a3.plot([cp[0]], [cp[1]], marker="o", ms=9, mfc=type_color(t), mec="black", mew=1.3, ls="none", zorder=7,
                gid="critical-point")
    a3.set_title(f"3. portrait: {PORTRAIT_TYPES[t].replace('_', ' ')}" if a3 is not a2 else
                 f"linear fit of window {index}: {PORTRAIT_TYPES[t].replace('_', ' ')} (k = {kk})",
                 fontsize="medium")

    # common limits: the window, widened to show a nearby critical point
    lx0, ly0, lx1, ly1 = x0, y0, x1, y1
    span = max(x1 - x0, y1 - y0)
    for pnt in (cp, plc):
        if np.isfinite(pnt).all() and (x0 - span <= pnt[0] <= x1 + span) and (y0 - span <= pnt[1] <= y1 + span):
            lx0, lx1 = min(lx0, pnt[0] - 0.05 * span), max(lx1, pnt[0] + 0.05 * span)
            ly0, ly1 = min(ly0, pnt[1] - 0.05 * span), max(ly1, pnt[1] + 0.05 * span)
    for a in {id(a): a for a in axes}.values():
        a.set_xlim(lx0, lx1)
        a.set_ylim(ly1, ly0)
        a.set_aspect("equal")
        a.set_xlabel("x (px)")
        a.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor="0.3", lw=0.8, ls=":", zorder=0,
                              gid="window-outline"))
    axes[0].set_ylabel("y (px)")
    out = np.empty(3, dtype=object)
    out[:] = axes
    return out


def plot_fit(
    field_fit,
    *,
    linear_steps: bool | None = None,
    window_index: int = 0,
    rng: Any = 0,
    title: str | None = None,
) -> Figure:
    """One figure of a field's fit: :func:`plot_portrait_field`, plus the linear steps.

    Parameters
    ----------
    field_fit : FieldFit
        From :func:`flowportrait.pipeline.fit_field`.
    linear_steps : bool, optional
        Add a row with :func:`plot_linear_steps` of window ``window_index``.
        Default: when the fit's method is ``"linear"`` (its extras are drawn
        as they are); for other methods the window is refitted with
        ``linear``.
    window_index : int
        The window of the steps; it is outlined in black in the field panel
        (gid ``"selected-window"``).
    rng : int, Generator or None
        Seed of a ``linear`` refit.
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        ``fig.axes[0]`` is the field panel, then the three step panels.
    """
    _check_field_fit(field_fit)
    if linear_steps is None:
        linear_steps = field_fit.result.method == "linear"
    H, W = field_fit.field.input_shape
    n = field_fit.windows.n_windows
    if linear_steps and (isinstance(window_index, bool) or not isinstance(window_index, (int, np.integer))
                         or not 0 <= window_index < n):
        raise FlowPortraitError(f"`window_index` must be an int from 0 to {n - 1} (the fit has {n} window(s)), "
                                f"got {window_index!r}")
    aspect = H / max(W, 1)
    if linear_steps:
        fig = Figure(figsize=(12.0, 7.5 * aspect + 4.8), dpi=100, layout="constrained")
        FigureCanvasAgg(fig)
        gs = fig.add_gridspec(2, 3, height_ratios=[max(7.5 * aspect, 2.5), 4.2])
        ax = fig.add_subplot(gs[0, :])
        plot_portrait_field(field_fit, ax)
        steps = [fig.add_subplot(gs[1, k]) for k in range(3)]
        res = field_fit.result if field_fit.result.method == "linear" else None
        plot_linear_steps(field_fit.windows, steps, index=int(window_index), result=res, rng=rng)
        d = field_fit.windows
        i = int(window_index)
        ax.add_patch(Rectangle((d.x[i] - 0.5, d.y[i] - 0.5), float(d.width[i]), float(d.height[i]), fill=False,
                               edgecolor="black", lw=2.5, zorder=6, gid="selected-window"))
    else:
        fig = Figure(figsize=(8.0, 7.0 * aspect + 0.8), dpi=100, layout="constrained")
        FigureCanvasAgg(fig)
        plot_portrait_field(field_fit, fig.add_subplot())
    if title:
        fig.suptitle(title)
    return fig
