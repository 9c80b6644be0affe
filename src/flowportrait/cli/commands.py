"""The subcommands of ``flowportrait``; each parses options and calls the library."""

from __future__ import annotations

import click

from .main import cli, dump_json
from ._fit import fit_command  # noqa: F401
from ._detect import detect_command  # noqa: F401
from ._synth import synth_command  # noqa: F401
from ._plotfit import plot_fit_command  # noqa: F401
from ._demo import demo_command  # noqa: F401
from ._evaluate import evaluate_command  # noqa: F401
from ._learn import learn_command  # noqa: F401
from ._report import report_command  # noqa: F401

__all__ = ["cli", "dump_json"]
