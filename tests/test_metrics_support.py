"""Support accuracy, ground-truth transfer, structure classes: hand cases and slow references."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nyud.errors import ValidationError
from nyud.metrics.structure import (
    StructureAccumulator,
    region_structure_classes,
    structure_class_of,
    structure_confusion,
    structure_dict,
    structure_scores,
)
from nyud.metrics.support import (
    SupportAccumulator,
    relations_from_annotation,
    support_accuracy,
    support_counts,
    transfer_support,
)
from nyud.records import Annotation, RegionKey, SupportRelation, SupportType


def test_support_hand_computed():
    gt = [[1, 0, 0],          # region 1 is floor
          [2, 1, 1],          # 2 on the floor from below...
          [2, 3, 2],          # ...and also held from behind by 3 (two supporters)
          [3, -1, 1],         # 3 on the hidden floor
          [4, 2, 1]]
    pred = [[1, 0, 0],        # right (floor)
            [2, 3, 1],        # supporter right (2nd GT row) but type wrong (GT type there is 2)
            [3, -1, 1],       # right
            [5, 1, 1]]        # region 5 has no label: not counted; region 4 unpredicted
    c = support_counts(pred, gt)
    assert (c.labelled, c.predicted, c.agnostic, c.aware) == (4, 3, 3, 2)
    assert support_accuracy(pred, gt) == (3 / 4, 2 / 4)
    assert support_accuracy(pred, gt, missing="drop") == (3 / 3, 2 / 3)  # NYU: Σcorrect/Σmatched


def test_support_validation():
    with pytest.raises(ValidationError, match="one prediction per region"):
        support_counts([[2, 1, 1], [2, 3, 1]], [[2, 1, 1]])
    with pytest.raises(ValidationError, match="floor row"):
        support_counts([[2, 0, 1]], [[2, 1, 1]])
    with pytest.raises(ValidationError, match="type"):
        support_counts([[2, 1, 3]], [[2, 1, 1]])
    with pytest.raises(ValidationError, match="integers"):
        support_counts([[2, 1.5, 1]], [[2, 1, 1]])
    with pytest.raises(ValidationError, match="itself"):
        support_counts([[2, 2, 1]], [[2, 1, 1]])


def slow_support(pred, gt):
    labelled = {r[0] for r in gt}
    ag = aw = 0
    for s, p, t in pred:
        if s not in labelled:
            continue
        rows = [r for r in gt if r[0] == s and r[1] == p]
        if rows:
            ag += 1
            aw += rows[0][2] == t
    return ag, aw, len(labelled)


relation_rows = st.tuples(st.integers(1, 6), st.integers(-1, 6), st.integers(1, 2)).map(
    lambda r: [r[0], 0, 0] if r[1] == 0 else list(r)).filter(lambda r: r[0] != r[1])


@settings(max_examples=200, deadline=None)
@given(st.lists(relation_rows, max_size=12), st.lists(relation_rows, max_size=12, unique_by=lambda r: r[0]))
def test_support_against_slow(gt, pred):
    c = support_counts(pred, gt)
    assert (c.agnostic, c.aware, c.labelled) == slow_support(pred, gt)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.lists(relation_rows, max_size=6, unique_by=lambda r: r[0]),
                          st.lists(relation_rows, max_size=6)), max_size=6), st.integers(0, 6))
def test_support_totals_summed_and_merged(images, split):
    whole, a, b = SupportAccumulator(), SupportAccumulator(), SupportAccumulator()
    for i, (pred, gt) in enumerate(images):
        whole.update(pred, gt)
        (a if i < split else b).update(pred, gt)
    assert b.merge(a).compute() == whole.compute()


def test_transfer_to_segments():
    gt = np.array([[1, 1, 1, 1, 2, 2, 2, 2]])
    labels = np.array([[4, 4, 4, 4, 3, 3, 3, 3]])  # no floor label here
    seg = np.array([[10, 10, 11, 11, 12, 12, 12, 0]])
    rows = transfer_support([[1, 2, 1], [2, -1, 1], [2, 0, 0]], gt, seg, labels, floor_labels=[2])
    # region 1 -> segments 10 (IoU 2/4) and 11 (2/4); region 2 -> 12 (3/4); 0 is no segment
    assert rows.tolist() == [[10, 12, 1], [11, 12, 1], [12, -1, 1], [12, 0, 0]]
    # 0.25 is strict: a segment with IoU exactly 1/4 takes no part
    seg2 = np.array([[10, 11, 11, 11, 12, 12, 12, 12]])
    assert transfer_support([[1, 2, 1]], gt, seg2, labels, floor_labels=[2]).tolist() == [[11, 12, 1]]
    # identical segmentation: the relations come back unchanged
    same = transfer_support([[1, 2, 1], [2, -1, 2]], gt, gt, labels, floor_labels=[2])
    assert same.tolist() == [[1, 2, 1], [2, -1, 2]]


# cup (label 4) on a table (3) on the floor (2): regions 1 | 2 | 3 over 16 pixels
TRANSFER_GT = np.array([[1] * 4 + [2] * 4 + [3] * 8])
TRANSFER_LABELS = np.array([[4] * 4 + [3] * 4 + [2] * 8])
# cup -> 10, 11; table -> 12, 15 (IoU 1/2 each); floor -> 13 (IoU 2/8, not > 0.25) and 14 (6/8)
TRANSFER_SEG = np.array([[10, 10, 11, 11, 12, 12, 15, 15, 13, 13, 14, 14, 14, 14, 14, 14]])
# the second [1, 2, 1] repeats a row, as annotations can
TRANSFER_ROWS = [[1, 2, 1], [2, 3, 1], [3, 0, 0], [1, 2, 1]]


def test_transfer_floor_rule_makes_a_mostly_floor_segment_floor():
    rows = transfer_support(TRANSFER_ROWS, TRANSFER_GT, TRANSFER_SEG, TRANSFER_LABELS, floor_labels=[2])
    # segment 13 overlaps the floor region by only 2/8 but is all floor: it is floor
    assert rows.tolist() == [[10, 12, 1], [10, 15, 1], [11, 12, 1], [11, 15, 1], [12, 14, 1],
                             [13, 0, 0], [14, 0, 0], [15, 14, 1]]
    # majority includes unlabelled pixels, and a tie goes to the smaller label (0 here)
    half = np.array([[0, 0, 2, 2]])
    assert transfer_support([], np.array([[1, 1, 1, 1]]), np.array([[5, 5, 5, 5]]), half,
                            floor_labels=[2]).tolist() == []


def test_transfer_nyu_order_keeps_rows_repeats_and_order():
    rows = transfer_support(TRANSFER_ROWS, TRANSFER_GT, TRANSFER_SEG, TRANSFER_LABELS,
                            floor_labels=[2], order="nyu")
    # get_ground_truth_support_relns.m by hand: per GT row the object x supporter segments,
    # object-major; the floor rows [s, 0, 0] appended; a stable sort by segment id
    assert rows.tolist() == [
        [10, 12, 1], [10, 15, 1], [10, 12, 1], [10, 15, 1],
        [11, 12, 1], [11, 15, 1], [11, 12, 1], [11, 15, 1],
        [12, 14, 1], [13, 0, 0], [14, 0, 0], [14, 0, 0], [15, 14, 1]]
    # the reference returns before adding floor rows when nothing was transferred
    assert transfer_support([[3, 0, 0]], TRANSFER_GT, np.full_like(TRANSFER_SEG, 0), TRANSFER_LABELS,
                            floor_labels=[2], order="nyu").shape == (0, 3)


def test_duplicate_predictions_refused_by_default_counted_as_nyu():
    gt = transfer_support(TRANSFER_ROWS, TRANSFER_GT, TRANSFER_SEG, TRANSFER_LABELS,
                          floor_labels=[2], order="nyu")
    pred = [[10, 12, 1], [10, 15, 2], [14, 0, 0]]
    with pytest.raises(ValidationError, match="one prediction per region"):
        support_counts(pred, gt)
    c = support_counts(pred, gt, duplicates="count")
    # every row counts: both rows of 10 have a GT supporter; the second's type is wrong
    assert (c.labelled, c.predicted, c.agnostic, c.aware) == (6, 3, 3, 2)


def test_relations_from_annotation():
    labels = np.array([[5, 5, 7, 7], [5, 5, 7, 2]], dtype=np.uint16)
    inst = np.array([[1, 1, 1, 1], [1, 1, 1, 1]], dtype=np.uint16)
    names = tuple(f"thing{i}" for i in range(1, 8))
    ann = Annotation(labels, inst, names, support=(
        SupportRelation(RegionKey(7, 1), RegionKey(5, 1), SupportType.FROM_BELOW),
        SupportRelation(RegionKey(2, 1), None, SupportType.FROM_BEHIND),
        SupportRelation(RegionKey(3, 1), RegionKey(5, 1), SupportType.FROM_BELOW)))  # absent
    rows, regions = relations_from_annotation(ann, is_floor=lambda n: n == "thing5")
    # region numbering: (2,1) -> 1, (5,1) -> 2, (7,1) -> 3
    assert regions.tolist() == [[2, 2, 3, 3], [2, 2, 3, 1]]
    assert rows.tolist() == [[3, 2, 1], [1, -1, 2], [2, 0, 0]]


def test_structure_hand_computed_and_majority():
    target = {1: 1, 2: 2, 3: 3, 4: 4, 5: 4, 6: 0}
    pred = {1: 1, 2: 3, 3: 3, 4: 4, 6: 2, 9: 1}  # 5 unpredicted, 6 has no label, 9 not a region
    s = structure_dict(structure_scores(pred, target))
    assert s["structure_accuracy"] == pytest.approx(3 / 5)
    assert s["structure_mean_class_accuracy"] == pytest.approx((1 + 0 + 1 + 0.5) / 4)
    d = structure_dict(structure_scores(pred, target, unpredicted="drop"))
    assert d["structure_accuracy"] == pytest.approx(3 / 4)
    regions = np.array([[1, 1, 1, 2], [2, 2, 0, 0]])
    labels = np.array([[3, 3, 4, 4], [1, 9, 1, 1]])
    lut = np.zeros(10, dtype=np.int64)
    lut[[1, 3, 4]] = [1, 3, 4]  # label 9 has no structure class
    assert region_structure_classes(regions, labels, lut) == {1: 3, 2: 1}
    assert structure_class_of("floor") == 1 and structure_class_of("no such class xyz") == 0
    assert structure_class_of("x", {"x": 3}) == 3


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 4), st.integers(0, 4)), min_size=1, max_size=30))
def test_structure_against_slow(pairs):
    t = np.array([p[0] for p in pairs])
    p = np.array([p[1] for p in pairs])
    s = structure_scores(p, t)
    lab = [(a, b) for a, b in pairs if a > 0]
    if not lab:
        assert np.isnan(s.pixel_accuracy)
        return
    assert s.pixel_accuracy == pytest.approx(sum(a == b for a, b in lab) / len(lab))
    per = [sum(a == b for a, b in lab if a == k) / max(1, sum(a == k for a, _ in lab)) for k in range(1, 5)]
    present = [per[k - 1] for k in range(1, 5) if any(a == k for a, _ in lab)]
    assert s.class_accuracy == pytest.approx(sum(present) / len(present))  # classes present
    assert structure_scores(p, t, class_mean="all").class_accuracy == pytest.approx(sum(per) / 4)  # NYU
    acc = StructureAccumulator()
    acc.update(p, t)
    assert np.array_equal(acc.confusion, structure_confusion(p, t))
