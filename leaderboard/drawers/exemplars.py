"""Figures 6.2–6.4 of the thesis: exemplar-based instance segmentations beside the ground truth.

Panels, as in the thesis's columns: the RGB image, the ground-truth instance regions, and the
method's instance regions, where pixels that no region explains keep the image's grey-scale
(Figure 6.2: "part of the couch ... is unexplained by any region as indicated by the grayscale
hue"); region colours are arbitrary (a fixed palette cycled by region id). One drawer per figure:

- ``exemplar-stage1`` (Figure 6.2): ``instance-exemplar-subselection``, the stage-1 exemplars;
- ``exemplar-stage2`` (Figure 6.3): the Table 6.4 rows — the eq. 6.8 input exemplars
  (``-input``) and their pixel or superpixel assignment;
- ``exemplar-joint`` (Figure 6.4): the two-stage and joint models of Table 6.5.
"""

from __future__ import annotations

import numpy as np

from nyud.leaderboard.drawers.common import figure, legend_below, patches
from nyud.leaderboard.drawings import Drawer, FrameView, NoDrawing, register

PALETTE = ("#e41a1c", "#377eb8", "#4daf4a", "#984ea3", "#ff7f00", "#ffff33", "#a65628", "#f781bf",
           "#66c2a5", "#fc8d62", "#8da0cb", "#e78ac3", "#a6d854", "#ffd92f", "#e5c494", "#1b9e77")
UNEXPLAINED = "#808080"


def grey(rgb: np.ndarray) -> np.ndarray:
    """The image in grey-scale (3 channels)."""
    g = np.asarray(rgb, np.float64).mean(axis=2, keepdims=True)
    return np.repeat(g, 3, axis=2).astype(np.uint8)


def overlay(rgb: np.ndarray, regions: np.ndarray, alpha: float = 0.6) -> np.ndarray:
    """Regions painted over the image in palette colours; region 0 left in grey-scale."""
    from nyud.leaderboard.drawers.common import hex_rgb

    out = grey(rgb).astype(np.float64)
    regions = np.asarray(regions)
    # one pass over the pixels (a colour per region id from the cycled palette), not one mask
    # per region: a superpixel result has hundreds of regions
    palette = np.array([hex_rgb(colour) for colour in PALETTE], float)
    painted = regions > 0
    colours = palette[regions[painted].astype(np.int64) % len(PALETTE)]
    out[painted] = (1 - alpha) * out[painted] + alpha * colours
    return out.clip(0, 255).astype(np.uint8)


def _draw(view: FrameView, figure_name: str):
    from nyud.regions import region_map

    annotation = view.annotation
    if annotation is None:
        raise NoDrawing(f"{view.frame_id} has no annotation")
    truth, _ = region_map(annotation.labels, annotation.instances)
    predicted = view.prediction_png().astype(np.int64)
    fig, axes = figure(3, truth.shape)
    axes[0].imshow(view.rgb)
    axes[0].set_title("RGB image", fontsize=9)
    axes[1].imshow(overlay(view.rgb, truth))
    axes[1].set_title(f"ground truth: {int(truth.max())} regions", fontsize=9)
    axes[2].imshow(overlay(view.rgb, predicted))
    explained = float((predicted > 0).mean())
    axes[2].set_title(f"{view.result.method}: {len(np.unique(predicted[predicted > 0]))} regions, "
                      f"{100 * explained:.0f}% of pixels explained", fontsize=8)
    legend_below(fig, patches([("instance regions (arbitrary colours)", PALETTE[1]),
                               ("unexplained (grey-scale image)", UNEXPLAINED)]), ncol=2)
    fig.suptitle(f"{figure_name}-style: {view.result.method}, {view.frame_id}", fontsize=10)
    return fig


def _is(prefixes):
    return lambda result: any(result.method == p or result.method.startswith(p + "-") for p in prefixes)


register(Drawer(
    name="exemplar-stage1", tasks=("instance",), draw=lambda v: _draw(v, "Figure 6.2"),
    applies=lambda r: r.method == "instance-exemplar-subselection",
    caption="Thesis Figure 6.2: RGB image, ground truth, the stage-1 exemplars (subselection); pixels no "
            "exemplar explains stay grey."))
register(Drawer(
    name="exemplar-stage2", tasks=("instance",), draw=lambda v: _draw(v, "Figure 6.3"),
    applies=_is(("instance-exemplar-pixels", "instance-exemplar-superpixels")),
    caption="Thesis Figure 6.3: RGB image, ground truth, and either the stage-2 inputs (the eq. 6.8 exemplars of "
            "the ground-truth regions, the '-input' methods) or their stage-2 assignment; unexplained pixels grey."))
register(Drawer(
    name="exemplar-joint", tasks=("instance",), draw=lambda v: _draw(v, "Figure 6.4"),
    applies=lambda r: r.method in ("instance-exemplar-two-stage", "instance-exemplar-joint-ua",
                                   "instance-exemplar-joint-uap"),
    caption="Thesis Figure 6.4: RGB image, ground truth and the two-stage or joint exemplar model's instances; "
            "unexplained pixels grey."))
