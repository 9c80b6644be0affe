"""Joint robust estimate of the camera's rotation and focus of expansion from one flow field."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validate import check_flow, check_positive_float, check_positive_int
from ..errors import InputError
from ._model import _principal_point, assumed_focal, derotate, rotation_basis, sample_cells

__all__ = ["EgoMotion", "estimate_egomotion", "EGOMOTION_STATUS"]

#: Status of an estimate and what it means.
EGOMOTION_STATUS = {
    "ok": "rotation and focus of expansion estimated",
    "no_translation": "the flow left after removing the rotation is not radial: the camera does not translate",
    "foe_at_infinity": "the camera translates parallel to the image plane: the focus of expansion is at infinity",
    "too_few_cells": "too few cells with valid flow to estimate the camera motion",
}

#: A focus of expansion this many focal lengths from the principal point counts as at infinity.
FOE_INFINITY = 20.0
#: Cauchy weight constant (95 % efficiency at the normal distribution), in robust standard deviations.
_CAUCHY = 2.385
#: Fewest cells an estimate needs (5 parameters, robustly).
MIN_CELLS = 20
#: Cells the grid search and the refinement of its starts use (an even subset).
SUBSET = 200
#: Gauss-Newton steps per start before the starts are compared, and on all cells after the best one.
START_STEPS = 4
FINAL_STEPS = 3
#: Gauss-Newton stops when no parameter moves the flow by more than this (px).
STEP_PX = 0.02


@dataclass(frozen=True, eq=False)
class EgoMotion:
    """The camera motion between two frames, as one flow field shows it.

    Attributes
    ----------
    foe : (2,) float64
        Focus of expansion ``(x, y)`` in input pixels (the image of the
        translation direction; a focus of contraction when the camera moves
        backwards); NaN when the camera does not translate or the point is
        at infinity.
    omega : (3,) float64
        Rotation vector of the camera from the first frame to the second, in
        the first camera's axes (``x`` right, ``y`` down, ``z`` forward),
        radians per frame: ``(pitch_rate, yaw_rate, roll_rate)``.
    translating : bool
        The flow left after removing the rotation is radial (see ``snr``).
    forward : bool
        The translational flow expands (the camera moves towards the scene).
    snr : float
        Median radial over median perpendicular component of the
        translational flow about the FOE (about 1 for a pure rotation).
    sigma : float
        Robust standard deviation of the perpendicular residual, px / frame.
    inliers : float
        Fraction of the cells whose residual is within 3 ``sigma``.
    cells : int
        Cells used.
    focal : float
        Focal length used, input pixels.
    principal_point : (2,) float64
    status : str
        A key of :data:`EGOMOTION_STATUS`.
    positions : (n, 2) float64
        Cell centres used (input pixels).
    residual : (n, 2) float64
        Per cell the translational flow's component perpendicular to the line
        from the FOE (the model's residual) and along it (positive = away from
        the FOE), px / frame.
    grid_index : (n,) int64 or None
        Flat index of each used cell in the field it came from (None for
        direct point input).
    vectors : (n, 2) float64 or None
        The cells' flow as measured, px / frame.
    """

    foe: np.ndarray
    omega: np.ndarray
    translating: bool
    forward: bool
    snr: float
    sigma: float
    inliers: float
    cells: int
    focal: float
    principal_point: np.ndarray
    status: str
    positions: np.ndarray
    residual: np.ndarray
    grid_index: np.ndarray | None = None
    vectors: np.ndarray | None = None

    @property
    def pitch_rate(self) -> float:
        """Rotation about the camera's x axis (right), rad / frame; > 0 looks up."""
        return float(self.omega[0])

    @property
    def yaw_rate(self) -> float:
        """Rotation about the camera's y axis (down), rad / frame; > 0 turns right."""
        return float(self.omega[1])

    @property
    def roll_rate(self) -> float:
        """Rotation about the optical axis, rad / frame; > 0 turns the image counter-clockwise on screen."""
        return float(self.omega[2])

    @property
    def message(self) -> str:
        return EGOMOTION_STATUS[self.status]


def _solve_omega(a, b, iterations: int = 2):
    """Per candidate FOE (leading axis) the robust least-squares rotation of ``a @ omega = b``."""
    w = np.ones(b.shape)
    for k in range(iterations + 1):
        awt = np.swapaxes(a * w[..., None], 1, 2)
        AtA = awt @ a + 1e-9 * np.eye(3)
        om = np.linalg.solve(AtA, awt @ b[..., None])[..., 0]
        r = b - (a @ om[..., None])[..., 0]
        if k < iterations:
            s = np.maximum(1.4826 * np.median(np.abs(r), axis=1, keepdims=True), 1e-6)
            w = 1.0 / (1.0 + (r / (_CAUCHY * s)) ** 2)
    return om, r


def _median_abs(r) -> float:
    """Median of ``|r|`` (the upper middle element for even sizes; cheaper than np.median)."""
    a = np.abs(r)
    k = a.size // 2
    return float(np.partition(a, k)[k])


def _perp_residual(x, y, du, dv, e):
    dx, dy = x - e[0], y - e[1]
    d = np.maximum(np.hypot(dx, dy), 1e-9)
    return dx, dy, d, (dx * dv - dy * du) / d


def _refine(x, y, u, v, B, f, e, om, iterations):
    """Gauss-Newton with Cauchy weights on the perpendicular residual over (omega, e)."""
    for _ in range(iterations):
        du, dv = derotate(x, y, u, v, om, f)
        dx, dy, d, r = _perp_residual(x, y, du, dv, e)
        s = max(1.4826 * _median_abs(r), 1e-6)
        wt = 1.0 / (1.0 + (r / (_CAUCHY * s)) ** 2)
        # d r / d omega = -n . B (first order), d r / d e = -d r / d p
        Jw = -((-dy / d)[:, None] * B[:, 0, :] + (dx / d)[:, None] * B[:, 1, :])
        Je = -np.stack([dv / d - r * dx / d**2, -du / d - r * dy / d**2], -1)
        J = np.concatenate([Jw, Je], 1)
        Jt = (J * wt[:, None]).T
        step = np.linalg.solve(Jt @ J + 1e-9 * np.eye(5), -(Jt @ r))
        om = om + step[:3]
        e = e + step[3:]
        if np.hypot(*e) > FOE_INFINITY * f:
            break
        if np.abs(step[3:]).max() < STEP_PX and np.abs(step[:3]).max() < STEP_PX / f:
            break
    du, dv = derotate(x, y, u, v, om, f)
    return e, om, du, dv


def estimate_egomotion(
    flow,
    focal: float | None = None,
    principal_point=None,
    *,
    mask=None,
    block: int = 8,
    min_snr: float = 3.0,
    min_flow: float = 0.05,
    grid: tuple[int, int] = (9, 5),
    starts: int = 2,
    iterations: int = 10,
) -> EgoMotion:
    """Estimate the camera's rotation and focus of expansion (FOE) from one flow field.

    The flow of a rigid scene is a depth-free rotational field plus a
    translational field whose vectors all lie on lines through the FOE. Both
    are fitted jointly: for each candidate FOE on a coarse grid the rotation
    that makes the derotated flow most radial is a 3-parameter robust linear
    least-squares problem; the best ``starts`` candidates (least median of
    squares) are refined by Gauss-Newton with Cauchy weights over all five
    parameters, the rotation removed exactly (not to first order), and the one
    with the least median residual is kept.

    Parameters
    ----------
    flow : (H, W, 2) float array or OrientationField
        Dense flow (averaged over ``block x block`` cells first) or a reduced
        field (its valid cells are used as they are).
    focal : float, optional
        Focal length in input pixels; default: a 70-degree horizontal field
        of view (:func:`assumed_focal`).
    principal_point : (x, y), optional
        In input pixels; default the image centre.
    mask : (H, W) bool, optional
        Pixels to ignore (True = masked); dense flow only.
    block : int
        Cell size for dense flow, pixels.
    min_snr : float
        The camera translates when the derotated flow's median radial
        component is at least this many times its median perpendicular
        one (about 1 for pure rotation and noise) ...
    min_flow : float
        ... and at least ``min_flow`` px / frame (the field's noise threshold).
    grid : (int, int)
        Candidate FOEs across and down, spanning the frame plus a quarter of
        it on each side.
    starts : int
        Candidates refined.
    iterations : int
        Most Gauss-Newton steps per start.

    Returns
    -------
    EgoMotion

    Notes
    -----
    With ``n_i`` the unit normal of the line from the FOE ``e`` to cell
    ``p_i`` and ``w_i(omega)`` the cell's flow with the rotation removed, the
    estimate minimises ``sum rho(n_i . w_i)`` (Cauchy ``rho``, scale from
    the median absolute residual), the residual being in px / frame, the
    flow's own noise unit. Cells on independently moving objects are
    down-weighted as outliers.

    References
    ----------
    Longuet-Higgins & Prazdny (1980), The interpretation of a moving retinal
    image. Bruss & Horn (1983), Passive navigation.

    Examples
    --------
    >>> import numpy as np
    >>> from flowportrait.egomotion import rotational_flow
    >>> flow = rotational_flow((120, 160), (0.0, 0.01, 0.0), focal=150.0)
    >>> ego = estimate_egomotion(flow, focal=150.0)
    >>> round(ego.yaw_rate, 4), ego.translating
    (0.01, False)
    """
    from ..field import OrientationField

    block = check_positive_int("block", block)
    min_snr = check_positive_float("min_snr", min_snr)
    min_flow = check_positive_float("min_flow", min_flow)
    starts = check_positive_int("starts", starts)
    iterations = check_positive_int("iterations", iterations)
    if np.ndim(grid) != 1 or len(grid) != 2:
        raise InputError(f"`grid` must be two integers (across, down), got {grid!r}")
    grid = (check_positive_int("grid[0]", grid[0], minimum=2), check_positive_int("grid[1]", grid[1], minimum=2))
    if isinstance(flow, OrientationField):
        H, W = flow.input_shape
        pos = flow.positions()
        vec = flow.vectors
        ok = flow.valid & np.isfinite(vec).all(-1)
        px, py = pos[..., 0][ok], pos[..., 1][ok]
        u, v = vec[..., 0][ok], vec[..., 1][ok]
        index = np.flatnonzero(ok.ravel())
    else:
        arr = check_flow(flow)
        H, W = arr.shape[:2]
        if mask is not None and np.shape(mask) != (H, W):
            raise InputError(f"`mask` must have the flow's shape {(H, W)}, got {np.shape(mask)}")
        px, py, u, v, keep = sample_cells(arr, block, mask)
        index = np.flatnonzero(keep.ravel())
    f = assumed_focal(W) if focal is None else check_positive_float("focal", focal)
    cx, cy = _principal_point((H, W), principal_point)
    return _estimate(px - cx, py - cy, u, v, f, np.array([cx, cy]), (W, H), min_snr, min_flow, grid, starts,
                     iterations, index)


def _estimate(x, y, u, v, f, pp, size, min_snr, min_flow, grid, starts, iterations, index) -> EgoMotion:
    n = int(x.size)
    nan2 = np.full(2, np.nan)
    positions = np.stack([x + pp[0], y + pp[1]], -1)
    if n < MIN_CELLS:
        return EgoMotion(nan2, np.full(3, np.nan), False, False, float("nan"), float("nan"), 0.0, n, f, pp,
                         "too_few_cells", positions, np.full((n, 2), np.nan), index, np.stack([u, v], -1))
    B = rotation_basis(x, y, f)
    W, H = size
    # Coarse stages on an evenly spread subset of the cells, the last steps on all of them.
    sub = np.arange(n) if n <= SUBSET else np.sort(np.random.default_rng(0).choice(n, SUBSET, replace=False))
    xs, ys, us, vs, Bs = x[sub], y[sub], u[sub], v[sub], B[sub]
    gx = np.linspace(-0.25 * W, 1.25 * W, int(grid[0])) - pp[0]
    gy = np.linspace(-0.25 * H, 1.25 * H, int(grid[1])) - pp[1]
    ex, ey = (c.ravel() for c in np.meshgrid(gx, gy))
    dx, dy = xs[None] - ex[:, None], ys[None] - ey[:, None]
    d = np.maximum(np.hypot(dx, dy), 1e-9)
    nx, ny = -dy / d, dx / d
    a = nx[..., None] * Bs[None, :, 0, :] + ny[..., None] * Bs[None, :, 1, :]
    om, r = _solve_omega(a, nx * us + ny * vs)
    cost = np.median(r * r, axis=1)
    best = None
    first = min(START_STEPS, iterations)
    for g in np.argsort(cost)[:starts]:
        e, w, du, dv = _refine(xs, ys, us, vs, Bs, f, np.array([ex[g], ey[g]]), om[g].copy(), first)
        _, _, _, res = _perp_residual(xs, ys, du, dv, e)
        c = _median_abs(res)
        if best is None or c < best[0]:
            best = (c, e, w)
    e, w, _, _ = _refine(xs, ys, us, vs, Bs, f, best[1], best[2], iterations - first)
    e, w, du, dv = _refine(x, y, u, v, B, f, e, w, FINAL_STEPS)
    ddx, ddy, dd, perp = _perp_residual(x, y, du, dv, e)
    radial = (ddx * du + ddy * dv) / dd
    med_perp = float(np.median(np.abs(perp)))
    sigma = max(1.4826 * med_perp, 1e-9)
    med_radial = float(np.median(np.abs(radial)))
    snr = med_radial / max(med_perp, 1e-9)
    translating = med_radial >= max(min_snr * med_perp, min_flow)
    status = "ok"
    foe = e + pp
    if not translating:
        status, foe = "no_translation", nan2
    elif not np.isfinite(e).all() or math.hypot(*e) > FOE_INFINITY * f:
        status, foe = "foe_at_infinity", nan2
    return EgoMotion(
        foe=foe,
        omega=np.asarray(w, np.float64),
        translating=bool(translating),
        forward=bool(np.median(radial) > 0),
        snr=snr,
        sigma=float(sigma),
        inliers=float(np.mean(np.abs(perp) <= 3 * sigma)),
        cells=n,
        focal=float(f),
        principal_point=pp,
        status=status,
        positions=positions,
        residual=np.stack([perp, radial], -1),
        grid_index=index,
        vectors=np.stack([u, v], -1),
    )
