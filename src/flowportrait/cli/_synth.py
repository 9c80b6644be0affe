"""``flowportrait synth``: a labelled synthetic video (escape, U-turn, camera turn) or a composite dataset."""

from __future__ import annotations

from pathlib import Path

import click

from .main import cli


@cli.command("synth")
@click.argument("scene")
@click.option("--out", "out_dir", type=click.Path(path_type=Path), required=True,
              help="Folder to write into (created if needed): video.avi, labels.csv and scene.json; for "
                   "the composites (walkway, counterflow, walker_uturn) a dataset folder (clipNN.avi, labels.csv, "
                   "scene.json).")
@click.option("--frames", type=int, default=None,
              help="Number of frames (>= 60) [default: 300 for escape, 240 for uturn and camera_turn, "
                   "150 per clip for the composites].")
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed (same seed, same video).")
@click.option("--size", default=None, metavar="WxH",
              help="Frame size [default: 320x240; composites: the footage resized to 320 px wide].")
@click.option("--fps", type=float, default=None,
              help="Frame rate of the video [default: 30; composites: the footage's].")
@click.option("--codec", default="MJPG", show_default=True,
              help="MJPG (plays everywhere, slightly lossy) or FFV1 (lossless).")
@click.option("--background", type=click.Path(path_type=Path), default=None, metavar="VIDEO_OR_DIR",
              help="composites only: the real footage to composite onto (a video, a folder of "
                   "videos or a folder of frames), e.g. the CUHK Avenue training videos.")
@click.option("--clips", type=int, default=None,
              help="composites only: number of clips [default: 6].")
@click.option("--layout", type=click.Choice(["csv", "ucsd"]), default=None,
              help="composites only: csv (clipNN.avi + labels.csv, for evaluate csv) or ucsd "
                   "(Test/TestNNN/*.tif + Test/NAME.m in the official UCSD form, for evaluate ucsd) "
                   "[default: csv].")
def synth_command(scene, out_dir, frames, seed, size, fps, codec, background, clips, layout):
    """Write the labelled scene SCENE (escape, uturn, camera_turn, walkway, counterflow or walker_uturn).

    Synthetic (textured objects over a sample texture): escape: a crowd of
    walkers that suddenly runs away from one point and leaves the frame (UMN);
    uturn: a vehicle making a U-turn across a junction (QMUL); camera_turn: a
    forward-moving camera that turns sharply (KITTI). Labels are one row per
    frame (frame,label; 1 = abnormal); scene.json holds the ground truth
    (onset, turn frames, critical points) and every parameter.

    Composited over real footage (--background, required): walkway: a textured
    patch with wheels (the "bike") crosses at 2-3x the walking speed measured
    in the footage, in view from the first frame in every other clip;
    counterflow: a lane of walkers in one direction and one walker against it,
    the lane's row and direction chosen from the footage's own flow where its
    pedestrians do not walk against it (one lane for all the clips);
    walker_uturn: two lanes of walkers, one each way, and one walker turning
    back from one lane into the other on a half circle (abnormal while it moves on its
    arc, as in uturn), on its arc from the first frame in every other clip.
    Written as a dataset folder with a video,frame,label,scene table, so that
    `flowportrait evaluate csv OUT` scores a detector on it.
    """
    from ..errors import FlowPortraitError
    from ..io.video import parse_resize
    from ..synthetic.composites import COMPOSITES, make_composite, write_composite
    from ..synthetic.scenes import SCENES, make_scene, write_scene

    if scene not in SCENES + COMPOSITES:
        raise FlowPortraitError(f"unknown scene {scene!r}; valid names are: {', '.join(SCENES + COMPOSITES)}")
    if seed < 0:
        raise FlowPortraitError(f"--seed must be >= 0, got {seed}")
    wh = None
    if size is not None:
        try:
            wh = parse_resize(size)
        except FlowPortraitError:
            raise FlowPortraitError(f"--size must be WIDTHxHEIGHT with positive integers, e.g. 320x240, "
                                    f"got {size!r}") from None
    if scene in COMPOSITES:
        ds = make_composite(scene, background, n_clips=6 if clips is None else clips, n_frames=frames,
                            size=wh, seed=seed, fps=fps)
        paths = write_composite(ds, out_dir, codec=codec, layout=layout or "csv")
        n_ab = sum(int(c.labels.astype(bool).sum()) for c in ds.clips)
        w, h = ds.clips[0].size
        click.echo(f"{ds.name}: {len(ds.clips)} clips, {ds.n_frames} frames, {w}x{h} px at {ds.fps:g} fps, "
                   f"{n_ab} abnormal frame(s) (seed {seed})")
        click.echo(f"  clips   {paths['videos'][0]} .. {paths['videos'][-1].name}")
        for key in ("labels", "json"):
            click.echo(f"  {key:<7} {paths[key]}")
        click.echo(f"evaluate with: flowportrait evaluate {layout or 'csv'} {out_dir}")
        return
    if background is not None or clips is not None or layout is not None:
        raise FlowPortraitError(f"--background, --clips and --layout apply to the composites "
                                f"({', '.join(COMPOSITES)}) only, "
                                f"not to {scene!r}")
    sc = make_scene(scene, n_frames=frames, size=wh or (320, 240), seed=seed, fps=30.0 if fps is None else fps)
    paths = write_scene(sc, out_dir, codec=codec)
    n_ab = int(sc.labels.astype(bool).sum())
    click.echo(f"{sc.name}: {sc.n_frames} frames, {sc.size[0]}x{sc.size[1]} px at {sc.fps:g} fps, "
               f"{n_ab} abnormal frame(s) (seed {seed})")
    for key in ("video", "labels", "json"):
        click.echo(f"  {key:<7} {paths[key]}")
