"""Input and output at the boundary: flow files (``flowfile``) and frame sources (``video``).

Foreign layouts (Middlebury ``.flo``, KITTI 16-bit PNG, BGR video) are
converted here to the package's conventions (see the README).
"""

from .flowfile import FLOW_EXTENSIONS, read_flow, write_flow
from .video import (
    IMAGE_EXTENSIONS,
    FrameSource,
    apply_mask,
    build_mask,
    open_source,
    parse_mask,
    parse_resize,
)

__all__ = [
    "read_flow", "write_flow", "FLOW_EXTENSIONS",
    "open_source", "FrameSource", "IMAGE_EXTENSIONS",
    "build_mask", "apply_mask", "parse_mask", "parse_resize",
]
