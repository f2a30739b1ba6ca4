"""Run-length counting of aligned label images: pixel-pair histograms in one pass.

Label images (ground truth, segmentations, semantic predictions) are piecewise constant: along a
row, a pair of images ``(a, b)`` keeps the same value pair for tens of pixels. Every count the
metrics need is a histogram of such pairs, and a histogram is unchanged when each maximal run of
equal pairs (in the flattened image, C order) is counted once with its length as weight::

    counts[(x, y)] = |{p : (a_p, b_p) = (x, y)}| = Σ_{runs r with value (x, y)} len(r)

The kernels below (compiled by numba, cached on disk) read each input image once, compare each
pixel with its left neighbour and add a run's length to its bin when the run ends: one histogram
update per run instead of one per pixel, no temporary image. They stop early (and the caller
counts per pixel with OpenCV's histogram instead) when the first ``1/PROBE_FRACTION`` of the
image changes value pair more often than :data:`MAX_CHANGE_RATE` (noise-like images, where a
branch per pixel loses to a plain histogram). Either way the counts are exact integers.

Only 8/16-bit images (what label PNGs decode to) of at least :data:`MIN_PIXELS` pixels take this
path. Loading numba costs about a second of CPU per process, more than the runs save on a few
hundred frames, so a process counts per pixel (OpenCV) until it has seen :data:`WARMUP_PIXELS`
pixels, then loads the kernels (at once if numba is already loaded). Without numba the callers
keep counting per pixel.
"""

from __future__ import annotations

import sys
from functools import lru_cache

import numpy as np

# a run-length pass beats a per-pixel histogram up to about one change per 4 pixels (measured on
# 640x480 frames); beyond that the branch per pixel mispredicts too often
MAX_CHANGE_RATE = 1 / 4
PROBE_FRACTION = 16
MIN_PIXELS = 1 << 12
# pixels a process counts per pixel before it loads the kernels (~160 frames of 640x480)
WARMUP_PIXELS = 50_000_000
_SMALL = (np.dtype(np.uint8), np.dtype(np.uint16))

OK, DENSE, OUT_OF_RANGE = 0, 1, 2


@lru_cache(maxsize=1)
def kernels():
    """The compiled kernels (``None`` without numba); imported on first use, so that importing
    the metrics does not import numba."""
    try:
        from nyud.metrics import _run_kernels
    except ImportError:  # pragma: no cover - numba is a dependency; this keeps scoring working
        return None
    return _run_kernels


_seen = 0  # pixels offered so far in this process (see WARMUP_PIXELS)


def applies(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether the run-length kernels take ``(a, b)``: C-contiguous 8/16-bit images of the same
    shape with at least :data:`MIN_PIXELS` pixels, past the warm-up, and numba available."""
    global _seen
    if not (a.dtype in _SMALL and b.dtype in _SMALL and a.size >= MIN_PIXELS
            and a.shape == b.shape and a.flags.c_contiguous and b.flags.c_contiguous):
        return False
    if _seen < WARMUP_PIXELS and kernels.cache_info().currsize == 0 and "numba" not in sys.modules:
        _seen += a.size
        return False
    return kernels() is not None


def _words(a: np.ndarray, b: np.ndarray):
    """Flat, aligned, same-width images and their 64-bit word views: ``(a, b, wa, wb, per, ones)``."""
    a, b = a.reshape(-1), b.reshape(-1)
    if a.dtype != b.dtype:  # one 8-bit, one 16-bit: widen the 8-bit one (one pass)
        a, b = a.astype(np.uint16, copy=False), b.astype(np.uint16, copy=False)
    if a.ctypes.data % 8 or b.ctypes.data % 8:  # word loads need 8-byte alignment
        a, b = a.copy(), b.copy()
    per = 8 // a.itemsize
    ones = np.uint64(0x0101010101010101 if per == 8 else 0x0001000100010001)
    m = a.size - a.size % per
    return a, b, a[:m].view(np.uint64), b[:m].view(np.uint64), per, ones


def _probe(n: int) -> tuple[int, int]:
    """``(probe, max_changes)``: stop when ``max_changes`` runs began before pixel ``probe``."""
    probe = max(1, n // PROBE_FRACTION)
    return probe, max(1, int(MAX_CHANGE_RATE * probe))


def class_confusion(labels: np.ndarray, prediction: np.ndarray, lut: np.ndarray,
                    num_classes: int) -> tuple[int, np.ndarray | None]:
    """``(status, C)``: the ``(K + 1, K + 1)`` int64 counts ``C[lut[label], prediction]`` by runs
    (``lut``: C-contiguous intp, values ``0..K``).

    ``status`` is :data:`OK`, :data:`DENSE` (the image changes too often: count per pixel
    instead) or :data:`OUT_OF_RANGE` (a label ``>= lut.size`` or a prediction ``> K``: the caller
    reports it). Row 0 is not cleared here.
    """
    k1 = int(num_classes) + 1
    table = np.zeros(k1 * k1, dtype=np.int64)
    probe, max_changes = _probe(labels.size)
    status = kernels().class_runs(*_words(labels, prediction), lut, k1, table, probe, max_changes)
    return int(status), (table.reshape(k1, k1) if status == OK else None)


def pair_table(a: np.ndarray, b: np.ndarray, lo_a: int, lo_b: int, span_a: int,
               span_b: int) -> np.ndarray | None:
    """The ``(span_a, span_b)`` int64 counts of ``(a - lo_a, b - lo_b)`` by runs, or ``None``
    when the images change too often (count per pixel instead). Values must lie in the spans."""
    table = np.zeros(span_a * span_b, dtype=np.int64)
    probe, max_changes = _probe(a.size)
    status = kernels().pair_runs(*_words(a, b), lo_a, lo_b, span_b, table, probe, max_changes)
    return table.reshape(span_a, span_b) if status == OK else None
