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
        return len(self.structure)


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


def segment_truth(annotation: Annotation, segments: np.ndarray) -> RegionTruth:
    """The ground truth moved onto a segmentation's regions, to train on (section 7.3.1).

    The Segmentation columns of Tables 7.3/7.4 train D_s and D_m on the segmented regions with
    transferred labels, as the ECCV'12 code does (``create_dataset_support_features_for_seg.m``
    uses ``get_ground_truth_support_relns`` on the segmentation of every training image). The
    transfer is the scorer's own, so training and scoring read the same truth:

    - support: :func:`nyud.metrics.support.transfer_support` in the reference's row order (a row
      ``[i, j, T]`` becomes ``[a, b, T]`` for every segment ``a`` overlapping ``R_i`` and ``b``
      overlapping ``R_j`` with IoU > 0.25; a segment whose majority label is a floor class is
      ground; repeats and self rows dropped);
    - structure class: the majority structure class of the segment's labelled pixels
      (:func:`nyud.metrics.structure.region_structure_classes`, the scorer's rule);
    - ``keys[r - 1]`` is ``(majority label, 0)``: a segment is no annotated instance.

    Parameters
    ----------
    annotation
        The frame's annotation (labels, instances, names, support relations).
    segments
        ``(H, W)`` segment ids ``1..R`` (0 = none), e.g. :func:`nyud.baselines.segments.read_segments`.
    """
    from nyud.baselines.cache import annotation_content_hash
    from nyud.metrics.structure import label_structure_table, region_structure_classes
    from nyud.metrics.support import majority_labels, relations_from_annotation, transfer_support

    segments = np.asarray(segments, dtype=np.int32)
    n = int(segments.max()) if segments.size else 0
    lut = label_structure_table(annotation.names)
    classes = region_structure_classes(segments, annotation.labels, lut)
    structure = np.array([classes.get(r, 0) for r in range(1, n + 1)], dtype=np.int64)
    majority = majority_labels(segments, annotation.labels)
    keys = [RegionKey(int(majority.get(r, 0)), 0) for r in range(1, n + 1)]
    rows, gt_regions = relations_from_annotation(annotation)
    floor_labels = [k for k, name in enumerate(annotation.names, start=1) if structure_class_of(name) == GROUND]
    # order "nyu": the reference's get_ground_truth_support_relns.m row order (a segment's rows in
    # annotation order, so its first row is the first annotated relation that reaches it)
    moved = transfer_support(rows, gt_regions, segments, annotation.labels, floor_labels=floor_labels,
                             order="nyu")
    every: dict[int, list[tuple[int, int]]] = {}
    for a, b, t in moved.tolist():
        if not 1 <= a <= n or a == b:           # a segment covering both regions: no relation
            continue
        if (b, t) == IS_GROUND:
            every[a] = [IS_GROUND]              # a mostly-floor segment is the floor
        elif every.get(a) != [IS_GROUND] and (b, t) not in every.get(a, []):
            every.setdefault(a, []).append((b, t))
    support = {i: rels[0] for i, rels in every.items()}
    return RegionTruth(regions=segments, keys=keys, structure=structure, support=support,
                       all_support={i: tuple(rels) for i, rels in every.items()},
                       source_hash=annotation_content_hash(annotation))
