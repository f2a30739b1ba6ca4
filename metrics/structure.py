"""Structure-class prediction: overall accuracy and mean class accuracy (thesis section 7.3.2).

Each region has one of four structure classes (thesis section 7.2; ``mapToNYUSuperClass``
numbering, docs/ARCHITECTURE.md): 1 ground (floor), 2 structure, 3 furniture, 4 prop; 0 means
"no structure label" in the ground truth (not evaluated) and "no prediction" in a prediction
(an error by default, ``unpredicted="drop"`` skips it).

With the ``(5, 5)`` confusion matrix ``C`` of region counts (row = truth, column = prediction,
index = class, column 0 = unpredicted)::

    overall accuracy    = Σ_k C[k,k] / Σ_k r_k
    mean class accuracy = mean over the classes present in the truth of C[k,k] / r_k
                          (class_mean="all", --nyu-compat: (1/4) Σ_k, empty rows count 0)

Region ground truth: a region's structure class is the majority structure class of its pixels'
labels (:func:`region_structure_classes`), which for ground-truth regions (one label each) is the
structure class of the label's name (:func:`nyud.annotations.vocab.structure_class`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from nyud.errors import ValidationError
from nyud.metrics.overlap import joint_histogram
from nyud.metrics.semantic import SemanticScores, scores_from_confusion

NUM_STRUCTURE_CLASSES = 4
STRUCTURE_NAMES = ("ground", "structure", "furniture", "prop")


def structure_class_of(name: str, mapping: Mapping[str, int] | None = None) -> int:
    """Structure class 1..4 of a class name, 0 if it has none.

    Uses ``mapping`` when given, else :func:`nyud.annotations.vocab.structure_class` (names that
    are not NYU V2 class names get 0): :func:`nyud.annotations.vocab.structure_class_or_unknown`.
    """
    from nyud.annotations.vocab import structure_class_or_unknown

    return structure_class_or_unknown(name, mapping)


def label_structure_table(names: Sequence[str], mapping: Mapping[str, int] | None = None,
                          classify: Callable[[str], int] | None = None) -> np.ndarray:
    """``lut[label]`` = structure class of ``names[label - 1]`` (``lut[0] = 0``)."""
    classify = classify or (lambda n: structure_class_of(n, mapping))
    return np.array([0] + [classify(n) for n in names], dtype=np.int64)


def region_structure_classes(regions: np.ndarray, labels: np.ndarray, label_to_class: np.ndarray,
                             *, region_void: int | None = 0) -> dict[int, int]:
    """Majority structure class of every region (ties go to the smaller class number).

    Pixels whose label has no structure class (0) do not vote; a region without voting pixels
    gets 0. One joint histogram of regions x pixel structure classes.
    """
    pixel_class = np.asarray(label_to_class)[np.asarray(labels).astype(np.intp)]
    hist = joint_histogram(regions, pixel_class)
    counts = hist.counts.copy()
    counts[:, hist.b_ids == 0] = 0
    arg = counts.argmax(axis=1)
    winner = np.where(counts[np.arange(hist.a_ids.size), arg] > 0, hist.b_ids[arg], 0)
    return {int(r): int(c) for r, c in zip(hist.a_ids, winner)
            if region_void is None or r != region_void}


def structure_confusion(prediction: Mapping[int, int] | np.ndarray,
                        target: Mapping[int, int] | np.ndarray) -> np.ndarray:
    """The ``(5, 5)`` int64 region-count confusion matrix of one image.

    Parameters
    ----------
    prediction, target
        Either mappings ``region id -> class`` (regions missing from ``prediction`` are
        unpredicted; predictions for regions absent from or unlabelled in ``target`` are not
        counted), or two aligned 1-D arrays of classes ``0..4``.
    """
    k1 = NUM_STRUCTURE_CLASSES + 1
    if isinstance(target, Mapping):
        pred_map = dict(prediction) if isinstance(prediction, Mapping) else None
        if pred_map is None:
            raise ValidationError("prediction and target must both be mappings or both arrays",
                                  field="prediction", expected="mapping", got=type(prediction).__name__)
        ids = sorted(target)
        t = np.array([target[i] for i in ids], dtype=np.int64)
        p = np.array([pred_map.get(i, 0) for i in ids], dtype=np.int64)
    else:
        t = np.asarray(target, dtype=np.int64).ravel()
        p = np.asarray(prediction, dtype=np.int64).ravel()
        if t.shape != p.shape:
            raise ValidationError("prediction and target differ in length", field="prediction",
                                  expected=t.shape, got=p.shape)
    for name, arr in (("prediction", p), ("target", t)):
        if arr.size and (arr.min() < 0 or arr.max() >= k1):
            raise ValidationError("structure class out of range", field=name, expected="0..4",
                                  got=f"{int(arr.min())}..{int(arr.max())}")
    conf = np.bincount(t * k1 + p, minlength=k1 * k1).reshape(k1, k1).astype(np.int64)
    conf[0, :] = 0
    return conf


def structure_scores(prediction, target, *, unpredicted: str = "error",
                     class_mean: str = "present") -> SemanticScores:
    """Overall and mean class accuracy of one image (plain function form).

    The returned :class:`nyud.metrics.semantic.SemanticScores` has ``pixel_accuracy`` = overall
    (region) accuracy and ``class_accuracy`` = mean class accuracy; see :func:`structure_dict`.
    """
    return scores_from_confusion(structure_confusion(prediction, target), unpredicted,
                                 class_mean=class_mean)


def structure_dict(scores: SemanticScores, *, with_confusion: bool = True) -> dict:
    """Result keys of docs/ARCHITECTURE.md."""
    def num(v: float):
        return None if np.isnan(v) else float(v)
    out = {"structure_accuracy": num(scores.pixel_accuracy),
           "structure_mean_class_accuracy": num(scores.class_accuracy)}
    if with_confusion:
        out["structure_per_class_accuracy"] = [num(v) for v in scores.per_class_accuracy]
        out["structure_confusion"] = scores.confusion[1:, 1:].tolist()
        out["structure_unpredicted"] = scores.confusion[1:, 0].tolist()
    return out


class StructureAccumulator:
    """Sums region confusion matrices over images (exact integer ``merge``)."""

    def __init__(self, *, unpredicted: str = "error", class_mean: str = "present") -> None:
        # validates both modes
        scores_from_confusion(np.zeros((5, 5), dtype=np.int64), unpredicted, class_mean=class_mean)
        self.unpredicted = unpredicted
        self.class_mean = class_mean
        self.confusion = np.zeros((5, 5), dtype=np.int64)
        self.images = 0

    def update(self, prediction, target) -> np.ndarray:
        conf = structure_confusion(prediction, target)
        self.add_confusion(conf)
        return conf

    def add_confusion(self, confusion: np.ndarray) -> None:
        self.confusion += confusion
        self.images += 1

    def merge(self, other: StructureAccumulator) -> StructureAccumulator:
        if (other.unpredicted, other.class_mean) != (self.unpredicted, self.class_mean):
            raise ValueError("cannot merge structure accumulators with different settings")
        self.confusion += other.confusion
        self.images += other.images
        return self

    def compute(self) -> dict:
        return structure_dict(scores_from_confusion(self.confusion, self.unpredicted,
                                                    class_mean=self.class_mean))
