"""The metrics' counting path as it was before issue 12 (commit c5971c9), kept to measure against.

``make bench`` (:mod:`bench_metrics`) times the scorer's current path beside this snapshot in the
same run, so the before/after ratio does not depend on the machine's load. Only the functions
issue 12 changed are here (the joint histogram's code arithmetic and counting, and the semantic
confusion matrix); the coverage arithmetic after the histogram is unchanged and imported.
No tests in this file.
"""

from __future__ import annotations

import numpy as np

from nyud.metrics.overlap import JointHistogram

_DIRECT_CELLS = 1 << 22
_CALCHIST_MAX_PIXELS = 1 << 24


def count_codes(code: np.ndarray, nbins: int) -> np.ndarray:
    if code.dtype == np.uint16 and nbins <= 65536 and code.size < _CALCHIST_MAX_PIXELS and code.size:
        import cv2

        image = code if code.ndim == 2 else code.reshape(-1, 1)
        hist = cv2.calcHist([image], [0], None, [int(nbins)], [0, int(nbins)])
        return hist.ravel().astype(np.int64)
    return np.bincount(code.ravel(), minlength=nbins).astype(np.int64, copy=False)


def pair_counts(a, b, span_a, span_b, lo_a=0, lo_b=0):
    n = span_a * span_b
    if n <= 65536:
        code = a.astype(np.uint16)
        if lo_a:
            code -= np.uint16(lo_a % 65536)
        if span_b != 1:
            code *= np.uint16(span_b % 65536)
        code += b.astype(np.uint16, copy=False)
        if lo_b:
            code -= np.uint16(lo_b % 65536)
    else:
        code = a.astype(np.intp)
        if lo_a:
            code -= lo_a
        code *= span_b
        code += b.astype(np.intp, copy=False)
        if lo_b:
            code -= lo_b
    return count_codes(code, n).reshape(span_a, span_b)


def joint_histogram(a: np.ndarray, b: np.ndarray) -> JointHistogram:
    """The direct-table path only (the one the benchmark's frames take)."""
    fa, fb = np.asarray(a), np.asarray(b)
    lo_a, hi_a = int(fa.min()), int(fa.max())
    lo_b, hi_b = int(fb.min()), int(fb.max())
    span_a, span_b = hi_a - lo_a + 1, hi_b - lo_b + 1
    assert span_a * span_b <= max(_DIRECT_CELLS, 2 * fa.size)
    table = pair_counts(fa, fb, span_a, span_b, lo_a, lo_b)
    rows = np.flatnonzero(table.any(axis=1))
    cols = np.flatnonzero(table.any(axis=0))
    counts = table[np.ix_(rows, cols)] if (rows.size < span_a or cols.size < span_b) else table
    return JointHistogram(counts.astype(np.int64, copy=False),
                          rows.astype(np.int64) + lo_a, cols.astype(np.int64) + lo_b)


def confusion_matrix(prediction: np.ndarray, target: np.ndarray, num_classes: int) -> np.ndarray:
    prediction, target = np.asarray(prediction), np.asarray(target)
    k1 = int(num_classes) + 1
    for array in (prediction, target):
        low = 0 if array.dtype.kind in "ub" or not array.size else int(array.min())
        if array.size and (low < 0 or int(array.max()) >= k1):
            raise ValueError("label out of range")
    conf = pair_counts(target, prediction, k1, k1)
    conf[0, :] = 0
    return conf
