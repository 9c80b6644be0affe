"""Time the flow backends per 320x240 frame, single-threaded.

Runs on a UMN clip (``../shared/data/umn-unusual-crowd/scene1/test1.avi``, or
``$FLOWPORTRAIT_DATA``) when present, else on a synthetic sequence: the
scikit-image camera photo, resized to 320x240 and moved by a slow
rotation/expansion plus a drift. Reports ms/frame, fps and the ratio to
Farneback measured in the same process, plus decoding time of the clip.

    python benchmarks/bench_flow.py [--frames 60] [--threads 1] [--synthetic]

Keeps under about a minute on a slow core.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import cv2
import numpy as np

from flowportrait.errors import MissingOptionalDependency
from flowportrait.flow import get_method
from flowportrait.io.video import open_source

REPO = Path(__file__).resolve().parents[1]
SIZE = (320, 240)

BACKENDS = [
    ("farneback", {}),
    ("dis", {"preset": "ultrafast"}),
    ("dis", {"preset": "fast"}),
    ("dis", {"preset": "medium"}),
    ("tvl1", {}),
]


def umn_clip() -> Path | None:
    roots = [Path(os.environ["FLOWPORTRAIT_DATA"])] if "FLOWPORTRAIT_DATA" in os.environ else []
    roots.append(REPO.parent / "shared" / "data")
    for r in roots:
        p = r / "umn-unusual-crowd" / "scene1" / "test1.avi"
        if p.is_file():
            return p
    return None


def synthetic(n: int) -> list[np.ndarray]:
    from skimage import data

    base = cv2.resize(data.camera(), SIZE, interpolation=cv2.INTER_AREA)
    out = []
    for i in range(n):
        M = cv2.getRotationMatrix2D((160.0, 120.0), 0.3 * i, 1.0 + 0.004 * i)
        M[0, 2] += 0.7 * i
        out.append(cv2.warpAffine(base, M, SIZE, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60, help="frames per backend (default 60)")
    ap.add_argument("--synthetic", action="store_true", help="use the synthetic sequence even if UMN is present")
    ap.add_argument("--threads", type=int, default=1, help="cv2.setNumThreads (default 1)")
    args = ap.parse_args()
    cv2.setNumThreads(args.threads)

    clip = None if args.synthetic else umn_clip()
    if clip is not None:
        t0 = time.perf_counter()
        frames = []
        with open_source(clip, resize=SIZE) as src:
            for f in src:
                frames.append(f)
                if len(frames) >= args.frames:
                    break
        dt = time.perf_counter() - t0
        print(f"input: {clip.name} (UMN), {len(frames)} frames {SIZE[0]}x{SIZE[1]}")
        print(f"{'decode+gray':<22} {1e3 * dt / len(frames):8.2f} ms/frame {len(frames) / dt:8.1f} fps")
    else:
        frames = synthetic(args.frames)
        print(f"input: synthetic warped camera texture, {len(frames)} frames {SIZE[0]}x{SIZE[1]} "
              "(no decoding time)")
    print(f"cv2 {cv2.__version__}, threads={cv2.getNumThreads()}")

    results: dict[str, float] = {}
    for name, params in BACKENDS:
        label = name + (f"[{params['preset']}]" if "preset" in params else "")
        try:
            method = get_method(name, **params)
        except MissingOptionalDependency as exc:
            print(f"{label:<22} skipped: {exc}")
            continue
        method(frames[0], frames[1])  # warm-up (allocations, DIS buffers)
        t0 = time.perf_counter()
        n = 0
        for prev, nxt in zip(frames[:-1], frames[1:]):
            method(prev, nxt)
            n += 1
        dt = (time.perf_counter() - t0) / n
        results[label] = dt
        ratio = f"{results['farneback'] / dt:6.1f}x farneback speed" if "farneback" in results else ""
        print(f"{label:<22} {1e3 * dt:8.2f} ms/frame {1 / dt:8.1f} fps   {ratio}")


if __name__ == "__main__":
    main()
