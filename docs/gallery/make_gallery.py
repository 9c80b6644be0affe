"""Regenerate the README gallery images from the package itself.

Run from anywhere (needs only an installed flowportrait)::

    python docs/gallery/make_gallery.py

It runs ``flowportrait demo`` (the synthetic crowd escape, seed 0, 300 frames)
in a temporary folder and writes, next to this script:

* ``overlay_escape.png``: the overlay video's frame during the escape;
* ``timeline.png``: the score timeline with the labelled escape shaded;
* ``portraits.png``: an analytic center beside a saddle (with noise), its
  window portraits and the ``linear`` algorithm's steps for one window, as
  ``flowportrait plot-fit --method linear`` draws them.

Images are palette-quantised PNGs so that each stays under 150 kB.
"""

from __future__ import annotations

import io
import sys
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

HERE = Path(__file__).resolve().parent
MAX_BYTES = 150_000


def _fixed_colors() -> list[tuple[int, int, int]]:
    from flowportrait.viz.overlay import ANOMALY_COLOR, NORMAL_COLOR, TRACK_COLOR, TYPE_COLORS

    return [*TYPE_COLORS.values(), TRACK_COLOR, ANOMALY_COLOR, NORMAL_COLOR, (255, 255, 255), (0, 0, 0)]


def _save_small(img_rgb: np.ndarray, path: Path) -> int:
    """Write an RGB uint8 image as a palette PNG (the package's fixed colours kept exactly) under MAX_BYTES."""
    im = Image.fromarray(np.ascontiguousarray(img_rgb))
    fixed = _fixed_colors()
    for n in (256, 192, 128, 96, 64):
        base = im.quantize(colors=n - len(fixed), method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
        pal = base.getpalette()[: 3 * (n - len(fixed))]
        for c in fixed:
            pal += list(c)
        pimg = Image.new("P", (1, 1))
        pimg.putpalette(pal + [0] * (768 - len(pal)))
        q = im.quantize(palette=pimg, dither=Image.Dither.NONE)
        buf = io.BytesIO()
        q.save(buf, format="PNG", optimize=True)
        if buf.tell() <= MAX_BYTES:
            break
    path.write_bytes(buf.getvalue())
    return buf.tell()


def _figure_rgb(fig_or_ax, dpi: float) -> np.ndarray:
    from matplotlib.axes import Axes

    fig = fig_or_ax.figure if isinstance(fig_or_ax, Axes) else fig_or_ax
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    buf.seek(0)
    return np.asarray(Image.open(buf).convert("RGB"))


def main() -> int:
    from flowportrait.cli._demo import run_demo
    from flowportrait.viz.plots import plot_timeline

    with tempfile.TemporaryDirectory() as tmp:
        demo = run_demo(Path(tmp) / "demo", seed=0, progress=False, echo=lambda *a, **k: None)
    snap = demo["snapshot_frame"]
    summary, scene = demo["summary"], demo["scene"]
    sizes = {}

    # 1. the overlay during the escape (BGR -> RGB)
    sizes["overlay_escape.png"] = _save_small(demo["snapshot"][..., ::-1].copy(), HERE / "overlay_escape.png")

    # 2. the timeline with the known labels shaded
    n = summary.n_frames
    ax = plot_timeline(summary.scores, anomaly=summary.anomaly, labels=scene.labels[:n], events=summary.events,
                       fps=scene.fps)
    ax.figure.set_size_inches(8.0, 2.6)
    ax.set_title(f"synthetic crowd escape (onset {scene.info['onset'] / scene.fps:.1f} s): "
                 f"frame-level AUC {demo['auc']:.3f}", fontsize="medium")
    sizes["timeline.png"] = _save_small(_figure_rgb(ax, 90), HERE / "timeline.png")

    # 3. a field with its fitted portraits and the linear algorithm's steps (as `plot-fit --method linear`)
    from flowportrait.pipeline import fit_field
    from flowportrait.synthetic.fields import affine_field
    from flowportrait.viz.portraits import plot_fit

    H, W = 160, 320
    Ac, As = np.array([[0.0, -0.05], [0.05, 0.0]]), np.array([[0.05, 0.0], [0.0, -0.05]])
    cc, cs = np.array([110.0, 45.0]), np.array([215.0, 110.0])
    flow = np.empty((H, W, 2), np.float32)
    flow[:, : W // 2] = affine_field(Ac, -Ac @ cc, (H, W))[:, : W // 2]
    flow[:, W // 2 :] = affine_field(As, -As @ cs, (H, W))[:, W // 2 :]
    rng = np.random.default_rng(0)
    flow += rng.normal(0, 0.15, flow.shape).astype(np.float32)  # a little noise
    ff = fit_field(flow, method="linear", block=8, window=10, rng=0)
    fig = plot_fit(ff, window_index=1, title="a center beside a saddle, fitted with `linear`")
    sizes["portraits.png"] = _save_small(_figure_rgb(fig, 70), HERE / "portraits.png")

    for name, size in sizes.items():
        print(f"{HERE / name}: {size / 1000:.0f} kB")
    print(f"AUC {demo['auc']:.3f}, overlay frame {snap}")
    return 0 if all(s <= MAX_BYTES for s in sizes.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
