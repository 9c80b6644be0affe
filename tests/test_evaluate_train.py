"""``flowportrait evaluate csv ROOT --train DIR`` end to end: the learnt reference is used.

Construction: a still real photograph (scikit-image's camera) with a lane across it where a
strip of real texture (a band of the astronaut photo) moves right at a walking pace of 1 px / frame.
The training folder holds 3 s of exactly that. The evaluated clip starts with a second
patch racing to and fro at 6 px / frame in a corner from its first frame (labels 1) and continues with
the walking lane alone (labels 0). Without training, the detector's first two seconds are
its warm-up, in which it decides nothing; with ``--train`` the reference already knows the
walking pace, so the race is flagged within them.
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

_register_commands()

FPS = 25
W, H = 160, 120
P = 24  # patch side
WALK, RACE = 1.0, 6.0  # px / frame
RACE_SPAN = 36  # the racing patch stays in the top-left corner (two 40x40-px windows)
N_TRAIN, N_FAST, N_TEST = 75, 55, 110


def _ping_pong(t: float, speed: float, span: int) -> int:
    d = (t * speed) % (2 * span)
    return int(round(d if d <= span else 2 * span - d))


def _frames(n, fast_until=0):
    from skimage import data

    bg = cv2.resize(data.camera(), (W, H), interpolation=cv2.INTER_AREA)
    astro = cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2GRAY)
    lane = cv2.resize(np.ascontiguousarray(astro[250:350, :]), (4 * W, P), interpolation=cv2.INTER_AREA)
    racer = cv2.resize(np.ascontiguousarray(astro[30:230, 160:360]), (P, P), interpolation=cv2.INTER_AREA)
    out = []
    for t in range(n):
        f = bg.copy()
        s = int(round(t * WALK))
        f[80:80 + P] = lane[:, s:s + W]  # the lane of walkers moves right at WALK
        if t < fast_until:
            x = _ping_pong(t, RACE, RACE_SPAN)
            f[8:8 + P, x:x + P] = racer
        out.append(f)
    return out


def _write(path: Path, frames):
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (W, H), False)
    assert vw.isOpened()
    for f in frames:
        vw.write(f)
    vw.release()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    d = tmp_path_factory.mktemp("traindata")
    (d / "train").mkdir()
    _write(d / "train" / "normal.avi", _frames(N_TRAIN))
    test = d / "test"
    test.mkdir()
    _write(test / "clip.avi", _frames(N_TEST, fast_until=N_FAST))
    with open(test / "labels.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["video", "frame", "label"])
        w.writerows(("clip.avi", i, int(i < N_FAST)) for i in range(N_TEST))
    return d


def _evaluate(dataset, out, cache, *extra):
    # 5x5-cell windows (4 x 3 on the 20 x 15 cells of these frames): the racing patch covers a
    # window or two, not a quarter of the scene, so its event ends a second after it left
    res = CliRunner().invoke(cli, ["evaluate", "csv", str(dataset / "test"), "--out", str(out), "--cache", str(cache),
                                   "--quiet", "--no-report", "--set", "window=5", "--set", "stride=5",
                                   *map(str, extra)], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    with open(out / "scores" / "clip.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    labels = np.array([int(r["label"]) for r in rows])
    scores = np.array([float(r["score"]) for r in rows])
    flags = np.array([int(r["anomaly"]) for r in rows])
    return json.loads((out / "metrics.json").read_text()), labels, scores, flags, res.output


def test_evaluate_with_train_uses_the_learnt_reference(dataset, tmp_path):
    cache = tmp_path / "cache"  # the second run reads the first one's fields
    m0, y0, s0, a0, _ = _evaluate(dataset, tmp_path / "plain", cache)
    m1, y1, s1, a1, out = _evaluate(dataset, tmp_path / "trained", cache, "--train", dataset / "train")
    assert (y0 == y1).all() and y1.sum() == N_FAST
    # the learnt reference is the training folder's footage: every frame but the first (no flow)
    ref = tmp_path / "trained" / "train-reference.npz"
    assert ref.is_file()
    assert f"learned {N_TRAIN - 1} normal frames from 1 input(s)" in out
    # the metrics are those of the written scores (sklearn, not the runner's own AUC)
    assert m1["micro_auc"] == pytest.approx(roc_auc_score(y1, s1))
    assert m0["micro_auc"] == pytest.approx(roc_auc_score(y0, s0))
    # with the reference the race is flagged before a warm-up could have ended, and the walking
    # lane alone a second after it is not; without it nothing is decided during the warm-up
    warm = 2 * FPS  # the default's warmup_s = 2
    assert a1[:warm].any() and not a1[N_FAST + FPS + 10:].any()
    assert not a0[:warm].any()
    assert m1["micro_auc"] > 0.9
