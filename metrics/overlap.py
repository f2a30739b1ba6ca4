"""Joint histograms of two integer label images: the one primitive every overlap metric uses.

Every region-overlap quantity (intersection, union, IoU, purity, confusion counts) is read off
the joint histogram ``H[i, j] = |{p : a_p = A_i, b_p = B_j}|`` of two label images, computed
with a single ``numpy.bincount`` over paired codes ``code_p = i(a_p) * n_b + j(b_p)``. There is
never a boolean mask per region: the cost is a few linear passes over the pixels, whatever the
number of regions.

Region ids may be any integers (negative, non-contiguous, huge): they are re-indexed to
``0..n-1`` with an offset when their range is small (the common case, O(N)), and with
``numpy.unique`` otherwise (O(N log N)).

The histogram of the codes is counted by OpenCV's ``calcHist`` when the codes fit in 16 bits
(several times faster than ``numpy.bincount`` on 16-bit data; counts are exact while the image
has fewer than 2^24 pixels, the float32 mantissa), and by ``numpy.bincount`` otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from nyud.metrics import runs

# a direct 2-D table of (range_a x range_b) cells is used while it stays this small
_DIRECT_CELLS = 1 << 22
# an offset lookup table per image is used while the id range is at most this many times N
_LOOKUP_FACTOR = 4
# the run-length table (int64, zeroed per image) is used while it stays this small
_RUN_TABLE_CELLS = 1 << 17
# calcHist counts in float32: exact below 2^24 per bin
_CALCHIST_MAX_PIXELS = 1 << 24


def count_codes(code: np.ndarray, nbins: int, lo: int = 0) -> np.ndarray:
    """Histogram ``counts[k] = |{p : code_p = lo + k}|`` (int64) of integer codes in ``[lo, lo + nbins)``."""
    return _count_codes_f32(code, nbins, lo).astype(np.int64)


def _count_codes_f32(code: np.ndarray, nbins: int, lo: int = 0) -> np.ndarray:
    """:func:`count_codes` as float32 when OpenCV counts it (exact: fewer than 2^24 pixels)."""
    if (code.dtype == np.uint16 and code.size and code.size < _CALCHIST_MAX_PIXELS
            and 0 <= lo and lo + nbins <= 65536):
        import cv2

        image = code if code.ndim == 2 else code.reshape(-1, 1)
        # uniform bins of width 1 starting at lo: bin = code - lo, computed inside calcHist
        return cv2.calcHist([image], [0], None, [int(nbins)], [int(lo), int(lo + nbins)]).ravel()
    flat = code.ravel()
    if lo:
        flat = flat.astype(np.intp) - lo
    return np.bincount(flat, minlength=nbins)[:nbins]


def pair_codes(a: np.ndarray, b: np.ndarray, span_b: int) -> np.ndarray:
    """``a * span_b + b`` as uint16, modulo 2^16 (exact when the true value is below 2^16).

    Two passes over the pixels (a fused multiply-cast, an in-place add), whatever the input
    integer types: wrapping arithmetic gives the exact code whenever it fits in 16 bits.
    """
    code = np.multiply(a, np.uint16(span_b % 65536), dtype=np.uint16, casting="unsafe")
    np.add(code, b, out=code, casting="unsafe")
    return code


def pair_counts(a: np.ndarray, b: np.ndarray, span_a: int, span_b: int,
                lo_a: int = 0, lo_b: int = 0, *, as_float: bool = False) -> np.ndarray:
    """``(span_a, span_b)`` int64 table of pixel counts of ``(a - lo_a, b - lo_b)`` pairs.

    Values must lie in ``[lo_a, lo_a + span_a)`` and ``[lo_b, lo_b + span_b)``. The paired code
    ``a * span_b + b`` is computed in 16-bit arithmetic when the table fits in 2^16 cells, and
    the offset ``lo_a * span_b + lo_b`` is subtracted by the histogram's range (no pass) when
    the unshifted code fits in 16 bits, else in modular 16-bit arithmetic (exact, one pass).
    ``as_float=True`` returns OpenCV's float32 counts when it counted them (exact integers:
    callers that only sum and compare them skip a conversion).
    """
    n = span_a * span_b
    offset = lo_a * span_b + lo_b
    if n <= 65536:
        code = pair_codes(a, b, span_b)
        if 0 <= offset and offset + n <= 65536 and lo_a >= 0 and lo_b >= 0:
            counts = _count_codes_f32(code, n, offset)
        else:
            code -= np.uint16(offset % 65536)
            counts = _count_codes_f32(code, n)
    else:
        code = a.astype(np.intp)
        if lo_a:
            code -= lo_a
        code *= span_b
        code += b.astype(np.intp, copy=False)
        if lo_b:
            code -= lo_b
        counts = np.bincount(code.ravel(), minlength=n)
    if not as_float or counts.dtype != np.float32:
        counts = counts.astype(np.int64, copy=False)
    return counts.reshape(span_a, span_b)


def lookup_uint16(table: np.ndarray, image: np.ndarray) -> np.ndarray:
    """``table[image]`` for a 2^16-entry uint16 ``table`` and non-negative integer labels < 2^16.

    OpenCV 5's ``LUT`` on a 16-bit image is one pass without index conversion (about 2x
    ``numpy.take``, which converts the indices to ``intp`` first); older OpenCV takes numpy.
    """
    image = np.ascontiguousarray(image)
    if image.dtype != np.uint16:
        image = image.astype(np.uint16)
    if image.ndim == 2 and image.size and _cv2_lut16():
        import cv2

        return cv2.LUT(image, table.reshape(1, -1))
    return np.take(table, image, mode="clip")


@lru_cache(maxsize=1)
def _cv2_lut16() -> bool:
    """Whether this OpenCV's ``LUT`` maps 16-bit images (OpenCV >= 5)."""
    import cv2

    try:
        probe = cv2.LUT(np.array([[0, 65535]], np.uint16), np.arange(65536, dtype=np.uint16).reshape(1, -1))
    except cv2.error:
        return False
    return bool(np.array_equal(probe, [[0, 65535]]))


@dataclass(frozen=True)
class JointHistogram:
    """Pixel counts of every pair of ids present in two aligned label images.

    Attributes
    ----------
    counts
        ``(n_a, n_b)`` int64: ``counts[i, j]`` = number of pixels with ``a == a_ids[i]`` and
        ``b == b_ids[j]``.
    a_ids, b_ids
        Sorted int64 ids present in ``a`` and ``b`` (every row/column has at least one pixel).
    """

    counts: np.ndarray
    a_ids: np.ndarray
    b_ids: np.ndarray

    @property
    def a_sizes(self) -> np.ndarray:
        """Pixels per ``a`` id (row sums)."""
        return self.counts.sum(axis=1)

    @property
    def b_sizes(self) -> np.ndarray:
        """Pixels per ``b`` id (column sums)."""
        return self.counts.sum(axis=0)

    def row(self, a_id: int) -> int | None:
        """Row index of id ``a_id``, or None if absent."""
        k = int(np.searchsorted(self.a_ids, a_id))
        return k if k < self.a_ids.size and self.a_ids[k] == a_id else None

    def col(self, b_id: int) -> int | None:
        """Column index of id ``b_id``, or None if absent."""
        k = int(np.searchsorted(self.b_ids, b_id))
        return k if k < self.b_ids.size and self.b_ids[k] == b_id else None


def _as_int(x: np.ndarray, name: str) -> np.ndarray:
    x = np.asarray(x)
    if x.dtype.kind == "b":
        x = x.view(np.uint8)
    if x.dtype.kind not in "iu":
        raise TypeError(f"{name} must be an integer label image, got dtype {x.dtype}")
    if x.dtype == np.uint64:
        if x.size and int(x.max()) > np.iinfo(np.int64).max:
            raise ValueError(f"{name} has ids beyond the int64 range")
        x = x.astype(np.int64)
    return x


def _min_max(x: np.ndarray) -> tuple[int, int]:
    """``(min, max)`` of a non-empty integer array; one pass (OpenCV) for 8/16-bit images."""
    if x.dtype in (np.uint8, np.uint16) and x.ndim == 2 and x.flags.c_contiguous:
        import cv2

        low, high, _, _ = cv2.minMaxLoc(x)
        return int(low), int(high)
    return int(x.min()), int(x.max())


_SMALL = (np.dtype(np.uint8), np.dtype(np.uint16))


def _present(x: np.ndarray, lo: int, span: int) -> np.ndarray:
    """The ids present in an 8/16-bit image with values in ``[lo, lo + span)`` (one histogram)."""
    code = x if x.dtype == np.uint16 else x.astype(np.uint16)
    return np.flatnonzero(_count_codes_f32(code, span, lo) > 0).astype(np.int64) + lo


def _renumber(x: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """``x`` with each id of ``ids`` (sorted, all present) replaced by its index (uint16)."""
    table = np.zeros(65536, dtype=np.uint16)
    table[ids] = np.arange(ids.size, dtype=np.uint16)
    return lookup_uint16(table, x)


def _compact(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Re-index ``x`` to ``0..n-1`` in id order; returns ``(index, ids)``."""
    if x.size == 0:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.int64)
    lo, hi = int(x.min()), int(x.max())
    span = hi - lo + 1
    if span <= max(_LOOKUP_FACTOR * x.size, 1 << 16):
        shifted = x.astype(np.intp) - lo if lo else x.astype(np.intp, copy=False)
        present = np.bincount(shifted, minlength=span) > 0
        table = np.cumsum(present, dtype=np.intp) - 1
        ids = np.flatnonzero(present).astype(np.int64) + lo
        return table[shifted], ids
    ids, index = np.unique(x.astype(np.int64, copy=False), return_inverse=True)
    return index.astype(np.intp, copy=False), ids


def joint_histogram(a: np.ndarray, b: np.ndarray) -> JointHistogram:
    """Joint pixel histogram of two label images of the same shape (see the module docstring).

    Parameters
    ----------
    a, b
        Integer (or boolean) arrays of equal shape; any integer ids.

    Returns
    -------
    JointHistogram
        Rows are the ids of ``a``, columns those of ``b``, both sorted.
    """
    if np.shape(a) != np.shape(b):
        raise ValueError(f"label images differ in shape: {np.shape(a)} vs {np.shape(b)}")
    fa, fb = _as_int(a, "a"), _as_int(b, "b")
    if fa.size == 0:
        z = np.zeros(0, dtype=np.int64)
        return JointHistogram(np.zeros((0, 0), dtype=np.int64), z, z)
    lo_a, hi_a = _min_max(fa)
    lo_b, hi_b = _min_max(fb)
    span_a, span_b = hi_a - lo_a + 1, hi_b - lo_b + 1
    if span_a * span_b > 65536 and fa.dtype in _SMALL and fb.dtype in _SMALL and fa.ndim == 2:
        # 8/16-bit ids too spread for 16-bit pair codes (e.g. label * (instances + 1) + instance):
        # renumber one side's (or both sides') present ids 0..n-1 with one histogram and one
        # 16-bit table lookup, then count 16-bit pair codes
        ids_a = _present(fa, lo_a, span_a)
        if ids_a.size * span_b <= 65536:
            table = pair_counts(_renumber(fa, ids_a), fb, ids_a.size, span_b, 0, lo_b, as_float=True)
            cols = np.flatnonzero(table.any(axis=0))
            counts = table[:, cols] if cols.size < span_b else table
            return JointHistogram(counts.astype(np.int64), ids_a, cols.astype(np.int64) + lo_b)
        ids_b = _present(fb, lo_b, span_b)
        if span_a * ids_b.size <= 65536:
            table = pair_counts(fa, _renumber(fb, ids_b), span_a, ids_b.size, lo_a, 0, as_float=True)
            rows = np.flatnonzero(table.any(axis=1))
            counts = table[rows] if rows.size < span_a else table
            return JointHistogram(counts.astype(np.int64), rows.astype(np.int64) + lo_a, ids_b)
        if ids_a.size * ids_b.size <= 65536:
            table = pair_counts(_renumber(fa, ids_a), _renumber(fb, ids_b), ids_a.size, ids_b.size,
                                as_float=True)
            return JointHistogram(table.astype(np.int64), ids_a, ids_b)
    if span_a * span_b <= max(_DIRECT_CELLS, 2 * fa.size):
        # fast path: one table indexed by the shifted ids, empty rows/columns dropped after;
        # counted by runs of equal pairs (one pass) when the images are piecewise constant
        table = None
        if span_a * span_b <= _RUN_TABLE_CELLS and runs.applies(fa, fb):
            table = runs.pair_table(fa, fb, lo_a, lo_b, span_a, span_b)
        if table is None:
            table = pair_counts(fa, fb, span_a, span_b, lo_a, lo_b, as_float=True)
        rows = np.flatnonzero(table.any(axis=1))
        cols = np.flatnonzero(table.any(axis=0))
        counts = table
        if rows.size < span_a:
            counts = counts.take(rows, axis=0)
        if cols.size < span_b:
            counts = counts.take(cols, axis=1)
        return JointHistogram(counts.astype(np.int64, copy=False),
                              rows.astype(np.int64) + lo_a, cols.astype(np.int64) + lo_b)
    ia, a_ids = _compact(fa.ravel())
    ib, b_ids = _compact(fb.ravel())
    n_a, n_b = a_ids.size, b_ids.size
    if n_a * n_b <= max(_DIRECT_CELLS, 2 * fa.size):
        counts = pair_counts(ia, ib, n_a, n_b)
        return JointHistogram(counts, a_ids, b_ids)
    # very many regions on both sides: count only the pairs that occur
    pairs, seen = np.unique(ia.astype(np.int64) * n_b + ib, return_counts=True)
    counts = np.zeros((n_a, n_b), dtype=np.int64)
    counts[pairs // n_b, pairs % n_b] = seen
    return JointHistogram(counts, a_ids, b_ids)


def iou_matrix(hist: JointHistogram) -> np.ndarray:
    """Overlap (thesis eq. 5.14) of every row region with every column region.

    ``IoU[i, j] = |A_i ∩ B_j| / (|A_i| + |B_j| - |A_i ∩ B_j|)``, float64.
    """
    inter = hist.counts.astype(np.float64)
    union = hist.a_sizes[:, None] + hist.b_sizes[None, :] - hist.counts
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(union > 0, inter / np.maximum(union, 1), 0.0)
    return out
