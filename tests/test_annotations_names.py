"""Name normalisation and instance numbering."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from nyud.annotations.importer import assign_instances
from nyud.annotations.names import clean, normalize_name, split_instance


@pytest.mark.parametrize("raw, name, instance, rule", [
    ("cup", "cup", None, "exact"),
    ("cup2", "cup", 2, "exact"),
    ("Cup 12", "cup", 12, "exact"),
    ("cup_3", "cup", 3, "exact"),
    ("person-1", "person", 1, "exact"),
    ("chair#4", "chair", 4, "exact"),
    ("night stand1", "night stand", 1, "exact"),
    ("Night_Stand", "night stand", None, "exact"),
    ("  TABLE  ", "table", None, "exact"),
    ("chairs", "chair", None, "plural"),
    ("Boxes2", "box", 2, "plural"),
    ("shelf", "shelves", None, "synonym"),
    ("knives", "knife", None, "plural"),
    ("pillows", "pillow", None, "plural"),
    ("TV", "television", None, "synonym"),
    ("couch3", "sofa", 3, "synonym"),
    ("couches", "sofa", None, "plural"),
    ("Refrigerator", "refridgerator", None, "synonym"),
    ("fridge", "refridgerator", None, "synonym"),
    ("tabel", "table", None, "synonym"),
    ("blind", "blinds", None, "synonym"),
    ("red office chair", "chair", None, "reduced"),
    ("big wooden table2", "table", 2, "reduced"),
    ("magic 8ball", "magic 8ball", None, "exact"),
    ("flux capacitor", None, None, "unknown"),
    ("", None, None, "unknown"),
])
def test_normalize_name(raw, name, instance, rule):
    match = normalize_name(raw)
    assert (match.name, match.instance, match.rule) == (name, instance, rule)
    assert match.known == (name is not None)


def test_custom_vocabulary_and_split_instance():
    assert normalize_name("Bus2", {"bus", "car"}).name == "bus"
    assert normalize_name("cup", {"bus"}).name is None
    assert split_instance("8") == ("8", None)
    assert split_instance("r2d2") == ("r2d", 2)
    assert clean("  Coffee__Table ") == "coffee table"


def test_assign_instances_hand_cases():
    n = lambda k: ("n", k)  # noqa: E731 - explicit instance number
    # cup2 reserved; unnumbered "cup" gets 1; a second cup group 3; chair numbered apart
    groups = [(5, ("u", "cup")), (5, n(2)), (7, ("u", "chair")), (5, ("u", "mug")),
              (5, ("u", "cup")), (0, None), (5, n(2))]
    assert assign_instances(groups) == [1, 2, 1, 3, 1, 0, 2]
    assert assign_instances([(3, ("u", "a")), (3, n(1))]) == [2, 1]


@given(st.lists(st.tuples(st.integers(0, 3),
                          st.one_of(st.tuples(st.just("n"), st.integers(1, 6)),
                                    st.tuples(st.just("u"), st.sampled_from("abc")))), max_size=25))
def test_assign_instances_properties(groups):
    out = assign_instances(groups)
    assert len(out) == len(groups)
    seen: dict[tuple, int] = {}
    for (label, group), inst in zip(groups, out):
        if label == 0:
            assert inst == 0
            continue
        assert inst >= 1
        if group[0] == "n":
            assert inst == group[1]
        # equal groups share an instance; different groups of one class never do
        assert seen.setdefault((label, group), inst) == inst
    per_class: dict[tuple[int, int], set] = {}
    for (label, group), inst in seen.items():
        per_class.setdefault((label, inst), set()).add(group)
    assert all(len(g) == 1 for g in per_class.values())
