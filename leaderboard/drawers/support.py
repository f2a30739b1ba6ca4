"""Support arrows coloured correct / wrong (thesis Fig. 7.2), type-agnostic and type-aware.

Each predicted relation ``[supported, supporter, type]`` is an arrow from the supported region
to its predicted supporter (to the bottom edge for the hidden floor; an "F" for a region
predicted to be floor). It is green when it counts as correct under the panel's criterion and
red when not, by the rule of :func:`nyud.metrics.support.support_counts` (section 7.3.1):
type-agnostic = the predicted supporter is among the region's ground-truth supporters;
type-aware = also the type of the first matching ground-truth row. Solid = from below, dashed =
from behind. A labelled region without a prediction is a red "?"; predictions for regions
without a support label are grey (not scored). On segmentation-region results the ground truth
is transferred to the segments first, as the scorer does.
"""

from __future__ import annotations

import numpy as np

from nyud.leaderboard.drawers.common import (
    CORRECT,
    NOT_SCORED,
    WRONG,
    boundaries,
    dim,
    figure,
    legend_below,
    paint,
)
from nyud.leaderboard.drawings import Drawer, FrameView, register


def _ground_truth(view: FrameView):
    """The rows and region image the scorer used for this result (its recorded options)."""
    from nyud.metrics.tasks.support import ground_truth_rows

    annotation = view.required_annotation()
    options = view.score_options()
    segments = None
    if view.regions_source == "segmentation":
        segments = view.prediction_png().astype(np.int64)
    return ground_truth_rows(annotation, options, segments=segments)


def judge(predicted: list, truth: np.ndarray) -> list[tuple[int, int, int, bool | None, bool | None]]:
    """``(supported, supporter, type, agnostic_ok, aware_ok)`` per predicted row; ``None`` when the
    region has no support label (not scored)."""
    by_region: dict[int, list[tuple[int, int]]] = {}
    for a, b, t in np.asarray(truth).reshape(-1, 3).tolist():
        by_region.setdefault(a, []).append((b, t))
    out = []
    for a, b, t in predicted:
        rows = by_region.get(a)
        if rows is None:
            out.append((a, b, t, None, None))
            continue
        match = next((kind for s, kind in rows if s == b), None)
        out.append((a, b, t, match is not None, match is not None and match == t))
    return out


def draw_support(view: FrameView):
    from nyud.annotations.drawing import region_anchor

    truth, regions = _ground_truth(view)
    entry = view.prediction_json("support.json")
    predicted = [tuple(int(v) for v in row) for row in entry if isinstance(row, list) and len(row) == 3]
    judged = judge(predicted, truth)
    labelled = sorted({int(a) for a in np.asarray(truth).reshape(-1, 3)[:, 0]})
    anchors = {int(r): region_anchor(regions == r) for r in np.unique(regions) if r > 0}
    height = regions.shape[0]
    fig, axes = figure(2, regions.shape)
    # the region outlines in half-transparent white over the dimmed image
    background = paint(dim(view.rgb), boundaries(regions), "#ffffff", alpha=0.5)
    seen = {a for a, *_ in predicted}
    for ax, criterion, index in ((axes[0], "type-agnostic", 3), (axes[1], "type-aware", 4)):
        ax.imshow(background)
        correct = 0
        for row in judged:
            a, b, t, ok = row[0], row[1], row[2], row[index]
            if a not in anchors:
                continue
            colour = NOT_SCORED if ok is None else (CORRECT if ok else WRONG)
            correct += bool(ok)
            start = anchors[a]
            if b == 0:
                ax.text(*start, "F", color=colour, fontsize=9, fontweight="bold", ha="center", va="center")
                continue
            end = (start[0], height - 2.0) if b == -1 else anchors.get(b)
            if end is None:
                continue
            ax.annotate("", xy=end, xytext=start,
                        arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 1.8,
                                    "linestyle": "dashed" if t == 2 else "solid",
                                    "shrinkA": 3, "shrinkB": 3, "mutation_scale": 11})
            if b == -1:
                ax.plot(*end, marker="+", color=colour, markersize=9, mew=2)
        for a in labelled:
            if a not in seen and a in anchors:
                ax.text(*anchors[a], "?", color=WRONG, fontsize=10, fontweight="bold", ha="center", va="center")
        ax.set_title(f"{criterion}: {correct}/{len(labelled)} regions correct", fontsize=9)
    from matplotlib.lines import Line2D

    handles = [Line2D([0], [0], color=CORRECT, lw=2, label="correct"),
               Line2D([0], [0], color=WRONG, lw=2, label="wrong (? = no prediction)"),
               Line2D([0], [0], color=NOT_SCORED, lw=2, label="region without support label"),
               Line2D([0], [0], color="black", lw=1.5, label="from below"),
               Line2D([0], [0], color="black", lw=1.5, linestyle="dashed", label="from behind"),
               Line2D([0], [0], color="black", marker="+", lw=0, markersize=8, label="hidden floor; F = floor")]
    legend_below(fig, handles, ncol=3)
    fig.suptitle(f"{view.result.method}: predicted support, {view.frame_id}", fontsize=10)
    return fig


register(Drawer(
    name="support-arrows", tasks=("support",), draw=draw_support,
    caption="Predicted support relations: green = correct, red = wrong, left type-agnostic, right "
            "type-aware (solid arrow from below, dashed from behind, + hidden floor, F floor)."))
