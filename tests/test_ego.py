"""Ego-motion compensation (detect/ego.py).

Truth: analytic affine flows of known ``A`` and ``b`` (a pan with a zoom), a
known independently moving object on top of them, and a static camera's field
where only a minority of the cells move.
"""

from __future__ import annotations

import numpy as np

from flowportrait.detect.ego import GATE_ON_S, GATE_S, EgoCompensator, compensate, estimate_ego_motion
from flowportrait.field import dominant_orientation

H, W = 240, 320
A_TRUE = np.array([[0.01, -0.004], [0.004, 0.01]])  # a slight zoom with a roll
B_TRUE = np.array([2.0, -1.0])  # and a pan


def affine_flow(A=A_TRUE, b=B_TRUE):
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    p = np.stack([xx, yy], -1)
    return (p @ A.T + b).astype(np.float32)


def field(flow):
    return dominant_orientation(flow, block=8, noise_threshold=0.05)


def test_a_moving_camera_is_recovered_and_removed():
    fld = field(affine_flow())
    ego = estimate_ego_motion(fld)
    assert ego.applied and ego.moving == 1.0 and ego.inliers > 0.95
    np.testing.assert_allclose(ego.A, A_TRUE, atol=1e-3)
    np.testing.assert_allclose(ego.b, B_TRUE, atol=0.2)
    res = compensate(fld, ego)
    assert res.magnitude.max() < 0.2 and res.weights.sum() < 0.05 * res.weights.size


def test_an_object_keeps_its_own_motion_after_compensation():
    flow = affine_flow()
    flow[96:160, 128:192] += np.array([3.0, 0.0], np.float32)  # 8 x 8 cells moving 3 px right relative to the scene
    fld = field(flow)
    ego = estimate_ego_motion(fld)
    assert ego.applied
    np.testing.assert_allclose(ego.A, A_TRUE, atol=2e-3)  # the object is an outlier of the robust fit
    res = compensate(fld, ego)
    inside = res.vectors[13:19, 17:23]  # cells well inside the object
    np.testing.assert_allclose(inside[..., 0], 3.0, atol=0.3)
    np.testing.assert_allclose(inside[..., 1], 0.0, atol=0.3)
    outside = np.ones(res.magnitude.shape, bool)
    outside[11:21, 15:25] = False
    assert np.median(res.magnitude[outside]) < 0.1


def test_a_static_camera_is_left_alone():
    """People running away from a point cover a minority of the frame: no camera motion."""
    flow = np.zeros((H, W, 2), np.float32)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    c = np.array([160.0, 120.0])
    blob = np.hypot(xx - c[0], yy - c[1]) < 70  # about 20 % of the frame, expanding
    flow[blob] = 0.05 * np.stack([xx - c[0], yy - c[1]], -1)[blob]
    fld = field(flow)
    ego = estimate_ego_motion(fld)
    assert not ego.applied and ego.moving < 0.5
    assert compensate(fld, ego) is fld


def test_the_streaming_decision_turns_on_and_off_with_the_camera():
    fps = 30.0
    comp = EgoCompensator(fps)
    still = field(np.zeros((H, W, 2), np.float32))
    moving = field(affine_flow())
    gate = round(GATE_S * fps)
    on = [comp.update(moving)[1].applied for _ in range(2 * gate)]
    assert all(on)  # a stream that starts with a moving camera is compensated from its first frame
    off = [comp.update(still)[1].applied for _ in range(2 * gate)]
    # the median over GATE_S switches it off: a few still frames do not, half the window does
    assert all(off[: gate // 2 - 1]) and not any(off[gate // 2 + 1:])
    again = [comp.update(moving)[1].applied for _ in range(2 * gate)]
    on = round(GATE_ON_S * fps)  # ... and the median over GATE_ON_S on again
    assert not any(again[: on // 2 - 1]) and all(again[on // 2 + 1:])
