"""Parallel execution: ``detect --threads 1|2`` on one stream, ``evaluate --workers 1|2`` on a corpus.

Part 1 writes the synthetic escape scene (320x240) as a video and runs the
whole ``detect`` path on it (decoding, flow, analysis, result files) with 1
and 2 threads, alternating, ``--reps`` times each; it prints the median fps
(and the range) of each, their ratio, and checks that the files are byte for
byte the same. Part 2 runs ``evaluate`` on the UMN sequences (the flow
computed, no cache) with 1 and 2 workers in this one process and prints
their wall times, the ratio and whether the metrics are the same.

    python benchmarks/bench_parallel.py [--frames 300] [--reps 3]
        [--umn ../shared/data/umn-unusual-crowd] [--sequence umn03 ...] [--flow farneback]
        [--skip-detect] [--skip-evaluate]

Targets (issue 12): ``evaluate --workers 2`` >= 1.6x faster than
``--workers 1`` with the same metrics; detect fps with 1 and 2 threads
reported. The machine is shared: rerun for your own figures.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from flowportrait.detect.run import run_detection
from flowportrait.evaluate.runner import evaluate
from flowportrait.synthetic.scenes import make_scene, write_scene


def _spread(xs) -> str:
    return f"{statistics.median(xs):.1f} ({min(xs):.1f}-{max(xs):.1f})"


def bench_detect(frames: int, reps: int) -> None:
    tmp = Path(tempfile.mkdtemp(prefix="fp-bench-"))
    video = write_scene(make_scene("escape", n_frames=frames, seed=1), tmp / "scene")["video"]
    print(f"detect: escape scene 320x240, {frames} frames, decode + flow + analysis + files, {reps} runs each\n")
    print(f"{'flow':<16} {'1 thread fps':>20} {'2 threads fps':>20} {'ratio':>7}  same files  "
          f"CPU ms/frame: this thread + the other = 2-thread bound")
    for flow, params in (("farneback", {}), ("dis", {"preset": "ultrafast"})):
        fps = {1: [], 2: []}
        cpu = {1: [], 2: []}
        for _ in range(reps):
            for th in (1, 2):
                t0, c0, m0 = time.perf_counter(), time.process_time(), time.thread_time()
                r = run_detection(video, tmp / f"out{th}", flow=flow, flow_params=params, threads=th)
                fps[th].append(r.n_frames / (time.perf_counter() - t0))
                main_cpu = time.thread_time() - m0
                cpu[th].append((main_cpu, time.process_time() - c0 - main_cpu))
        same = all((tmp / "out1" / f).read_bytes() == (tmp / "out2" / f).read_bytes()
                   for f in ("frames.csv", "windows.jsonl"))
        label = flow if not params else f"dis-{params['preset']}"
        ratio = statistics.median(fps[2]) / statistics.median(fps[1])
        # Where the cores are shared, wall time says little: the CPU time of each thread
        # bounds what two free cores give (the slower thread sets the pace).
        main = 1e3 * statistics.median(c[0] for c in cpu[2]) / frames
        other = 1e3 * statistics.median(c[1] for c in cpu[2]) / frames
        serial = 1e3 * statistics.median(sum(c) for c in cpu[1]) / frames
        print(f"{label:<16} {_spread(fps[1]):>20} {_spread(fps[2]):>20} {ratio:>6.2f}x  {str(same):<10}  "
              f"{main:.2f} + {other:.2f} -> {1e3 / max(main, other):.0f} fps bound "
              f"(1 thread: {serial:.2f} -> {1e3 / serial:.0f} fps)")
    print()


def _comparable(res) -> dict:
    doc = res.to_json()
    doc.pop("timings")
    for v in doc["per_sequence"].values():
        v.pop("seconds")
    return doc


def bench_evaluate(root: Path, sequences, flow: str) -> None:
    n = None
    wall, docs, seconds = {}, {}, {}
    for w in (1, 2):
        t0 = time.perf_counter()
        res = evaluate("umn", root, flow=flow, sequences=sequences or None, use_cache=False, plots=False, workers=w)
        wall[w] = time.perf_counter() - t0
        seconds[w] = [r.stages["cpu"] for r in res.sequences]
        docs[w] = _comparable(res)
        n = res.metrics["frames"]
        print(f"evaluate umn --workers {w}: {wall[w]:.1f} s ({n / wall[w]:.1f} frames/s), "
              f"micro AUC {res.micro_auc:.4f}", flush=True)
    ratio = wall[1] / wall[2]
    print(f"speed-up of 2 workers over 1: {ratio:.2f}x (target >= 1.6x): {'met' if ratio >= 1.6 else 'NOT met'}; "
          f"same metrics: {docs[1] == docs[2]}")
    # What two free cores allow: the sequences' own CPU times in the 2-worker run (one process
    # each), longest first onto the less loaded worker; wall times say little where cores are shared.
    loads = [0.0, 0.0]
    for t in sorted(seconds[2], reverse=True):
        loads[loads.index(min(loads))] += t
    print(f"bound on two free cores from the sequences' CPU times (longest first on 2 workers): "
          f"{sum(seconds[2]) / max(loads):.2f}x; CPU s per run: 1 worker {sum(seconds[1]):.1f}, "
          f"2 workers {sum(seconds[2]):.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--umn", type=Path, default=Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
                    / "umn-unusual-crowd")
    ap.add_argument("--sequence", action="append", default=[])
    ap.add_argument("--flow", default="farneback")
    ap.add_argument("--skip-detect", action="store_true")
    ap.add_argument("--skip-evaluate", action="store_true")
    args = ap.parse_args()
    if not args.skip_detect:
        bench_detect(args.frames, args.reps)
    if not args.skip_evaluate:
        if args.umn.is_dir():
            bench_evaluate(args.umn, args.sequence, args.flow)
        else:
            print(f"evaluate: {args.umn} not found, skipped")


if __name__ == "__main__":
    main()
