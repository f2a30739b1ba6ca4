"""Ground truth of a frame's regions for training and checking support inference.

Regions are numbered by :func:`nyud.regions.region_map` (``1..R``). A region's structure class
comes from its class name through :func:`nyud.annotations.vocab.structure_class`; a name the
vocabulary does not know gets class 0 (unknown: not used for training). Support targets follow
NYU's ``support_labels`` convention: ``(supporter, type)`` with supporter ``-1`` for the hidden
floor, and floor regions marked ground.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nyud.baselines.support import GROUND
from nyud.records import Annotation, RegionKey
from nyud.regions import region_map

#: support target meaning "this region is the ground"
IS_GROUND = (0, 0)
HIDDEN = -1


def structure_class_of(name: str) -> int:
    """Structure class 1..4 of a class name, 0 if the vocabulary does not know it (the one rule:
    :func:`nyud.annotations.vocab.structure_class_or_unknown`)."""
    from nyud.annotations.vocab import structure_class_or_unknown

    return structure_class_or_unknown(name)


@dataclass
class RegionTruth:
    """Per-region ground truth of one frame.

    Attributes
    ----------
    regions
        ``(H, W)`` int32 region map (0 = none).
    keys
        ``keys[r - 1]`` is region ``r``'s ``(label, instance)``.
    structure
        ``(R,)`` structure class per region (0 = unknown).
    support
        Region id -> ``(supporter id | -1 hidden | 0 ground, type 1 | 2 | 0 ground)``; the first
        relation listed for a region (NYU's evaluation matches the first row's type).
    all_support
        Region id -> every annotated ``(supporter, type)`` of the region, in annotation order
        (first = ``support[i]``); what D_s trains on.
    """

    regions: np.ndarray
    keys: list[RegionKey]
    structure: np.ndarray
    support: dict[int, tuple[int, int]]
    all_support: dict[int, tuple[tuple[int, int], ...]] = field(default_factory=dict)
    #: content hash of the annotation this truth comes from (a cache-key input)
    source_hash: str = ""

    @property
    def n_regions(self) -> int:
        return len(self.keys)


def region_truth(annotation: Annotation) -> RegionTruth:
    """Region map, structure classes and support targets of an annotated frame."""
    regions, keys = region_map(annotation.labels, annotation.instances)
    index = {k: r + 1 for r, k in enumerate(keys)}
    structure = np.array([structure_class_of(annotation.names[k.label - 1]) for k in keys], dtype=np.int64)
    every: dict[int, list[tuple[int, int]]] = {}
    for r, cls in enumerate(structure, start=1):
        if cls == GROUND:
            every[r] = [IS_GROUND]
    for rel in annotation.support:
        i = index.get(rel.supported)
        if i is None or (every.get(i) == [IS_GROUND]):
            continue
        j = HIDDEN if rel.supporter is None else index.get(rel.supporter)
        if j is None or (j, int(rel.type)) in every.get(i, []):
            continue
        every.setdefault(i, []).append((j, int(rel.type)))
    support = {i: rels[0] for i, rels in every.items()}
    from nyud.baselines.cache import annotation_content_hash

    return RegionTruth(regions=regions, keys=keys, structure=structure, support=support,
                       all_support={i: tuple(rels) for i, rels in every.items()},
                       source_hash=annotation_content_hash(annotation))
