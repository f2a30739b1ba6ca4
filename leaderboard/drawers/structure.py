"""Structure-class maps with errors marked (thesis Fig. 7.4's colours).

Left: the ground-truth structure class of every region (the majority class of its pixels'
labels, as the scorer computes it). Right: the predicted class of every region, the regions
predicted wrongly hatched and outlined in red; a labelled region without a prediction is grey.
Ground pink, structure yellow, furniture purple, prop blue (thesis Fig. 7.4).
"""

from __future__ import annotations

import numpy as np

from nyud.leaderboard.drawers.common import WRONG, dim, figure, legend_below, paint, patches
from nyud.leaderboard.drawings import Drawer, FrameView, NoDrawing, register

#: thesis Fig. 7.4 colours, in the 1..4 numbering (ground, structure, furniture, prop)
CLASS_COLOURS = {1: "#f4a6c6", 2: "#f2d43d", 3: "#8e5fbf", 4: "#3d7fd9"}
CLASS_NAMES = {1: "ground", 2: "structure", 3: "furniture", 4: "prop"}
MISSING = "#9e9e9e"


def _regions_and_truth(view: FrameView):
    from nyud.metrics.structure import label_structure_table, region_structure_classes
    from nyud.regions import region_map

    annotation = view.annotation
    if annotation is None:
        raise NoDrawing(f"{view.frame_id} has no annotation")
    options = view.result.extra.get("options") or {}
    if view.regions_source == "segmentation":
        regions = view.prediction_png().astype(np.int64)
    else:
        regions, _ = region_map(annotation.labels, annotation.instances,
                                int(options.get("min_region_pixels", 0)))
    mapping = options.get("structure_mapping")  # a dict of name -> class, or the default's name
    lut = label_structure_table(annotation.names, mapping if isinstance(mapping, dict) else None)
    return regions, region_structure_classes(regions, annotation.labels, lut)


def class_image(background: np.ndarray, regions: np.ndarray, classes: dict[int, int]) -> np.ndarray:
    out = background
    for klass, colour in CLASS_COLOURS.items():
        mask = np.isin(regions, [r for r, c in classes.items() if c == klass])
        out = paint(out, mask, colour, alpha=0.75)
    unknown = np.isin(regions, [r for r, c in classes.items() if c not in CLASS_COLOURS]) & (regions > 0)
    return paint(out, unknown, MISSING, alpha=0.75)


def draw_structure(view: FrameView):
    regions, truth = _regions_and_truth(view)
    entry = view.prediction_json("structure.json")
    if not isinstance(entry, dict):
        raise NoDrawing(f"structure.json entry of {view.frame_id} is not an object")
    predicted = {int(k): int(v) for k, v in entry.items() if str(k).strip().lstrip("-").isdigit()
                 and isinstance(v, int)}
    scored = [r for r, c in truth.items() if c in CLASS_COLOURS]
    wrong = [r for r in scored if predicted.get(r) != truth[r]]
    background = dim(view.rgb)
    fig, axes = figure(2, regions.shape)
    axes[0].imshow(class_image(background, regions, truth))
    axes[0].set_title("ground truth", fontsize=9)
    shown = {r: predicted.get(r, 0) for r in truth}
    axes[1].imshow(class_image(background, regions, shown))
    error = np.isin(regions, wrong)
    if error.any():
        axes[1].contourf(error.astype(float), levels=[0.5, 1.5], colors="none", hatches=["////"])
        axes[1].contour(error.astype(float), levels=[0.5], colors=WRONG, linewidths=1.2)
    axes[1].set_title(f"prediction: {len(scored) - len(wrong)}/{len(scored)} regions correct", fontsize=9)
    items = [(CLASS_NAMES[k], c) for k, c in CLASS_COLOURS.items()]
    items += [("no class / no prediction", MISSING), ("wrong prediction", ("white", "////"))]
    legend_below(fig, patches(items), ncol=3)
    fig.suptitle(f"{view.result.method}: structure classes, {view.frame_id}", fontsize=10)
    return fig


register(Drawer(
    name="structure-classes", tasks=("structure",), draw=draw_structure,
    caption="Structure class of each region, truth (left) and prediction (right); wrongly "
            "predicted regions hatched and outlined in red. Ground pink, structure yellow, "
            "furniture purple, prop blue."))
