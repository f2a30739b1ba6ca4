"""Each ground-truth region's best overlap: what the coverage score of one frame is made of.

Coverage (thesis section 5.6, eq. 5.13) credits each ground-truth region ``r_g`` with its best
overlap ``max_s Overlap(r_g, r_s)`` (IoU) with any predicted region; the weighted coverage of a
frame is ``Σ_g |r_g| max_s O / Σ_g |r_g|``. This drawing paints every ground-truth region in the
colour of that best overlap (red 0 % → yellow 50 % → green 100 %) and prints it on the larger
regions, beside the predicted regions with the ground-truth boundaries over them. The numbers
are computed by :func:`nyud.metrics.coverage.coverage_from_histogram` on the ground-truth
regions and void conventions the result was scored with (its recorded options), so the title's
frame coverage is the result's per-image value.
"""

from __future__ import annotations

import numpy as np

from nyud.leaderboard.drawers.common import (
    boundaries,
    dim,
    figure,
    legend_below,
    paint_pixels,
    patches,
)
from nyud.leaderboard.drawers.instance_classes import instance_image
from nyud.leaderboard.drawings import Drawer, FrameView, NoDrawing, register

LEGEND_STOPS = (0.0, 0.25, 0.5, 0.75, 1.0)
#: regions under this share of the labelled pixels get a colour but no printed number
LABEL_MIN_SHARE = 0.004


def _colour(overlap: float) -> tuple[float, float, float]:
    """RGB 0..1 of an overlap in [0, 1] (matplotlib's RdYlGn, colour-blind friendlier than a
    plain red/green ramp for the middle values)."""
    from matplotlib import colormaps

    return tuple(colormaps["RdYlGn"](float(overlap))[:3])


def _target(annotation, options) -> np.ndarray:
    """The ground-truth region image the instance scorer uses (``metrics.tasks.instance``)."""
    from nyud.metrics.coverage import gt_region_ids
    from nyud.regions import region_map

    if options.region_min_pixels:
        return region_map(annotation.labels, annotation.instances, options.region_min_pixels)[0]
    return gt_region_ids(annotation.labels, annotation.instances)


def frame_coverage(annotation, prediction: np.ndarray, options):
    """``(target, CoverageResult)`` of one frame, as the scorer computes it."""
    from nyud.metrics.coverage import CoverageSettings, coverage_from_histogram
    from nyud.metrics.overlap import joint_histogram

    target = _target(annotation, options)
    settings = CoverageSettings.of(options.coverage_convention)
    return target, coverage_from_histogram(joint_histogram(target, prediction), settings)


def overlap_image(background: np.ndarray, target: np.ndarray, gt_ids: np.ndarray,
                  best: np.ndarray, alpha: float = 0.75) -> np.ndarray:
    """``background`` with each ground-truth region blended towards its best-overlap colour."""
    colours = np.array([_colour(b) for b in best], dtype=np.float64).reshape(-1, 3) * 255.0
    flat = target.reshape(-1)
    index = np.flatnonzero(np.isin(flat, gt_ids))
    which = np.searchsorted(gt_ids, flat[index])  # gt_ids are sorted (histogram order)
    return paint_pixels(background, index, colours[which], alpha)


def draw_best_overlap(view: FrameView):
    from nyud.annotations.drawing import region_anchor
    annotation = view.required_annotation()
    options = view.score_options()
    predicted = view.prediction_png().astype(np.int64)
    target, cov = frame_coverage(annotation, predicted, options)
    if cov.num_regions == 0:
        raise NoDrawing(f"{view.frame_id} has no ground-truth region")
    background = dim(view.rgb)
    fig, axes = figure(2, target.shape)
    left = instance_image(background, predicted)
    left[boundaries(target)] = 255
    axes[0].imshow(left)
    axes[0].set_title(f"prediction: {len(np.unique(predicted[predicted > 0]))} regions\n"
                      "(white: ground-truth boundaries)", fontsize=9)
    axes[1].imshow(overlap_image(background, target, cov.gt_ids, cov.best_overlap))
    total = max(int(cov.gt_sizes.sum()), 1)
    for gid, size, best in zip(cov.gt_ids.tolist(), cov.gt_sizes.tolist(), cov.best_overlap.tolist()):
        if size / total >= LABEL_MIN_SHARE:
            x, y = region_anchor(target == gid)
            axes[1].text(x, y, f"{100 * best:.0f}", fontsize=6.5, ha="center", va="center",
                         color="black", bbox={"boxstyle": "round,pad=0.15", "fc": "white",
                                              "ec": "none", "alpha": 0.7})
    # two short lines each: a long title would be cut at the figure's edge
    axes[1].set_title(f"weighted coverage {100 * cov.weighted:.1f} %, unweighted "
                      f"{100 * cov.unweighted:.1f} %\n({cov.num_regions} ground-truth regions)", fontsize=9)
    from matplotlib.colors import to_hex

    items = [(f"best overlap {100 * s:.0f} %", to_hex(_colour(s))) for s in LEGEND_STOPS]
    items.append(("predicted regions (arbitrary colours)", "#377eb8"))
    legend_below(fig, patches(items), ncol=3)
    fig.suptitle(f"{view.result.method}: each ground-truth region's best overlap (IoU)\n"
                 f"{view.frame_id}", fontsize=10)
    return fig


register(Drawer(
    name="instance-best-overlap", tasks=("instance",), draw=draw_best_overlap,
    caption="Coverage, region by region (thesis section 5.6): the predicted regions with the "
            "ground-truth boundaries (left), and each ground-truth region coloured and numbered "
            "(in per cent, on the larger regions) by its best overlap with any predicted region "
            "(right); the frame's weighted coverage weights these by region size."))
