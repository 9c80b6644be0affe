"""The rigid-motion flow model of a pinhole camera: rotational basis, derotation, sampling.

Camera axes: ``x`` right, ``y`` down, ``z`` forward (the optical axis), as in
OpenCV and KITTI. Image coordinates ``(x, y)`` below are relative to the
principal point, in pixels. A scene point ``P`` seen by a camera that moves by
``t`` and turns by the rotation ``R`` (the new camera's axes in the old
camera's frame) is at ``P' = R^T (P - t)`` in the new camera. For a small
rotation vector ``omega`` (``R ~ I + [omega]_x``) the flow is the sum of a
depth-free rotational part and a translational part that points away from the
focus of expansion ``e = f (t_x, t_y) / t_z`` (Longuet-Higgins & Prazdny 1980)::

    u = (x t_z - f t_x) / Z + omega_x x y / f - omega_y (f + x^2 / f) + omega_z y
    v = (y t_z - f t_y) / Z + omega_x (f + y^2 / f) - omega_y x y / f - omega_z x
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ..errors import InputError

__all__ = ["rotation_basis", "rotational_flow", "derotate", "assumed_focal", "rotation_matrix", "sample_cells"]

#: Horizontal field of view assumed when no focal length is given (degrees).
ASSUMED_HFOV_DEG = 70.0


def assumed_focal(width: int) -> float:
    """The focal length (px) of a camera ``width`` pixels wide with a 70-degree horizontal field of view."""
    return float(width) / (2.0 * math.tan(math.radians(ASSUMED_HFOV_DEG) / 2.0))


def rotation_matrix(omega) -> np.ndarray:
    """The 3x3 rotation of the rotation vector ``omega`` (radians; Rodrigues)."""
    R, _ = cv2.Rodrigues(np.asarray(omega, np.float64).reshape(3, 1))
    return R


def rotation_basis(x: np.ndarray, y: np.ndarray, focal: float) -> np.ndarray:
    """(n, 2, 3) flow per unit rotation rate: ``flow_rot = B @ omega`` (first order in ``omega``)."""
    f = float(focal)
    B = np.empty(np.shape(x) + (2, 3))
    B[..., 0, 0] = x * y / f
    B[..., 0, 1] = -(f + x * x / f)
    B[..., 0, 2] = y
    B[..., 1, 0] = f + y * y / f
    B[..., 1, 1] = -x * y / f
    B[..., 1, 2] = -x
    return B


def rotational_flow(shape, omega, focal: float, principal_point=None) -> np.ndarray:
    """The exact flow ``(H, W, 2)`` float32 of a camera that only rotates by ``omega`` (radians).

    Every pixel ``p`` moves to ``pi(K R^T K^-1 p)``; ``principal_point``
    defaults to the image centre.
    """
    H, W = int(shape[0]), int(shape[1])
    cx, cy = _principal_point((H, W), principal_point)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    x, y = xx - cx, yy - cy
    f = float(focal)
    rays = np.stack([x / f, y / f, np.ones_like(x)], -1) @ rotation_matrix(omega)  # R^T applied per row
    with np.errstate(divide="ignore", invalid="ignore"):
        qx = f * rays[..., 0] / rays[..., 2]
        qy = f * rays[..., 1] / rays[..., 2]
    out = np.stack([qx - x, qy - y], -1)
    out[rays[..., 2] <= 0] = np.nan
    return out.astype(np.float32)


def derotate(x, y, u, v, omega, focal: float):
    """The translational flow left when the rotation ``omega`` is removed exactly.

    The end point ``p + flow`` is rotated back (``pi(K R K^-1 (p + flow))``),
    so the result ``q - p`` points along the line from the focus of expansion
    whatever the size of the rotation. Returns ``(du, dv)``.
    """
    f = float(focal)
    R = rotation_matrix(omega)
    X, Y = (x + u) / f, (y + v) / f
    z = R[2, 0] * X + R[2, 1] * Y + R[2, 2]
    z = np.where(np.abs(z) < 1e-9, 1e-9, z)
    return f * (R[0, 0] * X + R[0, 1] * Y + R[0, 2]) / z - x, f * (R[1, 0] * X + R[1, 1] * Y + R[1, 2]) / z - y


def _principal_point(shape, principal_point):
    H, W = shape
    if principal_point is None:
        return (W - 1) / 2.0, (H - 1) / 2.0
    pp = np.asarray(principal_point, np.float64).ravel()
    if pp.size != 2 or not np.isfinite(pp).all():
        raise InputError(f"`principal_point` must be two finite numbers (x, y) in pixels, got {principal_point!r}")
    return float(pp[0]), float(pp[1])


def sample_cells(flow: np.ndarray, block: int, mask=None):
    """Block means of a dense flow: cell centres ``(x, y)`` (input px) and mean vectors of valid cells.

    ``mask`` (H, W) bool marks pixels to ignore (True = masked). NaN vectors
    are ignored; a cell with no valid pixel is dropped.
    """
    H, W = flow.shape[:2]
    h, w = H // block, W // block
    if h < 1 or w < 1:
        raise InputError(f"a flow of {W}x{H} px is smaller than one block of {block} px")
    f = np.asarray(flow[: h * block, : w * block], np.float32)
    yy, xx = np.mgrid[0:h, 0:w]
    cx = xx * block + (block - 1) / 2.0
    cy = yy * block + (block - 1) / 2.0
    if mask is None and np.isfinite(f).all():  # the common case, without per-pixel bookkeeping
        m = cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA).astype(np.float64)  # exact block means
        keep = np.ones((h, w), bool)
        return cx.ravel(), cy.ravel(), m[..., 0].ravel(), m[..., 1].ravel(), keep
    ok = np.isfinite(f).all(-1)
    if mask is not None:
        ok &= ~np.asarray(mask, bool)[: h * block, : w * block]
    f = np.where(ok[..., None], f, 0.0).reshape(h, block, w, block, 2)
    n = ok.reshape(h, block, w, block).sum(axis=(1, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        m = f.sum(axis=(1, 3)) / n[..., None]
    keep = n > 0
    return cx[keep], cy[keep], m[keep, 0], m[keep, 1], keep
