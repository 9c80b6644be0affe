"""End-to-end throughput of the streaming detector on 320x240 video, per flow backend.

Prints, for each backend: end-to-end fps (decode excluded: frames are in
memory), flow ms/frame, analysis ms/frame (everything after the flow:
orientation field, fits, classification, scoring) and the analysis cost as a
fraction of the flow cost, all measured in the same process; then the
analysis cost of the thesis configuration, and RSS after 1,000 and 10,000
frames (memory must stay flat in video length).

    python benchmarks/bench_detect.py [--frames 300] [--long 10000]

Targets (issue 4): analysis <= 10 % of Farneback's time and <= 1 ms per frame in
the thesis configuration; >= 300 fps end to end with DIS ultrafast; RSS after
10,000 frames within 10 % of RSS after 1,000.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from flowportrait.detect import Detector
from flowportrait.synthetic.scenes import make_scene


def rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    import os

    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def run(frames, preset, flow, flow_params=None):
    det = Detector(preset, flow=flow, flow_params=flow_params or {}, masks=[(0, 0, 173, 33)], fps=30)
    t0 = time.perf_counter()
    for f in frames:
        det.update(f)
    wall = time.perf_counter() - t0
    n = len(frames) - 1
    t = det.timer.totals
    flow_ms = 1e3 * t["flow"] / n
    ana_ms = 1e3 * (t["field"] + t["fit"] + t["score"]) / n
    return {"fps": len(frames) / wall, "flow_ms": flow_ms, "analysis_ms": ana_ms, "ratio": ana_ms / flow_ms}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--long", type=int, default=10000)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    frames = list(make_scene("escape", n_frames=args.frames, seed=1).frames)
    print(f"320x240, {len(frames)} frames, one thread (cv2.setNumThreads(1))\n")
    print(f"{'preset':<8} {'flow':<16} {'fps':>8} {'flow ms':>8} {'analysis ms':>12} {'analysis/flow':>14}")
    rows = {}
    for preset in ("default", "thesis"):
        for flow, params in (("farneback", {}), ("dis", {"preset": "ultrafast"}), ("dis", {"preset": "fast"}),
                             ("dis", {"preset": "medium"})):
            label = flow if not params else f"dis-{params['preset']}"
            r = run(frames, preset, flow, params)
            rows[(preset, label)] = r
            print(f"{preset:<8} {label:<16} {r['fps']:>8.1f} {r['flow_ms']:>8.2f} {r['analysis_ms']:>12.3f} "
                  f"{100 * r['ratio']:>13.1f}%")
    th = rows[("thesis", "farneback")]
    de = rows[("default", "farneback")]
    ul = rows[("default", "dis-ultrafast")]
    print()
    print(f"thesis analysis: {th['analysis_ms']:.3f} ms/frame (target <= 1 ms): {'met' if th['analysis_ms'] <= 1 else 'NOT met'}")
    print(f"default analysis / farneback: {100 * de['ratio']:.1f} % (target <= 10 %): {'met' if de['ratio'] <= 0.1 else 'NOT met'}")
    print(f"thesis analysis / farneback: {100 * th['ratio']:.1f} % (target <= 10 %): {'met' if th['ratio'] <= 0.1 else 'NOT met'}")
    print(f"default end to end with DIS ultrafast: {ul['fps']:.0f} fps (target >= 300): {'met' if ul['fps'] >= 300 else 'NOT met'}")

    # Memory: a long stream of the same frames (cycled), DIS ultrafast.
    det = Detector("default", flow="dis", flow_params={"preset": "ultrafast"}, masks=[(0, 0, 173, 33)], fps=30)
    rss = {}
    for i in range(args.long):
        det.update(frames[i % len(frames)])
        if i + 1 in (1000, args.long):
            rss[i + 1] = rss_mb()
    r1, r2 = rss[1000], rss[args.long]
    print(f"RSS after 1,000 frames: {r1:.1f} MB, after {args.long:,}: {r2:.1f} MB "
          f"({100 * (r2 / r1 - 1):+.1f} %, target within 10 %): {'met' if abs(r2 / r1 - 1) <= 0.1 else 'NOT met'}")


if __name__ == "__main__":
    main()
