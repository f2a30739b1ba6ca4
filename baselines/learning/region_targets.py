"""Ground-truth instance regions and their semantic class, the training targets of the
region-selecting models of chapters 5 and 6 (moved here from chapter 5's global tree cut so
that chapter 6 uses the same rule without importing chapter 5).

A ground-truth region is a connected instance of :func:`nyud.regions.region_map`; its class is
the majority class of its pixels after mapping the dataset's names to ``class_set`` (``inst20``
for the instance chapters), pixels of unmapped names not voting. A region none of whose pixels
maps gets class 0 (no class), as does region 0 (unlabelled).
"""

from __future__ import annotations

import numpy as np

from nyud.annotations.vocab import class_names, map_labels
from nyud.regions import region_map


def majority_classes(regions: np.ndarray, classes: np.ndarray, num_classes: int) -> np.ndarray:
    """``(G + 1,)`` the most frequent class ``1..num_classes`` of each region id ``0..G``.

    ``regions`` and ``classes`` are same-shape integer maps; class 0 never votes; ties go to the
    smaller class; region 0 and regions with no voting pixel get 0.
    """
    regions = np.asarray(regions, dtype=np.int64)
    classes = np.asarray(classes, dtype=np.int64)
    g = int(regions.max()) if regions.size else 0
    counts = np.zeros((g + 1, num_classes + 1), np.int64)
    np.add.at(counts, (regions.ravel(), classes.ravel()), 1)
    counts[:, 0] = 0
    out = counts.argmax(axis=1)
    out[counts.max(axis=1) == 0] = 0
    out[0] = 0
    return out


def region_classes(labels: np.ndarray, instances: np.ndarray, names, *,
                   class_set: str = "inst20") -> tuple[np.ndarray, np.ndarray]:
    """``(regions (H, W) int64, classes (G + 1,))``: ground-truth regions and each one's majority
    ``class_set`` class (module docstring)."""
    regions, _ = region_map(labels, instances)
    regions = regions.astype(np.int64)
    cls = map_labels(labels, list(names), to=class_set, unknown=0).astype(np.int64)
    return regions, majority_classes(regions, cls, len(class_names(class_set)))
