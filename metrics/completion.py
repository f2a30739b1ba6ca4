"""Scene completion: occupancy accuracy at a matched false-positive rate (thesis section 8.5.2).

The thesis compares a method that outputs a *binary* occupancy (occupied / free per voxel or
cell) with one that outputs a *score map*: the score map is thresholded so that its
false-positive rate matches the binary method's, and the two accuracies are compared
(Table 8.1).

For binary predictions ``ŷ`` against occupancy ``y`` over the evaluated cells (``mask``)::

    FPR      = FP / (FP + TN)          TPR = TP / (TP + FN)
    accuracy = (TP + TN) / (TP + TN + FP + FN)

A score map is thresholded as ``ŷ = score >= t``; at a matched FPR ``f`` the threshold is the
lowest ``t`` among the scores with ``FPR(t) <= f`` (the most detections without exceeding the
binary method's false-positive rate; ties at a score are kept together, no interpolation).

The accumulator pools integer counts over images: the binary method's confusion counts, and the
score map's positives and negatives in ``bins`` equal bins of ``[0, 1]`` (thresholds at bin
edges), so merging is exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.errors import ValidationError

# ---------------------------------------------------------------------------- voxel frame
#: the camera-aligned voxel grid of the ``completion`` task (docs/metrics.md): registered RGB
#: camera coordinates (x right, y down, z forward, metres), 5 cm voxels
VOXEL_SIZE = 0.05
#: array shape (Z, Y, X): index [k, j, i]
GRID_SHAPE = (128, 96, 128)
#: the corner of voxel [0, 0, 0] (x, y, z) in metres: x in [-3.2, 3.2), y in [-2.4, 2.4),
#: z in [0.3, 6.7)
GRID_ORIGIN = (-3.2, -2.4, 0.3)


def voxel_centres() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre coordinates ``(x_i, y_j, z_k)`` of the grid's voxels along each axis (metres).

    Voxel ``[k, j, i]`` has centre ``(x_i, y_j, z_k)`` with ``x_i = -3.2 + (i + 0.5) * 0.05``,
    ``y_j = -2.4 + (j + 0.5) * 0.05``, ``z_k = 0.3 + (k + 0.5) * 0.05``.
    """
    z, y, x = (GRID_ORIGIN[a] + (np.arange(n) + 0.5) * VOXEL_SIZE
               for a, n in ((2, GRID_SHAPE[0]), (1, GRID_SHAPE[1]), (0, GRID_SHAPE[2])))
    return x, y, z


def voxel_index(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(index (N, 3) as [k, j, i], inside (N,))`` of camera-frame points ``(N, 3)`` (x, y, z)."""
    points = np.asarray(points, dtype=np.float64)
    ijk = np.floor((points - np.asarray(GRID_ORIGIN)) / VOXEL_SIZE).astype(np.int64)
    shape_xyz = np.array(GRID_SHAPE[::-1])
    inside = np.all((ijk >= 0) & (ijk < shape_xyz), axis=1)
    return ijk[:, ::-1], inside


@dataclass(frozen=True)
class OccupancyCounts:
    tp: int = 0
    fp: int = 0
    tn: int = 0
    fn: int = 0

    def __add__(self, other: OccupancyCounts) -> OccupancyCounts:
        return OccupancyCounts(self.tp + other.tp, self.fp + other.fp, self.tn + other.tn,
                               self.fn + other.fn)

    @property
    def fpr(self) -> float:
        n = self.fp + self.tn
        return self.fp / n if n else float("nan")

    @property
    def tpr(self) -> float:
        p = self.tp + self.fn
        return self.tp / p if p else float("nan")

    @property
    def accuracy(self) -> float:
        total = self.tp + self.fp + self.tn + self.fn
        return (self.tp + self.tn) / total if total else float("nan")


def _cells(x: np.ndarray, mask: np.ndarray | None, name: str) -> np.ndarray:
    x = np.asarray(x)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != x.shape:
            raise ValidationError("mask and data differ in shape", field="mask", expected=x.shape,
                                  got=mask.shape)
        return x[mask]
    return x.ravel()


def occupancy_counts(prediction: np.ndarray, target: np.ndarray,
                     mask: np.ndarray | None = None) -> OccupancyCounts:
    """Confusion counts of a binary occupancy prediction over the cells in ``mask``."""
    if np.shape(prediction) != np.shape(target):
        raise ValidationError("prediction and target differ in shape", field="prediction",
                              expected=np.shape(target), got=np.shape(prediction))
    p = _cells(prediction, mask, "prediction").astype(bool)
    t = _cells(target, mask, "target").astype(bool)
    tp = int(np.count_nonzero(p & t))
    fp = int(np.count_nonzero(p & ~t))
    fn = int(np.count_nonzero(~p & t))
    return OccupancyCounts(tp, fp, int(p.size) - tp - fp - fn, fn)


@dataclass(frozen=True)
class MatchedResult:
    """A score map thresholded at a target false-positive rate."""

    threshold: float
    counts: OccupancyCounts

    @property
    def accuracy(self) -> float:
        return self.counts.accuracy

    @property
    def fpr(self) -> float:
        return self.counts.fpr

    @property
    def tpr(self) -> float:
        return self.counts.tpr


def accuracy_at_fpr(scores: np.ndarray, target: np.ndarray, fpr: float,
                    mask: np.ndarray | None = None) -> MatchedResult:
    """Threshold ``scores`` at the largest detection set whose FPR is at most ``fpr`` (exact)."""
    if np.shape(scores) != np.shape(target):
        raise ValidationError("scores and target differ in shape", field="scores",
                              expected=np.shape(target), got=np.shape(scores))
    s = _cells(scores, mask, "scores").astype(np.float64)
    if np.isnan(s).any():
        raise ValidationError("scores contain NaN", field="scores", expected="finite", got="NaN")
    t = _cells(target, mask, "target").astype(bool)
    order = np.argsort(-s, kind="stable")
    s_sorted, t_sorted = s[order], t[order]
    # candidate cut after the last cell of each distinct score value (ties stay together)
    last = np.flatnonzero(np.r_[s_sorted[1:] != s_sorted[:-1], True])
    tp = np.cumsum(t_sorted)[last]
    fp = np.cumsum(~t_sorted)[last]
    pos, neg = int(t.sum()), int((~t).sum())
    rates = fp / neg if neg else np.zeros(last.size)
    ok = np.flatnonzero(rates <= fpr + 1e-15)
    if ok.size == 0:  # not even the highest score fits: predict nothing
        return MatchedResult(float("inf"), OccupancyCounts(0, 0, neg, pos))
    k = ok[-1]
    c = OccupancyCounts(int(tp[k]), int(fp[k]), neg - int(fp[k]), pos - int(tp[k]))
    return MatchedResult(float(s_sorted[last[k]]), c)


def matched_fpr_comparison(binary_prediction: np.ndarray, scores: np.ndarray, target: np.ndarray,
                           mask: np.ndarray | None = None) -> dict:
    """Accuracy of a binary method and of a score map at the binary method's FPR (Table 8.1)."""
    binary = occupancy_counts(binary_prediction, target, mask)
    matched = accuracy_at_fpr(scores, target, binary.fpr if not np.isnan(binary.fpr) else 0.0, mask)
    return {"fpr": binary.fpr, "binary_accuracy": binary.accuracy, "binary_tpr": binary.tpr,
            "scores_accuracy": matched.accuracy, "scores_fpr": matched.fpr,
            "scores_tpr": matched.tpr, "scores_threshold": matched.threshold}


class CompletionAccumulator:
    """Pooled matched-FPR comparison over images (integer counts; exact ``merge``)."""

    def __init__(self, bins: int = 1000) -> None:
        self.bins = int(bins)
        self.binary = OccupancyCounts()
        self.pos_hist = np.zeros(self.bins, dtype=np.int64)
        self.neg_hist = np.zeros(self.bins, dtype=np.int64)
        self.images = 0

    def update(self, binary_prediction: np.ndarray, scores: np.ndarray, target: np.ndarray,
               mask: np.ndarray | None = None) -> None:
        self.binary = self.binary + occupancy_counts(binary_prediction, target, mask)
        s = _cells(scores, mask, "scores").astype(np.float64)
        if s.size and (np.isnan(s).any() or s.min() < 0 or s.max() > 1):
            raise ValidationError("scores must lie in [0, 1]", field="scores", expected="[0, 1]",
                                  got=f"{np.nanmin(s)}..{np.nanmax(s)}")
        t = _cells(target, mask, "target").astype(bool)
        b = np.minimum((s * self.bins).astype(np.int64), self.bins - 1)
        self.pos_hist += np.bincount(b[t], minlength=self.bins)
        self.neg_hist += np.bincount(b[~t], minlength=self.bins)
        self.images += 1

    def merge(self, other: CompletionAccumulator) -> CompletionAccumulator:
        if other.bins != self.bins:
            raise ValueError("cannot merge completion accumulators with different bins")
        self.binary = self.binary + other.binary
        self.pos_hist += other.pos_hist
        self.neg_hist += other.neg_hist
        self.images += other.images
        return self

    def compute(self) -> dict:
        fpr = self.binary.fpr
        target_fpr = 0.0 if np.isnan(fpr) else fpr
        # detections "score >= edge_k" for k = bins-1 .. 0: cumulative from the top bin down
        tp = np.cumsum(self.pos_hist[::-1])
        fp = np.cumsum(self.neg_hist[::-1])
        pos, neg = int(self.pos_hist.sum()), int(self.neg_hist.sum())
        rates = fp / neg if neg else np.zeros(self.bins)
        ok = np.flatnonzero(rates <= target_fpr + 1e-15)
        if ok.size:
            k = int(ok[-1])
            counts = OccupancyCounts(int(tp[k]), int(fp[k]), neg - int(fp[k]), pos - int(tp[k]))
            threshold = (self.bins - 1 - k) / self.bins
        else:
            counts, threshold = OccupancyCounts(0, 0, neg, pos), float("inf")
        def num(v):
            return None if np.isnan(v) else float(v)
        return {"completion_fpr": num(fpr), "completion_binary_accuracy": num(self.binary.accuracy),
                "completion_scores_accuracy": num(counts.accuracy),
                "completion_scores_fpr": num(counts.fpr), "completion_scores_threshold": threshold}


class ScoreHistogram:
    """Pooled positives and negatives of score maps in ``bins`` equal bins of ``[0, 1]``.

    Integer counts (exact ``merge``); a threshold ``t`` at a bin edge detects the cells with
    ``score >= t`` (scores are binned by ``floor(score * bins)``, 1.0 in the top bin).
    """

    def __init__(self, bins: int = 1000) -> None:
        self.bins = int(bins)
        self.pos = np.zeros(self.bins, dtype=np.int64)
        self.neg = np.zeros(self.bins, dtype=np.int64)

    def update(self, scores: np.ndarray, target: np.ndarray, mask: np.ndarray | None = None) -> None:
        s = _cells(scores, mask, "scores").astype(np.float64)
        if s.size and (np.isnan(s).any() or s.min() < 0 or s.max() > 1):
            raise ValidationError("scores must lie in [0, 1]", field="scores", expected="[0, 1]",
                                  got=f"{np.nanmin(s)}..{np.nanmax(s)}")
        t = _cells(target, mask, "target").astype(bool)
        b = np.minimum((s * self.bins).astype(np.int64), self.bins - 1)
        self.pos += np.bincount(b[t], minlength=self.bins)
        self.neg += np.bincount(b[~t], minlength=self.bins)

    def merge(self, other: ScoreHistogram) -> ScoreHistogram:
        if other.bins != self.bins:
            raise ValueError("cannot merge score histograms with different bins")
        self.pos += other.pos
        self.neg += other.neg
        return self

    def counts_at(self, threshold: float) -> OccupancyCounts:
        """Confusion counts of ``score >= threshold`` (threshold rounded down to a bin edge)."""
        k = min(max(int(np.floor(threshold * self.bins)), 0), self.bins)
        tp, fp = int(self.pos[k:].sum()), int(self.neg[k:].sum())
        return OccupancyCounts(tp, fp, int(self.neg.sum()) - fp, int(self.pos.sum()) - tp)

    def at_fpr(self, fpr: float) -> tuple[float, OccupancyCounts]:
        """The lowest bin-edge threshold whose FPR is at most ``fpr``, and its counts."""
        tp = np.cumsum(self.pos[::-1])
        fp = np.cumsum(self.neg[::-1])
        pos, neg = int(self.pos.sum()), int(self.neg.sum())
        rates = fp / neg if neg else np.zeros(self.bins)
        ok = np.flatnonzero(rates <= fpr + 1e-15)
        if not ok.size:
            return float("inf"), OccupancyCounts(0, 0, neg, pos)
        k = int(ok[-1])
        return ((self.bins - 1 - k) / self.bins,
                OccupancyCounts(int(tp[k]), int(fp[k]), neg - int(fp[k]), pos - int(tp[k])))
