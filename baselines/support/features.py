"""Region features (thesis Table 7.2) and pairwise support features (Table 7.1).

:func:`frame_features` computes, once per frame and region map, everything the support
methods need; it is what the feature cache stores. The SIFT part of Table 7.2 (A1) is kept as
raw descriptors per region and pooled after a dictionary is learned
(:mod:`nyud.baselines.features.sift`).

The region (structure-class) features of Table 7.2 live in the shared room
:mod:`nyud.baselines.features.regions` (chapter 5 uses them too); this module adds the
pairwise support features.

Pairwise features of "region ``i`` supported by candidate ``j``" (19 dims, Table 7.1 without
the two 128-d region blocks, which :func:`support_design` appends):

====  ====  ============================================================================
G1    2     minimum vertical and horizontal distances between the two regions' 3D boxes
            (0 where they overlap; the horizontal one is ``V(i, j)`` of eq. 7.6)
G2    1     distance between the 3D centroids
G3    2     ``H_i^b`` and ``H_j^t`` (so ``H_i^b - H_j^t`` of eq. 7.6 is linear in the features)
G4    1     fraction of ``j``'s depths farther from the viewer than ``i``'s median depth
G5    1     fraction of ``i``'s floor-plane points inside the convex hull of ``j``'s footprint
G6    1     the same for the hull of ``j``'s horizontal points
H1    2     log(1 + #horizontal pixels of j) and their fraction of j
H2    2     the same for ``i``
H3    2     log(1 + #vertical pixels of i) and their fraction of i
H4    1     chi-squared distance between the two regions' 6-bin normal histograms
E1    1     log(#pixels i / #pixels j)
E2    1     number of image-plane neighbours of ``i``
E3    1     whether ``i`` and ``j`` are image-plane neighbours
E4    1     whether ``j`` is the hidden region
====  ====  ============================================================================

Entries that need depth (G1-G6; the hidden column's G1-G3) are NaN where either region has
no valid depth: unknown, not zero.

The hidden region (thesis 7.2.3: "we hallucinate hidden region features that would be
extracted from a floor region not visible in the image plane") is a horizontal floor at height 0
under everything: ``H^t = 0``, ``V = 0``, containment 1, all-up normals; its 128 region features
are the mean features of the training set's ground regions (set by :func:`support_design`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from nyud.baselines.features.regions import (  # noqa: F401  (N_STRUCTURE, normal_* re-exported)
    N_STRUCTURE,
    normal_bins,
    normal_pyramid,
    room_normal_bins,
    structure_features,
)
from nyud.baselines.features.sift import region_descriptors, rgbd_grid_descriptors
from nyud.baselines.geometry.regions3d import box_gaps, fractions_inside
from nyud.baselines.geometry.scene import SceneGeometry

N_PAIR = 19


@dataclass
class FrameFeatures:
    """Everything the support baselines use from one frame with a fixed region map.

    Per-region arrays have length ``R`` (index ``r - 1`` for region ``r``); ``pair[i, j]`` is the
    feature of "region i+1 supported by region j+1", ``pair[i, R]`` by the hidden region.
    """

    n_regions: int
    structure: np.ndarray
    sift_owner: np.ndarray
    sift_desc: np.ndarray
    pair: np.ndarray
    n_pixels: np.ndarray
    has_depth: np.ndarray
    bottom: np.ndarray
    top: np.ndarray
    box_min: np.ndarray
    box_max: np.ndarray
    horizontal_gap: np.ndarray
    adjacency: np.ndarray
    below: np.ndarray
    surrounded_by: np.ndarray
    #: the feature-cache key of this frame (identifies frame content, regions and config)
    key: str = ""


def adjacency_matrix(regions: np.ndarray, n: int, reach: int = 3) -> np.ndarray:
    """``(R, R)`` image-plane neighbours: regions within ``reach`` pixels horizontally or vertically."""
    adj = np.zeros((n + 1, n + 1), bool)
    for d in range(1, reach + 1):
        for a, b in ((regions[:, :-d], regions[:, d:]), (regions[:-d, :], regions[d:, :])):
            pair = (a != b) & (a > 0) & (b > 0)
            adj[a[pair], b[pair]] = True
    adj = adj | adj.T
    return adj[1:, 1:]


def below_regions(regions: np.ndarray, n: int) -> np.ndarray:
    """For each region, the region directly beneath it in the image plane (0 = none).

    For every pixel, the first labelled pixel below it in its column (unlabelled gaps skipped)
    is found in one upward sweep; a region's bottom-boundary pixels vote for the region that
    comes next below them, and the majority wins.
    """
    h, w = regions.shape
    # the nearest labelled row strictly below each pixel: a reversed running minimum of the
    # labelled rows' indices (h = none), shifted by one row
    rows = np.where(regions > 0, np.arange(h)[:, None], h)
    nearest = np.minimum.accumulate(rows[::-1], axis=0)[::-1]
    below_row = np.vstack([nearest[1:], np.full((1, w), h)])
    padded = np.vstack([regions, np.zeros((1, w), regions.dtype)])
    next_below = padded[below_row, np.arange(w)[None, :]]
    boundary = (regions > 0) & (next_below != regions) & (next_below > 0)
    votes = np.zeros((n + 1, n + 1), np.int64)
    np.add.at(votes, (regions[boundary], next_below[boundary]), 1)
    votes[np.arange(n + 1), np.arange(n + 1)] = 0
    best = votes.argmax(axis=1)
    best[votes.max(axis=1) == 0] = 0
    return best[1:]


def surrounding_regions(regions: np.ndarray, index: list[np.ndarray], n_pixels: np.ndarray, *,
                        ring: int = 3, fraction: float = 0.9) -> np.ndarray:
    """For each region, the larger region that completely surrounds it in the image (0 = none).

    "Completely surrounded" (Table 7.3, image-plane rules): at least ``fraction`` of the labelled
    pixels of a ``ring``-pixel band around the region belong to one other, larger region, and
    the band is taken inside the image (a picture cut by the image border can still be
    surrounded by its wall).
    """
    h, w = regions.shape
    out = np.zeros(len(index), np.int64)
    kernel = np.ones((2 * ring + 1, 2 * ring + 1), np.uint8)
    for r, idx in enumerate(index, start=1):
        if idx.size == 0:
            continue
        rows, cols = np.divmod(idx, w)
        r0, r1, c0, c1 = rows.min(), rows.max(), cols.min(), cols.max()
        a0, a1 = max(r0 - ring, 0), min(r1 + ring + 1, h)
        b0, b1 = max(c0 - ring, 0), min(c1 + ring + 1, w)
        crop = regions[a0:a1, b0:b1]
        mask = (crop == r).astype(np.uint8)
        band = (cv2.dilate(mask, kernel) > 0) & (mask == 0)
        around = crop[band]
        around = around[around > 0]
        if around.size == 0:
            continue
        counts = np.bincount(around)
        j = int(counts.argmax())
        if counts[j] >= fraction * around.size and n_pixels[j - 1] > n_pixels[r - 1]:
            out[r - 1] = j
    return out


def chi2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Chi-squared distance ``0.5 sum (a - b)^2 / (a + b)`` along the last axis."""
    s = a + b
    with np.errstate(invalid="ignore", divide="ignore"):
        term = np.where(s > 0, (a - b) ** 2 / s, 0.0)
    return 0.5 * term.sum(axis=-1)


def frame_features(rgb: np.ndarray, regions: np.ndarray, scene: SceneGeometry, *,
                   sift_step: int = 8, sift_size: float = 16, sift_descriptor: str = "opencv",
                   sift_margin: int = 15, sift_patch: float = 40, sift_depth: bool = True,
                   normal_histogram: str = "axis") -> FrameFeatures:
    """Compute the :class:`FrameFeatures` of one frame and region map (1..R, 0 = none).

    ``sift_descriptor="reference"``: the ECCV'12 code's grid (``sift_margin``, ``sift_step``) and
    convolution SIFT (``sift_patch``) of the grey image and, with ``sift_depth``, of the scaled
    depth (:func:`~nyud.baselines.features.sift.rgbd_grid_descriptors`); ``"opencv"``: OpenCV
    SIFT of the grey image on the ``sift_step`` grid, keypoint size ``sift_size``.
    ``normal_histogram`` is Table 7.2 A4's form (:func:`structure_features`).
    """
    n = int(regions.max()) if regions.size else 0
    geos, index = scene.regions(regions)
    bins_flat = room_normal_bins(scene)
    structure = structure_features(rgb, regions, scene, geometry=(geos, index), bins_flat=bins_flat,
                                   normal_histogram=normal_histogram)
    if sift_descriptor == "reference":
        owner, desc = rgbd_grid_descriptors(rgb, scene.depth if sift_depth else None, regions, margin=sift_margin,
                                            stride=sift_step, patch=sift_patch)
    elif sift_descriptor == "opencv":
        owner, desc = region_descriptors(rgb, regions, step=sift_step, size=sift_size)
    else:
        raise ValueError(f"sift_descriptor must be 'reference' or 'opencv', not {sift_descriptor!r}")

    n_pixels = np.array([g.n_pixels for g in geos], dtype=np.float64)
    n_valid = np.array([g.n_valid for g in geos], dtype=np.float64)
    has_depth = n_valid > 0
    box_min = np.array([g.box_min for g in geos]).reshape(n, 3)
    box_max = np.array([g.box_max for g in geos]).reshape(n, 3)
    centroid = np.array([g.centroid for g in geos]).reshape(n, 3)
    bottom, top = box_min[:, 2], box_max[:, 2]
    vgap, hgap = box_gaps(np.nan_to_num(box_min), np.nan_to_num(box_max))
    vgap[~has_depth, :] = 0.0
    vgap[:, ~has_depth] = 0.0
    hgap[~has_depth, :] = 0.0
    hgap[:, ~has_depth] = 0.0
    n_h = np.array([g.n_horizontal for g in geos], dtype=np.float64)
    n_v = np.array([g.n_vertical for g in geos], dtype=np.float64)
    frac_h = n_h / np.maximum(n_valid, 1)
    frac_v = n_v / np.maximum(n_valid, 1)
    hist6 = np.zeros((n, 6))
    for r, idx in enumerate(index):
        b = bins_flat[idx]
        b = b[b >= 0]
        if b.size:
            hist6[r] = np.bincount(b, minlength=6) / b.size
    adjacency = adjacency_matrix(regions, n)
    n_neigh = adjacency.sum(axis=1).astype(np.float64)
    median_depth = np.array([g.median_depth for g in geos])

    pair = np.zeros((n, n + 1, N_PAIR), np.float32)
    bot = np.nan_to_num(bottom)
    tp = np.nan_to_num(top)
    pair[:, :n, 0] = vgap
    pair[:, :n, 1] = hgap
    cen = np.nan_to_num(centroid)
    pair[:, :n, 2] = np.linalg.norm(cen[:, None, :] - cen[None, :, :], axis=-1)
    pair[:, :n, 3] = bot[:, None]
    pair[:, :n, 4] = tp[None, :]
    medians = np.nan_to_num(median_depth, nan=np.inf)
    for j, g in enumerate(geos):
        if g.depths.size:
            farther = 1.0 - np.searchsorted(g.depths, medians, side="right") / g.depths.size
            pair[:, j, 5] = farther
    if n:
        samples = [g.sample_xy for g in geos]
        pair[:, :n, 6] = fractions_inside(samples, [g.footprint for g in geos])
        pair[:, :n, 7] = fractions_inside(samples, [g.horizontal_footprint for g in geos])
    pair[:, :n, 8] = np.log1p(n_h)[None, :]
    pair[:, :n, 9] = frac_h[None, :]
    pair[:, :, 10] = np.log1p(n_h)[:, None]
    pair[:, :, 11] = frac_h[:, None]
    pair[:, :, 12] = np.log1p(n_v)[:, None]
    pair[:, :, 13] = frac_v[:, None]
    pair[:, :n, 14] = chi2(hist6[:, None, :], hist6[None, :, :])
    pair[:, :n, 15] = np.log(np.maximum(n_pixels, 1)[:, None] / np.maximum(n_pixels, 1)[None, :])
    pair[:, :, 16] = n_neigh[:, None]
    pair[:, :n, 17] = adjacency
    # the hallucinated hidden floor (column n): height 0, under and around everything
    pair[:, n, 0] = np.maximum(bot, 0.0)
    pair[:, n, 1] = 0.0
    pair[:, n, 2] = np.abs(cen[:, 2])
    pair[:, n, 3] = bot
    pair[:, n, 4] = 0.0
    pair[:, n, 5] = 1.0
    pair[:, n, 6] = 1.0
    pair[:, n, 7] = 1.0
    pair[:, n, 8] = 0.0
    pair[:, n, 9] = 1.0
    up = np.zeros(6)
    up[4] = 1.0
    pair[:, n, 14] = chi2(hist6, up[None, :])
    pair[:, n, 15] = 0.0
    pair[:, n, 17] = 0.0
    pair[:, n, 18] = 1.0
    # a region without depth has unknown geometry (NaN, for the classifiers to impute), not 0:
    # zeros would read as "touching, at floor height" and make it a free supporter
    lost = ~has_depth
    pair[lost, :, 0:8] = np.nan
    pair[:, :n][:, lost, 0:8] = np.nan
    pair[lost, n, 6:8] = 1.0            # the hidden floor contains everything, depth or not
    for i in range(n):
        pair[i, i, :] = 0.0
    surrounded = surrounding_regions(regions, index, n_pixels)
    return FrameFeatures(n_regions=n, structure=structure, sift_owner=owner, sift_desc=desc, pair=pair,
                         n_pixels=n_pixels, has_depth=has_depth, bottom=bottom, top=top, box_min=box_min,
                         box_max=box_max, horizontal_gap=hgap, adjacency=adjacency,
                         below=below_regions(regions, n), surrounded_by=surrounded)
