"""One call from a flow field to its phase portraits: orientation field -> windows -> fit -> classify."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ._validate import check_flow
from .classify import Portraits, Tolerances, classify
from .errors import InputError
from .field import OrientationField, dominant_orientation, make_windows
from .fits import FitResult, WindowData, get_method
from .fits._data import STATUS_NAMES

__all__ = ["FieldFit", "fit_field"]


def _num(x: float) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


@dataclass(frozen=True)
class FieldFit:
    """The phase portraits of one flow field, window by window."""

    field: OrientationField
    windows: WindowData
    result: FitResult
    portraits: Portraits

    def to_dict(self) -> dict[str, Any]:
        """The JSON document of ``flowportrait fit --json``.

        All positions and systems are in input-field pixel coordinates
        (x = column, y = row), ``v = A p + b`` in px / frame. ``type`` is
        ``"undetermined"`` where the data cannot tell the type
        (``determined`` false); ``best_type`` is then the best guess (else
        ``type`` itself).
        """
        H, W = self.field.input_shape
        r, pt, d = self.result, self.portraits, self.windows
        names, labels, stab, rot = pt.names, pt.labels, pt.stability_names, pt.rotation_names
        det = np.ones(d.n_windows, bool) if pt.determined is None else pt.determined
        out = []
        for i in range(d.n_windows):
            cp = pt.critical_point[i]
            out.append(
                {
                    "x": int(d.x[i]),
                    "y": int(d.y[i]),
                    "width": int(d.width[i]),
                    "height": int(d.height[i]),
                    "type": labels[i],
                    "determined": bool(det[i]),
                    "best_type": names[i],
                    "stability": stab[i],
                    "rotation": rot[i],
                    "A": [[_num(v) for v in row] for row in r.A[i]],
                    "b": [_num(v) for v in r.b[i]],
                    "critical_point": None if not np.isfinite(cp).all() else [float(cp[0]), float(cp[1])],
                    "fit": _num(r.fit[i]),
                    "status": STATUS_NAMES[int(r.status[i])],
                    "cells": int(r.n_cells[i]),
                }
            )
        return {
            "field": {"width": int(W), "height": int(H)},
            "method": r.method,
            "signed": bool(r.signed),
            "block": int(self.field.block),
            "windows": out,
        }


def fit_field(
    flow,
    *,
    method: str = "lsq",
    block: int = 1,
    window=None,
    stride=None,
    noise_threshold: float = 0.0,
    tolerances: Tolerances | None = None,
    **options,
) -> FieldFit:
    """Fit and classify the phase portraits of a flow field.

    Parameters
    ----------
    flow : (H, W, 2) float array_like
        ``dx, dy`` per pixel (px / frame); NaN cells are masked.
    method : str
        A registered fit method (:func:`flowportrait.fits.methods`).
    block : int
        Block size ``B`` of the dominant orientation field; 1 uses the field
        as it is.
    window : int or (rows, cols) or None
        Window size in cells of the reduced field; None = one window over the
        whole field.
    stride : int or None
        Step between windows in cells; None = the window size.
    noise_threshold : float
        Cells whose magnitude is not above it get zero weight.
    **options
        Passed to the fit method (e.g. ``rng`` for ``cmaes``).

    Returns
    -------
    FieldFit

    Examples
    --------
    >>> import numpy as np
    >>> from flowportrait.synthetic.fields import affine_field
    >>> flow = affine_field([[0, 1], [1, 0]], [30, 30], (10, 10))
    >>> fit_field(flow).portraits.names
    ['saddle']
    """
    flow = check_flow(flow, allow_nan=True)
    if not np.isfinite(flow).all(-1).any():
        raise InputError("the flow field has no valid vector (every cell is NaN, infinite or masked)")
    fit = get_method(method)
    field = dominant_orientation(flow, block=block, noise_threshold=noise_threshold)
    windows = make_windows(field, window, stride)
    result = fit(windows, **options)
    # every window is checked for an undetermined type, vector fits too (`fit --json` reports it)
    portraits = classify(result, tolerances, undetermined=True, windows=windows)
    return FieldFit(field=field, windows=windows, result=result, portraits=portraits)
