"""Semantic metrics: hand-computed cases, NYU conventions, slow reference, real NYU label PNGs."""

from __future__ import annotations

import tarfile

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nyud.errors import ValidationError
from nyud.metrics.semantic import SemanticAccumulator, confusion_matrix, semantic_scores


def slow_scores(pred, gt, k, drop=False, class_mean="present"):
    """Obvious per-pixel / per-class loops (the reference)."""
    in_truth = {int(g) for g in gt.ravel() if g > 0}  # classes present in the ground truth
    pairs = [(int(g), int(p)) for g, p in zip(gt.ravel(), pred.ravel()) if g > 0 and not (drop and p == 0)]
    per_class, ious, rows = [], [], []
    for c in range(1, k + 1):
        row = [p for g, p in pairs if g == c]
        tp = sum(1 for p in row if p == c)
        fp = sum(1 for g, p in pairs if p == c and g != c)
        per_class.append(tp / len(row) if row else 0.0)
        union = len(row) + fp
        ious.append(tp / union if union else None)
        rows.append(len(row))
    total = len(pairs)
    correct = sum(1 for g, p in pairs if g == p)
    present = [v for v in ious if v is not None]
    fw = sum(r / total * v for r, v in zip(rows, ious) if v is not None) if total else None
    return {
        # nothing evaluated: NaN; "present": mean over the classes in the truth; "all": NYU's / K
        "class_accuracy": (None if not total else sum(per_class) / k if class_mean == "all"
                           else sum(per_class[c - 1] for c in in_truth) / len(in_truth)),
        "pixel_accuracy": correct / total if total else None,
        "mean_iou": sum(present) / len(present) if present else None,
        "fw_iou": fw,
    }


def test_hand_computed():
    gt = np.array([[1, 1, 2, 2], [3, 3, 0, 0]])
    pred = np.array([[1, 2, 2, 2], [0, 3, 1, 0]])
    s = semantic_scores(pred, gt, 3)
    # class 1: 1/2, class 2: 2/2, class 3: 1/2 (the unpredicted pixel is an error)
    assert s.per_class_accuracy.tolist() == [0.5, 1.0, 0.5]
    assert s.class_accuracy == pytest.approx(2 / 3)
    assert s.pixel_accuracy == pytest.approx(4 / 6)
    # IoU: class 1 = 1 / (2 + 1 - 1), class 2 = 2 / (2 + 3 - 2), class 3 = 1 / (2 + 1 - 1)
    assert s.per_class_iou.tolist() == pytest.approx([0.5, 2 / 3, 0.5])
    assert s.fw_iou == pytest.approx((2 * 0.5 + 2 * 2 / 3 + 2 * 0.5) / 6)
    d = semantic_scores(pred, gt, 3, unpredicted="drop")  # NYU eval_seg.m: pred 0 not evaluated
    assert d.per_class_accuracy.tolist() == [0.5, 1.0, 1.0]
    assert d.pixel_accuracy == pytest.approx(4 / 5)


def test_empty_rows_count_zero_and_perfect():
    gt = np.array([[1, 1, 2]])
    s = semantic_scores(gt, gt, 4)
    assert s.pixel_accuracy == 1.0
    assert s.class_accuracy == 1.0  # classes 3 and 4 have no pixels: not in the mean
    nyu = semantic_scores(gt, gt, 4, class_mean="all")
    assert nyu.class_accuracy == 0.5  # NYU: their rows count 0
    assert s.mean_iou == 1.0  # IoU is averaged over classes with a non-empty union only


def test_out_of_range_and_shape_errors():
    with pytest.raises(ValidationError, match="out of range"):
        confusion_matrix(np.array([[5]]), np.array([[1]]), 3)
    with pytest.raises(ValidationError, match="size"):
        confusion_matrix(np.zeros((2, 2), int), np.zeros((2, 3), int), 3)


@settings(max_examples=150, deadline=None)
@given(st.integers(1, 5).flatmap(lambda k: st.tuples(
    st.just(k),
    arrays(np.uint16, (4, 5), elements=st.integers(0, k)),
    arrays(np.uint16, (4, 5), elements=st.integers(0, k)),
    st.booleans())))
def test_against_slow_reference(case):
    k, pred, gt, drop = case
    s = semantic_scores(pred, gt, k, unpredicted="drop" if drop else "error").to_dict()
    ref = slow_scores(pred, gt, k, drop)
    for key, value in ref.items():
        if value is None:
            assert s[key] is None
        else:
            assert s[key] == pytest.approx(value, abs=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(arrays(np.uint16, (3, 3), elements=st.integers(0, 3)),
                          arrays(np.uint16, (3, 3), elements=st.integers(0, 3))), min_size=1, max_size=6),
       st.integers(1, 5))
def test_accumulator_merge_equals_single_pass(images, split):
    whole = SemanticAccumulator(3)
    left, right = SemanticAccumulator(3), SemanticAccumulator(3)
    for i, (p, g) in enumerate(images):
        whole.update(p, g)
        (left if i < split else right).update(p, g)
    merged = right.merge(left)
    assert np.array_equal(merged.confusion, whole.confusion)
    assert merged.compute().to_dict() == whole.compute().to_dict()


def _png_members(path):
    with tarfile.open(path) as tar:
        for member in sorted(tar.getmembers(), key=lambda m: m.name):
            if member.isfile() and member.name.endswith(".png"):
                data = tar.extractfile(member).read()
                yield member.name, cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)


def test_real_nyu_13_class_labels(anchors):
    """Real NYU V2 13-class test labels vs the stored Eigen predictions (getAccuracyNYU.m setup)."""
    folder = anchors / "nyu" / "nyuv2-meta-data" / "test_labels_13"
    gts = dict(list(_png_members(folder / "nyuv2_test_class13.tgz"))[:20])
    preds = dict(list(_png_members(folder / "nyuv2_test_class13_eigen.tgz"))[:20])
    acc = SemanticAccumulator(13)
    slow_correct = slow_total = 0
    for (gname, gt), (pname, pred) in zip(sorted(gts.items()), sorted(preds.items())):
        assert gname.split("_")[-1] == pname.split("_")[-1]  # same test index
        assert gt.shape == (480, 640) and pred.shape == (224, 224)
        gt = cv2.resize(gt, (224, 224), interpolation=cv2.INTER_NEAREST)
        acc.update(pred, gt)
        mask = gt > 0
        slow_correct += int((pred[mask] == gt[mask]).sum())
        slow_total += int(mask.sum())
    s = acc.compute()
    assert s.pixel_accuracy == pytest.approx(slow_correct / slow_total, abs=1e-15)
    assert int(s.confusion[1:, 1:].sum()) == slow_total  # the predictions have no 0 (void)
    # a real trained predictor on real labels: far above chance (1/13) but not perfect
    assert 0.3 < s.pixel_accuracy < 0.95


@pytest.mark.parametrize("module", ["semantic", "coverage"])
def test_docstring_examples(module):
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(f"nyud.metrics.{module}"))
    assert result.attempted > 0 and result.failed == 0


def test_class_mean_present_averages_over_the_image_classes_only():
    from nyud.metrics.semantic import confusion_matrix, scores_from_confusion

    # K = 5; the image holds classes 1 (2 px) and 2 (4 px, one left unpredicted)
    target = np.array([[1, 1, 2], [2, 2, 2]])
    prediction = np.array([[1, 2, 2], [2, 2, 0]])
    conf = confusion_matrix(prediction, target, 5)
    # class 1: 1/2 right; class 2: 3/4 right ("error" mode) or 3/3 ("drop" mode)
    # NYU normalize_conf_mat + mean diagonal over all K = 5 classes
    assert scores_from_confusion(conf, class_mean="all").class_accuracy == pytest.approx((1 / 2 + 3 / 4) / 5)
    assert scores_from_confusion(conf).class_accuracy == pytest.approx((1 / 2 + 3 / 4) / 2)
    assert scores_from_confusion(conf, "drop").class_accuracy == pytest.approx((1 / 2 + 1) / 2)
    # a class present in the truth but never predicted counts 0 in "drop" mode too (one rule)
    only_unpredicted = confusion_matrix(np.array([[1, 0]]), np.array([[1, 2]]), 5)
    assert scores_from_confusion(only_unpredicted, "drop").class_accuracy == pytest.approx(1 / 2)
    perfect = confusion_matrix(target, target, 40)
    assert scores_from_confusion(perfect).class_accuracy == 1.0  # the default: classes present
    assert scores_from_confusion(perfect, class_mean="all").class_accuracy == pytest.approx(2 / 40)
    with pytest.raises(ValueError):
        scores_from_confusion(conf, class_mean="some")
