"""Class vocabularies of NYU Depth V2 and the mappings between them.

One typed record per NYU V2 class (:class:`NyuClass`, like cityscapesScripts' label table);
every mapping is derived from that table. The table is package data
(``nyud/annotations/data/nyu894_classes.tsv``, generated from the real ``classMapping40.mat``
and ``class13Mapping.mat`` by ``data/make_tables.py``; its header says where each column
comes from).

Class sets (``to=`` of :func:`map_labels`), all 1-based with 0 = unlabelled:

========== ===== ==============================================================================
set        size  source
========== ===== ==============================================================================
nyu894     894   NYU V2 ``names`` (thesis section 3.2: "spanning 894 different classes")
nyu40      40    Gupta et al. CVPR 2013 (``classMapping40.mat``)
nyu13      13    Couprie et al. ICLR 2013 (``class13Mapping.mat``)
structure  4     Silberman ECCV12 structure classes (thesis section 7.2): 1 floor/ground,
                 2 structure, 3 furniture, 4 prop (``mapToNYUSuperClass`` numbering)
inst20     20    the instance-segmentation classes of thesis section 5.9
nyuv1      13    NYU V1's 12 classes + background (thesis section 4.6)
========== ===== ==============================================================================
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import numpy as np

from nyud.errors import ValidationError

#: the target sets a class record maps to (column names of the class table)
CLASS_SETS = ("nyu40", "nyu13", "structure", "inst20", "nyuv1")

#: structure class numbering (``mapToNYUSuperClass``; ARCHITECTURE.md)
FLOOR, STRUCTURE, FURNITURE, PROP = 1, 2, 3, 4


@dataclass(frozen=True)
class NyuClass:
    """One NYU Depth V2 class and its id in every derived class set.

    Attributes
    ----------
    id
        1-based NYU V2 label (index into ``names``).
    name
        NYU V2 class name (lower case, as in the dataset's ``names``).
    nyu40, nyu13, structure, inst20, nyuv1
        1-based id of the class in that set (see the module docstring).
    """

    id: int
    name: str
    nyu40: int
    nyu13: int
    structure: int
    inst20: int
    nyuv1: int


def _data_lines(filename: str) -> list[list[str]]:
    text = resources.files("nyud.annotations.data").joinpath(filename).read_text(encoding="utf-8")
    lines = [line.split("\t") for line in text.splitlines() if line and not line.startswith("#")]
    return lines[1:]  # drop the column header


def _table_version() -> str:
    # "# nyud class table version N: ..." (first header line of nyu894_classes.tsv)
    text = resources.files("nyud.annotations.data").joinpath("nyu894_classes.tsv").read_text("utf-8")
    first = text.split("\n", 1)[0]
    return first.split("version", 1)[1].split(":", 1)[0].strip()


@lru_cache(maxsize=1)
def _classes() -> tuple[NyuClass, ...]:
    rows = _data_lines("nyu894_classes.tsv")
    return tuple(NyuClass(int(r[0]), r[1], *(int(v) for v in r[2:7])) for r in rows)


@lru_cache(maxsize=1)
def _sets() -> dict[str, tuple[str, ...]]:
    sets: dict[str, list[str]] = {}
    for set_name, _, name in _data_lines("class_sets.tsv"):
        sets.setdefault(set_name, []).append(name)
    return {k: tuple(v) for k, v in sets.items()}


#: version of the committed class tables (bumped by data/make_tables.py when a mapping changes);
#: record it with anything derived from the mappings
TABLE_VERSION: str = _table_version()
#: every NYU V2 class, in label order (``CLASSES[k - 1].id == k``)
CLASSES: tuple[NyuClass, ...] = _classes()
#: NYU V2 ``names`` (894 names, label order)
names: tuple[str, ...] = tuple(c.name for c in CLASSES)
#: NYU V2 ``namesToIds``: name -> 1-based label
names_to_ids: dict[str, int] = {c.name: c.id for c in CLASSES}
#: name -> class record
by_name: dict[str, NyuClass] = {c.name: c for c in CLASSES}


def class_names(set_name: str) -> tuple[str, ...]:
    """The class names of a set (``"nyu894"`` or one of :data:`CLASS_SETS`), label order."""
    if set_name == "nyu894":
        return names
    sets = _sets()
    if set_name not in sets:
        raise ValidationError("unknown class set", field="to", expected=("nyu894",) + CLASS_SETS,
                              got=set_name)
    return sets[set_name]


def lookup(name: str) -> NyuClass | None:
    """The record of an NYU V2 name: exact match first, then after normalisation
    (:func:`nyud.annotations.names.normalize_name`); ``None`` if unknown."""
    record = by_name.get(name)
    if record is None:
        from nyud.annotations.names import normalize_name

        record = by_name.get(normalize_name(name).name)
    return record


def structure_class(name: str) -> int:
    """Structure class (1 floor, 2 structure, 3 furniture, 4 prop) of an NYU V2 class name.

    The thesis (section 7.2) maps every labelled object to one of four structure classes; the
    numbering is ``mapToNYUSuperClass``'s, applied through the 40-class mapping.

    Raises
    ------
    ValidationError
        If the name is not an NYU V2 class name (even after normalisation).
    """
    record = lookup(name)
    if record is None:
        raise ValidationError("not an NYU V2 class name", field="name",
                              expected="one of the 894 NYU V2 names", got=name)
    return record.structure


def structure_class_or_unknown(name: str, mapping=None) -> int:
    """Structure class 1..4 of a name, 0 when it has none (not an NYU V2 name, or absent from
    ``mapping``, a ``name -> class`` override). The one "unknown is 0" rule of nyud."""
    if mapping is not None:
        return int(mapping.get(name, 0))
    record = lookup(name)
    return 0 if record is None else int(record.structure)


def mapping_table(from_vocab: Sequence[str] | str = "nyu894", to: str = "nyu40",
                  unknown: int | None = None) -> np.ndarray:
    """Lookup table ``lut`` with ``lut[label] = target id`` (``lut[0] = 0``).

    Parameters
    ----------
    from_vocab
        ``"nyu894"`` or a sequence of names (e.g. ``Annotation.names``); each name is looked up
        with :func:`lookup`.
    to
        Target set: ``"nyu894"`` or one of :data:`CLASS_SETS`.
    unknown
        Target id for names that are not NYU V2 names; ``None`` (default) raises instead.
    """
    lut, missing = _lut(from_vocab, to)
    if missing:
        if unknown is None:
            raise ValidationError("names without an NYU V2 class cannot be mapped (pass unknown=ID)",
                                  field="names", expected="NYU V2 names",
                                  got=[name for _, name in missing][:10])
        lut[[k for k, _ in missing]] = unknown
    return lut


def _lut(from_vocab: Sequence[str] | str, to: str) -> tuple[np.ndarray, list[tuple[int, str]]]:
    # the table with 0 for unknown names, and the (label, name) of those unknown names
    if isinstance(from_vocab, str):
        if from_vocab != "nyu894":
            raise ValidationError("from_vocab must be 'nyu894' or a list of names",
                                  field="from_vocab", expected="'nyu894' or names", got=from_vocab)
        from_vocab = names
    class_names(to)  # validates ``to``
    lut = np.zeros(len(from_vocab) + 1, dtype=np.uint16)
    missing = []
    for k, name in enumerate(from_vocab, start=1):
        record = lookup(name)
        if record is None:
            missing.append((k, name))
        else:
            lut[k] = record.id if to == "nyu894" else getattr(record, to)
    return lut, missing


def map_labels(labels: np.ndarray, from_vocab: Sequence[str] | str = "nyu894", to: str = "nyu40",
               unknown: int | None = None) -> np.ndarray:
    """Map a label array to another class set; 0 (unlabelled) stays 0.

    ``out = lut[labels]`` with ``lut`` from :func:`mapping_table` (the NYU loaders'
    ``np.concatenate([[0], mapClass])[labels]``, nyu-formats.md section 10).

    Raises
    ------
    ValidationError
        If a label is beyond the vocabulary, or (``unknown=None``) a used name is unknown.
    """
    labels = np.asarray(labels)
    lut, missing = _lut(from_vocab, to)
    if labels.size and (int(labels.max()) >= lut.size or int(labels.min()) < 0):
        raise ValidationError("label beyond the vocabulary", field="labels",
                              expected=f"0..{lut.size - 1}",
                              got=f"{int(labels.min())}..{int(labels.max())}")
    if missing:
        # only names that actually occur must be mappable
        present = np.zeros(lut.size, dtype=bool)
        present[np.unique(labels)] = True
        used = [(k, name) for k, name in missing if present[k]]
        if used and unknown is None:
            raise ValidationError("labels with names that have no NYU V2 class (pass unknown=ID)",
                                  field="labels", expected="NYU V2 names",
                                  got=[name for _, name in used][:10])
        lut[[k for k, _ in missing]] = 0 if unknown is None else unknown
    return lut[labels]
