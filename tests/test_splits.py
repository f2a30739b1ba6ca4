"""Splits: determinism, fractions, scene disjointness, the real NYU V2 splits.mat."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.io
from hypothesis import given, settings
from hypothesis import strategies as st

from nyud import splits as sp
from nyud.errors import InputFormatError, ValidationError


def _frames(n_scenes: int, per_scene) -> dict[str, str]:
    scene_of = {}
    for s in range(n_scenes):
        k = per_scene[s] if isinstance(per_scene, list | tuple) else per_scene
        for j in range(k):
            scene_of[f"room_{s:04d}/d-{j}"] = f"room_{s:04d}"
    return scene_of


def test_part_sizes_hand_computed():
    assert sp.part_sizes(10, [0.6, 0.4]) == [6, 4]
    assert sp.part_sizes(10, [1, 1, 1]) == [4, 3, 3]
    assert sp.part_sizes(7, [0.5, 0.5]) == [4, 3]
    assert sp.part_sizes(0, [0.6, 0.4]) == [0, 0]
    with pytest.raises(ValidationError):
        sp.part_sizes(5, [-1, 2])


@given(n=st.integers(0, 500), fr=st.lists(st.floats(0.01, 10), min_size=1, max_size=5))
@settings(max_examples=100, deadline=None)
def test_part_sizes_sum_and_closeness(n, fr):
    sizes = sp.part_sizes(n, fr)
    assert sum(sizes) == n
    exact = np.array(fr) / sum(fr) * n
    assert np.all(np.abs(np.array(sizes) - exact) < 1.0 + 1e-9)


def test_random_split_deterministic_and_60_40():
    ids = [f"s/{i:04d}" for i in range(100)]
    a = sp.random_split(ids, train=0.6, seed=3, name="random_00")
    b = sp.random_split(list(reversed(ids)), train=0.6, seed=3, name="random_00")
    assert a == b  # input order does not matter
    assert len(a["train"]) == 60 and len(a["test"]) == 40
    assert set(a["train"]) | set(a["test"]) == set(ids)
    assert not set(a["train"]) & set(a["test"])
    c = sp.random_split(ids, train=0.6, seed=3, name="random_01")
    assert c != a  # the set name enters the seed: ten splits differ
    d = sp.random_split(ids, train=0.6, seed=4, name="random_00")
    assert d != a


def test_random_split_rejects_duplicates_and_bad_fraction():
    with pytest.raises(ValidationError, match="duplicate"):
        sp.random_split(["a", "b", "a"])
    with pytest.raises(ValidationError, match="train"):
        sp.random_split(["a", "b"], train=1.0)


def test_scene_disjoint_split_no_scene_in_two_parts():
    scene_of = _frames(12, [1, 2, 3, 4, 5, 6, 1, 2, 3, 4, 5, 6])
    split = sp.scene_disjoint_split(scene_of, train=0.6, seed=0)
    assert sp.scene_overlap(split, scene_of) == {}
    n = len(scene_of)
    assert len(split["train"]) + len(split["test"]) == n
    # greedy deficit assignment lands within one scene's size of the target
    assert abs(len(split["train"]) - 0.6 * n) <= 6
    assert split == sp.scene_disjoint_split(dict(reversed(scene_of.items())), train=0.6, seed=0)


@given(sizes=st.lists(st.integers(1, 8), min_size=3, max_size=30), seed=st.integers(0, 10**6))
@settings(max_examples=60, deadline=None)
def test_scene_disjoint_split_properties(sizes, seed):
    scene_of = _frames(len(sizes), sizes)
    split = sp.scene_disjoint_split(scene_of, parts=("train", "val", "test"),
                                    fractions=(1, 1, 1), seed=seed)
    assert sp.scene_overlap(split, scene_of) == {}
    assert sorted(sum(split.values(), [])) == sorted(scene_of)
    assert all(split[p] for p in split)  # no part left empty when there are enough scenes
    # greedy deficit filling: a part overshoots its target by less than one scene, so it can
    # fall short by at most the other parts' overshoots
    target = len(scene_of) / 3
    for part in split:
        assert target - 2 * max(sizes) <= len(split[part]) < target + max(sizes)


def test_covering_split_hand_made_case():
    """Six one-frame rooms: class 9 in rooms 0 and 1 only, class 7 in room 2 only, class 1
    everywhere. Without covering the seeded size rule may put both 9-rooms in one part; with it
    both parts show 9 (rarest shared class first), the one-scene class 7 is in the smaller (test)
    part, and the sizes still follow 60/40 within a room."""
    scene_of = _frames(6, 1)
    ids = sorted(scene_of)
    classes = {ids[0]: {1, 9}, ids[1]: {1, 9}, ids[2]: {1, 7}, ids[3]: {1}, ids[4]: {1}, ids[5]: {1}}
    for seed in range(20):
        split = sp.scene_disjoint_split(scene_of, train=0.6, seed=seed, classes_of=classes)
        shown = {part: set().union(*(classes[f] for f in frames)) for part, frames in split.items()}
        assert shown["test"] == {1, 7, 9} and shown["train"] == {1, 9}
        assert sp.scene_overlap(split, scene_of) == {}
        assert sorted(sum(split.values(), [])) == ids
        assert abs(len(split["train"]) - 3.6) <= 1.5


@given(sizes=st.lists(st.integers(1, 4), min_size=4, max_size=20), seed=st.integers(0, 10**6),
       data=st.data())
@settings(max_examples=40, deadline=None)
def test_covering_split_puts_every_shared_class_in_both_parts(sizes, seed, data):
    """Every class is in the test part; a class is in the train part unless every room showing
    it is in the test part."""
    scene_of = _frames(len(sizes), sizes)
    classes = {f: set(data.draw(st.lists(st.integers(1, 13), max_size=4))) for f in sorted(scene_of)}
    split = sp.scene_disjoint_split(scene_of, train=0.6, seed=seed, classes_of=classes)
    assert sp.scene_overlap(split, scene_of) == {}
    rooms_of: dict[int, set[str]] = {}
    for f, cs in classes.items():
        for c in cs:
            rooms_of.setdefault(c, set()).add(scene_of[f])
    shown = {part: set().union(set(), *(classes[f] for f in frames)) for part, frames in split.items()}
    test_rooms = {scene_of[f] for f in split["test"]}
    for c, rooms in rooms_of.items():
        assert c in shown["test"]
        assert c in shown["train"] or rooms <= test_rooms


def test_cover_config_round_trip_and_refusals():
    cfg = sp.parse_config({"sets": [{"kind": "scene-disjoint", "cover": "nyu13"}]})
    assert cfg.sets[0].cover == "nyu13" and cfg.to_dict()["sets"][0]["cover"] == "nyu13"
    with pytest.raises(InputFormatError) as info:
        sp.parse_config({"sets": [{"kind": "random", "cover": "nyu13"}]})
    assert info.value.field == "sets[0].cover"
    with pytest.raises(InputFormatError):
        sp.parse_config({"sets": [{"kind": "scene-disjoint", "cover": "colours"}]})
    with pytest.raises(ValidationError, match="labels"):
        sp.make_splits(cfg, sorted(_frames(4, 1)), _frames(4, 1))
    scene_of = _frames(4, 1)
    made = sp.make_splits(cfg, sorted(scene_of), scene_of, classes_of=lambda name: {f: {3} for f in scene_of})
    assert sorted(sum(made["default"].values(), [])) == sorted(scene_of)


def test_too_few_scenes():
    with pytest.raises(ValidationError, match="too few scenes"):
        sp.scene_disjoint_split(_frames(1, 5))


def test_validate_refuses_scene_leak_unless_allowed():
    scene_of = _frames(3, 4)
    leaky = sp.random_split(list(scene_of), seed=1)
    assert sp.scene_overlap(leaky, scene_of)  # 12 frames of 3 scenes cannot avoid leaking here
    with pytest.raises(ValidationError, match="allow-scene-overlap"):
        sp.validate_splits({"random": leaky}, scene_of)
    sp.validate_splits({"random": leaky}, scene_of, allow_scene_overlap=True)


def test_validate_refuses_unknown_and_repeated_frames():
    scene_of = _frames(2, 2)
    with pytest.raises(ValidationError, match="not in the dataset"):
        sp.validate_splits({"default": {"train": ["nope"], "test": []}}, scene_of)
    ids = sorted(scene_of)
    with pytest.raises(ValidationError, match="two parts"):
        sp.validate_splits({"default": {"train": ids[:2], "test": ids[1:2]}}, scene_of)


def test_real_nyuv2_splits_reproduced_exactly(anchors, tmp_path):
    path = anchors / "nyu" / "nyuv2-meta-data" / "splits.mat"
    real = scipy.io.loadmat(path)
    train, test = real["trainNdxs"].ravel(), real["testNdxs"].ravel()
    assert train.size == 795 and test.size == 654
    # 1449 labelled frames in file order; scenes = runs of consecutive indices with the same
    # membership, which is how the V2 file is laid out (a scene's frames are contiguous)
    member = np.zeros(1450, dtype=int)
    member[train] = 1
    member[test] = 2
    scene_id, scenes = 0, {}
    order = []
    for i in range(1, 1450):
        if i > 1 and member[i] != member[i - 1]:
            scene_id += 1
        fid = f"scene_{scene_id:04d}/d-{i:04d}"
        order.append(fid)
        scenes[fid] = f"scene_{scene_id:04d}"
    config = sp.parse_config({"sets": [{"name": "default", "kind": "index-lists",
                                        "path": str(path)}]})
    splits = sp.make_splits(config, order, scenes)
    assert len(splits["default"]["train"]) == 795 and len(splits["default"]["test"]) == 654
    assert splits["default"]["train"][:3] == [order[2], order[3], order[4]]  # 3, 4, 5 (1-based)
    back = sp.split_to_index_lists(splits["default"], order)
    assert back["train"].dtype == np.uint16 and back["train"].shape == (795, 1)
    np.testing.assert_array_equal(back["train"], real["trainNdxs"])
    np.testing.assert_array_equal(back["test"], real["testNdxs"])


def test_index_lists_bad_indices():
    with pytest.raises(ValidationError, match="outside"):
        sp.index_list_split(["a", "b"], {"train": [0]})
    with pytest.raises(ValidationError, match="repeated"):
        sp.index_list_split(["a", "b"], {"train": [1, 1]})


def test_make_splits_config_counts_names_and_reproducibility():
    scene_of = _frames(20, 3)
    cfg = sp.parse_config({"seed": 7, "sets": [
        {"name": "default", "kind": "scene-disjoint", "train": 0.6},
        {"name": "random", "kind": "random", "count": 10, "by": "scene"},
        {"name": "thirds", "kind": "thirds"}]})
    a = sp.make_splits(cfg, sorted(scene_of), scene_of)
    assert list(a) == ["default"] + [f"random_{k:02d}" for k in range(10)] + ["thirds"]
    assert set(a["thirds"]) == {"train", "val", "test"}
    sizes = [len(a["thirds"][p]) for p in ("train", "val", "test")]
    assert sum(sizes) == 60 and all(s % 3 == 0 and abs(s - 20) <= 3 for s in sizes), sizes
    assert len({json.dumps(a[f"random_{k:02d}"]) for k in range(10)}) > 1
    assert a == sp.make_splits(sp.parse_config(cfg.to_dict()), sorted(scene_of), scene_of)


def test_frame_level_random_needs_overlap_flag():
    scene_of = _frames(4, 10)
    cfg = sp.parse_config({"sets": [{"kind": "random", "train": 0.6}]})
    with pytest.raises(ValidationError, match="leak"):
        sp.make_splits(cfg, sorted(scene_of), scene_of)
    cfg.allow_scene_overlap = True
    out = sp.make_splits(cfg, sorted(scene_of), scene_of)
    assert len(out["default"]["train"]) == 24


@pytest.mark.parametrize("bad, field", [
    ({"sets": [{"kind": "bogus"}]}, "sets[0].kind"),
    ({"sets": []}, "sets"),
    ({"seed": "x", "sets": [{"kind": "random"}]}, "seed"),
    ({"sets": [{"kind": "random", "count": 0}]}, "sets[0].count"),
    ({"sets": [{"kind": "index-lists"}]}, "sets[0].path"),
    ({"sets": [{"kind": "scene-disjoint", "by": "frame"}]}, "sets[0].by"),
    ({"sets": [{"name": "a", "kind": "random"}, {"name": "a", "kind": "thirds"}]}, "sets[1]"),
    ({"splits": {"default": ["a"]}}, "splits.default"),
    ({"splits": {"default": {"train": "a/1"}}}, "splits.default.train"),
    ({"splits": {"default": {"train": [1]}}}, "splits.default.train"),
    ({"sets": [{"kind": "thirds", "fractions": ["x", "y", "z"]}]}, "sets[0].fractions"),
    ({"sets": [{"kind": "random", "fractions": 0.5}]}, "sets[0].fractions"),
    ({"sets": [{"kind": "random", "seed": "x"}]}, "sets[0].seed"),
    ({"sets": [{"kind": "random", "seed": True}]}, "sets[0].seed"),
    ({"sets": [{"kind": "random", "parts": "train"}]}, "sets[0].parts"),
    ({"sets": [{"kind": "random", "parts": ["train", 3]}]}, "sets[0].parts"),
])
def test_bad_config_names_the_field(bad, field):
    with pytest.raises(InputFormatError) as info:
        sp.parse_config(bad, path="cfg.json")
    assert info.value.field == field and "cfg.json" in str(info.value)


def test_load_config_file_preset_and_fixed(tmp_path):
    assert sp.load_config(None).sets[0].kind == "scene-disjoint"
    assert len(sp.load_config("nyu-v1").sets) == 2
    p = tmp_path / "s.json"
    p.write_text(json.dumps({"splits": {"default": {"train": ["a/1"], "test": ["b/1"]}}}))
    cfg = sp.load_config(p)
    out = sp.make_splits(cfg, ["a/1", "b/1"], {"a/1": "a", "b/1": "b"})
    assert out == {"default": {"train": ["a/1"], "test": ["b/1"]}}
    (tmp_path / "bad.json").write_text("{oops")
    with pytest.raises(InputFormatError, match="not valid JSON"):
        sp.load_config(tmp_path / "bad.json")
    with pytest.raises(InputFormatError, match="not found"):
        sp.load_config(tmp_path / "missing.json")


@given(n=st.integers(1, 60), data=st.data())
@settings(max_examples=60, deadline=None)
def test_index_lists_round_trip(n, data):
    order = [f"s{i % 7}/f{i}" for i in range(n)]
    perm = data.draw(st.permutations(range(1, n + 1)))
    cut = data.draw(st.integers(0, n))
    lists = {"train": sorted(perm[:cut]), "test": sorted(perm[cut:])}
    split = sp.index_list_split(order, lists)
    back = sp.split_to_index_lists(split, order)
    for part in lists:
        assert back[part].ravel().tolist() == lists[part]
        assert back[part].dtype == np.uint16 and back[part].shape == (len(lists[part]), 1)


@given(n=st.integers(0, 80), train=st.floats(0.05, 0.95), seed=st.integers(0, 2**31))
@settings(max_examples=80, deadline=None)
def test_random_split_is_a_partition_with_the_right_sizes(n, train, seed):
    ids = [f"s/{i}" for i in range(n)]
    split = sp.random_split(ids, train=train, seed=seed)
    assert sorted(split["train"] + split["test"]) == sorted(ids)
    assert len(split["train"]) == sp.part_sizes(n, [train, 1 - train])[0]


def test_split_cli_index_lists(tmp_path, capsys):
    from nyud.cli import main
    from tests.test_export_fixtures import make_dataset

    _, ds = make_dataset(tmp_path / "store", n=6, unannotated=0)
    scipy.io.savemat(tmp_path / "splits.mat", {"trainNdxs": np.array([[1], [2], [4], [5]], np.uint16),
                                               "testNdxs": np.array([[3], [6]], np.uint16)})
    code = main(["--quiet", "split", "tiny@1.0.0", "--index-lists", str(tmp_path / "splits.mat"),
                 "-o", str(tmp_path / "s.json"), "--store", str(tmp_path / "store")])
    assert code == 0, capsys.readouterr().err
    made = json.loads((tmp_path / "s.json").read_text())["splits"]["default"]
    assert made["test"] == [ds.frame_ids[2], ds.frame_ids[5]]
    assert "default/test: 2 frames, 1 scenes" in capsys.readouterr().out
