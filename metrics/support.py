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

Transfer to segmented regions (section 7.3.1, :func:`transfer_support`): each ground-truth row
``[i, j, T]`` becomes the rows ``[a, b, T]`` for every segment ``a`` with ``Overlap(R_i, S_a) >
0.25`` and every segment ``b`` with ``Overlap(R_j, S_b) > 0.25``, Overlap being eq. 5.14;
hidden-floor rows ``[i, -1, T]`` become ``[a, -1, T]`` and floor rows ``[i, 0, 0]`` become
``[a, 0, 0]``; a segment whose majority label is floor is floor. ``order="nyu"`` keeps the
reference's row order and repeats.

Duplicates: by default a region has one predicted supporter (``duplicates="refuse"``); the
ECCV'12 code counts every prediction row (``duplicates="count"``).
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


def relation_row_problem(row, *, valid_ids=None, allow_self: bool = False
                         ) -> tuple[str, str, str] | None:
    """Why one row ``[supported, supporter, type]`` is not a valid relation, or None.

    The one rule set for relations (:func:`as_relations` raises on the first bad row; the
    scorer lists every bad row of a submission). Returns ``(message, field suffix, expected)``,
    the suffix naming the offending column (``""`` for the whole row).

    Parameters
    ----------
    valid_ids
        The region ids that exist (a container); None accepts any id >= 1.
    allow_self
        Accept ``[a, a, T]`` (the ECCV'12 transfer can produce such ground-truth rows).
    """
    if isinstance(row, np.ndarray):
        row = row.tolist()
    if not (isinstance(row, list | tuple) and len(row) == 3):
        return "a row is [supported, supporter, type]", "", "[int, int, int]"
    if not all(isinstance(v, int | np.integer) and not isinstance(v, bool) for v in row):
        return "row values must be integers (no NaN)", "", "[int, int, int]"
    a, b, t = (int(v) for v in row)
    ids = "an id >= 1" if valid_ids is None else _describe_ids(valid_ids)
    if a < 1 or (valid_ids is not None and a not in valid_ids):
        return "supported region id out of range", "[0]", ids
    if b < -1 or (b > 0 and valid_ids is not None and b not in valid_ids):
        return ("supporter out of range (-1 hidden floor, 0 floor row)", "[1]",
                f"-1, 0 or {ids}")
    if (b == FLOOR) != (t == 0) or t not in (0, 1, 2):
        return ("type must be 1 or 2, and 0 exactly for floor rows [id, 0, 0]", "[2]",
                "1 | 2 (0 with supporter 0)")
    if a == b and not allow_self:
        return "a region cannot support itself", "", "supporter != supported"
    return None


def _describe_ids(valid) -> str:
    if isinstance(valid, range):
        return f"{valid.start}..{valid.stop - 1}"
    return f"a region id of the frame's segmentation PNG ({len(valid)} regions)"


def as_relations(rows, *, field: str = "relations", allow_self: bool = False) -> np.ndarray:
    """Validate and convert support rows to an ``(N, 3)`` int64 array.

    Raises
    ------
    ValidationError
        On the first row that :func:`relation_row_problem` refuses: wrong shape, non-integers,
        ``supported < 1``, ``supporter < -1``, type not in 0..2, a floor row not ``[id, 0, 0]``,
        or a region supporting itself (unless ``allow_self``).
    """
    if isinstance(rows, np.ndarray):
        if rows.size == 0:
            return np.zeros((0, 3), dtype=np.int64)
        if rows.ndim != 2 or rows.shape[1] != 3:
            raise ValidationError("support relations are rows [supported, supporter, type]",
                                  field=field, expected="(N, 3)", got=rows.shape)
        if rows.dtype.kind not in "iu":
            raise ValidationError("support relation values must be integers", field=field,
                                  expected="integer dtype", got=str(rows.dtype))
        rows = rows.tolist()
    rows = list(rows)
    for k, row in enumerate(rows):
        why = relation_row_problem(row, allow_self=allow_self)
        if why is not None:
            message, suffix, expected = why
            raise ValidationError(message, field=f"{field}[{k}]{suffix}", expected=expected,
                                  got=row.tolist() if isinstance(row, np.ndarray) else row)
    return np.array(rows, dtype=np.int64).reshape(-1, 3)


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


DUPLICATE_MODES = ("refuse", "count")


def support_counts(prediction, target, *, duplicates: str = "refuse") -> SupportCounts:
    """Count correct support predictions of one image (see the module docstring).

    Parameters
    ----------
    prediction
        ``(N, 3)`` predicted rows.
    target
        ``(M, 3)`` ground-truth rows (several per region allowed; self rows ``[a, a, T]`` are
        accepted here, the ECCV'12 transfer produces them).
    duplicates
        ``"refuse"`` (default; one supporter per region is the task): several rows for one
        region raise. ``"count"`` (ECCV'12 ``evaluate_support_predictions.m``): every row of a
        labelled region counts, duplicates included, in ``predicted`` and the correct totals.

    Raises
    ------
    ValidationError
        Malformed rows, or (``duplicates="refuse"``) several predictions for one region.
    """
    if duplicates not in DUPLICATE_MODES:
        raise ValueError(f"duplicates must be one of {DUPLICATE_MODES}, got {duplicates!r}")
    pred = as_relations(prediction, field="prediction")
    gt = as_relations(target, field="target", allow_self=True)
    regions, counts = np.unique(pred[:, 0], return_counts=True)
    if duplicates == "refuse" and np.any(counts > 1):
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


TRANSFER_ORDERS = ("set", "nyu")


def majority_labels(segments: np.ndarray, labels: np.ndarray) -> dict[int, int]:
    """Each segment's majority ground-truth label, unlabelled (0) included, first max on ties.

    ECCV'12 ``get_labels_from_regions``: the label with the most pixels in the segment; on a
    tie the smallest label wins (labels are scanned in increasing order).
    """
    hist = joint_histogram(segments, labels)
    arg = hist.counts.argmax(axis=1)  # argmax takes the first maximum: the smallest label
    return {int(s): int(hist.b_ids[a]) for s, a in zip(hist.a_ids, arg)}


def transfer_support(relations, gt_regions: np.ndarray, segments: np.ndarray, labels: np.ndarray, *,
                     floor_labels, threshold: float = TRANSFER_THRESHOLD,
                     segment_void: int | None = 0, order: str = "set") -> np.ndarray:
    """Map ground-truth support rows onto segmented regions (section 7.3.1).

    Each ground-truth row ``[i, j, T]`` becomes ``[a, b, T]`` for every segment ``a`` with
    ``Overlap(R_i, S_a) > threshold`` and every segment ``b`` with ``Overlap(R_j, S_b) >
    threshold`` (Overlap = IoU, eq. 5.14); rows ``[i, -1, T]`` / ``[i, 0, 0]`` become
    ``[a, -1, T]`` / ``[a, 0, 0]``. Then every segment whose majority ground-truth label
    (:func:`majority_labels`: unlabelled included, first maximum on ties) is a floor label gets
    a floor row ``[s, 0, 0]``, even when its overlap with the floor region is at most the
    threshold: a mostly-floor segment is floor.

    Parameters
    ----------
    relations
        ``(N, 3)`` ground-truth rows in the numbering of ``gt_regions`` (ids 1..R, 0 = none).
    gt_regions
        Ground-truth region image.
    segments
        Segmentation (any integer ids; ``segment_void`` = no segment).
    labels
        The ground-truth label image (for the majority rule).
    floor_labels
        The label values that are floor (a container of ints).
    threshold
        Overlap threshold (0.25 in the thesis and ECCV'12).
    order
        ``"set"`` (default): distinct rows, sorted, self rows ``[a, a, T]`` (a segment covering
        both regions) dropped. ``"nyu"``: ECCV'12 ``get_ground_truth_support_relns.m`` exactly:
        per ground-truth row in order, the outer product of object segments x supporter
        segments, object-major, repeats and self rows kept; the floor rows appended (only when
        some row was transferred, as the reference returns early otherwise); then a stable sort
        by segment id.

    Returns
    -------
    numpy.ndarray
        ``(K, 3)`` int64 rows in segment ids.
    """
    if order not in TRANSFER_ORDERS:
        raise ValueError(f"order must be one of {TRANSFER_ORDERS}, got {order!r}")
    rel = as_relations(relations, field="relations")
    hist = joint_histogram(gt_regions, segments)
    iou = iou_matrix(hist)
    if segment_void is not None:
        iou[:, hist.b_ids == segment_void] = 0.0

    def matches(region: int) -> list[int]:
        row = hist.row(region)
        return [] if row is None else hist.b_ids[iou[row] > threshold].tolist()

    rows: list[tuple[int, int, int]] = []
    for supported, supporter, kind in rel.tolist():
        objects = matches(supported)
        if supporter in (HIDDEN_FLOOR, FLOOR):
            rows.extend((a, supporter, kind) for a in objects)
        else:
            supporters = matches(supporter)
            rows.extend((a, b, kind) for a in objects for b in supporters)  # object-major
    floor = set(int(v) for v in floor_labels)
    majority = majority_labels(segments, labels)
    floor_rows = [(s, FLOOR, 0) for s, lab in sorted(majority.items())
                  if lab in floor and (segment_void is None or s != segment_void)]
    if order == "nyu":
        if not rows:
            return np.zeros((0, 3), dtype=np.int64)
        out = np.array(rows + floor_rows, dtype=np.int64)
        return out[np.argsort(out[:, 0], kind="stable")]
    distinct = {r for r in rows + floor_rows if r[0] != r[1]}
    if not distinct:
        return np.zeros((0, 3), dtype=np.int64)
    return np.array(sorted(distinct), dtype=np.int64)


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
