"""One self-contained HTML page per run: ``RUN_DIR/report.html``.

:func:`write_report` reads the output folder of ``flowportrait detect``,
``demo`` or ``evaluate`` and renders it with the Jinja2 templates shipped in
``flowportrait/report/templates`` (autoescaping on: file names, options and
every other string from the run are escaped). Charts are inline SVG, pictures
``data:`` URIs, the style sheet is inline: the page needs no network and no
other file, so it can be mailed or archived on its own.

What is shown depends on the files the folder holds, not on a fixed list, so
a new dataset kind's figures appear without changes here:

* ``summary.json`` (detect, demo): the input, parameters, score timeline with
  events, an events table, per event a still of the peak frame with the
  changed windows outlined and the portrait field, throughput per stage;
* ``metrics.json`` (evaluate): the metrics table beside published figures,
  ROC, the per-sequence table, confusion matrices, a timeline per sequence;
* both: the command that reruns the run, and every other PNG figure in the
  folder (up to a size budget).

Examples
--------
>>> from flowportrait.report import write_report  # doctest: +SKIP
>>> write_report("flowportrait-out/clip")          # doctest: +SKIP
PosixPath('flowportrait-out/clip/report.html')
"""

from __future__ import annotations

import datetime as _dt
import os
from pathlib import Path
from typing import Any

from ..errors import InputError

__all__ = ["write_report", "render_report", "run_kind", "REPORT_NAME"]

REPORT_NAME = "report.html"
#: Bytes of other PNG figures embedded at most (beyond it they are listed by name).
FIGURE_BUDGET = 2_500_000
_MAX_FIGURES = 24


def run_kind(run_dir) -> str:
    """``"evaluate"``, ``"demo"`` or ``"detect"``: what wrote the folder (by the files it holds)."""
    run = Path(run_dir)
    if not run.is_dir():
        raise InputError(f"run folder not found: {str(run)!r}")
    if (run / "metrics.json").is_file():
        return "evaluate"
    if (run / "summary.json").is_file():
        return "demo" if (run / "scene.json").is_file() else "detect"
    raise InputError(
        f"{str(run)!r} is not a run folder: it has neither summary.json (detect, demo) nor metrics.json (evaluate)"
    )


def _figures(run: Path, shown: set[str]) -> tuple[list[dict[str, Any]], list[str]]:
    """Other PNG figures of the folder (top level and one level down) as data URIs, within the budget."""
    from ._images import figure_uri

    files = sorted(run.glob("*.png")) + sorted(run.glob("*/*.png"))
    out, skipped, used = [], [], 0
    for p in files:
        rel = p.relative_to(run).as_posix()
        if rel in shown:
            continue
        if len(out) >= _MAX_FIGURES:
            skipped.append(rel)
            continue
        uri = figure_uri(p)
        if used + len(uri) > FIGURE_BUDGET:
            skipped.append(rel)
            continue
        used += len(uri)
        out.append({"name": rel, "uri": uri})
    return out, skipped


def _environment():
    from jinja2 import Environment, PackageLoader, StrictUndefined

    env = Environment(loader=PackageLoader("flowportrait.report", "templates"), autoescape=True,
                      undefined=StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    env.filters["num"] = _num
    return env


def _num(v, fmt: str = "{:.3g}") -> str:
    import math

    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    try:
        return fmt.format(v)
    except (ValueError, TypeError):
        return str(v)


def render_report(run_dir) -> str:
    """The report page of a run folder, as an HTML string."""
    run = Path(run_dir)
    kind = run_kind(run)
    if kind == "evaluate":
        from ._evaluate import evaluate_context

        ctx = evaluate_context(run)
    else:
        from ._detect import detect_context

        ctx = detect_context(run)
    figures, skipped = _figures(run, set(ctx.pop("shown_files", set())))
    from .. import __version__

    ctx.update(
        run_dir=str(run),
        figures=figures,
        figures_skipped=skipped,
        version=__version__,
        generated=_dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
    )
    return _environment().get_template("report.html.j2").render(**ctx)


def write_report(run_dir, out=None) -> Path:
    """Write the report of ``run_dir`` to ``out`` (default ``run_dir/report.html``); returns the path.

    Parameters
    ----------
    run_dir : path-like
        The output folder of ``detect``, ``demo`` or ``evaluate``.
    out : path-like, optional
        Where to write the page.

    Raises
    ------
    InputError
        ``run_dir`` is not a run folder, or its files cannot be read.
    """
    run = Path(run_dir)
    html = render_report(run)
    path = Path(out) if out is not None else run / REPORT_NAME
    if path.is_dir():
        raise InputError(f"--out {str(path)!r} is a folder; give a file name such as report.html")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(html, encoding="utf-8")
    os.replace(tmp, path)
    return path
