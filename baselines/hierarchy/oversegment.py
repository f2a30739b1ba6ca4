"""Initial oversegmentation (thesis section 5.2.1): watershed on the boundary map, split by planes.

1. Seeds: the image is cut into ``regions`` equal cells; each cell's seed is its pixel of lowest
   (Gaussian-smoothed) boundary probability, so seeds sit inside regions, not on edges.
2. Watershed (scikit-image) of the boundary probability from those seeds: region borders follow
   the boundary ridges.
3. Plane consistency: every watershed region is split by the RANSAC plane map of the geometry
   pass (pixels of different planes, or plane and no plane, never share a region), which "avoids
   regions that span wall boundaries with faint intensity edges". Pieces are 4-connected.
4. Pieces smaller than ``min_size`` pixels join the neighbour with the weakest mean boundary
   between them.

At 640x480 the defaults give about 1,500-2,000 regions (the thesis: "around 2000" in section
5.2.1, "roughly 1500" in Figure 5.1's caption).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from nyud.baselines.hierarchy.adjacency import region_adjacency, relabel_sequential


@dataclass(frozen=True)
class OversegmentConfig:
    """Seeds per 640x480 frame (scaled with the image area) and the smallest region kept."""

    regions: int = 1500
    min_size: int = 20
    smooth_sigma: float = 1.0
    #: split regions by the geometry pass's plane map
    split_by_planes: bool = True


def seed_markers(prob: np.ndarray, regions: int, *, sigma: float = 1.0) -> np.ndarray:
    """Marker image (1..K) with one seed per grid cell at the cell's least-boundary pixel."""
    h, w = prob.shape
    smooth = cv2.GaussianBlur(prob.astype(np.float32), (0, 0), sigma) if sigma > 0 else prob.astype(np.float32)
    step = max(2, int(round(np.sqrt(h * w / max(regions, 1)))))
    ny, nx = -(-h // step), -(-w // step)
    pad = np.full((ny * step, nx * step), np.inf, np.float32)
    pad[:h, :w] = smooth
    cells = pad.reshape(ny, step, nx, step).transpose(0, 2, 1, 3).reshape(ny, nx, step * step)
    arg = cells.argmin(axis=2)
    r = (np.arange(ny)[:, None] * step + arg // step).ravel()
    c = (np.arange(nx)[None, :] * step + arg % step).ravel()
    ok = (r < h) & (c < w)
    markers = np.zeros((h, w), np.int32)
    markers[r[ok], c[ok]] = np.arange(1, int(ok.sum()) + 1)
    return markers


def oversegment(prob: np.ndarray, plane_map: np.ndarray | None = None,
                config: OversegmentConfig | None = None) -> np.ndarray:
    """``(H, W)`` int64 labels ``0..R-1`` of the initial regions (module docstring).

    ``prob``: ``(H, W)`` boundary probability; ``plane_map``: ``(H, W)`` plane index per pixel
    (-1 none), e.g. :attr:`nyud.baselines.geometry.SceneGeometry.plane_map`.
    """
    from skimage.segmentation import watershed

    cfg = config or OversegmentConfig()
    prob = np.asarray(prob, np.float32)
    h, w = prob.shape
    seeds = int(round(cfg.regions * h * w / (640 * 480)))
    markers = seed_markers(prob, max(seeds, 1), sigma=cfg.smooth_sigma)
    labels = watershed(prob, markers, connectivity=1).astype(np.int64)
    if cfg.split_by_planes and plane_map is not None:
        combined = labels * (int(np.max(plane_map)) + 2) + (np.asarray(plane_map, np.int64) + 1)
        combined, _ = relabel_sequential(combined)
        labels = _connected_pieces(combined)
    labels, _ = relabel_sequential(labels)
    return absorb_small(labels, prob, cfg.min_size)


def _connected_pieces(labels: np.ndarray) -> np.ndarray:
    """Split every label into its 4-connected pieces (one new label per piece)."""
    from skimage.measure import label

    return label(labels + 1, background=0, connectivity=1).astype(np.int64) - 1


def absorb_small(labels: np.ndarray, prob: np.ndarray, min_size: int) -> np.ndarray:
    """Regions below ``min_size`` pixels join their neighbour of weakest mean boundary (one pass)."""
    labels, n = relabel_sequential(labels)
    if min_size <= 1 or n <= 1:
        return labels
    size = np.bincount(labels.ravel(), minlength=n)
    small = size < min_size
    if not small.any():
        return labels
    adj = region_adjacency(labels, n)
    strength = adj.boundary_mean(prob)
    target = np.arange(n)
    # a small region goes to its neighbour of weakest boundary, a large neighbour if it has one
    # (small ones cost +10); ties go to the first edge, as a loop over the edges would
    x = np.asarray(adj.edges, np.int64).reshape(-1)           # a0, b0, a1, b1, ...
    y = np.asarray(adj.edges, np.int64)[:, ::-1].reshape(-1)  # b0, a0, b1, a1, ...
    key = np.repeat(np.asarray(strength, np.float64), 2) + np.where(small[y], 10.0, 0.0)
    take = small[x] & (key < np.inf)
    x, y, key = x[take], y[take], key[take]
    order = np.lexsort((np.arange(x.size), key, x))
    first = order[np.r_[True, x[order][1:] != x[order][:-1]]] if order.size else order
    target[x[first]] = y[first]
    # resolve chains (small -> small -> large)
    for _ in range(8):
        nxt = target[target]
        if np.array_equal(nxt, target):
            break
        target = np.where(small[target], nxt, target)
    out, _ = relabel_sequential(target[labels])
    return out
