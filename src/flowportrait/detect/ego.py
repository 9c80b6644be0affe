"""Ego-motion compensation: the camera's own motion removed from the orientation field.

A moving camera moves every textured cell of the frame the same way: a pan is
a translation, a forward motion an expansion about the focus of expansion, a
roll a rotation; all of them are, to first order, one affine field
``v = A p + b`` over the whole frame (METHOD 7). A static camera moves only the
cells where something moves, and those are a minority of the frame.

:func:`estimate_ego_motion` therefore fits one robust affine field to the moving
cells and calls it the camera's motion only when it explains the frame: at
least ``min_moving`` of the valid cells move, and at least ``min_inliers`` of
the valid cells follow the fitted field (the median share over the last
``GATE_S`` seconds, :class:`EgoCompensator`). A crowd escaping in front of a static
camera moves a minority of the cells (the floor stays still), so it is never
taken for camera motion. :func:`compensate` subtracts the fitted field from
every cell, leaving what moves relative to the scene.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._numeric import mean, median, solve
from ..field import OrientationField

__all__ = ["EgoMotion", "EgoCompensator", "estimate_ego_motion", "compensate", "MIN_MOVING", "MIN_INLIERS"]

#: Share of the valid cells that must move before camera motion is considered.
MIN_MOVING = 0.5
#: Share of the valid cells that must follow the fitted field (median over ``GATE_S``) for it to be the camera's ...
MIN_INLIERS = 0.3
#: ... and below which (same median) the camera counts as still again (hysteresis: no flicker).
MIN_INLIERS_OFF = 0.2
#: The camera counts as moving once the median share over the last ``GATE_ON_S`` seconds reaches
#: ``MIN_INLIERS``, and as still again once the median over ``GATE_S`` falls below ``MIN_INLIERS_OFF``.
GATE_ON_S = 0.2
GATE_S = 1.0
#: A cell follows the field when its residual is at most this fraction of the field there (plus the noise level).
INLIER_TOLERANCE = 0.5
#: Iterations of the reweighted fit (Cauchy weights).
ITERATIONS = 3


@dataclass(frozen=True)
class EgoMotion:
    """The camera's motion in one frame.

    Attributes
    ----------
    A : (2, 2) float64, b : (2,) float64
        The affine field ``v = A p + b`` (input pixels, px / frame); zero when
        not ``applied``.
    applied : bool
        True when the field is taken for camera motion (and subtracted).
    moving : float
        Share of the valid cells that move.
    inliers : float
        Share of the valid cells that follow the fitted field.
    speed : float
        The field's mean magnitude over the moving cells (px / frame): the
        camera's speed in the image, which sets the flow error of the residual.
    """

    A: np.ndarray
    b: np.ndarray
    applied: bool
    moving: float
    inliers: float
    speed: float = 0.0

    @property
    def divergence(self) -> float:
        return float(self.A[0, 0] + self.A[1, 1])


_NONE = (np.zeros((2, 2)), np.zeros(2))


_DIAG = np.diag_indices(3)


def _weighted_affine(X: np.ndarray, U: np.ndarray, w: np.ndarray | None) -> np.ndarray:
    """Weighted least squares ``U ~ X @ P`` for ``P`` (3, 2); X rows are ``(x, y, 1)`` (``w`` None: all 1)."""
    Xw = X if w is None else X * w[:, None]
    XwT = Xw.T
    G = XwT @ X
    G.reshape(9)[::4] += 1e-9 * max(1.0, float(G[0, 0] + G[1, 1] + G[2, 2]))  # the diagonal, as a view
    return solve(G, XwT @ U)


def _lengths(D: np.ndarray) -> np.ndarray:
    """Row lengths of an (n, 2) array (``np.hypot`` of its columns)."""
    return np.hypot(D[:, 0], D[:, 1])


def estimate_ego_motion(fld: OrientationField, *, min_moving: float = MIN_MOVING,
                        min_inliers: float = MIN_INLIERS) -> EgoMotion:
    """Fit the camera's motion to one orientation field (see the module docstring).

    Parameters
    ----------
    fld : OrientationField
    min_moving, min_inliers : float
        Shares of the valid cells that must move, and follow the fit.

    Returns
    -------
    EgoMotion
    """
    valid = fld.valid
    n_valid = int(np.count_nonzero(valid))
    moving = fld.weights > 0
    n_moving = int(np.count_nonzero(moving))
    share = n_moving / n_valid if n_valid else 0.0
    if n_valid == 0 or share < min_moving or n_moving < 6:
        return EgoMotion(*_NONE, applied=False, moving=share, inliers=0.0)
    sel = moving.ravel()  # the moving cells' rows, by compress (a boolean subscript of rows costs several times more)
    pos = fld.positions().reshape(-1, 2).compress(sel, axis=0)
    U = fld.vectors.reshape(-1, 2).compress(sel, axis=0)
    # centre and scale the coordinates so the normal equations are well conditioned
    c = mean(pos, 0)
    # column by column: an (n, 2) array less a (2,) one, or written into two columns of three, runs its
    # inner loop row by row
    d = np.empty_like(pos)
    np.subtract(pos[:, 0], c[0], out=d[:, 0])
    np.subtract(pos[:, 1], c[1], out=d[:, 1])
    s = max(float(np.maximum.reduce(np.abs(d), None)), 1.0)
    X = np.empty((len(pos), 3))
    np.divide(d[:, 0], s, out=X[:, 0])
    np.divide(d[:, 1], s, out=X[:, 1])
    X[:, 2] = 1.0
    w = None
    for _ in range(ITERATIONS):
        P = _weighted_affine(X, U, w)
        r = _lengths(U - X @ P)
        scale = max(1.4826 * float(median(r)), fld.noise_threshold, 1e-6)
        w = r / (2.385 * scale)
        w *= w
        w += 1.0
        np.divide(1.0, w, out=w)
    P = _weighted_affine(X, U, w)
    model = X @ P
    r = _lengths(U - model)
    speed = _lengths(model)
    inliers = float(np.count_nonzero(r <= INLIER_TOLERANCE * speed + fld.noise_threshold)) / n_valid
    A = (P[:2].T / s)  # (2, 2): v = A (p - c) + P[2]
    b = P[2] - A @ c
    return EgoMotion(A=A, b=b, applied=inliers >= min_inliers, moving=share, inliers=inliers,
                     speed=float(mean(speed)))


def compensate(fld: OrientationField, ego: EgoMotion) -> OrientationField:
    """The field with the camera's motion subtracted (unchanged when not applied).

    Cells that follow the camera's motion within ``INLIER_TOLERANCE`` of it
    (the background) are set to rest; the others keep their motion relative
    to the camera's.
    """
    if not ego.applied:
        return fld
    p = fld.positions()
    model = p @ ego.A.T
    m2 = model.reshape(-1, 2)  # the cells as rows, each component a column (an (h, w, 2) array and a (2,)
    m2[:, 0] += ego.b[0]       # one broadcast over the components run their inner loop cell by cell)
    m2[:, 1] += ego.b[1]
    moving = fld.weights > 0
    r2 = (fld.vectors - model).reshape(-1, 2)
    # cells that follow the camera's motion within the fit's tolerance are the scene's background:
    # their residual is flow error, which grows with the camera's speed
    follows = np.hypot(r2[:, 0], r2[:, 1]) <= INLIER_TOLERANCE * np.hypot(m2[:, 0], m2[:, 1])
    keep = moving.ravel() & ~follows
    resid = np.empty(model.shape)
    out = resid.reshape(-1, 2)
    out[:, 0] = np.where(keep, r2[:, 0], 0.0)
    out[:, 1] = np.where(keep, r2[:, 1], 0.0)
    return OrientationField.from_vectors(
        resid, block=fld.block, input_shape=fld.input_shape, noise_threshold=fld.noise_threshold,
        valid=fld.valid, coherence=fld.coherence,
    )


class EgoCompensator:
    """Streaming ego-motion compensation with a temporal decision.

    Each frame's robust affine fit is subtracted while the camera counts as
    moving: from when the median share of inlier cells over the last
    ``GATE_ON_S`` seconds reaches ``MIN_INLIERS`` until the median over the
    last ``GATE_S`` seconds falls below ``MIN_INLIERS_OFF`` (frames whose moving
    share is below ``MIN_MOVING`` count 0).

    Parameters
    ----------
    fps : float, optional
        Frame rate (30 when None).
    """

    def __init__(self, fps: float | None = None):
        from .reference import RingBuffer

        rate = float(fps) if fps else 30.0
        self._shares = RingBuffer(max(1, int(round(GATE_S * rate))))
        self._on_frames = max(1, int(round(GATE_ON_S * rate)))
        self._recent: list[float] = []
        self._on = False

    def reset(self) -> None:
        self._shares.clear()
        self._recent = []
        self._on = False

    def update(self, fld: OrientationField) -> tuple[OrientationField, EgoMotion]:
        """The compensated field and the ego-motion of the next frame."""
        ego = estimate_ego_motion(fld, min_inliers=0.0)
        self._shares.push(ego.inliers)
        self._recent = [*self._recent[-(self._on_frames - 1):], ego.inliers] if self._on_frames > 1 else [ego.inliers]
        if self._on:
            self._on = float(median(self._shares.values())) >= MIN_INLIERS_OFF
            if not self._on:
                self._recent = []
        elif float(median(self._recent)) >= MIN_INLIERS:
            self._on = True
            self._shares.fill(self._recent)  # the off-decision looks at frames since it came on
        on = self._on
        if not on:
            ego = EgoMotion(*_NONE, applied=False, moving=ego.moving, inliers=ego.inliers)
        elif not ego.applied:
            ego = EgoMotion(A=ego.A, b=ego.b, applied=True, moving=ego.moving, inliers=ego.inliers, speed=ego.speed)
        return compensate(fld, ego), ego
