"""Figure 5.5: ground-truth instances, predicted instances and the semantic by-product.

Panels: the ground-truth instance regions (``region_map`` of the annotation, one colour per
region), the predicted instance regions (the submission's PNG), and, when the submission carries
a class per region (``classes.json``, e.g. inst20 for the global tree-cut methods), the implied
semantic labels in one colour per class. Instance colours are arbitrary (a fixed palette cycled
by region id); the class colours are explained in the legend.
"""

from __future__ import annotations

import numpy as np

from nyud.leaderboard.drawers.common import (
    dim,
    figure,
    hex_rgb,
    legend_below,
    paint,
    paint_pixels,
    patches,
)
from nyud.leaderboard.drawings import Drawer, FrameView, NoDrawing, register

PALETTE = ("#e41a1c", "#377eb8", "#4daf4a", "#984ea3", "#ff7f00", "#ffff33", "#a65628", "#f781bf",
           "#66c2a5", "#fc8d62", "#8da0cb", "#e78ac3", "#a6d854", "#ffd92f", "#e5c494", "#b3b3b3")


def instance_image(background: np.ndarray, regions: np.ndarray) -> np.ndarray:
    """Each region > 0 blended (alpha 0.7) towards its palette colour, ``PALETTE[id % 16]``.

    The regions are disjoint, so this is one blend of the labelled pixels with a colour
    look-up (the same pixels as painting region by region, in one pass over the image).
    """
    colours = np.array([hex_rgb(c) for c in PALETTE], dtype=np.float64)
    index = np.flatnonzero(regions > 0)
    ids = regions.reshape(-1)[index].astype(np.int64) % len(PALETTE)
    return paint_pixels(background, index, colours[ids], 0.7)


def draw_instances(view: FrameView):
    from nyud.regions import region_map

    annotation = view.annotation
    if annotation is None:
        raise NoDrawing(f"{view.frame_id} has no annotation")
    truth, _ = region_map(annotation.labels, annotation.instances)
    predicted = view.prediction_png().astype(np.int64)
    try:
        classes = {int(k): int(v) for k, v in view.prediction_json("classes.json").items()}
    except NoDrawing:
        classes = None
    background = dim(view.rgb)
    fig, axes = figure(3 if classes is not None else 2, truth.shape)
    axes[0].imshow(instance_image(background, truth))
    axes[0].set_title(f"ground truth: {int(truth.max())} regions", fontsize=9)
    axes[1].imshow(instance_image(background, predicted))
    axes[1].set_title(f"prediction: {len(np.unique(predicted[predicted > 0]))} regions", fontsize=9)
    items = [("instance regions (arbitrary colours)", PALETTE[1])]
    if classes is not None:
        names = _class_names(view)
        used = sorted(set(classes.values()))
        semantic = background
        for k, c in enumerate(used):
            mask = np.isin(predicted, [r for r, v in classes.items() if v == c])
            semantic = paint(semantic, mask, PALETTE[k % len(PALETTE)], alpha=0.75)
            items.append((names.get(c, f"class {c}"), PALETTE[k % len(PALETTE)]))
        axes[2].imshow(semantic)
        axes[2].set_title("semantic labels (by-product)", fontsize=9)
    legend_below(fig, patches(items), ncol=4)
    fig.suptitle(f"{view.result.method}: instances, {view.frame_id}", fontsize=10)
    return fig


def _class_names(view: FrameView) -> dict[int, str]:
    names = view.result.extra.get("class_names")
    if isinstance(names, list):
        return {i + 1: str(n) for i, n in enumerate(names)}
    try:
        from nyud.annotations.vocab import class_names

        return {i + 1: n for i, n in enumerate(class_names("inst20"))}
    except Exception:  # noqa: BLE001 - names are only a legend nicety
        return {}


register(Drawer(
    name="instance-regions-classes", tasks=("instance",), draw=draw_instances,
    caption="Thesis Figure 5.5: ground-truth instances (left), predicted instances (middle) and, "
            "for methods that give each region a class, the semantic labels they imply (right)."))
