"""Soak test: one hour of 30 fps video (108,000 frames) streamed through the detector.

    python benchmarks/soak.py [--frames 108000] [--size 320x240] [--loop 90] [--no-write]

Flow is computed once, for a loop of ``--loop`` frames (real UMN crowd frames
from ``../shared/data`` when present, else the synthetic ``escape`` scene),
and the loop's flows are fed over and over through ``Detector.run`` (the
streaming path of ``flowportrait detect`` on a flow input) with the run's
``frames.csv`` / ``windows.jsonl`` written as it goes, exactly as ``detect``
writes them. The flow itself is left out so that an hour runs in minutes; what
is measured is everything that accumulates: the detector's buffers (averaging,
reference, relearning), the result writer and the per-frame lists.

Printed: resident memory (RSS) and per-frame time (wall and CPU) over the first
and the last 5 % of the stream, with the end/start ratios (targets: growth
<= 5 % each), and the peak RSS. The start figures are the baseline, measured in
the same process; the machine is shared, so the CPU time (which other
processes disturb less than wall time) is the figure to judge the time
growth by.
"""

from __future__ import annotations

import argparse
import gc
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def rss_mb() -> float:
    """Current resident set size in MiB (Linux /proc; peak RSS elsewhere)."""
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:  # pragma: no cover - not Linux
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def loop_frames(n: int, size: tuple[int, int]) -> tuple[list[np.ndarray], str]:
    """``n + 1`` grayscale frames: real UMN frames when the shared data is there, else synthetic."""
    import cv2

    for base in (REPO.parent / "shared" / "data", Path("/work/shared/data")):
        p = base / "umn-unusual-crowd" / "scene1" / "train1.avi"
        if p.is_file():
            cap = cv2.VideoCapture(str(p))
            frames = []
            while len(frames) < n + 1:
                ok, fr = cap.read()
                if not ok:
                    break
                frames.append(cv2.resize(cv2.cvtColor(fr, cv2.COLOR_BGR2GRAY), size, interpolation=cv2.INTER_AREA))
            cap.release()
            if len(frames) == n + 1:
                return frames, f"real UMN frames ({p.name})"
    from flowportrait.synthetic import make_scene

    scene = make_scene("escape", n_frames=max(n + 1, 60), size=size, seed=0)
    return [np.asarray(f) for f in scene.frames[: n + 1]], "synthetic escape scene"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=108_000, help="frames to stream [default: 1 h at 30 fps]")
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--loop", type=int, default=90, help="length of the looped clip whose flows are precomputed")
    ap.add_argument("--flow", default="dis", help="flow backend for the loop's flows [default: dis]")
    ap.add_argument("--no-write", action="store_true", help="do not write frames.csv/windows.jsonl")
    args = ap.parse_args()

    from flowportrait.detect.detector import Detector
    from flowportrait.detect.output import ResultWriter
    from flowportrait.detect.presets import get_preset
    from flowportrait.flow import get_method as get_flow
    from flowportrait.io.video import parse_resize

    size = parse_resize(args.size)
    frames, what = loop_frames(args.loop, size)
    flow_fn = get_flow(args.flow)
    flows = [np.asarray(flow_fn(a, b), dtype=np.float32) for a, b in zip(frames[:-1], frames[1:])]
    del frames
    print(f"soak: {args.frames} frames ({args.frames / 30 / 60:.1f} min at 30 fps) of {size[0]}x{size[1]}, "
          f"a loop of {len(flows)} {args.flow} flows from {what}")

    det = Detector(get_preset("default"), flow="file", fps=30.0)
    out = Path(tempfile.mkdtemp(prefix="flowportrait-soak-"))
    writer = None if args.no_write else ResultWriter(out, det.component_names)
    scores: list[float] = []
    anomaly: list[bool] = []

    def stream():
        k = 0
        while k < args.frames - 1:
            yield flows[k % len(flows)]
            k += 1

    n = args.frames
    edge = max(n // 20, 100)  # the first and last 5 %
    wall = np.zeros(n)
    cpu = np.zeros(n)
    rss_at: dict[int, float] = {}
    gc.collect()
    t_w, t_c = time.perf_counter(), time.process_time()
    t_start = t_w
    for i, res in enumerate(det.run(stream(), from_flows=True)):
        if writer is not None:
            writer.write(res)
        scores.append(res.score)
        anomaly.append(res.anomaly)
        w, c = time.perf_counter(), time.process_time()
        wall[i], cpu[i] = w - t_w, c - t_c
        t_w, t_c = w, c
        if i in (edge, n - 1) or i % (n // 10 or 1) == 0:
            rss_at[i] = rss_mb()
            if i % (n // 10 or 1) == 0:
                print(f"  frame {i:>7}: RSS {rss_at[i]:7.1f} MiB, {1e3 * wall[max(i - edge, 1):i + 1].mean():6.2f} ms/frame "
                      f"wall, {1e3 * cpu[max(i - edge, 1):i + 1].mean():6.2f} ms CPU, {w - t_start:6.0f} s", flush=True)
    last = len(scores) - 1
    rss_at.setdefault(last, rss_mb())
    if writer is not None:
        writer.close()
    start = slice(1, edge + 1)  # frame 0 is the zero frame; the first 5 % is the baseline
    end = slice(last - edge + 1, last + 1)
    rss0, rss1 = rss_at[edge], rss_at[last]
    w0, w1 = 1e3 * np.median(wall[start]), 1e3 * np.median(wall[end])
    c0, c1 = 1e3 * cpu[start].mean(), 1e3 * cpu[end].mean()
    sizes = {p.name: p.stat().st_size for p in out.iterdir()} if writer is not None else {}
    print(f"\nframes streamed: {len(scores)} ({len(scores) / 30 / 3600:.2f} h at 30 fps) in "
          f"{time.perf_counter() - t_start:.0f} s; anomalous frames {int(np.sum(anomaly))}")
    print(f"RSS            start {rss0:8.1f} MiB   end {rss1:8.1f} MiB   growth {100 * (rss1 / rss0 - 1):+6.2f} %   "
          f"(target <= 5 %; peak {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.1f} MiB)")
    print(f"time/frame CPU start {c0:8.3f} ms    end {c1:8.3f} ms    ratio  {c1 / c0:6.3f}       (target <= 1.05)")
    print(f"time/frame wall start {w0:7.3f} ms    end {w1:8.3f} ms    ratio  {w1 / w0:6.3f}       (median; shared machine)")
    if sizes:
        print("files written: " + ", ".join(f"{k} {v / 2**20:.1f} MiB" for k, v in sorted(sizes.items())) + f" in {out}")
        for p in out.iterdir():
            p.unlink()
        out.rmdir()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
