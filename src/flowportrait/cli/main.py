"""``flowportrait`` command-line entry point.

Errors the user can cause print one line (``error: ...``) on stderr and exit
with status 2; any other exception is a bug in the package and prints one
line saying so, with status 1. ``--debug`` shows the traceback instead (and
lets OpenCV's and FFmpeg's own log lines through).
"""

from __future__ import annotations

import json
import sys

import click

from .. import __version__
from ..errors import FlowPortraitError

_DEBUG = {"on": False}

#: Exit status of a run that found a bug in flowportrait itself (user errors exit with 2).
EXIT_BUG = 1
EXIT_USER = 2


def _one_line(text: str) -> str:
    """One printable line: whitespace runs become one space, control bytes are escaped."""
    flat = " ".join(str(text).split()) or "(no message)"
    return "".join(ch if ch.isprintable() else ascii(ch)[1:-1] for ch in flat)


def _os_error_message(exc: OSError) -> str:
    """``FILE: what is wrong`` for an OSError (unreadable path, full disk, ...)."""
    if isinstance(exc, MemoryError):  # pragma: no cover - MemoryError is not an OSError
        return "out of memory"
    what = exc.strerror or str(exc) or type(exc).__name__
    if exc.filename is not None:
        return f"{exc.filename}: {what}"
    return what


def _bug_message(exc: BaseException) -> str:
    where = ""
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    if tb is not None:
        where = f" at {tb.tb_frame.f_code.co_filename.rsplit('/', 1)[-1]}:{tb.tb_lineno}"
    return (f"error: internal error, a bug in flowportrait {__version__}: {type(exc).__name__}{where}: "
            f"{_one_line(exc)[:300]} (rerun with --debug for the traceback, and please report it)")


class _Group(click.Group):
    """A click group whose commands turn user errors into one-line messages.

    The last line of defence: an exception that is not the package's own is a
    bug; it prints one line saying so (exit 1) unless ``--debug`` asks for the
    traceback.
    """

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except (click.exceptions.ClickException, click.exceptions.Exit, click.exceptions.Abort):
            raise
        except FlowPortraitError as exc:
            if _DEBUG["on"]:
                raise
            click.echo(f"error: {_one_line(exc)}", err=True)
            sys.exit(EXIT_USER)
        except OSError as exc:  # unreadable paths, full disks
            if _DEBUG["on"]:
                raise
            click.echo(f"error: {_one_line(_os_error_message(exc))}", err=True)
            sys.exit(EXIT_USER)
        except MemoryError:
            if _DEBUG["on"]:
                raise
            click.echo("error: out of memory (the input is too large for this machine, try --resize)", err=True)
            sys.exit(EXIT_USER)
        except Exception as exc:  # noqa: BLE001 - the last line of defence
            if _DEBUG["on"]:
                raise
            click.echo(_bug_message(exc), err=True)
            sys.exit(EXIT_BUG)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="flowportrait")
@click.option("--debug", is_flag=True, help="Show full tracebacks on errors.")
def cli(debug: bool) -> None:
    """Motion anomaly detection from the shape of optical flow.

    Dense flow -> dominant orientation field -> windows -> linear systems
    v = A p + b -> phase portraits -> their changes over time.
    """
    _DEBUG["on"] = debug
    from ..io._quiet import set_debug

    set_debug(debug)  # OpenCV/FFmpeg/libpng log lines stay off the terminal unless --debug
    if not debug:
        import warnings

        warnings.simplefilter("ignore", RuntimeWarning)  # numpy's NaN/overflow notes: results say it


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
