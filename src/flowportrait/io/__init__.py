"""File input and output: precomputed flow fields (``flowfile``).

Frame sources (video files, image sequences) will live in ``io.video``.
"""

from .flowfile import FLOW_EXTENSIONS, read_flow, write_flow

__all__ = ["read_flow", "write_flow", "FLOW_EXTENSIONS"]
