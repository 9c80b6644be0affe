"""Analytic linear vector fields with a known phase portrait.

These are the ground truth for tests and benchmarks of the window fits and the
classifier: a field ``v(p) = A p + b`` sampled on a grid, with ``A`` drawn with
a known eigen-structure and a safety margin from the class boundaries.

Coordinates follow METHOD.md, Conventions: ``p = (x, y)``, ``x`` = column,
``y`` = row (pointing down), ``v[..., 0]`` = dx, ``v[..., 1]`` = dy. Because y
points down, a rotation that looks clockwise on screen has
``A[1, 0] - A[0, 1] > 0``.
"""

from __future__ import annotations

from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np

from ..errors import FlowPortraitError

__all__ = [
    "PORTRAIT_KINDS",
    "STABILITIES",
    "ROTATIONS",
    "SyntheticField",
    "affine_field",
    "random_system",
    "random_portrait_field",
]

PORTRAIT_KINDS: tuple[str, ...] = (
    "node",
    "saddle",
    "star_node",
    "improper_node",
    "center",
    "spiral",
    "uniform",
)
STABILITIES: tuple[str, ...] = ("stable", "unstable")
ROTATIONS: tuple[str, ...] = ("cw", "ccw")
CRITICAL_POINT_MODES: tuple[str, ...] = ("inside", "edge", "outside")

# Kinds for which the sign of the real parts / the sense of rotation is a choice.
_HAS_STABILITY = frozenset({"node", "star_node", "improper_node", "spiral"})
_HAS_ROTATION = frozenset({"center", "spiral"})

# Class margins (see random_system).
NODE_MIN_RATIO = 2.5
NODE_MAX_RATIO = 5.0
SADDLE_MAX_RATIO = 4.0
IMPROPER_MIN_NILPOTENT = 0.8
IMPROPER_MAX_NILPOTENT = 2.0
SPIRAL_MIN_RE_IM = 0.35
SPIRAL_MAX_RE_IM = 1.5
MAX_ANISOTROPY = 1.5
OUTSIDE_DISTANCE = 3.0  # in window sizes


@dataclass(frozen=True)
class SyntheticField:
    """A sampled linear field ``v = A p + b`` with its ground truth.

    Attributes
    ----------
    flow : ndarray, float64, shape (size, size, 2)
        The sampled field (plus noise, if any) at ``p = (col, row)``.
    A : ndarray, float64, shape (2, 2)
        The system matrix.
    b : ndarray, float64, shape (2,)
        The offset; ``b = -A p0`` except for ``"uniform"``.
    critical_point : tuple of float or None
        ``p0 = (x, y)`` with ``A p0 + b = 0``; None for ``"uniform"``.
    kind : str
        One of :data:`PORTRAIT_KINDS`.
    stability : str or None
        ``"stable"``/``"unstable"`` (sign of the real parts) for node,
        star_node, improper_node and spiral; None for the other kinds.
    rotation : str or None
        ``"cw"``/``"ccw"`` on screen (y down) for center and spiral; else None.
    noise_sigma : float
        Standard deviation of the Gaussian noise added to each component.
    """

    flow: np.ndarray
    A: np.ndarray
    b: np.ndarray
    critical_point: tuple[float, float] | None
    kind: str
    stability: str | None
    rotation: str | None
    noise_sigma: float = 0.0


# --------------------------------------------------------------------------- helpers


def _rng(rng) -> np.random.Generator:
    try:
        return np.random.default_rng(rng)
    except (TypeError, ValueError):
        raise FlowPortraitError(
            f"`rng` must be a seed (int) or numpy.random.Generator, got {type(rng).__name__}"
        ) from None


def _check_choice(name: str, value, allowed: tuple[str, ...], *, optional: bool) -> None:
    if value is None and optional:
        return
    if not isinstance(value, str) or value not in allowed:
        extra = " or None" if optional else ""
        raise FlowPortraitError(
            f"`{name}` must be one of {', '.join(map(repr, allowed))}{extra}, got {value!r}"
        )


def _check_kind(kind) -> None:
    if not isinstance(kind, str) or kind not in PORTRAIT_KINDS:
        raise FlowPortraitError(
            f"unknown portrait kind {kind!r}; choose one of: {', '.join(PORTRAIT_KINDS)}"
        )


def _is_real(value) -> bool:
    return isinstance(value, Real) and not isinstance(value, bool) and bool(np.isfinite(value))


def _positive_real(name: str, value) -> float:
    if not _is_real(value) or value <= 0:
        raise FlowPortraitError(f"`{name}` must be a finite positive number, got {value!r}")
    return float(value)


def _rotation(phi: float) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s], [s, c]])


def _conjugate(M: np.ndarray, rng: np.random.Generator, *, anisotropic: bool) -> np.ndarray:
    """``S M S^-1`` with ``S = R(phi) diag(1, k)``: random orientation, det S > 0.

    Similarity keeps the eigenvalues and (det S > 0) the sense of rotation.
    """
    phi = rng.uniform(0.0, 2.0 * np.pi)
    R = _rotation(phi)
    if anisotropic:
        k = float(np.exp(rng.uniform(-np.log(MAX_ANISOTROPY), np.log(MAX_ANISOTROPY))))
        S = R @ np.diag([1.0, k])
        S_inv = np.diag([1.0, 1.0 / k]) @ R.T
    else:
        S, S_inv = R, R.T
    return S @ M @ S_inv


# --------------------------------------------------------------------------- public


def affine_field(A, b, shape, *, origin=(0.0, 0.0), spacing=1.0) -> np.ndarray:
    """Sample ``v = A p + b`` on a regular grid.

    Parameters
    ----------
    A : array_like, shape (2, 2)
        System matrix.
    b : array_like, shape (2,)
        Offset.
    shape : tuple of int (H, W)
        Number of rows and columns.
    origin : tuple of float (x0, y0), optional
        Position of cell ``(row=0, col=0)``.
    spacing : float, optional
        Distance between neighbouring cells, the same along x and y.

    Returns
    -------
    flow : ndarray, float64, shape (H, W, 2)
        ``flow[row, col] = A p + b`` with
        ``p = (x, y) = origin + spacing * (col, row)``; ``[..., 0]`` = dx,
        ``[..., 1]`` = dy.

    Notes
    -----
    With ``origin = (B - 1) / 2`` and ``spacing = B`` the grid is the cell
    centres of a ``B x B`` block reduction, in input-frame pixels.

    Examples
    --------
    >>> v = affine_field([[1, 0], [0, -1]], [0, 0], (2, 3))
    >>> v[1, 2].tolist()  # p = (x=2, y=1)
    [2.0, -1.0]
    """
    A = np.asarray(A, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if A.shape != (2, 2) or not np.isfinite(A).all():
        raise FlowPortraitError(f"`A` must be a finite (2, 2) array, got shape {A.shape}")
    if b.shape != (2,) or not np.isfinite(b).all():
        raise FlowPortraitError(f"`b` must be a finite (2,) array, got shape {b.shape}")
    if (
        not isinstance(shape, (tuple, list))
        or len(shape) != 2
        or not all(isinstance(n, Integral) and not isinstance(n, bool) and n >= 1 for n in shape)
    ):
        raise FlowPortraitError(f"`shape` must be a pair of positive ints (H, W), got {shape!r}")
    origin = np.asarray(origin, dtype=np.float64)
    if origin.shape != (2,) or not np.isfinite(origin).all():
        raise FlowPortraitError(f"`origin` must be a finite pair (x0, y0), got {origin.tolist()!r}")
    spacing = _positive_real("spacing", spacing)
    h, w = int(shape[0]), int(shape[1])
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float64)
    p = np.stack([origin[0] + spacing * cols, origin[1] + spacing * rows], axis=-1)
    return p @ A.T + b


def random_system(kind, rng, *, stability=None, rotation=None, scale=1.0) -> np.ndarray:
    """Draw a random 2x2 system matrix of a given phase-portrait kind.

    Parameters
    ----------
    kind : str
        One of :data:`PORTRAIT_KINDS`.
    rng : int or numpy.random.Generator
        Seed or generator; the global state is never used.
    stability : {"stable", "unstable"} or None, optional
        Sign of the real parts (negative = stable). Only for node, star_node,
        improper_node and spiral; None draws it at random.
    rotation : {"cw", "ccw"} or None, optional
        On-screen sense (y down; ``"cw"`` has ``A[1,0] - A[0,1] > 0``). Only
        for center and spiral; None draws it at random.
    scale : float, optional
        The largest eigenvalue modulus lies in ``[0.5, 1] * scale``.

    Returns
    -------
    A : ndarray, float64, shape (2, 2)

    Notes
    -----
    Each kind keeps a margin from the class boundaries:

    - node: real eigenvalues of one sign, ratio of magnitudes in [2.5, 5];
    - saddle: real eigenvalues of opposite signs, magnitude ratio in [1/4, 4];
    - star_node: exactly ``lambda * I``;
    - improper_node: ``lambda * I + N`` with ``N`` nilpotent (rank 1),
      ``||N|| = |c|`` in ``[0.8, 2] * |lambda|``, conjugated by a rotation;
    - center: eigenvalues ``+-i w``, trace exactly 0;
    - spiral: eigenvalues ``a +- i w`` with ``|a| / |w|`` in [0.35, 1.5];
    - uniform: the zero matrix.

    Node, saddle, center and spiral are conjugated by ``S = R(phi) diag(1, k)``
    with a random angle and a mild anisotropy ``k`` in [1/1.5, 1.5], so their
    eigenvectors are not orthogonal and a center is not a pure rotation matrix.

    Examples
    --------
    >>> A = random_system("saddle", 0)
    >>> ev = np.linalg.eigvals(A)
    >>> bool(ev.real.min() < 0 < ev.real.max())
    True
    """
    _check_kind(kind)
    _check_choice("stability", stability, STABILITIES, optional=True)
    _check_choice("rotation", rotation, ROTATIONS, optional=True)
    if stability is not None and kind not in _HAS_STABILITY:
        raise FlowPortraitError(
            f"`stability` applies to {', '.join(sorted(_HAS_STABILITY))} only, not {kind!r}; "
            f"got {stability!r}"
        )
    if rotation is not None and kind not in _HAS_ROTATION:
        raise FlowPortraitError(
            f"`rotation` applies to {', '.join(sorted(_HAS_ROTATION))} only, not {kind!r}; "
            f"got {rotation!r}"
        )
    scale = _positive_real("scale", scale)
    gen = _rng(rng)

    if kind == "uniform":
        return np.zeros((2, 2))

    if stability is None:
        stability = STABILITIES[gen.integers(2)]
    if rotation is None:
        rotation = ROTATIONS[gen.integers(2)]
    sign = -1.0 if stability == "stable" else 1.0
    sense = 1.0 if rotation == "cw" else -1.0
    big = scale * gen.uniform(0.5, 1.0)

    if kind == "node":
        ratio = gen.uniform(NODE_MIN_RATIO, NODE_MAX_RATIO)
        M = np.diag([sign * big, sign * big / ratio])
        return _conjugate(M, gen, anisotropic=True)
    if kind == "saddle":
        ratio = float(np.exp(gen.uniform(0.0, np.log(SADDLE_MAX_RATIO))))
        pos_is_big = gen.integers(2) == 1
        M = np.diag([big, -big / ratio]) if pos_is_big else np.diag([-big, big / ratio])
        return _conjugate(M, gen, anisotropic=True)
    if kind == "star_node":
        lam = sign * big
        return np.array([[lam, 0.0], [0.0, lam]])
    if kind == "improper_node":
        lam = sign * big
        c = gen.choice([-1.0, 1.0]) * abs(lam) * gen.uniform(
            IMPROPER_MIN_NILPOTENT, IMPROPER_MAX_NILPOTENT
        )
        R = _rotation(gen.uniform(0.0, 2.0 * np.pi))
        N = R @ np.array([[0.0, c], [0.0, 0.0]]) @ R.T
        return lam * np.eye(2) + N
    if kind == "center":
        w = sense * big
        A = _conjugate(np.array([[0.0, -w], [w, 0.0]]), gen, anisotropic=True)
        A[1, 1] = -A[0, 0]  # trace exactly 0 (removes round-off only)
        return A
    # spiral: modulus `big`, |a|/|w| = q
    q = gen.uniform(SPIRAL_MIN_RE_IM, SPIRAL_MAX_RE_IM)
    w = big / np.sqrt(1.0 + q * q)
    a = sign * q * w
    w *= sense
    return _conjugate(np.array([[a, -w], [w, a]]), gen, anisotropic=True)


def _stability_of(kind: str, A: np.ndarray) -> str | None:
    if kind not in _HAS_STABILITY:
        return None
    return "stable" if np.trace(A) < 0 else "unstable"


def _rotation_of(kind: str, A: np.ndarray) -> str | None:
    if kind not in _HAS_ROTATION:
        return None
    return "cw" if A[1, 0] - A[0, 1] > 0 else "ccw"


def _critical_point(mode, size: int, gen: np.random.Generator) -> np.ndarray:
    hi = float(size - 1)
    if mode is None or (isinstance(mode, str) and mode == "inside"):
        return gen.uniform(0.0, hi, size=2)
    if isinstance(mode, str):
        if mode == "edge":
            # uniform on the perimeter of the cell-centre square [0, hi]^2
            side = gen.integers(4)
            t = gen.uniform(0.0, hi)
            return np.array([(t, 0.0), (hi, t), (t, hi), (0.0, t)][side], dtype=np.float64)
        if mode == "outside":
            phi = gen.uniform(0.0, 2.0 * np.pi)
            centre = np.array([hi / 2.0, hi / 2.0])
            return centre + OUTSIDE_DISTANCE * size * np.array([np.cos(phi), np.sin(phi)])
        raise FlowPortraitError(
            f"`critical_point` must be None, an (x, y) pair or one of "
            f"{', '.join(map(repr, CRITICAL_POINT_MODES))}, got {mode!r}"
        )
    p0 = np.asarray(mode, dtype=np.float64) if _is_pair(mode) else None
    if p0 is None or not np.isfinite(p0).all():
        raise FlowPortraitError(
            f"`critical_point` must be None, a finite (x, y) pair or one of "
            f"{', '.join(map(repr, CRITICAL_POINT_MODES))}, got {mode!r}"
        )
    return p0


def _is_pair(value) -> bool:
    try:
        arr = np.asarray(value)
    except Exception:  # noqa: BLE001 - anything un-array-like is simply not a pair
        return False
    return arr.shape == (2,) and arr.dtype.kind in "iuf"


def random_portrait_field(
    kind,
    rng,
    *,
    size=10,
    critical_point=None,
    noise=0.0,
    stability=None,
    rotation=None,
    scale=1.0,
) -> SyntheticField:
    """A random linear field of a given kind on a ``size x size`` window.

    Parameters
    ----------
    kind : str
        One of :data:`PORTRAIT_KINDS`.
    rng : int or numpy.random.Generator
        Seed or generator.
    size : int, optional
        Window side, in cells (>= 2).
    critical_point : None, (x, y), "inside", "edge" or "outside", optional
        Where ``p0`` goes, in cell coordinates (``x`` = col, ``y`` = row,
        spacing 1, cell ``(0, 0)`` at the origin). None or ``"inside"``:
        uniform in the cell-centre square ``[0, size-1]^2``; ``"edge"``:
        uniform on that square's boundary; ``"outside"``: at distance
        ``3 * size`` from the window centre in a uniformly random direction.
        For ``"uniform"`` there is no critical point: the modes are ignored
        and an explicit pair raises.
    noise : float, optional
        Relative noise level: i.i.d. Gaussian noise with
        ``sigma = noise * mean_cells(|v|)`` (``|v|`` the Euclidean norm of the
        clean vector) is added to each component.
    stability, rotation : str or None, optional
        As in :func:`random_system`.
    scale : float, optional
        As in :func:`random_system`; for ``"uniform"`` the constant vector has
        norm in ``[0.5, 2] * scale`` and a uniformly random direction.

    Returns
    -------
    SyntheticField
        With ``b = -A p0`` (``"uniform"``: the constant vector), and the
        stability/rotation actually drawn.

    Examples
    --------
    >>> f = random_portrait_field("center", 1, size=8, critical_point=(3.0, 4.0))
    >>> f.flow.shape, np.allclose(f.A @ np.array([3.0, 4.0]) + f.b, 0)
    ((8, 8, 2), True)
    """
    _check_kind(kind)
    if isinstance(size, bool) or not isinstance(size, Integral) or size < 2:
        raise FlowPortraitError(f"`size` must be an int >= 2, got {size!r}")
    size = int(size)
    if not _is_real(noise) or noise < 0:
        raise FlowPortraitError(f"`noise` must be a finite number >= 0, got {noise!r}")
    scale = _positive_real("scale", scale)
    gen = _rng(rng)

    A = random_system(kind, gen, stability=stability, rotation=rotation, scale=scale)
    if kind == "uniform":
        if critical_point is not None and not (
            isinstance(critical_point, str) and critical_point in CRITICAL_POINT_MODES
        ):
            raise FlowPortraitError(
                f"a 'uniform' field has no critical point; `critical_point` must be None "
                f"or one of {', '.join(map(repr, CRITICAL_POINT_MODES))}, got {critical_point!r}"
            )
        phi = gen.uniform(0.0, 2.0 * np.pi)
        b = scale * gen.uniform(0.5, 2.0) * np.array([np.cos(phi), np.sin(phi)])
        p0 = None
    else:
        p = _critical_point(critical_point, size, gen)
        b = -A @ p
        p0 = (float(p[0]), float(p[1]))

    flow = affine_field(A, b, (size, size))
    sigma = 0.0
    if noise > 0:
        sigma = float(noise * np.linalg.norm(flow, axis=-1).mean())
        flow = flow + gen.normal(0.0, sigma, size=flow.shape)

    for arr in (flow, A, b):
        arr.setflags(write=False)
    return SyntheticField(
        flow=flow,
        A=A,
        b=b,
        critical_point=p0,
        kind=kind,
        stability=_stability_of(kind, A),
        rotation=_rotation_of(kind, A),
        noise_sigma=sigma,
    )
