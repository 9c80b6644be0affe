"""Synthetic labelled scenes: labels agree with the motion measured independently.

The truth here is OpenCV's Farneback flow and plain frame differences computed on
the generated frames, compared with the labels and the ground truth in ``info``.
"""

from __future__ import annotations

import csv
import json

import cv2
import numpy as np
import pytest

from flowportrait.errors import FlowPortraitError
from flowportrait.synthetic.scenes import SCENES, Scene, make_scene, write_scene


def farneback(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return cv2.calcOpticalFlowFarneback(a, b, None, 0.5, 3, 15, 3, 5, 1.2, 0)


def mean_speed(scene: Scene, t: int) -> float:
    f = farneback(scene.frames[t], scene.frames[t + 1])
    return float(np.hypot(f[..., 0], f[..., 1]).mean())


@pytest.fixture(scope="module")
def escape() -> Scene:
    return make_scene("escape", n_frames=150, seed=3)


@pytest.fixture(scope="module")
def uturn() -> Scene:
    return make_scene("uturn", n_frames=200, seed=1)


@pytest.fixture(scope="module")
def camera() -> Scene:
    return make_scene("camera_turn", n_frames=160, seed=2)


# ----------------------------------------------------------------------------- basics


@pytest.mark.parametrize("name", SCENES)
def test_shapes_dtypes_and_texture(name):
    s = make_scene(name, n_frames=60, size=(160, 120), seed=0, fps=25)
    assert s.name == name
    assert s.frames.shape == (60, 120, 160) and s.frames.dtype == np.uint8
    assert s.labels.shape == (60,) and s.labels.dtype == np.int8
    assert set(np.unique(s.labels)) == {0, 1}
    assert s.fps == 25.0 and s.size == (160, 120) and s.n_frames == 60
    # real texture, not a flat colour: every frame has contrast, high-pass detail too
    assert s.frames.reshape(60, -1).std(axis=1).min() > 6  # sensor noise alone: 2
    detail = np.abs(cv2.Laplacian(s.frames[0], cv2.CV_32F)).mean()
    assert detail > 3
    assert s.info["params"]["seed"] == 0


@pytest.mark.parametrize("name", SCENES)
def test_seed_reproducible(name):
    a = make_scene(name, n_frames=60, size=(128, 96), seed=7)
    b = make_scene(name, n_frames=60, size=(128, 96), seed=7)
    c = make_scene(name, n_frames=60, size=(128, 96), seed=8)
    np.testing.assert_array_equal(a.frames, b.frames)
    np.testing.assert_array_equal(a.labels, b.labels)
    assert np.abs(a.frames.astype(int) - c.frames.astype(int)).mean() > 5


def test_default_size_and_length():
    s = make_scene("camera_turn")
    assert s.frames.shape == (240, 240, 320)
    assert s.fps == 30.0


def test_frames_are_read_only(escape):
    with pytest.raises(ValueError):
        escape.frames[0, 0, 0] = 1


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"name": "riot"}, "valid names are: escape, uturn, camera_turn"),
        ({"name": "escape", "n_frames": 10}, "n_frames"),
        ({"name": "escape", "n_frames": 100.0}, "n_frames"),
        ({"name": "escape", "size": (64, 48)}, "size"),
        ({"name": "escape", "size": 320}, "size"),
        ({"name": "escape", "fps": 0}, "fps"),
        ({"name": "escape", "seed": -1}, "seed"),
    ],
)
def test_bad_arguments(kwargs, match):
    name = kwargs.pop("name")
    with pytest.raises(FlowPortraitError, match=match):
        make_scene(name, **kwargs)


def test_generator_seed_accepted():
    s = make_scene("uturn", n_frames=60, size=(128, 96), seed=np.random.default_rng(5))
    assert s.info["params"]["seed"] is None


# ----------------------------------------------------------------------------- escape


def test_escape_labels_follow_onset(escape):
    onset = escape.info["onset"]
    assert 0.5 * 150 < onset < 0.7 * 150
    assert np.all(escape.labels[:onset] == 0) and np.all(escape.labels[onset:] == 1)
    assert 15 <= escape.info["n_walkers"] <= 25
    assert escape.info["tracks"].shape == (150, escape.info["n_walkers"], 2)


def test_escape_motion_matches_labels(escape):
    onset, empty = escape.info["onset"], escape.info["empty_from"]
    normal = np.mean([mean_speed(escape, t) for t in (20, 50, onset - 10)])
    running = np.mean([mean_speed(escape, t) for t in (onset + 2, onset + 6)])
    assert running > 3 * normal
    # the crowd leaves: scene empty (near-static) at the end, stiller than the milling
    assert empty < escape.n_frames - 5
    still = mean_speed(escape, escape.n_frames - 2)
    assert still < 0.6 * normal
    # frame differences tell the same story
    d = np.abs(np.diff(escape.frames.astype(np.int16), axis=0)).mean(axis=(1, 2))
    assert d[onset : onset + 10].mean() > 1.2 * d[10 : onset - 5].mean()
    assert d[empty + 1 :].mean() < d[10 : onset - 5].mean()


def test_escape_walkers_speeds(escape):
    tr = escape.info["tracks"]
    onset = escape.info["onset"]
    step = np.hypot(*np.diff(tr, axis=0).T).T  # (T-1, N)
    moving = step[: onset - 1][step[: onset - 1] > 0]
    assert 0.4 < np.median(moving) < 1.1
    assert np.median(step[onset + 4]) >= 2.9


# ----------------------------------------------------------------------------- uturn


def test_uturn_labels_window(uturn):
    i = uturn.info
    lab = np.flatnonzero(uturn.labels)
    # labelled by motion: the frames whose step from the frame before lies on the arc
    assert lab[0] == i["turn_start"] + 1 and lab[-1] == i["turn_end"]
    assert i["turn_end"] - i["turn_start"] == pytest.approx(np.pi / abs(i["angular_velocity"]), abs=1)
    # the turning vehicle's track: on the arc during the window, U-shaped
    tr = i["uturn_track"]
    r = np.hypot(*(tr[i["turn_start"] : i["turn_end"]] - i["turn_center"]).T)
    np.testing.assert_allclose(r, i["turn_radius"], atol=1e-3)
    assert tr[i["turn_start"] - 5, 0] < tr[i["turn_start"], 0]  # eastbound before
    assert tr[i["turn_end"] + 5, 0] < tr[i["turn_end"], 0]  # westbound after


def test_uturn_region_fits_center(uturn):
    """Farneback flow pooled over the turn fits v = A p + b with complex eigenvalues."""
    i = uturn.info
    x0, y0, x1, y1 = (int(round(v)) for v in i["turn_region"])
    yy, xx = np.mgrid[y0:y1, x0:x1]
    pts, vec = [], []
    for t in range(i["turn_start"] + 2, i["turn_end"] - 2, 3):
        f = farneback(uturn.frames[t], uturn.frames[t + 1])[y0:y1, x0:x1]
        m = np.hypot(f[..., 0], f[..., 1]) > 0.5
        pts.append(np.column_stack([xx[m], yy[m]]))
        vec.append(f[m])
    p, v = np.vstack(pts), np.vstack(vec)
    coef, *_ = np.linalg.lstsq(np.column_stack([p, np.ones(len(p))]), v, rcond=None)
    A, b = coef[:2].T, coef[2]
    tr, det = np.trace(A), np.linalg.det(A)
    rot = (A[1, 0] - A[0, 1]) / 2
    assert tr**2 - 4 * det < 0  # complex eigenvalues: spiral or center
    assert abs(rot) > 3 * abs(tr / 2)  # rotation dominates: center-like
    assert np.sign(rot) == np.sign(i["angular_velocity"]) == -1  # counter-clockwise
    p0 = -np.linalg.solve(A, b)
    assert x0 <= p0[0] <= x1 and y0 <= p0[1] <= y1
    # the affine model explains most of the measured motion (R^2)
    pred = np.column_stack([p, np.ones(len(p))]) @ coef
    r2 = 1 - ((v - pred) ** 2).sum() / ((v - v.mean(axis=0)) ** 2).sum()
    assert r2 > 0.5


def test_uturn_other_traffic_moves_straight(uturn):
    # some frame outside the turn has horizontal or vertical motion somewhere
    speeds = [mean_speed(uturn, t) for t in (10, 40, 170)]
    assert max(speeds) > 0.02


# ----------------------------------------------------------------------------- camera_turn


def _fit_foe(flow: np.ndarray, border: int = 16) -> tuple[np.ndarray, float]:
    """Least squares of v = s (p - foe) over the frame: vx = s x + bx, vy = s y + by."""
    h, w = flow.shape[:2]
    yy, xx = np.mgrid[border : h - border, border : w - border]
    x, y = xx.ravel(), yy.ravel()
    vx = flow[border : h - border, border : w - border, 0].ravel()
    vy = flow[border : h - border, border : w - border, 1].ravel()
    n = len(x)
    m = np.zeros((2 * n, 3))
    m[:n, 0], m[:n, 1] = x, 1
    m[n:, 0], m[n:, 2] = y, 1
    (s, bx, by), *_ = np.linalg.lstsq(m, np.concatenate([vx, vy]), rcond=None)
    return -np.array([bx, by]) / s, s


def test_camera_turn_foe_moves_as_info(camera):
    i = camera.info
    foe = i["foe"]
    assert foe.shape == (160, 2)
    mid = (i["turn_start"] + i["turn_end"]) // 2
    normal_t = (20, i["turn_start"] - 8, i["turn_end"] + 10)
    for t in normal_t + (mid,):
        est, s = _fit_foe(farneback(camera.frames[t], camera.frames[t + 1]))
        assert np.hypot(*(est - foe[t])) < 6, (t, est, foe[t])
        assert s == pytest.approx(i["expansion_rate"], rel=0.15)
    # the shift is sideways and large, and only inside the labelled window
    lab = camera.labels.astype(bool)
    assert np.flatnonzero(lab)[0] == i["turn_start"]
    assert abs(foe[mid, 0] - foe[20, 0]) > 90
    assert abs(foe[mid, 1] - foe[20, 1]) < 15
    centre = np.array([(320 - 1) / 2, (240 - 1) / 2])
    assert np.abs(foe[~lab] - centre).max() < 10


# ----------------------------------------------------------------------------- write_scene


@pytest.mark.parametrize("codec, tol", [("MJPG", 4.0), ("FFV1", 0.0)])
def test_write_scene_round_trip(tmp_path, codec, tol):
    s = make_scene("uturn", n_frames=60, size=(160, 120), seed=4)
    paths = write_scene(s, tmp_path / "out", codec=codec)
    assert set(paths) == {"video", "labels", "json"}
    cap = cv2.VideoCapture(str(paths["video"]))
    frames = []
    while True:
        ok, im = cap.read()
        if not ok:
            break
        frames.append(cv2.cvtColor(im, cv2.COLOR_BGR2GRAY) if im.ndim == 3 else im)
    cap.release()
    got = np.array(frames)
    assert got.shape == s.frames.shape
    assert np.abs(got.astype(float) - s.frames).mean() <= tol
    with paths["labels"].open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["frame", "label"]
    assert [int(r[1]) for r in rows[1:]] == s.labels.tolist()
    assert [int(r[0]) for r in rows[1:]] == list(range(60))
    doc = json.loads(paths["json"].read_text())
    assert doc["name"] == "uturn" and doc["n_frames"] == 60 and doc["size"] == [160, 120]
    assert doc["info"]["turn_start"] == s.info["turn_start"]
    assert len(doc["info"]["uturn_track"]) == 60
    assert doc["n_abnormal"] == int(s.labels.sum())


def test_write_scene_bad_codec(tmp_path):
    s = make_scene("escape", n_frames=60, size=(128, 96))
    with pytest.raises(FlowPortraitError, match="valid codecs are: MJPG, FFV1"):
        write_scene(s, tmp_path, codec="H264")
    with pytest.raises(FlowPortraitError, match="Scene"):
        write_scene(s.frames, tmp_path)
