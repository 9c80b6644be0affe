"""``flowportrait plot-fit``: a picture of a flow field's phase-portrait fit."""

from __future__ import annotations

from pathlib import Path

import click

from .main import cli


@cli.command("plot-fit")
@click.argument("field", type=click.Path(path_type=Path))
@click.option("--method", default="lsq", show_default=True, help="Fit method: lsq, irls, linear, lm, cmaes.")
@click.option("--out", "out_file", type=click.Path(path_type=Path), required=True,
              help="Image to write (.png, .pdf, .svg, ...).")
@click.option("--block", default=1, show_default=True, type=int,
              help="Block size B of the dominant orientation field (1 = use the field as it is).")
@click.option("--window", default=None, type=int, help="Window size N in cells of the reduced field [default: the whole field].")
@click.option("--stride", default=None, type=int, help="Step between windows in cells [default: the window size].")
@click.option("--noise-threshold", default=0.0, show_default=True, type=float,
              help="Cells whose magnitude is not above this (px/frame) are ignored.")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed for stochastic methods (cmaes, linear's k-means).")
@click.option("--window-index", default=0, show_default=True, type=int,
              help="Window whose linear-algorithm steps are drawn (with --method linear or --steps).")
@click.option("--steps/--no-steps", default=None,
              help="Draw the linear algorithm's steps for one window [default: with --method linear].")
@click.option("--dpi", default=120, show_default=True, type=float, help="Resolution of raster images.")
def plot_fit_command(field, method, out_file, block, window, stride, noise_threshold, seed, window_index, steps, dpi):
    """Draw the phase-portrait fit of FIELD (.flo, .npy or KITTI .png) into an image.

    The field's dominant orientations as arrows, each window outlined in the
    colour of its portrait type with its critical point and the fitted
    v = A p + b as streamlines (thesis Fig. 4.6); with --method linear a second
    panel shows the linear algorithm's steps for one window (clusters, isocline
    lines, critical point, portrait; Fig. 4.14). Same options as `fit`.
    """
    from ..errors import FlowPortraitError
    from ..fits import methods
    from ..io.flowfile import read_flow
    from ..pipeline import fit_field
    from ..viz.plots import save_figure
    from ..viz.portraits import plot_fit

    if method not in methods():
        raise FlowPortraitError(f"unknown fit method {method!r}; choose one of: {', '.join(methods())}")
    flow = read_flow(field)
    options = {"rng": seed} if method in ("cmaes", "linear", "lm") else {}
    ff = fit_field(flow, method=method, block=block, window=window, stride=stride,
                   noise_threshold=noise_threshold, **options)
    n = ff.windows.n_windows
    want_steps = (method == "linear") if steps is None else steps
    if want_steps and not 0 <= window_index < n:
        raise FlowPortraitError(f"--window-index must be from 0 to {n - 1} (the fit has {n} window(s)), got {window_index}")
    fig = plot_fit(ff, linear_steps=want_steps, window_index=window_index, rng=seed, title=Path(field).name)
    path = save_figure(fig, out_file, dpi=dpi)
    names = ff.portraits.names
    counts = ", ".join(f"{names.count(t)} {t}" for t in dict.fromkeys(names))
    click.echo(f"{field}: {n} window(s) fitted with {method} ({counts})")
    click.echo(f"  figure  {path}")
