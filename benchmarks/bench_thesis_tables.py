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
(d) Per type and critical-point distance (N in {10, 16}, noise <= 5 %): the share
    of windows right, ``undetermined`` and wrong, every method.
(e) Real textures (scikit-image) warped by known linear motions
    (:mod:`flowportrait.synthetic.warps`), flow by OpenCV Farneback and DIS, one
    64 x 64 px window per image: right / undetermined / wrong per type and
    critical-point distance, every method.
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
        " per component. A cell marked **<** is more than 5 points below `lsq`. The type scored is the best guess"
        " (`Portraits.names`), also where it is `undetermined`; section (d) counts those apart.",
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


def _tally(labels, truth):
    labels, truth = np.asarray(labels), np.asarray(truth)
    right = labels == truth
    und = labels == "undetermined"
    return right, und, ~right & ~und


def _rows(lines, counts, meths, dists):
    """Table rows: method x distance, per type right/undetermined/wrong, and the pooled share."""
    head = "| method | critical point | " + " | ".join(k.replace("_", " ") for k in KINDS) + " | all: right / und. / wrong |"
    lines += [head, "|---|---|" + "---|" * (len(KINDS) + 1)]
    for label in meths:
        for cp in dists:
            cells = []
            R = U = W = n = 0
            for k in KINDS:
                r, u, w = counts[label, cp, k]
                cells.append(f"{r}/{u}/{w}")
                R, U, W, n = R + r, U + u, W + w, n + r + u + w
            lines.append(f"| {label} | {cp} | " + " | ".join(cells) + f" | {R / n:.1%} / {U / n:.1%} / {W / n:.1%} |")
    lines.append("")


NOISES_D = (0.0, 0.01, 0.02, 0.05)


def _bound(fields, d):
    """Windows that an unbiased efficient orientation estimator could type at one standard error.

    The rule of :func:`flowportrait.classify.classify_matrices` with its
    ``undetermined`` check, applied at the *true* ``A`` with the Cramer-Rao
    covariance of the orientation model (:func:`flowportrait.fits._objective.orientation_crb`).
    Noise-free windows have a zero bound covariance (all typeable).
    """
    from flowportrait.classify.portrait import classify_matrices
    from flowportrait.fits._objective import orientation_crb

    A = np.stack([f.A for f in fields])
    b = np.stack([f.b for f in fields])
    sig = np.array([f.noise_sigma for f in fields])
    cov = np.where((sig > 0)[:, None, None], orientation_crb(d, A, b, np.where(sig > 0, sig, 1.0)), 0.0)
    pt = classify_matrices(A, b, cov=cov, signed=False, undetermined=True)
    return pt.determined & (np.array(pt.names) == np.array([f.kind for f in fields]))


def per_type(lines, rng, reps):
    meths = [v for v in variants() if v[0] in METHODS]
    dists = ("inside", "edge", "outside")
    counts, by_noise = {}, {}
    for cp in dists:
        for N in (10, 16):
            for nz in NOISES_D:
                fields = [random_portrait_field(k, rng, size=N, critical_point=cp, noise=nz) for k in KINDS for _ in range(reps)]
                d = windows([f.flow for f in fields])
                truth = np.array([f.kind for f in fields])
                bnd = _bound(fields, d)
                for label, name, opts in meths + [("bound", None, None)]:
                    if name is None:
                        r, u, w = bnd, ~bnd, np.zeros_like(bnd)
                    else:
                        res = get_method(name)(d, rng=0, **opts)
                        # as `flowportrait fit` classifies: every method checked, with the windows' geometry
                        r, u, w = _tally(classify(res, undetermined=True, windows=d).labels, truth)
                    c = by_noise.setdefault((label, cp, nz), [0, 0, 0])
                    c[0], c[1], c[2] = c[0] + int(r.sum()), c[1] + int(u.sum()), c[2] + int(w.sum())
                    for k in KINDS:
                        sel = truth == k
                        c = counts.setdefault((label, cp, k), [0, 0, 0])
                        c[0] += int(r[sel].sum())
                        c[1] += int(u[sel].sum())
                        c[2] += int(w[sel].sum())
    nz_txt = ", ".join(f"{int(z * 100)}" for z in NOISES_D)
    lines += [
        f"## (d) Per type and critical-point distance, analytic fields (N = 10 and 16, noise {nz_txt} %, {reps} per type and cell)",
        "",
        "Noise as the generator makes it (`random_portrait_field(..., noise=x)`): i.i.d. Gaussian on each component"
        " with `sigma = x * mean_cells |v|`, one sigma for the whole window (not relative to each vector). The"
        " critical point `outside` is at `3 N` cells from the window centre in a random direction. Each cell:"
        f" windows right / `undetermined` / wrong (of {len(NOISES_D) * 2 * reps}). `undetermined` (every method, classified"
        " as `flowportrait fit` does): moving `A` by one standard error changes the type, or a `uniform` verdict"
        " lacked power (see *Undetermined* and *Uniform* above). **bound**: the"
        " windows that an unbiased efficient orientation estimator could type at one standard error, i.e. the same"
        " rule and check applied at the *true* `A` with the Cramer-Rao covariance of the orientation model"
        " (see *The bound* above); its remainder is counted as undetermined.",
        "",
    ]
    _rows(lines, counts, [m[0] for m in meths] + ["bound"], dists)
    lines += ["### Pooled over the six types, per noise level: right / undetermined / wrong", "",
              "| method | critical point | " + " | ".join(f"{int(z * 100)} %" for z in NOISES_D) + " |",
              "|---|---|" + "---|" * len(NOISES_D)]
    for label in [m[0] for m in meths] + ["bound"]:
        for cp in dists:
            cells = []
            for nz in NOISES_D:
                r, u, w = by_noise[label, cp, nz]
                n = max(r + u + w, 1)
                cells.append(f"{r / n:.0%} / {u / n:.0%} / {w / n:.0%}")
            lines.append(f"| {label} | {cp} | " + " | ".join(cells) + " |")
    lines.append("")
    return counts


def real_textures(lines, reps, seed=2025, reps_dis=6, reps_lm=6):
    from flowportrait.flow import get_method as flow_method
    from flowportrait.pipeline import fit_field
    from flowportrait.synthetic.warps import TEXTURES, random_warp

    rng = np.random.default_rng(seed)
    dists = ("inside", "edge", "outside")
    cases = {cp: [random_warp(k, rng, size=64, critical_point=cp) for k in KINDS for _ in range(reps)] for cp in dists}
    rep_of = np.tile(np.arange(reps), len(KINDS))
    meths = list(METHODS)
    lines += [
        f"## (e) Real textures warped by known linear motions ({reps} per type and distance through Farneback;"
        f" {reps_dis} through DIS; `lm`, one scipy run per window, on the first {reps_lm} of each)",
        "",
        f"Textures: {', '.join(TEXTURES)} (scikit-image), a random crop of 192 px reduced to 64 x 64 px; the second"
        " frame is the first moved by `v = A p + b` through `cv2.remap` with the exact inverse map, the largest"
        " displacement 2 px. The flow of the pair is estimated, and the whole 64 x 64 field is one window"
        " (`flowportrait fit FIELD --method M`). Each cell: right / `undetermined` / wrong.",
        "",
    ]
    summary = {}
    for flow_name, nrep in (("farneback", reps), ("dis", min(reps_dis, reps))):
        fm = flow_method(flow_name)
        sub = {cp: [c for c, r in zip(cases[cp], rep_of) if r < nrep] for cp in dists}
        flows = {cp: [fm(c.frames[0], c.frames[1]) for c in sub[cp]] for cp in dists}
        epe = {cp: float(np.median([np.median(np.linalg.norm(f - c.flow, axis=-1)) for f, c in zip(flows[cp], sub[cp])]))
               for cp in dists}
        counts = {}
        tsum = {m: [0.0, 0] for m in meths}
        for m in meths:
            keep = np.tile(np.arange(nrep), len(KINDS)) < (min(reps_lm, nrep) if m == "lm" else nrep)
            for cp in dists:
                fl = [f for f, k in zip(flows[cp], keep) if k]
                t = time.perf_counter()
                labels = [fit_field(f, method=m, rng=0).portraits.labels[0] for f in fl]
                tsum[m][0] += time.perf_counter() - t
                tsum[m][1] += len(fl)
                truth = np.array([c.kind for c, k in zip(sub[cp], keep) if k])
                r, u, w = _tally(labels, truth)
                for k in KINDS:
                    sel = truth == k
                    counts[m, cp, k] = [int(r[sel].sum()), int(u[sel].sum()), int(w[sel].sum())]
        lines += [f"### flow: {flow_name}, {nrep} per type and distance (median endpoint error: "
                  + ", ".join(f"{cp} {epe[cp]:.2f} px" for cp in dists) + ")", ""]
        _rows(lines, counts, meths, dists)
        lines += ["Time per 64 x 64 window: " + ", ".join(f"{m} {t / max(k, 1) * 1e3:.1f} ms" for m, (t, k) in tsum.items()), ""]
        summary[flow_name] = counts
    return summary


def targets(lines, analytic, real):
    def share(counts, label, dists, kinds=KINDS):
        r = u = w = 0
        for cp in dists:
            for k in kinds:
                a = counts[label, cp, k]
                r, u, w = r + a[0], u + a[1], w + a[2]
        n = max(r + u + w, 1)
        return r / n, u / n, w / n

    lines += ["## Targets", ""]
    fb = real["farneback"]
    for m in METHODS:
        r, u, w = share(fb, m, ("inside",))
        rs, _, _ = share(fb, m, ("inside",), ("star_node",))
        ri, _, _ = share(fb, m, ("inside",), ("improper_node",))
        ok = r >= 0.95 and rs >= 0.9 and ri >= 0.9
        lines.append(f"- real-texture warps, Farneback, critical point inside, {m}: {r:.1%} right (target >= 95 %),"
                     f" star node {rs:.0%}, improper node {ri:.0%} (>= 90 % each): {'met' if ok else 'NOT met'}")
    for flow_name in ("farneback", "dis"):
        for cp in ("edge", "outside"):
            for m in METHODS:
                r, u, w = share(real[flow_name], m, (cp,))
                lines.append(f"- real-texture warps, {flow_name.capitalize() if flow_name == 'farneback' else flow_name.upper()},"
                             f" critical point {cp}, {m}: {r:.1%} right, {u:.1%} undetermined, {w:.1%} wrong"
                             f" (wrong well below undetermined, aim <= 5 %): {'met' if w <= 0.05 and (w < u or w == 0) else 'NOT met'}")
    rb, ub, _ = share(analytic, "bound", ("outside",))
    for m in ("linear", "lm", "cmaes"):
        r, u, w = share(analytic, m, ("outside",))
        lines.append(f"- analytic, critical point 3N outside, noise <= 5 %, {m}: {r:.1%} right, {u:.1%} undetermined,"
                     f" {w:.1%} wrong (target >= 90 % right, the rest undetermined): {'met' if r >= 0.9 and w == 0 else 'NOT met'}"
                     f"; wrong rarer than undetermined: {'yes' if w < u else 'no'}; the bound: {rb:.1%} typeable"
                     f" ({'90 % right is out of reach of any unbiased orientation estimator' if rb < 0.9 else 'reachable'})")
    r, u, w = share(analytic, "lsq", ("inside", "edge", "outside"))
    lines.append(f"- analytic, lsq (inside, edge, outside; noise <= 5 %): {r:.1%} right (target >= 99.5 %): {'met' if r >= 0.995 else 'NOT met'}")
    lines.append("")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="5 fields per type and grid cell instead of 20")
    ap.add_argument("--only-new", action="store_true", help="sections (d), (e) and the targets only")
    ap.add_argument("--sections", default="abcde",
                    help="the sections to run, e.g. 'de' (default all; the targets need d and e); (d) and (e)"
                         " have their own seeds, so run alone they give the figures of the full run")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs" / "results" / "fits.md"))
    args = ap.parse_args(argv)
    rng = np.random.default_rng(2024)
    reps = 5 if args.quick else 20
    sections = set("de" if args.only_new else args.sections)
    if not sections or not sections <= set("abcde"):
        ap.error(f"--sections: letters of 'abcde', got {args.sections!r}")
    t0 = time.perf_counter()
    lines = [
        "# The thesis's fits against lsq (generated)",
        "",
        f"Generated by `python benchmarks/bench_thesis_tables.py{' --quick' if args.quick else ''}"
        f"{'' if sections == set('abcde') else ' --sections ' + ''.join(sorted(sections))}` on "
        f"{platform.node() or 'unknown host'} ({platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"Python {platform.python_version()}, numpy {np.__version__}; load average {os.getloadavg()[0]:.0f} at the start:"
        " times on a loaded machine are inflated, compare the ratios). Do not edit by hand.",
        "",
        "Orientation-only methods (`linear`, `lm`, `cmaes`) know `A, b` up to a non-zero factor of either sign:"
        " their stability and rotation are null and only the type is compared. `lm` and `cmaes` start from the"
        " algebraic solution of the orientation condition plus random starts (`x0`); `lm (x0=random, 1 start)`"
        " is the plain baseline of Table 4.1. `cmaes` evaluates its start first and stops there when it already"
        " fits exactly (the noise-free Tables case), so `cmaes (x0=random)`, two runs from random unit vectors,"
        " is the thesis's CMA-ES alone. `linear (refine=0)` is the thesis's linear algorithm with no"
        " refinement of the critical point.",
        "",
        "## How the classification is calibrated",
        "",
        "**Effective number of independent cells.** A window's fit `beta = (X^T X)^-1 X^T v` with cell errors of"
        " covariance `sigma^2 R` (`R` their correlation) has `Var(beta) = sigma^2 (X^T X)^-1 X^T R X (X^T X)^-1`,"
        " which for regressors that vary slowly against the correlation length (the affine `1, x, y`) is the"
        " independent-cell `sigma^2 (X^T X)^-1` times the variance inflation `f = sum_h rho(h)`, the sum of the"
        " error autocorrelation over all lags `h` (`rho(0) = 1`): the window holds `M_eff = M / f` independent"
        " cells. `f` is estimated per window from the fit's own residuals on its cell grid, in a few passes: the"
        " correlations at lags 1 and 2 along rows and columns (both components, rows and columns pooled), through"
        " which a stretched exponential `rho(r) = exp(-a r^kappa)` (`kappa` from the two lags, clipped to [1, 2]:"
        " exponential to Gaussian) is summed over rings of lag length `r <= min(R, C) / 2` with `2 pi r` lags"
        " each, `f = 1 + sum_r 2 pi r rho(r)`; `M_eff >= 7`. Independent noise gives `f ~ 1`, Gaussian-smoothed"
        " noise of width `s` gives `f ~ 4 pi s^2`. On Farneback flow of a 64 x 64 px window the mean squared"
        " z-score of the errors of `A` against the"
        " independent-cell standard errors is 80-130; the estimate is conservative, about 1.5-2 times that). Every"
        " significance test uses it:"
        " the covariance of `A` (star node: chi^2(3) on the traceless part; improper node: `D`; center: `tr A`)"
        " is multiplied by `f`, and the uniform-vs-affine F-test uses `F / f` against `F(4, 2 M_eff - 6)`. The"
        " orientation-only fits get the same from their orientation residuals `sin(theta - theta_pred)`, with the"
        " Gauss-Newton covariance `f sigma^2 (J^T W J)^+` of their unit-norm parameters (`J` the Jacobian of the"
        " residuals, the pseudo-inverse on the unit sphere's tangent space);"
        " their uniform test uses `F / f` against `F(4, 2 m / (f + 1) - 5)`: a residual variance from correlated cells has `m / sum_h rho(h)^2`"
        " degrees of freedom, and `sum_h rho^2 = 1 + (f - 1) / 2` for a Gaussian correlation (the fewest of the exponential-to-Gaussian family).",
        "",
        "**Orientation likelihood.** A flow vector `v` seen with isotropic errors of standard deviation `sigma`"
        " (what the generator adds, and roughly what a flow method makes) has an orientation error of standard"
        " deviation `sigma / |v|`: the cells where the field is slow, near the critical point, carry the noisiest"
        " orientations. With `sigma` profiled out the log-likelihood of the orientations is"
        " `-(m/2) log sum w (n_obs . v)^2 + sum w log |v|`, invariant to the arbitrary scale of `(A, b)`; it is"
        " maximised by re-weighted Gauss-Newton steps on `sum w rho sin^2(theta - theta_pred)` with"
        " `rho = |v_pred|^2 / G`, `G` the geometric mean of `|v_pred|^2` (with `G` geometric, `sum w log rho = 0`"
        " and the derivative of `rho` drops out of the estimating equation). `linear` ends with these steps (from"
        " its isocline solution and from the translation along the mean orientation), `lm` and `cmaes` from"
        " their own optimum and from their polished start (the algebraic solution or the translation), the"
        " lowest likelihood objective kept (`ml_polish`): the optimum of the area sum or of the unweighted"
        " `sum sin^2` can lie outside the likelihood's basin (two improper nodes of the real-texture warps"
        " below, typed uniform and undetermined from the `cmaes` optimum alone, 146 against 320 and 17.93 against"
        " 18.02 in `sum w rho sin^2`). The covariance `f sigma^2 (J^T W J)^+` and the uniform test use"
        " the same weights. The unweighted `sum sin^2` (and the thesis's area sum `sum |sin|`) weigh the noisy"
        " cells at the critical point like the others.",
        "",
        "**The bound.** For the orientations of `v = A p + b` with isotropic vector noise the derivative of"
        " `theta_i` in `beta = (a, b, c, d, e, f)` is `r_i / |v_i|`, `r_i = (n_x x, n_x y, n_y x, n_y y, n_x, n_y)`"
        " (`n` the unit normal of `v_i`), and its variance `sigma^2 / |v_i|^2`: the `|v_i|` cancel and the Fisher"
        " information is `I = sigma^-2 sum_i r_i r_i^T` (the normal matrix of the orientation condition at the true"
        " orientations), singular along `beta` (the scale). The Cramer-Rao bound is its pseudo-inverse on the"
        " complement of `beta` (`flowportrait.fits._objective.orientation_crb`). When the critical point is far, `n`"
        " turns little over the window and the component of `A` along the flow is known only through that turn"
        " (second order). The bound on typing: the classifier's rule and its `undetermined` check applied at the"
        " *true* `A` with that covariance; the windows still typed are those that an unbiased efficient estimator"
        " could type at one standard error. On far windows (N = 16, 5 % noise) the fits' own covariance is the"
        " bound (median trace ratio 1.0-1.07) and their errors lie within it (mean chi^2 1.7-4.2 of 4: the"
        " maximum-likelihood fit is slightly biased and less spread than the first-order bound; tested in"
        " `tests/test_orientation_bound.py`).",
        "",
        "**Undetermined.** Where the data cannot tell the type, `flowportrait fit` (every method), the orientation-only"
        " fits by default and any fit with `classify(result, undetermined=True)` say `undetermined` instead of a best guess: the rule is applied"
        " again at `A +- sqrt(l_k) e_k` along the four principal axes of the covariance of `A`; if any of the"
        " eight points gets another type, the window is `undetermined` (`Portraits.determined` false; the best"
        " guess stays in `Portraits.type`). The equality types (star node, improper node, center) are verdicts of"
        " tests at `z = 2` standard errors; at a point `r = 1` standard error away the test statistic has moved by"
        " up to `r`, so there their band is taken `z + r` wide. Without that, an equality was determined only when"
        " its estimate lay within `z - r = 1` standard error of it, 68 % of the true ones: this is why the"
        " orientation fits lost the improper nodes (and some star nodes) of real flow to `undetermined` while"
        " `lsq`, which the check was not applied to then, kept them. An equality accepted because the data"
        " cannot reject anything is no verdict: the window is also `undetermined` where the `z + r` acceptance"
        " region reaches the rule's next boundary (improper node: `(z + r) se_D >= p^2`, which accepts every node"
        " down to a degenerate one and every spiral up to a center; center: `(z + r) se_p >= 2 sqrt(q)`, every"
        " spiral; star node: `z + r` times the largest standard error of the traceless part reaching `|p| / 2`,"
        " every node). Far from the critical point the orientation fits know the row of `A` across the flow at"
        " first order but the row along it only at second order, and most noisy far windows are honestly"
        " undetermined; a vector fit (`lsq`) can type them.",
        "",
        "**Uniform.** `uniform` is the fit's model-selection verdict that the linear part is not significant"
        " (the F-test, with the effective cells). That is a verdict only where the test could have seen a linear"
        " part that matters: with `c` and `S` the centroid and position covariance of the window's cells, the"
        " linear parts `A'` within `z + r` standard errors of the estimate change the flow across the window by up"
        " to `sqrt(tr(A S A^T)) + (z + r) sqrt(lambda_max(K^1/2 Cov(A) K^1/2))` (rms over the cells, `K` the"
        " metric of `tr(A' S A'^T)`), and a uniform window is `undetermined` where that exceeds 10 %"
        " (`Tolerances.uniform`) of its mean flow `|A c + b|` (`classify(result, undetermined=True,"
        " windows=windows)`; `flowportrait fit` does this). A critical point at distance `R` changes the flow by"
        " about `L / R` across a window of rms extent `L` (0.10-0.18 for the `outside` warps below), and a flow"
        " method that smooths can hide it: on Farneback flow of far critical points 20 of the 23 wrong `lsq`"
        " types of a training set (seed 77, 120 warps) were such `uniform` verdicts, with the estimate's own"
        " linear part 7-14 % of the flow (shrunk by the flow method) and the F-test at `alpha = 1e-3` not"
        " rejecting it. Real translations through Farneback and DIS (60, seed 5) stay `uniform` (80 % and 73 %),"
        " the rest `undetermined`.",
        "",
        "**The flow method's errors.** Measured on real-texture warps of a training set (seed 77, 20 per type and"
        " distance, Farneback and DIS) and checked on the benchmark's set below (seed 2025): after the flow"
        " method's overall shrinkage of the motion (a factor 0.84-0.99, which no type depends on), the smooth"
        " error components of degree 1, 2 and 3 (orthonormal polynomials over the 64 x 64 window) are each 2-5 %"
        " of the rms flow, about the same at every critical-point distance: an error *relative to the flow*, so"
        " relative to `A` it grows with the distance (`|dA| / (|A| L)` 0.03 inside, 0.11-0.26 outside). The"
        " degree-1 part moves `A` and never shows in the residuals. `lsq`'s covariance with the effective cells"
        " already covers it at the median (errors of `A` after the shrinkage: median chi^2 0.9-1.8 inside and at"
        " the edge, 3.4-3.6 outside, of 3). Adding a floor of that size to the covariance (isotropic `(eps rms|v|"
        " / L)^2` for `eps` = 0.01-0.08, or the smooth degree <= 2 error fields propagated through each fit's"
        " own linearisation with their size measured from the degree-3 residual components) turned right types"
        " into `undetermined` (lsq far from 64 % right to 37 % at `eps = 0.02`) without making the wrong ones"
        " rarer, so no floor is applied: the wrong types that remain are confidently wrong, not under-covered."
        " For the orientation-only fits the far windows' errors are heavier-tailed (median chi^2 5.5-6.1, and"
        " the wrong ones at 100-2000, with the orientation likelihood objective at the wrong estimate 1.3-20 times lower than"
        " at the truth): their information along the flow is the second-order turning of the orientations, which"
        " the smooth errors of a real flow method imitate.",
        "",
        "**The vector bound.** The orientations are a function of the vectors, so no estimate from the orientations"
        " alone is more precise than the best one from the vectors (the data-processing inequality for the Fisher"
        " information). Where the window's cells carry vectors (a field from a flow method) `classify(result,"
        " windows=windows)` (and so `flowportrait fit`) fits `lsq` to the same windows and raises an"
        " orientation-only fit's covariance of `A` to it on the directions the type depends on:"
        " `Cov + (P Cov_lsq P / k^2 - P Cov P)_+` (`A_lsq ~ k A`, `P` the projection off `A`, the scale the"
        " orientation fits do not know; `_+` the positive part of the eigen-decomposition)"
        " (`flowportrait.classify.portrait.vector_bound`). With independent errors the orientation fit's"
        " covariance is already the larger (its Cramer-Rao bound is) and the analytic windows of (d) keep every"
        " type; on real flow `lsq`'s covariance, calibrated by the effective cells, is the larger where the"
        " orientation fits are overconfident, and on the far warps of the training set their wrong types went"
        " from 10-11 % to 3-5 % (linear and cmaes alike).",
        "",
    ]
    if "a" in sections:
        tables_41_42(lines)
    if "b" in sections:
        timing(lines, rng)
    if "c" in sections:
        accuracy_grid(lines, rng, reps)
    analytic = real = None
    if "d" in sections:
        analytic = per_type(lines, np.random.default_rng(2026), 3 if args.quick else 10)
    if "e" in sections:
        real = real_textures(lines, 6 if args.quick else 20, reps_dis=3 if args.quick else 6,
                             reps_lm=3 if args.quick else 20)
    if analytic is not None and real is not None:
        targets(lines, analytic, real)
    lines.append(f"Total benchmark time: {time.perf_counter() - t0:.0f} s.")
    text = "\n".join(lines) + "\n"
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    sys.stdout.write(text)


if __name__ == "__main__":
    main()
