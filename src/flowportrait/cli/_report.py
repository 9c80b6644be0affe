"""``flowportrait report``: one self-contained HTML page for a run folder."""

from __future__ import annotations

from pathlib import Path

import click

from .main import cli

__all__ = ["report_command", "write_run_report"]


def write_run_report(run_dir, *, echo=click.echo):
    """Write ``run_dir/report.html`` at the end of a run and say where it is; returns its path or None.

    The run's own files are already written: an installation without Jinja2
    (a broken one: it is a dependency) loses only the page, with a warning.
    """
    from ..report import write_report

    try:
        path = write_report(run_dir)
    except ModuleNotFoundError as exc:
        if exc.name != "jinja2":
            raise
        click.echo("warning: report.html not written: the report needs Jinja2 (pip install jinja2)", err=True)
        return None
    echo(f"  {'report':<9} {path}")
    return path


@cli.command("report")
@click.argument("run_dir", metavar="RUN_DIR", type=click.Path(path_type=Path))
@click.option("--out", "out_file", type=click.Path(path_type=Path), default=None,
              help="Where to write the page [default: RUN_DIR/report.html].")
def report_command(run_dir, out_file):
    """Write one self-contained HTML page for the run in RUN_DIR.

    RUN_DIR is the output folder of `detect`, `demo` or `evaluate`. The page
    embeds every chart and picture (no network, no other file needed): for a
    detection the input, parameters, score timeline, events with a still of
    each peak frame and its portrait field, throughput per stage; for an
    evaluation the metrics beside published figures, ROC, per-sequence table,
    confusion matrices and a timeline per sequence; and the command that
    reruns the run. detect, demo and evaluate write it by default.
    """
    from ..errors import FlowPortraitError
    from ..report import write_report

    try:
        path = write_report(run_dir, out_file)
    except ModuleNotFoundError as exc:
        if exc.name != "jinja2":
            raise
        raise FlowPortraitError("the report needs Jinja2: pip install jinja2") from None
    click.echo(f"report written to {path} ({path.stat().st_size / 1e6:.2f} MB)")
