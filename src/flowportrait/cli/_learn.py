"""``flowportrait learn``: a reference of normal motion learned from footage of one camera."""

from __future__ import annotations

from pathlib import Path

import click

from ._config import detector_options
from .main import cli


@cli.command("learn")
@click.argument("inputs", nargs=-1, required=True, metavar="NORMAL_INPUT...")
@detector_options
@click.option("--out", "out", type=click.Path(path_type=Path), required=True,
              help="The reference file to write (.npz).")
@click.option("--fps", type=float, default=None, help="Frame rate when the input has none.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def learn_command(inputs, preset, flow, flow_params, method, sets, masks, resize, config_file, out, fps, quiet):
    """Learn the default detector's reference from normal footage of one camera.

    Every frame of NORMAL_INPUT... (videos or frame folders of one camera and
    frame size, nothing abnormal in them) is kept as normal motion: per window
    its magnitude and portrait type, per frame its fastest spot, per cell its
    motion direction. `flowportrait detect VIDEO --reference OUT` then starts
    from it (no warm-up). Optional: the default needs no training.
    """
    from ..detect.learn import learn_reference
    from ._config import run_config_from_options

    cfg, flow_name, fparams, all_masks = run_config_from_options(
        preset=preset, config_file=config_file, sets=sets, method=method, flow=flow, flow_params=flow_params,
        masks=masks,
    )
    meta = learn_reference(inputs, out, config=cfg, flow=flow_name, flow_params=fparams, masks=all_masks,
                           resize=resize, fps=fps, progress=not quiet)
    click.echo(f"learned {meta['frames_kept']} normal frames (of {meta['frames_seen']}) from "
               f"{len(meta['inputs'])} input(s) into {out}")
