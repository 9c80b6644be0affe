"""One call over a whole input: open it, run the detector, write the result files."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..errors import InputError
from .detector import STAGES, Detector, FrameResult
from .output import ResultWriter, anomaly_events, write_json_atomic

__all__ = ["RunSummary", "run_detection", "detect"]


@dataclass(frozen=True)
class RunSummary:
    """What a finished (or interrupted) run produced."""

    out_dir: Path | None
    n_frames: int
    scores: np.ndarray
    anomaly: np.ndarray
    events: list[dict[str, int]]
    status: str
    summary: dict[str, Any]
    paths: dict[str, Path]


def _open(input, *, camera=False, resize=None, flow_name="farneback", fps=None):
    from ..io.video import open_source

    kind = "flow" if flow_name == "file" else None
    src = open_source(input, camera=camera, resize=resize, fps=fps, kind=kind)
    if flow_name == "file" and src.kind != "flow":
        raise InputError(f"--flow file needs a folder of precomputed flows (.flo, .npy or KITTI .png); {input} is not one")
    if src.kind == "flow" and flow_name != "file":
        flow_name = "file"
    return src, flow_name


def run_detection(
    input,
    out_dir=None,
    *,
    config=None,
    flow: str | None = None,
    flow_params: dict | None = None,
    masks=None,
    resize=None,
    camera: bool = False,
    fps: float | None = None,
    progress: bool = False,
    windows: bool = True,
    on_frame=None,
    max_frames: int | None = None,
    reference=None,
) -> RunSummary:
    """Run the detector over a video, a folder of frames or flows, or a camera.

    Parameters
    ----------
    input : path or int
        Video file, folder of images, folder of flow files, or camera index
        (with ``camera=True``).
    out_dir : path, optional
        Where ``frames.csv``, ``windows.jsonl`` and ``summary.json`` are
        written as the run goes; None writes nothing.
    config : DetectorConfig or preset name, optional
    flow : str, optional
        Flow backend (default: the config's); ``"file"`` for flow folders
        (chosen automatically for them).
    masks : list of (x, y, w, h)
        Rectangles in frame pixels whose pixels contribute no flow.
    resize : "WxH" or (W, H), optional
    progress : bool
        Show a progress bar on stderr (fps, ETA).
    on_frame : callable(FrameResult, frame or None), optional
        Called for every result (e.g. an overlay writer).
    max_frames : int, optional
        Stop after this many input frames.
    reference : path, optional
        A learned reference (``flowportrait learn``) to start from.

    Returns
    -------
    RunSummary
        ``status`` is ``"complete"`` or ``"interrupted"`` (Ctrl-C); the files
        are valid either way.
    """
    from .presets import DetectorConfig, get_preset

    if config is None or isinstance(config, str):
        config = get_preset(config or "default")
    if not isinstance(config, DetectorConfig):
        raise TypeError("config must be a DetectorConfig or a preset name")
    flow_name = flow or config.flow
    src, flow_name = _open(input, camera=camera, resize=resize, flow_name=flow_name, fps=fps)
    from_flows = src.kind == "flow"
    rate = src.fps or fps
    det = Detector(config, flow=flow_name, flow_params=flow_params, masks=masks, fps=rate, reference=reference)
    run_size = list(src.size) if (resize and src.size) else None
    params = {**det.parameters(), "resize": run_size}  # with fps and masks: enough to rerun exactly
    summary: dict[str, Any] = {
        "flowportrait": __version__,
        "input": str(input),
        "input_kind": "camera" if camera else src.kind,
        "status": "running",
        "parameters": params,
        "resize": list(src.size) if resize else None,
        "frame_size": list(src.size) if src.size else None,
        "fps": rate,
    }
    writer = None
    paths: dict[str, Path] = {}
    if out_dir is not None:
        writer = ResultWriter(out_dir, det.component_names, windows=windows)
        paths = writer.paths
        write_json_atomic(paths["summary"], summary)
    total = None
    try:
        total = len(src) + (1 if from_flows else 0)
    except TypeError:
        total = None
    if max_frames is not None and total is not None:
        total = min(total, max_frames)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, unit="frame", file=sys.stderr, dynamic_ncols=True, leave=True,
                   desc="detect", mininterval=0.5)
    scores: list[float] = []
    anomaly: list[bool] = []
    status = "complete"
    error: str | None = None
    t_start = time.perf_counter()
    try:
        for res in det.run(src, from_flows=from_flows):
            _emit(res, None if from_flows else det.last_frame, writer, scores, anomaly, bar, on_frame)
            if max_frames is not None and len(scores) >= max_frames:
                break
    except KeyboardInterrupt:
        status = "interrupted"
    except Exception as exc:
        status = "failed"
        error = str(exc)
        raise
    finally:
        elapsed = time.perf_counter() - t_start
        if bar is not None:
            bar.close()
        src.close()
        n_frames = len(scores)
        events = anomaly_events(anomaly)
        timer = det.timer
        stages = {
            s: {
                "seconds": round(timer.totals[s], 6),
                "calls": timer.counts[s],
                "ms_per_call": round(1e3 * timer.totals[s] / timer.counts[s], 4) if timer.counts[s] else None,
            }
            for s in STAGES
        }
        analysis = sum(timer.totals[s] for s in ("field", "fit", "score"))
        summary.update(
            status=status,
            error=error,
            frames=n_frames,
            anomalous_frames=int(np.sum(anomaly)),
            events=events,
            elapsed_s=round(elapsed, 4),
            throughput={
                "fps": round(n_frames / elapsed, 3) if elapsed > 0 else None,
                "stages": stages,
                "analysis_ms_per_frame": round(1e3 * analysis / max(n_frames - 1, 1), 4),
            },
            parameters={**det.parameters(), "resize": run_size},
        )
        if writer is not None:
            writer.close()
            write_json_atomic(paths["summary"], summary)
    return RunSummary(
        out_dir=Path(out_dir) if out_dir is not None else None,
        n_frames=len(scores),
        scores=np.asarray(scores),
        anomaly=np.asarray(anomaly, dtype=bool),
        events=anomaly_events(anomaly),
        status=status,
        summary=summary,
        paths=paths,
    )


def _emit(res: FrameResult, frame, writer, scores, anomaly, bar, on_frame) -> None:
    if writer is not None:
        writer.write(res)
    scores.append(res.score)
    anomaly.append(res.anomaly)
    if on_frame is not None:
        on_frame(res, frame)
    if bar is not None:
        bar.update(1)


def detect(input, config=None, **kwargs) -> RunSummary:
    """Score every frame of ``input`` in memory (no files); see :func:`run_detection`."""
    return run_detection(input, None, config=config, **kwargs)
