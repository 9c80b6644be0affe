"""Camera rotation and focus of expansion from flow.

Truth comes from outside the estimator: flows rendered by projecting a known
depth map through a known rigid motion (written out here from the pinhole
equations), a real texture warped by a known rotation homography or an
expansion about a known point, and KITTI's ground-truth poses.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from flowportrait.egomotion import EgoMotion, estimate_egomotion, rotational_flow
from flowportrait.errors import FlowPortraitError, InputError

W, H = 320, 240
F = 300.0
PP = (161.3, 117.6)  # off-centre on purpose


def _rot(rx, ry, rz):
    """Rotation matrix of a rotation vector, by Rodrigues' formula written out (radians)."""
    w = np.array([rx, ry, rz], float)
    th = np.linalg.norm(w)
    if th == 0:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


def _depth():
    """A road scene: a ground plane 1.6 m below the camera up to 80 m, a wavy wall at 25-35 m above."""
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    Z = 25.0 + 5.0 * np.sin(xx / 23.0) + 3.0 * np.cos(yy / 17.0)
    below = yy - PP[1] > 1.0
    Z[below] = np.minimum(1.6 * F / (yy[below] - PP[1]), Z[below])
    return Z


def _rigid_flow(R, t, Z):
    """Exact flow of a static scene at depth Z seen by a camera moving by (R, t): P' = R^T (P - t)."""
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    P = np.stack([(xx - PP[0]) / F * Z, (yy - PP[1]) / F * Z, Z], -1)
    Q = (P - np.asarray(t)) @ R  # row-vector form of R^T (P - t)
    u = F * Q[..., 0] / Q[..., 2] + PP[0] - xx
    v = F * Q[..., 1] / Q[..., 2] + PP[1] - yy
    return np.stack([u, v], -1).astype(np.float32)


def _foe(t):
    return np.array([F * t[0] / t[2] + PP[0], F * t[1] / t[2] + PP[1]])


MOTIONS = [
    # (rotation vector rad/frame, translation m/frame)
    ((0.0, math.radians(2.0), 0.0), (0.0, 0.0, 1.0)),  # forward while turning right
    ((math.radians(0.5), 0.0, math.radians(0.3)), (0.0, 0.0, 0.8)),  # pitch and roll
    ((0.0, math.radians(-1.5), 0.0), (0.25, -0.05, 1.0)),  # left turn, FOE off-centre
    ((0.0, math.radians(1.0), 0.0), (0.0, 0.0, -0.7)),  # reversing: a focus of contraction
    ((math.radians(-0.2), math.radians(0.4), 0.0), (0.0, 0.0, 0.3)),  # slow
]


@pytest.mark.parametrize("omega, t", MOTIONS)
def test_exact_rigid_motion_is_recovered(omega, t):
    flow = _rigid_flow(_rot(*omega), t, _depth())
    ego = estimate_egomotion(flow, F, PP)
    assert isinstance(ego, EgoMotion) and ego.status == "ok"
    assert ego.translating
    assert ego.forward == (t[2] > 0)
    np.testing.assert_allclose(ego.foe, _foe(t), atol=0.5)
    np.testing.assert_allclose(ego.omega, omega, atol=math.radians(0.01))
    assert ego.yaw_rate == pytest.approx(omega[1], abs=math.radians(0.01))
    assert ego.pitch_rate == pytest.approx(omega[0], abs=math.radians(0.01))
    assert ego.roll_rate == pytest.approx(omega[2], abs=math.radians(0.01))


def test_noise_and_an_independently_moving_object(rng):
    omega, t = (0.0, math.radians(2.5), 0.0), (0.05, 0.0, 1.0)
    flow = _rigid_flow(_rot(*omega), t, _depth())
    flow += rng.normal(0, 0.3, flow.shape).astype(np.float32)
    flow[150:230, 200:300] = (6.0, -1.0)  # an overtaking car: 10 % of the frame against the camera's field
    ego = estimate_egomotion(flow, F, PP)
    assert ego.translating
    assert np.hypot(*(ego.foe - _foe(t))) < 3.0
    assert abs(ego.yaw_rate - omega[1]) < math.radians(0.05)
    # the car's cells are the outliers: their perpendicular residual is large
    car = (ego.positions[:, 0] > 205) & (ego.positions[:, 0] < 295) & (ego.positions[:, 1] > 155) & (
        ego.positions[:, 1] < 225)
    assert np.median(np.abs(ego.residual[car, 0])) > 5 * ego.sigma
    assert np.median(np.abs(ego.residual[~car, 0])) < 2 * ego.sigma


def test_pure_rotation_has_no_focus_of_expansion():
    omega = (math.radians(0.3), math.radians(-1.2), math.radians(0.2))
    flow = _rigid_flow(_rot(*omega), (0.0, 0.0, 0.0), _depth())
    ego = estimate_egomotion(flow, F, PP)
    assert not ego.translating
    assert ego.status == "no_translation"
    assert np.isnan(ego.foe).all()
    np.testing.assert_allclose(ego.omega, omega, atol=math.radians(0.01))


def test_rotational_flow_matches_the_projection():
    omega = (0.01, -0.02, 0.005)
    flow = rotational_flow((H, W), omega, F, PP)
    truth = _rigid_flow(_rot(*omega), (0.0, 0.0, 0.0), _depth())  # depth cancels for a pure rotation
    np.testing.assert_allclose(flow, truth, atol=1e-3)


def test_orientation_field_input_agrees_with_dense_flow():
    from flowportrait.field import dominant_orientation

    omega, t = (0.0, math.radians(1.0), 0.0), (0.0, 0.0, 1.0)
    flow = _rigid_flow(_rot(*omega), t, _depth())
    fld = dominant_orientation(flow, block=8, noise_threshold=0.05)
    ego = estimate_egomotion(fld, F, PP)
    assert np.hypot(*(ego.foe - _foe(t))) < 3.0
    assert abs(ego.yaw_rate - omega[1]) < math.radians(0.05)
    assert ego.grid_index is not None and ego.grid_index.max() < fld.shape[0] * fld.shape[1]


def test_mask_removes_cells():
    flow = _rigid_flow(np.eye(3), (0.0, 0.0, 1.0), _depth())
    mask = np.zeros((H, W), bool)
    mask[:, : W // 2] = True
    ego = estimate_egomotion(flow, F, PP, mask=mask)
    assert (ego.positions[:, 0] > W // 2 - 8).all()
    np.testing.assert_allclose(ego.foe, _foe((0, 0, 1)), atol=0.5)


# ------------------------------------------------------------ real texture, known warp
@pytest.fixture(scope="module")
def frame(texture):
    return cv2.resize(texture, (W, H), interpolation=cv2.INTER_AREA)


def _dis(a, b):
    from flowportrait.flow import get_method

    return get_method("dis", preset="medium")(a, b)


def test_real_texture_rotated_by_a_known_homography(frame):
    omega = (math.radians(0.2), math.radians(1.0), math.radians(-0.3))
    K = np.array([[F, 0, PP[0]], [0, F, PP[1]], [0, 0, 1]])
    Hm = K @ _rot(*omega).T @ np.linalg.inv(K)  # prev pixel p -> next pixel, a rotating camera
    nxt = cv2.warpPerspective(frame, Hm, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    flow = _dis(frame, nxt)
    border = np.ones((H, W), bool)
    border[16:-16, 16:-16] = False
    ego = estimate_egomotion(flow, F, PP, mask=border)
    assert not ego.translating
    np.testing.assert_allclose(ego.omega, omega, atol=math.radians(0.05))


def test_real_texture_two_depth_layers_expanding_and_turning(frame):
    """Two planes of the real texture at different depths, approached and turned past by a known motion.

    Each layer moves by the exact map of a camera that translates towards the
    FOE ``e`` (an expansion by the layer's ``s`` about ``e``) and then yaws
    (the rotation homography). A single plane would not do: for one depth a
    shift of the FOE and a small yaw make nearly the same flow.
    """
    foe = np.array([190.0, 100.0])
    omega = (0.0, math.radians(0.8), 0.0)
    K = np.array([[F, 0, PP[0]], [0, F, PP[1]], [0, 0, 1]])
    Hr = K @ _rot(*omega).T @ np.linalg.inv(K)
    layers = []
    for s in (1.015, 1.06):  # far (top), near (bottom)
        S = np.array([[s, 0, (1 - s) * foe[0]], [0, s, (1 - s) * foe[1]], [0, 0, 1]])
        layers.append(cv2.warpPerspective(frame, Hr @ S, (W, H), flags=cv2.INTER_LINEAR,
                                          borderMode=cv2.BORDER_REFLECT))
    nxt = np.where(np.arange(H)[:, None] < 120, layers[0], layers[1])
    flow = _dis(frame, nxt)
    border = np.ones((H, W), bool)
    border[16:-16, 16:-16] = False
    ego = estimate_egomotion(flow, F, PP, mask=border)
    assert ego.translating and ego.forward
    assert np.hypot(*(ego.foe - foe)) < 4.0
    assert abs(ego.yaw_rate - omega[1]) < math.radians(0.05)
    assert max(abs(ego.pitch_rate), abs(ego.roll_rate)) < math.radians(0.05)


# ------------------------------------------------------------ bad input
def test_too_few_cells_is_a_status_not_an_error():
    ego = estimate_egomotion(np.zeros((16, 16, 2), np.float32), 20.0)
    assert ego.status == "too_few_cells" and np.isnan(ego.foe).all() and ego.message


@pytest.mark.parametrize("kwargs, match", [
    (dict(focal=-1.0), "focal"),
    (dict(block=0), "block"),
    (dict(grid=(1, 5)), "grid"),
    (dict(principal_point=(1.0,)), "principal_point"),
    (dict(mask=np.zeros((3, 3), bool)), "mask"),
])
def test_bad_options_raise_one_line_errors(kwargs, match):
    with pytest.raises(FlowPortraitError, match=match):
        estimate_egomotion(np.zeros((H, W, 2), np.float32), **kwargs)


def test_bad_flow_raises():
    with pytest.raises(InputError):
        estimate_egomotion(np.zeros((H, W, 3), np.float32))


# ------------------------------------------------------------ real drive, ground-truth poses
@pytest.mark.data
def test_kitti_drive_against_poses(shared_data):
    root = shared_data / "kitti-odometry-00"
    if not root.is_dir():
        pytest.skip("kitti-odometry-00 not present")
    from flowportrait.flow import get_method

    poses = np.loadtxt(root / "poses.txt").reshape(-1, 3, 4)
    P0 = np.array(open(root / "calib.txt").read().split()[1:13], float).reshape(3, 4)
    fx, cx, cy = P0[0, 0], P0[0, 2], P0[1, 2]
    sw, sh = 414, 125  # a third of 1241x376
    sx, sy = sw / 1241, sh / 376
    dis = get_method("dis", preset="medium")
    errs, yaw_err = [], []
    for i in (46, 47, 48, 101, 102, 103, 110):  # straight, then inside the right turn
        a, b = (cv2.resize(cv2.imread(str(root / "image_0" / f"{k:06d}.png"), cv2.IMREAD_GRAYSCALE), (sw, sh),
                           interpolation=cv2.INTER_AREA) for k in (i - 1, i))
        ego = estimate_egomotion(dis(a, b), fx * sx, ((cx + 0.5) * sx - 0.5, (cy + 0.5) * sy - 0.5))
        R0, t0, R1, t1 = poses[i - 1][:, :3], poses[i - 1][:, 3], poses[i][:, :3], poses[i][:, 3]
        tc = R0.T @ (t1 - t0)
        true_foe = np.array([fx * tc[0] / tc[2] + cx, fx * tc[1] / tc[2] + cy])
        Rr = R0.T @ R1
        true_yaw = math.atan2(Rr[0, 2], Rr[2, 2])
        foe = np.array([(ego.foe[0] + 0.5) / sx - 0.5, (ego.foe[1] + 0.5) / sy - 0.5])
        errs.append(np.hypot(*(foe - true_foe)))
        yaw_err.append(math.degrees(abs(ego.yaw_rate - true_yaw)))
    assert np.median(errs[:3]) < 40.0  # px at 1241x376, straight
    assert np.median(errs) < 60.0
    assert max(yaw_err) < 0.3  # deg / frame, the turn peaks at about 3.6
