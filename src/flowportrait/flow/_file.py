"""The ``file`` flow method: precomputed flows read from a flow folder.

It computes nothing. It stands in the registry so that a run configured with
``flow = "file"`` takes its flows from a
:class:`~flowportrait.io.video.FlowFolderSource` (``.flo``, ``.npy`` or KITTI
16-bit ``.png`` files, one per frame pair) instead of from frames::

    from flowportrait.io.video import open_source
    from flowportrait.flow import get_method

    source = open_source("flows/", kind="flow")   # yields float32 (H, W, 2)
    method = get_method("file")                   # method.from_source is True
    for flow in method.iter_flows(source):        # the source's flows, unchanged
        ...

Callers test ``method.from_source`` and then feed the source's flows on
directly; calling the method on two frames raises.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from ..errors import FlowPortraitError
from .interface import FlowMethod, register

__all__ = ["FileFlow"]


@register("file")
class FileFlow(FlowMethod):
    """Identity over a flow source: yields the precomputed flows it reads."""

    DEFAULTS: dict = {}
    from_source = True

    def __call__(self, prev, next) -> np.ndarray:
        raise FlowPortraitError(
            "flow method 'file' reads precomputed flows and cannot compute flow from two frames; "
            "open a flow folder with open_source(folder, kind='flow') and use method.iter_flows(source)"
        )

    def iter_flows(self, source) -> Iterator[np.ndarray]:
        """Yield the flows of a flow source (``source.kind == "flow"``) unchanged."""
        if getattr(source, "kind", "frames") != "flow":
            raise FlowPortraitError(
                f"flow method 'file' needs a source of precomputed flows (a folder of .flo/.npy/KITTI "
                f".png files), got a {getattr(source, 'kind', type(source).__name__)} source"
            )
        yield from source
