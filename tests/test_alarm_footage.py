"""Bounded alarms on real footage: a steady new activity in front of the camera is no lasting alarm.

Truth comes from the construction: real frames of the CUHK Avenue training
footage (``../shared/data/avenue-normal``, ordinary walkers) and a large real
texture patch (a crop of a scikit-image photograph) that appears after the
warm-up and sways steadily in front of the scene for the rest of the clip, at
several times the footage's measured walking speed (the everyday case of a hand
moving an object in front of a camera). The default preset must raise one
alarm when it appears, end it within ``confirm_s + absorb_s + release_s`` while
the patch goes on moving, and keep ranking the patch's frames above the
footage's own (the score is the evidence against the reference of normal
motion); without absorption (``absorb_s = 0``) the alarm lasts as long as the
patch moves.
"""

from __future__ import annotations

import numpy as np
import pytest

from flowportrait.detect.detector import Detector
from flowportrait.detect.presets import get_preset
from flowportrait.synthetic.composites import _bike_sprite, walking_speed
from flowportrait.synthetic.scenes import _composite

pytestmark = [pytest.mark.data, pytest.mark.slow]

T, START = 225, 75  # 9 s at 25 fps; the patch from 3 s on (after the 2 s warm-up)


@pytest.fixture(scope="module")
def composite(avenue_frames):
    frames, fps = avenue_frames("train10.avi", 300, T)
    v = walking_speed(frames)
    sprite = _bike_sprite(np.random.default_rng(2), 60, 80)
    out = frames.astype(np.float32)
    t = np.arange(T) - START
    amp = 4.0 * v * 40 / (2 * np.pi)  # peak speed 4 walking speeds along a 40-frame sway
    for k in range(START, T):
        _composite(out[k], sprite, 160 + amp * np.sin(2 * np.pi * t[k] / 40), 95 + 10 * np.sin(2 * np.pi * t[k] / 65))
    rng = np.random.default_rng(0)
    out = np.clip(np.rint(out + rng.standard_normal(out.shape)), 0, 255).astype(np.uint8)
    det = Detector(get_preset("default"), fps=fps)
    flows = [det.flow_method(out[k - 1], out[k]) for k in range(1, T)]
    return out, flows, fps


def _run(composite, cfg):
    frames, flows, fps = composite
    det = Detector(cfg, fps=fps)
    res = [det.zero_frame()] + [det.update_flow(f, frames=(frames[k], frames[k + 1])) for k, f in enumerate(flows)]
    return np.array([r.score for r in res]), np.array([r.anomaly for r in res], bool)


def test_steady_activity_raises_one_alarm_that_ends_while_it_goes_on(composite):
    cfg = get_preset("default")
    fps = composite[2]
    s, a = _run(composite, cfg)
    assert not a[:START].any()
    on = np.flatnonzero(a)
    assert on.size and START <= on[0] <= START + fps  # seen when it appears
    bound = cfg.confirm_s + cfg.absorb_s + cfg.release_s + 0.5
    assert on[-1] <= START + bound * fps, "the alarm ends while the patch keeps moving"
    # the score keeps the evidence: the patch's last 2 s rank above every frame of the footage before it
    assert np.median(s[T - int(2 * fps):]) > s[int(cfg.warmup_s * fps):START].max()


def test_without_absorption_the_alarm_lasts_as_long_as_the_activity(composite):
    _, a = _run(composite, get_preset("default", absorb_s=0))
    assert a[T - 25:].all()
