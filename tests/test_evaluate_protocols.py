"""``evaluate --continuous`` and the baselines reported beside the detector.

Truth from outside the code under test: a brute-force loop for the
fastest-window score, hand-computed values, sklearn's AUC, the speeds written
into the videos, and a Detector fed the cached fields through its public API.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from sklearn.metrics import roc_auc_score

from flowportrait.cli.main import _register_commands, cli
from flowportrait.evaluate.baselines import fastest_window
from flowportrait.evaluate.runner import evaluate

_register_commands()

W, H = 160, 120
N = 30  # frames per clip


def _brute_fastest(mag, valid, k):
    out = []
    for m, v in zip(mag, valid):
        best = None
        for y in range(m.shape[0] - k + 1):
            for x in range(m.shape[1] - k + 1):
                vv = v[y:y + k, x:x + k]
                if vv.sum() >= 0.5 * k * k:
                    val = m[y:y + k, x:x + k][vv].mean()
                    best = val if best is None else max(best, val)
        out.append(0.0 if best is None else best)
    return np.array(out)


def test_fastest_window_by_hand_and_brute_force():
    mag = np.ones((1, 6, 7))
    mag[0, 2, 3] = 10.0  # one fast block: the best 3x3 window holds it and 8 ones
    assert fastest_window(mag, np.ones_like(mag, bool), 3)[0] == pytest.approx(18 / 9)
    rng = np.random.default_rng(3)
    mag = rng.gamma(2.0, 1.0, (4, 9, 11))
    valid = rng.random((4, 9, 11)) > 0.35
    valid[3] = False  # a frame with no valid block scores 0
    np.testing.assert_allclose(fastest_window(mag, valid, 3), _brute_fastest(mag, valid, 3), rtol=1e-12)
    np.testing.assert_allclose(fastest_window(mag, valid, 2), _brute_fastest(mag, valid, 2), rtol=1e-12)


def _write(path: Path, speeds, y0: int):
    from skimage import data

    tex = data.camera()
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (W, H), False)
    assert vw.isOpened()
    pos = 0.0
    for v in speeds:
        pos += v
        M = np.float32([[1, 0, -(40 + pos)], [0, 1, -y0]])
        vw.write(cv2.warpAffine(tex, M, (W, H)))
    vw.release()


@pytest.fixture(scope="module")
def two_clips(tmp_path_factory) -> Path:
    """One scene, two clips: a slow one (normal), then one fast from its first frame (abnormal)."""
    d = tmp_path_factory.mktemp("clips")
    _write(d / "a.avi", [0.5] * N, 60)
    _write(d / "b.avi", [4.0] * N, 200)
    with open(d / "labels.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["video", "frame", "label", "scene"])
        for v, lab in (("a.avi", 0), ("b.avi", 1)):
            for i in range(N):
                w.writerow([v, i, lab, "walkway"])
    return d


def test_continuous_carries_the_reference_and_shares_the_cache(two_clips, tmp_path):
    from flowportrait.detect.detector import Detector
    from flowportrait.evaluate.cache import FieldCache, cache_key
    from flowportrait.evaluate.datasets import load_csv
    from flowportrait.flow import get_method

    cache = tmp_path / "cache"
    over = {"warmup_s": 0.2, "reference_s": 0.4}
    per = evaluate("csv", two_clips, flow="dis", cache_dir=cache, overrides=over, out_dir=tmp_path / "p",
                   plots=False)
    con = evaluate("csv", two_clips, flow="dis", cache_dir=cache, overrides=over, out_dir=tmp_path / "c",
                   plots=False, continuous=True)
    assert con.timings["flow_frames"] == 0  # the per-clip run's fields serve the continuous one
    mp = json.loads((tmp_path / "p" / "metrics.json").read_text())
    mc = json.loads((tmp_path / "c" / "metrics.json").read_text())
    assert mp["protocol"] == "per-clip" and mc["protocol"] == "continuous"
    assert "--continuous" in mc["rerun"] and "--continuous" not in mp["rerun"]
    a_per, b_per = per.sequences
    a_con, b_con = con.sequences
    np.testing.assert_array_equal(a_con.scores, a_per.scores)  # the stream starts the same way
    assert b_con.scores[0] == 0.0  # no flow across the cut

    # the same stream through the Detector's public API: one detector, clip after clip
    fm = get_method("dis")
    det = Detector(_cfg(per), flow=fm, fps=30)
    fc = FieldCache(cache)
    expect = []
    for seq in load_csv(two_clips):
        key, _ = cache_key(seq.sources, flow=fm.name, flow_params=fm.params, block=det.config.block)
        fields = fc.load(seq.name, key)
        expect.append(det.zero_frame().score)
        expect += [det.update_field(f).score for f in fields.fields()]
    np.testing.assert_allclose(np.r_[a_con.scores, b_con.scores], expect, rtol=0, atol=0)
    # the same with the scenes handed to worker processes
    par = evaluate("csv", two_clips, flow="dis", cache_dir=cache, overrides=over, continuous=True, workers=2,
                   plots=False)
    np.testing.assert_array_equal(np.r_[[s.scores for s in par.sequences]], np.r_[[s.scores for s in con.sequences]])
    # micro AUC recomputed from the labels with sklearn
    y = np.r_[a_con.labels, b_con.labels]
    assert con.micro_auc == pytest.approx(roc_auc_score(y, np.r_[a_con.scores, b_con.scores]), abs=1e-12)


def _cfg(res):
    from flowportrait.detect.presets import DetectorConfig

    return DetectorConfig.from_dict(res.parameters["detector"])


def test_baselines_in_metrics_and_scores(two_clips, tmp_path):
    r = evaluate("csv", two_clips, flow="dis", cache_dir=tmp_path / "cache", out_dir=tmp_path / "o",
                 plots=False)
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert set(m["baselines"]) == {"mean_magnitude", "fastest_window"}
    rows = list(csv.DictReader(open(tmp_path / "o" / "scores" / "b.csv")))
    fw = np.array([float(x["fastest_window"]) for x in rows])
    base = np.array([float(x["baseline"]) for x in rows])
    assert fw[0] == 0.0 and base[0] == 0.0
    # clip b moves 4 px/frame everywhere: both baselines read about 4 (block magnitudes are flow magnitudes)
    assert np.median(fw[1:]) == pytest.approx(4.0, rel=0.15)
    assert np.median(base[1:]) == pytest.approx(4.0, rel=0.15)
    y = np.concatenate([s.labels for s in r.sequences])
    for name in ("mean_magnitude", "fastest_window"):
        s = np.concatenate([q.baselines[name] for q in r.sequences])
        assert m["baselines"][name]["micro_auc"] == pytest.approx(roc_auc_score(y, s), abs=1e-12)
    assert m["baselines"]["mean_magnitude"]["micro_auc"] == m["baseline"]["micro_auc"]


def test_cli_continuous_flag(two_clips, tmp_path):
    res = CliRunner().invoke(cli, ["evaluate", "csv", str(two_clips), "--flow", "dis", "--continuous",
                                   "--out", str(tmp_path / "o"), "--cache", str(tmp_path / "c"), "--quiet",
                                   "--no-plots"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert "continuous protocol" in res.output and "fastest 24x24" in res.output
    assert json.loads((tmp_path / "o" / "metrics.json").read_text())["protocol"] == "continuous"
