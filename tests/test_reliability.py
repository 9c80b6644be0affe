"""The flow's photometric check and the shot-cut rule built on it (detect._reliability, detect.scene).

Truth from construction: real photographs (scikit-image) moved by known shifts, and a
stream that switches from one photograph to another at a known frame.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from flowportrait.detect import Detector, get_preset
from flowportrait.detect._reliability import CUT_MIN_GREY, CutRule, flow_residual

FPS = 25.0
SIZE = (160, 120)


@pytest.fixture(scope="module")
def photos():
    from skimage import data

    def grey(img):
        img = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
        return np.ascontiguousarray(img)

    return grey(data.camera()), grey(data.astronaut())


def _view(img, x, y, size=SIZE):
    M = np.float32([[1, 0, -x], [0, 1, -y]])
    return cv2.warpAffine(img, M, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT101)


def test_the_true_flow_explains_the_change_and_no_flow_explains_none(photos):
    cam = photos[0]
    a, b = _view(cam, 200, 150), _view(cam, 197, 151)  # the content moves 3 px right, 1 px up
    true = np.zeros((SIZE[1], SIZE[0], 2), np.float32)
    true[..., 0], true[..., 1] = 3.0, -1.0
    change, unexplained, share = flow_residual(a, b, true)
    assert change > 5.0  # a textured photograph changes by several grey levels
    # what is left is the coarse resampling's interpolation error
    assert unexplained < 0.5 * change and share < 0.5
    c0, u0, s0 = flow_residual(a, b, np.zeros_like(true))
    assert c0 == pytest.approx(change) and u0 == pytest.approx(c0) and s0 == pytest.approx(1.0)
    wrong = -true  # the opposite motion explains less than none
    assert flow_residual(a, b, wrong)[1] > u0
    # masked pixels (NaN flow) are left out; all masked: unknown
    half = true.copy()
    half[:, : SIZE[0] // 2] = np.nan
    assert flow_residual(a, b, half)[1] < 0.5 * change
    assert np.isnan(flow_residual(a, b, np.full_like(true, np.nan))).all()


def test_cut_rule_needs_a_large_unexplained_change_that_falls_back():
    rule = CutRule()
    r = lambda u: np.array([u, u, 0.9])  # noqa: E731
    # a keyframe's refresh of a still view: 5x its neighbours but a grey level or two
    assert not any(rule.update(r(u)) for u in (0.3, 0.3, 1.5, 0.3, 0.3))
    # a sustained large unexplained change (no spike) is not a cut either
    assert not any(rule.update(r(u)) for u in (20.0, 30.0, 40.0, 35.0, 30.0))
    rule.reset()
    out = [rule.update(r(u)) for u in (2.0, 2.0, 5 * CUT_MIN_GREY, 2.0, 2.0)]
    assert out == [False, False, False, True, False]  # one frame late


def test_a_shot_cut_between_two_photographs_relearns_and_raises_nothing(photos):
    """A slow pan over one photograph, a cut to another (at a known frame), a slow pan over it."""
    cam, astro = photos
    n1, n2 = 70, 50
    frames = [_view(cam, 100 + 0.6 * t, 80 + 0.2 * t) for t in range(n1)]
    frames += [_view(astro, 150 + 0.6 * t, 120 - 0.3 * t) for t in range(n2)]
    det = Detector("default", fps=FPS)
    res = [det.update(f) for f in frames]
    cuts = [r.frame for r in res if r.components["shot_cut"]]
    assert cuts == [n1 + 1]  # the flow from frame n1 - 1 to n1 spans the cut; known one frame later
    assert not any(r.anomaly for r in res)
    # the frame across the cut is the one the flow does not explain
    u = np.array([r.features.flow_residual[1] for r in res[1:]])
    assert int(np.argmax(u)) + 1 == n1 and u[n1 - 1] > CUT_MIN_GREY
    # the same stream fed as flows without their frames has no photometric check
    det2 = Detector("default", fps=FPS)
    det2.zero_frame()
    fm = det2.flow_method
    r2 = det2.update_flow(fm(frames[0], frames[1]))
    assert np.isnan(r2.components["flow_unexplained"]) and r2.features.flow_residual is None


def test_a_real_anomaly_after_a_cut_is_still_flagged(photos):
    """After the cut the reference is relearnt from the new view; a patch that then races across it
    (6x the pan's speed, from a known frame) is flagged, the cut itself is not."""
    cam, astro = photos
    n1, n2, onset = 50, 100, 110
    cfg = get_preset("default")
    frames = [_view(cam, 100 + 0.5 * t, 80) for t in range(n1)]
    patch = cv2.resize(np.ascontiguousarray(cam[200:300, 200:300]), (28, 28))
    for t in range(n2):
        f = _view(astro, 150, 120).copy()  # a still view ...
        if n1 + t >= onset:  # ... that a textured patch crosses at 4 px / frame
            x = 4 * (n1 + t - onset)
            if x + 28 <= SIZE[0]:
                f[40:68, x:x + 28] = patch
        frames.append(f)
    det = Detector(cfg, fps=FPS)
    res = [det.update(f) for f in frames]
    a = np.array([r.anomaly for r in res], bool)
    assert [r.frame for r in res if r.components["shot_cut"]] == [n1 + 1]
    assert not a[:onset].any(), np.flatnonzero(a[:onset])
    assert a[onset:].any()
