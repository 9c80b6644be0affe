"""Per-frame cost of the streaming detector at 320x240 against bare OpenCV flow on the same frames.

In one process, one thread (``cv2.setNumThreads(1)``), frames in memory (no
decoding), the synthetic escape scene, UMN's caption rectangle masked:

* the baseline: bare ``cv2.calcOpticalFlowFarneback`` (OpenCV's classic
  parameters) and bare DIS ultrafast over the same frame pairs;
* ``Detector(preset).update`` over the same frames, per preset and flow
  backend: end-to-end fps, and the analysis (everything after the flow:
  orientation field, fits, classification, scoring) in ms per frame two ways,
  from the detector's own stage timers and as the detector's time minus the
  bare flow's, both as a percentage of bare Farneback;
* the analysis's CPU time on the same frames' precomputed Farneback flows
  (``Detector.update_flow`` with the frames, so the photometric check of the
  flow is included) against bare Farneback's CPU time, alternating: on a
  loaded machine the figure to read, since time the other processes take
  does not count.

Every figure is the median of ``--reps`` alternating runs (range in brackets),
then RSS after 1,000 and ``--long`` frames (memory must stay flat in video
length; ``--long 0`` skips it).

    python benchmarks/bench_detect.py [--frames 300] [--reps 3] [--long 10000] [--presets default,thesis]
        [--backends farneback,dis-ultrafast,dis-fast,dis-medium]

Targets (issue 12): default analysis <= 5 % of Farneback's time per frame;
end to end >= 75 fps with Farneback and >= 300 fps with DIS ultrafast (default
preset). Issue 4: RSS after 10,000 frames within 10 % of RSS after 1,000.
The machine is shared and noisy: the ratios, measured side by side, are the
figures to compare; rerun for your own.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import cv2

from flowportrait.detect import Detector
from flowportrait.synthetic.scenes import make_scene

MASK = [(0, 0, 173, 33)]  # UMN's caption, as in the evaluations
BACKENDS = (("farneback", {}), ("dis", {"preset": "ultrafast"}), ("dis", {"preset": "fast"}),
            ("dis", {"preset": "medium"}))


def rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def bare_flow_ms(frames, flow: str, params: dict, cpu: dict | None = None) -> float:
    """Bare OpenCV flow over the frame pairs, ms per pair (wall; its CPU time into ``cpu[flow]``)."""
    pairs = list(zip(frames[:-1], frames[1:]))
    c0 = time.process_time()
    t0 = time.perf_counter()
    if flow == "farneback":
        for a, b in pairs:
            cv2.calcOpticalFlowFarneback(a, b, None, 0.5, 3, 15, 3, 5, 1.2, 0)
    else:
        dis = cv2.DISOpticalFlow_create(getattr(cv2, f"DISOPTICAL_FLOW_PRESET_{params['preset'].upper()}"))
        for a, b in pairs:
            dis.calc(a, b, None)
    wall = time.perf_counter() - t0
    if cpu is not None:
        cpu[flow] = 1e3 * (time.process_time() - c0) / len(pairs)
    return 1e3 * wall / len(pairs)


def detector_run(frames, preset: str, flow: str, params: dict) -> dict:
    det = Detector(preset, flow=flow, flow_params=params, masks=MASK, fps=30)
    t0 = time.perf_counter()
    for f in frames:
        det.update(f)
    wall = time.perf_counter() - t0
    n = len(frames) - 1
    t = det.timer.totals
    return {"fps": len(frames) / wall, "ms": 1e3 * wall / n, "flow_ms": 1e3 * t["flow"] / n,
            "analysis_ms": 1e3 * (t["field"] + t["fit"] + t["score"]) / n,
            **{f"{s}_ms": 1e3 * t[s] / n for s in ("field", "fit", "score")}}


def analysis_cpu_ms(frames, flows, preset: str) -> float:
    """CPU ms per frame of ``Detector(preset)`` on precomputed flows: everything after the flow, photometric check included."""
    det = Detector(preset, masks=MASK, fps=30)
    det.zero_frame()
    c0 = time.process_time()
    for i, flow in enumerate(flows):
        det.update_flow(flow, frames=(frames[i], frames[i + 1]))
    return 1e3 * (time.process_time() - c0) / len(flows)


def _med(xs) -> float:
    return statistics.median(xs)


def _fmt(xs, nd=2) -> str:
    return f"{_med(xs):.{nd}f} [{min(xs):.{nd}f}-{max(xs):.{nd}f}]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--long", type=int, default=10000)
    ap.add_argument("--presets", default="default,thesis")
    ap.add_argument("--backends", default="farneback,dis-ultrafast,dis-fast,dis-medium",
                    help="flow backends to run (farneback and dis-ultrafast carry the targets)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    frames = list(make_scene("escape", n_frames=args.frames, seed=1).frames)
    presets = args.presets.split(",")
    print(f"320x240, {len(frames)} frames, one thread, median [range] of {args.reps} alternating runs\n")

    rows: dict = {}
    bare: dict = {}
    wanted = set(args.backends.split(",")) | {"farneback", "dis-ultrafast"}
    for _ in range(args.reps):
        for flow, params in BACKENDS:
            label = flow if not params else f"dis-{params['preset']}"
            if label not in wanted:
                continue
            if label in ("farneback", "dis-ultrafast"):
                bare.setdefault(label, []).append(bare_flow_ms(frames, flow, params))
            for preset in presets:
                r = detector_run(frames, preset, flow, params)
                rows.setdefault((preset, label), []).append(r)
    fb = bare["farneback"]
    print(f"baseline: bare cv2.calcOpticalFlowFarneback {_fmt(fb)} ms/frame, "
          f"bare DIS ultrafast {_fmt(bare['dis-ultrafast'])} ms/frame\n")
    print(f"{'preset':<8} {'flow':<14} {'fps':>22} {'analysis ms':>20} {'% of bare Farneback':>20} "
          f"{'(detector - bare flow) ms':>26}")
    for (preset, label), rs in rows.items():
        fps = [r["fps"] for r in rs]
        ana = [r["analysis_ms"] for r in rs]
        pct = [100 * r["analysis_ms"] / b for r, b in zip(rs, fb)]
        print(f"{preset:<8} {label:<14} {_fmt(fps, 1):>22} {_fmt(ana, 3):>20} {_fmt(pct, 1):>20}", end="")
        if label in bare:
            diff = [r["ms"] - b for r, b in zip(rs, bare[label])]
            print(f" {_fmt(diff, 3):>26}")
        else:
            print()
    print()
    print("analysis by stage, ms/frame (field: orientation field and masks; fit: window and whole-frame fits "
          "and classification; score: the criteria):")
    for (preset, label), rs in rows.items():
        if label == "farneback":
            print(f"  {preset:<8} " + "   ".join(f"{s} {_fmt([r[s + '_ms'] for r in rs], 3)}"
                                             for s in ("field", "fit", "score")))
    print()
    print("CPU time (the figures to read on a loaded machine: time other processes take does not count):")
    flows = [cv2.calcOpticalFlowFarneback(a, b, None, 0.5, 3, 15, 3, 5, 1.2, 0) for a, b in zip(frames[:-1], frames[1:])]
    cpu_fb, cpu_ana = [], {p: [] for p in presets}
    for _ in range(args.reps):
        c: dict = {}
        bare_flow_ms(frames, "farneback", {}, c)
        cpu_fb.append(c["farneback"])
        for preset in presets:
            cpu_ana[preset].append(analysis_cpu_ms(frames, flows, preset))
    print(f"  bare cv2.calcOpticalFlowFarneback {_fmt(cpu_fb)} ms/frame")
    for preset in presets:
        pct = [100 * a / b for a, b in zip(cpu_ana[preset], cpu_fb)]
        print(f"  {preset:<8} analysis of the same frames' Farneback flows {_fmt(cpu_ana[preset], 3)} ms/frame, "
              f"{_fmt(pct, 1)} % of bare Farneback")
    print()
    if "default" in presets:
        de = rows[("default", "farneback")]
        ul = rows[("default", "dis-ultrafast")]
        pct = _med([100 * r["analysis_ms"] / b for r, b in zip(de, fb)])
        fps_fb = _med([r["fps"] for r in de])
        fps_ul = _med([r["fps"] for r in ul])
        print(f"default analysis / bare Farneback: {pct:.1f} % (target <= 5 %): {'met' if pct <= 5 else 'NOT met'}")
        print(f"default end to end with Farneback: {fps_fb:.0f} fps, bare Farneback alone {1e3 / _med(fb):.0f} fps "
              f"(target >= 75): {'met' if fps_fb >= 75 else 'NOT met'}")
        print(f"default end to end with DIS ultrafast: {fps_ul:.0f} fps, bare DIS alone "
              f"{1e3 / _med(bare['dis-ultrafast']):.0f} fps (target >= 300): {'met' if fps_ul >= 300 else 'NOT met'}")

    if args.long > 1000:
        # Memory: a long stream of the same frames (cycled), DIS ultrafast.
        det = Detector("default", flow="dis", flow_params={"preset": "ultrafast"}, masks=MASK, fps=30)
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
