"""The data contract shared by every phase-portrait fit method.

Every method in the registry (:func:`flowportrait.fits.get_method`) takes one
:class:`WindowData` (a stack of ``n`` windows of ``M`` cells each) and returns one
:class:`FitResult` with per-window arrays. Positions and linear systems are in
input-frame pixel coordinates (x = column, y = row, origin at the top-left pixel
centre), vectors in pixels per frame: ``v = A p + b``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._numeric import norm2

__all__ = [
    "WindowData",
    "FitResult",
    "STATUS_OK",
    "STATUS_TOO_FEW_CELLS",
    "STATUS_SINGULAR",
    "STATUS_NOT_CONVERGED",
    "STATUS_NAMES",
    "STATUS_MESSAGES",
    "MIN_CELLS",
    "COLLINEAR_RTOL",
]

#: Fewest cells with motion for which an affine system is fitted: 6 unknowns
#: from 2 equations a cell, plus at least one residual degree of freedom per
#: component so that the uniform-vs-affine model selection is defined.
MIN_CELLS = 4

#: Collinearity: the smaller principal spread of a window's weighted cell
#: positions below this fraction of the larger one makes it singular.
COLLINEAR_RTOL = 1e-8

STATUS_OK = 0
STATUS_TOO_FEW_CELLS = 1
STATUS_SINGULAR = 2
STATUS_NOT_CONVERGED = 3

STATUS_NAMES = {
    STATUS_OK: "ok",
    STATUS_TOO_FEW_CELLS: "too_few_cells",
    STATUS_SINGULAR: "singular",
    STATUS_NOT_CONVERGED: "not_converged",
}

STATUS_MESSAGES = {
    STATUS_OK: "fit succeeded",
    STATUS_TOO_FEW_CELLS: f"fewer than {MIN_CELLS} cells with motion above the noise threshold",
    STATUS_SINGULAR: "the cells with motion are collinear: the affine system is singular",
    STATUS_NOT_CONVERGED: "the optimiser did not converge",
}


@dataclass(frozen=True)
class WindowData:
    """A stack of ``n`` windows of ``M`` cells, the input of every fit method.

    Attributes
    ----------
    positions : (n, M, 2) float64
        Cell centres ``(x, y)`` in input-frame pixels.
    vectors : (n, M, 2) float64
        Dominant flow vector of each cell, ``(dx, dy)`` in pixels per frame,
        direction restored (METHOD 2). Zero where the cell has no motion.
    orientation : (n, M) float64
        Dominant orientation ``theta`` in ``[0, pi)`` (modulo pi).
    weights : (n, M) float64
        Non-negative cell weights; 0 for cells below the noise threshold or
        masked. Every method ignores zero-weight cells.
    x, y, width, height : (n,) int64
        Each window's rectangle in input-frame pixels (``x, y`` = top-left
        corner of its first cell's block).
    cell_size : float
        Side of one cell in input pixels (the block size ``B``).
    grid_shape : tuple of int or None
        ``(rows, cols)`` of the window grid when the windows tile a field.
    offsets : (n, 2) float64 or None
        Optional shared-layout description: when every window has the same
        cell layout, ``positions = offsets[:, None, :] + layout[None]``. Fits
        use it to replace per-cell work with small matrix products.
    layout : (M, 2) float64 or None
        The shared cell layout (see ``offsets``).
    unit_vectors : (n, M, 2) float64 or None
        Precomputed ``(cos theta, sin theta)``; computed on demand otherwise.
    """

    positions: np.ndarray
    vectors: np.ndarray
    orientation: np.ndarray
    weights: np.ndarray
    x: np.ndarray
    y: np.ndarray
    width: np.ndarray
    height: np.ndarray
    cell_size: float = 1.0
    grid_shape: tuple[int, int] | None = None
    offsets: np.ndarray | None = None
    layout: np.ndarray | None = None
    unit_vectors: np.ndarray | None = None

    def __post_init__(self) -> None:
        n, m = self.weights.shape
        if self.positions.shape != (n, m, 2) or self.vectors.shape != (n, m, 2):
            raise ValueError(
                "WindowData arrays disagree: positions "
                f"{self.positions.shape}, vectors {self.vectors.shape}, weights {self.weights.shape}"
            )
        if self.orientation.shape != (n, m):
            raise ValueError(f"orientation must have shape {(n, m)}, got {self.orientation.shape}")

    @property
    def n_windows(self) -> int:
        return int(self.weights.shape[0])

    @property
    def n_cells(self) -> int:
        """Cells per window, ``M``."""
        return int(self.weights.shape[1])

    @property
    def unit(self) -> np.ndarray:
        """(n, M, 2) unit orientation vectors ``(cos theta, sin theta)``."""
        if self.unit_vectors is not None:
            return self.unit_vectors
        return np.stack([np.cos(self.orientation), np.sin(self.orientation)], axis=-1)

    @property
    def magnitude(self) -> np.ndarray:
        """(n, M) length of each cell's dominant vector."""
        return norm2(self.vectors[..., 0], self.vectors[..., 1])

    def subset(self, index) -> "WindowData":
        """The windows selected by ``index`` (an int array or boolean mask)."""
        index = np.asarray(index)
        if index.dtype == bool:
            index = np.flatnonzero(index)
        return WindowData(
            positions=self.positions[index],
            vectors=self.vectors[index],
            orientation=self.orientation[index],
            weights=self.weights[index],
            x=self.x[index],
            y=self.y[index],
            width=self.width[index],
            height=self.height[index],
            cell_size=self.cell_size,
            grid_shape=None,
            offsets=None if self.offsets is None else self.offsets[index],
            layout=self.layout,
            unit_vectors=None if self.unit_vectors is None else self.unit_vectors[index],
        )

    @classmethod
    def from_points(cls, positions, vectors, weights=None, cell_size: float = 1.0) -> "WindowData":
        """Build windows from raw points and vectors, for use on any vector field.

        Parameters
        ----------
        positions : (n, M, 2) or (M, 2) array_like
            Point coordinates ``(x, y)``; an (M, 2) array with (n, M, 2)
            vectors is one layout shared by all windows (fits use it).
        vectors : (n, M, 2) or (M, 2) array_like
            Vectors ``(dx, dy)`` at those points.
        weights : (n, M) or (M,) array_like, optional
            Defaults to 1 where the vector is non-zero and finite.
        """
        p = np.asarray(positions, dtype=np.float64)
        v = np.asarray(vectors, dtype=np.float64)
        layout = None
        if p.ndim == 2 and v.ndim == 3:  # one layout shared by every window
            layout = p
            p = np.broadcast_to(p, v.shape)
        elif p.ndim == 3 and p.shape[0] > 1 and p.strides[0] == 0:  # a broadcast layout
            layout = p[0]
        if p.ndim == 2:
            p, v = p[None], v[None]
            if weights is not None:
                weights = np.asarray(weights, dtype=np.float64)[None]
        if p.shape != v.shape or p.ndim != 3 or p.shape[-1] != 2:
            raise ValueError(
                f"positions and vectors must both have shape (n, M, 2) or (M, 2); got {p.shape} and {v.shape}"
            )
        finite = np.isfinite(v).all(-1) & np.isfinite(p).all(-1)
        v = np.where(finite[..., None], v, 0.0)
        mag = norm2(v[..., 0], v[..., 1])
        if weights is None:
            w = (finite & (mag > 0)).astype(np.float64)
        else:
            w = np.where(finite, np.asarray(weights, dtype=np.float64), 0.0)
        theta = np.mod(np.arctan2(v[..., 1], v[..., 0]), np.pi)
        pf = np.where(finite[..., None], p, np.nan)
        anyf = finite.any(1)[:, None]
        lo = np.where(anyf, np.nanmin(np.where(anyf[..., None], pf, 0.0), axis=1), 0.0)
        hi = np.where(anyf, np.nanmax(np.where(anyf[..., None], pf, 0.0), axis=1), 0.0)
        half = cell_size / 2.0
        x0 = np.floor(lo[:, 0] - half + 0.5).astype(np.int64)
        y0 = np.floor(lo[:, 1] - half + 0.5).astype(np.int64)
        width = np.ceil(hi[:, 0] - lo[:, 0] + cell_size).astype(np.int64)
        height = np.ceil(hi[:, 1] - lo[:, 1] + cell_size).astype(np.int64)
        offsets = None
        if layout is not None:
            layout = np.ascontiguousarray(layout)
            offsets = np.zeros((p.shape[0], 2))
        return cls(p, v, theta, w, x0, y0, width, height, float(cell_size), None,
                   offsets=offsets, layout=layout)


@dataclass(frozen=True)
class FitResult:
    """Per-window result of a phase-portrait fit (``v = A p + b``).

    Attributes
    ----------
    method : str
        Registry name of the method that produced it.
    A : (n, 2, 2) float64
        Linear part, in input pixel coordinates (1 / frame).
    b : (n, 2) float64
        Offset, px / frame.
    fit : (n,) float64
        Fit ``C`` of eq. 4.27 in ``[0, 1]``, 1 = perfect; NaN where not fitted.
    status : (n,) int8
        :data:`STATUS_NAMES` code of each window; see :meth:`message`.
    signed : bool
        True when the method knows the sign of ``(A, b)`` (vector fits). False
        for orientation-only fits, whose ``(A, b)`` are known up to a non-zero
        scale of either sign: stability and rotation are then unknown.
    uniform : (n,) bool
        The model-selection verdict that a pure translation explains the
        window as well as the affine system, given the residual noise.
    cov : (n, 4, 4) float64 or None
        Covariance of ``(a, b, c, d) = A.ravel()`` when the method estimates
        it; the classifier uses it to decide the exact-equality types.
    n_cells : (n,) int64
        Cells with non-zero weight used by the fit.
    residual : (n,) float64
        Root-mean-square residual of the fit (px / frame for vector fits, the
        mean ``|sin|`` orientation error for orientation fits).
    extras : dict
        Method-specific diagnostics (iterations, objective, ...).
    n_effective : (n,) float64 or None
        Effective number of independent cells ``M_eff = n_cells / f`` behind
        ``cov`` and the uniform test, ``f`` the variance inflation of the
        residuals' spatial autocorrelation (:mod:`flowportrait.fits._ncells`);
        None where the method does not estimate it.
    """

    method: str
    A: np.ndarray
    b: np.ndarray
    fit: np.ndarray
    status: np.ndarray
    signed: bool
    uniform: np.ndarray
    n_cells: np.ndarray
    residual: np.ndarray
    cov: np.ndarray | None = None
    extras: dict[str, Any] = field(default_factory=dict)
    n_effective: np.ndarray | None = None

    @property
    def n_windows(self) -> int:
        return int(self.status.shape[0])

    @property
    def ok(self) -> np.ndarray:
        """(n,) bool, windows whose fit succeeded."""
        return self.status == STATUS_OK

    @property
    def critical_point(self) -> np.ndarray:
        """(n, 2) ``p0 = -A^-1 b``; NaN where ``A`` is singular or the fit failed."""
        return critical_points(self.A, self.b, self.ok)

    def status_name(self, i: int) -> str:
        return STATUS_NAMES[int(self.status[i])]

    def message(self, i: int) -> str:
        return STATUS_MESSAGES[int(self.status[i])]


def critical_points(A: np.ndarray, b: np.ndarray, valid: np.ndarray | None = None, rtol: float = 1e-9) -> np.ndarray:
    """Critical points ``-A^-1 b`` of a stack of systems, NaN where ``A`` is singular.

    Uses the closed-form 2x2 inverse; ``A`` counts as singular when
    ``|det A| <= rtol * ||A||_F^2``.
    """
    A = np.asarray(A, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a11, a12, a21, a22 = A[..., 0, 0], A[..., 0, 1], A[..., 1, 0], A[..., 1, 1]
    det = a11 * a22 - a12 * a21
    scale = np.einsum("...ij,...ij->...", A, A)
    good = np.abs(det) > rtol * scale
    if valid is not None:
        good &= valid
    safe = np.where(good, det, 1.0)
    x = -(a22 * b[..., 0] - a12 * b[..., 1]) / safe
    y = -(-a21 * b[..., 0] + a11 * b[..., 1]) / safe
    out = np.stack([x, y], axis=-1)
    out[~good] = np.nan
    return out
