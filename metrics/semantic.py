"""Semantic segmentation: confusion matrix, class accuracy, pixel accuracy, IoU.

Conventions
-----------
- Labels are ``1..K`` (the dataset vocabulary); ground-truth ``0`` is *unlabelled* and those
  pixels are ignored entirely.
- A prediction of ``0`` means "left unpredicted". By default (``unpredicted="error"``) such a
  pixel counts in its ground-truth class's row as an error; the NYU reference code
  (ECCV'12 ``eval_seg.m``, nyu-formats.md section 12) instead evaluates only pixels with
  ``gt > 0 and pred > 0``: ``unpredicted="drop"`` reproduces it.
- Counts are int64, so accumulating and merging over any number of images is exact.

The confusion matrix ``C`` is ``(K + 1, K + 1)``, indexed by label value: row = ground truth,
column = prediction. Row 0 is always zero (unlabelled ground truth is ignored); column 0 counts
unpredicted pixels.

Formulas (per class ``k``, over the evaluated pixels; ``r_k`` = row sum including column 0 in
"error" mode, excluding it in "drop" mode; ``c_k`` = column sum):

- class accuracy (the "mean diagonal" of the row-normalised confusion matrix, thesis
  Tables 5.3 and 7.4): ``mean_k C[k,k] / r_k`` over the classes *present in the ground truth*
  being scored (``class_mean="present"``, the default, one rule for an image and for a pooled
  split: classes with ground-truth pixels, whether predicted or not), so that a perfect
  prediction scores 1; ``class_mean="all"`` is NYU's ``normalize_conf_mat`` + mean diagonal
  over all ``K`` classes, an absent class counting 0 (``--nyu-compat``);
- pixel accuracy: ``Σ_k C[k,k] / Σ_k r_k``;
- IoU: ``C[k,k] / (r_k + c_k - C[k,k])``; mean IoU over the classes whose union is non-empty;
  frequency-weighted IoU ``Σ_k (r_k / Σ r) IoU_k``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.errors import ValidationError
from nyud.metrics import runs
from nyud.metrics.overlap import pair_counts

UNPREDICTED_MODES = ("error", "drop")


def _check_mode(unpredicted: str) -> None:
    if unpredicted not in UNPREDICTED_MODES:
        raise ValueError(f"unpredicted must be one of {UNPREDICTED_MODES}, got {unpredicted!r}")


def confusion_matrix(prediction: np.ndarray, target: np.ndarray, num_classes: int) -> np.ndarray:
    """The ``(K + 1, K + 1)`` int64 confusion matrix of one image (see the module docstring).

    Parameters
    ----------
    prediction
        Integer label image, values ``0..K`` (0 = unpredicted).
    target
        Integer ground-truth label image, values ``0..K`` (0 = unlabelled, ignored).
    num_classes
        ``K``.

    Raises
    ------
    ValidationError
        Shapes differ or a value is outside ``0..K``.
    """
    prediction, target = np.asarray(prediction), np.asarray(target)
    if prediction.shape != target.shape:
        raise ValidationError("prediction and ground truth differ in size", field="prediction",
                              expected=target.shape, got=prediction.shape)
    k1 = int(num_classes) + 1
    if runs.applies(target, prediction):
        # runs of equal (target, prediction) pairs, one pass, values checked once per run
        status, conf = runs.class_confusion(target, prediction, np.arange(k1), k1 - 1)
        if status == runs.OK:
            conf[0, :] = 0  # unlabelled ground truth is ignored
            return conf
    for name, array in (("prediction", prediction), ("target", target)):
        if array.dtype.kind not in "iub":
            raise ValidationError("labels must be integers", field=name, expected="integer dtype",
                                  got=str(array.dtype))
        low = 0 if array.dtype.kind in "ub" or not array.size else int(array.min())
        if array.size and (low < 0 or int(array.max()) >= k1):
            raise ValidationError("label out of range", field=name, expected=f"0..{k1 - 1}",
                                  got=f"{int(array.min())}..{int(array.max())}")
    conf = pair_counts(target, prediction, k1, k1)  # one joint histogram
    conf[0, :] = 0  # unlabelled ground truth is ignored
    return conf


@dataclass(frozen=True)
class SemanticScores:
    """Scores computed from one confusion matrix (of an image or a whole split)."""

    class_accuracy: float
    pixel_accuracy: float
    mean_iou: float
    fw_iou: float
    per_class_accuracy: np.ndarray
    per_class_iou: np.ndarray
    confusion: np.ndarray
    unpredicted: str

    def to_dict(self, *, with_confusion: bool = True) -> dict:
        """Result keys of docs/ARCHITECTURE.md (NaN becomes None, for JSON)."""
        out = {
            "class_accuracy": _num(self.class_accuracy),
            "pixel_accuracy": _num(self.pixel_accuracy),
            "mean_iou": _num(self.mean_iou),
            "fw_iou": _num(self.fw_iou),
        }
        if with_confusion:
            out["per_class_accuracy"] = [_num(v) for v in self.per_class_accuracy]
            out["per_class_iou"] = [_num(v) for v in self.per_class_iou]
            # rows = ground truth 1..K, columns = prediction 1..K; unpredicted pixels separately
            out["confusion"] = self.confusion[1:, 1:].tolist()
            out["unpredicted_pixels"] = self.confusion[1:, 0].tolist()
        return out


def _num(value: float) -> float | None:
    value = float(value)
    return None if np.isnan(value) else value


CLASS_MEANS = ("all", "present")


def scores_from_confusion(confusion: np.ndarray, unpredicted: str = "error", *,
                          class_mean: str = "present") -> SemanticScores:
    """Class accuracy, pixel accuracy, IoU from a ``(K+1, K+1)`` confusion matrix.

    See the module docstring for the formulas. Scores of an empty evaluation are NaN.

    ``class_mean="present"`` (default): class accuracy is the mean over the classes with
    ground-truth pixels in ``confusion`` (row total including the unpredicted column > 0).
    ``class_mean="all"`` (NYU ``eval_seg.m`` + ``normalize_conf_mat.m``): the mean over all
    ``K`` classes, an empty row counting 0. ``per_class_accuracy`` is the same either way
    (0 for empty rows).

    Examples
    --------
    >>> import numpy as np
    >>> conf = confusion_matrix(np.array([1, 1, 2]), np.array([1, 1, 2]), 40)
    >>> scores_from_confusion(conf).class_accuracy, scores_from_confusion(conf, class_mean="all").class_accuracy
    (1.0, 0.05)
    """
    _check_mode(unpredicted)
    if class_mean not in CLASS_MEANS:
        raise ValueError(f"class_mean must be one of {CLASS_MEANS}, got {class_mean!r}")
    conf = np.asarray(confusion, dtype=np.int64)
    body = conf[1:, 1:]
    tp = np.diag(body).astype(np.float64)
    rows = body.sum(axis=1) + (conf[1:, 0] if unpredicted == "error" else 0)
    cols = body.sum(axis=0)
    total = rows.sum()
    with np.errstate(invalid="ignore", divide="ignore"):
        per_class = np.where(rows > 0, tp / np.maximum(rows, 1), 0.0)
        union = rows + cols - tp
        iou = np.where(union > 0, tp / np.maximum(union, 1), np.nan)
    if total == 0:
        nan = float("nan")
        return SemanticScores(nan, nan, nan, nan, per_class, iou, conf, unpredicted)
    in_truth = body.sum(axis=1) + conf[1:, 0] > 0  # ground-truth pixels, predicted or not
    averaged = per_class if class_mean == "all" else per_class[in_truth]
    class_acc = float(averaged.mean()) if averaged.size else float("nan")
    pixel_acc = float(tp.sum() / total)
    present = ~np.isnan(iou)
    mean_iou = float(iou[present].mean()) if present.any() else float("nan")
    fw_iou = float(np.sum((rows[present] / total) * iou[present]))
    return SemanticScores(class_acc, pixel_acc, mean_iou, fw_iou, per_class, iou, conf, unpredicted)


def semantic_scores(prediction: np.ndarray, target: np.ndarray, num_classes: int, *,
                    unpredicted: str = "error", class_mean: str = "present") -> SemanticScores:
    """Semantic segmentation scores of one image (plain function form).

    Parameters
    ----------
    prediction, target
        Integer label images ``0..K`` of the same shape.
    num_classes
        ``K``, the size of the label vocabulary.
    unpredicted
        ``"error"`` (default): prediction 0 counts as a wrong label; ``"drop"``: such pixels are
        not evaluated (NYU ``eval_seg.m`` compatibility).

    Examples
    --------
    >>> import numpy as np
    >>> s = semantic_scores(np.array([[1, 2], [0, 2]]), np.array([[1, 2], [2, 0]]), 2)
    >>> s.pixel_accuracy, s.class_accuracy   # the unpredicted pixel of class 2 is an error
    (0.6666666666666666, 0.75)
    """
    return scores_from_confusion(confusion_matrix(prediction, target, num_classes), unpredicted,
                                 class_mean=class_mean)


class SemanticAccumulator:
    """Streams images into one confusion matrix (integer sums: merging is exact).

    ``update(prediction, target)`` adds an image, ``merge(other)`` adds another accumulator's
    counts (e.g. from another dask worker), ``compute()`` returns the :class:`SemanticScores`
    of everything seen (pooled over pixels, as NYU's class accuracy is).
    """

    def __init__(self, num_classes: int, *, unpredicted: str = "error",
                 class_mean: str = "present") -> None:
        _check_mode(unpredicted)
        if class_mean not in CLASS_MEANS:
            raise ValueError(f"class_mean must be one of {CLASS_MEANS}, got {class_mean!r}")
        self.num_classes = int(num_classes)
        self.unpredicted = unpredicted
        self.class_mean = class_mean
        self.confusion = np.zeros((self.num_classes + 1,) * 2, dtype=np.int64)
        self.images = 0

    def update(self, prediction: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Add one image; returns its confusion matrix."""
        conf = confusion_matrix(prediction, target, self.num_classes)
        self.add_confusion(conf)
        return conf

    def add_confusion(self, confusion: np.ndarray) -> None:
        """Add an image's precomputed confusion matrix."""
        if confusion.shape != self.confusion.shape:
            raise ValueError(f"confusion matrix shape {confusion.shape} != {self.confusion.shape}")
        self.confusion += confusion
        self.images += 1

    def merge(self, other: SemanticAccumulator) -> SemanticAccumulator:
        """Add the counts of ``other`` (same K and mode) into this accumulator; returns self."""
        if (other.num_classes, other.unpredicted, other.class_mean) != (
                self.num_classes, self.unpredicted, self.class_mean):
            raise ValueError("cannot merge semantic accumulators with different settings")
        self.confusion += other.confusion
        self.images += other.images
        return self

    def compute(self) -> SemanticScores:
        return scores_from_confusion(self.confusion, self.unpredicted, class_mean=self.class_mean)
