"""Time :func:`flowportrait.egomotion.estimate_egomotion` on a 320x240 flow, beside the flow itself.

Measures, in one process (single-threaded BLAS unless ``--threads`` says otherwise):

* the egomotion estimate (rotation + focus of expansion) of a 320x240 dense
  flow (block 8: 40x30 cells), in ms per frame;
* the same from the detector's 40x30 dominant orientation field;
* as same-process baselines: Farneback flow at 320x240 (the package default)
  and DIS (``fast``), and the whole-frame ``lsq`` fit of the orientation field.

The flow is that of a real KITTI frame pair resized to 320x240 when
``../shared/data/kitti-odometry-00`` is present, else of scikit-image's camera
photo warped by a forward motion and a 1-degree yaw.

Target: at most 5 ms per frame on top of the flow at 320x240.

    python benchmarks/bench_egomotion.py [--repeat 30] [--threads 1]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path


def _parse():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=30, help="timing repeats; the median is reported")
    ap.add_argument("--threads", type=int, default=1, help="BLAS/OpenMP threads")
    return ap.parse_args()


ARGS = _parse() if __name__ == "__main__" else None
if ARGS is not None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(ARGS.threads)

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from flowportrait.egomotion import estimate_egomotion  # noqa: E402
from flowportrait.field import dominant_orientation, make_windows  # noqa: E402
from flowportrait.fits import get_method  # noqa: E402
from flowportrait.flow import get_method as get_flow  # noqa: E402

TARGET_MS = 5.0
W, H = 320, 240
KITTI = Path(__file__).resolve().parents[2] / "shared" / "data" / "kitti-odometry-00"


def median_time(fn, repeat: int) -> tuple[float, float]:
    """Median wall time and median process CPU time of ``repeat`` calls after one warm-up, seconds.

    On a shared machine the wall time includes the waits for a core; the CPU
    time (single-threaded here) does not.
    """
    fn()
    ts, cs = [], []
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    return float(np.median(ts)), float(np.median(cs))


def frames():
    if KITTI.is_dir():
        a, b = (cv2.imread(str(KITTI / "image_0" / f"{i:06d}.png"), cv2.IMREAD_GRAYSCALE) for i in (50, 51))
        src = "KITTI 00 frames 50-51"
    else:
        from skimage import data

        a = cv2.resize(data.camera(), (W, H), interpolation=cv2.INTER_AREA)
        f = 0.714 * W
        K = np.array([[f, 0, W / 2], [0, f, H / 2], [0, 0, 1]])
        R, _ = cv2.Rodrigues(np.array([0.0, np.radians(1.0), 0.0]))
        S = np.array([[1.03, 0, -0.03 * W / 2], [0, 1.03, -0.03 * H / 2], [0, 0, 1]])
        b = cv2.warpPerspective(a, K @ R.T @ np.linalg.inv(K) @ S, (W, H), borderMode=cv2.BORDER_REFLECT)
        src = "skimage camera, expansion + 1 deg yaw"
    a, b = (cv2.resize(x, (W, H), interpolation=cv2.INTER_AREA) for x in (a, b))
    return a, b, src


def main() -> int:
    cv2.setNumThreads(ARGS.threads)
    a, b, src = frames()
    fb, dis = get_flow("farneback"), get_flow("dis", preset="fast")
    flow = dis(a, b)
    fld = dominant_orientation(flow, block=8, noise_threshold=0.05)
    lsq = get_method("lsq")
    whole = make_windows(fld, None)
    focal = 0.58 * W if KITTI.is_dir() else 0.714 * W
    r = ARGS.repeat
    t_ego = median_time(lambda: estimate_egomotion(flow, focal), r)
    t_ego_field = median_time(lambda: estimate_egomotion(fld, focal), r)
    t_fb = median_time(lambda: fb(a, b), max(5, r // 3))
    t_dis = median_time(lambda: dis(a, b), r)
    t_lsq = median_time(lambda: lsq(make_windows(fld, None)), r)
    ego = estimate_egomotion(flow, focal)
    print(f"input: {src}, {W}x{H}, threads={ARGS.threads}")
    print(f"estimate: foe=({ego.foe[0]:.1f}, {ego.foe[1]:.1f}) yaw={np.degrees(ego.yaw_rate):.3f} deg/frame "
          f"cells={ego.cells} ({len(whole.weights[0])} in the whole-frame window)")
    print(f"{'stage':42s} {'wall ms':>8s} {'CPU ms':>8s} {'x farneback (CPU)':>18s}")
    for name, (t, c) in [("egomotion from dense flow (block 8)", t_ego), ("egomotion from the 40x30 field", t_ego_field),
                         ("baseline: farneback flow 320x240", t_fb), ("baseline: dis fast flow 320x240", t_dis),
                         ("baseline: whole-frame lsq fit", t_lsq)]:
        print(f"{name:42s} {1000 * t:8.2f} {1000 * c:8.2f} {c / t_fb[1]:18.3f}")
    ok = 1000 * t_ego[1] <= TARGET_MS
    print(f"target <= {TARGET_MS:g} ms per frame on top of the flow: {'met' if ok else 'NOT met'} "
          f"({1000 * t_ego[1]:.2f} ms CPU, {1000 * t_ego[0]:.2f} ms wall; {t_ego[1] / t_fb[1]:.2f} x the Farneback "
          "flow measured in this run)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
