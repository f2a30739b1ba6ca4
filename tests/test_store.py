"""The versioned dataset store: round trip, immutability, atomicity, integrity, diff."""

from __future__ import annotations

import json
import os
import pickle
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from nyud.errors import DatasetError, ValidationError
from nyud.store import DatasetStore, diff, parse_version
from tests.store_fixtures import NAMES, fill_version, make_annotation, make_frame


@pytest.fixture
def store(tmp_path) -> DatasetStore:
    return DatasetStore(tmp_path / "datasets")


def test_round_trip_every_field(store):
    with store.create("syn", "1.0.0", names=NAMES, config={"seed": 3}) as writer:
        ids = fill_version(writer)
    with store.open("syn", "1.0.0") as ds:
        assert ds.frame_ids == ids and len(ds) == 4 and ds.names == NAMES
        assert ds.split("test") == ids[2:] and ds.config == {"seed": 3}
        for i, fid in enumerate(ids):
            expected = make_frame(i, ("bedroom_0001", "kitchen_0002")[i % 2])
            got = ds.read_frame(fid)
            for key in ("rgb", "depth", "filled_depth", "raw_depth"):
                np.testing.assert_array_equal(getattr(got, key), getattr(expected, key))
            assert got.accel == expected.accel and got.depth_time == expected.depth_time
            assert (got.scene_id, got.scene_type, got.frame_id) == (expected.scene_id, expected.scene_type, fid)
            ann = ds.read_annotation(fid)
            ref = make_annotation(expected)
            np.testing.assert_array_equal(ann.labels, ref.labels)
            np.testing.assert_array_equal(ann.instances, ref.instances)
            assert ann.support == ref.support
        manifest = ds.manifest
        assert manifest["counts"] == {"frames": 4, "annotated": 4, "scenes": 2, "support_relations": 8}
        assert manifest["parent"] is None and manifest["nyud_version"]
        assert (ds.directory / "CHANGELOG.md").read_text().startswith("# syn 1.0.0")


def test_unannotated_frames_and_latest(store):
    with store.create("syn", "1.0.0", names=NAMES) as writer:
        fill_version(writer, annotated=False)
    with store.create("syn", "1.10.0", names=NAMES, parent="1.0.0") as writer:
        fill_version(writer, n=2, annotated=False)
    with store.create("syn", "1.9.0", names=NAMES, parent="1.0.0") as writer:
        fill_version(writer, n=2, annotated=False)
    assert store.versions("syn") == ["1.0.0", "1.9.0", "1.10.0"]
    ds = store.open("syn", "latest")
    assert ds.version == "1.10.0" and ds.read_annotation(ds.frame_ids[0]) is None


def test_same_content_same_hash(store):
    for version in ("1.0.0", "2.0.0"):
        with store.create("syn", version, names=NAMES, config={"when": version}) as writer:
            fill_version(writer)
    assert store.open("syn", "1.0.0").content_hash == store.open("syn", "2.0.0").content_hash


def test_overwrite_and_bad_names_refused(store):
    with store.create("syn", "1.0.0", names=NAMES) as writer:
        fill_version(writer)
    with pytest.raises(DatasetError, match="immutable"):
        with store.create("syn", "1.0.0", names=NAMES):
            pass
    with pytest.raises(DatasetError, match="semantic version"):
        with store.create("syn", "v1", names=NAMES):
            pass
    with pytest.raises(DatasetError, match="parent"):
        with store.create("syn", "1.1.0", names=NAMES, parent="0.9.0"):
            pass
    with pytest.raises(DatasetError, match="no such version"):
        store.open("syn", "3.0.0")
    with pytest.raises(DatasetError, match="no such dataset"):
        store.open("nope")


def test_invalid_content_refused_and_nothing_left(store):
    frame = make_frame(0)
    with pytest.raises(ValidationError, match="twice"):
        with store.create("syn", "1.0.0", names=NAMES) as writer:
            writer.add_frame(frame)
            writer.add_frame(frame)
    with pytest.raises(ValidationError, match="vocabulary"):
        with store.create("syn", "1.0.0", names=NAMES) as writer:
            ann = make_annotation(frame)
            writer.add_frame(frame, type(ann)(ann.labels, ann.instances, NAMES + ("x",)))
    with pytest.raises(ValidationError, match="split"):
        with store.create("syn", "1.0.0", names=NAMES) as writer:
            writer.add_frame(frame)
            writer.set_splits({"default": {"train": ["missing/frame"]}})
    assert store.versions("syn") == []
    assert not [p for p in (store.root / "syn").iterdir()]


def test_exception_mid_write_leaves_earlier_version_intact(store):
    with store.create("syn", "1.0.0", names=NAMES) as writer:
        fill_version(writer)
    before = store.verify("syn", "1.0.0")
    with pytest.raises(RuntimeError):
        with store.create("syn", "1.1.0", names=NAMES, parent="1.0.0") as writer:
            fill_version(writer, n=2)
            raise RuntimeError("simulated crash")
    assert store.versions("syn") == ["1.0.0"]
    assert before.ok and store.verify("syn", "1.0.0").ok
    assert sorted(p.name for p in (store.root / "syn").iterdir()) == ["1.0.0"]


def test_kill_mid_write_leaves_no_version(store, tmp_path):
    """A writer killed with SIGKILL mid-write leaves only an invisible temporary folder."""
    repo = Path(__file__).resolve().parents[1]
    script = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(repo)!r})
        from nyud.store import DatasetStore
        from tests.store_fixtures import NAMES, make_frame
        store = DatasetStore({str(store.root)!r})
        with store.create("syn", "2.0.0", names=NAMES) as writer:
            for i in range(1000):
                writer.add_frame(make_frame(i))
                if i == 3:
                    print("writing", flush=True)
    """)
    with store.create("syn", "1.0.0", names=NAMES) as writer:
        fill_version(writer)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "writing"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert store.versions("syn") == ["1.0.0"]
    leftovers = [p.name for p in (store.root / "syn").iterdir() if p.name.startswith(".tmp-")]
    assert len(leftovers) == 1
    assert store.verify("syn", "1.0.0").ok
    assert [p.name for p in store.clean()] == leftovers
    with pytest.raises(DatasetError):
        store.open("syn", "2.0.0")


def test_tampered_data_detected_by_verify_and_read(store):
    with store.create("syn", "1.0.0", names=NAMES) as writer:
        ids = fill_version(writer)
    path = store.path("syn", "1.0.0")
    data = path / "data.h5"
    import h5py

    opened_before = store.open("syn", "1.0.0")  # tampering after open is caught on read
    os.chmod(data, 0o644)
    with h5py.File(data, "r+") as h5:
        arr = h5[f"frames/{ids[1]}/labels"]
        arr[0, 0] = 3
    report = store.verify("syn", "1.0.0")
    assert not report.ok
    assert any(ids[1] in p and "labels" in p for p in report.problems)
    assert any("data.h5" in p and "sha256" in p for p in report.problems)
    with pytest.raises(DatasetError, match="size"):
        store.open("syn", "1.0.0")
    with opened_before as ds:
        ds.read_frame(ids[0])  # an untouched frame still reads
        with pytest.raises(DatasetError, match="tampered") as info:
            ds.read_annotation(ids[1])
        assert info.value.frame == ids[1] and info.value.field == "labels"


def test_tampered_manifest_refused_on_open(store):
    with store.create("syn", "1.0.0", names=NAMES) as writer:
        ids = fill_version(writer)
    manifest_path = store.path("syn", "1.0.0") / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["frames"][ids[0]]["arrays"]["rgb"] = "0" * 64
    os.chmod(manifest_path, 0o644)
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match="edited manifest") as info:
        store.open("syn", "1.0.0")
    assert info.value.frame == ids[0]
    manifest_path.write_text("{not json")
    with pytest.raises(DatasetError, match="not valid JSON"):
        store.open("syn", "1.0.0")
    assert not store.verify("syn", "1.0.0").ok


def test_extra_file_reported(store):
    with store.create("syn", "1.0.0", names=NAMES) as writer:
        fill_version(writer)
    (store.path("syn", "1.0.0") / "stray.txt").write_text("x")
    assert any("not listed" in p for p in store.verify("syn", "1.0.0").problems)


def test_files_are_read_only(store):
    with store.create("syn", "1.0.0", names=NAMES) as writer:
        fill_version(writer)
    for file in store.path("syn", "1.0.0").iterdir():
        assert file.stat().st_mode & 0o222 == 0


def test_pickled_version_reads(store):
    with store.create("syn", "1.0.0", names=NAMES) as writer:
        ids = fill_version(writer)
    ds = store.open("syn")
    ds.read_frame(ids[0])
    clone = pickle.loads(pickle.dumps(ds))
    np.testing.assert_array_equal(clone.read_frame(ids[1]).rgb, ds.read_frame(ids[1]).rgb)


def test_diff_reports_frames_labels_splits(store):
    with store.create("syn", "1.0.0", names=NAMES) as writer:
        ids = fill_version(writer)
    with store.create("syn", "1.0.1", names=NAMES, parent="1.0.0") as writer:
        for i in range(4):
            frame = make_frame(i, ("bedroom_0001", "kitchen_0002")[i % 2])
            writer.add_frame(frame, make_annotation(frame, cup_rows=14 if i == 2 else 10))
        writer.set_splits({"default": {"train": ids[:1], "test": ids[1:]}})
    with store.create("syn", "1.1.0", names=NAMES + ("book",), parent="1.0.1") as writer:
        frame = make_frame(9)
        writer.add_frame(frame, None)
    a, b, c = (store.open("syn", v) for v in ("1.0.0", "1.0.1", "1.1.0"))
    report = diff(a, b)
    assert report.added_frames == [] and report.removed_frames == [] and report.changed_frames == []
    assert [(ch.frame_id, ch.changed_pixels) for ch in report.label_changes] == [(ids[2], 2 * 5)]
    assert report.split_changes == {"default": {"train": {"added": [], "removed": [ids[1]]},
                                                "test": {"added": [ids[1]], "removed": []}}}
    assert report.kind() == "patch"
    report = diff(b, c)
    assert report.added_frames == [make_frame(9).frame_id] and report.removed_frames == ids
    assert report.vocabulary_added == ["book"] and not report.vocabulary_renumbered
    assert report.kind() == "major"  # frames were removed
    assert diff(a, a).empty and diff(a, a).kind() == "none"


def test_parse_version_orders_numerically():
    assert parse_version("1.10.0") > parse_version("1.9.3")
    assert str(parse_version("1.2.3").bump("minor")) == "1.3.0"
    with pytest.raises(DatasetError):
        parse_version("01.2.3")


def test_annotation_without_support_round_trips(store):
    frame = make_frame(0)
    ann = make_annotation(frame)
    bare = type(ann)(ann.labels, ann.instances, NAMES, frame_id=frame.frame_id)
    with store.create("syn", "1.0.0", names=NAMES) as writer:
        writer.add_frame(frame, bare)
    assert store.open("syn").read_annotation(frame.frame_id).support == ()
    assert store.verify("syn", "1.0.0").ok


def test_store_and_annotation_folders_share_one_support_codec():
    # the (K, 5) support layout has one implementation (nyud.annotations.io), with its checks
    from nyud.annotations import io as ann_io
    from nyud.errors import InputFormatError
    from nyud.store import encoding

    frame = make_frame(0)
    ann = make_annotation(frame)
    stored = encoding.encode(frame, ann).arrays["support"]
    assert stored.dtype == np.int32 and stored.shape == (len(ann.support), 5)
    np.testing.assert_array_equal(stored, ann_io.support_to_array(ann.support))
    arrays = dict(encoding.encode(frame, ann).arrays)
    assert encoding.decode_annotation(frame.frame_id, arrays, NAMES).support == ann.support
    arrays["support"] = np.array([[1, 1, -1, -1, 3]], np.int32)  # corrupt support type
    with pytest.raises(InputFormatError) as info:
        encoding.decode_annotation(frame.frame_id, arrays, NAMES)
    assert info.value.frame == frame.frame_id and info.value.field == "support"
    assert not hasattr(encoding, "support_rows") and not hasattr(encoding, "relations_from_rows")


def test_extra_ground_truth_arrays(store):
    frame = make_frame(0)
    extent = np.zeros((frame.height, frame.width), bool)
    extent[5:20, 3:30] = True
    with store.create("syn", "1.0.0", names=NAMES) as writer:
        writer.add_frame(frame, make_annotation(frame), extras={"extent": extent})
        other = make_frame(1)
        writer.add_frame(other, None)
    ds = store.open("syn")
    np.testing.assert_array_equal(ds.read_extent(frame.frame_id), extent)
    assert ds.read_extent(other.frame_id) is None and ds.extra_names(frame.frame_id) == ["extent"]
    assert store.verify("syn", "1.0.0").ok
    with pytest.raises(ValidationError, match="size"):
        with store.create("syn", "1.0.1", names=NAMES) as writer:
            writer.add_frame(frame, None, extras={"extent": extent[:3]})
    with store.create("syn", "1.0.1", names=NAMES, parent="1.0.0") as writer:
        writer.add_frame(frame, make_annotation(frame), extras={"extent": ~extent})
        writer.add_frame(other, None)
    report = diff(ds, store.open("syn", "1.0.1"))
    assert report.changed_frames == [] and report.extras_changed == {"extent": [frame.frame_id]}
    assert report.kind() == "patch"


def test_renumbered_vocabulary_is_major(store):
    with store.create("syn", "1.0.0", names=NAMES) as writer:
        writer.add_frame(make_frame(0))
    with store.create("syn", "2.0.0", names=NAMES[::-1], parent="1.0.0") as writer:
        writer.add_frame(make_frame(0))
    report = diff(store.open("syn", "1.0.0"), store.open("syn", "2.0.0"))
    assert report.vocabulary_renumbered and report.kind() == "major"
