"""Declared class sets: the label space a semantic prediction is scored in.

A ``semantic`` submission (and an ``instance`` submission with classes) names its class set in
``manifest.json`` (``"classes"``). The ground truth, labelled in the dataset's own vocabulary,
is mapped to that set with one lookup table (:mod:`nyud.annotations.vocab`); ground-truth
labels that have no class in the set (names unknown to NYU V2, or classes the set leaves out)
map to 0 and are not evaluated.

========== ============================================================================
set        classes
========== ============================================================================
nyu13      Couprie et al.'s 13 classes (``class13Mapping.mat``)
nyu40      Gupta et al.'s 40 classes (``classMapping40.mat``)
inst20     the 20 classes of thesis section 5.9
nyuv1      NYU V1's 12 classes + background (thesis section 4.6)
structure  the 4 structure classes (1 floor, 2 structure, 3 furniture, 4 prop; section 7.2),
           through the scorer's structure mapping
vocabulary the dataset version's own names (label ``k`` = ``names[k - 1]``), unmapped
========== ============================================================================
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

CLASS_SETS = ("nyu13", "nyu40", "inst20", "nyuv1", "structure", "vocabulary")


@dataclass(frozen=True)
class ClassSet:
    """A resolved class set: its names and the dataset-label -> class lookup table.

    ``lut[label]`` is the class (``1..K``) of dataset label ``label``; 0 = not evaluated.
    """

    name: str
    names: tuple[str, ...]
    lut: np.ndarray

    @property
    def num_classes(self) -> int:
        return len(self.names)

    @property
    def is_identity(self) -> bool:
        return self.lut.size == self.num_classes + 1 and bool(
            np.array_equal(self.lut, np.arange(self.lut.size)))

    def map(self, labels: np.ndarray) -> np.ndarray:
        """Ground-truth labels in this set (one table lookup per pixel)."""
        return self.lut[labels]

    def confusion(self, prediction: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """The ``(K + 1, K + 1)`` confusion matrix of ``prediction`` (classes of this set) against
        dataset ``labels``, equal to ``confusion_matrix(prediction, self.map(labels), K)``.

        The mapping is applied to the joint histogram's rows, not to the pixels: one histogram
        of (dataset label, predicted class) pairs, then its rows summed by the lookup table
        (``O(names)`` instead of a second pass over the image).
        """
        from nyud.errors import ValidationError
        from nyud.metrics.overlap import pair_counts
        from nyud.metrics.semantic import confusion_matrix

        k = self.num_classes
        if self.is_identity:
            return confusion_matrix(prediction, labels, k)
        if prediction.shape != labels.shape:
            raise ValidationError("prediction and ground truth differ in size", field="prediction",
                                  expected=labels.shape, got=prediction.shape)
        for name, array, top in (("prediction", prediction, k), ("labels", labels, self.lut.size - 1)):
            if array.dtype.kind not in "iu":
                raise ValidationError("labels must be integers", field=name, expected="integer dtype",
                                      got=str(array.dtype))
            low = 0 if array.dtype.kind == "u" or not array.size else int(array.min())
            if array.size and (low < 0 or int(array.max()) > top):
                raise ValidationError("label out of range", field=name, expected=f"0..{top}",
                                      got=f"{int(array.min())}..{int(array.max())}")
        raw = pair_counts(labels, prediction, self.lut.size, k + 1)
        order, starts, groups = _row_groups(self.lut.tobytes(), self.lut.dtype.str)
        conf = np.zeros((k + 1, k + 1), dtype=np.int64)
        conf[groups] = np.add.reduceat(raw[order], starts, axis=0)  # rows summed per class
        conf[0, :] = 0  # unlabelled, or no class in this set: not evaluated
        return conf


@lru_cache(maxsize=16)
def _row_groups(lut_bytes: bytes, dtype: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Dataset labels sorted by class, where each class's run starts, and the classes."""
    lut = np.frombuffer(lut_bytes, dtype=np.dtype(dtype))
    order = np.argsort(lut, kind="stable")
    by_class = lut[order]
    starts = np.flatnonzero(np.r_[True, by_class[1:] != by_class[:-1]])
    return order, starts, by_class[starts].astype(np.intp)


def resolve_class_set(name: str, dataset_names: Sequence[str], *,
                      structure_mapping: Mapping[str, int] | None = None) -> ClassSet:
    """The class set ``name`` for a dataset whose vocabulary is ``dataset_names``.

    Raises
    ------
    nyud.errors.ValidationError
        ``name`` is not one of :data:`CLASS_SETS`.
    """
    from nyud.annotations import vocab
    from nyud.errors import ValidationError

    if name not in CLASS_SETS:
        raise ValidationError("unknown class set", field="classes", expected=" | ".join(CLASS_SETS),
                              got=name)
    dataset_names = tuple(dataset_names)
    if name == "vocabulary":
        lut = np.arange(len(dataset_names) + 1, dtype=np.uint16)
        return ClassSet(name, dataset_names, lut)
    if name == "structure":
        from nyud.metrics.structure import label_structure_table

        lut = label_structure_table(dataset_names, structure_mapping).astype(np.uint16)
        return ClassSet(name, vocab.class_names("structure"), lut)
    lut = vocab.mapping_table(dataset_names, to=name, unknown=0).astype(np.uint16)
    return ClassSet(name, vocab.class_names(name), lut)
