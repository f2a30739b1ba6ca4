"""Thesis Figure 4.6: a semantic method's label map beside the ground truth, errors marked.

Panels: the ground truth mapped to the result's declared class set (``class_set``; names without
a class in the set are not scored and stay uncoloured), the predicted labels, and the errors
(red: wrong, green: right, grey: not scored). One fixed colour per class of the set, named in the
legend (only the classes that appear are listed).
"""

from __future__ import annotations

import numpy as np

from nyud.leaderboard.drawers.common import (
    CORRECT,
    NOT_SCORED,
    WRONG,
    dim,
    figure,
    legend_below,
    paint,
    patches,
)
from nyud.leaderboard.drawings import Drawer, FrameView, NoDrawing, register

PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
           "#bcbd22", "#17becf", "#aec7e8", "#ffbb78", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94")


def class_colour(k: int) -> str:
    return PALETTE[(int(k) - 1) % len(PALETTE)]


def label_image(background: np.ndarray, labels: np.ndarray) -> np.ndarray:
    out = background
    for k in np.unique(labels):
        if k > 0:
            out = paint(out, labels == k, class_colour(k), alpha=0.75)
    return out


def truth_in_class_set(view: FrameView) -> tuple[np.ndarray, tuple[str, ...]]:
    from nyud.metrics.classsets import resolve_class_set

    annotation = view.annotation
    if annotation is None:
        raise NoDrawing(f"{view.frame_id} has no annotation")
    name = view.result.extra.get("class_set") or (view.result.config or {}).get("classes")
    if not name:
        raise NoDrawing(f"the result of {view.result.method} names no class set")
    class_set = resolve_class_set(str(name), annotation.names)
    return class_set.map(annotation.labels), class_set.names


def draw_semantic(view: FrameView):
    truth, names = truth_in_class_set(view)
    predicted = view.prediction_png().astype(np.int64)
    background = dim(view.rgb)
    fig, axes = figure(3, truth.shape)
    axes[0].imshow(label_image(background, truth))
    axes[0].set_title("ground truth", fontsize=9)
    axes[1].imshow(label_image(background, predicted))
    axes[1].set_title("prediction", fontsize=9)
    scored = truth > 0
    right = scored & (predicted == truth)
    errors = paint(paint(paint(background, scored & ~right, WRONG, 0.8), right, CORRECT, 0.6), ~scored, NOT_SCORED, 0.5)
    axes[2].imshow(errors)
    axes[2].set_title(f"{100 * right.sum() / max(scored.sum(), 1):.1f}% of scored pixels right", fontsize=9)
    present = sorted(set(np.unique(truth[truth > 0]).tolist()) | set(np.unique(predicted[predicted > 0]).tolist()))
    items = [(names[k - 1] if 0 < k <= len(names) else f"label {k}", class_colour(k)) for k in present]
    items += [("right", CORRECT), ("wrong", WRONG), ("not scored", NOT_SCORED)]
    legend_below(fig, patches(items), ncol=6)
    fig.suptitle(f"{view.result.method}: semantic labels, {view.frame_id}", fontsize=10)
    return fig


register(Drawer(
    name="semantic-labels", tasks=("semantic",), draw=draw_semantic,
    caption="Thesis Figure 4.6: ground truth in the declared class set (left), predicted labels "
            "(middle), and right (green) / wrong (red) / not scored (grey) pixels (right)."))
