"""Boundary-band error and matched-FPR completion accuracy against slow references."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nyud.metrics.completion import (
    CompletionAccumulator,
    accuracy_at_fpr,
    matched_fpr_comparison,
    occupancy_counts,
)
from nyud.metrics.extent import BoundaryBandAccumulator, boundary_band_error


def slow_band(pred, target, widths):
    h, w = target.shape
    edge = [(i, j) for i in range(h) for j in range(w)
            if any(0 <= i + di < h and 0 <= j + dj < w and target[i + di, j + dj] != target[i, j]
                   for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)))]
    out = {}
    for width in widths:
        band = [(i, j) for i in range(h) for j in range(w)
                if edge and min(math.hypot(i - a, j - b) for a, b in edge) < width]
        out[width] = (sum(pred[p] != target[p] for p in band) / len(band)) if band else None
    return out


def test_band_hand_computed():
    target = np.zeros((1, 6), dtype=np.uint8)
    target[0, 3:] = 1
    pred = np.zeros((1, 6), dtype=np.uint8)
    pred[0, 4:] = 1   # one wrong pixel, right at the boundary
    e = boundary_band_error(pred, target, widths=(1, 2, 3))
    assert e == {1: 0.5, 2: 0.25, 3: 1 / 6}
    assert math.isnan(boundary_band_error(pred, np.zeros((1, 6), np.uint8), widths=(1,))[1])


@settings(max_examples=100, deadline=None)
@given(arrays(np.uint8, st.tuples(st.integers(1, 6), st.integers(1, 6)), elements=st.integers(0, 1)),
       st.data())
def test_band_against_slow(target, data):
    pred = data.draw(arrays(np.uint8, target.shape, elements=st.integers(0, 1)))
    widths = (1, 2, 3, 5)
    fast = boundary_band_error(pred, target, widths)
    for w, v in slow_band(pred, target, widths).items():
        assert (math.isnan(fast[w]) if v is None else fast[w] == pytest.approx(v))


def test_band_accumulator_pools_counts():
    t1 = np.array([[0, 0, 1, 1]], np.uint8)
    p1 = np.array([[0, 1, 1, 1]], np.uint8)
    acc, a, b = BoundaryBandAccumulator((1, 2)), BoundaryBandAccumulator((1, 2)), BoundaryBandAccumulator((1, 2))
    for p, t, part in ((p1, t1, a), (t1, t1, b), (1 - p1, t1, b)):
        acc.update(p, t)
        part.update(p, t)
    assert a.merge(b).compute() == acc.compute()
    # width 1: bands of 2 px each, errors 1 + 0 + 1 -> 2/6
    assert acc.compute()["boundary_band_error"]["1"] == pytest.approx(2 / 6)


def slow_at_fpr(scores, target, fpr):
    best = None
    neg = (~target).sum()
    for t in sorted(set(scores.ravel().tolist())) + [math.inf]:
        p = scores >= t
        f = (p & ~target).sum() / neg if neg else 0.0
        if f <= fpr + 1e-15:
            acc = (p == target).mean()
            tpr = (p & target).sum()
            if best is None or tpr > best[1]:
                best = (acc, tpr)
    return best[0]


@settings(max_examples=150, deadline=None)
@given(arrays(np.bool_, (12,)), arrays(np.float64, (12,), elements=st.sampled_from([0.0, 0.1, 0.5, 0.7, 1.0])),
       arrays(np.bool_, (12,)))
def test_matched_fpr_against_slow(target, scores, binary):
    res = matched_fpr_comparison(binary, scores, target)
    counts = occupancy_counts(binary, target)
    fpr = 0.0 if math.isnan(counts.fpr) else counts.fpr
    assert res["scores_accuracy"] == pytest.approx(slow_at_fpr(scores, target, fpr))
    assert res["binary_accuracy"] == pytest.approx((binary == target).mean())


def test_completion_accumulator_matches_exact_on_bin_aligned_scores():
    rng = np.random.default_rng(3)
    target = rng.random((20, 20)) < 0.4
    scores = np.clip(target * 0.3 + rng.random((20, 20)) * 0.7, 0, 1)
    scores = np.floor(scores * 100) / 100  # on the accumulator's bin edges
    binary = rng.random((20, 20)) < 0.5
    acc = CompletionAccumulator(bins=100)
    acc.update(binary, scores, target)
    exact = matched_fpr_comparison(binary, scores, target)
    out = acc.compute()
    assert out["completion_binary_accuracy"] == pytest.approx(exact["binary_accuracy"])
    assert out["completion_scores_accuracy"] == pytest.approx(exact["scores_accuracy"])
    half = CompletionAccumulator(bins=100)
    half.update(binary[:10], scores[:10], target[:10])
    other = CompletionAccumulator(bins=100)
    other.update(binary[10:], scores[10:], target[10:])
    assert half.merge(other).compute() == out
    assert accuracy_at_fpr(scores, target, 0.0).fpr == 0.0


@pytest.mark.parametrize("widths", [(0, 2), (2, -1), (1.5,), (), (float("nan"),)])
def test_band_counts_rejects_bad_widths_with_a_validation_error(widths):
    from nyud.errors import ValidationError
    from nyud.metrics.extent import band_counts

    target = np.zeros((4, 4), np.uint8)
    target[:, 2:] = 1
    with pytest.raises(ValidationError) as info:
        band_counts(target, target, widths)
    assert info.value.field == "widths"
