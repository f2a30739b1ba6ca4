"""Class vocabularies and mappings, checked against the real NYU mapping files."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io

from nyud.annotations import vocab
from nyud.annotations.data import make_tables
from nyud.annotations.names import synonyms
from nyud.errors import ValidationError


@pytest.fixture(scope="module")
def meta(anchors):
    return anchors / "nyu" / "nyuv2-meta-data"


@pytest.fixture(scope="module")
def m40(meta):
    return scipy.io.loadmat(meta / "classMapping40.mat")


@pytest.fixture(scope="module")
def m13(meta):
    return scipy.io.loadmat(meta / "class13Mapping.mat")["classMapping13"]


def _cellstr(cell):
    return [str(c[0]) for c in cell.ravel()]


def test_894_names_are_the_real_ones(m40):
    assert len(vocab.names) == 894
    assert list(vocab.names) == _cellstr(m40["allClassName"])
    assert vocab.names_to_ids["book"] == 1 and vocab.names_to_ids["floor"] == 11
    assert all(vocab.names[k - 1] == n for n, k in vocab.names_to_ids.items())
    assert [c.id for c in vocab.CLASSES] == list(range(1, 895))


def test_40_13_and_structure_mappings_match_the_mat_files(m40, m13):
    map40 = m40["mapClass"].ravel().astype(int)
    labels13 = m13["labels13"][0, 0].ravel().astype(int)
    super4 = m40["mapToNYUSuperClass"].ravel().astype(int)
    all_labels = np.arange(0, 895)
    np.testing.assert_array_equal(vocab.map_labels(all_labels, to="nyu40"), np.r_[0, map40])
    np.testing.assert_array_equal(vocab.map_labels(all_labels, to="nyu13"), np.r_[0, labels13[map40 - 1]])
    np.testing.assert_array_equal(vocab.map_labels(all_labels, to="structure"), np.r_[0, super4[map40 - 1]])
    assert vocab.class_names("nyu40") == tuple(_cellstr(m40["className"]))
    assert vocab.class_names("nyu13") == tuple(_cellstr(m13["classNames"][0, 0]))


def test_cross_check_with_the_shared_derived_table(anchors):
    table = anchors.parent / "docs" / "nyu_class_mapping_894.tsv"
    rows = [line.split("\t") for line in table.read_text().splitlines() if not line.startswith("#")][1:]
    assert len(rows) == 894
    for row, record in zip(rows, vocab.CLASSES):
        assert (int(row[0]), row[1], int(row[2]), int(row[4]), int(row[6])) == (
            record.id, record.name, record.nyu40, record.nyu13, record.structure)
        if row[7]:  # Silberman's ECCV12 name -> structure class map
            assert int(row[7]) == record.structure


def test_committed_tables_are_what_the_generator_makes(meta):
    classes_text, sets_text = make_tables.render(*make_tables.build_rows(make_tables.load_sources(meta)))
    from importlib import resources

    data = resources.files("nyud.annotations.data")
    assert data.joinpath("nyu894_classes.tsv").read_text() == classes_text
    assert data.joinpath("class_sets.tsv").read_text() == sets_text
    assert vocab.TABLE_VERSION == make_tables.TABLE_VERSION


def test_structure_class_examples():
    assert vocab.structure_class("floor") == vocab.FLOOR
    assert vocab.structure_class("wall") == vocab.STRUCTURE == 2
    assert vocab.structure_class("ceiling") == 2
    assert vocab.structure_class("table") == vocab.FURNITURE == 3
    assert vocab.structure_class("cup") == vocab.PROP == 4
    assert vocab.structure_class("Cups") == 4  # through normalisation
    with pytest.raises(ValidationError, match="not an NYU V2 class name"):
        vocab.structure_class("flux capacitor")


def test_inst20_and_v1_sets_are_derived_as_documented():
    inst20 = vocab.class_names("inst20")
    assert inst20 == ("cabinet", "bed", "table", "seating", "curtain", "picture", "window",
                      "pillow", "books", "television", "person", "sink", "shelves", "cloth",
                      "furniture", "wall", "ceiling", "floor", "prop", "structure")
    name20 = {c.name: inst20[c.inst20 - 1] for c in vocab.CLASSES}
    assert name20["chair"] == name20["sofa"] == "seating"
    assert name20["desk"] == "table" and name20["towel"] == "cloth"
    assert name20["cup"] == "prop" and name20["door"] == "structure"
    assert name20["floor"] == "floor" and name20["dresser"] == "furniture"
    # every 20-class is used by at least one NYU name
    assert {c.inst20 for c in vocab.CLASSES} == set(range(1, 21))
    v1 = vocab.class_names("nyuv1")
    assert len(v1) == 13 and v1[-1] == "background"
    name_v1 = {c.name: v1[c.nyuv1 - 1] for c in vocab.CLASSES}
    assert name_v1["blinds"] == "blind" and name_v1["sofa"] == "sofa"
    assert name_v1["cup"] == "background" and name_v1["chair"] == "background"
    # the generic classes agree with the structure classes
    for c in vocab.CLASSES:
        if inst20[c.inst20 - 1] in ("prop", "furniture", "structure"):
            assert make_tables.INST20_FROM_STRUCTURE[c.structure] == inst20[c.inst20 - 1]


def test_map_labels_with_a_custom_vocabulary():
    names = ("Cup", "tables", "unobtainium")
    labels = np.array([[0, 1], [2, 1]], dtype=np.uint16)
    np.testing.assert_array_equal(vocab.map_labels(labels, names, to="nyu40"), [[0, 40], [7, 40]])
    np.testing.assert_array_equal(vocab.map_labels(labels, names, to="nyu894"),
                                  [[0, vocab.names_to_ids["cup"]], [vocab.names_to_ids["table"]] * 1
                                   + [vocab.names_to_ids["cup"]]])
    with pytest.raises(ValidationError, match="unobtainium"):
        vocab.map_labels(np.array([3]), names, to="nyu40")
    np.testing.assert_array_equal(vocab.map_labels(np.array([3, 1]), names, to="nyu40", unknown=40), [40, 40])
    with pytest.raises(ValidationError, match="beyond the vocabulary"):
        vocab.map_labels(np.array([4]), names)
    with pytest.raises(ValidationError, match="unknown class set"):
        vocab.map_labels(labels, names, to="nyu41")


def test_every_synonym_targets_an_nyu_name():
    missing = {v: n for v, n in synonyms().items() if n not in vocab.names_to_ids}
    assert not missing
    shadowing = [v for v in synonyms() if v in vocab.names_to_ids]
    assert not shadowing  # a synonym must not hide a real NYU name
