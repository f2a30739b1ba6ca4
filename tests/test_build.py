"""nyud build: version rules against the parent, changelog, reproducibility, inputs checks."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from nyud import build as b
from nyud import splits as sp
from nyud.annotations import io as ann_io
from nyud.capture import frames as frames_io
from nyud.errors import DatasetError, InputFormatError, ValidationError
from nyud.records import Annotation
from nyud.store import DatasetStore, DiffReport, LabelChange
from tests.test_export_fixtures import NAMES, SCENES, make_annotation, make_frame


def make_inputs(root, n=9, annotated=None, names=NAMES):
    """Frames folder (with raw-file sidecars) + annotation folder of n frames over 3 scenes."""
    frames_dir, ann_dir = root / "frames", root / "annotations"
    annotations = {}
    for i in range(n):
        frame = make_frame(i, SCENES[i % 3])
        stem = frame.frame_id.partition("/")[2]
        frames_io.write_extracted_frame(frames_dir, frame, meta={"sources": {
            "depth": [f"{stem}.pgm", "0" * 64], "rgb": [f"r-{1000 + i}.51-{88 + i}.ppm", "0" * 64]}})
        if annotated is None or i in annotated:
            ann = make_annotation(frame)
            annotations[frame.frame_id] = Annotation(ann.labels, ann.instances, names, ann.support,
                                                     frame_id=frame.frame_id)
    ann_io.write_annotations(ann_dir, annotations, names)
    return frames_dir, ann_dir


def test_expected_version_and_check():
    assert b.expected_version("1.2.3", "major") == "2.0.0"
    assert b.expected_version("1.2.3", "minor") == "1.3.0"
    assert b.expected_version("1.2.3", "patch") == "1.2.4"
    b.check_version("1.2.3", "1.3.0", "minor")
    with pytest.raises(DatasetError, match="minor change") as info:
        b.check_version("1.2.3", "1.2.4", "minor")
    assert info.value.expected == "1.3.0"
    with pytest.raises(DatasetError, match="nothing changed"):
        b.check_version("1.2.3", "1.2.4", "none")
    with pytest.raises(DatasetError, match="follow its parent"):
        b.plausible_successor("1.2.3", "1.4.0")


def test_required_bump_rules():
    schema = {"format": "f", "arrays": ["depth", "rgb"]}

    def bump(report, **kw):
        args = dict(parent_schema=schema, schema=schema)
        args.update(kw)
        return b.required_bump(report, **args)

    assert bump(DiffReport("x", "y")) == "none"
    assert bump(DiffReport("x", "y", added_frames=["s/1"])) == "minor"
    assert bump(DiffReport("x", "y", label_changes=[LabelChange("s/1", 0, False, True)])) == "minor"
    assert bump(DiffReport("x", "y", label_changes=[LabelChange("s/1", 12, False)])) == "patch"
    assert bump(DiffReport("x", "y", split_changes={"default": {}})) == "patch"
    assert bump(DiffReport("x", "y", removed_frames=["s/1"])) == "major"
    assert bump(DiffReport("x", "y"), schema={"format": "f", "arrays": ["rgb"]}) == "major"
    assert bump(DiffReport("x", "y", vocabulary_added=["c"])) == "minor"
    assert bump(DiffReport("x", "y", vocabulary_removed=["c"])) == "major"
    assert bump(DiffReport("x", "y", vocabulary_renumbered=True)) == "major"  # label ids change meaning


def test_build_default_labelled_set_splits_and_provenance(tmp_path):
    frames_dir, ann_dir = make_inputs(tmp_path, n=9, annotated={0, 1, 2, 3, 4, 5, 6, 7})
    store = DatasetStore(tmp_path / "store")
    result = b.build(frames_dir, ann_dir, name="demo", version="1.0.0", store=store)
    ds = store.open("demo", "1.0.0")
    assert result.frames == 8 and len(ds) == 8  # the unannotated frame is left out
    assert any("without annotation" in n for n in result.notes)
    assert ds.frame_ids == sorted(ds.frame_ids)
    split = ds.splits["default"]
    scenes = {p: {f.partition("/")[0] for f in ids} for p, ids in split.items()}
    assert not scenes["train"] & scenes["test"]
    assert ds.manifest["parent"] is None
    fid = ds.frame_ids[0]
    assert ds.config["nyu_mat"]["rawRgbFilenames"][fid].startswith(fid.partition("/")[0] + "/r-")
    assert ds.read_annotation(fid).support  # support relations travel with the annotations
    assert "First version" in (store.path("demo", "1.0.0") / "CHANGELOG.md").read_text()


def test_build_with_a_class_covering_split_reads_the_labels(tmp_path):
    """``"cover": "nyu13"``: the build hands make_splits each frame's NYU-13 classes (from its
    annotation) and the test part shows every class the frames show; resplitting the stored version
    with the same configuration reads the stored labels and makes the same split (nothing to
    version)."""
    from nyud.metrics.classsets import resolve_class_set

    frames_dir, ann_dir = make_inputs(tmp_path, n=9)
    store = DatasetStore(tmp_path / "store")
    config = {"seed": 0, "sets": [{"name": "default", "kind": "scene-disjoint", "train": 0.6, "cover": "nyu13"}]}
    b.build(frames_dir, ann_dir, name="d", version="1.0.0", store=store, splits=sp.parse_config(config))
    ds = store.open("d", "1.0.0")
    lut = resolve_class_set("nyu13", ds.names).lut
    shows = {f: set(np.unique(lut[ds.read_annotation(f).labels]).tolist()) - {0} for f in ds.frame_ids}
    assert b.dataset_frame_classes(ds, "nyu13") == shows
    test = set().union(*(shows[f] for f in ds.splits["default"]["test"]))
    assert test == set().union(*shows.values()) and test
    with pytest.raises(DatasetError, match="nothing changed"):
        b.resplit(store, "d", "1.0.0", "1.0.1", sp.parse_config(config))


def test_build_is_reproducible(tmp_path):
    frames_dir, ann_dir = make_inputs(tmp_path, n=6)
    a = b.build(frames_dir, ann_dir, name="d", version="1.0.0", store=DatasetStore(tmp_path / "s1"),
                splits="nyu-v1")
    # same inputs copied elsewhere, another store: same content hash
    shutil.copytree(tmp_path / "frames", tmp_path / "copy" / "frames")
    shutil.copytree(tmp_path / "annotations", tmp_path / "copy" / "annotations")
    c = b.build(tmp_path / "copy" / "frames", tmp_path / "copy" / "annotations", name="d",
                version="1.0.0", store=DatasetStore(tmp_path / "s2"), splits="nyu-v1")
    assert a.content_hash == c.content_hash
    d = b.build(frames_dir, ann_dir, name="d", version="1.0.0", store=DatasetStore(tmp_path / "s3"),
                splits="thirds")
    assert d.content_hash != a.content_hash  # splits are content


def test_version_rules_against_parent(tmp_path):
    store = DatasetStore(tmp_path / "store")
    frames_dir, ann_dir = make_inputs(tmp_path / "v1", n=6, annotated={0, 1, 2, 3, 4})
    b.build(frames_dir, ann_dir, name="d", version="1.0.0", store=store)
    # same inputs again: nothing changed
    with pytest.raises(DatasetError, match="nothing changed"):
        b.build(frames_dir, ann_dir, name="d", version="1.0.1", store=store)
    # a new annotation (frame 5) is a minor change; a patch bump is refused naming 1.1.0
    frame5 = frames_io.read_extracted_frame(frames_dir, make_frame(5, SCENES[2]).frame_id)
    ann_io.write_annotations(ann_dir, {frame5.frame_id: make_annotation(frame5)}, NAMES)
    with pytest.raises(DatasetError, match="minor change") as info:
        b.build(frames_dir, ann_dir, name="d", version="1.0.1", store=store)
    assert info.value.expected == "1.1.0"
    assert store.versions("d") == ["1.0.0"]  # the refused build left nothing
    r = b.build(frames_dir, ann_dir, name="d", version="1.1.0", store=store)
    assert r.parent == "1.0.0" and r.bump == "minor"
    log = (store.path("d", "1.1.0") / "CHANGELOG.md").read_text()
    assert "Parent version: 1.0.0" in log and frame5.frame_id in log and "new annotations" in log
    # a corrected label: patch
    ann = ann_io.read_annotation(ann_dir, frame5.frame_id)
    labels = ann.labels.copy()
    labels[0, :5] = 2
    ann_io.write_annotations(ann_dir, {frame5.frame_id: Annotation(
        labels, ann.instances, NAMES, ann.support, frame_id=frame5.frame_id)}, NAMES)
    with pytest.raises(DatasetError) as info:
        b.build(frames_dir, ann_dir, name="d", version="1.2.0", store=store, parent="1.1.0")
    assert info.value.expected == "1.1.1"
    r = b.build(frames_dir, ann_dir, name="d", version="1.1.1", store=store, parent="1.1.0")
    assert r.bump == "patch"
    assert "5 px" in (store.path("d", "1.1.1") / "CHANGELOG.md").read_text()
    # fewer frames (a frame's annotation removed): major
    shutil.rmtree(ann_dir / SCENES[0])
    with pytest.raises(DatasetError, match="major") as info:
        b.build(frames_dir, ann_dir, name="d", version="1.2.0", store=store)
    assert info.value.expected == "2.0.0"
    assert b.build(frames_dir, ann_dir, name="d", version="2.0.0", store=store).bump == "major"
    assert store.versions("d") == ["1.0.0", "1.1.0", "1.1.1", "2.0.0"]


def test_vocabulary_extension_is_minor(tmp_path):
    store = DatasetStore(tmp_path / "store")
    frames_dir, ann_dir = make_inputs(tmp_path / "a", n=3)
    b.build(frames_dir, ann_dir, name="d", version="1.0.0", store=store, splits=_one_scene_split())
    frames2, ann2 = make_inputs(tmp_path / "b", n=3, names=NAMES + ("lamp",))
    r = b.build(frames2, ann2, name="d", version="1.1.0", store=store, splits=_one_scene_split())
    assert r.bump == "minor"
    frames3, ann3 = make_inputs(tmp_path / "c", n=3, names=("floor", "wall") + NAMES[2:])
    with pytest.raises(DatasetError, match="major"):
        b.build(frames3, ann3, name="d", version="1.2.0", store=store, splits=_one_scene_split())


def _one_scene_split():
    from nyud.splits import parse_config

    return parse_config({"sets": [{"name": "default", "kind": "thirds"}]})


def test_bad_inputs(tmp_path):
    store = DatasetStore(tmp_path / "store")
    frames_dir, ann_dir = make_inputs(tmp_path, n=9)
    with pytest.raises(InputFormatError, match="annotation folder not found"):
        b.build(frames_dir, tmp_path / "nope", name="d", version="1.0.0", store=store)
    other = make_frame(99, "study_0001")
    ann_io.write_annotations(ann_dir, {other.frame_id: make_annotation(other)}, NAMES)
    with pytest.raises(InputFormatError, match="no extracted frame") as info:
        b.build(frames_dir, ann_dir, name="d", version="1.0.0", store=store)
    assert info.value.frame == other.frame_id
    shutil.rmtree(ann_dir / "study_0001")
    with pytest.raises(DatasetError, match="parent version does not exist"):
        b.build(frames_dir, ann_dir, name="d", version="1.0.0", store=store, parent="0.9.0")
    with pytest.raises(DatasetError, match="semantic version"):
        b.build(frames_dir, ann_dir, name="d", version="v1", store=store)
    with pytest.raises(ValidationError, match="allow-scene-overlap"):
        b.build(frames_dir, ann_dir, name="d", version="1.0.0", store=store,
                splits=_random_frames_split())
    r = b.build(frames_dir, ann_dir, name="d", version="1.0.0", store=store,
                splits=_random_frames_split(), allow_scene_overlap=True)
    assert r.frames == 9 and store.versions("d") == ["1.0.0"]


def test_allow_scene_overlap_does_not_modify_the_callers_config(tmp_path):
    store = DatasetStore(tmp_path / "store")
    frames_dir, ann_dir = make_inputs(tmp_path, n=9)
    config = _random_frames_split()
    before = config.to_dict()
    b.build(frames_dir, ann_dir, name="d", version="1.0.0", store=store, splits=config,
            allow_scene_overlap=True)
    assert config.allow_scene_overlap is False and config.to_dict() == before


def _random_frames_split():
    from nyud.splits import parse_config

    return parse_config({"sets": [{"name": "default", "kind": "random", "train": 0.5}]})


def test_mismatched_annotation_size_is_refused(tmp_path):
    frames_dir, ann_dir = make_inputs(tmp_path, n=3)
    frame = make_frame(0, SCENES[0])
    small = Annotation(np.zeros((10, 10), np.uint16), np.zeros((10, 10), np.uint16), NAMES,
                       frame_id=frame.frame_id)
    ann_io.write_annotations(ann_dir, {frame.frame_id: small}, NAMES)
    store = DatasetStore(tmp_path / "store")
    with pytest.raises(ValidationError, match="size") as info:
        b.build(frames_dir, ann_dir, name="d", version="1.0.0", store=store,
                splits=_one_scene_split())
    assert info.value.frame == frame.frame_id
    assert store.versions("d") == []


# -- extent ground truth (--extents) ----------------------------------------------------------

def _write_extents(folder, frame_ids, shape=(48, 64), dtype=bool):
    """Distinct masks per frame: the lower ``10 + k`` rows."""
    masks = {}
    for k, fid in enumerate(frame_ids):
        mask = np.zeros(shape, dtype=dtype)
        mask[-(10 + k):] = 1
        (folder / fid).parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(folder / f"{fid}.npz", extent=mask)
        masks[fid] = mask.astype(bool)
    return masks


def test_extents_are_stored_and_adding_them_is_minor(tmp_path):
    store = DatasetStore(tmp_path / "store")
    frames_dir, ann_dir = make_inputs(tmp_path, n=6)
    first = b.build(frames_dir, ann_dir, name="d", version="1.0.0", store=store)
    assert first.extents == 0
    ids = store.open("d", "1.0.0").frame_ids
    masks = _write_extents(tmp_path / "ext", ids[:4])  # two frames have none
    _write_extents(tmp_path / "ext", ["study_0009/d-1.0-1"])  # a frame not in the build
    with pytest.raises(DatasetError, match="minor change") as info:
        b.build(frames_dir, ann_dir, name="d", version="1.0.1", store=store, extents=tmp_path / "ext")
    assert info.value.expected == "1.1.0"
    r = b.build(frames_dir, ann_dir, name="d", version="1.1.0", store=store, extents=tmp_path / "ext")
    assert r.bump == "minor" and r.extents == 4 and r.to_dict()["extents"] == 4
    assert any("4 of 6" in n for n in r.notes) and any("not in the build" in n for n in r.notes)
    ds = store.open("d", "1.1.0")
    for fid in ids:
        got = ds.read_extent(fid)
        if fid in masks:
            assert got.dtype == bool and np.array_equal(got, masks[fid])
        else:
            assert got is None
    log = (store.path("d", "1.1.0") / "CHANGELOG.md").read_text()
    assert "extra ground truth 'extent' added (4)" in log
    assert "changed images or depth" not in log  # the frames themselves are unchanged
    # a corrected extent mask: patch
    fixed = masks[ids[0]].copy()
    fixed[0, 0] = True
    np.savez_compressed(tmp_path / "ext" / f"{ids[0]}.npz", extent=fixed)
    r = b.build(frames_dir, ann_dir, name="d", version="1.1.1", store=store, extents=tmp_path / "ext")
    assert r.bump == "patch" and f"'extent' corrected (1): {ids[0]}" in r.changelog
    # the extents dropped again: major (scoring that relies on them breaks)
    with pytest.raises(DatasetError, match="major"):
        b.build(frames_dir, ann_dir, name="d", version="1.2.0", store=store)
    # a new split keeps the extents (patch, not a removal)
    from nyud.splits import parse_config

    res = b.resplit(store, "d", "1.1.1", "1.1.2", parse_config({"sets": [{"name": "default", "kind": "thirds"}]}))
    assert res.bump == "patch"
    assert np.array_equal(store.open("d", "1.1.2").read_extent(ids[0]), fixed)


def test_bad_extent_files_are_refused_naming_the_file(tmp_path):
    store = DatasetStore(tmp_path / "store")
    frames_dir, ann_dir = make_inputs(tmp_path, n=3)
    fids = sorted(ann_io.frame_ids(ann_dir))
    ext = tmp_path / "ext"

    def refused(match):
        with pytest.raises(InputFormatError, match=match) as info:
            b.build(frames_dir, ann_dir, name="d", version="1.0.0", store=store, extents=ext,
                    splits=_one_scene_split())
        assert store.versions("d") == []  # nothing written
        return info.value

    assert "not found" in str(refused("extents folder not found"))
    ext.mkdir()
    refused("no extent file belongs")
    _write_extents(ext, fids)
    bad = ext / f"{fids[1]}.npz"
    np.savez_compressed(bad, extent=np.zeros((48, 64), np.uint8))
    err = refused("boolean")
    assert err.path == str(bad) and err.frame == fids[1] and err.got == "uint8"
    np.savez_compressed(bad, extent=np.zeros((48, 63), bool))
    err = refused("size differs")
    assert err.path == str(bad) and err.expected == (48, 64) and err.got == (48, 63)
    np.savez_compressed(bad, mask=np.zeros((48, 64), bool))
    assert refused("lacks its array").path == str(bad)
    bad.write_bytes(b"not a zip file")
    assert refused("unreadable extent file").path == str(bad)


def test_required_bump_rules_for_extras():
    schema = {"format": "f", "arrays": ["depth", "rgb"]}

    def bump(report):
        return b.required_bump(report, parent_schema=schema, schema=schema)

    assert bump(DiffReport("x", "y", extras_added={"extent": ["s/1"]})) == "minor"
    assert bump(DiffReport("x", "y", extras_changed={"extent": ["s/1"]})) == "patch"
    assert bump(DiffReport("x", "y", extras_removed={"extent": ["s/1"]})) == "major"
    assert bump(DiffReport("x", "y", added_frames=["s/2"], extras_changed={"extent": ["s/1"]})) == "minor"
