"""Stages 6-7: change criteria, frame scores and the streaming detector.

``Detector(config).update(frame) -> FrameResult`` processes one frame at a
time with bounded memory; :func:`detect` / :func:`run_detection` run a whole
input (and write ``frames.csv``, ``windows.jsonl``, ``summary.json``).
"""

from .detector import STAGES, Detector, FrameResult
from .features import FrameFeatures
from .presets import PRESETS, DetectorConfig, get_preset
from .run import RunSummary, detect, run_detection

__all__ = [
    "Detector", "FrameResult", "FrameFeatures", "STAGES",
    "DetectorConfig", "get_preset", "PRESETS",
    "RunSummary", "detect", "run_detection",
]
