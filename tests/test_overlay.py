"""The overlay video (viz.overlay): sizes, frame counts, and that it shows what is there.

Truth comes from the construction: a flow that is an exact saddle ``v = A (p - c)``
inside one window (and zero elsewhere) must show that window in the saddle
colour, the other windows in the still colour, and the critical point at ``c``;
frame 0 (no flow yet) must be the plain upscaled input.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from skimage.data import camera

from flowportrait.classify import PORTRAIT_TYPES
from flowportrait.detect import Detector
from flowportrait.errors import FlowPortraitError
from flowportrait.synthetic.fields import affine_field
from flowportrait.viz.overlay import TYPE_COLORS, OverlayWriter, render_overlay

H, W = 240, 320
SCALE = 2


def _bgr(name):
    r, g, b = TYPE_COLORS[name]
    return np.array([b, g, r], np.uint8)


@pytest.fixture(scope="module")
def frame() -> np.ndarray:
    return cv2.resize(camera(), (W, H), interpolation=cv2.INTER_AREA)


@pytest.fixture(scope="module")
def saddle_case():
    """Detector results for a flow that is a saddle in window (row 1, col 2), zero elsewhere."""
    det = Detector("default", fps=30)
    L = det.config.block * det.config.window  # window side in px
    assert det.config.stride == det.config.window
    x0, y0 = 2 * L, L
    c = np.array([x0 + L / 2 - 0.5, y0 + L / 2 - 0.5])
    A = np.array([[0.06, 0.0], [0.0, -0.06]])
    f = affine_field(A, -A @ c, (H, W))
    flow = np.zeros((H, W, 2), np.float32)
    flow[y0 : y0 + L, x0 : x0 + L] = f[y0 : y0 + L, x0 : x0 + L]
    results = [det.zero_frame()] + [det.update_flow(flow) for _ in range(4)]
    cols = W // L
    index = (y0 // L) * cols + x0 // L
    return {"results": results, "L": L, "rect": (x0, y0, L, L), "center": c, "index": index, "flow": flow}


def _outline_mask(rect, scale=SCALE, shape=(H * SCALE, W * SCALE)):
    x, y, w, h = rect
    m = np.zeros(shape, bool)
    xa, ya, xb, yb = x * scale, y * scale, (x + w) * scale - 1, (y + h) * scale - 1
    m[ya, xa : xb + 1] = m[yb, xa : xb + 1] = True
    m[ya : yb + 1, xa] = m[ya : yb + 1, xb] = True
    return m


def _plain(frame, scale=SCALE):
    return np.repeat(np.repeat(cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR), scale, 0), scale, 1)


def test_type_colors_cover_every_type_and_are_distinct():
    assert tuple(TYPE_COLORS) == PORTRAIT_TYPES
    assert len(set(TYPE_COLORS.values())) == len(PORTRAIT_TYPES)


def test_frame0_is_plain_upscaled_input(frame, saddle_case):
    r0 = saddle_case["results"][0]
    assert r0.features is None
    img = render_overlay(r0, frame, scale=SCALE)
    assert img.shape == (H * SCALE, W * SCALE, 3) and img.dtype == np.uint8
    np.testing.assert_array_equal(img, _plain(frame))


def test_saddle_window_drawn_in_saddle_colour(frame, saddle_case):
    res = saddle_case["results"][2]
    assert PORTRAIT_TYPES[int(res.features.type[saddle_case["index"]])] == "saddle"
    img = render_overlay(res, frame, scale=SCALE)
    assert img.shape == (H * SCALE, W * SCALE, 3)
    plain = _plain(frame)
    # the saddle window's outline: mostly exactly the saddle colour (arrows/markers may cross it)
    out = _outline_mask(saddle_case["rect"])
    is_saddle = (img[out] == _bgr("saddle")).all(1)
    assert is_saddle.mean() > 0.6
    # a still window far from it (top-left): outlined in the still colour, not tinted
    L = saddle_case["L"]
    out0 = _outline_mask((0, 0, L, L))
    assert ((img[out0] == _bgr("still")).all(1)).mean() > 0.6
    assert not ((img[out0] == _bgr("saddle")).all(1)).any()
    # the grid pixels differ from the plain input; the interior of a still window
    # (away from the score bar and the legend) does not
    assert np.abs(img[out].astype(int) - plain[out]).mean() > 20
    inner = np.zeros(img.shape[:2], bool)
    inner[L * SCALE + 4 : 2 * L * SCALE - 4, 4 : L * SCALE - 4] = True  # window (row 1, col 0), no motion there
    np.testing.assert_array_equal(img[inner], plain[inner])
    # the saddle window's interior is tinted towards orange: red up, blue down vs the input
    x, y, w, h = saddle_case["rect"]
    sl = (slice(y * SCALE + 2, (y + h) * SCALE - 2), slice(x * SCALE + 2, (x + w) * SCALE - 2))
    d = img[sl].astype(float).mean((0, 1)) - plain[sl].astype(float).mean((0, 1))
    assert d[2] > d[0] + 20  # BGR: R rises relative to B


def test_critical_point_marker_at_the_true_point(frame, saddle_case):
    res = saddle_case["results"][2]
    img = render_overlay(res, frame, scale=SCALE)
    cx, cy = (saddle_case["center"] + 0.5) * SCALE
    near = img[int(cy) - 2 : int(cy) + 3, int(cx) - 2 : int(cx) + 3].reshape(-1, 3)
    assert (near == _bgr("saddle")).all(1).sum() >= 5
    # and the detector put it there (within half a cell)
    np.testing.assert_allclose(res.features.critical_point[saddle_case["index"]], saddle_case["center"], atol=4)


def test_arrows_only_where_the_flow_moves(frame, saddle_case):
    from dataclasses import replace

    res = saddle_case["results"][2]
    img = render_overlay(res, frame, scale=SCALE, legend=False).astype(int)
    bare = render_overlay(replace(res, field=None), frame, scale=SCALE, legend=False).astype(int)
    diff = np.abs(img - bare).sum(-1) > 0  # the arrows, and nothing else
    x, y, w, h = saddle_case["rect"]
    assert diff[y * SCALE : (y + h) * SCALE, x * SCALE : (x + w) * SCALE].mean() > 0.03
    L = saddle_case["L"]
    assert not diff[L * SCALE :, : (2 * L - 16) * SCALE].any()  # still windows (2 cells off the saddle): no arrows


def test_score_bar_red_when_anomalous(frame, saddle_case):
    from dataclasses import replace

    res = saddle_case["results"][2]
    on = render_overlay(replace(res, anomaly=True, score=3.0), frame, scale=SCALE, score_max=3.0)
    off = render_overlay(replace(res, anomaly=False, score=0.0), frame, scale=SCALE, score_max=3.0)
    band = slice(0, 9 * SCALE + 4)
    red = np.array([40, 39, 214], np.uint8)  # ANOMALY_COLOR in BGR
    assert (on[band] == red).all(-1).sum() > 500
    assert (off[band] == red).all(-1).sum() == 0


def test_writer_video_size_count_and_content(tmp_path, frame, saddle_case):
    results = saddle_case["results"]
    path = tmp_path / "sub" / "overlay.mp4"
    with OverlayWriter(path, scale=SCALE, snapshots=[2]) as w:
        for r in results:
            w(r, frame)
    assert w.frames_written == len(results)
    assert w.path.exists() and w.path.suffix in (".mp4", ".avi")
    assert w.fps == pytest.approx(30.0)  # from the results' time_s
    assert set(w.snapshots) == {2}
    cap = cv2.VideoCapture(str(w.path))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    assert len(frames) == len(results)
    assert frames[0].shape == (H * SCALE, W * SCALE, 3)
    plain = _plain(frame).astype(int)
    out = _outline_mask(saddle_case["rect"])
    # frame 0 reads back as the plain input (up to the codec), frame 2 differs on the grid
    assert np.abs(frames[0].astype(int) - plain).mean() < 4
    assert np.abs(frames[2].astype(int)[out] - plain[out]).mean() > 20
    # and is close to what render_overlay drew
    assert np.abs(frames[2].astype(int) - w.snapshots[2].astype(int)).mean() < 6


def test_writer_flow_only_input(tmp_path, saddle_case):
    results = saddle_case["results"]
    with OverlayWriter(tmp_path / "overlay.mp4", fps=10, scale=1) as w:
        for r in results:
            w(r, None)
    assert w.frames_written == len(results)
    cap = cv2.VideoCapture(str(w.path))
    ok, first = cap.read()
    ok2, second = cap.read()
    assert ok and ok2 and first.shape == (H, W, 3)
    assert first.mean() < 5  # frame 0 of a flow input: nothing known yet, black
    # the colour-coded flow is white (zero flow) outside the saddle window
    assert second[5:70, 5:70].mean() > 200


def test_writer_close_is_idempotent_and_rejects_late_frames(tmp_path, frame, saddle_case):
    w = OverlayWriter(tmp_path / "o.mp4")
    w(saddle_case["results"][0], frame)
    w.close()
    w.close()
    assert w.frames_written == 1
    with pytest.raises(FlowPortraitError, match="closed"):
        w(saddle_case["results"][1], frame)


@pytest.mark.parametrize("kwargs", [{"scale": 0}, {"scale": 2.5}, {"fps": -1}, {"track_length": 0},
                                    {"score_max": 0}])
def test_writer_rejects_bad_options(tmp_path, kwargs):
    with pytest.raises(FlowPortraitError):
        OverlayWriter(tmp_path / "o.mp4", **kwargs)
