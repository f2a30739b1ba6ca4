"""Statistics of one frame, from its label, instance and depth arrays and support relations.

Everything here is a pure function on arrays; :class:`~nyud.datastats.accumulator.DatasetStatistics`
sums the per-frame records, so a dataset is never loaded whole.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from nyud.records import SupportRelation

#: depth histogram bin edges (m): 0.25 m bins up to 10 m (the Kinect's range ends near 10 m)
DEPTH_BINS = np.round(np.arange(0.0, 10.0001, 0.25), 2)
#: region-size histogram bin edges (pixels), about 3 bins per decade; the last bin is open
REGION_SIZE_BINS = np.array([1, 10, 32, 100, 316, 1_000, 3_162, 10_000, 31_623, 100_000, 316_228], np.int64)
#: longest support chain tracked separately; longer chains land in the last bin
MAX_CHAIN = 8


@dataclass(frozen=True)
class FrameStats:
    """What one frame contributes to the dataset statistics.

    Attributes
    ----------
    class_pixels
        ``(K + 1,)`` pixel counts per class of the chosen class set, index 0 = unlabelled.
    objects
        Labelled objects: distinct ``(label, instance)`` regions of the frame's own vocabulary
        (the thesis's count: 35,064 objects in 1,449 images); ``None`` for a label map without
        instances.
    region_sizes
        Histogram of the objects' pixel counts over :data:`REGION_SIZE_BINS`.
    depth_missing, depth_pixels
        Pixels without a depth measurement (NaN) and all pixels; 0 and 0 when no depth is known.
    depth_histogram
        Measured depths over :data:`DEPTH_BINS` (values beyond the last edge in the last bin).
    support_types
        ``(3,)`` relation counts: from below (1), from behind (2), supporter hidden (NYU -1).
    chain_depths
        ``(MAX_CHAIN + 1,)``: supported regions whose support chain has depth ``d`` (index ``d``).
    has_support
        Whether the frame carries support annotations (a label map alone does not).
    """

    frame_id: str
    scene_id: str
    scene_type: str
    class_pixels: np.ndarray
    objects: int | None
    region_sizes: np.ndarray
    depth_missing: int
    depth_pixels: int
    depth_histogram: np.ndarray
    support_types: np.ndarray
    chain_depths: np.ndarray
    has_support: bool

    @property
    def max_chain(self) -> int:
        """Depth of the frame's longest support chain (0 without relations)."""
        nz = np.flatnonzero(self.chain_depths)
        return int(nz[-1]) if nz.size else 0


def support_chain_depths(relations: Sequence[SupportRelation]) -> dict[tuple[int, int], int]:
    """Depth of the support chain of every supported region.

    ``depth(r) = 1 + depth(supporter(r))``, where a supporter that is itself supported by nothing
    (the floor, an unannotated region) or hidden (``None``) has depth 0: a cup on a book on a
    table on the floor has depth 3. A cycle (malformed labels) is cut where it closes.

    >>> from nyud.records import SupportRelation
    >>> rels = [SupportRelation((3, 1), (2, 1), 1), SupportRelation((2, 1), (1, 1), 1),
    ...         SupportRelation((1, 1), None, 1)]
    >>> sorted(support_chain_depths(rels).values())
    [1, 2, 3]
    """
    parent: dict[tuple[int, int], tuple[int, int] | None] = {}
    for rel in relations:
        parent[tuple(rel.supported)] = None if rel.supporter is None else tuple(rel.supporter)
    depth: dict[tuple[int, int], int] = {}

    def resolve(key: tuple[int, int]) -> int:
        chain, seen = [], set()
        node = key
        while node in parent and node not in depth and node not in seen:
            seen.add(node)
            chain.append(node)
            node = parent[node]
        base = depth.get(node, 0) if node is not None else 0
        for k in reversed(chain):
            base += 1
            depth[k] = base
        return depth[key]

    for key in parent:
        resolve(key)
    return depth


def frame_statistics(labels: np.ndarray, *, classes: np.ndarray | None = None, num_classes: int,
                     instances: np.ndarray | None = None, depth: np.ndarray | None = None,
                     support: Sequence[SupportRelation] | None = None, frame_id: str = "",
                     scene_id: str = "", scene_type: str = "") -> FrameStats:
    """One frame's :class:`FrameStats`.

    Parameters
    ----------
    labels
        ``(H, W)`` labels of the frame's own vocabulary (0 = unlabelled): objects are its
        ``(label, instance)`` regions.
    classes
        The same pixels mapped to the reported class set (1..``num_classes``, 0 unlabelled);
        ``None`` = ``labels`` already are.
    instances
        ``(H, W)`` instance numbers within each label; ``None`` = a label map without instances
        (objects are not counted).
    depth
        Measured depth (NaN = missing), or ``None``.
    support
        The frame's support relations keyed by ``(label, instance)``, or ``None`` when unknown.
    """
    labels = np.asarray(labels)
    classes = labels if classes is None else np.asarray(classes)
    if classes.size and int(classes.max()) > num_classes:
        raise ValueError(f"class {int(classes.max())} beyond the {num_classes} classes")
    class_pixels = np.bincount(classes.ravel(), minlength=num_classes + 1).astype(np.int64)
    objects, region_sizes = None, np.zeros(len(REGION_SIZE_BINS), np.int64)
    if instances is not None:
        key = labels.astype(np.int64).ravel() * 65536 + np.asarray(instances, np.int64).ravel()
        keys, sizes = np.unique(key[labels.ravel() > 0], return_counts=True)
        objects = int(keys.size)
        idx = np.searchsorted(REGION_SIZE_BINS, sizes, side="right") - 1
        region_sizes = np.bincount(idx, minlength=len(REGION_SIZE_BINS)).astype(np.int64)
    depth_missing = depth_pixels = 0
    depth_histogram = np.zeros(len(DEPTH_BINS) - 1, np.int64)
    if depth is not None:
        d = np.asarray(depth, np.float64)
        valid = np.isfinite(d)
        depth_pixels, depth_missing = int(d.size), int(d.size - valid.sum())
        idx = np.clip(np.searchsorted(DEPTH_BINS, d[valid], side="right") - 1, 0, len(DEPTH_BINS) - 2)
        depth_histogram = np.bincount(idx, minlength=len(DEPTH_BINS) - 1).astype(np.int64)
    support_types = np.zeros(3, np.int64)
    chain = np.zeros(MAX_CHAIN + 1, np.int64)
    if support:
        for rel in support:
            support_types[2 if rel.supporter is None else int(rel.type) - 1] += 1
        for d in support_chain_depths(support).values():
            chain[min(d, MAX_CHAIN)] += 1
    return FrameStats(frame_id=frame_id, scene_id=scene_id, scene_type=scene_type, class_pixels=class_pixels,
                      objects=objects, region_sizes=region_sizes, depth_missing=depth_missing,
                      depth_pixels=depth_pixels, depth_histogram=depth_histogram, support_types=support_types,
                      chain_depths=chain, has_support=support is not None)
