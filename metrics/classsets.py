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
from functools import cached_property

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

    @cached_property
    def is_identity(self) -> bool:
        return self.lut.size == self.num_classes + 1 and bool(
            np.array_equal(self.lut, np.arange(self.lut.size)))

    def map(self, labels: np.ndarray) -> np.ndarray:
        """Ground-truth labels in this set (one table lookup per pixel)."""
        return self.lut[labels]

    def confusion(self, prediction: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """The ``(K + 1, K + 1)`` confusion matrix of ``prediction`` (classes of this set) against
        dataset ``labels``, equal to ``confusion_matrix(prediction, self.map(labels), K)``.

        Piecewise-constant 8/16-bit images are counted by runs of equal (label, prediction)
        pairs in one pass (:mod:`nyud.metrics.runs`: the lookup and the range checks once per
        run). Otherwise the lookup table is applied before the joint histogram, fused with the pair code: one
        16-bit table lookup per pixel gives ``class(label) * (K + 1)`` (OpenCV's ``LUT``, which
        takes 16-bit images since OpenCV 5; ``numpy.take`` otherwise), the prediction is added in
        place and the ``(K + 1)^2`` histogram is counted (:func:`nyud.metrics.overlap.count_codes`).
        So the histogram stays small (41 x 41 for ``nyu40``, not 895 x 41 rows of NYU V2 names).
        """
        from nyud.errors import ValidationError
        from nyud.metrics import runs
        from nyud.metrics.overlap import count_codes, lookup_uint16
        from nyud.metrics.semantic import confusion_matrix

        k = self.num_classes
        if self.is_identity:
            return confusion_matrix(prediction, labels, k)
        if prediction.shape != labels.shape:
            raise ValidationError("prediction and ground truth differ in size", field="prediction",
                                  expected=labels.shape, got=prediction.shape)
        k1 = k + 1
        if runs.applies(labels, prediction):
            # runs of equal (label, prediction) pairs, one pass: the class lookup and the range
            # checks happen once per run
            status, conf = runs.class_confusion(labels, prediction, self._lut_intp, k)
            if status == runs.OK:
                conf[0, :] = 0
                return conf
            if status == runs.OUT_OF_RANGE:
                _checked(prediction, "prediction", k)
                _checked(labels, "labels", self.lut.size - 1)
        if k1 * (k1 + 1) > 65536:  # pragma: no cover - no declared set has more than 254 classes
            return confusion_matrix(prediction, self.map(_checked(labels, "labels", self.lut.size - 1)), k)
        _checked(prediction, "prediction", k)
        if labels.dtype not in (np.uint8, np.uint16):  # other integer types: check, then convert
            labels = _checked(labels, "labels", self.lut.size - 1).astype(np.uint16)
        # class(label) * (K + 1); a label beyond the vocabulary lands in the extra row K + 1
        code = lookup_uint16(self._code_table, labels)
        np.add(code, prediction, out=code, casting="unsafe")  # + predicted class (checked above)
        conf = count_codes(code, k1 * (k1 + 1)).reshape(k1 + 1, k1)
        if conf[k1].any():  # labels outside the vocabulary: the message names their range
            _checked(labels, "labels", self.lut.size - 1)
        conf = conf[:k1]
        conf[0, :] = 0  # unlabelled, or no class in this set: not evaluated
        return conf

    @cached_property
    def _lut_intp(self) -> np.ndarray:
        return np.ascontiguousarray(self.lut, dtype=np.intp)

    @cached_property
    def _code_table(self) -> np.ndarray:
        """``lut * (K + 1)`` as uint16 for every 16-bit label; ``(K + 1)^2`` beyond the vocabulary."""
        k1 = self.num_classes + 1
        table = np.full(65536, k1 * k1, dtype=np.uint16)  # row K + 1: not a label of the dataset
        table[:self.lut.size] = self.lut.astype(np.uint16) * np.uint16(k1)
        return table


def _checked(array: np.ndarray, name: str, top: int) -> np.ndarray:
    """``array`` if it holds integers in ``0..top``, else the ValidationError naming the range."""
    from nyud.errors import ValidationError

    if array.dtype.kind not in "iu":
        raise ValidationError("labels must be integers", field=name, expected="integer dtype",
                              got=str(array.dtype))
    if array.size:
        low = 0 if array.dtype.kind == "u" else int(array.min())
        high = int(array.max())
        if low < 0 or high > top:
            raise ValidationError("label out of range", field=name, expected=f"0..{top}",
                                  got=f"{int(array.min())}..{high}")
    return array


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
