"""CLI commands ``synth``, ``plot-fit`` and ``demo``, end to end in temp folders.

Truth from outside the commands: labels against the scene's documented ground
truth (``scene.json``), the AUC the demo prints against sklearn's on the files
it wrote, frame counts read back with OpenCV.
"""

from __future__ import annotations

import csv
import json
import re

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from sklearn.metrics import roc_auc_score

from flowportrait.cli.main import _register_commands, cli
from flowportrait.synthetic.fields import affine_field

_register_commands()


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def _count_frames(path):
    cap = cv2.VideoCapture(str(path))
    n, shape = 0, None
    while True:
        ok, f = cap.read()
        if not ok:
            break
        n, shape = n + 1, f.shape
    cap.release()
    return n, shape


def _labels_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["frame", "label"]
    return np.array([[int(a), int(b)] for a, b in rows[1:]])


def test_synth_uturn_files_and_labels(tmp_path):
    r = invoke("synth", "uturn", "--out", tmp_path, "--frames", 60, "--size", "160x120", "--seed", 3)
    assert r.exit_code == 0, r.output
    video, labels, meta = tmp_path / "video.avi", tmp_path / "labels.csv", tmp_path / "scene.json"
    for p in (video, labels, meta):
        assert p.is_file() and str(p) in r.output
    n, shape = _count_frames(video)
    assert n == 60 and shape[:2] == (120, 160)
    lab = _labels_csv(labels)
    np.testing.assert_array_equal(lab[:, 0], np.arange(60))
    doc = json.loads(meta.read_text())
    s, e = doc["info"]["turn_start"], doc["info"]["turn_end"]
    expect = ((np.arange(60) >= s + 1) & (np.arange(60) < e + 1)).astype(int)  # frames whose motion is on the arc
    np.testing.assert_array_equal(lab[:, 1], expect)
    assert doc["n_frames"] == 60 and doc["size"] == [160, 120]
    assert f"{int(expect.sum())} abnormal" in r.output


def test_synth_escape_onset_labels(tmp_path):
    r = invoke("synth", "escape", "--out", tmp_path, "--frames", 60, "--size", "128x96")
    assert r.exit_code == 0, r.output
    lab = _labels_csv(tmp_path / "labels.csv")[:, 1]
    onset = json.loads((tmp_path / "scene.json").read_text())["info"]["onset"]
    assert lab[:onset].sum() == 0 and lab[onset:].min() == 1


@pytest.mark.parametrize("args, msg", [
    (["synth", "volcano", "--out", "x"], "unknown scene"),
    (["synth", "escape", "--out", "x", "--frames", "10"], "n_frames"),
    (["synth", "escape", "--out", "x", "--size", "big"], "--size"),
])
def test_synth_errors_one_line_exit_2(tmp_path, args, msg):
    r = CliRunner().invoke(cli, [a if a != "x" else str(tmp_path / "x") for a in args])
    assert r.exit_code == 2
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and msg in lines[0]


@pytest.fixture
def center_npy(tmp_path):
    c = np.array([40.0, 30.0])
    A = np.array([[-0.02, -0.06], [0.06, -0.02]])  # a stable spiral
    f = affine_field(A, -A @ c, (64, 96)).astype(np.float32)
    p = tmp_path / "field.npy"
    np.save(p, f)
    return p


def test_plot_fit_writes_png(tmp_path, center_npy):
    out = tmp_path / "figs" / "fit.png"
    r = invoke("plot-fit", center_npy, "--method", "lsq", "--block", 4, "--out", out)
    assert r.exit_code == 0, r.output
    assert "spiral" in r.output and str(out) in r.output
    img = cv2.imread(str(out))
    assert img is not None and img.std() > 20


def test_plot_fit_linear_has_steps(tmp_path, center_npy):
    a, b = tmp_path / "lsq.png", tmp_path / "lin.png"
    assert invoke("plot-fit", center_npy, "--block", 4, "--window", 8, "--out", a).exit_code == 0
    r = invoke("plot-fit", center_npy, "--method", "linear", "--block", 4, "--window", 8,
               "--window-index", 2, "--out", b)
    assert r.exit_code == 0, r.output
    ha, hb = cv2.imread(str(a)).shape[0], cv2.imread(str(b)).shape[0]
    assert hb > ha  # the steps row under the field panel


@pytest.mark.parametrize("args, msg", [
    (["--method", "magic"], "unknown fit method"),
    (["--method", "linear", "--window", "8", "--block", "4", "--window-index", "99"], "--window-index"),
])
def test_plot_fit_errors(tmp_path, center_npy, args, msg):
    r = CliRunner().invoke(cli, ["plot-fit", str(center_npy), "--out", str(tmp_path / "f.png"), *args])
    assert r.exit_code == 2 and msg in r.output
    r = CliRunner().invoke(cli, ["plot-fit", str(tmp_path / "missing.flo"), "--out", str(tmp_path / "f.png")])
    assert r.exit_code == 2 and r.output.startswith("error:")


def test_demo_end_to_end(tmp_path):
    out = tmp_path / "demo"
    n = 120
    r = invoke("demo", "--out", out, "--frames", n, "--quiet")
    assert r.exit_code == 0, r.output
    for name in ("overlay.mp4", "timeline.png", "frames.csv", "summary.json", "windows.jsonl",
                 "video.avi", "labels.csv", "scene.json", "overlay_frame.png", "portraits.png"):
        assert (out / name).is_file(), name
    count, shape = _count_frames(out / "overlay.mp4")
    assert count == n and shape == (480, 640, 3)
    with open(out / "frames.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(row["frame"]) for row in rows] == list(range(n))
    for png in ("timeline.png", "overlay_frame.png", "portraits.png"):
        img = cv2.imread(str(out / png))
        assert img is not None and img.std() > 15, png
    # the printed AUC is the frame-level AUC of the written scores against the written labels
    m = re.search(r"AUC[^:]*:\s*([0-9.]+)", r.output)
    assert m, r.output
    labels = _labels_csv(out / "labels.csv")[:, 1]
    scores = np.array([float(row["score"]) for row in rows])
    expect = roc_auc_score(labels, scores)
    assert float(m.group(1)) == pytest.approx(expect, abs=6e-4)
    assert expect > 0.8  # the demo shows a working detector
