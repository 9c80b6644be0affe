"""``evaluate kitti``: the loader, the ground truth from poses (hand-computed), and a real-data run."""

from __future__ import annotations

import csv
import json
import math

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from flowportrait.errors import InputError
from flowportrait.evaluate.kitti import ground_truth, load_kitti

FX, CX, CY = 700.0, 600.0, 180.0
CALIB = f"P0: {FX} 0 {CX} 0 0 {FX} {CY} 0 0 0 1 0\n"


def _cli(*args):
    from flowportrait.cli.main import _register_commands, cli

    _register_commands()
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=True)


def _pose(R, t):
    return np.hstack([R, np.reshape(t, (3, 1))]).ravel()


def _ry(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def _layout(root, n=3, camera="image_0", calib=CALIB, poses=None):
    (root / camera).mkdir(parents=True)
    for i in range(n):
        cv2.imwrite(str(root / camera / f"{i:06d}.png"), np.full((40, 60), 100 + i, np.uint8))
    if poses is None:
        poses = [_pose(np.eye(3), (0, 0, i)) for i in range(n)]
    np.savetxt(root / "poses.txt", np.asarray(poses))
    (root / "calib.txt").write_text(calib)
    return root


def test_ground_truth_from_hand_computed_poses():
    # frame 1: 1 m forward and 0.1 m right, no rotation; frame 2: a 2-degree right turn while moving 1 m
    poses = np.array([_pose(np.eye(3), (0, 0, 0)), _pose(np.eye(3), (0.1, 0, 1.0)),
                      _pose(_ry(2.0), (0.1, 0, 2.0))]).reshape(-1, 3, 4)
    K = np.array([[FX, 0, CX], [0, FX, CY], [0, 0, 1]])
    gt = ground_truth(poses, K)
    assert np.isnan(gt["foe"][0]).all() and not gt["straight"][0]
    np.testing.assert_allclose(gt["foe"][1], (FX * 0.1 / 1.0 + CX, CY))
    np.testing.assert_allclose(gt["foe"][2], (CX, CY), atol=1e-9)  # moved along the old optical axis
    assert gt["straight"][1] and not gt["turn"][1]
    assert gt["omega"][2, 1] == pytest.approx(math.radians(2.0))
    assert gt["turn"][2] and not gt["straight"][2]
    assert gt["moved"][1] == pytest.approx(math.hypot(0.1, 1.0))


def test_loader_reads_the_layout(tmp_path):
    seq = load_kitti(_layout(tmp_path / "seq"))
    assert seq.n_frames == 3 and seq.camera == "image_0" and seq.size == (60, 40)
    assert seq.K[0, 0] == FX and seq.poses.shape == (3, 3, 4) and seq.fps == 10.0


def test_loader_uses_p2_with_image_2(tmp_path):
    calib = CALIB + f"P2: {FX + 5} 0 {CX} 0 0 {FX + 5} {CY} 0 0 0 1 0\n"
    seq = load_kitti(_layout(tmp_path / "seq", camera="image_2", calib=calib))
    assert seq.camera == "image_2" and seq.K[0, 0] == FX + 5


def test_loader_reads_unnamed_calibration_rows(tmp_path):
    calib = f"{FX} 0 {CX} 0 0 {FX} {CY} 0 0 0 1 0\n{FX} 0 {CX} -380 0 {FX} {CY} 0 0 0 1 0\n"
    seq = load_kitti(_layout(tmp_path / "seq", calib=calib))
    assert seq.K[0, 0] == FX and seq.P[0, 3] == 0


@pytest.mark.parametrize("breakage, match", [
    (lambda r: (r / "poses.txt").unlink(), "poses.txt"),
    (lambda r: (r / "calib.txt").write_text("P1: 1 2 3\n"), "P0"),
    (lambda r: (r / "calib.txt").write_text("P0: 1 2 3\n"), "12 numbers"),
    (lambda r: np.savetxt(r / "poses.txt", np.zeros((2, 12))), "2 poses for 3 frames"),
    (lambda r: np.savetxt(r / "poses.txt", np.zeros((3, 7))), "12 numbers"),
])
def test_loader_says_what_is_wrong(tmp_path, breakage, match):
    root = _layout(tmp_path / "seq")
    breakage(root)
    with pytest.raises(InputError, match=match):
        load_kitti(root)


def test_cli_bad_root_is_a_one_line_error(tmp_path):
    r = _cli("evaluate", "kitti", tmp_path / "missing")
    assert r.exit_code == 2
    assert "error:" in r.output and "Traceback" not in r.output


# ------------------------------------------------------------ real drive
@pytest.fixture(scope="module")
def kitti_subset(shared_data, tmp_path_factory):
    """Frames 84-106 of kitti-odometry-00 (straight, then into the right turn) as their own sequence."""
    src = shared_data / "kitti-odometry-00"
    if not src.is_dir():
        pytest.skip("kitti-odometry-00 not present")
    root = tmp_path_factory.mktemp("kitti") / "00sub"
    (root / "image_0").mkdir(parents=True)
    first, last = 84, 106
    for k, i in enumerate(range(first, last + 1)):
        (root / "image_0" / f"{k:06d}.png").symlink_to(src / "image_0" / f"{i:06d}.png")
    lines = (src / "poses.txt").read_text().splitlines()[first: last + 1]
    (root / "poses.txt").write_text("\n".join(lines) + "\n")
    (root / "calib.txt").write_text((src / "calib.txt").read_text())
    return root


@pytest.mark.data
def test_evaluate_kitti_on_a_real_drive(kitti_subset, tmp_path):
    out = tmp_path / "out"
    r = _cli("evaluate", "kitti", kitti_subset, "--out", out, "--resize", "414x125", "--quiet")
    assert r.exit_code == 0, r.output
    m = json.loads((out / "metrics.json").read_text())
    for key in ("foe_median_px", "foe_p90_px", "foe_coverage", "yaw_rate_rmse_deg", "turn_auc", "straight_frames",
                "turn_frames"):
        assert key in m
    assert m["straight_frames"] >= 4 and m["turn_frames"] >= 8
    # the targets, loosely (a third of the resolution, 23 frames)
    assert m["foe_median_px"] < 30 and m["foe_coverage"] >= 0.9
    assert m["yaw_rate_rmse_deg"] < 0.3
    assert m["turn_auc"] >= 0.95
    assert m["baselines"]["lsq_critical_point"]["foe_median_px"] > m["foe_median_px"]
    for name in ("foe_track.png", "yaw_rate.png", "truth.csv"):
        assert (out / name).is_file()
    assert any(p.name.startswith("overlay") for p in out.iterdir())
    # frames.csv against the poses, independently of the package
    rows = list(csv.DictReader(open(out / "frames.csv")))
    assert len(rows) == 23 and {"foe_x", "foe_y", "yaw_rate", "score", "anomaly"} <= set(rows[0])
    poses = np.loadtxt(kitti_subset / "poses.txt").reshape(-1, 3, 4)
    yaw_err = []
    for i in range(1, len(rows)):
        Rr = poses[i - 1][:, :3].T @ poses[i][:, :3]
        yaw_err.append(float(rows[i]["yaw_rate"]) - math.atan2(Rr[0, 2], Rr[2, 2]))
    assert math.degrees(float(np.sqrt(np.mean(np.square(yaw_err))))) < 0.3
