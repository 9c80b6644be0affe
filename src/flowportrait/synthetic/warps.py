"""Real textures warped by a known linear motion: ground truth for fits on real flow.

A bundled scikit-image texture is the first frame; the second is the same
texture moved by ``p -> p + A p + b`` (every pixel ``p`` of the first frame
lands at ``p + v(p)``), resampled with ``cv2.remap`` through the exact inverse
map ``p = (I + A)^-1 (p' - b)``. The flow from the first frame to the second is
then exactly ``v(p) = A p + b`` at the first frame's pixels, whatever flow
method estimates it, and the phase-portrait type is that of ``A``.

Coordinates follow METHOD.md: ``p = (x, y)``, ``x`` = column, ``y`` = row,
origin at the top-left pixel centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import FlowPortraitError
from .fields import CRITICAL_POINT_MODES, OUTSIDE_DISTANCE, random_system

__all__ = ["TEXTURES", "WarpCase", "warp_image", "texture", "random_warp"]

#: scikit-image samples with texture everywhere (gray, 512 x 512 or larger).
TEXTURES: tuple[str, ...] = ("camera", "brick", "grass", "gravel", "astronaut", "chelsea")


@dataclass(frozen=True)
class WarpCase:
    """Two frames of a real texture and the known linear motion between them.

    Attributes
    ----------
    frames : (2, H, W) uint8
    A : (2, 2) float64, b : (2,) float64
        The motion ``v(p) = A p + b`` in px / frame, frame pixels.
    kind : str
        Phase-portrait type of ``A``.
    critical_point : (x, y)
        ``-A^-1 b`` in frame pixels.
    texture : str
        The scikit-image sample used.
    """

    frames: np.ndarray
    A: np.ndarray
    b: np.ndarray
    kind: str
    critical_point: tuple[float, float]
    texture: str

    @property
    def flow(self) -> np.ndarray:
        """(H, W, 2) float32 true flow ``A p + b``."""
        H, W = self.frames.shape[1:]
        y, x = np.mgrid[0:H, 0:W].astype(np.float64)
        p = np.stack([x, y], -1)
        return (p @ self.A.T + self.b).astype(np.float32)


def warp_image(img: np.ndarray, A, b) -> np.ndarray:
    """``img`` moved by ``p -> p + A p + b``: ``out(p') = img((I + A)^-1 (p' - b))``.

    Bicubic resampling, reflected borders.
    """
    import cv2

    A = np.asarray(A, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    M = np.eye(2) + A
    if abs(np.linalg.det(M)) < 1e-6:
        raise FlowPortraitError("I + A is singular: the motion folds the image")
    Minv = np.linalg.inv(M)
    H, W = img.shape[:2]
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    q = np.stack([x - b[0], y - b[1]], -1) @ Minv.T
    mx, my = q[..., 0].astype(np.float32), q[..., 1].astype(np.float32)
    return cv2.remap(img, mx, my, interpolation=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT_101)


def texture(name: str, size: int, rng, zoom: float = 3.0) -> np.ndarray:
    """A random square crop of a scikit-image sample of side ``zoom * size``, reduced to ``size``, gray uint8.

    The reduction (area averaging) keeps the crop textured at every pixel.
    """
    import cv2
    from skimage import data

    if name not in TEXTURES:
        raise FlowPortraitError(f"unknown texture {name!r}; one of {', '.join(TEXTURES)}")
    img = getattr(data, name)()
    if img.ndim == 3:
        img = (img[..., :3].astype(np.float64) @ np.array([0.299, 0.587, 0.114])).round().astype(np.uint8)
    gen = np.random.default_rng(rng)
    H, W = img.shape
    side = int(round(zoom * size))
    if side > min(H, W) or size < 1:
        raise FlowPortraitError(f"`zoom * size` must be at most {min(H, W)} for {name!r}, got {side}")
    y0 = int(gen.integers(0, H - side + 1))
    x0 = int(gen.integers(0, W - side + 1))
    crop = img[y0 : y0 + side, x0 : x0 + side]
    return np.ascontiguousarray(cv2.resize(crop, (size, size), interpolation=cv2.INTER_AREA))


def random_warp(kind: str, rng, *, size: int = 64, critical_point="inside", max_motion: float = 2.0,
                texture_name: str | None = None) -> WarpCase:
    """A real texture warped by a random linear motion of a known type.

    Parameters
    ----------
    kind : str
        node, saddle, star_node, improper_node, center or spiral.
    rng : int or numpy.random.Generator
    size : int
        Frame side in px.
    critical_point : "inside", "edge" or "outside"
        Inside the frame (its central 80 %), on its border, or ``3 * size``
        from its centre.
    max_motion : float
        Largest displacement over the frame, px.
    texture_name : str, optional
        One of :data:`TEXTURES`; random by default.
    """
    gen = np.random.default_rng(rng)
    if critical_point not in CRITICAL_POINT_MODES:
        raise FlowPortraitError(f"`critical_point` must be one of {', '.join(CRITICAL_POINT_MODES)}, got {critical_point!r}")
    if kind == "uniform":
        raise FlowPortraitError("random_warp makes linear motions with a critical point; 'uniform' has none")
    A = random_system(kind, gen)
    hi = size - 1.0
    if critical_point == "inside":
        p0 = gen.uniform(0.1 * hi, 0.9 * hi, 2)
    elif critical_point == "edge":
        t = gen.uniform(0.0, hi)
        p0 = np.array([(t, 0.0), (hi, t), (t, hi), (0.0, t)][int(gen.integers(4))])
    else:
        phi = gen.uniform(0.0, 2.0 * np.pi)
        p0 = hi / 2.0 + OUTSIDE_DISTANCE * size * np.array([np.cos(phi), np.sin(phi)])
    corners = np.array([[0.0, 0.0], [hi, 0.0], [0.0, hi], [hi, hi]])
    A = A * (max_motion / np.abs((corners - p0) @ A.T).max())
    b = -A @ p0
    name = texture_name or TEXTURES[int(gen.integers(len(TEXTURES)))]
    img = texture(name, size, gen)
    frames = np.stack([img, warp_image(img, A, b)])
    return WarpCase(frames=frames, A=A, b=b, kind=kind, critical_point=(float(p0[0]), float(p0[1])), texture=name)
