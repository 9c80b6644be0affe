"""Reading and writing precomputed dense optical flow.

Three formats, chosen by the file extension (case-insensitive):

``.flo``
    Middlebury: the float32 tag ``202021.25``, int32 width, int32 height, then
    ``height * width`` interleaved ``(u, v)`` float32 pairs in row-major order,
    all little-endian. Components with ``|value| > 1e9`` mean "unknown".
``.png``
    KITTI 16-bit flow: a 3-channel ``uint16`` PNG whose R, G, B channels hold
    ``U``, ``V`` and ``valid``, with ``u = (U - 2**15) / 64`` (likewise ``v``).
    Cells with ``valid == 0`` are unknown. Values are quantised to 1/64 px and
    limited to ``[-512, 511.984375]`` px.
``.npy``
    A NumPy array of shape ``(H, W, 2)`` and a floating dtype (float16/32/64),
    converted to float32 (a float64 value beyond the float32 range becomes inf,
    hence unknown).

Whatever the format, :func:`read_flow` returns the package's flow layout (see
METHOD.md, Conventions): ``float32 (H, W, 2)``, ``[..., 0] = dx`` (+right),
``[..., 1] = dy`` (+down), pixels per frame. Unknown or non-finite vectors are
NaN in *both* components, never numbers.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["read_flow", "write_flow", "FLOW_EXTENSIONS"]

FLOW_EXTENSIONS: tuple[str, ...] = (".flo", ".png", ".npy")
"""File extensions :func:`read_flow` and :func:`write_flow` understand."""

FLO_MAGIC = np.float32(202021.25)
FLO_UNKNOWN_THRESHOLD = 1e9
"""Middlebury convention: a component with ``|value| > 1e9`` is unknown."""
FLO_UNKNOWN_VALUE = np.float32(1e10)
"""Value written by :func:`write_flow` into both components of unknown cells."""
FLO_MAX_DIM = 100_000
"""Largest width or height accepted from a ``.flo`` header."""

KITTI_OFFSET = 2**15
KITTI_SCALE = 64.0
KITTI_MIN = (0 - KITTI_OFFSET) / KITTI_SCALE  # -512.0
KITTI_MAX = (2**16 - 1 - KITTI_OFFSET) / KITTI_SCALE  # 511.984375

_HEADER_BYTES = 12


# --------------------------------------------------------------------------- helpers


def _as_path(path: str | os.PathLike) -> Path:
    try:
        return Path(os.fspath(path))
    except TypeError:
        raise InputError(
            f"flow path must be a str or os.PathLike, got {type(path).__name__}"
        ) from None


def _extension(path: Path) -> str:
    ext = path.suffix.lower()
    if ext not in FLOW_EXTENSIONS:
        shown = repr(path.suffix) if path.suffix else "no extension"
        raise InputError(
            f"unknown flow file extension {shown} in '{path}'; "
            f"allowed: {', '.join(FLOW_EXTENSIONS)}"
        )
    return ext


def _check_file(path: Path) -> None:
    try:
        path.exists()
    except (OSError, ValueError) as exc:  # a name the system refuses (too long, NUL byte, ...)
        raise InputError(f"{str(path)[:200]}: not a usable path ({getattr(exc, 'strerror', None) or exc})") from None
    if not path.exists():
        raise InputError(f"flow file not found: '{path}'")
    if not path.is_file():
        raise InputError(f"flow path is not a regular file: '{path}'")


def _read_bytes(path: Path) -> bytes:
    _check_file(path)
    try:
        return path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read flow file '{path}': {exc.strerror or exc}") from None


def _mask_invalid(flow: np.ndarray, invalid: np.ndarray | None = None) -> np.ndarray:
    """Set both components to NaN where either is non-finite or ``invalid`` holds."""
    bad = ~np.isfinite(flow).all(axis=-1)
    if invalid is not None:
        bad |= invalid
    flow[bad] = np.nan
    return flow


# --------------------------------------------------------------------------- readers


def _read_flo(path: Path) -> np.ndarray:
    raw = _read_bytes(path)
    if len(raw) < _HEADER_BYTES:
        raise InputError(
            f"truncated .flo file '{path}': expected at least {_HEADER_BYTES} header "
            f"bytes, got {len(raw)}"
        )
    magic = np.frombuffer(raw, dtype="<f4", count=1)[0]
    if magic != FLO_MAGIC:
        raise InputError(
            f"'{path}' is not a Middlebury .flo file: magic number read as "
            f"{float(magic)!r} (bytes {raw[:4].hex()}), expected 202021.25 "
            f"(bytes {FLO_MAGIC.astype('<f4').tobytes().hex()})"
        )
    width, height = (int(d) for d in np.frombuffer(raw, dtype="<i4", count=2, offset=4))
    if not (1 <= width <= FLO_MAX_DIM and 1 <= height <= FLO_MAX_DIM):
        raise InputError(
            f"absurd .flo header in '{path}': width={width}, height={height}; each must "
            f"be between 1 and {FLO_MAX_DIM}"
        )
    expected = _HEADER_BYTES + 8 * width * height
    if len(raw) != expected:
        what = "truncated" if len(raw) < expected else "oversized"
        raise InputError(
            f"{what} .flo file '{path}': a {width}x{height} flow needs 12 + 8 * width * height "
            f"bytes: expected {expected} bytes, got {len(raw)}"
        )
    flow = np.frombuffer(raw, dtype="<f4", offset=_HEADER_BYTES).reshape(height, width, 2)
    flow = flow.astype(np.float32)  # native byte order, writable copy
    with np.errstate(invalid="ignore"):
        unknown = (np.abs(flow) > FLO_UNKNOWN_THRESHOLD).any(axis=-1)
    return _mask_invalid(flow, unknown)


def _read_kitti_png(path: Path) -> np.ndarray:
    import cv2

    from ._quiet import captured_stderr

    raw = _read_bytes(path)
    buf = np.frombuffer(raw, dtype=np.uint8)
    img = None
    with captured_stderr() as said:
        try:
            img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
        except cv2.error:
            img = None
    if img is None:
        why = f" ({said.last_line})" if said.last_line else ""
        raise InputError(f"{path}: cannot decode it as a PNG image (damaged or not a PNG){why}")
    channels = 1 if img.ndim == 2 else img.shape[2]
    if img.dtype != np.uint16 or channels != 3:
        raise InputError(
            f"'{path}' is not a KITTI flow PNG: got a {img.dtype} image with {channels} "
            f"channel(s), expected 16-bit (uint16) with 3 channels"
        )
    # OpenCV decodes to BGR: channel 0 = valid (B), 1 = V (G), 2 = U (R).
    valid = img[..., 0]
    flow = np.empty(img.shape[:2] + (2,), dtype=np.float32)
    flow[..., 0] = (img[..., 2].astype(np.float32) - KITTI_OFFSET) / KITTI_SCALE
    flow[..., 1] = (img[..., 1].astype(np.float32) - KITTI_OFFSET) / KITTI_SCALE
    return _mask_invalid(flow, valid == 0)


def _npy_header(path: Path, fh) -> tuple[tuple, bool, np.dtype]:
    """Read and check an ``.npy`` header without trusting any of it."""
    fmt = np.lib.format
    try:
        version = fmt.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(fh)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = fmt.read_array_header_2_0(fh)
        else:
            raise ValueError(f"unsupported .npy format version {version}")
    except Exception as exc:  # noqa: BLE001 - numpy raises ValueError, SyntaxError, TokenError ... on damage
        msg = str(exc).splitlines()[0][:160] if str(exc) else type(exc).__name__
        raise InputError(f"cannot read '{path}' as a .npy array: damaged or not an .npy file ({msg})") from None
    if not isinstance(dtype, np.dtype) or not isinstance(shape, tuple):
        raise InputError(f"cannot read '{path}' as a .npy array: damaged header")
    return shape, bool(fortran), dtype


def _read_npy(path: Path) -> np.ndarray:
    _check_file(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(6)
            fh.seek(0)
            if head[:2] == b"PK":  # an .npz archive behind an .npy name
                raise InputError(f"cannot read '{path}' as a .npy array: not a single array (an .npz archive)")
            shape, fortran, dtype = _npy_header(path, fh)
            what = f"array in '{path}'"
            if dtype.hasobject:
                raise InputError(f"cannot read '{path}' as a .npy array: it holds Python objects "
                                 "(pickles are never loaded)")
            if len(shape) != 3 or shape[2] != 2 or shape[0] < 1 or shape[1] < 1:
                raise InputError(f"{what} must have shape (H, W, 2), got {shape}")
            if dtype.kind != "f" or dtype.hasobject or dtype.itemsize not in (2, 4, 8):
                raise InputError(f"{what} must have dtype float16, float32 or float64, got {dtype}")
            h, w = int(shape[0]), int(shape[1])
            if h > FLO_MAX_DIM or w > FLO_MAX_DIM:
                raise InputError(f"absurd .npy header in '{path}': shape {shape}; H and W must be at most {FLO_MAX_DIM}")
            offset = fh.tell()
            need = h * w * 2 * dtype.itemsize
            have = os.fstat(fh.fileno()).st_size - offset
            if have != need:
                what_size = "truncated" if have < need else "oversized"
                raise InputError(
                    f"{what_size} .npy file '{path}': a {shape} {dtype} array needs {need} data bytes, got {have}"
                )
            data = np.frombuffer(fh.read(need), dtype=dtype)
    except OSError as exc:
        raise InputError(f"cannot read flow file '{path}': {exc.strerror or exc}") from None
    arr = data.reshape(shape, order="F" if fortran else "C")
    with np.errstate(over="ignore", invalid="ignore"):  # float64 beyond float32's range becomes inf
        return _mask_invalid(arr.astype(np.float32))


_READERS = {".flo": _read_flo, ".png": _read_kitti_png, ".npy": _read_npy}


def _check_flow_array(arr: np.ndarray, what: str, *, allow_integer: bool) -> None:
    if arr.ndim != 3 or arr.shape[2] != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise InputError(f"{what} must have shape (H, W, 2), got {arr.shape}")
    kinds = "fiu" if allow_integer else "f"
    if arr.dtype.kind not in kinds:
        allowed = "a float or integer dtype" if allow_integer else "float16, float32 or float64"
        raise InputError(f"{what} must have dtype {allowed}, got {arr.dtype}")


def read_flow(path: str | os.PathLike) -> np.ndarray:
    """Read a dense flow field from a ``.flo``, KITTI ``.png`` or ``.npy`` file.

    Parameters
    ----------
    path : str or os.PathLike
        The file; its extension (one of :data:`FLOW_EXTENSIONS`, any case)
        selects the format.

    Returns
    -------
    flow : ndarray, float32, shape (H, W, 2)
        ``flow[..., 0]`` = dx (+right), ``flow[..., 1]`` = dy (+down), px/frame.
        Unknown vectors (KITTI ``valid == 0``, ``.flo`` components with
        ``|value| > 1e9``, NaN or inf anywhere) are NaN in both components.

    Raises
    ------
    InputError
        Missing or unreadable file, unknown extension, wrong ``.flo`` magic
        number, truncated or oversized ``.flo``, absurd ``.flo`` header
        dimensions, a PNG that is not 16-bit 3-channel, an ``.npy`` array whose
        shape is not (H, W, 2) or whose dtype is not floating.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> f = np.zeros((3, 4, 2), np.float32); f[0, 0] = np.nan
    >>> p = os.path.join(tempfile.mkdtemp(), "f.flo")
    >>> write_flow(p, f)
    >>> g = read_flow(p)
    >>> g.shape, g.dtype, bool(np.isnan(g[0, 0]).all())
    ((3, 4, 2), dtype('float32'), True)
    """
    p = _as_path(path)
    return _READERS[_extension(p)](p)


# --------------------------------------------------------------------------- writers


def _write_bytes(path: Path, data: bytes) -> None:
    try:
        path.write_bytes(data)
    except OSError as exc:
        raise InputError(f"cannot write flow file '{path}': {exc.strerror or exc}") from None


def _write_flo(path: Path, flow: np.ndarray, bad: np.ndarray) -> None:
    out = flow.astype("<f4")
    out[bad] = FLO_UNKNOWN_VALUE
    h, w = out.shape[:2]
    header = FLO_MAGIC.astype("<f4").tobytes() + np.array([w, h], dtype="<i4").tobytes()
    _write_bytes(path, header + np.ascontiguousarray(out).tobytes())


def _write_kitti_png(path: Path, flow: np.ndarray, bad: np.ndarray) -> None:
    import cv2

    good = ~bad
    with np.errstate(invalid="ignore"):
        coded = np.rint(flow.astype(np.float64) * KITTI_SCALE) + KITTI_OFFSET
    if good.any():
        lo, hi = coded[good].min(), coded[good].max()
        if lo < 0 or hi > 2**16 - 1:
            vals = flow[good]
            raise InputError(
                f"flow values from {float(vals.min()):.6g} to {float(vals.max()):.6g} px "
                f"do not fit the KITTI 16-bit PNG range [{KITTI_MIN}, {KITTI_MAX}] px"
            )
    img = np.zeros(flow.shape[:2] + (3,), dtype=np.uint16)
    img[..., 2] = np.where(good, coded[..., 0], 0).astype(np.uint16)  # R = U
    img[..., 1] = np.where(good, coded[..., 1], 0).astype(np.uint16)  # G = V
    img[..., 0] = good.astype(np.uint16)  # B = valid
    ok, buf = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover - OpenCV always encodes uint16 PNG
        raise InputError(f"OpenCV could not encode a 16-bit PNG for '{path}'")
    _write_bytes(path, buf.tobytes())


def _write_npy(path: Path, flow: np.ndarray, bad: np.ndarray) -> None:
    out = flow.astype(np.float32)
    out[bad] = np.nan
    try:
        with open(path, "wb") as fh:
            np.save(fh, out, allow_pickle=False)
    except OSError as exc:
        raise InputError(f"cannot write flow file '{path}': {exc.strerror or exc}") from None


_WRITERS = {".flo": _write_flo, ".png": _write_kitti_png, ".npy": _write_npy}


def write_flow(path: str | os.PathLike, flow: np.ndarray) -> None:
    """Write a dense flow field as ``.flo``, KITTI ``.png`` or ``.npy``.

    Parameters
    ----------
    path : str or os.PathLike
        Destination; its extension (one of :data:`FLOW_EXTENSIONS`) selects the
        format. An existing file is overwritten.
    flow : array_like, shape (H, W, 2), float or integer dtype
        ``[..., 0]`` = dx, ``[..., 1]`` = dy in px/frame. A cell with a NaN or
        inf in either component is written as unknown: ``1e10`` in both
        components for ``.flo``, ``valid = 0`` (and ``U = V = 0``) for KITTI,
        NaN in both components for ``.npy``.

    Raises
    ------
    InputError
        Unknown extension, a flow of the wrong shape or dtype, a destination
        that cannot be written, or (KITTI) finite values outside
        ``[-512, 511.984375]`` px, which 16 bits cannot represent.

    Notes
    -----
    ``.flo`` and ``.npy`` store float32 and round-trip a float32 field exactly.
    KITTI stores ``U = round(64 u) + 2**15``, so it round-trips to within
    1/128 px (exactly for multiples of 1/64).
    """
    p = _as_path(path)
    ext = _extension(p)
    arr = np.asarray(flow)
    _check_flow_array(arr, "flow", allow_integer=True)
    bad = ~np.isfinite(arr).all(axis=-1)
    _WRITERS[ext](p, arr, bad)
