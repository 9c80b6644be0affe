"""Pictures of what flowportrait sees: flow colour coding and matplotlib plots.

Plot functions take ``ax=None`` and return the axes; they draw on Agg-backed
figures and never call ``plt.show``. Save with :func:`save_figure`.
"""

from .colorwheel import COLORWHEEL, color_wheel_image, flow_to_color, make_colorwheel
from .overlay import TYPE_COLORS, OverlayWriter, render_overlay
from .plots import new_axes, plot_flow_color, plot_timeline, save_figure
from .portraits import plot_fit, plot_linear_steps, plot_portrait_field, type_color

__all__ = [
    "COLORWHEEL",
    "color_wheel_image",
    "flow_to_color",
    "make_colorwheel",
    "new_axes",
    "plot_flow_color",
    "plot_timeline",
    "save_figure",
    "TYPE_COLORS",
    "OverlayWriter",
    "render_overlay",
    "plot_portrait_field",
    "plot_linear_steps",
    "plot_fit",
    "type_color",
]
