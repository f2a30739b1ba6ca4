"""Issue 13: what the store's hashes cover, and how versions are named and addressed.

Each test goes through the CLI where a user meets the problem (nyud verify / versions / diff /
build / import / clean).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from nyud.capture import frames as frames_io
from nyud.cli import main
from nyud.errors import ValidationError
from nyud.records import Annotation
from nyud.store import DatasetStore
from tests.store_fixtures import NAMES, fill_version, make_annotation, make_frame
from tests.test_build import make_inputs
from tests.test_export_fixtures import official_like_arrays, write_official_like


def nyud(*argv):
    return main(["--quiet", *map(str, argv)])


def _version(tmp_path, config=None, n=4):
    store = DatasetStore(tmp_path / "store")
    with store.create("syn", "1.0.0", names=NAMES, config=config) as writer:
        ids = fill_version(writer, n=n)
    return store, ids


def _edit_manifest(path: Path, edit) -> None:
    manifest_path = path / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    edit(manifest)
    os.chmod(manifest_path, 0o644)
    manifest_path.write_text(json.dumps(manifest))


EDITS = {
    "annotated flag": lambda m, ids: m["frames"][ids[0]].update(annotated=False),
    "scene_id": lambda m, ids: m["frames"][ids[0]].update(scene_id="elsewhere_0009"),
    "raw file names": lambda m, ids: m["config"]["nyu_mat"]["rawRgbFilenames"].update({ids[0]: "x/r-1.ppm"}),
    "accelData provenance": lambda m, ids: m["config"]["nyu_mat"]["accel"].update({ids[1]: [1.5, 2, 3, 4]}),
    "counts": lambda m, ids: m["counts"].update(frames=999),
    "name": lambda m, ids: m.update(name="other"),
    "version": lambda m, ids: m.update(version="9.0.0"),
    "frame order": lambda m, ids: m.update(frames=dict(reversed(list(m["frames"].items())))),
}


@pytest.mark.parametrize("what", list(EDITS))
def test_every_manifest_field_is_covered_by_a_hash(tmp_path, capsys, what):
    config = {"nyu_mat": {"rawRgbFilenames": {}, "accel": {}}}
    store, ids = _version(tmp_path, config=config)
    config["nyu_mat"]["rawRgbFilenames"] = {}  # the writer copied it
    _edit_manifest(store.path("syn", "1.0.0"), lambda m: EDITS[what](m, ids))
    assert nyud("verify", "syn@1.0.0", "--store", store.root) == 1
    err = capsys.readouterr().err
    assert "MISMATCH" in err and "manifest" in err
    # and nothing trusts the edited version: `nyud versions` marks it, export refuses it
    assert nyud("versions", "syn", "--store", store.root) == 1
    out = capsys.readouterr().out
    assert "syn@1.0.0  INVALID:" in out and "frames=999" not in out
    assert nyud("export", "syn@1.0.0", "--format", "png", "-o", tmp_path / "png", "--store", store.root) == 2


def test_symlinked_or_copied_version_folders_are_refused(tmp_path, capsys):
    store, _ = _version(tmp_path)
    folder = store.root / "syn"
    os.symlink("1.0.0", folder / "9.0.0")
    assert store.versions("syn") == ["1.0.0"]          # never "latest"
    assert nyud("verify", "syn@9.0.0", "--store", store.root) == 2
    assert "symbolic link" in capsys.readouterr().err
    assert nyud("diff", "syn@1.0.0", "9.0.0", "--store", store.root) == 2
    capsys.readouterr()
    shutil.copytree(folder / "1.0.0", folder / "8.0.0", symlinks=True)
    assert nyud("verify", "syn@8.0.0", "--store", store.root) == 1
    assert "differs from the folder" in capsys.readouterr().err
    assert nyud("diff", "syn@1.0.0", "8.0.0", "--store", store.root) == 2
    assert "field 'version'" in capsys.readouterr().err
    # a symlinked dataset folder: the manifest's name differs from the path
    os.symlink("syn", store.root / "alias")
    assert nyud("verify", "alias@1.0.0", "--store", store.root) == 1
    assert "field 'name'" in capsys.readouterr().err


def test_finished_version_folders_and_files_are_read_only(tmp_path):
    store, _ = _version(tmp_path)
    folder = store.path("syn", "1.0.0")
    assert folder.stat().st_mode & 0o777 == 0o555
    assert all(f.stat().st_mode & 0o777 == 0o444 for f in folder.iterdir())


def test_temporary_version_folder_is_fsynced_before_the_rename(tmp_path, monkeypatch):
    from nyud.store import writer as writer_mod

    events = []
    real_sync, real_rename = writer_mod.fsync_directory, os.rename
    monkeypatch.setattr(writer_mod, "fsync_directory",
                        lambda folder, **kw: (events.append(("fsync", Path(folder).name)), real_sync(folder, **kw)))
    monkeypatch.setattr(writer_mod.os, "rename",
                        lambda a, b: (events.append(("rename", Path(a).name)), real_rename(a, b)))
    store, _ = _version(tmp_path)
    temp = next(name for kind, name in events if kind == "rename")
    assert temp.startswith(".tmp-1.0.0-")
    assert events.index(("fsync", temp)) < events.index(("rename", temp))
    assert events[-1] == ("fsync", "syn")  # and the parent after it


def test_version_text_must_match_fully(tmp_path, capsys):
    frames, ann = make_inputs(tmp_path, n=3)
    store = tmp_path / "store"
    assert nyud("build", "--frames", frames, "--annotations", ann, "--name", "syn",
                "--version", "1.0.0\n", "--store", store) == 2
    assert "semantic version" in capsys.readouterr().err
    assert not (store / "syn" / "1.0.0\n").exists()


def test_dataset_names_with_at_are_refused_at_build(tmp_path, capsys):
    frames, ann = make_inputs(tmp_path, n=3)
    store = tmp_path / "store"
    assert nyud("build", "--frames", frames, "--annotations", ann, "--name", "nyu@v2",
                "--version", "1.0.0", "--store", store) == 2
    assert "'@'" in capsys.readouterr().err
    assert not (store / "nyu@v2").exists()


@pytest.mark.parametrize("bad", ["../pwned", "a/b/c", "scene/..", "sc\x07ene/d-1", "noslash",
                                 "sc\udcffene/d-1"])
def test_add_frame_refuses_unsafe_frame_ids(tmp_path, bad):
    store = DatasetStore(tmp_path / "store")
    frame = dataclasses.replace(make_frame(0), frame_id=bad)
    with pytest.raises(ValidationError, match="frame id"):
        with store.create("syn", "1.0.0", names=NAMES) as writer:
            writer.add_frame(frame)
    assert store.versions("syn") == [] and not store.leftovers()


def test_import_refuses_a_path_traversing_frame_id(tmp_path, capsys):
    data = official_like_arrays(2)
    data["depthnames"][1] = "../../pwned.pgm"
    mat = write_official_like(tmp_path / "evil.mat", data)
    assert nyud("import", "nyu-mat", mat, "--name", "evil", "--version", "1.0.0",
                "--store", tmp_path / "store") == 2
    err = capsys.readouterr().err
    assert "evil.mat" in err and "rawDepthFilenames" in err and "'..'" in err
    assert DatasetStore(tmp_path / "store").versions("evil") == []


def test_reimport_differing_only_in_accel_data_is_a_patch(tmp_path, capsys):
    data = official_like_arrays(3)
    data["accel"] = [[0.25 + i, -1.5, 9.75, 0.5] for i in range(3)]  # angles, not raw counts
    store = tmp_path / "store"
    assert nyud("import", "nyu-mat", write_official_like(tmp_path / "a.mat", data), "--name", "m",
                "--version", "1.0.0", "--store", store) == 0
    data["accel"][1] = [7.25, -1.5, 9.75, 0.5]
    b = write_official_like(tmp_path / "b.mat", data)
    assert nyud("import", "nyu-mat", b, "--name", "m", "--version", "1.1.0", "--store", store) == 2
    assert "patch change" in capsys.readouterr().err
    assert nyud("import", "nyu-mat", b, "--name", "m", "--version", "1.0.1", "--store", store) == 0
    changelog = (store / "m" / "1.0.1" / "CHANGELOG.md").read_text()
    assert "provenance" in changelog and "kitchen_0001a" not in changelog.split("provenance")[1][:3]


def test_clean_removes_leftovers_and_refuses_while_a_build_runs(tmp_path, capsys):
    store, _ = _version(tmp_path)
    leftover = store.root / "syn" / ".tmp-1.0.1-dead"
    leftover.mkdir()
    (leftover / "data.h5").write_bytes(b"x" * 100)
    os.chmod(leftover / "data.h5", 0o444)
    os.chmod(leftover, 0o555)
    with store.create("syn", "1.1.0", names=NAMES) as writer:   # a running build holds the lock
        fill_version(writer, n=2)
        assert nyud("clean", "--store", store.root) == 2
        assert "holds the lock" in capsys.readouterr().err
        assert leftover.exists()
    assert nyud("clean", "--store", store.root) == 0
    assert "1 leftover(s) removed" in capsys.readouterr().out
    assert not leftover.exists() and store.versions("syn") == ["1.0.0", "1.1.0"]
    assert nyud("verify", "syn@1.0.0", "--store", store.root) == 0


def test_missing_version_names_the_store_and_how_to_choose_another(tmp_path, capsys):
    store, _ = _version(tmp_path)
    assert nyud("verify", "syn@2.0.0", "--store", store.root) == 2
    err = capsys.readouterr().err
    assert str(store.root) in err and "--store" in err and "NYUD_HOME" in err
    assert nyud("verify", "nothere", "--store", tmp_path / "empty") == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "empty") in err and "--store" in err


# -- builds that store the wrong thing, and versions that lie -----------------------------------

def _build(frames, ann, version, store, *extra):
    return nyud("build", "--frames", frames, "--annotations", ann, "--name", "syn",
                "--version", version, "--store", store, *extra)


def test_swapped_frame_files_and_bit_rot_are_refused(tmp_path, capsys):
    frames, ann = make_inputs(tmp_path, n=3)
    ids = frames_io.list_frame_ids(frames)
    a, b = (frames_io.frame_paths(frames, f) for f in ids[:2])
    for ext in ("npz", "meta"):
        pa, pb = getattr(a, ext), getattr(b, ext)
        tmp = pa.with_suffix(".swap")
        pa.rename(tmp), pb.rename(pa), tmp.rename(pb)
    assert _build(frames, ann, "1.0.0", tmp_path / "store") == 2
    assert "differs from its path" in capsys.readouterr().err
    for ext in ("npz", "meta"):   # swap back, then flip one byte of a frame's arrays
        pa, pb = getattr(a, ext), getattr(b, ext)
        tmp = pa.with_suffix(".swap")
        pa.rename(tmp), pb.rename(pa), tmp.rename(pb)
    data = bytearray(a.npz.read_bytes())
    data[len(data) // 2] ^= 0xFF
    a.npz.write_bytes(bytes(data))
    assert _build(frames, ann, "1.0.0", tmp_path / "store") == 2
    assert "recorded hash" in capsys.readouterr().err
    assert DatasetStore(tmp_path / "store").versions("syn") == []


def test_dropping_filled_depth_from_one_frame_is_major(tmp_path, capsys):
    frames, ann = make_inputs(tmp_path, n=6)
    store = tmp_path / "store"
    assert _build(frames, ann, "1.0.0", store) == 0
    fid = frames_io.list_frame_ids(frames)[0]
    meta = frames_io.read_frame_meta(frames, fid)
    frame = frames_io.read_extracted_frame(frames, fid)
    frames_io.write_extracted_frame(frames, dataclasses.replace(frame, filled_depth=None),
                                    meta={"sources": meta["sources"]})
    capsys.readouterr()
    assert _build(frames, ann, "1.0.1", store) == 2
    err = capsys.readouterr().err
    assert "major change" in err and "expected 2.0.0" in err and "'filled_depth' removed from 1 frame(s)" in err
    assert _build(frames, ann, "2.0.0", store) == 0


def test_refusals_name_the_split_sets_and_frames_that_changed(tmp_path, capsys):
    frames, ann = make_inputs(tmp_path, n=9)
    store = tmp_path / "store"
    assert _build(frames, ann, "1.0.0", store) == 0
    capsys.readouterr()
    assert _build(frames, ann, "1.1.0", store, "--splits", "thirds") == 2
    err = capsys.readouterr().err
    assert "split sets changed: thirds (test/train/val)" in err
    frames2, ann2 = make_inputs(tmp_path / "fewer", n=9, annotated={0, 1, 2, 3, 4, 5, 6})
    assert _build(frames2, ann2, "1.0.1", store) == 2
    err = capsys.readouterr().err
    assert "2 frame(s) removed (" in err and "expected 2.0.0" in err


def _renamed(names, mapping=None):
    """Version contents with vocabulary ``names``; ``mapping``: old label id -> new label id."""
    def fill(writer):
        ids = []
        for i in range(2):
            frame = make_frame(i)
            ann = make_annotation(frame)
            labels = ann.labels if mapping is None else np.vectorize(lambda v: mapping.get(int(v), 0))(ann.labels).astype(np.uint16)
            support = ann.support
            if mapping is not None:
                support = tuple(dataclasses.replace(
                    r, supported=type(r.supported)(mapping[r.supported.label], r.supported.instance),
                    supporter=None if r.supporter is None else type(r.supporter)(mapping[r.supporter.label], r.supporter.instance))
                    for r in ann.support)
            writer.add_frame(frame, Annotation(labels, ann.instances, tuple(names), support,
                                               frame_id=frame.frame_id))
            ids.append(frame.frame_id)
        writer.set_splits({"default": {"train": ids[:1], "test": ids[1:]}})
    return fill


@pytest.mark.parametrize("case", ["swap unused", "consistent reorder", "rename"])
def test_diff_reports_vocabulary_renumbering_and_renames(tmp_path, capsys, case):
    base = NAMES + ("sofa", "lamp")
    if case == "swap unused":
        names_b, mapping, expect = NAMES + ("lamp", "sofa"), None, "'sofa' 5 -> 6"
    elif case == "consistent reorder":
        names_b = tuple(reversed(base))
        mapping = {0: 0, **{k: len(base) + 1 - k for k in range(1, len(base) + 1)}}
        expect = "'wall' 1 -> 6"
    else:
        names_b, mapping, expect = ("wall", "floor", "table", "mug", "sofa", "lamp"), None, "'cup' -> 'mug'"
    store = DatasetStore(tmp_path / "store")
    with store.create("syn", "1.0.0", names=base) as writer:
        _renamed(base)(writer)
    with store.create("syn", "2.0.0", names=names_b) as writer:
        _renamed(names_b, mapping)(writer)
    assert nyud("diff", "syn@1.0.0", "2.0.0", "--store", store.root) == 0
    out = capsys.readouterr().out
    assert "(major change)" in out and expect in out
    assert "no changes" not in out and "changed labels" not in out
    changelog_text = out
    assert ("renamed" in changelog_text) == (case == "rename")


def test_diff_label_remap_matches_a_by_name_comparison():
    """The integer remap against the direct definition (pixels whose class *name* differs)."""
    from nyud.store.diff import label_remap

    rng = np.random.default_rng(0)
    names_a = ("a", "b", "c", "d")
    names_b = ("d", "x", "a", "c", "e")
    la, lb = rng.integers(0, 5, (30, 40)), rng.integers(0, 6, (30, 40))
    by_name = np.array([""] + list(names_a), dtype=object)[la] != np.array([""] + list(names_b), dtype=object)[lb]
    assert np.array_equal(label_remap(names_a, names_b)[la] != lb, by_name)
