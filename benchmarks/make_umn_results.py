"""Generate ``docs/results/umn.md``: flowportrait on UMN sequences 1-8 against published figures.

Usage::

    python benchmarks/make_umn_results.py [ROOT] [--out docs/results/umn.md] [--jobs 2] [--cache DIR]

``ROOT`` is the UMN folder (``clips.csv`` and the videos; default
``../shared/data/umn-unusual-crowd`` beside the repository, i.e.
``/work/shared/data/umn-unusual-crowd``). The flow is computed once per flow
backend into a fresh field cache (``--cache`` to reuse one; then the "full
evaluation" timing is a cache hit), every other configuration reads that cache.

What it measures:

1. ``flowportrait evaluate umn ROOT`` with the default preset and Farneback, cold
   (flow computed) and warm (from the cache), timed end to end as a user runs it;
2. both presets x flow backends (farneback, dis) x fit methods (lsq, irls,
   linear), micro/macro AUC with ``onset`` labels and, from the same scores,
   with ``burned`` labels; ``lm`` and ``cmaes`` with one prediction every 30
   frames (their per-window optimisation is too slow for every frame);
3. the plain baseline (mean flow magnitude per frame, the same masks);
4. the thesis preset's confusion matrices with K = 10, 20, 30 (fields
   averaged over K frames and one prediction every K frames, as in the thesis);
5. the sensitivity of micro AUC to each main parameter of the default preset,
   halved and doubled one at a time (ratios: square root and square);
6. the published UMN frame-level AUCs (``../shared/docs/ANCHORS.md``).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT_ROOT = REPO.parent / "shared" / "data" / "umn-unusual-crowd"
if not DEFAULT_ROOT.is_dir():
    DEFAULT_ROOT = Path("/work/shared/data/umn-unusual-crowd")
DEFAULT_OUT = REPO / "docs" / "results" / "umn.md"

FLOWS = ("farneback", "dis")
FITS = ("lsq", "irls", "linear")
SLOW_FITS = ("lm", "cmaes")
SLOW_EVERY = 30

# Published UMN frame-level AUCs (../shared/docs/ANCHORS.md): (method, citation, AUC, status).
PUBLISHED = [
    ("pure optical flow (bag of words)", "Mehran et al., CVPR 2009", "0.84", "commonly cited"),
    ("social force", "Mehran et al., CVPR 2009", "0.96", "commonly cited"),
    ("chaotic invariants", "Wu et al., CVPR 2010", "0.99", "commonly cited"),
    ("sparse reconstruction (per scene)", "Cong et al., CVPR 2011", "0.995 / 0.975 / 0.964", "commonly cited"),
    ("discriminative framework", "Del Giorno et al., ECCV 2016", "0.91", "checked (leaderboard page)"),
    ("unmasking", "Ionescu et al., ICCV 2017", "0.951", "checked (leaderboard page)"),
    ("labeled affine flows", "Perez-Rua et al., Front. ICT 2017", "0.992", "checked"),
    ("ResNet-50 + random forest", "HAJJv2 paper", "0.9977", "checked (abstract)"),
]


def _sensitivity_grid(cfg):
    """(parameter, low, high, how) for the default preset's main parameters."""
    d = cfg.to_dict()
    grid = []
    for p in ("block", "window", "stride"):
        grid.append((p, max(1, d[p] // 2), d[p] * 2, "halved / doubled"))
    for p in ("noise_threshold", "smooth_s", "reference_s", "top_fraction", "divergence_z"):
        grid.append((p, d[p] / 2, d[p] * 2, "halved / doubled"))
    for p in ("magnitude_ratio", "activity_band"):
        grid.append((p, math.sqrt(d[p]), d[p] ** 2, "square root / square (a ratio)"))
    q = d["scene_quantile"]
    grid.append(("scene_quantile", q / 2, min(1.0, 2 * q) if 2 * q <= 1 else (q + 1) / 2,
                 "halved / halfway to 1 (a quantile)"))
    return grid


# ----------------------------------------------------------------------------- workers
def _summary(res, burned):
    rb = res.relabel(burned, "burned")
    m, mb = res.metrics, rb.metrics
    return {
        "micro": m["micro_auc"], "macro": m["macro_auc"], "eer": m["eer"], "pauc": m["partial_auc"],
        "alarm_rate": m["alarm_rate"], "detection_rate": m["detection_rate"],
        "micro_b": mb["micro_auc"], "macro_b": mb["macro_auc"],
        "base_micro": m["baseline"]["micro_auc"], "base_macro": m["baseline"]["macro_auc"],
        "base_micro_b": mb["baseline"]["micro_auc"], "base_macro_b": mb["baseline"]["macro_auc"],
        "per_seq": {r.name: (r.auc, rb_r.auc, r.baseline_auc, rb_r.baseline_auc, r.n_frames, r.n_positives,
                             rb_r.n_positives)
                    for r, rb_r in zip(res.sequences, rb.sequences)},
        "confusion": m["confusion"], "confusion_b": mb["confusion"],
        "seconds": res.timings["total_s"], "flow_frames": res.timings["flow_frames"],
        "stages": res.timings["stages_s"],
    }


def _task(job):
    """Run one configuration (in a worker process); returns (tag, summary)."""
    import cv2

    cv2.setNumThreads(1)
    from flowportrait.detect.presets import get_preset
    from flowportrait.evaluate import evaluate, load_umn

    tag, root, cache, preset, flow, overrides, extra = job
    cfg = get_preset(preset)
    res = evaluate("umn", root, config=cfg, flow=flow, overrides=overrides, cache_dir=cache, **extra)
    return tag, _summary(res, load_umn(root, labels="burned"))


def _cli_timed(root, out, cache, extra=()):
    cmd = ["flowportrait", "evaluate", "umn", str(root), "--out", str(out), "--cache", str(cache), "--quiet",
           *extra]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    return wall, json.loads((Path(out) / "metrics.json").read_text())


# ----------------------------------------------------------------------------- formatting
def f3(x):
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.3f}"


def pct(x):
    return "n/a" if x is None else f"{100 * x:.1f} %"


def _fmt_val(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _matrix_md(c):
    (tn, fp), (fn, tp) = c["matrix"]
    (ctn, cfp), (cfn, ctp) = c["counts"]
    return (f"| true normal | {f3(tn)} ({ctn}) | {f3(fp)} ({cfp}) |\n"
            f"| true abnormal | {f3(fn)} ({cfn}) | {f3(tp)} ({ctp}) |\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", nargs="?", default=str(DEFAULT_ROOT))
    ap.add_argument("--out", default=str(DEFAULT_OUT))
    ap.add_argument("--cache", default=None, help="field cache folder (default: a fresh temporary one)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes for the cached runs")
    ap.add_argument("--work", default=None, help="folder for the runs' outputs (default: temporary)")
    args = ap.parse_args(argv)

    from flowportrait import __version__
    from flowportrait.detect.presets import get_preset
    from flowportrait.evaluate import evaluate, load_umn

    root = Path(args.root).expanduser().resolve()
    if not (root / "clips.csv").is_file():
        sys.exit(f"error: {root} is not the UMN folder (no clips.csv)")
    t_all = time.perf_counter()
    tmp = tempfile.TemporaryDirectory(prefix="fp-umn-")
    work = Path(args.work) if args.work else Path(tmp.name) / "work"
    cache = Path(args.cache) if args.cache else Path(tmp.name) / "cache"
    work.mkdir(parents=True, exist_ok=True)
    burned = load_umn(root, labels="burned")
    seqs = load_umn(root)
    log = lambda s: print(f"[{time.perf_counter() - t_all:6.0f} s] {s}", file=sys.stderr, flush=True)  # noqa: E731

    # 1. the user's command, cold then warm
    log("default preset, farneback: cold run (flow computed)")
    cold_s, cold = _cli_timed(root, work / "cold", cache)
    log(f"  {cold_s:.1f} s; warm run (from the cache)")
    warm_s, warm = _cli_timed(root, work / "warm", cache)
    log(f"  {warm_s:.1f} s")
    assert warm["timings"]["flow_frames"] == 0

    results = {}
    # 2. flow passes that fill the cache: DIS (block 8), Farneback at blocks 4 and 16 (one flow pass)
    default = get_preset("default")
    grid = _sensitivity_grid(default)
    log("dis: cold run (flow computed)")
    tag, results[("default", "dis", "lsq")] = _task(("", str(root), str(cache), "default", "dis", {}, {}))
    dis_cold_s = results[("default", "dis", "lsq")]["seconds"]
    blocks = [g for g in grid if g[0] == "block"][0]
    log(f"farneback: flow pass for blocks {blocks[1]} and {blocks[2]}")
    _, results[("sens", "block", blocks[1])] = _task(
        ("", str(root), str(cache), "default", "farneback", {"block": blocks[1]}, {"cache_blocks": (blocks[2],)}))

    # 3. everything else from the cache
    jobs = []
    for preset in ("default", "thesis"):
        for flow in FLOWS:
            for fit in FITS:
                if (preset, flow, fit) not in results:
                    jobs.append(((preset, flow, fit), preset, flow, {"method": fit}))
    for fit in ("lsq", *SLOW_FITS):
        jobs.append((("default", "farneback", f"{fit}@{SLOW_EVERY}"), "default", "farneback",
                     {"method": fit, "predict_every": SLOW_EVERY}))
    for k in (10, 20):
        jobs.append((("thesisK", k), "thesis", "farneback", {"average": k, "predict_every": k}))
    for p, lo, hi, _ in grid:
        for v in (lo, hi):
            if ("sens", p, v) not in results:
                jobs.append((("sens", p, v), "default", "farneback", {p: v}))
    log(f"{len(jobs)} configurations from the cache, {args.jobs} worker(s)")
    payload = [(tag, str(root), str(cache), preset, flow, ov, {}) for tag, preset, flow, ov in jobs]
    if args.jobs > 1:
        with ProcessPoolExecutor(max_workers=args.jobs) as ex:
            for tag, summ in ex.map(_task, payload):
                results[tag] = summ
                log(f"  {tag}: micro {f3(summ['micro'])}, {summ['seconds']:.0f} s")
    else:
        for job in payload:
            tag, summ = _task(job)
            results[tag] = summ
            log(f"  {tag}: micro {f3(summ['micro'])}, {summ['seconds']:.0f} s")
    results[("thesisK", 30)] = results[("thesis", "farneback", "lsq")]
    main_r = results[("default", "farneback", "lsq")]
    gen_s = time.perf_counter() - t_all
    if args.work:  # the raw figures, for inspection
        (work / "results.json").write_text(json.dumps({repr(k): v for k, v in results.items()}, indent=1,
                                                      default=str))

    # ------------------------------------------------------------------ page
    n_frames = sum(s.n_frames for s in seqs)
    n_onset = sum(s.n_positives for s in seqs)
    n_burned = sum(s.n_positives for s in burned)
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True,
                                text=True).stdout.strip() or "unknown"
    except OSError:
        commit = "unknown"
    cmd = "python benchmarks/make_umn_results.py " + shlex.quote(str(root))
    L = []
    w = L.append
    w("# Results: UMN unusual crowd activity, sequences 1-8\n")
    w(f"Generated by `{cmd}` (flowportrait {__version__}, commit {commit}, "
      f"{_dt.date.today().isoformat()}, {gen_s / 60:.1f} min on {os.cpu_count()} shared CPU cores, "
      f"Python {platform.python_version()}). Do not edit by hand: rerun the script.\n")
    w("## Summary\n")
    w(f"- Default preset (Farneback, lsq), one parameter set for all sequences: micro AUC "
      f"**{f3(main_r['micro'])}** with `onset` labels (macro {f3(main_r['macro'])}), {f3(main_r['micro_b'])} "
      f"with `burned` labels (macro {f3(main_r['macro_b'])}); alarms on {pct(main_r['alarm_rate'])} of normal "
      f"frames.")
    w(f"- Plain baseline, mean flow magnitude per frame with the same masks: micro AUC "
      f"{f3(main_r['base_micro'])} (onset), {f3(main_r['base_micro_b'])} (burned).")
    w(f"- Thesis preset (Table 5.1, K = 30): micro AUC {f3(results[('thesis', 'farneback', 'lsq')]['micro'])} "
      f"(onset), {f3(results[('thesis', 'farneback', 'lsq')]['micro_b'])} (burned).")
    w(f"- Full evaluation with Farneback: {cold_s:.0f} s; from the flow-field cache: {warm_s:.0f} s.\n")
    w("## Protocol\n")
    w(f"- Data: UMN sequences 1-8 (lawn: 1-2, indoor: 3-8), 320x240 at 30 fps; {n_frames} frames. "
      "Each sequence is its normal file followed by its onset (escape) file, analysed as one continuous "
      "stream by one detector (frame 0 scores 0; the first onset frame is scored from the flow across the cut).")
    w("- The burned-in caption (rows 0-32, columns 0-172) is masked in every sequence, so it cannot leak the label.")
    w(f"- Labels: `onset` (default): every frame of the onset file is abnormal ({n_onset} frames), the running "
      f"and the emptied scene it leaves; `burned`: the caption's own spans ({n_burned} frames; the thesis's "
      "1136 of 7719 anomalous frames follow this convention, which calls the first 30-50 running frames and the "
      "final empty frames normal). Both columns come from the same scores.")
    w("- Metrics: frame-level micro AUC (all frames pooled into one ROC), macro AUC (mean of per-sequence AUCs), "
      "EER, partial AUC for FPR <= 0.1 (mean TPR over that range), alarm rate (share of normal frames the binary "
      "decision flags). One parameter set for all sequences; no per-scene values, no training.")
    w("- Command for one row: `flowportrait evaluate umn ROOT [--preset thesis] [--flow dis] [--method irls] "
      "[--labels burned]`.\n")

    w("## Main results\n")
    w("| preset | flow | fit | micro AUC onset | macro AUC onset | micro AUC burned | macro AUC burned "
      "| EER onset | pAUC onset | alarms on normal frames | analysis s |")
    w("|---|---|---|---|---|---|---|---|---|---|---|")
    for preset in ("default", "thesis"):
        for flow in FLOWS:
            for fit in FITS:
                r = results[(preset, flow, fit)]
                secs = f"{r['seconds']:.0f}" + (" (flow computed)" if r["flow_frames"] else "")
                w(f"| {preset} | {flow} | {fit} | {f3(r['micro'])} | {f3(r['macro'])} | {f3(r['micro_b'])} | "
                  f"{f3(r['macro_b'])} | {f3(r['eer'])} | {f3(r['pauc'])} | {pct(r['alarm_rate'])} | "
                  f"{secs} |")
    for fit in ("lsq", *SLOW_FITS):
        r = results[("default", "farneback", f"{fit}@{SLOW_EVERY}")]
        w(f"| default, predict_every={SLOW_EVERY} | farneback | {fit} | {f3(r['micro'])} | {f3(r['macro'])} | "
          f"{f3(r['micro_b'])} | {f3(r['macro_b'])} | {f3(r['eer'])} | {f3(r['pauc'])} | "
          f"{pct(r['alarm_rate'])} | {r['seconds']:.0f} |")
    for flow in FLOWS:
        r = results[("default", flow, "lsq")]
        w(f"| **baseline**: mean flow magnitude per frame | {flow} | - | {f3(r['base_micro'])} | "
          f"{f3(r['base_macro'])} | {f3(r['base_micro_b'])} | {f3(r['base_macro_b'])} | | | | |")
    w("")
    w(f"`lm` and `cmaes` fit every window by iterative optimisation; with a prediction every frame they take "
      f"minutes per sequence here, so they are run with one prediction every {SLOW_EVERY} frames (the decision "
      f"is held in between), beside `lsq` under the same setting. 'analysis s' is the wall time of the run from "
      f"the field cache ({args.jobs} runs in parallel on the shared machine).\n")

    w("### Per sequence (default preset, Farneback, lsq)\n")
    w("| sequence | frames | abnormal onset / burned | AUC onset | AUC burned | baseline AUC onset | baseline AUC burned |")
    w("|---|---|---|---|---|---|---|")
    for name, (a, ab, ba, bab, n, p, pb) in main_r["per_seq"].items():
        w(f"| {name} | {n} | {p} / {pb} | {f3(a)} | {f3(ab)} | {f3(ba)} | {f3(bab)} |")
    w("")

    w("## Thesis preset: confusion matrices (thesis Fig. 5.3)\n")
    w("Thesis preset (Table 5.1: 40x30 field, 10x10 windows, noise threshold 0.05, anomaly when >= 7 windows "
      "changed portrait and the magnitude changed), Farneback, lsq, with the fields averaged over K frames and "
      "one prediction every K frames. Blocks of K frames per sequence; a block is labelled abnormal when more "
      "than half its frames are and predicted abnormal when the detector's decision is on for more than half its "
      "frames (it holds one decision per block). Rows are normalised per true class; block counts in brackets.\n")
    for k in (10, 20, 30):
        r = results[("thesisK", k)]
        for lab, key, mic in (("onset", "confusion", r["micro"]), ("burned", "confusion_b", r["micro_b"])):
            c = r[key][str(k)]
            w(f"**K = {k}, {lab} labels** ({c['blocks']} blocks; frame-level micro AUC of this run {f3(mic)})\n")
            w("| | predicted normal | predicted abnormal |")
            w("|---|---|---|")
            L[-1] += "\n" + _matrix_md(c).rstrip("\n")
            w("")
    w("The thesis reports only these matrices, as images without numbers in its text; it states that one "
      "prediction per 30 frames worked best, as here (larger K: higher frame-level AUC and TPR).\n")
    c = main_r["confusion"]
    w("For comparison, the default preset (Farneback, lsq; one decision per frame, block = majority of the "
      "frame decisions), onset labels: "
      + "; ".join(f"K = {k}: TNR {f3(c[str(k)]['matrix'][0][0])}, TPR {f3(c[str(k)]['matrix'][1][1])}"
                  for k in (10, 20, 30)) + ".\n")

    w("## Sensitivity of the default preset\n")
    w(f"Each main parameter changed alone (Farneback, lsq); reference: micro AUC onset {f3(main_r['micro'])}, "
      f"burned {f3(main_r['micro_b'])}.\n")
    w("| parameter | default | change | low value | micro AUC onset (burned) | high value | micro AUC onset (burned) |")
    w("|---|---|---|---|---|---|---|")
    d = default.to_dict()
    for p, lo, hi, how in grid:
        a, b = results[("sens", p, lo)], results[("sens", p, hi)]
        w(f"| `{p}` | {_fmt_val(d[p])} | {how} | {_fmt_val(lo)} | {f3(a['micro'])} ({f3(a['micro_b'])}) | "
          f"{_fmt_val(hi)} | {f3(b['micro'])} ({f3(b['micro_b'])}) |")
    w("")

    w("## Timings\n")
    ct, wt = cold["timings"], warm["timings"]
    w(f"`flowportrait evaluate umn ROOT` (default preset, Farneback, all 8 sequences, {n_frames} frames), "
      "wall time of the whole command including start-up and plots, on this shared 2-core machine:\n")
    w("| run | wall s | flow frames computed | flow s | decode s | field s | fit s | score s |")
    w("|---|---|---|---|---|---|---|---|")
    for name, s, t in (("full (flow computed, Farneback)", cold_s, ct), ("from the cache", warm_s, wt)):
        st = t["stages_s"]
        w(f"| {name} | {s:.1f} | {t['flow_frames']} | {st['flow']:.1f} | {st['decode']:.1f} | {st['field']:.1f} | "
          f"{st['fit']:.1f} | {st['score']:.1f} |")
    w(f"\nDIS (`--flow dis`, its `fast` preset), flow computed: {dis_cold_s:.1f} s in-process. "
      "The stage times are sums of per-frame timers ('field' = masking, dominant orientation and caching); "
      "the machine was shared with other jobs, so wall times are upper bounds.\n")
    w(f"Same command, same results: micro AUC onset cold {f3(cold['micro_auc'])}, warm {f3(warm['micro_auc'])} "
      "(the computed and cached paths feed the detector identical float16 fields).\n")

    w("## Published UMN frame-level AUCs\n")
    w("| method | reference | AUC | status of the figure |")
    w("|---|---|---|---|")
    w(f"| **flowportrait, default preset** (Farneback, lsq, onset labels) | this page | "
      f"**{f3(main_r['micro'])}** (macro {f3(main_r['macro'])}) | measured, sequences 1-8 |")
    w(f"| flowportrait, default preset, burned labels | this page | {f3(main_r['micro_b'])} "
      f"(macro {f3(main_r['macro_b'])}) | measured, sequences 1-8 |")
    w(f"| mean flow magnitude baseline, onset / burned | this page | {f3(main_r['base_micro'])} / "
      f"{f3(main_r['base_micro_b'])} | measured, sequences 1-8 |")
    for meth, ref, a, status in PUBLISHED:
        w(f"| {meth} | {ref} | {a} | {status} |")
    w("\n'Commonly cited' figures are quoted by later papers and were not checked against the original; "
      "'checked' ones were read in the source named. Published figures are mostly over all 11 UMN sequences "
      "(the plaza scene, 9-11, is not in ../shared), with label conventions that are not always stated, so "
      "they are context rather than a like-for-like comparison.\n")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(L).rstrip() + "\n")
    log(f"wrote {out} ({gen_s:.0f} s)")
    tmp.cleanup()


if __name__ == "__main__":
    main()
