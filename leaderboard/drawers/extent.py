"""Extent overlays: the true support extent and the predicted one over the RGB image.

Red = true extent only (missed), green = predicted only (false extent), yellow = both; the
band of width ``w`` around the true boundary, where the boundary-band error of section 8.5.1
is measured, is outlined for the smallest and largest scored widths.
"""

from __future__ import annotations

import numpy as np

from nyud.leaderboard.drawers.common import dim, figure, legend_below, paint, patches
from nyud.leaderboard.drawings import Drawer, FrameView, NoDrawing, register

# imported with the drawers (in the page's process, before it forks its drawing workers), so
# the workers share scipy.ndimage instead of each importing it
from nyud.metrics.extent import boundary_distance

TRUTH_ONLY = "#e41a1c"
PREDICTED_ONLY = "#4daf4a"
BOTH = "#ffd92f"


def draw_extent(view: FrameView):
    reader = getattr(view.dataset, "read_extent", None)
    truth = reader(view.frame_id) if reader is not None else None
    if truth is None:
        raise NoDrawing(f"{view.result.dataset} has no extent ground truth for {view.frame_id}")
    truth = np.asarray(truth, bool)
    predicted = view.prediction_png() > 0
    image = dim(view.rgb, 0.7)
    image = paint(image, truth & ~predicted, TRUTH_ONLY, 0.65)
    image = paint(image, predicted & ~truth, PREDICTED_ONLY, 0.65)
    image = paint(image, truth & predicted, BOTH, 0.55)
    fig, axes = figure(1, truth.shape, width_per_panel=6.0)
    ax = axes[0]
    ax.imshow(image)
    from matplotlib.lines import Line2D

    handles = patches([("true extent only (missed)", TRUTH_ONLY), ("predicted only", PREDICTED_ONLY),
                       ("both", BOTH)])
    widths = sorted(int(w) for w in ((view.result.extra.get("options") or {}).get("widths") or []))
    if widths:
        distance = boundary_distance(truth)
        for width, style in ((widths[0], "solid"), (widths[-1], "dashed"))[: 1 if len(widths) == 1 else 2]:
            ax.contour(distance < width, levels=[0.5], colors="white", linewidths=0.8, linestyles=style)
            handles.append(Line2D([0], [0], color="0.35", lw=1, linestyle=style,
                                  label=f"evaluation band {width} px"))
    errors = view.per_image.get("boundary_band_error")
    band = ""
    if isinstance(errors, dict) and errors:
        key = min(errors, key=lambda k: float(k))
        if isinstance(errors[key], int | float):
            band = f"\nerror in the {key} px band: {100 * errors[key]:.1f} %"
    fig.suptitle(f"{view.result.method}: support extent", fontsize=10)
    ax.set_title(f"{view.frame_id}{band}", fontsize=8)
    legend_below(fig, handles, ncol=2)
    return fig


register(Drawer(
    name="extent-overlay", tasks=("extent",), draw=draw_extent,
    caption="Support extent over the image: red = true extent missed, green = predicted beyond "
            "the truth, yellow = both; white lines bound the evaluation bands."))
