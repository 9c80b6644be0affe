"""Size and write time of ``report.html`` for a 10-minute detect run.

Synthesises the files a 10-minute run at 30 fps leaves (18,000 frames):
``frames.csv``, ``windows.jsonl`` (the default preset's 12 windows of 80x80
at 320x240 per frame), ``summary.json`` with ``--events`` anomaly events, and
with ``--video`` the input video itself (320x240 MJPG, so the stills are
re-read from it by seeking), then times :func:`flowportrait.report.write_report`.
Baseline, measured in the same process on the same scores: the timeline PNG
that ``detect`` already draws at the end of every run (matplotlib,
``viz.plots.plot_timeline``).

    python benchmarks/bench_report.py [--minutes 10] [--events 40] [--video] [--repeat 3] [--keep FILE]

Targets: report.html under 5 MB, written in under 5 s.
"""

from __future__ import annotations

import argparse
import csv
import json
import tempfile
import time
from pathlib import Path

import numpy as np

W, H, FPS = 320, 240, 30.0
COMPONENTS = ("magnitude", "divergence", "cp_shift", "type_changes", "fit_change", "normal_evidence",
              "windows_changed")
TYPES = ("uniform", "saddle", "node", "improper_node", "degenerate", "star_node", "spiral", "center")


def synthesise(folder: Path, n: int, n_events: int, rng: np.random.Generator, video: bool) -> dict:
    score = np.abs(rng.normal(0.15, 0.08, n))
    starts = np.sort(rng.choice(np.arange(200, n - 400, 320), n_events, replace=False))  # no overlaps
    events = []
    for s in starts:
        e = int(s + rng.integers(20, 300))
        score[s:e + 1] = 1.0 + rng.gamma(2.0, 1.0, e - s + 1)
        events.append({"start": int(s), "end": e})
    anomaly = np.zeros(n, np.int8)
    for ev in events:
        anomaly[ev["start"]:ev["end"] + 1] = 1
    with open(folder / "frames.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "time_s", "score", "anomaly", *COMPONENTS, "cp_x", "cp_y", "global_type", "predicted"])
        for i in range(n):
            comps = [score[i], 0.3 * score[i], 0.1, 0.2, 0.3, 0.0 if anomaly[i] else 1.0, 3 if anomaly[i] else 0]
            w.writerow([i, f"{i / FPS:.4f}", f"{score[i]:.6g}", int(anomaly[i]), *(f"{c:.6g}" for c in comps),
                        f"{rng.uniform(0, W):.3f}", f"{rng.uniform(0, H):.3f}", "node", 1])
    with open(folder / "windows.jsonl", "w") as fh:
        for i in range(1, n):
            wins = []
            for y in range(0, H, 80):
                for x in range(0, W, 80):
                    cp = [round(x + rng.uniform(0, 80), 6), round(y + rng.uniform(0, 80), 6)]
                    wins.append({"x": x, "y": y, "width": 80, "height": 80, "type": TYPES[rng.integers(len(TYPES))],
                                 "critical_point": cp, "fit": round(rng.uniform(), 6),
                                 "magnitude": round(rng.uniform(), 6), "status": "ok",
                                 "changed": bool(anomaly[i] and rng.uniform() < 0.4)})
            fh.write(json.dumps({"frame": i, "global": {"type": "node", "critical_point": [160.0, 120.0],
                                                        "fit": 0.5, "magnitude": 0.3}, "windows": wins}) + "\n")
    src = folder / "input.avi"
    if video:
        import cv2

        vw = cv2.VideoWriter(str(src), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (W, H))
        base = rng.integers(0, 255, (H + 64, W + 64), dtype=np.uint8)
        base = cv2.GaussianBlur(base, (0, 0), 2.0)
        for i in range(n):
            dx = i % 64
            vw.write(cv2.cvtColor(np.ascontiguousarray(base[32:32 + H, dx:dx + W]), cv2.COLOR_GRAY2BGR))
        vw.release()
    stages = {k: {"seconds": s, "calls": n, "ms_per_call": 1e3 * s / n}
              for k, s in (("decode", 9.0), ("flow", 250.0), ("field", 20.0), ("fit", 33.0), ("score", 10.0))}
    summary = {
        "flowportrait": "bench", "input": str(src), "input_kind": "frames", "status": "complete",
        "parameters": {"detector": {"name": "default", "scorer": "reference", "method": "lsq", "flow": "farneback"},
                       "flow": {"name": "farneback", "params": {}}, "masks": [], "fps": FPS, "resize": None},
        "resize": None, "frame_size": [W, H], "fps": FPS, "error": None, "frames": n,
        "anomalous_frames": int(anomaly.sum()), "events": events, "elapsed_s": 330.0,
        "throughput": {"fps": n / 330.0, "stages": stages, "analysis_ms_per_frame": 3.5},
    }
    (folder / "summary.json").write_text(json.dumps(summary, indent=2))
    return {"score": score, "anomaly": anomaly, "events": events}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--events", type=int, default=40)
    ap.add_argument("--video", action="store_true", help="also write the 10-minute input video (slow)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--keep", type=Path, default=None, help="copy the report here to look at it")
    args = ap.parse_args()

    from flowportrait.report import write_report
    from flowportrait.viz.plots import plot_timeline, save_figure

    n = int(round(args.minutes * 60 * FPS))
    with tempfile.TemporaryDirectory() as d:
        run = Path(d) / "run"
        run.mkdir()
        t0 = time.perf_counter()
        data = synthesise(run, n, args.events, np.random.default_rng(0), args.video)
        print(f"synthesised a {args.minutes:g}-minute run: {n} frames, {len(data['events'])} events, "
              f"windows.jsonl {(run / 'windows.jsonl').stat().st_size / 1e6:.1f} MB"
              + (f", input video {(run / 'input.avi').stat().st_size / 1e6:.0f} MB" if args.video else "")
              + f" ({time.perf_counter() - t0:.1f} s)")
        rep, base = [], []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            path = write_report(run)
            rep.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            ax = plot_timeline(data["score"], anomaly=data["anomaly"], events=data["events"])
            save_figure(ax, run / "baseline_timeline.png")
            base.append(time.perf_counter() - t0)
            (run / "baseline_timeline.png").unlink()
        size = path.stat().st_size
        if args.keep is not None:
            import shutil

            shutil.copy(path, args.keep)
        r, b = min(rep), min(base)
        print(f"report.html: {size / 1e6:.2f} MB (target < 5 MB: {'met' if size < 5e6 else 'NOT met'})")
        print(f"write time: {r:.2f} s best of {args.repeat} (target < 5 s: {'met' if r < 5 else 'NOT met'}); "
              f"all: {', '.join(f'{v:.2f}' for v in rep)} s")
        print(f"baseline, detect's timeline.png of the same scores (matplotlib): {b:.2f} s; "
              f"report / baseline = {r / b:.2f}x")


if __name__ == "__main__":
    main()
