"""The ``vehicle`` preset: turns and portrait breaks of a moving camera, on flows of known rigid motion."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from flowportrait.detect.detector import Detector
from flowportrait.detect.output import ResultWriter
from flowportrait.detect.presets import get_preset
from flowportrait.detect.vehicle import EGOMOTION_COLUMNS
from test_egomotion import F, _depth, _foe, _rigid_flow, _rot

FPS = 10.0


def _run(flows, **overrides):
    det = Detector(get_preset("vehicle", focal=F, **overrides), fps=FPS)
    out = [det.zero_frame()]
    out += [det.update_flow(f) for f in flows]
    return det, out


def test_the_preset_is_registered_and_validated():
    cfg = get_preset("vehicle")
    assert cfg.scorer == "vehicle" and cfg.flow == "dis"
    with pytest.raises(ValueError, match="turn_rate"):
        get_preset("vehicle", turn_rate=0)
    with pytest.raises(ValueError, match="focal"):
        get_preset("vehicle", focal=-3.0)


def test_vehicle_runs_take_dis_medium_unless_told():
    from flowportrait.detect.vehicle import vehicle_flow_params

    v, d = get_preset("vehicle"), get_preset("default")
    assert vehicle_flow_params(v, "dis") == {"preset": "medium"}
    assert vehicle_flow_params(v, "dis", {"preset": "fast"}) == {"preset": "fast"}
    assert vehicle_flow_params(v, "farneback") == {}
    assert vehicle_flow_params(d, "dis") == {}


def test_driving_straight_is_normal_and_a_turn_is_an_event():
    Z = _depth()
    straight = _rigid_flow(np.eye(3), (0.0, 0.0, 1.0), Z)
    yaw = math.radians(2.0)  # 20 deg/s at 10 fps: twice the default turn_rate
    turning = _rigid_flow(_rot(0.0, yaw, 0.0), (0.0, 0.0, 1.0), Z)
    _, res = _run([straight] * 6 + [turning] * 4 + [straight] * 2)
    calm, turn = res[1:7], res[7:11]
    assert not any(r.anomaly for r in calm)
    assert max(r.components["turn"] for r in calm) < 0.05
    assert all(r.anomaly for r in turn)
    assert not any(r.anomaly for r in res[11:])  # the turn ends with the rotation
    for r in turn:
        assert r.components["turn"] == pytest.approx(math.degrees(yaw) * FPS / 10.0, rel=0.05)
        ego = r.features.egomotion
        # the detector assumes the principal point at the image centre, 2.6 px from the true one
        assert np.hypot(*(ego.foe - _foe((0, 0, 1)))) < 15


def test_an_overtaking_car_breaks_the_portrait():
    Z = _depth()
    base = _rigid_flow(np.eye(3), (0.0, 0.0, 1.0), Z)
    car = base.copy()
    # a car in the right lane pulling ahead: its image moves towards the FOE (left and up), against the field
    car[150:230, 230:310] = (-3.0, -1.0)
    det, res = _run([base] * 5 + [car] * 5)
    assert not any(r.anomaly for r in res[1:6])
    late = res[-1]
    assert late.anomaly and late.components["portrait_break"] >= 1.0
    assert late.components["turn"] < 0.05
    rects = late.features.window_rects
    flagged = rects[late.window_changed]
    assert len(flagged) >= 1
    # every flagged window overlaps the car
    assert all((x < 310 and x + w > 230 and y < 230 and y + h > 150) for x, y, w, h in flagged)
    # one frame of it is not enough (smoothed over smooth_s)
    _, res1 = _run([base] * 5 + [car] + [base] * 2)
    assert not res1[6].anomaly


def test_a_standing_camera_that_pans_has_no_foe_and_no_break():
    Z = _depth()
    pan = _rigid_flow(_rot(0.0, math.radians(0.5), 0.0), (0.0, 0.0, 0.0), Z)  # 5 deg/s, under turn_rate
    _, res = _run([pan] * 5)
    for r in res[1:]:
        ego = r.features.egomotion
        assert not ego.translating and np.isnan(ego.foe).all()
        assert r.components["portrait_break"] == 0.0 and r.components["foe_shift"] == 0.0
        assert r.components["turn"] == pytest.approx(0.5, rel=0.05)
        assert not r.anomaly


def test_frames_csv_gets_the_camera_motion_columns(tmp_path):
    Z = _depth()
    flows = [_rigid_flow(_rot(0.0, math.radians(1.0), 0.0), (0.0, 0.0, 1.0), Z)] * 3
    det, res = _run(flows)
    w = ResultWriter(tmp_path, det.component_names, windows=False, egomotion=True, position_scale=(0.5, 0.5))
    for r in res:
        w.write(r)
    w.close()
    rows = list(csv.DictReader(open(tmp_path / "frames.csv")))
    assert set(EGOMOTION_COLUMNS) <= set(rows[0])
    assert rows[0]["foe_x"] == "" and rows[0]["yaw_rate"] == ""
    ego = res[-1].features.egomotion
    assert float(rows[-1]["yaw_rate"]) == pytest.approx(math.radians(1.0), abs=1e-4)
    # positions written in the pixels of the frame twice as large
    assert float(rows[-1]["foe_x"]) == pytest.approx((ego.foe[0] + 0.5) * 2 - 0.5, abs=1e-3)
