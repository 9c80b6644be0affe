"""``flowportrait fit``: phase portraits of one flow field."""

from __future__ import annotations

from pathlib import Path

import click

from .main import cli, dump_json


def _method_names():
    from ..fits import methods

    return methods()


@cli.command("fit")
@click.argument("field", type=click.Path(path_type=Path))
@click.option("--method", default="lsq", show_default=True, help="Fit method: lsq, irls, linear, lm, cmaes.")
@click.option("--block", default=1, show_default=True, type=int, help="Block size B of the dominant orientation field (1 = use the field as it is).")
@click.option("--window", default=None, type=int, help="Window size N in cells of the reduced field [default: the whole field].")
@click.option("--stride", default=None, type=int, help="Step between windows in cells [default: the window size].")
@click.option("--noise-threshold", default=0.0, show_default=True, type=float, help="Cells whose magnitude is not above this (px/frame) are ignored.")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed for stochastic methods (cmaes, linear's k-means).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object on stdout.")
def fit_command(field, method, block, window, stride, noise_threshold, seed, as_json):
    """Fit and classify the phase portraits of FIELD (.flo, .npy or KITTI .png).

    Positions, critical points and A, b are in input-field pixels (x = column,
    y = row; v = A p + b in px/frame), whatever --block is.
    """
    from ..errors import FlowPortraitError
    from ..fits import methods
    from ..io.flowfile import read_flow
    from ..pipeline import fit_field

    if method not in methods():
        raise FlowPortraitError(f"unknown fit method {method!r}; choose one of: {', '.join(methods())}")
    flow = read_flow(field)
    options = {}
    if method in ("cmaes", "linear", "lm"):
        options["rng"] = seed
    ff = fit_field(flow, method=method, block=block, window=window, stride=stride,
                   noise_threshold=noise_threshold, **options)
    doc = ff.to_dict()
    if as_json:
        click.echo(dump_json(doc))
        return
    f = doc["field"]
    click.echo(f"{field}: {f['width']}x{f['height']} px, method {doc['method']}, block {doc['block']}, "
               f"{len(doc['windows'])} window(s)")
    head = f"{'x':>5} {'y':>5} {'w':>4} {'h':>4}  {'type':<13} {'stability':<9} {'rot':<4} {'critical point':>20} {'fit':>6}  status"
    click.echo(head)
    for w in doc["windows"]:
        cp = "-" if w["critical_point"] is None else f"({w['critical_point'][0]:.2f}, {w['critical_point'][1]:.2f})"
        fit = "-" if w["fit"] is None else f"{w['fit']:.3f}"
        click.echo(f"{w['x']:>5} {w['y']:>5} {w['width']:>4} {w['height']:>4}  {w['type']:<13} "
                   f"{w['stability'] or '-':<9} {w['rotation'] or '-':<4} {cp:>20} {fit:>6}  {w['status']}")
