"""``flowportrait synth``: a labelled synthetic video (escape, U-turn, camera turn)."""

from __future__ import annotations

from pathlib import Path

import click

from .main import cli


@cli.command("synth")
@click.argument("scene")
@click.option("--out", "out_dir", type=click.Path(path_type=Path), required=True,
              help="Folder to write video.avi, labels.csv and scene.json into (created if needed).")
@click.option("--frames", type=int, default=None,
              help="Number of frames (>= 60) [default: 300 for escape, 240 for the others].")
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed (same seed, same video).")
@click.option("--size", default="320x240", show_default=True, metavar="WxH", help="Frame size.")
@click.option("--fps", type=float, default=30.0, show_default=True, help="Frame rate of the video.")
@click.option("--codec", default="MJPG", show_default=True,
              help="MJPG (plays everywhere, slightly lossy) or FFV1 (lossless).")
def synth_command(scene, out_dir, frames, seed, size, fps, codec):
    """Write the synthetic scene SCENE (escape, uturn or camera_turn) with its labels.

    escape: a crowd of walkers that suddenly runs away from one point and leaves
    the frame (UMN); uturn: a vehicle making a U-turn across a junction (QMUL);
    camera_turn: a forward-moving camera that turns sharply (KITTI). Labels are
    one row per frame (frame,label; 1 = abnormal); scene.json holds the ground
    truth (onset, turn frames, critical points) and every parameter.
    """
    from ..errors import FlowPortraitError
    from ..io.video import parse_resize
    from ..synthetic.scenes import make_scene, write_scene

    if seed < 0:
        raise FlowPortraitError(f"--seed must be >= 0, got {seed}")
    try:
        wh = parse_resize(size)
    except FlowPortraitError:
        raise FlowPortraitError(f"--size must be WIDTHxHEIGHT with positive integers, e.g. 320x240, got {size!r}") from None
    sc = make_scene(scene, n_frames=frames, size=wh, seed=seed, fps=fps)
    paths = write_scene(sc, out_dir, codec=codec)
    n_ab = int(sc.labels.astype(bool).sum())
    click.echo(f"{sc.name}: {sc.n_frames} frames, {sc.size[0]}x{sc.size[1]} px at {sc.fps:g} fps, "
               f"{n_ab} abnormal frame(s) (seed {seed})")
    for key in ("video", "labels", "json"):
        click.echo(f"  {key:<7} {paths[key]}")
