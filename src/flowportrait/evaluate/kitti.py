"""``flowportrait evaluate kitti ROOT``: the moving-camera part of the method against KITTI's poses.

Layout (KITTI odometry, one sequence): ``ROOT/image_0/*.png`` (or
``image_2``, colour, converted to gray), ``ROOT/poses.txt`` (one 3x4
row-major camera-to-world pose per frame, 12 numbers a line) and
``ROOT/calib.txt`` (a line ``P0:`` + 12 numbers; ``P2:`` is used with
``image_2`` when present; a file of unnamed rows is read as P0, P1, P2, P3). ``ROOT/times.txt`` gives the frame rate when
present (else 10 fps).

Frame ``i`` is scored from the flow between frames ``i - 1`` and ``i``.
Ground truth from the poses ``(R_i, t_i)``:

* translation in the first camera: ``t_c = R_{i-1}^T (t_i - t_{i-1})``,
  FOE ``= pi(K t_c)`` (pixels of the original images);
* rotation ``R_rel = R_{i-1}^T R_i``; its rotation vector is
  ``(pitch, yaw, roll)`` rates in radians per frame, the sign convention of
  :class:`~flowportrait.egomotion.EgoMotion` (yaw > 0 turns right);
* *straight*: rotation angle under 0.5 degrees and moved at least 0.3 m;
  *turn*: ``|yaw rate| >= 1`` degree per frame.

Outputs (``out_dir``): ``frames.csv`` (the detector's columns with the
camera motion: ``foe_x, foe_y`` and ``cp_x, cp_y`` in pixels of the
*original* images, ``yaw_rate, pitch_rate, roll_rate`` in radians per frame),
``truth.csv`` (the same quantities from the poses), ``metrics.json``,
``foe_track.png``, ``yaw_rate.png`` and ``overlay.mp4`` (the FOE track).
Baselines measured in the same run: the raw whole-frame ``lsq`` critical
point, the thesis's ``linear`` and ``lsq`` critical points of the derotated
field, ``|median horizontal flow|`` as a turn score, and OpenCV's essential
matrix (``findEssentialMat`` + ``recoverPose`` on tracked corners) for the
rotation and the FOE.
"""

from __future__ import annotations

import csv
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .. import __version__
from ..errors import InputError
from ..io.video import read_image

__all__ = ["KittiSequence", "load_kitti", "ground_truth", "evaluate_kitti", "KittiResult", "format_kitti",
           "STRAIGHT_MAX_DEG", "STRAIGHT_MIN_M", "TURN_MIN_DEG", "DEFAULT_WIDTH"]

#: A frame is straight when the camera turned by less than this (degrees) ...
STRAIGHT_MAX_DEG = 0.5
#: ... and moved at least this far (metres).
STRAIGHT_MIN_M = 0.3
#: A frame is a turn when ``|yaw rate|`` is at least this (degrees per frame).
TURN_MIN_DEG = 1.0
#: Frames are analysed at this width by default (aspect kept): 620x188 for KITTI's 1241x376.
DEFAULT_WIDTH = 620
#: KITTI's frame rate when ``times.txt`` is absent.
KITTI_FPS = 10.0


@dataclass(frozen=True)
class KittiSequence:
    """One KITTI odometry sequence on disk.

    Attributes
    ----------
    root : Path
    images : tuple of Path
        Frames in name order.
    poses : (n, 3, 4) float64
        Camera-to-world poses, one per image.
    P : (3, 4) float64
        The camera's projection matrix (``K`` is its left 3x3).
    camera : str
        ``image_0`` or ``image_2``.
    fps : float
    size : (int, int)
        ``(width, height)`` of the images.
    """

    root: Path
    images: tuple[Path, ...]
    poses: np.ndarray
    P: np.ndarray
    camera: str
    fps: float
    size: tuple[int, int]

    @property
    def K(self) -> np.ndarray:
        return self.P[:, :3]

    @property
    def n_frames(self) -> int:
        return len(self.images)


def _read_text(path: Path) -> str:
    try:
        return path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise InputError(f"{path}: cannot read it: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a text file (byte {exc.start} is not UTF-8)") from None


def _read_numbers(path: Path, ndmin: int) -> np.ndarray:
    """A whitespace-separated table of finite numbers; a damaged one is an InputError naming the file."""
    import io
    import warnings

    text = _read_text(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numpy's "empty input file" note: the checks below say it
            arr = np.loadtxt(io.StringIO(text), ndmin=ndmin)
    except (ValueError, IndexError) as exc:
        raise InputError(f"{path}: not a table of numbers ({str(exc).splitlines()[0][:160]})") from None
    if not np.isfinite(arr).all():
        raise InputError(f"{path}: holds NaN or infinite values")
    return arr


def _read_calib(path: Path, key: str) -> np.ndarray:
    rows = {}
    bare = []
    for line in _read_text(path).splitlines():
        if ":" in line:
            k, v = line.split(":", 1)
            rows[k.strip()] = v.split()
        elif line.strip():
            bare.append(line.split())
    if not rows:  # rows without names: P0, P1, P2, P3 in order
        rows = {f"P{k}": v for k, v in enumerate(bare)}
    vals = rows.get(key) or rows.get("P0")
    if vals is None:
        raise InputError(f"{path} has no line '{key}: ' (or 'P0: ') with a 3x4 projection matrix")
    try:
        P = np.array([float(x) for x in vals], np.float64)
    except ValueError:
        raise InputError(f"{path}: the line '{key}:' holds something that is not a number") from None
    if P.size != 12:
        raise InputError(f"{path}: the line '{key}:' must hold 12 numbers (a 3x4 matrix), got {P.size}")
    P = P.reshape(3, 4)
    if not np.isfinite(P).all():
        raise InputError(f"{path}: the line '{key}:' holds NaN or infinite values")
    if not (P[0, 0] > 0 and P[1, 1] > 0):
        raise InputError(f"{path}: the focal lengths P[0,0], P[1,1] must be positive, got {P[0, 0]}, {P[1, 1]}")
    return P


def load_kitti(root) -> KittiSequence:
    """Read a KITTI odometry sequence folder (see the module notes); raises InputError with the reason."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"KITTI root {str(root)!r} is not a folder")
    camera = next((c for c in ("image_0", "image_2") if (root / c).is_dir()), None)
    if camera is None:
        raise InputError(f"{root} has neither image_0/ nor image_2/ (KITTI odometry layout)")
    images = tuple(sorted(p for p in (root / camera).iterdir() if p.suffix.lower() == ".png"))
    if len(images) < 2:
        raise InputError(f"{root / camera} holds {len(images)} PNG frame(s); at least 2 are needed")
    for name in ("poses.txt", "calib.txt"):
        if not (root / name).is_file():
            raise InputError(f"{root} has no {name} (KITTI odometry layout: poses.txt, calib.txt)")
    poses = _read_numbers(root / "poses.txt", 2)
    if poses.shape[1] != 12:
        raise InputError(f"{root / 'poses.txt'}: each line must hold 12 numbers (a 3x4 pose), got {poses.shape[1]}")
    if poses.shape[0] < len(images):
        raise InputError(f"{root / 'poses.txt'} has {poses.shape[0]} poses for {len(images)} frames")
    P = _read_calib(root / "calib.txt", "P2" if camera == "image_2" else "P0")
    fps = KITTI_FPS
    if (root / "times.txt").is_file():
        t = _read_numbers(root / "times.txt", 1).ravel()
        dt = np.diff(t[: len(images)])
        if dt.size and np.median(dt) > 0:
            fps = float(1.0 / np.median(dt))
    first = read_image(images[0])
    return KittiSequence(root, images, poses[: len(images)].reshape(-1, 3, 4), P, camera, fps,
                         (int(first.shape[1]), int(first.shape[0])))


def ground_truth(poses, K) -> dict[str, np.ndarray]:
    """Per-frame truth from camera-to-world poses ``(n, 3, 4)`` and the intrinsics ``K``.

    Returns ``foe`` (n, 2) in image pixels (NaN at frame 0 and where the
    camera does not move forward or backward), ``omega`` (n, 3) rotation
    vectors ``(pitch, yaw, roll)`` in rad / frame, ``moved`` (n,) metres,
    ``angle`` (n,) degrees, ``straight`` and ``turn`` (n,) bool. Frame 0 has
    no motion (NaN, False).
    """
    poses = np.asarray(poses, np.float64).reshape(-1, 3, 4)
    K = np.asarray(K, np.float64)
    n = poses.shape[0]
    foe = np.full((n, 2), np.nan)
    omega = np.full((n, 3), np.nan)
    moved = np.full(n, np.nan)
    for i in range(1, n):
        R0, t0, R1, t1 = poses[i - 1, :, :3], poses[i - 1, :, 3], poses[i, :, :3], poses[i, :, 3]
        tc = R0.T @ (t1 - t0)
        moved[i] = float(np.linalg.norm(tc))
        rv, _ = cv2.Rodrigues(R0.T @ R1)
        omega[i] = rv.ravel()
        p = K @ tc
        if abs(p[2]) > 1e-9 * max(moved[i], 1e-12):
            foe[i] = p[:2] / p[2]
    angle = np.degrees(np.linalg.norm(omega, axis=1))
    with np.errstate(invalid="ignore"):
        straight = (angle < STRAIGHT_MAX_DEG) & (moved >= STRAIGHT_MIN_M)
        turn = np.abs(np.degrees(omega[:, 1])) >= TURN_MIN_DEG
    return {"foe": foe, "omega": omega, "moved": moved, "angle": angle, "straight": straight, "turn": turn}


# --------------------------------------------------------------------------- baselines
def _lsq_critical_point(fld) -> np.ndarray:
    """The raw whole-frame ``lsq`` critical point ``-A^-1 b`` (NaN when A is singular)."""
    from ..field import make_windows
    from ..fits import get_method

    res = get_method("lsq")(make_windows(fld, None))
    A, b = res.A[0], res.b[0]
    if not np.isfinite(A).all() or abs(np.linalg.det(A)) < 1e-12 * max(np.abs(A).max() ** 2, 1e-300):
        return np.full(2, np.nan)
    return -np.linalg.solve(A, b)


def _derotated_field(fld, ego):
    """The orientation field with the estimated rotation removed exactly."""
    from ..egomotion import derotate
    from ..field import OrientationField

    pos = fld.positions()
    vec = fld.vectors
    x = pos[..., 0].ravel() - ego.principal_point[0]
    y = pos[..., 1].ravel() - ego.principal_point[1]
    du, dv = derotate(x, y, vec[..., 0].ravel(), vec[..., 1].ravel(), ego.omega, ego.focal)
    out = np.stack([du, dv], -1).reshape(vec.shape)
    return OrientationField.from_vectors(out, block=fld.block, input_shape=fld.input_shape,
                                         noise_threshold=fld.noise_threshold, valid=fld.valid)


def _thesis_critical_point(fld) -> np.ndarray:
    """The thesis's linear (isocline) critical point of the whole field."""
    from ..field import make_windows
    from ..fits import get_method

    res = get_method("linear")(make_windows(fld, None), rng=0)
    cp = np.asarray(res.critical_point[0], np.float64)
    return cp if np.isfinite(cp).all() else np.full(2, np.nan)


def _essential(prev, cur, K):
    """OpenCV's essential-matrix motion on tracked corners: (rotation vector, FOE) or NaNs."""
    nan = (np.full(3, np.nan), np.full(2, np.nan))
    p0 = cv2.goodFeaturesToTrack(prev, maxCorners=800, qualityLevel=0.01, minDistance=7)
    if p0 is None or len(p0) < 8:
        return nan
    p1, st, _ = cv2.calcOpticalFlowPyrLK(prev, cur, p0, None, winSize=(21, 21), maxLevel=3)
    ok = st.ravel() == 1
    if ok.sum() < 8:
        return nan
    a, b = p0[ok].reshape(-1, 2), p1[ok].reshape(-1, 2)
    E, inl = cv2.findEssentialMat(a, b, K, method=cv2.RANSAC, prob=0.999, threshold=1.0)
    if E is None or E.shape != (3, 3):
        return nan
    _, R, t, _ = cv2.recoverPose(E, a, b, K, mask=inl)
    # OpenCV: X_2 = R X_1 + t. Here X_2 = R_rel^T (X_1 - t_c): R_rel = R^T, t_c = -R^T t.
    rv, _ = cv2.Rodrigues(R.T)
    tc = -R.T @ t.ravel()
    if abs(tc[2]) < 1e-9:
        return rv.ravel(), np.full(2, np.nan)
    q = K @ tc
    return rv.ravel(), q[:2] / q[2]


# --------------------------------------------------------------------------- result
@dataclass(frozen=True, eq=False)
class KittiResult:
    """What :func:`evaluate_kitti` measured: ``metrics`` (the ``metrics.json`` document), per-frame arrays."""

    metrics: dict[str, Any]
    frames: dict[str, np.ndarray]
    truth: dict[str, np.ndarray]
    out_dir: Path | None = None
    paths: dict[str, Path] = field(default_factory=dict)


def _to_original(p, sx, sy):
    """Analysed-frame pixel positions -> original-image pixels (pixel centres at integers)."""
    p = np.asarray(p, np.float64)
    return np.stack([(p[..., 0] + 0.5) / sx - 0.5, (p[..., 1] + 0.5) / sy - 0.5], -1)


def _foe_stats(est, truth, straight) -> dict[str, Any]:
    est = np.asarray(est, np.float64)
    err = np.hypot(*(est - truth).T)
    s = straight & np.isfinite(truth).all(1)
    have = s & np.isfinite(err)
    e = err[have]
    return {
        "foe_median_px": float(np.median(e)) if e.size else None,
        "foe_p90_px": float(np.percentile(e, 90)) if e.size else None,
        "foe_coverage": float(have.sum() / s.sum()) if s.any() else None,
    }


def _rmse_deg(est, truth) -> float | None:
    d = np.degrees(np.asarray(est, float) - np.asarray(truth, float))
    d = d[np.isfinite(d)]
    return float(np.sqrt(np.mean(d * d))) if d.size else None


def _auc(labels, scores) -> float | None:
    from .metrics import auc

    y = np.asarray(labels, bool)
    s = np.nan_to_num(np.asarray(scores, float), nan=0.0)
    if y.all() or not y.any():
        return None
    return float(auc(y.astype(np.int8), s))


def compute_kitti_metrics(fr: dict[str, np.ndarray], gt: dict[str, np.ndarray]) -> dict[str, Any]:
    """All figures of a KITTI run from the per-frame estimates ``fr`` and the truth ``gt`` (frame 0 left out)."""
    sl = slice(1, None)
    straight, turn = gt["straight"][sl], gt["turn"][sl]
    tf, tyaw = gt["foe"][sl], gt["omega"][sl, 1]
    ours = _foe_stats(fr["foe"][sl], tf, straight)
    m: dict[str, Any] = {
        **ours,
        "yaw_rate_rmse_deg": _rmse_deg(fr["omega"][sl, 1], tyaw),
        "pitch_rate_rmse_deg": _rmse_deg(fr["omega"][sl, 0], gt["omega"][sl, 0]),
        "roll_rate_rmse_deg": _rmse_deg(fr["omega"][sl, 2], gt["omega"][sl, 2]),
        "turn_auc": _auc(turn, fr["score"][sl]),
        "turn_auc_yaw": _auc(turn, np.abs(fr["omega"][sl, 1])),
        "straight_frames": int(straight.sum()),
        "turn_frames": int(turn.sum()),
        "frames": int(gt["straight"].size),
        "foe_all_frames_median_px": _foe_stats(fr["foe"][sl], tf, np.isfinite(tf).all(1))["foe_median_px"],
        "alarm_rate_straight": float(np.mean(fr["anomaly"][sl][straight])) if straight.any() else None,
        "detection_rate_turn": float(np.mean(fr["anomaly"][sl][turn])) if turn.any() else None,
    }
    base = {
        "lsq_critical_point": _foe_stats(fr["cp_lsq"][sl], tf, straight),
        "derotated_lsq_critical_point": _foe_stats(fr["cp_derot_lsq"][sl], tf, straight),
        "derotated_linear_critical_point": _foe_stats(fr["cp_derot_linear"][sl], tf, straight),
        "median_horizontal_flow": {"turn_auc": _auc(turn, np.abs(fr["median_dx"][sl]))},
        "essential_matrix": {
            "yaw_rate_rmse_deg": _rmse_deg(fr["omega_essential"][sl, 1], tyaw),
            **_foe_stats(fr["foe_essential"][sl], tf, straight),
        },
    }
    base["lsq_critical_point"]["all_frames_median_px"] = _foe_stats(
        fr["cp_lsq"][sl], tf, np.isfinite(tf).all(1))["foe_median_px"]
    m["baselines"] = base
    return m


# --------------------------------------------------------------------------- running
def evaluate_kitti(
    root,
    *,
    config=None,
    flow: str | None = None,
    flow_params: dict | None = None,
    resize=None,
    masks=None,
    out_dir=None,
    plots: bool = True,
    overlay: bool = True,
    baselines: bool = True,
    max_frames: int | None = None,
    progress: bool = False,
    echo=None,
) -> KittiResult:
    """Run the ``vehicle`` detector over a KITTI odometry sequence and compare it with the poses.

    Parameters
    ----------
    root : path
        The sequence folder (see the module notes).
    config : DetectorConfig or str, optional
        Default the ``vehicle`` preset; its ``focal`` is set from the
        calibration (scaled to the analysed size) unless given.
    flow, flow_params
        Flow backend (default the config's: ``dis``; ``preset=medium`` for DIS
        unless given).
    resize : (w, h), optional
        Analysed size; default 620 px wide, the aspect kept.
    masks : list of (x, y, w, h), optional
        In analysed-frame pixels.
    out_dir : path, optional
        Where the files go (written as the frames come).
    plots, overlay, baselines : bool
        Write the figures, the overlay video, and measure the baselines.
    max_frames : int, optional
        Analyse only the first frames.
    progress : bool
        A progress bar on stderr.
    echo : callable, optional
        Called with one line of text per stage.

    Returns
    -------
    KittiResult
    """
    from ..detect.detector import Detector
    from ..detect.output import ResultWriter, write_json_atomic
    from ..detect.presets import DetectorConfig, get_preset
    from ..detect.vehicle import vehicle_flow_params
    from ..flow import get_method as get_flow

    seq = load_kitti(root)
    n = seq.n_frames if max_frames is None else max(2, min(seq.n_frames, int(max_frames)))
    W0, H0 = seq.size
    if resize is None:
        w = min(DEFAULT_WIDTH, W0)
        resize = (w, max(8, int(round(H0 * w / W0))))
    aw, ah = int(resize[0]), int(resize[1])
    sx, sy = aw / W0, ah / H0
    K = seq.K
    Ka = np.array([[K[0, 0] * sx, 0, (K[0, 2] + 0.5) * sx - 0.5], [0, K[1, 1] * sy, (K[1, 2] + 0.5) * sy - 0.5],
                   [0, 0, 1]])
    if config is None or isinstance(config, str):
        config = get_preset(config or "vehicle")
    if not isinstance(config, DetectorConfig):
        raise InputError(f"`config` must be a DetectorConfig or a preset name, got {type(config).__name__}")
    if config.focal <= 0:
        config = config.replace(focal=float(Ka[0, 0]))
    flow_name = flow or config.flow
    fparams = vehicle_flow_params(config, flow_name, flow_params)
    fm = get_flow(flow_name, **fparams)
    det = Detector(config, flow=fm, masks=masks, fps=seq.fps)
    gt = ground_truth(seq.poses[:n], K)
    out = Path(out_dir) if out_dir is not None else None
    writer = None
    paths: dict[str, Path] = {}
    if out is not None:
        writer = ResultWriter(out, det.component_names, windows=False, egomotion=True,
                              position_scale=(sx, sy))
        paths.update(writer.paths)
        _write_truth(out / "truth.csv", gt)
        paths["truth"] = out / "truth.csv"
    ov = None
    if out is not None and overlay:
        from ..viz.overlay import OverlayWriter

        ov = OverlayWriter(out / "overlay.mp4", fps=seq.fps, scale=1)
    fr = {k: np.full((n, 2), np.nan) for k in ("foe", "cp_lsq", "cp_derot_lsq", "cp_derot_linear", "foe_essential")}
    fr.update({k: np.full((n, 3), np.nan) for k in ("omega", "omega_essential")})
    fr.update({"score": np.zeros(n), "anomaly": np.zeros(n, bool), "median_dx": np.zeros(n),
               "global_fit": np.full(n, np.nan)})
    fr["global_type"] = np.array([""] * n, dtype=object)
    times = {"decode": 0.0, "flow": 0.0, "detector": 0.0, "baselines": 0.0}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, unit="frame", file=sys.stderr, dynamic_ncols=True, desc="kitti", leave=False)
    prev = None
    t_start = time.perf_counter()
    try:
        for i in range(n):
            t0 = time.perf_counter()
            img = read_image(seq.images[i])
            if (img.shape[1], img.shape[0]) != (W0, H0):
                raise InputError(f"{seq.images[i]} is {img.shape[1]}x{img.shape[0]} px, the first frame {W0}x{H0}")
            img = cv2.resize(img, (aw, ah), interpolation=cv2.INTER_AREA) if (aw, ah) != (W0, H0) else img
            t1 = time.perf_counter()
            times["decode"] += t1 - t0
            if prev is None:
                res = det.zero_frame()
            else:
                flow_arr = fm(prev, img)
                t2 = time.perf_counter()
                times["flow"] += t2 - t1
                res = det.update_flow(flow_arr)
                times["detector"] += time.perf_counter() - t2
                fr["median_dx"][i] = float(np.nanmedian(flow_arr[..., 0]))
                feats = res.features
                ego = feats.egomotion if feats is not None else None
                if ego is not None:
                    fr["foe"][i] = _to_original(ego.foe, sx, sy)
                    fr["omega"][i] = ego.omega
                    fr["global_fit"][i] = feats.global_fit
                if baselines and res.field is not None:
                    t3 = time.perf_counter()
                    fr["cp_lsq"][i] = _to_original(_lsq_critical_point(res.field), sx, sy)
                    if ego is not None and np.isfinite(ego.omega).all():
                        dfld = _derotated_field(res.field, ego)
                        fr["cp_derot_lsq"][i] = _to_original(_lsq_critical_point(dfld), sx, sy)
                        fr["cp_derot_linear"][i] = _to_original(_thesis_critical_point(dfld), sx, sy)
                    rv, foe_e = _essential(prev, img, Ka)
                    fr["omega_essential"][i] = rv
                    fr["foe_essential"][i] = _to_original(foe_e, sx, sy)
                    times["baselines"] += time.perf_counter() - t3
            fr["score"][i] = res.score
            fr["anomaly"][i] = res.anomaly
            fr["global_type"][i] = res.global_type or ""
            if writer is not None:
                writer.write(res)
            if ov is not None:
                ov(res, _mark_truth(img, gt["foe"][i], sx, sy))
            prev = img
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
        if ov is not None:
            ov.close()
            paths["overlay"] = ov.path
    wall = time.perf_counter() - t_start
    metrics = compute_kitti_metrics(fr, gt)
    steps = max(n - 1, 1)
    metrics["timings"] = {
        "seconds": round(wall, 3),
        "ms_per_frame": {k: round(1000 * v / steps, 3) for k, v in times.items()},
        "detector_stages_ms_per_frame": {k: round(1000 * v / steps, 3) for k, v in det.timer.totals.items()},
    }
    doc = {
        "flowportrait": __version__,
        "dataset": "kitti",
        "root": str(seq.root),
        "camera": seq.camera,
        "image_size": [W0, H0],
        "analysed_size": [aw, ah],
        "fps": seq.fps,
        **metrics,
        "definitions": {
            "straight": f"rotation angle < {STRAIGHT_MAX_DEG} deg and moved >= {STRAIGHT_MIN_M} m",
            "turn": f"|yaw rate| >= {TURN_MIN_DEG} deg/frame",
            "foe_error": "distance in pixels of the original images between the estimated FOE and pi(K t_c)",
            "foe_coverage": "share of straight frames with an FOE",
            "turn_auc": "AUC of the detector's score, turn frames against all others",
            "turn_auc_yaw": "AUC of the estimated |yaw rate| alone",
        },
        "parameters": {**det.parameters(), "flow": {"name": fm.name, "params": fm.params},
                       "resize": [aw, ah]},
    }
    from ..evaluate.runner import _finite

    doc = _finite(doc)
    if out is not None:
        write_json_atomic(out / "metrics.json", doc)
        paths["metrics"] = out / "metrics.json"
        if plots:
            from .kitti_plots import plot_foe_track, plot_yaw_rate

            paths["foe_track"] = plot_foe_track(fr, gt, out / "foe_track.png")
            paths["yaw_rate"] = plot_yaw_rate(fr, gt, out / "yaw_rate.png")
    if echo is not None:
        echo(format_kitti(doc))
    return KittiResult(metrics=doc, frames=fr, truth=gt, out_dir=out, paths=paths)


def _mark_truth(img, foe, sx, sy):
    """The frame with a white cross at the true FOE (for the overlay)."""
    if not np.isfinite(foe).all():
        return img
    x, y = (foe[0] + 0.5) * sx - 0.5, (foe[1] + 0.5) * sy - 0.5
    if not (0 <= x < img.shape[1] and 0 <= y < img.shape[0]):
        return img
    out = img.copy()
    cv2.drawMarker(out, (int(round(x)), int(round(y))), 255, cv2.MARKER_CROSS, 12, 2)
    return out


def _write_truth(path: Path, gt) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "foe_x", "foe_y", "yaw_rate", "pitch_rate", "roll_rate", "moved_m", "straight", "turn"])
        for i in range(gt["straight"].size):
            f, o = gt["foe"][i], gt["omega"][i]
            cells = ["" if not np.isfinite(v) else f"{v:.3f}" for v in f]
            cells += ["" if not np.isfinite(v) else f"{v:.7f}" for v in (o[1], o[0], o[2])]
            cells += ["" if not np.isfinite(gt["moved"][i]) else f"{gt['moved'][i]:.4f}"]
            w.writerow([i, *cells, int(gt["straight"][i]), int(gt["turn"][i])])


def _fmt(v, spec=".1f"):
    return "n/a" if v is None else format(v, spec)


def format_kitti(doc: dict[str, Any]) -> str:
    """The summary table of a KITTI run (ours beside the baselines)."""
    b = doc["baselines"]
    lines = [
        f"kitti {doc['root']}: {doc['frames']} frames at {doc['analysed_size'][0]}x{doc['analysed_size'][1]}, "
        f"{doc['straight_frames']} straight, {doc['turn_frames']} turn",
        f"{'':38s} {'FOE med px':>10s} {'p90 px':>8s} {'coverage':>8s} {'yaw RMSE':>9s} {'turn AUC':>8s}",
        f"{'ours (rotation + FOE, robust)':38s} {_fmt(doc['foe_median_px']):>10s} {_fmt(doc['foe_p90_px']):>8s} "
        f"{_fmt(doc['foe_coverage'], '.3f'):>8s} {_fmt(doc['yaw_rate_rmse_deg'], '.3f'):>9s} "
        f"{_fmt(doc['turn_auc'], '.3f'):>8s}",
    ]
    for name, key in (("raw whole-frame lsq critical point", "lsq_critical_point"),
                      ("derotated field, lsq critical point", "derotated_lsq_critical_point"),
                      ("derotated field, thesis linear", "derotated_linear_critical_point")):
        s = b[key]
        lines.append(f"{name:38s} {_fmt(s['foe_median_px']):>10s} {_fmt(s['foe_p90_px']):>8s} "
                     f"{_fmt(s['foe_coverage'], '.3f'):>8s} {'':>9s} {'':>8s}")
    e = b["essential_matrix"]
    lines.append(f"{'essential matrix (findEssentialMat)':38s} {_fmt(e['foe_median_px']):>10s} "
                 f"{_fmt(e['foe_p90_px']):>8s} {_fmt(e['foe_coverage'], '.3f'):>8s} "
                 f"{_fmt(e['yaw_rate_rmse_deg'], '.3f'):>9s} {'':>8s}")
    lines.append(f"{'|median horizontal flow|':38s} {'':>10s} {'':>8s} {'':>8s} {'':>9s} "
                 f"{_fmt(b['median_horizontal_flow']['turn_auc'], '.3f'):>8s}")
    return "\n".join(lines)
