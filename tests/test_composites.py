"""Composite datasets over footage: labels and speeds agree with what is measured on the frames.

The footage here is made in the test (a real texture, scikit-image's ``grass``,
drifting at a known 1 px/frame), so the walking speed is known; the truth for
the added object is OpenCV's Farneback flow measured on the written frames.
"""

from __future__ import annotations

import csv
import json

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from flowportrait.errors import FlowPortraitError, InputError
from flowportrait.evaluate.datasets import load_csv
from flowportrait.synthetic.composites import LANE_MARGIN, make_composite, quiet_lane, walking_speed, write_composite

DRIFT = 1.0  # px/frame of the test footage


@pytest.fixture(scope="module")
def footage(tmp_path_factory):
    from skimage import data

    tex = data.grass()
    d = tmp_path_factory.mktemp("footage")
    path = d / "walk.avi"
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25, (256, 144), False)
    for t in range(260):
        M = np.float32([[1, 0, -(40 + DRIFT * t)], [0, 1, -60]])
        vw.write(cv2.warpAffine(tex, M, (256, 144)))
    vw.release()
    return path


def _flow(a, b):
    return cv2.calcOpticalFlowFarneback(a, b, None, 0.5, 3, 15, 3, 5, 1.2, 0)


def test_walking_speed_of_known_drift(footage):
    cap = cv2.VideoCapture(str(footage))
    frames = []
    for _ in range(40):
        ok, f = cap.read()
        frames.append(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY))
    assert walking_speed(np.stack(frames)) == pytest.approx(DRIFT, rel=0.15)


def test_walkway_labels_speed_and_dataset(footage, tmp_path):
    ds = make_composite("walkway", footage, n_clips=2, n_frames=120, seed=4)
    assert [c.size for c in ds.clips] == [(256, 144)] * 2 and ds.fps == 25
    first, second = ds.clips
    assert first.info["present_from_start"] and first.labels[0] == 1
    assert not second.info["present_from_start"] and second.labels[0] == 0
    assert second.labels[second.info["onset"] + 8] == 1
    for clip in ds.clips:
        assert clip.info["walking_speed"] == pytest.approx(DRIFT, rel=0.15)
        assert 2.0 <= clip.info["speed_ratio"] <= 3.0
        # Farneback at the bike's centre, on frames where it is fully inside: its own speed, not the drift
        w, h = clip.info["object_size"]
        tr = clip.info["track"]
        inside = [t for t in range(clip.n_frames - 1)
                  if w < tr[t, 0] < 256 - w and h < tr[t, 1] < 144 - h]
        assert len(inside) > 5
        t = inside[len(inside) // 2]
        f = _flow(clip.frames[t], clip.frames[t + 1])
        x, y = int(round(tr[t, 0])), int(round(tr[t, 1] - 0.1 * h))
        v = np.median(f[y - 3:y + 4, x - 3:x + 4].reshape(-1, 2), axis=0)
        np.testing.assert_allclose(v, clip.info["velocity"], atol=0.35 * clip.info["speed"])
        # labels: abnormal exactly while a quarter of the box is in view (recomputed here)
        x, y = tr[:, 0], tr[:, 1]
        vis = (np.clip(np.minimum(x + w / 2, 255.5) - np.maximum(x - w / 2, -0.5), 0, None)
               * np.clip(np.minimum(y + h / 2, 143.5) - np.maximum(y - h / 2, -0.5), 0, None)) / (w * h)
        np.testing.assert_array_equal(clip.labels, (vis >= 0.25).astype(np.int8))
    paths = write_composite(ds, tmp_path / "ds")
    seqs = load_csv(tmp_path / "ds")
    assert [s.name for s in seqs] == ["clip01", "clip02"] and {s.scene for s in seqs} == {"walkway"}
    for s, c in zip(seqs, ds.clips):
        np.testing.assert_array_equal(s.labels, c.labels)
        cap = cv2.VideoCapture(str(s.sources[0]))
        assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == c.n_frames
    doc = json.loads(paths["json"].read_text())
    assert doc["per_clip"]["clip01.avi"]["n_abnormal"] == int(first.labels.sum())


def test_counterflow_goes_against_the_lane(footage):
    ds = make_composite("counterflow", footage, n_clips=2, n_frames=90, seed=1)
    for clip in ds.clips:
        i = clip.info
        assert np.sign(i["velocity"][0]) == -i["lane_direction"]
        assert abs(i["velocity"][0]) == pytest.approx(i["walking_speed"], rel=0.15)
    assert ds.clips[0].labels[0] == 1


def test_counterflow_lane_goes_with_the_footage(footage):
    """The footage drifts left everywhere: a lane going right would have the whole footage against it."""
    ds = make_composite("counterflow", footage, n_clips=2, n_frames=90, seed=1)
    assert {c.info["lane_direction"] for c in ds.clips} == {-1.0}  # (the drift: -1 px/frame in x)
    assert len({c.info["lane_y"] for c in ds.clips}) == 1  # one lane for the camera
    assert all(c.info["lane_against"] == 0.0 for c in ds.clips)


def test_quiet_lane_avoids_the_band_walked_against(rng):
    """Two halves of a real texture drifting 1 px/frame, the top one right, the bottom one left (known motion):
    the lane lies inside one half, going its way, wherever it is drawn."""
    from skimage import data

    tex = data.camera()
    T, H, W = 40, 144, 256
    frames = np.zeros((T, H, W), np.uint8)
    for t in range(T):
        frames[t, :72] = tex[100:172, 200 - t:456 - t]
        frames[t, 72:] = tex[300:372, 100 + t:356 + t]
    for seed in range(4):
        y, d, against = quiet_lane([frames], [1.0], np.random.default_rng(seed))
        if d > 0:  # going right: within the top half
            assert y + LANE_MARGIN <= 72
        else:
            assert y - LANE_MARGIN >= 72
        assert against == [0.0]


def test_walker_uturn_turns_back_on_a_half_circle(footage):
    ds = make_composite("walker_uturn", footage, n_clips=2, n_frames=120, seed=3)
    first, second = ds.clips
    assert first.info["present_from_start"] and first.labels[0] == 1 and first.info["turn_start"] < 0
    assert not second.info["present_from_start"] and second.labels[0] == 0
    assert 0.3 * 120 <= second.info["turn_start"] <= 0.55 * 120
    for clip in ds.clips:
        i = clip.info
        tr = i["track"].astype(float)
        c, r, d = np.array(i["turn_center"]), i["turn_radius"], i["lane_direction"]
        assert r == 20.0 and i["speed"] == pytest.approx(DRIFT, rel=0.2)
        # labels: abnormal exactly where the step from the frame before starts on the half circle about the turn
        # centre (geometry of the track; frame i's flow is the motion from frame i - 1)
        on_circle = np.abs(np.hypot(*(tr - c).T) - r) < 1e-3
        np.testing.assert_array_equal(clip.labels, np.r_[on_circle[:1], on_circle[:-1]].astype(np.int8))
        # with the first lane before the arc, with the other lane (the other way) after it
        step = np.diff(tr, axis=0)
        ts, te = i["turn_start"], i["turn_end"]
        pre, post = step[: max(ts, 0)], step[te:]
        assert np.allclose(pre[:, 1], 0, atol=1e-4) and np.allclose(pre[:, 0], d * i["speed"], rtol=1e-3)
        assert np.allclose(post[:, 1], 0, atol=1e-4) and np.allclose(post[:, 0], -d * i["speed"], rtol=1e-3)
        assert np.allclose(tr[te:, 1], 2 * c[1] - i["lane_y"][0], atol=1e-3) and i["lane_y"][1] == pytest.approx(
            2 * c[1] - i["lane_y"][0])
        # the sense of the turn: the cross product of position about the centre and velocity (image axes)
        on = np.flatnonzero(clip.labels[1:])  # the frames before the labelled ones: their step lies on the arc
        cross = (tr[on, 0] - c[0]) * step[on, 1] - (tr[on, 1] - c[1]) * step[on, 0]
        assert np.all(np.sign(cross) == np.sign(i["angular_velocity"]))
        # Farneback (a 7-px window: the walker is 13-19 px wide) on the written frames, at the walker over
        # the middle half of its arc: its own turning velocity, not the drift
        err = []
        for t in on[len(on) // 4: 3 * len(on) // 4]:
            f = cv2.calcOpticalFlowFarneback(clip.frames[t], clip.frames[t + 1], None, 0.5, 3, 7, 3, 5, 1.2, 0)
            x, y = int(round(tr[t, 0])), int(round(tr[t, 1]))
            err.append(np.hypot(*(np.median(f[y - 3:y + 4, x - 3:x + 4].reshape(-1, 2), axis=0) - step[t])))
        assert np.median(err) < 0.35 * i["speed"]


def test_errors(footage, tmp_path):
    with pytest.raises(InputError, match="--background"):
        make_composite("walkway", None)
    with pytest.raises(InputError, match="does not exist"):
        make_composite("walkway", tmp_path / "nope.avi")
    with pytest.raises(InputError, match="too few"):
        make_composite("walkway", footage, n_clips=3, n_frames=100)
    with pytest.raises(FlowPortraitError, match="unknown composite"):
        make_composite("parade", footage)
    from flowportrait.cli.main import _register_commands, cli

    _register_commands()
    r = CliRunner().invoke(cli, ["synth", "walkway", "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and r.output.startswith("error: ") and len(r.output.strip().splitlines()) == 1
    r = CliRunner().invoke(cli, ["synth", "uturn", "--out", str(tmp_path / "o"), "--background", str(footage)])
    assert r.exit_code == 2 and "(walkway, counterflow, walker_uturn) only" in r.output


def test_cli_writes_a_dataset_evaluate_reads(footage, tmp_path):
    from flowportrait.cli.main import _register_commands, cli

    _register_commands()
    r = CliRunner().invoke(cli, ["synth", "walkway", "--background", str(footage), "--out", str(tmp_path / "w"),
                                 "--clips", "2", "--frames", "100"], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    assert "evaluate csv" in r.output
    rows = list(csv.DictReader(open(tmp_path / "w" / "labels.csv")))
    assert len(rows) == 200 and {x["video"] for x in rows} == {"clip01.avi", "clip02.avi"}


def test_ucsd_layout_round_trips_through_the_official_format(footage, tmp_path):
    from flowportrait.evaluate.datasets import load_ucsd

    ds = make_composite("walkway", footage, n_clips=2, n_frames=100, seed=2)
    paths = write_composite(ds, tmp_path / "u", layout="ucsd")
    text = paths["labels"].read_text().splitlines()
    assert text[0] == "TestVideoFile = {};" and len(text) == 3
    assert all(t.startswith("TestVideoFile{end+1}.gt_frame = [") for t in text[1:])
    seqs = load_ucsd(tmp_path / "u")
    assert [s.name for s in seqs] == ["Test001", "Test002"]
    for s, c in zip(seqs, ds.clips):
        np.testing.assert_array_equal(s.labels, c.labels)
        frame = cv2.imread(str(s.sources[0] / "010.tif"), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(frame, c.frames[9])  # lossless
    # the first clip's bike is in view from frame 1: its .m list starts at 1
    assert text[1].startswith("TestVideoFile{end+1}.gt_frame = [1:")
