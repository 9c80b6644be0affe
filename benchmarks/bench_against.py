"""The default detector's cost per frame, this checkout against another one, alternating in one process.

On a shared machine two runs of ``bench_detect.py`` a minute apart see
different loads; here both versions of the package run in one process, turn
about, on the same frames, so each pair of runs sees the same load and the
ratio is the figure to read. The other checkout's ``src/flowportrait`` (e.g. a
``git archive main`` or ``git worktree`` of the code before a change) is
copied to a temporary folder as the package ``fp_other`` and imported beside
this one (the detector's imports are relative).

For each version, per frame at 320x240 (the escape scene, UMN's caption
masked, one thread): the analysis's CPU time on the same frames' precomputed
Farneback flows (photometric check included, as ``bench_detect.py``'s CPU
figure), and end to end with DIS ultrafast and with Farneback (CPU fps);
beside them bare Farneback's and bare DIS's CPU time, and the ratio
this/other of every pair.

    python benchmarks/bench_against.py OTHER_CHECKOUT [--frames 200] [--reps 6]
"""

from __future__ import annotations

import argparse
import importlib
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2

MASK = [(0, 0, 173, 33)]


def _analysis(D, frames, flows) -> float:
    det = D.Detector("default", masks=MASK, fps=30)
    det.zero_frame()
    c0 = time.process_time()
    for i, f in enumerate(flows):
        det.update_flow(f, frames=(frames[i], frames[i + 1]))
    return 1e3 * (time.process_time() - c0) / len(flows)


def _fps(D, frames, flow, params) -> float:
    det = D.Detector("default", flow=flow, flow_params=params, masks=MASK, fps=30)
    c0 = time.process_time()
    for f in frames:
        det.update(f)
    return len(frames) / (time.process_time() - c0)


def _bare(frames, flow) -> float:
    pairs = list(zip(frames[:-1], frames[1:]))
    c0 = time.process_time()
    if flow == "farneback":
        for a, b in pairs:
            cv2.calcOpticalFlowFarneback(a, b, None, 0.5, 3, 15, 3, 5, 1.2, 0)
    else:
        dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST)
        for a, b in pairs:
            dis.calc(a, b, None)
    return 1e3 * (time.process_time() - c0) / len(pairs)


def _fmt(xs, nd=3) -> str:
    return f"{statistics.median(xs):.{nd}f} [{min(xs):.{nd}f}-{max(xs):.{nd}f}]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("other", type=Path, help="the other checkout (its src/flowportrait is imported as fp_other)")
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--reps", type=int, default=6)
    args = ap.parse_args()
    src = args.other / "src" / "flowportrait"
    if not (src / "__init__.py").is_file():
        sys.exit(f"error: {src} is not a flowportrait package")
    tmp = Path(tempfile.mkdtemp(prefix="bench_against_"))
    shutil.copytree(src, tmp / "fp_other", ignore=shutil.ignore_patterns("__pycache__"))
    sys.path.insert(0, str(tmp))
    cv2.setNumThreads(1)
    versions = {"this": importlib.import_module("flowportrait.detect"), "other": importlib.import_module("fp_other.detect")}
    from flowportrait.synthetic.scenes import make_scene

    frames = list(make_scene("escape", n_frames=args.frames, seed=1).frames)
    flows = [cv2.calcOpticalFlowFarneback(a, b, None, 0.5, 3, 15, 3, 5, 1.2, 0) for a, b in zip(frames[:-1], frames[1:])]
    for D in versions.values():  # warm-up: imports, caches
        _analysis(D, frames[:20], flows[:19])
    rows: dict = {k: {"analysis": [], "dis": [], "farneback": []} for k in versions}
    bare: dict = {"farneback": [], "dis": []}
    for r in range(args.reps):
        for flow in bare:
            bare[flow].append(_bare(frames, flow))
        for name in (("this", "other") if r % 2 == 0 else ("other", "this")):
            D = versions[name]
            rows[name]["analysis"].append(_analysis(D, frames, flows))
            rows[name]["dis"].append(_fps(D, frames, "dis", {"preset": "ultrafast"}))
            rows[name]["farneback"].append(_fps(D, frames, "farneback", {}))
    print(f"320x240, {len(frames)} frames, one thread, CPU time, median [range] of {args.reps} alternating runs; "
          f"load {open('/proc/loadavg').read().split()[0]} at the end")
    print(f"bare Farneback {_fmt(bare['farneback'])} ms/frame, bare DIS ultrafast {_fmt(bare['dis'])} ms/frame")
    for key, what in (("analysis", "analysis ms/frame"), ("dis", "end to end fps, DIS ultrafast"),
                      ("farneback", "end to end fps, Farneback")):
        a, b = rows["this"][key], rows["other"][key]
        print(f"{what:32s} this {_fmt(a)}  other {_fmt(b)}  this/other {_fmt([x / y for x, y in zip(a, b)])}")
    for name in versions:
        pct = [100 * a / f for a, f in zip(rows[name]["analysis"], bare["farneback"])]
        print(f"analysis, % of bare Farneback ({name}): {_fmt(pct, 1)}")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
