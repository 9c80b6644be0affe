"""OpenCV flow backends: Farneback (default), DIS and TV-L1 (opencv-contrib)."""

from __future__ import annotations

import numpy as np

from ..errors import FlowPortraitError, MissingOptionalDependency
from .interface import FlowMethod, Param, register

__all__ = ["Farneback", "DIS", "TVL1"]


@register("farneback")
class Farneback(FlowMethod):
    """Gunnar Farneback's polynomial-expansion flow (``cv2.calcOpticalFlowFarneback``).

    The defaults are OpenCV's classic values (``pyr_scale=0.5, levels=3,
    winsize=15, iterations=3, poly_n=5, poly_sigma=1.2, flags=0``), the
    faithful choice for the thesis, which does not state its own.

    References
    ----------
    G. Farneback, "Two-frame motion estimation based on polynomial expansion",
    SCIA 2003.
    """

    DEFAULTS = {
        "pyr_scale": Param(0.5, float, "image scale between pyramid levels", 0.0, 1.0, low_open=True, high_open=True),
        "levels": Param(3, int, "pyramid levels (1 = no pyramid)", 1, 20),
        "winsize": Param(15, int, "averaging window size (px)", 1, 255),
        "iterations": Param(3, int, "iterations per pyramid level", 1, 100),
        "poly_n": Param(5, int, "pixel neighbourhood of the polynomial expansion", choices=(5, 7)),
        "poly_sigma": Param(1.2, float, "Gaussian sigma of the polynomial expansion", 0.0, 10.0, low_open=True),
        "flags": Param(0, int, "0, or 256 = OPTFLOW_FARNEBACK_GAUSSIAN (Gaussian window)", choices=(0, 256)),
    }

    def _compute(self, prev, next):
        import cv2

        p = self.params
        return cv2.calcOpticalFlowFarneback(
            prev, next, None, p["pyr_scale"], p["levels"], p["winsize"],
            p["iterations"], p["poly_n"], p["poly_sigma"], p["flags"],
        )


# DIS: (param name, OpenCV setter/getter suffix)
_DIS_FIELDS = {
    "finest_scale": "FinestScale",
    "patch_size": "PatchSize",
    "patch_stride": "PatchStride",
    "grad_descent_iterations": "GradientDescentIterations",
    "variational_refinement_iterations": "VariationalRefinementIterations",
    "variational_refinement_alpha": "VariationalRefinementAlpha",
    "variational_refinement_delta": "VariationalRefinementDelta",
    "variational_refinement_gamma": "VariationalRefinementGamma",
    "use_mean_normalization": "UseMeanNormalization",
    "use_spatial_propagation": "UseSpatialPropagation",
}
_DIS_PRESETS = ("ultrafast", "fast", "medium")


@register("dis")
class DIS(FlowMethod):
    """Dense Inverse Search flow (``cv2.DISOpticalFlow``), much faster than Farneback.

    ``preset`` picks OpenCV's preset; every other parameter, when given,
    overrides that preset's value (``None`` keeps it). ``params`` reports the
    values actually in use. One DIS instance is kept and reused across frames.

    References
    ----------
    T. Kroeger, R. Timofte, D. Dai, L. Van Gool, "Fast Optical Flow using Dense
    Inverse Search", ECCV 2016.
    """

    DEFAULTS = {
        "preset": Param("fast", str, "OpenCV DIS preset", choices=_DIS_PRESETS),
        "finest_scale": Param(None, int, "finest pyramid level used (0 = full resolution)", 0, 10),
        "patch_size": Param(None, int, "patch size (px)", 3, 64),
        "patch_stride": Param(None, int, "stride between patches (px)", 1, 64),
        "grad_descent_iterations": Param(None, int, "gradient-descent iterations per patch", 1, 1000),
        "variational_refinement_iterations": Param(None, int, "variational refinement iterations (0 = off)", 0, 1000),
        "variational_refinement_alpha": Param(None, float, "smoothness weight of the refinement", 0.0),
        "variational_refinement_delta": Param(None, float, "colour-constancy weight of the refinement", 0.0),
        "variational_refinement_gamma": Param(None, float, "gradient-constancy weight of the refinement", 0.0),
        "use_mean_normalization": Param(None, bool, "normalise patch means (illumination changes)"),
        "use_spatial_propagation": Param(None, bool, "spatial propagation of good patches"),
    }

    def _setup(self):
        import cv2

        preset = getattr(cv2, f"DISOPTICAL_FLOW_PRESET_{self.params['preset'].upper()}")
        dis = cv2.DISOpticalFlow_create(preset)
        for key, suffix in _DIS_FIELDS.items():
            if self.params[key] is not None:
                getattr(dis, "set" + suffix)(self.params[key])
        for key, suffix in _DIS_FIELDS.items():
            val = getattr(dis, "get" + suffix)()
            spec = self.DEFAULTS[key]
            self.params[key] = spec.type(val)
        if self.params["patch_stride"] > self.params["patch_size"]:
            raise FlowPortraitError(
                f"flow method 'dis': `patch_stride` must be <= `patch_size` "
                f"({self.params['patch_size']}), got {self.params['patch_stride']}"
            )
        self._dis = dis

    def _compute(self, prev, next):
        return self._dis.calc(prev, next, None)


@register("tvl1")
class TVL1(FlowMethod):
    """Dual TV-L1 flow (``cv2.optflow.DualTVL1OpticalFlow``; needs opencv-contrib).

    Defaults are OpenCV's. Without ``cv2.optflow`` building it raises
    :class:`~flowportrait.errors.MissingOptionalDependency`.

    References
    ----------
    C. Zach, T. Pock, H. Bischof, "A Duality Based Approach for Realtime TV-L1
    Optical Flow", DAGM 2007.
    """

    DEFAULTS = {
        "tau": Param(0.25, float, "time step of the numerical scheme", 0.0, 0.25, low_open=True),
        "lambda_": Param(0.15, float, "data-term weight (smaller = smoother)", 0.0, low_open=True),
        "theta": Param(0.3, float, "tightness of the coupling", 0.0, 1.0, low_open=True),
        "nscales": Param(5, int, "pyramid scales", 1, 20),
        "warps": Param(5, int, "warpings per scale", 1, 50),
        "epsilon": Param(0.01, float, "stopping threshold", 0.0, low_open=True),
        "inner_iterations": Param(30, int, "inner iterations", 1, 1000),
        "outer_iterations": Param(10, int, "outer iterations", 1, 1000),
        "scale_step": Param(0.8, float, "scale step between pyramid levels", 0.0, 1.0, low_open=True, high_open=True),
        "gamma": Param(0.0, float, "weight of the illumination-variation term", 0.0),
        "median_filtering": Param(5, int, "median filter size (1 = off)", 1, 15),
    }

    def _setup(self):
        import cv2

        optflow = getattr(cv2, "optflow", None)
        if optflow is None or not hasattr(optflow, "DualTVL1OpticalFlow_create"):
            raise MissingOptionalDependency(
                "opencv-contrib-python-headless", "the tvl1 flow backend", "tvl1"
            )
        p = self.params
        self._tvl1 = optflow.DualTVL1OpticalFlow_create(
            p["tau"], p["lambda_"], p["theta"], p["nscales"], p["warps"], p["epsilon"],
            p["inner_iterations"], p["outer_iterations"], p["scale_step"], p["gamma"],
            p["median_filtering"],
        )

    def _compute(self, prev, next):
        return self._tvl1.calc(prev, next, None)
