"""Time the core: phase-portrait classification and the batched ``lsq`` window fits.

Measures, in one process (single-threaded BLAS unless ``--threads`` says otherwise):

* ``classify_matrices`` on 1e6 random 2x2 systems, without and with a
  covariance (the significance tests), in microseconds per matrix;
* all-window ``lsq`` fits of a 240x320 flow reduced with ``B = 8`` (40x30
  cells) in ``N = 10`` windows at stride 1 (651 windows) and stride 10 (12
  windows, the thesis's layout), and of 1e4 windows of 16x16 cells;
* a plain per-window ``np.linalg.lstsq`` loop on a subset of the same windows
  (500 by default), and the ratio ``loop / lsq`` per window.

Targets (issue 2): lsq >= 50x faster than the loop, <= 2 us per 10x10 window.

    python benchmarks/bench_core.py [--repeat 5] [--subset 500] [--threads 1]

Runs in well under a minute on a slow core.
"""

from __future__ import annotations

import argparse
import os
import sys
import time


def _parse():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="timing repeats; the best is reported")
    ap.add_argument("--subset", type=int, default=500, help="windows in the np.linalg.lstsq loop")
    ap.add_argument("--matrices", type=int, default=1_000_000, help="matrices to classify")
    ap.add_argument("--threads", type=int, default=1, help="BLAS/OpenMP threads")
    return ap.parse_args()


ARGS = _parse() if __name__ == "__main__" else None
if ARGS is not None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(ARGS.threads)

import numpy as np  # noqa: E402

from flowportrait.classify import classify, classify_matrices  # noqa: E402
from flowportrait.field import dominant_orientation, make_windows  # noqa: E402
from flowportrait.fits import WindowData, get_method  # noqa: E402

LSQ_TARGET_RATIO = 50.0
LSQ_TARGET_US_10x10 = 2.0


def best_time(fn, repeat: int) -> float:
    """Best wall time of ``repeat`` calls, seconds."""
    fn()  # warm-up
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def lstsq_loop(data: WindowData, idx: np.ndarray):
    """The plain baseline: one weighted ``np.linalg.lstsq`` per window."""
    out = np.empty((len(idx), 3, 2))
    for k, i in enumerate(idx):
        p, v, w = data.positions[i], data.vectors[i], data.weights[i]
        sw = np.sqrt(w)[:, None]
        X = np.column_stack([p, np.ones(len(p))]) * sw
        out[k] = np.linalg.lstsq(X, v * sw, rcond=None)[0]
    return out


def thesis_field(rng) -> np.ndarray:
    """A 240x320 px flow: a few linear systems plus 5 % noise, float32."""
    ys, xs = np.mgrid[0:240, 0:320].astype(np.float64)
    A = np.array([[0.01, -0.03], [0.03, 0.01]])
    flow = np.stack([A[0, 0] * (xs - 160) + A[0, 1] * (ys - 120), A[1, 0] * (xs - 160) + A[1, 1] * (ys - 120)], -1)
    flow += 0.05 * np.abs(flow).mean() * rng.normal(size=flow.shape)
    return flow.astype(np.float32)


def random_windows(rng, n: int, size: int) -> WindowData:
    ys, xs = np.mgrid[0:size, 0:size].astype(np.float64)
    p = np.stack([xs.ravel(), ys.ravel()], -1)
    A = rng.normal(size=(n, 2, 2)) * 0.2
    b = rng.normal(size=(n, 2))
    v = np.einsum("nij,mj->nmi", A, p) + b[:, None, :] + 0.05 * rng.normal(size=(n, size * size, 2))
    return WindowData.from_points(np.broadcast_to(p, v.shape), v, np.ones(v.shape[:2]))


def bench_fit(name: str, data: WindowData, repeat: int, subset: int, rng, rows: list) -> None:
    lsq = get_method("lsq")
    n = data.n_windows
    t_fit = best_time(lambda: lsq(data), repeat)
    t_fit_cls = best_time(lambda: classify(lsq(data)), repeat)
    idx = rng.choice(n, size=min(subset, n), replace=False) if n > subset else np.arange(n)
    t_loop = best_time(lambda: lstsq_loop(data, idx), max(1, repeat // 2))
    # sanity: the two agree
    r = lsq(data.subset(idx))
    ref = lstsq_loop(data, idx)
    ok = r.ok
    err = np.abs(np.transpose(ref[:, :2], (0, 2, 1))[ok] - r.A[ok]).max() if ok.any() else np.nan
    us_fit = 1e6 * t_fit / n
    us_loop = 1e6 * t_loop / len(idx)
    rows.append((name, n, data.n_cells, us_fit, 1e6 * t_fit_cls / n, us_loop, us_loop / us_fit, err))


def main() -> int:
    args = ARGS
    rng = np.random.default_rng(0)
    print(f"numpy {np.__version__}, {args.threads} BLAS thread(s), best of {args.repeat}\n")

    # ------------------------------------------------------------------ classification
    n = args.matrices
    A = rng.normal(size=(n, 2, 2))
    b = rng.normal(size=(n, 2))
    cov = np.broadcast_to(np.eye(4) * 1e-4, (n, 4, 4))
    t_plain = best_time(lambda: classify_matrices(A, b), max(1, args.repeat // 2))
    t_cov = best_time(lambda: classify_matrices(A, b, cov=cov), max(1, args.repeat // 2))
    print("classification (classify_matrices)")
    print(f"  {'matrices':>10} {'us/matrix':>10} {'us/matrix (with cov)':>22}")
    print(f"  {n:>10d} {1e6 * t_plain / n:>10.3f} {1e6 * t_cov / n:>22.3f}\n")

    # ------------------------------------------------------------------ fits
    rows: list = []
    field = dominant_orientation(thesis_field(rng), block=8, noise_threshold=0.05)
    for stride in (1, 10):
        data = make_windows(field, 10, stride)
        t_win = best_time(lambda: make_windows(field, 10, stride), args.repeat)
        bench_fit(f"240x320 B=8 N=10 stride {stride}", data, args.repeat, args.subset, rng, rows)
        rows[-1] = rows[-1] + (1e6 * t_win / data.n_windows,)
    data16 = random_windows(rng, 10_000, 16)
    bench_fit("1e4 windows 16x16", data16, args.repeat, args.subset, rng, rows)
    rows[-1] = rows[-1] + (float("nan"),)

    flow = thesis_field(rng)
    t_or = best_time(lambda: dominant_orientation(flow, block=8, noise_threshold=0.05), args.repeat)

    print("lsq fits (us per window; 'windows (cut)' = make_windows; loop = np.linalg.lstsq per window on a subset;")
    print("          max|dA| = largest difference between lsq and the loop)")
    head = (f"  {'case':<28} {'windows':>7} {'cells':>5} {'lsq':>8} {'lsq+cls':>8} {'windows':>8} "
            f"{'loop':>8} {'ratio':>7} {'max|dA|':>9}")
    print(head)
    print(f"  {'':<28} {'':>7} {'':>5} {'':>8} {'':>8} {'(cut)':>8}")
    for name, nw, m, us_fit, us_fc, us_loop, ratio, err, us_win in rows:
        print(f"  {name:<28} {nw:>7d} {m:>5d} {us_fit:>8.2f} {us_fc:>8.2f} {us_win:>8.2f} "
              f"{us_loop:>8.1f} {ratio:>6.1f}x {err:>9.1e}")
    print(f"\n  dominant orientation field 240x320 -> 40x30 (B = 8): {1e3 * t_or:.2f} ms")

    print("\ntargets")
    met_all = True
    for name, nw, m, us_fit, us_fc, us_loop, ratio, err, us_win in rows:
        ok_ratio = ratio >= LSQ_TARGET_RATIO
        met_all &= ok_ratio
        line = f"  {name:<28} ratio {ratio:6.1f}x >= {LSQ_TARGET_RATIO:.0f}x: {'MET' if ok_ratio else 'NOT MET'}"
        if m == 100:
            ok_us = us_fit <= LSQ_TARGET_US_10x10
            met_all &= ok_us
            line += f";  {us_fit:.2f} us/window <= {LSQ_TARGET_US_10x10} us: {'MET' if ok_us else 'NOT MET'}"
        print(line)
    print(f"\nall targets {'met' if met_all else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
