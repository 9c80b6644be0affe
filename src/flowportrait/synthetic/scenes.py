"""Short labelled grayscale videos over real texture, with known motion.

Three scenes mirror the three situations of the thesis:

``"escape"`` (UMN crowd)
    15-25 textured walkers mill about on a lawn, a few walk in from the edges;
    at the onset frame all of them run away from one point and leave the frame,
    which then stays empty. Labels follow the *onset* convention: 0 before the
    onset, 1 from the onset to the last frame (the emptied scene included).
``"uturn"`` (QMUL junction)
    Vehicles drive straight across a junction in four lanes; one vehicle makes
    a U-turn in the middle. Frames are abnormal while it moves on its turning
    arc: frame ``i`` when its motion from frame ``i - 1`` lies on the arc (the
    motion the flow of frame ``i`` shows).
    Its motion there is a rigid rotation about the arc centre, i.e. a *center*
    portrait ``v = omega * J (p - c)``.
``"camera_turn"`` (KITTI)
    A camera moving forward over a texture: every frame expands about a focus of
    expansion (FOE), ``v = s (p - foe)``; during a turn the FOE moves sharply
    sideways. Frames are abnormal during the turn.

Backgrounds and object textures are scikit-image sample images shipped inside
the package (``grass``, ``brick``, ``gravel``, ``camera``): nothing downloads.
Objects are composited with soft-edged alpha at sub-pixel positions, with a
slight per-frame brightness jitter per object and Gaussian sensor noise.

Coordinates follow METHOD.md, Conventions: ``x`` = column, ``y`` = row (down),
pixel centres at integers, origin at the top-left pixel centre. Every position
in :attr:`Scene.info` is in these frame pixels.

Examples
--------
>>> from flowportrait.synthetic.scenes import make_scene
>>> scene = make_scene("escape", n_frames=60, seed=1)
>>> scene.frames.shape, scene.frames.dtype.name, scene.labels.shape
((60, 240, 320), 'uint8', (60,))
>>> int(scene.labels[: scene.info["onset"]].max()), int(scene.labels[scene.info["onset"]:].min())
(0, 1)
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from numbers import Integral, Real
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .._validate import MAX_FPS
from ..errors import FlowPortraitError, InputError

__all__ = [
    "SCENES",
    "VIDEO_CODECS",
    "Scene",
    "make_scene",
    "write_scene",
]

#: Names accepted by :func:`make_scene`.
SCENES: tuple[str, ...] = ("escape", "uturn", "camera_turn")

#: Default number of frames per scene (10 s, 8 s and 8 s at 30 fps).
DEFAULT_FRAMES: dict[str, int] = {"escape": 300, "uturn": 240, "camera_turn": 240}

#: Smallest number of frames a scene can be made with.
MIN_FRAMES = 60

#: Codecs :func:`write_scene` can use: fourcc -> (file suffix, description).
#: Both were checked to write and read back with OpenCV's bundled FFmpeg.
VIDEO_CODECS: dict[str, tuple[str, str]] = {
    "MJPG": (".avi", "Motion JPEG in AVI: plays almost everywhere, lossy (~1-2 grey levels)"),
    "FFV1": (".avi", "FFV1 in AVI: lossless, plays in VLC/ffmpeg-based players"),
}

_SENSOR_NOISE = 2.0  # grey levels, std of the per-pixel Gaussian noise
_GAIN_JITTER = 0.02  # relative std of each object's per-frame brightness


@dataclass(frozen=True, eq=False)
class Scene:
    """A synthetic labelled video.

    Attributes
    ----------
    name : str
        One of :data:`SCENES`.
    frames : ndarray of uint8, shape (T, H, W)
        Grayscale frames.
    labels : ndarray of int8, shape (T,)
        Ground truth per frame: 0 normal, 1 abnormal.
    fps : float
        Frame rate (used when the video is written).
    info : dict
        Scene-specific ground truth (positions in frame pixels, frame indices
        0-based, windows ``[start, end)``), plus ``"params"`` (the arguments the
        scene was made with) and ``"label_convention"``. See :func:`make_scene`.
    """

    name: str
    frames: np.ndarray
    labels: np.ndarray
    fps: float
    info: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        """Number of frames ``T``."""
        return int(self.frames.shape[0])

    @property
    def size(self) -> tuple[int, int]:
        """Frame size as ``(width, height)``."""
        return int(self.frames.shape[2]), int(self.frames.shape[1])


# --------------------------------------------------------------------------- #
# Public API
# --------------------------------------------------------------------------- #


def make_scene(
    name: str,
    *,
    n_frames: int | None = None,
    size: tuple[int, int] = (320, 240),
    seed: int | np.random.Generator | None = 0,
    fps: float = 30,
) -> Scene:
    """Generate a labelled synthetic video.

    Parameters
    ----------
    name : {"escape", "uturn", "camera_turn"}
        Which scene (see the module docstring).
    n_frames : int, optional
        Number of frames ``T`` (at least 60). Default: 300 for ``"escape"``,
        240 for the others.
    size : (int, int)
        Frame size as ``(width, height)``, like OpenCV; at least ``(128, 96)``.
        Default ``(320, 240)`` as in the UMN videos.
    seed : int or numpy.random.Generator, optional
        Seed (or generator) for every random choice; the same seed gives the
        same frames. ``None`` draws fresh entropy.
    fps : float
        Frame rate stored with the scene. Speeds are in pixels per *frame* and
        do not depend on it.

    Returns
    -------
    Scene
        ``frames`` (T, H, W) uint8, ``labels`` (T,) int8 and ``info``:

        * escape: ``onset`` (first abnormal frame), ``empty_from`` (first frame
          from which no walker is in view), ``n_walkers``, ``disperse_from``
          (x, y) the point the crowd runs away from, ``tracks`` (T, N, 2)
          walker centres.
        * uturn: ``turn_start``, ``turn_end`` (the frames at which the vehicle
          enters and leaves its arc; abnormal frames ``[start + 1, end + 1)``,
          the frames whose motion from the frame before lies on the arc),
          ``turn_center`` (x, y), ``turn_radius``, ``turn_region``
          (x0, y0, x1, y1) the box swept by the turning vehicle,
          ``angular_velocity`` (rad/frame; negative = counter-clockwise on
          screen, i.e. ``A[1,0] - A[0,1] < 0``), ``expected_portrait``.
        * camera_turn: ``foe`` (T, 2) the focus of expansion of the motion from
          frame t to t+1 (the last row repeats the one before),
          ``expansion_rate`` s in ``v = s (p - foe)`` per frame, ``turn_start``,
          ``turn_end``, ``turn_offset`` (signed x shift of the FOE, px).

    Raises
    ------
    FlowPortraitError
        For an unknown name or an invalid option.
    """
    if not isinstance(name, str) or name not in SCENES:
        raise FlowPortraitError(
            f"unknown scene {name!r}; valid names are: {', '.join(SCENES)}"
        )
    if n_frames is None:
        n_frames = DEFAULT_FRAMES[name]
    if isinstance(n_frames, bool) or not isinstance(n_frames, Integral) or n_frames < MIN_FRAMES:
        raise FlowPortraitError(
            f"`n_frames` must be an int >= {MIN_FRAMES}, got {n_frames!r}"
        )
    size = _check_size(size)
    if isinstance(fps, bool) or not isinstance(fps, Real) or not math.isfinite(fps) or not 0 < fps <= MAX_FPS:
        raise FlowPortraitError(f"`fps` must be a positive number up to {MAX_FPS:g}, got {fps!r}")
    if isinstance(seed, np.random.Generator):
        rng = seed
        seed_value = None
    elif seed is None or (isinstance(seed, Integral) and not isinstance(seed, bool) and seed >= 0):
        rng = np.random.default_rng(seed)
        seed_value = None if seed is None else int(seed)
    else:
        raise FlowPortraitError(
            f"`seed` must be a non-negative int, a numpy Generator or None, got {seed!r}"
        )

    maker = {"escape": _escape, "uturn": _uturn, "camera_turn": _camera_turn}[name]
    frames, labels, info = maker(int(n_frames), size, rng)
    info["params"] = {
        "name": name,
        "n_frames": int(n_frames),
        "size": [int(size[0]), int(size[1])],
        "seed": seed_value,
        "fps": float(fps),
    }
    info["label_convention"] = _LABEL_CONVENTION[name]
    frames.setflags(write=False)
    labels.setflags(write=False)
    return Scene(name=name, frames=frames, labels=labels, fps=float(fps), info=info)


def write_scene(
    scene: Scene, out_dir: str | Path, *, codec: str = "MJPG"
) -> dict[str, Path]:
    """Write a scene as a video with its labels and ground truth beside it.

    Parameters
    ----------
    scene : Scene
        From :func:`make_scene`.
    out_dir : str or Path
        Folder to write into (created if needed; existing files are replaced).
    codec : {"MJPG", "FFV1"}
        Video codec (see :data:`VIDEO_CODECS`). ``"MJPG"`` plays almost
        everywhere but is lossy; ``"FFV1"`` is lossless.

    Returns
    -------
    dict of str to Path
        ``"video"`` (``video.avi``), ``"labels"`` (``labels.csv`` with header
        ``frame,label``, one row per frame) and ``"json"`` (``scene.json``: the
        parameters and :attr:`Scene.info`, arrays as nested lists).

    Raises
    ------
    FlowPortraitError
        For an unknown codec or a ``scene`` that is not a :class:`Scene`.
    InputError
        When the folder or the video cannot be written.
    """
    if not isinstance(scene, Scene):
        raise FlowPortraitError(f"`scene` must be a Scene from make_scene, got {type(scene).__name__}")
    if codec not in VIDEO_CODECS:
        raise FlowPortraitError(
            f"unknown codec {codec!r}; valid codecs are: {', '.join(VIDEO_CODECS)}"
        )
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create output folder {str(out)!r}: {exc.strerror}") from exc

    width, height = scene.size
    video = out / f"video{VIDEO_CODECS[codec][0]}"
    writer = cv2.VideoWriter(
        str(video), cv2.VideoWriter_fourcc(*codec), float(scene.fps), (width, height), isColor=False
    )
    if not writer.isOpened():
        raise InputError(f"OpenCV cannot write {codec} video to {str(video)!r}")
    try:
        for frame in scene.frames:
            writer.write(np.ascontiguousarray(frame))
    finally:
        writer.release()

    labels = out / "labels.csv"
    with labels.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "label"])
        w.writerows(zip(range(scene.n_frames), scene.labels.tolist()))

    meta = out / "scene.json"
    doc = {
        "name": scene.name,
        "n_frames": scene.n_frames,
        "size": [width, height],
        "fps": scene.fps,
        "video": video.name,
        "codec": codec,
        "labels": labels.name,
        "n_abnormal": int(np.count_nonzero(scene.labels)),
        "info": _jsonable(scene.info),
    }
    meta.write_text(_dump_json(doc))
    return {"video": video, "labels": labels, "json": meta}


# --------------------------------------------------------------------------- #
# Helpers: validation, textures, sprites, compositing
# --------------------------------------------------------------------------- #

_LABEL_CONVENTION = {
    "escape": "onset: 0 before the onset frame, 1 from the onset to the end",
    "uturn": "1 while the turning vehicle moves on its arc: frame i is abnormal when its motion from frame i - 1 "
             "lies on the arc, frames [turn_start + 1, turn_end + 1)",
    "camera_turn": "1 while the focus of expansion is shifted, frames [turn_start, turn_end)",
}


def _check_size(size: Any) -> tuple[int, int]:
    ok = (
        isinstance(size, (tuple, list))
        and len(size) == 2
        and all(isinstance(s, Integral) and not isinstance(s, bool) for s in size)
    )
    if not ok or size[0] < 128 or size[1] < 96:
        raise FlowPortraitError(
            f"`size` must be (width, height) ints of at least (128, 96), got {size!r}"
        )
    return int(size[0]), int(size[1])


def _dump_json(doc: dict) -> str:
    """JSON with one line per key (two levels deep) and arrays kept on one line."""

    def block(d: dict, pad: str) -> str:
        items = []
        for k, v in d.items():
            body = block(v, pad + "  ") if isinstance(v, dict) and pad == "" else json.dumps(v)
            items.append(f"{pad}  {json.dumps(k)}: {body}")
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"

    return block(_jsonable(doc), "") + "\n"


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        if np.issubdtype(obj.dtype, np.floating):
            obj = np.round(obj.astype(np.float64), 3)
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _sample_image(name: str) -> np.ndarray:
    """A bundled scikit-image sample as float32 (512, 512)."""
    from skimage import data

    return getattr(data, name)().astype(np.float32)


def _background(
    names: tuple[str, ...], size: tuple[int, int], rng: np.random.Generator
) -> np.ndarray:
    """A textured float32 (H, W) background: a random crop of a sample, resized, lit."""
    width, height = size
    img = _sample_image(names[int(rng.integers(len(names)))])
    ih, iw = img.shape
    aspect = width / height
    cw = min(iw, ih * aspect) * rng.uniform(0.7, 1.0)
    ch = cw / aspect
    x0 = rng.uniform(0, iw - cw)
    y0 = rng.uniform(0, ih - ch)
    crop = img[int(y0) : int(y0 + ch), int(x0) : int(x0 + cw)]
    bg = cv2.resize(crop, (width, height), interpolation=cv2.INTER_AREA)
    # gentle illumination gradient so the scene is not uniformly lit
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    gx, gy = rng.uniform(-1, 1, 2)
    light = 1.0 + 0.12 * (gx * (xx / width - 0.5) + gy * (yy / height - 0.5))
    return bg * light


def _texture_patch(
    rng: np.random.Generator, src: np.ndarray, h: int, w: int, mean: float, std: float
) -> np.ndarray:
    """A random (h, w) crop of ``src`` re-levelled to ``mean`` and ``std``."""
    y0 = int(rng.integers(0, src.shape[0] - h))
    x0 = int(rng.integers(0, src.shape[1] - w))
    p = src[y0 : y0 + h, x0 : x0 + w]
    p = (p - p.mean()) / (p.std() + 1e-6)
    return (mean + std * p).astype(np.float32)


def _soft(d: np.ndarray) -> np.ndarray:
    """Alpha from a signed distance in px (positive inside), ~1 px soft edge."""
    return np.clip(d + 0.5, 0.0, 1.0).astype(np.float32)


def _walker_sprite(rng: np.random.Generator, src: np.ndarray) -> np.ndarray:
    """A person seen from a high camera: body ellipse and head disc, (h, w, 2) premultiplied."""
    hgt = int(rng.integers(22, 35))
    wid = max(7, int(round(hgt * rng.uniform(0.38, 0.5))))
    h, w = hgt + 4, wid + 4
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    cx = (w - 1) / 2
    # body: ellipse in the lower three quarters
    a, b = wid / 2, 0.38 * hgt
    cy = 2 + hgt - b
    e = np.sqrt(((xx - cx) / a) ** 2 + ((yy - cy) / b) ** 2)
    body = _soft((1 - e) * min(a, b))
    # head: disc on top
    r = 0.15 * hgt
    hy = 2 + r
    head = _soft(r - np.hypot(xx - cx, yy - hy))
    alpha = np.maximum(body, head)
    mean = rng.choice([rng.uniform(25, 80), rng.uniform(165, 225)])
    tex = _texture_patch(rng, src, h, w, mean, rng.uniform(18, 30))
    head_tex = _texture_patch(rng, src, h, w, rng.uniform(40, 110), 12.0)
    tex = np.where(head > body, head_tex, tex)
    return np.dstack([tex * alpha, alpha]).astype(np.float32)


def _vehicle_sprite(
    rng: np.random.Generator, src: np.ndarray, length: int, width: int
) -> np.ndarray:
    """A car seen from above, pointing along +x: rounded box and windscreen, (h, w, 2)."""
    h, w = width + 4, length + 4
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    cx, cy = (w - 1) / 2, (h - 1) / 2
    # rounded rectangle signed distance
    hx, hy, rc = length / 2 - 3, width / 2 - 3, 3.0
    qx = np.maximum(np.abs(xx - cx) - hx, 0)
    qy = np.maximum(np.abs(yy - cy) - hy, 0)
    alpha = _soft(rc - np.hypot(qx, qy))
    mean = rng.uniform(30, 220)
    tex = _texture_patch(rng, src, h, w, mean, rng.uniform(12, 22))
    # windscreen (dark) and roof (lighter) bands, towards the front (+x)
    u = (xx - cx) / length
    tex = np.where((u > 0.12) & (u < 0.28), 0.35 * tex + 10, tex)
    tex = np.where((u > -0.2) & (u <= 0.12), 0.85 * tex + 30, tex)
    return np.dstack([tex * alpha, alpha]).astype(np.float32)


def _composite(
    frame: np.ndarray, sprite: np.ndarray, x: float, y: float, theta: float = 0.0, gain: float = 1.0
) -> None:
    """Blend a premultiplied (h, w, 2) sprite into ``frame`` in place.

    The sprite centre lands at frame position (x, y) (sub-pixel, bilinear) and
    its +x axis points along ``theta`` (radians from +x towards +y, image axes).
    """
    fh, fw = frame.shape
    h, w = sprite.shape[:2]
    r = int(math.ceil(0.5 * (math.hypot(h, w) if theta else max(h, w)))) + 2
    if x + r < 0 or y + r < 0 or x - r > fw - 1 or y - r > fh - 1:
        return
    ix, iy = int(math.floor(x)), int(math.floor(y))
    x0, y0 = ix - r, iy - r
    n = 2 * r + 2
    c, s = math.cos(theta), math.sin(theta)
    csx, csy = (w - 1) / 2, (h - 1) / 2
    dx, dy = x0 - x, y0 - y
    m = np.array(
        [[c, s, c * dx + s * dy + csx], [-s, c, -s * dx + c * dy + csy]], dtype=np.float64
    )
    patch = cv2.warpAffine(
        sprite, m, (n, n), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT, borderValue=0,
    )
    fx0, fy0 = max(x0, 0), max(y0, 0)
    fx1, fy1 = min(x0 + n, fw), min(y0 + n, fh)
    if fx1 <= fx0 or fy1 <= fy0:
        return
    p = patch[fy0 - y0 : fy1 - y0, fx0 - x0 : fx1 - x0]
    region = frame[fy0:fy1, fx0:fx1]
    region *= 1.0 - p[..., 1]
    region += gain * p[..., 0]


def _finish(frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Add sensor noise and quantise float32 (T, H, W) frames to uint8, in place."""
    out = np.empty(frames.shape, dtype=np.uint8)
    for t in range(frames.shape[0]):
        f = frames[t]
        f += _SENSOR_NOISE * rng.standard_normal(f.shape, dtype=np.float32)
        np.clip(f, 0, 255, out=f)
        np.rint(f, out=f)
        out[t] = f
    return out


def _periodic(img: np.ndarray) -> np.ndarray:
    """Make a texture seamlessly periodic (for BORDER_WRAP) without mirror symmetry.

    Four copies rolled by half a period are blended with weights that vanish
    on each copy's own seams; the blend is re-normalised to keep the contrast.
    """
    h, w = img.shape
    wy = np.sin(np.pi * np.arange(h) / h)[:, None] ** 2
    wx = np.sin(np.pi * np.arange(w) / w)[None, :] ** 2
    mean = img.mean()
    dev = img - mean
    acc = np.zeros_like(img, dtype=np.float64)
    norm = np.zeros_like(acc)
    for sy, ky in ((0, wy), (h // 2, 1 - wy)):
        for sx, kx in ((0, wx), (w // 2, 1 - wx)):
            k = ky * kx
            acc += k * np.roll(dev, (sy, sx), axis=(0, 1))
            norm += k * k
    return (mean + acc / np.sqrt(norm)).astype(np.float32)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


# --------------------------------------------------------------------------- #
# Scenes
# --------------------------------------------------------------------------- #


def _escape(T: int, size: tuple[int, int], rng: np.random.Generator):
    width, height = size
    bg = _background(("grass",), size, rng)
    # a mown lawn seen from afar: softer and less contrasted than the close-up sample
    bg = cv2.GaussianBlur(bg, (0, 0), 0.8)
    bg = 0.5 * (bg - bg.mean()) + 0.85 * bg.mean() + 15
    src = _sample_image("camera")
    n = int(rng.integers(15, 26))
    sprites = [_walker_sprite(rng, src) for _ in range(n)]
    half = np.array([max(s.shape[:2]) / 2 + 2 for s in sprites])
    onset = int(round(0.6 * T + rng.integers(-3, 4)))
    margin = 18.0

    # --- trajectories (vectorised over walkers, loop over frames) ---
    pos = np.column_stack(
        [rng.uniform(margin, width - margin, n), rng.uniform(margin, height - margin, n)]
    )
    heading = rng.uniform(-np.pi, np.pi, n)
    speed = rng.uniform(0.5, 1.0, n)
    entry = np.zeros(n, dtype=int)
    n_enter = int(rng.integers(2, 5))
    for i in range(n_enter):  # people occasionally walking in from an edge
        side = int(rng.integers(4))
        along = rng.uniform(0.2, 0.8)
        out = half[i] + 1
        pos[i] = [
            (-out, along * height),
            (width + out, along * height),
            (along * width, -out),
            (along * width, height + out),
        ][side]
        target = np.array([rng.uniform(0.3, 0.7) * width, rng.uniform(0.3, 0.7) * height])
        heading[i] = math.atan2(target[1] - pos[i, 1], target[0] - pos[i, 0])
        entry[i] = int(rng.integers(0, max(1, onset - 60)))
    inside = entry == 0

    disperse = np.array([rng.uniform(0.3, 0.7) * width, rng.uniform(0.3, 0.7) * height])
    tracks = np.empty((T, n, 2))
    run_dir = run_speed = None
    for t in range(T):
        tracks[t] = pos
        if t < onset:
            active = t >= entry
            heading += rng.normal(0.0, 0.12, n)
            inside |= (
                (pos[:, 0] > margin) & (pos[:, 0] < width - margin)
                & (pos[:, 1] > margin) & (pos[:, 1] < height - margin)
            )
            vx, vy = np.cos(heading), np.sin(heading)
            bounce_x = inside & (((pos[:, 0] < margin) & (vx < 0)) | ((pos[:, 0] > width - margin) & (vx > 0)))
            bounce_y = inside & (((pos[:, 1] < margin) & (vy < 0)) | ((pos[:, 1] > height - margin) & (vy > 0)))
            heading = np.where(bounce_x, np.pi - heading, heading)
            heading = np.where(bounce_y, -heading, heading)
            step = np.where(active, speed, 0.0)
            pos = pos + step[:, None] * np.column_stack([np.cos(heading), np.sin(heading)])
        else:
            if run_dir is None:
                d = pos - disperse
                norm = np.hypot(d[:, 0], d[:, 1])
                rand = rng.uniform(-np.pi, np.pi, n)
                d = np.where(
                    (norm > 1e-3)[:, None], d / np.maximum(norm, 1e-9)[:, None],
                    np.column_stack([np.cos(rand), np.sin(rand)]),
                )
                run_dir = d
                # distance to be fully out of view along the run direction
                with np.errstate(divide="ignore", invalid="ignore"):
                    tx = np.where(d[:, 0] > 0, (width - 1 + half - pos[:, 0]) / d[:, 0],
                                  (-half - pos[:, 0]) / d[:, 0])
                    ty = np.where(d[:, 1] > 0, (height - 1 + half - pos[:, 1]) / d[:, 1],
                                  (-half - pos[:, 1]) / d[:, 1])
                exit_dist = np.nanmin(np.column_stack([np.where(np.isfinite(tx), tx, np.inf),
                                                       np.where(np.isfinite(ty), ty, np.inf)]), axis=1)
                budget = max(3.0, 0.6 * (T - onset) - 2)
                run_speed = np.maximum(rng.uniform(3.0, 5.0, n), np.maximum(exit_dist, 0) / budget)
            ramp = min(1.0, (t - onset + 1) / 3.0)
            ang = np.arctan2(run_dir[:, 1], run_dir[:, 0]) + rng.normal(0.0, 0.03, n)
            run_dir = np.column_stack([np.cos(ang), np.sin(ang)])
            pos = pos + (ramp * run_speed)[:, None] * run_dir

    visible = (
        (tracks[..., 0] + half > 0) & (tracks[..., 0] - half < width - 1)
        & (tracks[..., 1] + half > 0) & (tracks[..., 1] - half < height - 1)
    ).any(axis=1)
    empty_from = T
    while empty_from > 0 and not visible[empty_from - 1]:
        empty_from -= 1

    # --- rendering ---
    gains = 1.0 + _GAIN_JITTER * rng.standard_normal((T, n))
    frames = np.empty((T, height, width), dtype=np.float32)
    for t in range(T):
        f = frames[t]
        f[...] = bg
        for i in np.argsort(tracks[t, :, 1]):  # lower walkers drawn last (in front)
            _composite(f, sprites[i], tracks[t, i, 0], tracks[t, i, 1], 0.0, gains[t, i])
    labels = np.zeros(T, dtype=np.int8)
    labels[onset:] = 1
    info = {
        "onset": onset,
        "empty_from": int(empty_from),
        "n_walkers": n,
        "disperse_from": disperse.tolist(),
        "tracks": tracks.astype(np.float32),
    }
    return _finish(frames, rng), labels, info


def _uturn(T: int, size: tuple[int, int], rng: np.random.Generator):
    width, height = size
    cx = width / 2 + rng.uniform(-10, 10)
    cy = height / 2 + rng.uniform(-8, 8)
    road_half, lane = 40.0, 20.0

    # background: paved plaza (brick) with two asphalt roads (gravel) crossing
    plaza = _background(("brick",), size, rng)
    asphalt = 0.55 * _background(("gravel",), size, rng) + 10
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    d_road = np.maximum(road_half - np.abs(yy - cy), road_half - np.abs(xx - cx))
    m = _soft(d_road)
    bg = m * asphalt + (1 - m) * plaza
    # dashed centre lines outside the junction box
    dash = ((np.abs(yy - cy) < 1.0) & ((xx // 10) % 2 == 0) & (np.abs(xx - cx) > road_half)) | (
        (np.abs(xx - cx) < 1.0) & ((yy // 10) % 2 == 0) & (np.abs(yy - cy) > road_half)
    )
    bg = np.where(dash, 0.4 * bg + 140, bg).astype(np.float32)

    src = _sample_image("camera")
    t_idx = np.arange(T, dtype=float)

    # --- the turning vehicle: east in the lower lane, left U-turn, west in the upper lane ---
    length, wid = int(rng.integers(26, 33)), int(rng.integers(13, 16))
    ut_sprite = _vehicle_sprite(rng, src, length, wid)
    r = lane
    v_turn = rng.uniform(1.3, 1.7)
    omega = -v_turn / r  # counter-clockwise on screen (y down)
    turn_len = int(round(np.pi / abs(omega)))
    turn_start = int(round(0.45 * T + rng.integers(-5, 6)))
    turn_end = turn_start + turn_len
    s = v_turn * (t_idx - turn_start)  # arclength; 0 at the arc start
    arc_len = np.pi * r
    phi = np.pi / 2 + omega * np.clip(s / v_turn, 0, turn_len)  # angle about the centre
    ut_x = np.where(s < 0, cx + s, np.where(s <= arc_len, cx + r * np.cos(phi), cx - (s - arc_len)))
    ut_y = np.where(s < 0, cy + r, np.where(s <= arc_len, cy + r * np.sin(phi), cy - r))
    ut_th = np.where(s < 0, 0.0, np.where(s <= arc_len, phi - np.pi / 2, np.pi))
    ut_track = np.column_stack([ut_x, ut_y])

    ext = r + length / 2 + 6
    region = (cx - ext, cy - ext, cx + ext, cy + ext)

    # --- normal traffic: four lanes, constant speed per lane ---
    lanes = {  # name: (start point fn, unit direction)
        "east": ((-40.0, cy + lane), (1.0, 0.0)),
        "west": ((width + 40.0, cy - lane), (-1.0, 0.0)),
        "south": ((cx - lane, -40.0), (0.0, 1.0)),
        "north": ((cx + lane, height + 40.0), (0.0, -1.0)),
    }
    accepted: list[tuple[np.ndarray, float, np.ndarray, float]] = [
        (ut_track, length / 2, ut_sprite, 0.0)
    ]
    headings = [ut_th]
    for name, (start, direc) in lanes.items():
        v_lane = rng.uniform(2.0, 3.2)
        span = (width if direc[1] == 0 else height) + 80
        t0 = -span / v_lane + rng.uniform(0, 30)
        while t0 < T:
            ln, wd = int(rng.integers(24, 35)), int(rng.integers(12, 16))
            dist = v_lane * (t_idx - t0)
            track = np.column_stack([start[0] + direc[0] * dist, start[1] + direc[1] * dist])
            in_view = (dist >= 0) & (dist <= span)
            ok = True
            # keep the turning region clear while the U-turn happens
            win = slice(max(0, turn_start - 12), min(T, turn_end + 12))
            tw = track[win][in_view[win]]
            if len(tw) and np.any(
                (tw[:, 0] > region[0] - ln / 2) & (tw[:, 0] < region[2] + ln / 2)
                & (tw[:, 1] > region[1] - ln / 2) & (tw[:, 1] < region[3] + ln / 2)
            ):
                ok = False
            for other, o_half, _, _ in accepted if ok else []:
                gap = np.hypot(*(track - other).T)
                if np.any(in_view & (gap < ln / 2 + o_half + 6)):
                    ok = False
                    break
            if ok:
                th = math.atan2(direc[1], direc[0])
                accepted.append(
                    (np.where(in_view[:, None], track, np.nan), ln / 2,
                     _vehicle_sprite(rng, src, ln, wd), th)
                )
                headings.append(np.full(T, th))
            t0 += ln / v_lane + rng.uniform(25, 70)

    # --- rendering ---
    nv = len(accepted)
    gains = 1.0 + _GAIN_JITTER * rng.standard_normal((T, nv))
    frames = np.empty((T, height, width), dtype=np.float32)
    for t in range(T):
        f = frames[t]
        f[...] = bg
        for i, (track, _, sprite, _) in enumerate(accepted):
            x, y = track[t]
            if np.isfinite(x):
                _composite(f, sprite, x, y, float(headings[i][t]), gains[t, i])
    labels = np.zeros(T, dtype=np.int8)
    # by motion: frame i is abnormal when its step from frame i - 1 lies on the arc (its flow shows the arc)
    labels[max(turn_start + 1, 0) : min(turn_end + 1, T)] = 1
    info = {
        "turn_start": turn_start,
        "turn_end": turn_end,
        "turn_center": [float(cx), float(cy)],
        "turn_radius": float(r),
        "turn_region": [float(v) for v in region],
        "angular_velocity": float(omega),
        "expected_portrait": "center",
        "n_vehicles": nv,
        "uturn_track": ut_track.astype(np.float32),
    }
    return _finish(frames, rng), labels, info


def _camera_turn(T: int, size: tuple[int, int], rng: np.random.Generator):
    width, height = size
    # periodic texture: a sample mirrored into a seamless 2x2 tile
    tile = _periodic(_sample_image("gravel"))
    tile = ((tile - tile.mean()) / tile.std() * 34 + 118).astype(np.float32)
    period_y, period_x = tile.shape
    mean = float(tile.mean())

    s = rng.uniform(0.010, 0.014)  # expansion per frame
    centre = np.array([(width - 1) / 2, (height - 1) / 2])
    t_idx = np.arange(T, dtype=float)
    drift = 5.0 * np.column_stack(
        [np.sin(2 * np.pi * t_idx / 97 + rng.uniform(0, 6)), np.sin(2 * np.pi * t_idx / 131 + rng.uniform(0, 6))]
    )
    turn_start = int(round(0.5 * T + rng.integers(-5, 6)))
    turn_len = max(20, int(round(0.15 * T)))
    turn_end = turn_start + turn_len
    offset = float(rng.choice([-1, 1]) * rng.uniform(100, 140))
    ramp = 4.0
    shape = _smoothstep((t_idx - turn_start + 1) / ramp) * _smoothstep((turn_end - t_idx) / ramp)
    foe = centre + drift
    foe[:, 0] += offset * shape

    # cumulative map frame -> texture, G_t(p) = a_t p + c_t
    a0 = 1.0
    a = np.empty(T)
    c = np.empty((T, 2))
    a[0], c[0] = a0, rng.uniform(0, period_x, 2)
    for t in range(T - 1):
        a[t + 1] = a[t] / (1 + s)
        c[t + 1] = c[t] + a[t] * foe[t] * s / (1 + s)
    foe[-1] = foe[-2]

    gains = 1.0 + 0.01 * rng.standard_normal(T)
    frames = np.empty((T, height, width), dtype=np.float32)
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    for t in range(T):
        level = math.log2(a0 / a[t])
        k = math.floor(level)
        w = level - k
        layers = []
        for kk in (k, k + 1):
            g = 2.0**kk
            m = np.array(
                [[g * a[t], 0, (g * c[t, 0]) % period_x], [0, g * a[t], (g * c[t, 1]) % period_y]]
            )
            layers.append(cv2.warpAffine(tile, m, (width, height), flags=flags, borderMode=cv2.BORDER_WRAP))
        mix = ((1 - w) * (layers[0] - mean) + w * (layers[1] - mean)) / math.hypot(1 - w, w)
        frames[t] = gains[t] * (mean + mix)
    labels = np.zeros(T, dtype=np.int8)
    labels[turn_start : min(turn_end, T)] = 1
    info = {
        "foe": foe.astype(np.float32),
        "expansion_rate": float(s),
        "turn_start": turn_start,
        "turn_end": turn_end,
        "turn_offset": offset,
    }
    return _finish(frames, rng), labels, info
