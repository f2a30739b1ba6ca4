"""Support-relation accuracy (thesis section 7.3.1) and ground-truth transfer to segments.

Relations are in the NYU form (``support_labels.mat``, nyu-formats.md section 11): an ``(N, 3)``
integer array of rows ``[supported, supporter, type]`` in the image's region numbering, with

- ``supporter = -1``: supported by the hidden floor (a floor not visible in the image),
- ``[id, 0, 0]``: region ``id`` *is* floor (it needs no support),
- ``type`` 1 = from below, 2 = from behind,
- several ground-truth rows for one region when it has several supporters.

Accuracy (ECCV'12 ``evaluate_support_predictions.m``)::

    type-agnostic = #{labelled regions whose predicted supporter is among their GT supporters}
                    / #{regions with a support label}
    type-aware    = the same, also requiring the predicted type to equal the type of the first
                    GT row with that supporter

Predictions for regions without a label are not counted; totals are summed over images (the
counts are integers, so accumulating and merging is exact). A labelled region without a
prediction counts as an error by default (``missing="error"``); the NYU code divides by the
number of *predicted* labelled regions instead, which ``missing="drop"`` reproduces.

Transfer to segmented regions (section 7.3.1): each ground-truth row ``[i, j, T]`` becomes the
rows ``[a, b, T]`` for every segment ``a`` with ``Overlap(R_i, S_a) > 0.25`` and every segment
``b`` with ``Overlap(R_j, S_b) > 0.25`` (``a != b``), Overlap being eq. 5.14; hidden-floor rows
``[i, -1, T]`` become ``[a, -1, T]`` and floor rows ``[i, 0, 0]`` become ``[a, 0, 0]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.errors import ValidationError
from nyud.metrics.overlap import iou_matrix, joint_histogram

HIDDEN_FLOOR = -1
FLOOR = 0
TRANSFER_THRESHOLD = 0.25
MISSING_MODES = ("error", "drop")


def as_relations(rows, *, field: str = "relations") -> np.ndarray:
    """Validate and convert support rows to an ``(N, 3)`` int64 array.

    Raises
    ------
    ValidationError
        Wrong shape, non-integers, ``supported < 1``, ``supporter < -1``, type not in 0..2,
        a floor row not ``[id, 0, 0]``, or a region supporting itself.
    """
    array = np.asarray(rows if len(rows) else np.zeros((0, 3)), dtype=object)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValidationError("support relations are rows [supported, supporter, type]",
                              field=field, expected="(N, 3)", got=array.shape)
    for row in array.tolist():
        if not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in row):
            raise ValidationError("support relation values must be integers", field=field,
                                  expected="[int, int, int]", got=row)
    out = array.astype(np.int64).reshape(-1, 3)
    if np.any(out[:, 0] < 1):
        raise ValidationError("supported region ids start at 1", field=field, expected=">= 1",
                              got=out[out[:, 0] < 1][0].tolist())
    if np.any(out[:, 1] < -1):
        raise ValidationError("supporter must be a region id, 0 (is floor) or -1 (hidden floor)",
                              field=field, expected=">= -1", got=out[out[:, 1] < -1][0].tolist())
    if np.any((out[:, 2] < 0) | (out[:, 2] > 2)):
        raise ValidationError("support type must be 1 (below), 2 (behind) or 0 (floor row)",
                              field=field, expected="0, 1 or 2", got=out[(out[:, 2] < 0) | (out[:, 2] > 2)][0].tolist())
    floor_mismatch = (out[:, 1] == FLOOR) != (out[:, 2] == 0)
    if np.any(floor_mismatch):
        raise ValidationError("a floor row is [id, 0, 0]: supporter 0 goes with type 0",
                              field=field, expected="[id, 0, 0]", got=out[floor_mismatch][0].tolist())
    if np.any(out[:, 0] == out[:, 1]):
        raise ValidationError("a region cannot support itself", field=field,
                              expected="supporter != supported", got=out[out[:, 0] == out[:, 1]][0].tolist())
    return out


@dataclass(frozen=True)
class SupportCounts:
    """Integer counts of one image or a whole split.

    Attributes
    ----------
    labelled
        Regions with a ground-truth support label.
    predicted
        Labelled regions that have a prediction.
    agnostic, aware
        Correct predictions, type-agnostic and type-aware.
    """

    labelled: int = 0
    predicted: int = 0
    agnostic: int = 0
    aware: int = 0

    def __add__(self, other: SupportCounts) -> SupportCounts:
        return SupportCounts(self.labelled + other.labelled, self.predicted + other.predicted,
                             self.agnostic + other.agnostic, self.aware + other.aware)

    def denominator(self, missing: str = "error") -> int:
        if missing not in MISSING_MODES:
            raise ValueError(f"missing must be one of {MISSING_MODES}, got {missing!r}")
        return self.labelled if missing == "error" else self.predicted

    def type_agnostic(self, missing: str = "error") -> float:
        d = self.denominator(missing)
        return self.agnostic / d if d else float("nan")

    def type_aware(self, missing: str = "error") -> float:
        d = self.denominator(missing)
        return self.aware / d if d else float("nan")

    def to_dict(self, missing: str = "error") -> dict:
        ag, aw = self.type_agnostic(missing), self.type_aware(missing)
        return {"support_type_agnostic": None if np.isnan(ag) else ag,
                "support_type_aware": None if np.isnan(aw) else aw,
                "support_labelled": self.labelled, "support_predicted": self.predicted,
                "support_correct_agnostic": self.agnostic, "support_correct_aware": self.aware}


def support_counts(prediction, target) -> SupportCounts:
    """Count correct support predictions of one image (see the module docstring).

    Parameters
    ----------
    prediction
        ``(N, 3)`` predicted rows, at most one per supported region.
    target
        ``(M, 3)`` ground-truth rows (several per region allowed).

    Raises
    ------
    ValidationError
        Malformed rows, or several predictions for one region.
    """
    pred = as_relations(prediction, field="prediction")
    gt = as_relations(target, field="target")
    regions, counts = np.unique(pred[:, 0], return_counts=True)
    if np.any(counts > 1):
        raise ValidationError("one prediction per region", field="prediction",
                              expected="each supported id once", got=f"region {int(regions[counts > 1][0])} "
                              f"predicted {int(counts[counts > 1][0])} times")
    gt_rows: dict[int, list[tuple[int, int]]] = {}
    for supported, supporter, kind in gt.tolist():
        gt_rows.setdefault(supported, []).append((supporter, kind))
    predicted = agnostic = aware = 0
    for supported, supporter, kind in pred.tolist():
        rows = gt_rows.get(supported)
        if rows is None:
            continue  # predictions for regions without a label are not counted
        predicted += 1
        match = next((t for s, t in rows if s == supporter), None)
        if match is not None:
            agnostic += 1
            aware += int(match == kind)  # the type of the first matching GT row
    return SupportCounts(len(gt_rows), predicted, agnostic, aware)


def support_accuracy(prediction, target, *, missing: str = "error") -> tuple[float, float]:
    """``(type_agnostic, type_aware)`` accuracy of one image (plain function form)."""
    counts = support_counts(prediction, target)
    return counts.type_agnostic(missing), counts.type_aware(missing)


class SupportAccumulator:
    """Sums :class:`SupportCounts` over images (``update``/``merge``/``compute``)."""

    def __init__(self, *, missing: str = "error") -> None:
        SupportCounts().denominator(missing)  # validates the mode
        self.missing = missing
        self.counts = SupportCounts()
        self.images = 0

    def update(self, prediction, target) -> SupportCounts:
        counts = support_counts(prediction, target)
        self.add(counts)
        return counts

    def add(self, counts: SupportCounts) -> None:
        self.counts = self.counts + counts
        self.images += 1

    def merge(self, other: SupportAccumulator) -> SupportAccumulator:
        if other.missing != self.missing:
            raise ValueError("cannot merge support accumulators with different settings")
        self.counts = self.counts + other.counts
        self.images += other.images
        return self

    def compute(self) -> dict:
        return self.counts.to_dict(self.missing)


def transfer_support(relations, gt_regions: np.ndarray, segments: np.ndarray, *,
                     threshold: float = TRANSFER_THRESHOLD, segment_void: int | None = 0) -> np.ndarray:
    """Map ground-truth support rows onto segmented regions (section 7.3.1).

    Parameters
    ----------
    relations
        ``(N, 3)`` ground-truth rows in the numbering of ``gt_regions`` (ids 1..R, 0 = none).
    gt_regions
        Ground-truth region image.
    segments
        Segmentation (any integer ids; ``segment_void`` = no segment).
    threshold
        A segment takes part when its overlap (IoU, eq. 5.14) with the ground-truth region is
        strictly greater than this (0.25 in the thesis).

    Returns
    -------
    numpy.ndarray
        ``(K, 3)`` int64 rows in segment ids, duplicates removed, sorted.
    """
    rel = as_relations(relations, field="relations")
    hist = joint_histogram(gt_regions, segments)
    iou = iou_matrix(hist)
    if segment_void is not None:
        iou[:, hist.b_ids == segment_void] = 0.0

    def matches(region: int) -> np.ndarray:
        row = hist.row(region)
        return np.zeros(0, dtype=np.int64) if row is None else hist.b_ids[iou[row] > threshold]

    out = set()
    for supported, supporter, kind in rel.tolist():
        for a in matches(supported).tolist():
            if supporter in (HIDDEN_FLOOR, FLOOR):
                out.add((a, supporter, kind))
            else:
                for b in matches(supporter).tolist():
                    if a != b:
                        out.add((a, b, kind))
    if not out:
        return np.zeros((0, 3), dtype=np.int64)
    return np.array(sorted(out), dtype=np.int64)


def relations_from_annotation(annotation, *, is_floor=None, min_pixels: int = 0):
    """NYU rows of an :class:`nyud.records.Annotation`, in ``region_map`` numbering.

    Parameters
    ----------
    annotation
        Labels, instances, names and ``support`` (relations keyed by ``RegionKey``).
    is_floor
        ``callable(name) -> bool`` telling floor classes (default: structure class 1 through
        :func:`nyud.metrics.structure.structure_class_of`); floor regions get ``[id, 0, 0]``.
    min_pixels
        Region-size threshold of :func:`nyud.regions.region_map` (10 = ECCV'12).

    Returns
    -------
    rows, regions
        ``(N, 3)`` int64 rows and the ``region_map`` image they refer to. Relations naming a
        region absent from the image are skipped.
    """
    from nyud.regions import region_map

    if is_floor is None:
        from nyud.metrics.structure import structure_class_of

        def is_floor(name: str) -> bool:
            return structure_class_of(name) == 1

    regions, keys = region_map(annotation.labels, annotation.instances, min_pixels=min_pixels)
    index = {tuple(k): i + 1 for i, k in enumerate(keys)}
    rows = []
    for rel in annotation.support:
        a = index.get(tuple(rel.supported))
        if a is None:
            continue
        if rel.supporter is None:
            rows.append((a, HIDDEN_FLOOR, int(rel.type)))
            continue
        b = index.get(tuple(rel.supporter))
        if b is not None:
            rows.append((a, b, int(rel.type)))
    for i, key in enumerate(keys):
        if key.label >= 1 and is_floor(annotation.names[key.label - 1]):
            rows.append((i + 1, FLOOR, 0))
    arr = np.array(rows, dtype=np.int64).reshape(-1, 3)
    return arr, regions
