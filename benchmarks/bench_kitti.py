"""``evaluate kitti`` on a KITTI odometry sequence: the targets, the baselines, and the sensitivity.

Runs :func:`flowportrait.evaluate.kitti.evaluate_kitti` (the ``vehicle``
preset, DIS flow, frames 620 px wide) and prints the figures of
``docs/results/kitti.md`` beside the issue's targets, every baseline measured
in the same run. With ``--sensitivity`` it reruns with other analysed widths,
flow backends and estimator settings (no baselines, no files) and prints one
line per variant.

    python benchmarks/bench_kitti.py [ROOT] [--sensitivity] [--out DIR]

ROOT defaults to ``../shared/data/kitti-odometry-00``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT_ROOT = REPO.parent / "shared" / "data" / "kitti-odometry-00"

TARGETS = [
    ("foe_median_px", "<=", 20.0, "FOE median error on straight frames (px at the original size; goal 10)"),
    ("foe_p90_px", "<=", 60.0, "FOE 90th percentile"),
    ("foe_coverage", ">=", 0.90, "straight frames with an FOE"),
    ("yaw_rate_rmse_deg", "<=", 0.20, "yaw rate RMSE (deg / frame)"),
    ("turn_auc", ">=", 0.98, "turn AUC of the score"),
]


def _parse():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", nargs="?", default=str(DEFAULT_ROOT))
    ap.add_argument("--out", default=None, help="write the run's files here")
    ap.add_argument("--sensitivity", action="store_true", help="also rerun with other settings")
    return ap.parse_args()


def _line(name, m, seconds):
    f = lambda v, s=".1f": "n/a" if v is None else format(v, s)  # noqa: E731
    return (f"{name:34s} {f(m['foe_median_px']):>7s} {f(m['foe_p90_px']):>7s} {f(m['foe_coverage'], '.2f'):>5s} "
            f"{f(m['yaw_rate_rmse_deg'], '.3f'):>7s} {f(m['turn_auc'], '.3f'):>6s} {seconds:7.1f}")


def main() -> int:
    args = _parse()
    from flowportrait.detect.presets import get_preset
    from flowportrait.evaluate.kitti import evaluate_kitti, format_kitti

    t0 = time.perf_counter()
    res = evaluate_kitti(args.root, out_dir=args.out, plots=args.out is not None, overlay=args.out is not None)
    wall = time.perf_counter() - t0
    m = res.metrics
    print(format_kitti(m))
    base = m["baselines"]["median_horizontal_flow"]["turn_auc"]
    print()
    for key, op, target, what in TARGETS:
        v = m[key]
        ok = v is not None and (v <= target if op == "<=" else v >= target)
        print(f"{what:66s} {v if v is None else round(v, 3)!s:>8s} {op} {target:<5g} {'met' if ok else 'NOT met'}")
    ok = m["turn_auc"] is not None and base is not None and m["turn_auc"] >= base
    print(f"{'turn AUC at least the |median horizontal flow| baseline of this run':66s} "
          f"{m['turn_auc']!s:>8s} >= {base!s:<5s} {'met' if ok else 'NOT met'}")
    t = m["timings"]["ms_per_frame"]
    st = m["timings"]["detector_stages_ms_per_frame"]
    print(f"\nms per frame in this run ({m['analysed_size'][0]}x{m['analysed_size'][1]}): flow {t['flow']:.1f}, "
          f"detector {t['detector']:.1f} (field {st['field']:.1f}, fits + egomotion {st['fit']:.1f}, "
          f"score {st['score']:.1f}), baselines {t['baselines']:.1f}; wall {wall:.1f} s")
    if not args.sensitivity:
        return 0
    print(f"\n{'variant':34s} {'FOE med':>7s} {'p90':>7s} {'cov':>5s} {'yaw':>7s} {'AUC':>6s} {'s':>7s}")
    variants = [
        ("default (dis medium, 620 px)", {}),
        ("analysed 414 px wide", {"resize": (414, 125)}),
        ("analysed 1241 px wide (full)", {"resize": (1241, 376)}),
        ("dis fast", {"flow_params": {"preset": "fast"}}),
        ("farneback (classic parameters)", {"flow": "farneback"}),
        ("block 16", {"config": get_preset("vehicle", block=16)}),
        ("turn_rate 5 deg/s", {"config": get_preset("vehicle", turn_rate=5.0)}),
        ("break_fraction 0.3", {"config": get_preset("vehicle", break_fraction=0.3)}),
        ("focal assumed (70 deg FOV)", {"config": get_preset("vehicle", focal=0.714 * 620)}),
    ]
    for name, kw in variants:
        t0 = time.perf_counter()
        with_base = kw.get("flow") == "farneback"  # the baselines on the package's default flow, too
        r = evaluate_kitti(args.root, baselines=with_base, plots=False, overlay=False, **kw)
        print(_line(name, r.metrics, time.perf_counter() - t0), flush=True)
        if with_base:
            b = r.metrics["baselines"]
            print(f"{'  its raw lsq critical point':34s} {b['lsq_critical_point']['foe_median_px']:7.1f} "
                  f"{b['lsq_critical_point']['foe_p90_px']:7.1f}; |median dx| turn AUC "
                  f"{b['median_horizontal_flow']['turn_auc']:.3f}; essential-matrix yaw RMSE "
                  f"{b['essential_matrix']['yaw_rate_rmse_deg']:.3f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
