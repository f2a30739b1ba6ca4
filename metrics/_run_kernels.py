"""numba kernels of :mod:`nyud.metrics.runs` (imported on first use; compiled code cached on disk).

Both walk the flattened images once, keeping the current run's value pair and start, and add a
run's length to its bin when the pair changes. They read the images a 64-bit word at a time
(``wa``, ``wb``: 4 pixels of 16 bits or 8 of 8 bits; ``ones`` repeats a pixel value over a
word): a word equal to the current pair repeated is skipped with one comparison per image, and
only words holding a change are walked pixel by pixel. ``a[wa.size * per:]`` (fewer than
``per`` pixels) is walked pixel by pixel at the end.

When the ``max_changes``-th run begins before pixel ``probe`` the image changes too often for
runs to pay off: the kernel stops (status 1) and the caller counts per pixel. Status 0: done;
2: a value out of range (``class_runs`` only; the caller reports it). Every test sits in the
branch taken once per run.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True, boundscheck=False)
def class_runs(labels, prediction, wl, wp, per, ones, lut, k1, table, probe,
               max_changes):  # pragma: no cover - compiled
    """``table[lut[label] * k1 + prediction] += run length`` over runs of equal pairs."""
    n = labels.size
    top_label = lut.size - 1
    top_pred = k1 - 1
    cur_l = labels[0]
    cur_p = prediction[0]
    rep_l = np.uint64(cur_l) * ones
    rep_p = np.uint64(cur_p) * ones
    start = 0
    changes = 0
    for w in range(wl.size):
        if wl[w] == rep_l and wp[w] == rep_p:
            continue
        base = w * per
        for i in range(base, base + per):
            lab = labels[i]
            pred = prediction[i]
            if lab != cur_l or pred != cur_p:
                if cur_l > top_label or cur_p > top_pred:
                    return 2
                table[lut[cur_l] * k1 + cur_p] += i - start
                cur_l = lab
                cur_p = pred
                start = i
                changes += 1
                if changes == max_changes and i < probe:
                    return 1
        rep_l = np.uint64(cur_l) * ones
        rep_p = np.uint64(cur_p) * ones
    for i in range(wl.size * per, n):
        lab = labels[i]
        pred = prediction[i]
        if lab != cur_l or pred != cur_p:
            if cur_l > top_label or cur_p > top_pred:
                return 2
            table[lut[cur_l] * k1 + cur_p] += i - start
            cur_l = lab
            cur_p = pred
            start = i
    if cur_l > top_label or cur_p > top_pred:
        return 2
    table[lut[cur_l] * k1 + cur_p] += n - start
    return 0


@numba.njit(cache=True, nogil=True, boundscheck=False)
def pair_runs(a, b, wa, wb, per, ones, lo_a, lo_b, span_b, table, probe,
              max_changes):  # pragma: no cover - compiled
    """``table[(a - lo_a) * span_b + (b - lo_b)] += run length`` over runs of equal pairs."""
    n = a.size
    cur_a = a[0]
    cur_b = b[0]
    rep_a = np.uint64(cur_a) * ones
    rep_b = np.uint64(cur_b) * ones
    start = 0
    changes = 0
    for w in range(wa.size):
        if wa[w] == rep_a and wb[w] == rep_b:
            continue
        base = w * per
        for i in range(base, base + per):
            x = a[i]
            y = b[i]
            if x != cur_a or y != cur_b:
                table[(np.intp(cur_a) - lo_a) * span_b + (np.intp(cur_b) - lo_b)] += i - start
                cur_a = x
                cur_b = y
                start = i
                changes += 1
                if changes == max_changes and i < probe:
                    return 1
        rep_a = np.uint64(cur_a) * ones
        rep_b = np.uint64(cur_b) * ones
    for i in range(wa.size * per, n):
        x = a[i]
        y = b[i]
        if x != cur_a or y != cur_b:
            table[(np.intp(cur_a) - lo_a) * span_b + (np.intp(cur_b) - lo_b)] += i - start
            cur_a = x
            cur_b = y
            start = i
    table[(np.intp(cur_a) - lo_a) * span_b + (np.intp(cur_b) - lo_b)] += n - start
    return 0
