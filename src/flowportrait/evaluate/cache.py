"""On-disk cache of masked dominant orientation fields, one file per sequence.

Dense flows are too big to keep (320x240x2 float32 = 600 kB a frame), but
everything the detector does after the flow starts from the masked dominant
orientation field at its block size (METHOD 2), which is 1/64 of that at
``B = 8`` and compresses well. :class:`FieldCache` stores, per frame of a
sequence, that field's ``theta``, ``direction``, ``magnitude`` and
``coherence`` (float16) and ``valid`` (bool), plus the plain baseline's mean
flow magnitude over the unmasked pixels (float32) and the flow's photometric
check (``residual``, :mod:`flowportrait.detect._reliability`), in one
compressed ``.npz``. A file without ``residual`` (an older layout) counts as
absent.

A file is found by :func:`cache_key`, a hash of everything the stored arrays
depend on: the source files (resolved path, size, modification time), the flow
backend and its resolved parameters, the OpenCV version, the block size, the
masks and the resize. Detector settings that act after the field (window,
stride, noise threshold, averaging, fit method, scoring) are not in the key,
so a rerun with other such settings reads the fields instead of computing
the flow. The noise threshold is not in the key because the weights are
recomputed from ``magnitude`` and ``valid`` on load
(:meth:`OrientationField.with_threshold`).

Files are written to a temporary name in the cache folder and renamed into
place, so an interrupted run never leaves a partial file under a valid name.

Default folder: ``$FLOWPORTRAIT_CACHE`` if set, else
``$XDG_CACHE_HOME/flowportrait`` (``~/.cache/flowportrait``).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..field.orientation import OrientationField

__all__ = ["FieldCache", "CachedFields", "cache_key", "default_cache_dir", "CACHE_FORMAT"]

#: Version of the stored layout; part of every key, so a new layout never reads an old file.
CACHE_FORMAT = 1

_ARRAYS = ("theta", "direction", "magnitude", "coherence")


def default_cache_dir() -> Path:
    """``$FLOWPORTRAIT_CACHE``, else ``$XDG_CACHE_HOME/flowportrait`` (default ``~/.cache/flowportrait``)."""
    env = os.environ.get("FLOWPORTRAIT_CACHE")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join("~", ".cache")
    return Path(base).expanduser() / "flowportrait"


def _source_identity(path: Path) -> dict[str, Any]:
    p = Path(path).expanduser().resolve()
    try:
        if p.is_dir():  # a folder of frames: its listing, sizes and mtimes
            files = sorted(f for f in p.iterdir() if f.is_file() and not f.name.startswith("."))
            h = hashlib.sha256()
            for f in files:
                st = f.stat()
                h.update(f"{f.name}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
            return {"path": str(p), "folder": h.hexdigest(), "files": len(files)}
        st = p.stat()
    except OSError as exc:
        raise InputError(f"cannot read {str(p)!r}: {exc.strerror or exc}") from None
    return {"path": str(p), "size": int(st.st_size), "mtime_ns": int(st.st_mtime_ns)}


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in sorted(x.items(), key=lambda kv: str(kv[0]))}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    return x


def cache_key(sources, *, flow: str, flow_params: dict, block: int, masks=(), resize=None) -> tuple[str, dict]:
    """The key of one sequence's cached fields.

    Parameters
    ----------
    sources : sequence of path
        The sequence's files (or frame folders), in reading order.
    flow : str
        Flow backend name.
    flow_params : dict
        Its resolved parameters (``FlowMethod.params``).
    block : int
        Block size of the orientation field.
    masks : sequence of (x, y, w, h)
        Rectangles masked before the reduction.
    resize : (W, H) or None

    Returns
    -------
    key : str
        64 hex digits (SHA-256 of ``identity`` as canonical JSON).
    identity : dict
        What was hashed (stored in the file for inspection).
    """
    import cv2

    identity = {
        "format": CACHE_FORMAT,
        "sources": [_source_identity(s) for s in sources],
        "flow": {"name": str(flow), "params": _jsonable(dict(flow_params))},
        "opencv": cv2.__version__,
        "block": int(block),
        "masks": [[int(v) for v in m] for m in masks],
        "resize": None if resize is None else [int(v) for v in resize],
    }
    text = json.dumps(identity, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest(), identity


def _field(theta, direction, magnitude, coherence, valid, block, input_shape) -> OrientationField:
    mag = magnitude.astype(np.float64)
    valid = np.asarray(valid, dtype=bool)
    return OrientationField(
        theta=theta.astype(np.float64),
        direction=direction.astype(np.float64),
        magnitude=mag,
        coherence=coherence.astype(np.float64),
        weights=(valid & (mag > 0)).astype(np.float64),
        valid=valid,
        block=int(block),
        input_shape=input_shape,
        noise_threshold=0.0,
    )


@dataclass(frozen=True)
class CachedFields:
    """One sequence's fields as stored: frame ``i`` (``1 <= i < n_frames``) is ``arrays[i - 1]``.

    Attributes
    ----------
    theta, direction, magnitude, coherence : (n_frames - 1, h, w) float16
    valid : (n_frames - 1, h, w) bool
    flow_mean : (n_frames,) float32
        Mean flow magnitude over the unmasked pixels per frame (0 for frame 0): the plain baseline.
    residual : (n_frames, 3) float32 or None
        The flow's photometric check per frame (NaN for frame 0 and where unknown).
    segments : tuple of int
        Frames read from each source.
    block : int
    input_shape : (H, W)
    fps : float or None
        The first source's frame rate.
    """

    theta: np.ndarray
    direction: np.ndarray
    magnitude: np.ndarray
    coherence: np.ndarray
    valid: np.ndarray
    flow_mean: np.ndarray
    segments: tuple[int, ...]
    block: int
    input_shape: tuple[int, int]
    fps: float | None = None
    residual: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return int(self.flow_mean.shape[0])

    def field(self, frame: int) -> OrientationField:
        """The stored field of ``frame`` (1-based: frame 0 has none), weights for threshold 0."""
        k = frame - 1
        return _field(self.theta[k], self.direction[k], self.magnitude[k], self.coherence[k],
                      self.valid[k], self.block, self.input_shape)

    def fields(self):
        """Iterate the fields of frames 1 .. n_frames - 1."""
        for i in range(1, self.n_frames):
            yield self.field(i)


class FieldRecorder:
    """Collects fields frame by frame, quantised exactly as the cache stores them.

    :meth:`add` returns the field rebuilt from its float16 copy, so that a run
    that computes the flow and a run that reads the cache feed the detector
    identical fields (the scores do not depend on whether the cache was warm).
    """

    def __init__(self, block: int, input_shape: tuple[int, int]):
        self.block = int(block)
        self.input_shape = tuple(int(v) for v in input_shape)
        self._parts: dict[str, list[np.ndarray]] = {k: [] for k in (*_ARRAYS, "valid")}
        self.flow_mean: list[float] = [0.0]
        self.residual: list[np.ndarray] = [np.full(3, np.nan, np.float32)]

    def add(self, fld: OrientationField, flow_mean: float, residual=None) -> OrientationField:
        for k in _ARRAYS:
            self._parts[k].append(np.asarray(getattr(fld, k), dtype=np.float16))
        self._parts["valid"].append(np.asarray(fld.valid, dtype=bool))
        self.flow_mean.append(float(flow_mean))
        self.residual.append(np.full(3, np.nan, np.float32) if residual is None
                             else np.asarray(residual, np.float32).reshape(3))
        k = len(self._parts["valid"])
        return self._view(k)

    def _view(self, frame: int) -> OrientationField:
        k = frame - 1
        p = self._parts
        return _field(p["theta"][k], p["direction"][k], p["magnitude"][k], p["coherence"][k],
                      p["valid"][k], self.block, self.input_shape)

    def finish(self, segments, fps: float | None = None) -> CachedFields:
        n = len(self.flow_mean)
        h, w = (self.input_shape[0] // self.block, self.input_shape[1] // self.block)

        def stack(k, dtype):
            parts = self._parts[k]
            return np.stack(parts) if parts else np.zeros((0, h, w), dtype)

        arrays = {k: stack(k, np.float16) for k in _ARRAYS}
        return CachedFields(
            **arrays,
            valid=stack("valid", bool),
            flow_mean=np.asarray(self.flow_mean, dtype=np.float32).reshape(n),
            segments=tuple(int(s) for s in segments),
            block=self.block,
            input_shape=self.input_shape,
            fps=fps,
            residual=np.stack(self.residual).astype(np.float32).reshape(n, 3),
        )


def _safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "seq"


class FieldCache:
    """A folder of cached orientation fields (see the module docstring).

    Parameters
    ----------
    root : path-like, optional
        The cache folder (created on the first write); default :func:`default_cache_dir`.
    """

    def __init__(self, root=None):
        self.root = Path(root).expanduser() if root is not None else default_cache_dir()
        if self.root.exists() and not self.root.is_dir():
            raise InputError(f"cache folder {str(self.root)!r} exists and is not a folder")

    def path(self, name: str, key: str) -> Path:
        """The file of sequence ``name`` under ``key``."""
        return self.root / f"{_safe_name(name)}-{key[:20]}.npz"

    def load(self, name: str, key: str) -> CachedFields | None:
        """The cached fields, or None when absent or unreadable (a corrupt file counts as absent)."""
        p = self.path(name, key)
        if not p.is_file():
            return None
        try:
            with np.load(p, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                if meta.get("key") != key:
                    return None
                arrays = {k: z[k] for k in _ARRAYS}
                valid = z["valid"].astype(bool)
                flow_mean = z["flow_mean"].astype(np.float32)
                residual = z["residual"].astype(np.float32)
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError):
            return None
        n = flow_mean.shape[0]
        if any(a.shape[0] != n - 1 for a in (*arrays.values(), valid)) or residual.shape != (n, 3):
            return None
        return CachedFields(
            **arrays,
            valid=valid,
            flow_mean=flow_mean,
            segments=tuple(int(s) for s in meta["segments"]),
            block=int(meta["block"]),
            input_shape=tuple(int(v) for v in meta["input_shape"]),
            fps=meta.get("fps"),
            residual=residual,
        )

    def save(self, name: str, key: str, fields: CachedFields, identity: dict | None = None) -> Path:
        """Write ``fields`` atomically (temporary file in the cache folder, then a rename)."""
        p = self.path(name, key)
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            meta = {
                "key": key,
                "sequence": name,
                "segments": list(fields.segments),
                "block": fields.block,
                "input_shape": list(fields.input_shape),
                "fps": fields.fps,
                "identity": identity,
            }
            fd, tmp = tempfile.mkstemp(prefix=f".{p.stem}.", suffix=".tmp", dir=self.root)
            try:
                with os.fdopen(fd, "wb") as fh:
                    np.savez_compressed(
                        fh,
                        meta=np.array(json.dumps(meta)),
                        valid=fields.valid,
                        flow_mean=fields.flow_mean,
                        residual=(fields.residual if fields.residual is not None
                                  else np.full((fields.n_frames, 3), np.nan, np.float32)),
                        **{k: getattr(fields, k) for k in _ARRAYS},
                    )
                os.chmod(tmp, 0o644)  # mkstemp makes 0600
                os.replace(tmp, p)
            except BaseException:
                try:
                    os.unlink(tmp)
                except OSError:
                    pass
                raise
        except OSError as exc:
            raise InputError(f"cannot write the flow cache {str(p)!r}: {exc.strerror or exc}") from None
        return p
