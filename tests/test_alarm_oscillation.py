"""Motion that goes nowhere raises no alarm; the same motion going somewhere does.

Truth comes from the construction: real frames of the CUHK Avenue training
footage (``../shared/data/avenue-normal``, ordinary walkers) with a large real
texture patch (a crop of a scikit-image photograph) that appears after the
warm-up and then either *waves in place* (back and forth twice a second, like a
hand waved in front of the lens or a branch in the wind) or *translates*
across the scene, both at a peak speed of four times the footage's measured
walking speed. Both raise the magnitude and speed criteria far above 1 (the
score ranks both above the footage); only the translating patch may raise the
alarm, since over the span the alarm's decision rests on
(``smooth_s + confirm_s``) the waving patch's cells travel a path whose net
displacement is a small share (:data:`~flowportrait.detect.scene.TRANSLATION_SHARE`).
Without that rule (share 0) the waving patch raises an alarm too.
"""

from __future__ import annotations

import numpy as np
import pytest

import flowportrait.detect.scene as scene
from flowportrait.detect.detector import Detector
from flowportrait.detect.presets import get_preset
from flowportrait.synthetic.composites import _bike_sprite, walking_speed
from flowportrait.synthetic.scenes import _composite

pytestmark = [pytest.mark.data, pytest.mark.slow]

T, START = 150, 60  # 6 s at 25 fps; the patch from 2.4 s on (after the 2 s warm-up)
PERIOD = 12  # frames: the waving patch goes back and forth about twice a second


@pytest.fixture(scope="module")
def footage(avenue_frames):
    frames, fps = avenue_frames("train11.avi", 200, T)
    return frames, walking_speed(frames), fps


def _clip(footage, x_of_t):
    frames, _, fps = footage
    sprite = _bike_sprite(np.random.default_rng(3), 60, 80)
    out = frames.astype(np.float32)
    for k in range(START, T):
        _composite(out[k], sprite, x_of_t(k - START), 90.0)
    rng = np.random.default_rng(1)
    out = np.clip(np.rint(out + rng.standard_normal(out.shape)), 0, 255).astype(np.uint8)
    det = Detector(get_preset("default"), fps=fps)
    flows = [det.flow_method(out[k - 1], out[k]) for k in range(1, T)]
    return out, flows, fps


@pytest.fixture(scope="module")
def waving(footage):
    v = footage[1]
    amp = 4.0 * v * PERIOD / (2 * np.pi)  # peak speed: 4 walking speeds
    return _clip(footage, lambda t: 160 + amp * np.sin(2 * np.pi * t / PERIOD))


@pytest.fixture(scope="module")
def passing(footage):
    v = footage[1]
    return _clip(footage, lambda t: 50 + 4.0 * v * t)  # 4 walking speeds, left to right


def _run(clip, share=None, monkeypatch=None):
    frames, flows, fps = clip
    if share is not None:
        monkeypatch.setattr(scene, "TRANSLATION_SHARE", share)
    det = Detector(get_preset("default"), fps=fps)
    res = [det.zero_frame()] + [det.update_flow(f, frames=(frames[k], frames[k + 1])) for k, f in enumerate(flows)]
    comps = [r.components for r in res]
    return (np.array([r.score for r in res]), np.array([r.anomaly for r in res], bool),
            np.array([c.get("translation", np.nan) for c in comps]))


def test_motion_waving_in_place_raises_no_alarm(waving):
    s, a, share = _run(waving)
    fps = waving[2]
    # the patch is strong evidence against the reference: it ranks above every frame of the footage ...
    assert np.median(s[START + 10:]) > max(1.0, s[int(2 * fps):START].max())
    # ... but its motion goes nowhere, so it raises no alarm
    assert np.nanmedian(share[START + 20:]) < scene.TRANSLATION_SHARE
    assert not a.any()


def test_without_the_rule_the_waving_patch_raises_an_alarm(waving, monkeypatch):
    _, a, _ = _run(waving, share=0.0, monkeypatch=monkeypatch)
    assert a[START:].any()


def test_the_same_motion_going_somewhere_raises_the_alarm(passing):
    s, a, share = _run(passing)
    fps = passing[2]
    assert not a[:START].any()
    on = np.flatnonzero(a)
    assert on.size and START <= on[0] <= START + fps  # seen when it appears
    assert np.nanmedian(share[START + 20:START + 60]) >= scene.TRANSLATION_SHARE
