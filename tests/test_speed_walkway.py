"""The ``speed`` criterion on real footage: a fast object in view from the first frame is still seen.

Truth comes from outside the detector: real frames of the CUHK Avenue training
footage (``../shared/data/avenue-normal``), whose walking speed is measured on
the frames themselves (the 90th percentile of the moving pixels' Farneback
flow, :func:`~flowportrait.synthetic.composites.walking_speed`), and a real
texture patch (a crop of a scikit-image photograph) pasted onto them, moving at
2.5 or 3.5 times that speed from the first frame to the last. With the default
preset and no training (the reference, learnt from these very frames, holds the
patch in every frame), the speed criterion must rank the patch at 2.5 times far
above the same frames without it, and flag it at 3.5 times (the criterion
compares the fastest spot with the fastest *other* spot, a fast walker, so 2.5
walking speeds sit just below its threshold); without it, nothing is flagged.
"""

from __future__ import annotations

import numpy as np
import pytest

from flowportrait.detect.detector import Detector
from flowportrait.detect.presets import get_preset
from flowportrait.synthetic.composites import _bike_sprite, walking_speed
from flowportrait.synthetic.scenes import _composite

pytestmark = pytest.mark.data

T = 80  # frames (3.2 s at 25 fps: past the 2 s warm-up)


def _run(frames, fps):
    det = Detector(get_preset("default"), fps=fps)
    res = list(det.run(frames))
    return np.array([r.anomaly for r in res]), np.array([r.components["speed"] for r in res])


def _with_patch(frames, v, ratio):
    """The frames with a real texture patch crossing them at ``ratio`` walking speeds, in view throughout."""
    sprite = _bike_sprite(np.random.default_rng(1), 27, 35)
    heading = 0.3  # rad, down and to the right; back along the same line at the frame's edge
    d = ratio * v * np.arange(T)
    span = 250.0 / np.cos(heading)  # x from 30 to 280
    along = np.abs((d + span) % (2 * span) - span)  # a triangle wave: there and back
    x, y = 30.0 + along * np.cos(heading), 50.0 + along * np.sin(heading)
    out = frames.astype(np.float32)
    for t in range(T):
        _composite(out[t], sprite, x[t], y[t], heading)
    return _noisy(out)


def _noisy(f):
    rng = np.random.default_rng(0)
    return np.clip(np.rint(f + rng.standard_normal(f.shape)), 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def footage(avenue_frames):
    frames, fps = avenue_frames("train10.avi", 600, T)
    v = walking_speed(frames)
    assert 0.3 < v < 3.0  # px/frame: people walking in 320x180 Avenue frames
    plain = _run(_noisy(frames.astype(np.float32)), fps)
    return frames, fps, v, plain


def test_same_footage_without_a_patch_raises_nothing(footage):
    _, _, _, (a, speed) = footage
    assert a.sum() == 0
    assert speed.max() < 1.0


def test_patch_at_2_5_walking_speeds_from_the_first_frame_stands_out(footage):
    """The reference is learnt from frames that all hold the patch: the criterion must still rank it."""
    frames, fps, v, (_, plain) = footage
    _, speed = _run(_with_patch(frames, v, 2.5), fps)
    # from the first frames on (before any reference exists) and throughout
    assert np.median(speed[1:]) > plain.max()
    assert np.median(speed[1:]) > 3.0 * np.median(plain[1:])


def test_patch_at_3_5_walking_speeds_from_the_first_frame_is_flagged(footage):
    frames, fps, v, _ = footage
    a, speed = _run(_with_patch(frames, v, 3.5), fps)
    assert np.median(speed[1:]) > 1.0
    warm = int(round(get_preset("default").warmup_s * fps))  # decisions start after the warm-up
    assert a[warm + 10:].mean() > 0.8
