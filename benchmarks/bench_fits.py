"""Time the batched window fits on the issue's field: 320 x 320 px, 400 windows of 16 x 16.

Each window holds a noise-free linear field of a random type (node, saddle, star
node, improper node, center, spiral) with its critical point inside; the field is
fitted with ``fit_field(flow, method=M, window=16)`` (the work of ``flowportrait
fit FIELD --method M --window 16``), and the time per window is the fit alone
(best of ``--repeat``). Printed beside each: the ratio to a baseline measured in
the same process (``lsq`` on the same windows, and for ``lsq`` itself a plain
per-window ``np.linalg.lstsq`` loop), and the share of types right.

Also times ``lsq`` on 10 x 10 windows (a 240 x 320 flow with ``B = 8``: 40 x 30
cells, windows of 10 x 10 cells at stride 1, 651 windows), beside the
pure-numpy path in the same process when the compiled kernels (numba, the
``fast`` extra) are in use.

Then the issue's own measure: the whole ``flowportrait fit FIELD --method M
--window 16`` command on that field (saved as ``.npy``), run as a subprocess,
its time minus ``--method lsq``'s, per window (best of ``--command-repeat``;
wall clock and the child's CPU time); with the compiled kernels installed also
with ``FLOWPORTRAIT_NO_JIT=1`` (the numpy path). ``--command-repeat 0`` skips it.
Before it, the same difference without the process start-up: ``fit_field`` of
the field in this process (CPU time, best of ``--repeat``, at least 5), on each path.

Targets: cmaes <= 5 ms, linear <= 0.1 ms per 16 x 16 window; lsq <= 1 us per
10 x 10 window.

    python benchmarks/bench_fits.py [--repeat 3] [--threads 1] [--methods lsq,linear,cmaes] [--command-repeat 3]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time


def _parse():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--methods", default="lsq,linear,cmaes")
    ap.add_argument("--command-repeat", type=int, default=3)
    return ap.parse_args()


ARGS = _parse() if __name__ == "__main__" else None
if ARGS is not None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(ARGS.threads)

import numpy as np  # noqa: E402

from flowportrait import _jit  # noqa: E402
from flowportrait.classify import classify  # noqa: E402
from flowportrait.field import dominant_orientation, make_windows  # noqa: E402
from flowportrait.fits import get_method  # noqa: E402
from flowportrait.synthetic.fields import affine_field, random_portrait_field  # noqa: E402

KINDS = ("node", "saddle", "star_node", "improper_node", "center", "spiral")
TARGET_MS = {"cmaes": 5.0, "linear": 0.1}
LSQ_TARGET_US = 1.0


def portrait_mosaic(rng, n=20, N=16):
    """(n N, n N, 2) flow: n x n windows of N x N px, each a random type with its critical point inside."""
    flow = np.zeros((n * N, n * N, 2))
    kinds = []
    for i in range(n):
        for j in range(n):
            k = KINDS[int(rng.integers(len(KINDS)))]
            f = random_portrait_field(k, rng, size=N, critical_point="inside")
            flow[i * N:(i + 1) * N, j * N:(j + 1) * N] = f.flow
            kinds.append(k)
    return flow.astype(np.float32), kinds


def best(fn, repeat, clock=time.perf_counter):
    out, t = None, np.inf
    for _ in range(repeat):
        t0 = clock()
        out = fn()
        t = min(t, clock() - t0)
    return out, t


def lstsq_loop(data):
    out = np.empty((data.n_windows, 3, 2))
    for i in range(data.n_windows):
        p, v, w = data.positions[i], data.vectors[i], data.weights[i]
        sw = np.sqrt(w)[:, None]
        X = np.column_stack([p, np.ones(len(p))]) * sw
        out[i] = np.linalg.lstsq(X, v * sw, rcond=None)[0]
    return out


def _command(path, method, env):
    """Wall and CPU seconds of one ``flowportrait fit`` subprocess."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "flowportrait", "fit", str(path), "--method", method, "--window", "16"],
                   stdout=subprocess.DEVNULL, check=True, env=env)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)


def command_times(flow, methods, repeat, n):
    """Per window: each method's whole ``fit`` command minus ``lsq``'s (ms), wall and CPU, per path."""
    paths = [("numpy", {"FLOWPORTRAIT_NO_JIT": "1"})]
    if _jit.available():
        paths.insert(0, ("compiled", {}))
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "field.npy")
        np.save(path, flow)
        for label, extra in paths:
            env = dict(os.environ, **extra)
            best = {m: [np.inf, np.inf] for m in ["lsq"] + methods}
            for _ in range(repeat):  # the methods interleaved: the machine's load hits them alike
                for m in best:
                    w, c = _command(path, m, env)
                    best[m] = [min(best[m][0], w), min(best[m][1], c)]
            base = best["lsq"]
            print(f"  whole command, {label} path: lsq {base[0]:.2f} s wall / {base[1]:.2f} s cpu (the baseline);"
                  " per window, minus lsq's:")
            for m in methods:
                dw, dc = ((best[m][k] - base[k]) / n * 1e3 for k in (0, 1))
                tgt = TARGET_MS.get(m)
                verdict = "" if tgt is None else f"  <= {tgt:g} ms: {'met' if dc <= tgt else 'NOT met'} (cpu)"
                print(f"    {m:<8} {dw:8.4f} ms wall {dc:8.4f} ms cpu{verdict}")


def work_times(flow, methods, repeat, n):
    """Per window: each method's ``fit_field`` (the ``fit`` command's work, in this process) minus ``lsq``'s, CPU ms."""
    from flowportrait.pipeline import fit_field

    paths = [("numpy", False)] + ([("compiled", True)] if _jit.available() else [])
    for label, on in paths:
        _jit.USE = on
        best = {m: np.inf for m in ["lsq"] + methods}
        for m in best:
            fit_field(flow, method=m, window=16, rng=0)
        for _ in range(repeat):  # interleaved, as the commands
            for m in best:
                t0 = time.process_time()
                fit_field(flow, method=m, window=16, rng=0)
                best[m] = min(best[m], time.process_time() - t0)
        _jit.USE = True
        print(f"  the command's work in this process (fit_field), {label} path: lsq {best['lsq'] * 1e3:.1f} ms cpu"
              " (the baseline); per window, minus lsq's: "
              + ", ".join(f"{m} {(best[m] - best['lsq']) / n * 1e3:.4f} ms" for m in methods))


def main():
    args = ARGS
    rng = np.random.default_rng(12)
    flow, kinds = portrait_mosaic(rng)
    data = make_windows(dominant_orientation(flow, block=1), 16, 16)
    truth = np.array(kinds)
    n = data.n_windows
    print(f"field {flow.shape[1]}x{flow.shape[0]} px, {n} windows of 16x16, noise-free, critical points inside;"
          f" {args.threads} thread(s), best of {args.repeat}")
    _, t_lsq = best(lambda: get_method("lsq")(data), max(args.repeat, 5))
    _, c_lsq = best(lambda: get_method("lsq")(data), max(args.repeat, 5), time.process_time)
    print("  (ms/window: wall clock, best of the repeats; cpu: this process's CPU time, less affected by the"
          " machine's load)")
    compiled = _jit.available()
    print(f"  compiled kernels (numba): {'in use; numpy path timed beside them' if compiled else 'not installed'}")
    print(f"  {'method':<8} {'ms/window':>10} {'cpu ms':>8} {'vs lsq':>8} {'right':>7}  target"
          + ("   numpy path ms/window (x)" if compiled else ""))
    results = {}
    for m in args.methods.split(","):
        rep = args.repeat if m != "lsq" else max(args.repeat, 5)
        res, t = best(lambda m=m: get_method(m)(data, rng=0), rep)
        _, c = best(lambda m=m: get_method(m)(data, rng=0), rep, time.process_time)
        labels = np.array(classify(res).labels)
        ms = t / n * 1e3
        results[m] = ms
        tgt = TARGET_MS.get(m)
        verdict = "" if tgt is None else f"<= {tgt:g} ms: {'met' if ms <= tgt else 'NOT met'}"
        note = ""
        if compiled:
            _jit.USE = False
            _, t_np = best(lambda m=m: get_method(m)(data, rng=0), rep)
            _jit.USE = True
            note = f"   {t_np / n * 1e3:.4f} ({t_np / t:.1f}x)"
        print(f"  {m:<8} {ms:10.4f} {c / n * 1e3:8.4f} {c / c_lsq:7.1f}x {np.mean(labels == truth):7.1%}  {verdict}{note}")
    others = [m for m in args.methods.split(",") if m != "lsq"]
    work_times(flow, others, max(args.repeat, 5), n)
    if args.command_repeat > 0:
        command_times(flow, others, args.command_repeat, n)
    # lsq on 10 x 10 windows
    ys, xs = np.mgrid[0:240, 0:320].astype(np.float64)
    A = np.array([[0.01, -0.03], [0.03, 0.01]])
    f2 = affine_field(A, -A @ np.array([160.0, 120.0]), (240, 320))
    f2 = (f2 + 0.05 * np.abs(f2).mean() * rng.normal(size=f2.shape)).astype(np.float32)
    d10 = make_windows(dominant_orientation(f2, block=8), 10, 1)
    lsq = get_method("lsq")
    lsq(d10)
    _, t10 = best(lambda: lsq(d10), 20)
    _, c10 = best(lambda: lsq(d10), 20, time.process_time)
    sub = d10.subset(np.arange(min(200, d10.n_windows)))
    _, t_loop = best(lambda: lstsq_loop(sub), 3)
    us = t10 / d10.n_windows * 1e6
    loop_us = t_loop / sub.n_windows * 1e6
    path = "compiled (numba)" if _jit.use() else "numpy"
    numpy_note = ""
    if path != "numpy":
        _jit.USE = False
        _, t_np = best(lambda: lsq(d10), 20)
        _, c_np = best(lambda: lsq(d10), 20, time.process_time)
        _jit.USE = True
        np_us = t_np / d10.n_windows * 1e6
        numpy_note = (f"; numpy path {np_us:.2f} us/window ({np_us / us:.1f}x; cpu"
                      f" {c_np / d10.n_windows * 1e6:.2f} us, {c_np / c10:.1f}x)")
    print(f"  lsq on {d10.n_windows} windows of 10x10 cells, {path}: {us:.2f} us/window (cpu"
          f" {c10 / d10.n_windows * 1e6:.2f} us); np.linalg.lstsq loop"
          f" {loop_us:.1f} us/window ({loop_us / us:.0f}x){numpy_note}; <= {LSQ_TARGET_US:g} us:"
          f" {'met' if us <= LSQ_TARGET_US else 'NOT met'}")


if __name__ == "__main__":
    main()
