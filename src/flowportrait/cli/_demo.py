"""``flowportrait demo``: the whole pipeline on a synthetic crowd escape, with pictures.

:func:`run_demo` is the library side (also used by ``docs/gallery/make_gallery.py``):
make the ``escape`` scene, write it, run the detector with the ``default``
preset and the overlay on the *written* video (the same path as ``flowportrait
detect --overlay``), then write the timeline with the known labels shaded, a
still of the overlay during the escape and the detector's window portraits at
that frame, and report the frame-level AUC against the scene's labels.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from .main import cli

__all__ = ["run_demo", "demo_command"]


def run_demo(
    out_dir: str | Path = "flowportrait-demo",
    *,
    seed: int = 0,
    frames: int | None = None,
    progress: bool = True,
    echo=click.echo,
) -> dict[str, Any]:
    """Run the demo into ``out_dir``; returns paths, the AUC and the run summary.

    Parameters
    ----------
    out_dir : path
        Output folder (created; files of an earlier demo are replaced).
    seed : int
        Seed of the synthetic scene.
    frames : int, optional
        Number of frames (>= 60; default 300, 10 s at 30 fps).
    progress : bool
        Progress bar on stderr.
    echo : callable
        Where the report lines go.

    Returns
    -------
    dict
        ``paths`` (name -> Path), ``auc`` (float or None), ``summary``
        (:class:`~flowportrait.detect.run.RunSummary`), ``scene``
        (:class:`~flowportrait.synthetic.scenes.Scene`), ``snapshot_frame``
        (int), ``snapshot`` (BGR overlay image of that frame or None) and
        ``field_fit`` (the detector's window fits at that frame or None).
    """
    import cv2
    import numpy as np

    from ..detect.presets import get_preset
    from ..detect.run import run_detection
    from ..errors import FlowPortraitError, InputError
    from ..synthetic.scenes import make_scene, write_scene
    from ..viz.overlay import OverlayWriter
    from ..viz.plots import save_figure
    from ..viz.portraits import plot_portrait_field
    from .report import finish_detect_outputs

    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise FlowPortraitError(f"--seed must be an int >= 0, got {seed!r}")
    out = Path(out_dir)
    scene = make_scene("escape", n_frames=frames, seed=seed)
    onset = int(scene.info["onset"])
    empty = int(scene.info.get("empty_from", scene.n_frames))
    snap = int(min(scene.n_frames - 1, onset + max(5, (min(empty, scene.n_frames) - onset) // 3)))
    echo(f"flowportrait demo: synthetic crowd escape, {scene.n_frames} frames {scene.size[0]}x{scene.size[1]} "
         f"at {scene.fps:g} fps, {int(scene.info['n_walkers'])} walkers, escape from frame {onset} (seed {seed})")
    scene_paths = write_scene(scene, out)
    cfg = get_preset("default")
    overlay = OverlayWriter(out / "overlay.mp4", fps=scene.fps, snapshots=[snap])
    kept: dict[str, Any] = {}

    def on_frame(res, frame):
        overlay(res, frame)
        if res.frame == snap and res.field is not None:
            kept["field"] = res.field

    try:
        summary = run_detection(scene_paths["video"], out, config=cfg, progress=progress, on_frame=on_frame)
    finally:
        overlay.close()
    n = summary.n_frames
    labels = np.zeros(n, dtype=np.int8)
    m = min(n, scene.n_frames)
    labels[:m] = scene.labels[:m]
    report = finish_detect_outputs(summary, plots=True, labels=labels, overlay=overlay, echo=echo)
    paths = dict(report["paths"])
    snapshot = overlay.snapshots.get(snap)
    if snapshot is not None:
        p = out / "overlay_frame.png"
        if not cv2.imwrite(str(p), snapshot):
            raise InputError(f"cannot write {str(p)!r}")
        paths["still"] = p
    ff = None
    if "field" in kept:
        from ..detect import Detector

        ff = Detector(cfg).field_fit(kept["field"])
        ax = plot_portrait_field(ff)
        ax.set_title(f"detector windows at frame {snap} (escape), {cfg.method}", fontsize="medium")
        paths["portraits"] = save_figure(ax, out / "portraits.png")
    for key, name in (("video", "video"), ("labels", "labels"), ("json", "scene")):
        paths[name] = scene_paths[key]
    auc = report.get("auc")
    if auc is None:  # finish_detect_outputs printed it when defined
        echo("frame-level AUC: not defined (the labels have one class only)")
    for k in ("still", "portraits", "video", "labels", "scene"):
        if k in paths:
            echo(f"  {k:<9} {paths[k]}")
    echo(f"open {paths.get('overlay', out)} and {paths.get('timeline', out)} to see what the detector saw")
    return {"paths": paths, "auc": auc, "summary": summary, "scene": scene, "snapshot_frame": snap,
            "snapshot": snapshot, "field_fit": ff}


@cli.command("demo")
@click.option("--out", "out_dir", type=click.Path(path_type=Path), default=Path("flowportrait-demo"),
              show_default=True, help="Output folder.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the synthetic scene.")
@click.option("--frames", type=int, default=None, help="Number of frames (>= 60) [default: 300].")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@click.option("--no-report", is_flag=True, help="Do not write OUT/report.html (the run's HTML page).")
def demo_command(out_dir, seed, frames, quiet, no_report):
    """Detect the escape in a synthetic crowd video, with the overlay and plots.

    Makes the `escape` scene (walkers milling about, then running away from
    one point and leaving the frame), writes it to OUT, runs `detect` on it with
    the default preset and the overlay, and prints where everything is and the
    frame-level AUC against the scene's known labels. Nothing is downloaded.
    """
    run_demo(out_dir, seed=seed, frames=frames, progress=not quiet)
    if not no_report:
        from ._report import write_run_report

        write_run_report(out_dir)
