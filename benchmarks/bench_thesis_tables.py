"""Benchmark of the thesis's fits against ``lsq``: Tables 4.1-4.2, timing, accuracy grid.

Writes ``docs/results/fits.md`` (and prints it)::

    python benchmarks/bench_thesis_tables.py            # full run, a few minutes
    python benchmarks/bench_thesis_tables.py --quick    # fewer fields per grid cell

(a) Tables 4.1-4.2 of the thesis: the saddle ``A = [[0, 1], [1, 0]]`` with its
    critical point at (-30, -30) from the window origin, windows 4x4, 8x8, 16x16
    (positions 0..N-1): type and time per window of every method, beside the
    thesis's figures.
(b) Timing on a field of 100 windows of 16x16 (mixed types, 5 % noise), and the
    batched CMA-ES against one ``cma`` (pycma) run per window on 10 of them, with
    the objectives reached.
(c) Accuracy grid: six types x critical point inside / edge / 3N outside x noise
    0, 5, 10, 20 % x N in {4, 8, 10, 16}: type accuracy and critical-point error per
    method, ``lsq`` as reference.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from flowportrait.classify import classify
from flowportrait.fits._data import WindowData
from flowportrait.fits._objective import area_sum, prepare
from flowportrait.fits.interface import get_method
from flowportrait.synthetic.fields import affine_field, random_portrait_field

KINDS = ("node", "saddle", "star_node", "improper_node", "center", "spiral")
METHODS = ("lsq", "linear", "lm", "cmaes")
THESIS = {  # Tables 4.1 (LM) and 4.2 (CMA-ES)
    "lm": {4: ("node", 4.7), 8: ("node", 53.0), 16: ("star", 228.0)},
    "cmaes": {4: ("saddle", 4.2), 8: ("saddle", 9.7), 16: ("saddle", 34.0)},
}


def grid(N):
    return np.stack(np.meshgrid(np.arange(N, dtype=float), np.arange(N, dtype=float)), -1).reshape(-1, 2)


def windows(flows):
    v = np.stack([np.asarray(f, float).reshape(-1, 2) for f in flows])
    N = int(round(np.sqrt(v.shape[1])))
    return WindowData.from_points(np.broadcast_to(grid(N), v.shape).copy(), v)


def timed(fn, *a, repeat=3, **k):
    best, out = np.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn(*a, **k)
        best = min(best, time.perf_counter() - t)
    return out, best


def variants():
    return [
        ("lsq", "lsq", {}),
        ("linear", "linear", {}),
        ("linear (refine=0: thesis as is)", "linear", {"refine": 0}),
        ("lm", "lm", {}),
        ("lm (x0=random, 1 start)", "lm", {"x0": "random", "starts": 1}),
        ("cmaes", "cmaes", {}),
        ("cmaes (x0=random: CMA-ES alone)", "cmaes", {"x0": "random"}),
    ]


def tables_41_42(lines):
    A = np.array([[0.0, 1.0], [1.0, 0.0]])
    b = -A @ np.array([-30.0, -30.0])
    lines += [
        "## (a) Tables 4.1-4.2: saddle A = [[0, 1], [1, 0]], critical point (-30, -30)",
        "",
        "One window per run (the time is the whole call for that window, best of 3).",
        "",
        "| method | N | type | critical point | time / window | thesis type | thesis time |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, name, opts in variants():
        for N in (4, 8, 16):
            d = windows([affine_field(A, b, (N, N))])
            res, t = timed(get_method(name), d, rng=0, **opts)
            typ = classify(res).names[0]
            cp = res.critical_point[0]
            th = THESIS.get(name, {}).get(N) if label == name else None
            lines.append(
                f"| {label} | {N}x{N} | {typ} | ({cp[0]:.2f}, {cp[1]:.2f}) | {t * 1e3:.2f} ms | "
                f"{th[0] if th else ''} | {f'{th[1]:g} s' if th else ''} |"
            )
    lines.append("")


def field_100(rng, N=16, n=100, noise=0.05):
    kinds = [KINDS[i % len(KINDS)] for i in range(n)]
    fields = [random_portrait_field(k, rng, size=N, critical_point="inside", noise=noise) for k in kinds]
    return windows([f.flow for f in fields]), fields


def timing(lines, rng):
    d, fields = field_100(rng)
    lines += [
        "## (b) Timing: one field of 100 windows of 16x16 (mixed types, 5 % noise)",
        "",
        "| method | total | per window | vs lsq | types right |",
        "|---|---|---|---|---|",
    ]
    truth = [f.kind for f in fields]
    t_lsq = None
    for label, name, opts in variants():
        rep = 3 if name in ("lsq", "linear") else 1
        res, t = timed(get_method(name), d, rng=0, repeat=rep, **opts)
        if name == "lsq":
            t_lsq = t
        acc = np.mean([a == b for a, b in zip(classify(res).names, truth)])
        lines.append(f"| {label} | {t * 1e3:.1f} ms | {t / d.n_windows * 1e3:.3f} ms | {t / t_lsq:.0f}x | {acc:.0%} |")
    lines.append("")
    # batched CMA-ES vs one pycma run per window
    try:
        import cma
    except ImportError:  # pragma: no cover
        lines += ["(pycma not installed: batched-vs-cma comparison skipped)", ""]
        return
    sub = d.subset(np.arange(10))
    prep = prepare(sub)
    res, t_b = timed(get_method("cmaes"), sub, rng=0, repeat=1)
    ours = res.extras["objective"]
    t0 = time.perf_counter()
    ref = np.zeros(10)
    for i in range(10):
        pn, th, w = prep.pn[i : i + 1], prep.theta[i : i + 1], prep.w[i : i + 1]
        sw = w.sum()

        def f(x, pn=pn, th=th, w=w, sw=sw):
            x = np.asarray(x, float)
            return float(area_sum(x[None, None], pn, th, w)[0, 0] + 0.5 * sw * (np.linalg.norm(x) - 1) ** 2)

        x0 = np.random.default_rng(i).standard_normal(6)
        es = cma.CMAEvolutionStrategy(x0 / np.linalg.norm(x0), 0.3, {"seed": i + 1, "verbose": -9, "tolfun": 1e-9, "tolx": 1e-9})
        es.optimize(f)
        ref[i] = area_sum(np.asarray(es.result.xbest)[None, None], pn, th, w)[0, 0]
    t_c = time.perf_counter() - t0
    res100, t100 = timed(get_method("cmaes"), d, rng=0, repeat=1)
    lines += [
        "### Batched CMA-ES vs one pycma run per window (first 10 windows)",
        "",
        "Same objective (area sum S + 0.5 sum(w) (||p|| - 1)^2, unit-norm scale), same windows, same process.",
        "",
        "| | time / window | mean S | windows with S <= pycma S + 1e-6 sum(w) |",
        "|---|---|---|---|",
        f"| pycma {cma.__version__}, one run per window | {t_c / 10 * 1e3:.1f} ms | {ref.mean():.6f} | |",
        f"| batched cmaes, 10 windows in one run (2 restarts) | {t_b / 10 * 1e3:.1f} ms | {ours.mean():.6f} | "
        f"{int(np.sum(ours <= ref + 1e-6 * prep.w.sum(1)))}/10 |",
        f"| batched cmaes, all 100 windows in one run | {t100 / 100 * 1e3:.1f} ms | | |",
        "",
        f"Speed-up per window: {t_c / t_b:.1f}x (10-window batch), {t_c / 10 / (t100 / 100):.1f}x (100-window batch).",
        "",
    ]


def accuracy_grid(lines, rng, reps):
    Ns = (4, 8, 10, 16)
    cps = ("inside", "edge", "outside")
    noises = (0.0, 0.05, 0.10, 0.20)
    meths = [v for v in variants() if v[0] in ("lsq", "linear", "lm", "cmaes")]
    acc = {}
    err = {}
    tsum = {m[0]: 0.0 for m in meths}
    nwin = 0
    for N in Ns:
        for cp in cps:
            for nz in noises:
                fields = [random_portrait_field(k, rng, size=N, critical_point=cp, noise=nz) for k in KINDS for _ in range(reps)]
                d = windows([f.flow for f in fields])
                truth = np.array([f.kind for f in fields])
                p0 = np.array([f.critical_point for f in fields])
                nwin += d.n_windows
                for label, name, opts in meths:
                    t = time.perf_counter()
                    res = get_method(name)(d, rng=0, **opts)
                    tsum[label] += time.perf_counter() - t
                    names = np.array(classify(res).names)
                    acc[label, N, cp, nz] = np.mean(names == truth)
                    e = np.linalg.norm(res.critical_point - p0, axis=1)
                    err[label, N, cp, nz] = np.nanmedian(e) if np.isfinite(e).any() else np.nan
    lines += [
        f"## (c) Accuracy grid ({reps} fields per type and cell, {len(KINDS) * reps} per cell)",
        "",
        "Type accuracy (all six types pooled) and median critical-point error in px"
        " (NaN: no critical point reported, e.g. all classified uniform). Noise: Gaussian, sigma = noise x mean |v|"
        " per component. A cell marked **<** is more than 5 points below `lsq`.",
        "",
    ]
    for cp in cps:
        lines += [f"### critical point {cp}" + (" (3N from the window centre)" if cp == "outside" else ""), ""]
        head = "| method | N | " + " | ".join(f"{int(nz * 100)} %" for nz in noises) + " |"
        lines += [head, "|---|---|" + "---|" * len(noises)]
        for label, _, _ in meths:
            for N in Ns:
                cells = []
                for nz in noises:
                    a = acc[label, N, cp, nz]
                    worse = label != "lsq" and a < acc["lsq", N, cp, nz] - 0.05
                    cells.append(f"{'**<** ' if worse else ''}{a:.0%} / {err[label, N, cp, nz]:.2f}")
                lines.append(f"| {label} | {N} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["Fit time over the whole grid (per window):", ""]
    for label, _, _ in meths:
        lines.append(f"- {label}: {tsum[label] / nwin * 1e3:.3f} ms")
    lines.append("")
    # plain summary of where the thesis methods lose
    lines += ["### Where the thesis methods lose to lsq", ""]
    for label, _, _ in meths[1:]:
        losses = [(N, cp, nz) for N in Ns for cp in cps for nz in noises if acc[label, N, cp, nz] < acc["lsq", N, cp, nz] - 0.05]
        tot = len(Ns) * len(cps) * len(noises)
        lines.append(f"- **{label}** is more than 5 points below lsq in {len(losses)}/{tot} cells" + (
            ": " + ", ".join(f"N={N} {cp} {int(nz * 100)}%" for N, cp, nz in losses) if losses else "."))
    low = {
        label: np.mean([acc[label, N, cp, nz] for N in Ns for cp in ("inside", "edge") for nz in (0.0, 0.05)])
        for label, _, _ in meths
    }
    lines += ["", "Type accuracy at noise <= 5 %, critical point inside or at the edge (target >= 95 % for linear and cmaes): "
              + ", ".join(f"{k} {v:.1%}" for k, v in low.items()), ""]
    inside_err = {label: np.nanmax([err[label, N, "inside", nz] for N in Ns for nz in (0.0, 0.05)]) for label, _, _ in meths}
    lines += ["Largest median critical-point error, inside, noise <= 5 % (target <= 1 px): "
              + ", ".join(f"{k} {v:.2f} px" for k, v in inside_err.items()), ""]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="5 fields per type and grid cell instead of 20")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs" / "results" / "fits.md"))
    args = ap.parse_args(argv)
    rng = np.random.default_rng(2024)
    reps = 5 if args.quick else 20
    t0 = time.perf_counter()
    lines = [
        "# The thesis's fits against lsq (generated)",
        "",
        f"Generated by `python benchmarks/bench_thesis_tables.py{' --quick' if args.quick else ''}` on "
        f"{platform.node() or 'unknown host'} ({platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"Python {platform.python_version()}, numpy {np.__version__}). Do not edit by hand.",
        "",
        "Orientation-only methods (`linear`, `lm`, `cmaes`) know `A, b` up to a non-zero factor of either sign:"
        " their stability and rotation are null and only the type is compared. `lm` and `cmaes` start from the"
        " algebraic solution of the orientation condition plus random starts (`x0`); `lm (x0=random, 1 start)`"
        " is the plain baseline of Table 4.1. `cmaes` evaluates its start first and stops there when it already"
        " fits exactly (the noise-free Tables case), so `cmaes (x0=random)`, two runs from random unit vectors,"
        " is the thesis's CMA-ES alone. `linear (refine=0)` is the thesis's linear algorithm with no"
        " refinement of the critical point.",
        "",
    ]
    tables_41_42(lines)
    timing(lines, rng)
    accuracy_grid(lines, rng, reps)
    lines.append(f"Total benchmark time: {time.perf_counter() - t0:.0f} s.")
    text = "\n".join(lines) + "\n"
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    sys.stdout.write(text)


if __name__ == "__main__":
    main()
