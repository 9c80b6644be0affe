"""Identical reruns, and result files that survive a SIGKILL.

The same input and options give byte-identical ``frames.csv`` and
``windows.jsonl`` and the same ``metrics.json`` apart from its timing fields,
run after run, seeded stochastic fit methods included. A ``detect`` killed
with SIGKILL mid-run leaves both files readable up to their last complete
line (every row is flushed as it is written).
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest
from click.testing import CliRunner


def cli(*args):
    from flowportrait.cli.main import _register_commands, cli as group

    _register_commands()
    res = CliRunner().invoke(group, [str(a) for a in args], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    return res


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A synthetic escape scene (60 frames, 160x120): video.avi + labels.csv."""
    d = tmp_path_factory.mktemp("scene")
    cli("synth", "escape", "--out", d, "--frames", "60", "--size", "160x120", "--seed", "3")
    return d


#: Keys of metrics.json that measure time (they differ run to run by nature): the top-level
#: ``timings`` block and each sequence's ``seconds``.
TIMING_KEYS = {"timings", "seconds"}


def _without_timing(doc):
    if isinstance(doc, dict):
        return {k: _without_timing(v) for k, v in doc.items() if k not in TIMING_KEYS}
    if isinstance(doc, list):
        return [_without_timing(v) for v in doc]
    return doc


@pytest.mark.parametrize("options, n", [
    (["--max-frames", "30"], 30),                    # the default preset and flow (Farneback)
    (["--method", "linear", "--flow", "dis", "--max-frames", "30"], 30),  # k-means inside: seeded, stochastic
    (["--method", "cmaes", "--flow", "dis", "--max-frames", "6", "--set", "window=20"], 6),  # CMA-ES, random starts
])
def test_detect_twice_gives_identical_files(scene, tmp_path, options, n):
    outs = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        cli("detect", scene / "video.avi", "--out", out, "--quiet", "--no-plots", *options)
        outs.append(out)
    for name in ("frames.csv", "windows.jsonl"):
        a, b = ((o / name).read_bytes() for o in outs)
        assert len(a) > 0 and a == b, name
    rows = list(csv.DictReader(open(outs[0] / "frames.csv", newline="")))
    # a real run, not an empty one: every frame analysed, window fits that change from frame to frame
    assert len(rows) == n
    docs = [json.loads(ln) for ln in (outs[0] / "windows.jsonl").read_text().splitlines()]
    assert len(docs) >= n - 1
    fits = [(w["fit"], w["magnitude"]) for d in docs for w in d["windows"]]
    assert len(set(fits)) > len(fits) // 2
    s0, s1 = (json.loads((o / "summary.json").read_text()) for o in outs)
    assert s0["events"] == s1["events"] and s0["parameters"] == s1["parameters"]


def test_evaluate_twice_gives_the_same_metrics(scene, tmp_path):
    table = tmp_path / "data" / "table.csv"
    table.parent.mkdir()
    os.symlink(scene / "video.avi", table.parent / "escape.avi")
    labels = list(csv.reader(open(scene / "labels.csv", newline="")))[1:]
    table.write_text("video,frame,label\n" + "".join(f"escape.avi,{f},{lab}\n" for f, lab in labels))
    docs = []
    for k in range(2):
        out = tmp_path / f"eval{k}"
        cli("evaluate", "csv", table, "--out", out, "--no-cache", "--no-plots", "--quiet", "--flow", "dis")
        docs.append(json.loads((out / "metrics.json").read_text()))
        scores = (out / "scores").iterdir()
        docs[-1]["_scores"] = {p.name: p.read_text() for p in scores}
    a, b = (_without_timing(d) for d in docs)
    assert 0 <= a["micro_auc"] <= 1 and a["frames"] == 60 and a["_scores"]
    assert "timings" not in a and "seconds" not in json.dumps(a)
    # the rerun command names its own output folder; everything else must match
    b["rerun"] = b["rerun"].replace(str(tmp_path / "eval1"), str(tmp_path / "eval0"))
    assert a == b


@pytest.mark.slow
def test_sigkill_mid_run_leaves_readable_files(tmp_path):
    """SIGKILL (no handler can run) while frames are being written: every complete line is valid."""
    out = tmp_path / "out"
    src = tmp_path / "long.avi"
    rng = np.random.default_rng(0)
    texture = cv2.GaussianBlur((rng.random((80, 500)) * 255).astype(np.uint8), (0, 0), 1.5)
    vw = cv2.VideoWriter(str(src), cv2.VideoWriter_fourcc(*"MJPG"), 30, (96, 72), isColor=False)
    for k in range(400):  # a texture panning right, 1 px per frame
        vw.write(np.ascontiguousarray(texture[4:76, 400 - k:496 - k]))
    vw.release()
    p = subprocess.Popen([sys.executable, "-m", "flowportrait", "detect", str(src), "--out", str(out), "--quiet",
                          "--no-plots", "--flow", "dis"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    frames = out / "frames.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None:  # wait until some rows are on disk
        if frames.exists() and frames.read_bytes().count(b"\n") > 40:
            break
        time.sleep(0.05)
    assert p.poll() is None, "the run ended before it could be killed; make the input longer"
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert p.returncode == -signal.SIGKILL
    text = frames.read_bytes().decode()
    complete = text[: text.rfind("\n") + 1]  # a partial last line is allowed; everything before it is whole
    rows = list(csv.reader(complete.splitlines()))
    header, body = rows[0], rows[1:]
    assert header[:4] == ["frame", "time_s", "score", "anomaly"] and len(body) >= 40
    assert [int(r[0]) for r in body] == list(range(len(body))) and all(len(r) == len(header) for r in body)
    assert len(body) < 400  # it really was killed mid-run
    wtext = (out / "windows.jsonl").read_bytes().decode()
    lines = wtext[: wtext.rfind("\n") + 1].splitlines()
    docs = [json.loads(ln) for ln in lines]
    assert docs and all("windows" in d for d in docs) and docs[-1]["frame"] <= len(body)
    summary = json.loads((out / "summary.json").read_text())  # written whole (atomic rename), status "running"
    assert summary["status"] == "running"
