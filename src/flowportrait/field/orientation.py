"""Dominant orientation field (METHOD 2; thesis 4.1, eq. 4.1-4.2; Rao & Jain 1992)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import check_flow, check_nonneg_float, check_positive_int

__all__ = ["OrientationField", "dominant_orientation"]


@dataclass(frozen=True)
class OrientationField:
    """One dominant vector per ``B x B`` block of a dense flow field.

    Attributes
    ----------
    theta : (h, w) float64
        Dominant orientation in ``[0, pi)`` (modulo pi), eq. 4.1 with the 1/2.
    direction : (h, w) float64
        Restored direction in ``(-pi, pi]``: ``theta`` or ``theta + pi``,
        whichever the block's flow points along.
    magnitude : (h, w) float64
        ``rho``, the mean magnitude projected on the dominant orientation
        (px / frame); 0 where the block has no valid flow.
    coherence : (h, w) float64
        ``sum |G cos(theta - theta_hat)| / sum G`` in ``[0, 1]``; 0 where the
        block has no motion.
    weights : (h, w) float64
        1 where ``magnitude > noise_threshold`` and the block has valid flow,
        else 0. Every fit ignores zero-weight cells.
    valid : (h, w) bool
        The block has at least one valid (finite, unmasked) flow vector.
    block : int
        Block size ``B`` in input pixels.
    input_shape : (int, int)
        ``(H, W)`` of the flow the field was computed from.
    noise_threshold : float
        The threshold that made ``weights``.
    """

    theta: np.ndarray
    direction: np.ndarray
    magnitude: np.ndarray
    coherence: np.ndarray
    weights: np.ndarray
    valid: np.ndarray
    block: int
    input_shape: tuple[int, int]
    noise_threshold: float

    @property
    def shape(self) -> tuple[int, int]:
        """``(h, w)`` of the reduced field."""
        return tuple(self.theta.shape)  # type: ignore[return-value]

    @property
    def vectors(self) -> np.ndarray:
        """(h, w, 2) reduced vector field ``rho * (cos, sin)(direction)``, px / frame."""
        return np.stack(
            [self.magnitude * np.cos(self.direction), self.magnitude * np.sin(self.direction)], axis=-1
        )

    def with_threshold(self, noise_threshold: float) -> "OrientationField":
        """The same field with weights recomputed for another noise threshold."""
        from dataclasses import replace

        t = check_nonneg_float("noise_threshold", noise_threshold)
        w = (self.valid & (self.magnitude > t)).astype(np.float64)
        return replace(self, weights=w, noise_threshold=t)

    @classmethod
    def from_vectors(cls, vectors, *, block: int, input_shape, noise_threshold: float = 0.0,
                     valid=None, coherence=None) -> "OrientationField":
        """An orientation field from a reduced vector field (e.g. a temporal average).

        Parameters
        ----------
        vectors : (h, w, 2) array_like
            One vector per cell, px / frame; NaN cells are invalid.
        block : int
            Side of a cell in input pixels.
        input_shape : (H, W)
            The input frame's shape.
        noise_threshold : float
            Cells whose length is not above it get weight 0.
        valid : (h, w) bool, optional
            Cells with data (default: finite vectors).
        coherence : (h, w) float, optional
            Carried over as is (default 1 where there is motion).
        """
        v = np.asarray(vectors, dtype=np.float64)
        ok = np.isfinite(v).all(-1) if valid is None else (np.asarray(valid, bool) & np.isfinite(v).all(-1))
        v = np.where(ok[..., None], v, 0.0)
        mag = np.hypot(v[..., 0], v[..., 1])
        direction = np.arctan2(v[..., 1], v[..., 0])
        coh = (mag > 0).astype(np.float64) if coherence is None else np.asarray(coherence, dtype=np.float64)
        return cls(
            theta=np.mod(direction, np.pi),
            direction=direction,
            magnitude=mag,
            coherence=coh,
            weights=(ok & (mag > noise_threshold)).astype(np.float64),
            valid=ok,
            block=int(block),
            input_shape=tuple(int(s) for s in input_shape),
            noise_threshold=float(noise_threshold),
        )

    def positions(self) -> np.ndarray:
        """(h, w, 2) block centres ``(x, y)`` in input-frame pixels."""
        h, w = self.shape
        c = (self.block - 1) / 2.0
        xs = np.arange(w) * self.block + c
        ys = np.arange(h) * self.block + c
        X, Y = np.meshgrid(xs, ys)
        return np.stack([X, Y], axis=-1)


def dominant_orientation(flow, block: int = 8, noise_threshold: float = 0.0) -> OrientationField:
    """Reduce a dense flow field to its dominant orientation field.

    Parameters
    ----------
    flow : (H, W, 2) array_like
        Dense flow, ``[..., 0] = dx``, ``[..., 1] = dy`` (px / frame). NaN or
        infinite vectors are masked cells and contribute nothing.
    block : int
        Block size ``B``. The field has ``(H // B, W // B)`` cells; the last
        ``H % B`` rows and ``W % B`` columns, which do not fill a block, are
        dropped (as 320x240 -> 40x30 with ``B = 8`` in the thesis).
    noise_threshold : float
        Blocks whose projected magnitude ``rho`` is not above this
        (px / frame) get weight 0 (Table 5.1 uses 0.05).

    Returns
    -------
    OrientationField

    Notes
    -----
    With ``G``, ``theta`` the magnitude and angle of each valid flow vector in a
    block (METHOD 2):

    .. math::
        \\hat\\theta = \\tfrac12 \\operatorname{atan2}\\Big(\\sum G^2 \\sin 2\\theta,
        \\sum G^2 \\cos 2\\theta\\Big), \\qquad
        \\rho = \\frac{1}{n}\\sum |G \\cos(\\theta - \\hat\\theta)|

    where ``n`` is the number of valid pixels in the block (``B^2`` without
    masking). The coherence is ``sum |G cos(theta - theta_hat)| / sum G`` and
    the direction is ``theta_hat`` flipped by pi where
    ``sum G cos(theta - theta_hat) < 0``. ``G^2 cos 2theta = dx^2 - dy^2`` and
    ``G^2 sin 2theta = 2 dx dy``, so no angle is computed per pixel.

    References
    ----------
    A. R. Rao, R. C. Jain, "Computerized flow field analysis: oriented texture
    fields", IEEE TPAMI 14(7), 1992.

    Examples
    --------
    >>> import numpy as np
    >>> flow = np.zeros((16, 16, 2), np.float32); flow[..., 0] = -2.0
    >>> f = dominant_orientation(flow, block=8)
    >>> f.shape, float(f.magnitude[0, 0]), round(float(f.direction[0, 0]), 6)
    ((2, 2), 2.0, 3.141593)
    """
    flow = check_flow(flow, allow_nan=True)
    block = check_positive_int("block", block, maximum=min(flow.shape[:2]),
                               context=f"the flow ({flow.shape[1]}x{flow.shape[0]})")
    noise_threshold = check_nonneg_float("noise_threshold", noise_threshold)
    H, W = flow.shape[:2]
    h, w = H // block, W // block
    f = np.asarray(flow[: h * block, : w * block], dtype=np.float64)
    u, v = f[..., 0], f[..., 1]
    ok = np.isfinite(u) & np.isfinite(v)
    u = np.where(ok, u, 0.0)
    v = np.where(ok, v, 0.0)

    def bsum(a):
        return a.reshape(h, block, w, block).sum(axis=(1, 3))

    c2 = bsum(u * u - v * v)
    s2 = bsum(2.0 * u * v)
    theta = 0.5 * np.arctan2(s2, c2)
    ct = np.repeat(np.repeat(np.cos(theta), block, 0), block, 1)
    st = np.repeat(np.repeat(np.sin(theta), block, 0), block, 1)
    proj = u * ct + v * st
    sum_abs = bsum(np.abs(proj))
    sum_signed = bsum(proj)
    sum_g = bsum(np.hypot(u, v))
    n_valid = bsum(ok.astype(np.float64))
    valid = n_valid > 0
    rho = np.where(valid, sum_abs / np.maximum(n_valid, 1.0), 0.0)
    coherence = np.where(sum_g > 0, sum_abs / np.where(sum_g > 0, sum_g, 1.0), 0.0)
    direction = np.where(sum_signed < 0, theta + np.pi, theta)
    direction = np.arctan2(np.sin(direction), np.cos(direction))
    theta = np.mod(theta, np.pi)
    weights = (valid & (rho > noise_threshold)).astype(np.float64)
    return OrientationField(
        theta=theta,
        direction=direction,
        magnitude=rho,
        coherence=np.clip(coherence, 0.0, 1.0),
        weights=weights,
        valid=valid,
        block=block,
        input_shape=(H, W),
        noise_threshold=noise_threshold,
    )
