"""Per-image region numbering, as NYU's code derives it from labels and instances.

The NYU toolbox's ``get_instance_masks`` takes the unique ``(label, instance)`` pairs sorted by
label then instance, drops ``(0, 0)``, and makes region ``k`` (1-based) the pixels with the
k-th pair. The ECCV 2012 support code then drops regions under ``MIN_PIXELS_PER_REGION = 10``
pixels and renumbers the rest 1..R in ascending order (nyu-formats.md section 8).
"""

from __future__ import annotations

import numpy as np

from nyud.records import RegionKey

#: ECCV'12 ``consts.MIN_PIXELS_PER_REGION``
NYU_MIN_PIXELS_PER_REGION = 10


def _pair_codes(labels: np.ndarray, instances: np.ndarray) -> np.ndarray:
    # one integer per (label, instance) pair that sorts like the pair itself
    return labels.astype(np.int64) * 65536 + instances.astype(np.int64)


def region_keys(labels: np.ndarray, instances: np.ndarray, min_pixels: int = 0) -> list[RegionKey]:
    """The ``(label, instance)`` pairs present (excluding ``(0, 0)``), in NYU region order.

    Parameters
    ----------
    labels, instances
        ``(H, W)`` integer arrays.
    min_pixels
        Drop regions with fewer pixels (10 reproduces the ECCV'12 support code).
    """
    codes, counts = np.unique(_pair_codes(labels, instances), return_counts=True)
    keep = (codes != 0) & (counts >= min_pixels)
    return [RegionKey(int(c // 65536), int(c % 65536)) for c in codes[keep]]


def region_map(labels: np.ndarray, instances: np.ndarray,
               min_pixels: int = 0) -> tuple[np.ndarray, list[RegionKey]]:
    """Number the regions of an image 1..R in NYU order.

    Returns
    -------
    regions
        ``(H, W)`` int32 map, 0 where unlabelled or in a dropped region.
    keys
        ``keys[r - 1]`` is the ``(label, instance)`` identity of region ``r``.
    """
    codes = _pair_codes(labels, instances)
    unique, inverse, counts = np.unique(codes.ravel(), return_inverse=True, return_counts=True)
    keep = (unique != 0) & (counts >= min_pixels)
    new_ids = np.zeros(unique.size, dtype=np.int32)
    new_ids[keep] = np.arange(1, int(keep.sum()) + 1, dtype=np.int32)
    regions = new_ids[inverse].reshape(labels.shape)
    keys = [RegionKey(int(c // 65536), int(c % 65536)) for c in unique[keep]]
    return regions, keys
