"""``flowportrait`` command-line entry point.

Errors the user can cause print one line (``error: ...``) on stderr and exit
with status 2; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import json
import sys

import click

from .. import __version__
from ..errors import FlowPortraitError

_DEBUG = {"on": False}


class _Group(click.Group):
    """A click group whose commands turn user errors into one-line messages."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except FlowPortraitError as exc:
            if _DEBUG["on"]:
                raise
            click.echo(f"error: {exc}", err=True)
            sys.exit(2)
        except (OSError, MemoryError) as exc:  # unreadable paths, full disks
            if _DEBUG["on"]:
                raise
            click.echo(f"error: {exc}", err=True)
            sys.exit(2)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="flowportrait")
@click.option("--debug", is_flag=True, help="Show full tracebacks on errors.")
def cli(debug: bool) -> None:
    """Motion anomaly detection from the shape of optical flow.

    Dense flow -> dominant orientation field -> windows -> linear systems
    v = A p + b -> phase portraits -> their changes over time.
    """
    _DEBUG["on"] = debug


def _register_commands() -> None:
    from . import commands  # noqa: F401  (defines the subcommands on `cli`)


def main(argv=None) -> None:
    """Console-script entry point."""
    _register_commands()
    try:
        cli.main(args=argv, prog_name="flowportrait", standalone_mode=True)
    except KeyboardInterrupt:  # pragma: no cover
        click.echo("interrupted", err=True)
        sys.exit(130)


def dump_json(obj) -> str:
    return json.dumps(obj, allow_nan=False)
