"""Run-length counting (nyud.metrics.runs): hand-computed runs, and the same counts as counting
pixel by pixel (collections.Counter) on piecewise-constant, noisy, odd-sized and mixed-width
images, through joint_histogram, ClassSet.confusion and confusion_matrix."""

from __future__ import annotations

import collections

import numpy as np
import pytest

import nyud.metrics.runs as runs
from nyud.errors import ValidationError
from nyud.metrics.classsets import ClassSet
from nyud.metrics.overlap import joint_histogram
from nyud.metrics.semantic import confusion_matrix


@pytest.fixture
def kernels_always(monkeypatch):
    """Every image takes the run-length kernels (no warm-up, no minimum size)."""
    monkeypatch.setattr(runs, "WARMUP_PIXELS", 0)
    monkeypatch.setattr(runs, "MIN_PIXELS", 1)
    assert runs.kernels() is not None


def counted(a, b):
    return collections.Counter(zip(a.ravel().tolist(), b.ravel().tolist()))


def as_dict(hist):
    return {(int(x), int(y)): int(hist.counts[i, j]) for i, x in enumerate(hist.a_ids)
            for j, y in enumerate(hist.b_ids) if hist.counts[i, j]}


def test_hand_computed_runs(kernels_always):
    # flattened pairs: (1,5) (1,5) | (2,5) | (2,7) (2,7) | (3,7) ; second row continues the run
    a = np.array([[1, 1, 2, 2, 2, 3], [3, 3, 3, 3, 1, 1]], np.uint16)
    b = np.array([[5, 5, 5, 7, 7, 7], [7, 7, 7, 7, 5, 5]], np.uint16)
    table = runs.pair_table(a, b, 1, 5, 3, 3)
    # rows a = 1, 2, 3; columns b = 5, 6, 7
    assert table.tolist() == [[4, 0, 0], [1, 0, 2], [0, 0, 5]]
    h = joint_histogram(a, b)
    assert h.a_ids.tolist() == [1, 2, 3] and h.b_ids.tolist() == [5, 7]
    assert h.counts.tolist() == [[4, 0], [1, 2], [0, 5]]


def piecewise(rng, shape, ids, run, dtype):
    """Rows of random runs of mean length ``run`` over ``ids``."""
    n = shape[0] * shape[1]
    lengths = rng.geometric(1 / run, n)
    values = rng.choice(ids, lengths.size)
    return np.repeat(values, lengths)[:n].reshape(shape).astype(dtype)


@pytest.mark.parametrize("dtypes", [(np.uint16, np.uint16), (np.uint8, np.uint16), (np.uint8, np.uint8)])
@pytest.mark.parametrize("shape", [(48, 64), (37, 61)])  # 61 x 37: a tail of pixels after the words
def test_same_counts_as_counting_pixels(kernels_always, dtypes, shape):
    rng = np.random.default_rng(3)
    for run in (1.5, 6, 40):  # noisy (falls back to per-pixel counting), short and long runs
        a = piecewise(rng, shape, np.r_[0, rng.integers(1, 250, 12)], run, dtypes[0])
        b = piecewise(rng, shape, rng.integers(3, 250, 30), run, dtypes[1])
        h = joint_histogram(a, b)
        assert as_dict(h) == dict(counted(a, b)) and h.counts.dtype == np.int64
        assert h.a_ids.tolist() == sorted(set(a.ravel().tolist()))
        # an unaligned view (odd byte offset): copied, same counts
        ua, ub = a.ravel()[1:1 + 40 * 50].reshape(40, 50), b.ravel()[1:1 + 40 * 50].reshape(40, 50)
        assert as_dict(joint_histogram(ua, ub)) == dict(counted(ua, ub))


def test_confusion_through_a_class_set(kernels_always):
    rng = np.random.default_rng(4)
    lut = np.array([0, 2, 0, 1, 2, 3, 3], np.uint16)  # 6 dataset labels -> 3 classes (2 unmapped)
    cs = ClassSet("toy", ("x", "y", "z"), lut)
    for run in (1.2, 9):
        labels = piecewise(rng, (40, 64), np.arange(7), run, np.uint16)
        pred = piecewise(rng, (40, 64), np.arange(4), run, np.uint8)
        expected = np.zeros((4, 4), np.int64)
        for (g, p), c in counted(labels, pred).items():
            if lut[g]:
                expected[lut[g], p] += c
        assert cs.confusion(pred, labels).tolist() == expected.tolist()
        plain = confusion_matrix(pred, lut[labels], 3)
        assert plain.tolist() == expected.tolist()


def test_out_of_range_values_are_reported_on_the_run_path(kernels_always):
    cs = ClassSet("toy", ("x", "y"), np.array([0, 2, 1], np.uint16))  # not the identity
    labels = np.ones((64, 64), np.uint16)
    pred = np.ones((64, 64), np.uint16)
    pred[-1, -1] = 3  # the last run: checked after the walk
    with pytest.raises(ValidationError) as err:
        cs.confusion(pred, labels)
    assert err.value.field == "prediction"
    pred[-1, -1] = 1
    labels[10, :5] = 9  # beyond the vocabulary, mid-image
    with pytest.raises(ValidationError) as err:
        cs.confusion(pred, labels)
    assert err.value.field == "labels"
    with pytest.raises(ValidationError, match="out of range"):
        confusion_matrix(pred, labels, 2)


def test_warm_up_counts_per_pixel_first(monkeypatch):
    """Before WARMUP_PIXELS pixels a process does not load numba (the same counts either way)."""
    monkeypatch.setattr(runs, "WARMUP_PIXELS", 10**12)
    monkeypatch.setattr(runs, "_seen", 0)
    monkeypatch.setattr(runs.sys, "modules", {k: v for k, v in runs.sys.modules.items() if k != "numba"})
    runs.kernels.cache_clear()
    a = np.zeros((128, 128), np.uint16)
    try:
        assert not runs.applies(a, a) and runs._seen == a.size
    finally:
        runs.kernels.cache_clear()
