"""flowportrait: motion anomaly detection from the shape of optical flow.

The pipeline, one subpackage a stage:

``flow``      dense optical flow (Farneback, DIS, TV-L1, files)
``field``     dominant orientation field and windows
``fits``      linear systems ``v = A p + b`` per window (lsq, irls, linear, lm, cmaes)
``classify``  phase portraits (node, saddle, star/improper node, center, spiral, ...)
``detect``    change criteria, scores and the streaming detector
``evaluate``  datasets and metrics
``viz``       overlays and plots
``io``        flow files, video and frame sources
"""

__version__ = "0.1.0"

from .classify import Portraits, Tolerances, classify, classify_matrices  # noqa: E402
from .errors import FlowPortraitError, InputError, MissingOptionalDependency  # noqa: E402
from .field import OrientationField, dominant_orientation, make_windows  # noqa: E402
from .fits import FitResult, WindowData, get_method, methods  # noqa: E402
from .pipeline import FieldFit, fit_field  # noqa: E402


_LAZY = {"Detector": "detect", "run_detection": "detect", "get_preset": "detect", "DetectorConfig": "detect"}
_SUBPACKAGES = ("io", "flow", "detect", "evaluate", "viz", "synthetic", "cli")


def __getattr__(name):
    # The detector pulls in OpenCV and the flow backends: import on first use.
    import importlib

    if name in _SUBPACKAGES:
        return importlib.import_module(f"{__name__}.{name}")
    if name in _LAZY:
        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'flowportrait' has no attribute {name!r}")


__all__ = [
    "__version__",
    "FlowPortraitError", "InputError", "MissingOptionalDependency",
    "OrientationField", "dominant_orientation", "make_windows",
    "WindowData", "FitResult", "get_method", "methods",
    "Portraits", "Tolerances", "classify", "classify_matrices",
    "FieldFit", "fit_field",
    "Detector", "run_detection", "get_preset", "DetectorConfig",
]
