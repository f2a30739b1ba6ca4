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

    def map(self, labels: np.ndarray) -> np.ndarray:
        """Ground-truth labels in this set (one table lookup)."""
        return self.lut[labels]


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
