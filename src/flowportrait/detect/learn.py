"""An optional learned reference: the scene scorer's reference built from normal footage of one camera.

``flowportrait learn NORMAL_INPUT... --out scene.npz`` runs the detector over
footage that is all normal and keeps what the scene scorer's reference would
hold (per window its magnitude and portrait type, per frame its fastest spot,
per cell its motion direction, ...), for every frame (evenly thinned to at most
a few thousand frames). ``flowportrait detect --reference scene.npz`` then
starts from it: no warm-up, and the reference of the stream is the learned one
followed by the stream's own normal frames (it is relearnt from the learned one,
never from nothing). The training-free default needs none of this.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..errors import FlowPortraitError, InputError

__all__ = ["learn_reference", "load_reference", "REFERENCE_FORMAT"]

#: Version of the file layout.
REFERENCE_FORMAT = 1
#: Detector parameters a learned reference must share with the detector that uses it.
_MATCH = ("block", "window", "stride", "cover", "noise_threshold", "ego_motion", "predict_every", "average")


def learn_reference(inputs, out, *, config=None, flow=None, flow_params=None, masks=None, resize=None, fps=None,
                    progress: bool = False) -> dict[str, Any]:
    """Learn the scene scorer's reference from normal footage and write it to ``out`` (``.npz``).

    Parameters
    ----------
    inputs : sequence of path
        Videos or frame folders of one camera, every frame normal; they are
        read one after the other (each its own stream), and must share one frame size.
    out : path
        The reference file to write.
    config : DetectorConfig or preset name, optional
        Must use the ``scene`` scorer (the default preset).
    flow, flow_params, masks, resize, fps
        As for :func:`~flowportrait.detect.run.run_detection`.

    Returns
    -------
    dict
        The file's metadata (frames seen, frames kept, frame size, parameters).
    """
    from .detector import Detector
    from .presets import DetectorConfig, get_preset
    from .run import _open

    if config is None or isinstance(config, str):
        config = get_preset(config or "default")
    if not isinstance(config, DetectorConfig):
        raise TypeError("config must be a DetectorConfig or a preset name")
    if config.scorer != "scene":
        raise FlowPortraitError(f"a learned reference needs the scene scorer (preset 'default'), "
                                f"not the {config.scorer!r} scorer")
    inputs = [str(i) for i in inputs]
    if not inputs:
        raise FlowPortraitError("give at least one input of normal footage to learn from")
    parts: list[dict] = []
    size = None
    rate = None
    seen = 0
    for path in inputs:
        src, flow_name = _open(path, resize=resize, flow_name=flow or config.flow, fps=fps)
        try:
            if size is not None and src.size is not None and tuple(src.size) != size:
                raise InputError(f"{path} is {src.size[0]}x{src.size[1]} px but {inputs[0]} is "
                                 f"{size[0]}x{size[1]} px; learn one reference per camera and frame size")
            size = tuple(src.size) if src.size else size
            rate = rate or src.fps or fps
            det = Detector(config, flow=flow_name, flow_params=flow_params, masks=masks, fps=src.fps or fps)
            det._scorer.start_learning()
            bar = None
            if progress:
                import sys

                from tqdm import tqdm

                bar = tqdm(unit="frame", file=sys.stderr, desc=f"learn {Path(path).name}", mininterval=0.5)
            for _ in det.run(src, from_flows=src.kind == "flow"):
                seen += 1
                if bar is not None:
                    bar.update(1)
            if bar is not None:
                bar.close()
            rows = det._scorer.learned_rows()
            if rows:
                parts.append(rows)
        finally:
            src.close()
    if not parts:
        raise InputError("the inputs held no frame pairs to learn from (each needs at least two frames)")
    shapes = {(p["mag"].shape[1], p["sector"].shape[1:]) for p in parts}
    if len(shapes) > 1:
        raise InputError("the inputs gave different window layouts; learn one reference per frame size")
    rows = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    meta = {
        "format": REFERENCE_FORMAT,
        "flowportrait": __version__,
        "inputs": inputs,
        "frames_seen": seen,
        "frames_kept": int(len(rows["mag"])),
        "frame_size": list(size) if size else None,
        "fps": rate,
        "detector": config.to_dict(),
    }
    _save(out, rows, meta)
    return meta


def _save(out, rows: dict, meta: dict) -> Path:
    out = Path(out)
    if out.suffix != ".npz":
        raise FlowPortraitError(f"the reference file must end in .npz, got {str(out)!r}")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{out.stem}.", suffix=".tmp", dir=out.parent)
        with os.fdopen(fd, "wb") as fh:
            np.savez_compressed(fh, meta=np.array(json.dumps(meta)), **rows)
        os.chmod(tmp, 0o644)
        os.replace(tmp, out)
    except OSError as exc:
        raise InputError(f"cannot write {str(out)!r}: {exc.strerror or exc}") from None
    return out


def load_reference(path, config=None) -> tuple[dict, dict]:
    """Read a learned reference: ``(rows, meta)``.

    With ``config``, checks that it analyses frames as the reference was learned
    (block, window, stride, noise threshold, ego-motion, ...).

    Raises
    ------
    InputError
        A missing, unreadable or foreign file, or a config it does not fit.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"reference file {str(p)!r} does not exist")
    names = ("mag", "fast", "typ", "div", "cp", "gfit", "act", "speed", "sector", "levels")
    try:
        with np.load(p, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            rows = {k: z[k] for k in names}
            if "walk" in z.files:  # the speed criterion's second level (files learnt before it lack it)
                rows["walk"] = z["walk"]
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError):
        raise InputError(f"{str(p)!r} is not a reference file written by `flowportrait learn`") from None
    if meta.get("format") != REFERENCE_FORMAT:
        raise InputError(f"{str(p)!r} has reference format {meta.get('format')!r}; this version reads "
                         f"{REFERENCE_FORMAT}: learn it again")
    if config is not None:
        learned = meta.get("detector", {})
        bad = [k for k in _MATCH if k in learned and learned[k] != getattr(config, k)]
        if bad:
            k = bad[0]
            raise InputError(f"the reference was learned with {k} = {learned[k]!r}, the detector uses "
                             f"{getattr(config, k)!r}; learn it again with the same settings")
    return rows, meta
