"""nyu-mat export/import: the official layout read by a public-style loader, round trips."""

from __future__ import annotations

import time
import tracemalloc

import h5py
import numpy as np
import pytest
import scipy.io

from nyud.errors import DatasetError, InputFormatError, ValidationError
from nyud.export import nyu_mat
from nyud.store import DatasetStore
from tests.test_export_fixtures import (
    NAMES,
    make_dataset,
    official_like_arrays,
    write_official_like,
)


def public_loader(path):
    """Reads the file the way TFDS / NICR / curfil do (h5py, transposes, char refs)."""
    out = []
    with h5py.File(path, "r") as f:
        names = ["".join(map(chr, f[ref][:, 0])) for ref in f["names"][0]]
        images = np.array(f["images"]).transpose(0, 3, 2, 1)  # NICR: 'bc10' -> 'b01c'
        labels_nicr = np.array(f["labels"]).transpose(0, 2, 1)  # NICR: 'b10' -> 'b01'
        for i in range(f["accelData"].shape[1]):             # TFDS loop
            out.append({
                "image": np.transpose(f["images"][i]),
                "image_nicr": images[i],
                "image_curfil": f["images"][i].T,               # curfil: images[i].T
                "labels_nicr": labels_nicr[i],
                "depth": np.transpose(f["depths"][i]),
                "raw": f["rawDepths"][i].T,
                "labels": np.transpose(f["labels"][i]).astype(np.uint16),
                "instances": np.transpose(f["instances"][i]).astype(np.uint8),
                "accel": f["accelData"][:, i].astype(np.float32),
                "scene": "".join(map(chr, f[f["scenes"][0, i]][:, 0])),
                "scene_type": "".join(map(chr, f[f["sceneTypes"][0, i]][:, 0])),
                "depth_file": "".join(map(chr, f[f["rawDepthFilenames"][0, i]][:, 0])),
            })
    return names, out


def test_header_block():
    block = nyu_mat.mat73_header()
    assert len(block) == 512 and block.startswith(b"MATLAB 7.3 MAT-file, Platform: GLNXA64")
    assert block[124:128] == b"\x00\x02IM"


def test_export_is_read_by_public_loaders(tmp_path):
    _, ds = make_dataset(tmp_path / "store")
    report = nyu_mat.export_nyu_mat(ds, tmp_path / "out")
    path = tmp_path / "out" / nyu_mat.LABELED_FILE
    assert nyu_mat.is_mat73(path)
    ids = [f for f in ds.frame_ids if ds.manifest["frames"][f]["annotated"]]
    assert report.frames == len(ids) == 6
    with h5py.File(path, "r") as f:
        h, w = 48, 64
        assert f["images"].shape == (6, 3, w, h) and f["images"].dtype == np.uint8
        for var, dtype in (("depths", np.float32), ("rawDepths", np.float32),
                           ("labels", np.uint16), ("instances", np.uint8)):
            assert f[var].shape == (6, w, h) and f[var].dtype == dtype, var
        assert f["accelData"].shape == (4, 6) and f["accelData"].dtype == np.float64
        assert f["names"].shape == (1, len(NAMES))
        for var in ("scenes", "sceneTypes", "rawRgbFilenames", "rawDepthFilenames"):
            assert f[var].shape == (1, 6) and f[var].dtype == h5py.ref_dtype
            assert f[var].attrs["MATLAB_class"] == b"cell"
        assert f["images"].attrs["MATLAB_class"] == b"uint8"
        assert f["depths"].attrs["MATLAB_class"] == b"single"
        ref = f[f["names"][0, 0]]
        assert ref.shape == (len("wall"), 1) and ref.dtype == np.uint16
        assert ref.attrs["MATLAB_class"] == b"char" and ref.attrs["MATLAB_int_decode"] == 2
        assert ref.parent.name == "/#refs#"
    names, frames = public_loader(path)
    assert tuple(names) == NAMES
    for fid, got in zip(ids, frames):
        frame, ann = ds.read_frame(fid), ds.read_annotation(fid)
        np.testing.assert_array_equal(got["image"], frame.rgb)
        np.testing.assert_array_equal(got["image_nicr"], frame.rgb)
        np.testing.assert_array_equal(got["image_curfil"], frame.rgb)
        np.testing.assert_array_equal(got["labels_nicr"], ann.labels)
        np.testing.assert_array_equal(got["depth"], frame.filled_depth)
        np.testing.assert_array_equal(got["raw"], np.nan_to_num(frame.depth, nan=0.0))
        np.testing.assert_array_equal(got["labels"], ann.labels)
        np.testing.assert_array_equal(got["instances"], ann.instances)
        a = frame.accel
        np.testing.assert_array_equal(got["accel"], [a.x, a.y, a.z, a.tilt_angle])
        assert got["scene"] == frame.scene_id and got["scene_type"] == frame.scene_type
        assert got["depth_file"] == fid + ".pgm"
    splits = scipy.io.loadmat(tmp_path / "out" / nyu_mat.SPLITS_FILE)
    assert splits["__header__"].startswith(b"MATLAB 5.0 MAT-file, Platform: GLNXA64, Created on")
    assert splits["trainNdxs"].dtype == np.uint16 and splits["trainNdxs"].shape[1] == 1
    train = [ids[k - 1] for k in splits["trainNdxs"].ravel()]
    test = [ids[k - 1] for k in splits["testNdxs"].ravel()]
    assert sorted(train) == sorted(ds.splits["default"]["train"])
    assert sorted(test) == sorted(ds.splits["default"]["test"])


def test_import_streams_official_like_file_exactly(tmp_path):
    data = official_like_arrays(7)
    src = write_official_like(tmp_path / "labeled.mat", data)
    store = DatasetStore(tmp_path / "store")
    report = nyu_mat.import_nyu_mat(src, store, "nyu", "1.0.0")
    ds = store.open("nyu", "1.0.0")
    assert report.frames == 7 and ds.names == NAMES
    assert ds.frame_ids[0] == "bedroom_0001/d-1316653580.471513-1316138413"
    for i, fid in enumerate(ds.frame_ids):
        frame, ann = ds.read_frame(fid), ds.read_annotation(fid)
        np.testing.assert_array_equal(frame.rgb, data["rgb"][i])
        np.testing.assert_array_equal(frame.filled_depth, data["depths"][i])
        raw = data["raw"][i].copy()
        raw[raw == 0] = np.nan
        np.testing.assert_array_equal(frame.depth, raw)
        np.testing.assert_array_equal(ann.labels, data["labels"][i])
        np.testing.assert_array_equal(ann.instances, data["instances"][i])
        assert frame.scene_id == data["scenes"][i] and frame.scene_type == data["types"][i]
        assert [frame.accel.x, frame.accel.y, frame.accel.z, frame.accel.tilt_angle] == data["accel"][i]
    assert ds.config["nyu_mat"]["rawRgbFilenames"][ds.frame_ids[3]] == data["rgbnames"][3]


def _arrays(path):
    with h5py.File(path, "r") as f:
        out = {k: f[k][()] for k in ("images", "depths", "rawDepths", "labels", "instances",
                                     "accelData")}
        for k in ("names", "scenes", "sceneTypes", "rawRgbFilenames", "rawDepthFilenames"):
            out[k] = ["".join(map(chr, f[r][:, 0])) if f[r].dtype == np.uint16 else ""
                      for r in f[k][0]]
    return out


def test_round_trip_import_export_import_identical(tmp_path):
    data = official_like_arrays(6, seed=3)
    src = write_official_like(tmp_path / "labeled.mat", data)
    scipy.io.savemat(tmp_path / "splits.mat", {
        "trainNdxs": np.array([[1], [2], [5], [6]], np.uint16),
        "testNdxs": np.array([[3], [4]], np.uint16)})
    store = DatasetStore(tmp_path / "store")
    nyu_mat.import_nyu_mat(src, store, "nyu", "1.0.0", splits=tmp_path / "splits.mat",
                           allow_scene_overlap=True)
    first = store.open("nyu", "1.0.0")
    nyu_mat.export_nyu_mat(first, tmp_path / "out", support=False)
    exported = tmp_path / "out" / nyu_mat.LABELED_FILE
    a, b = _arrays(src), _arrays(exported)
    for key in a:
        if isinstance(a[key], np.ndarray):
            assert a[key].dtype == b[key].dtype, key
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        else:
            assert a[key] == b[key], key
    back = scipy.io.loadmat(tmp_path / "out" / nyu_mat.SPLITS_FILE)
    np.testing.assert_array_equal(back["trainNdxs"], [[1], [2], [5], [6]])
    np.testing.assert_array_equal(back["testNdxs"], [[3], [4]])
    nyu_mat.import_nyu_mat(exported, store, "nyu2", "1.0.0", splits=tmp_path / "out" / "splits.mat",
                           allow_scene_overlap=True)
    second = store.open("nyu2", "1.0.0")
    assert second.content_hash == first.content_hash  # identical arrays, metadata and splits
    assert second.config["nyu_mat"] == first.config["nyu_mat"]


def test_import_refuses_leaky_index_split_unless_allowed(tmp_path):
    src = write_official_like(tmp_path / "labeled.mat", official_like_arrays(8))
    scipy.io.savemat(tmp_path / "splits.mat", {"trainNdxs": np.array([[1], [2]], np.uint16),
                                               "testNdxs": np.array([[5], [6]], np.uint16)})
    store = DatasetStore(tmp_path / "store")
    with pytest.raises(ValidationError, match="bedroom_0001"):  # frames 1 and 5: same scene
        nyu_mat.import_nyu_mat(src, store, "nyu", "1.0.0", splits=tmp_path / "splits.mat")
    assert store.versions("nyu") == []  # nothing left behind


def _import_peak(tmp_path, n):
    src = write_official_like(tmp_path / f"labeled{n}.mat", official_like_arrays(n, h=120, w=160))
    store = DatasetStore(tmp_path / f"store{n}")
    tracemalloc.start()
    nyu_mat.import_nyu_mat(src, store, "nyu", "1.0.0")
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak


def test_import_memory_does_not_grow_with_the_file(tmp_path):
    _import_peak(tmp_path, 2)  # warm-up: lazy imports allocate once
    small, large = _import_peak(tmp_path, 4), _import_peak(tmp_path, 40)
    frame_bytes = 120 * 160 * (3 + 4 + 4 + 2 + 1)
    # a whole-array read would add 36 frames (~9.7 MB); streaming adds at most bookkeeping
    assert large - small < 3 * frame_bytes, (small, large, frame_bytes)


def test_bad_files_name_the_problem(tmp_path):
    junk = tmp_path / "junk.mat"
    junk.write_bytes(b"not a mat file at all")
    with pytest.raises(InputFormatError, match="not an HDF5"):
        nyu_mat.NyuMatFile(junk)
    with pytest.raises(InputFormatError, match="not found"):
        nyu_mat.NyuMatFile(tmp_path / "missing.mat")
    partial = tmp_path / "partial.mat"
    with h5py.File(partial, "w") as f:
        f["images"] = np.zeros((1, 3, 4, 3), np.uint8)
    with pytest.raises(InputFormatError) as info:
        nyu_mat.NyuMatFile(partial)
    assert info.value.field == "depths" and "partial.mat" in str(info.value)
    wrong = tmp_path / "wrong.mat"
    with h5py.File(wrong, "w") as f:
        f["images"] = np.zeros((2, 3, 4, 3), np.uint8)
        for k in ("depths", "rawDepths", "labels", "instances"):
            f[k] = np.zeros((2, 3, 4), np.float32)  # W and H swapped
        f.create_dataset("names", shape=(1, 0), dtype=h5py.ref_dtype)
    with pytest.raises(InputFormatError, match="shape disagrees") as info:
        nyu_mat.NyuMatFile(wrong)
    assert info.value.field == "depths"


def test_export_refuses_unfilled_and_big_instances(tmp_path):
    from tests.test_export_fixtures import make_annotation, make_frame

    store = DatasetStore(tmp_path / "s")
    with store.create("u", "1.0.0", names=NAMES) as w:
        frame = make_frame(0, "bedroom_0001", filled=False)
        w.add_frame(frame, make_annotation(frame))
    ds = store.open("u", "1.0.0")
    with pytest.raises(DatasetError, match="nyud fill") as info:
        nyu_mat.export_nyu_mat(ds, tmp_path / "o", support=False)
    assert info.value.frame == frame.frame_id
    assert not (tmp_path / "o" / nyu_mat.LABELED_FILE).exists()
    assert not any((tmp_path / "o").glob(".*.tmp"))  # no half-written file left
    nyu_mat.export_nyu_mat(ds, tmp_path / "o", support=False, allow_unfilled=True)
    with h5py.File(tmp_path / "o" / nyu_mat.LABELED_FILE) as f:
        np.testing.assert_array_equal(f["depths"][0], f["rawDepths"][0])
    ann = make_annotation(frame)
    ann.instances[ann.labels == 1] = 300
    with pytest.raises(ValidationError, match="uint8"):
        nyu_mat.frame_to_record(frame, ann, allow_unfilled=True)


def test_frame_id_from_filename():
    f = nyu_mat.frame_id_from_filename
    assert f("bedroom_0001/d-1.5-2.pgm", "bedroom_0001", 0) == "bedroom_0001/d-1.5-2"
    assert f("d-1.5-2.pgm", "bedroom_0001", 0) == "bedroom_0001/d-1.5-2"
    assert f("", "cafe_0001a", 4) == "cafe_0001a/frame_00005"


def test_accel_vector_round_trip():
    from nyud.records import AccelSample

    a = AccelSample(-12, 800, 3, -7, 0)
    assert nyu_mat.accel_from_vector(nyu_mat.accel_vector(a)) == a
    assert nyu_mat.accel_from_vector(np.array([0.1, 2, 3, 4])) is None
    assert nyu_mat.accel_from_vector(np.full(4, np.nan)) is None


def test_support_labels_exported_in_nyu_numbering_and_imported_back(tmp_path):
    _, ds = make_dataset(tmp_path / "store", n=3, unannotated=0)
    report = nyu_mat.export_nyu_mat(ds, tmp_path / "out")
    assert not report.notes
    cells = scipy.io.loadmat(tmp_path / "out" / nyu_mat.SUPPORT_FILE)["supportLabels"]
    assert cells.shape == (3, 1)
    # regions in NYU order: wall 1, floor 2, table 3, cup 4, chair#1 5, chair#2 6
    np.testing.assert_array_equal(cells[0, 0], [[4, 3, 1], [3, 2, 1], [5, -1, 1], [6, 1, 2],
                                                [2, 0, 0]])
    store = DatasetStore(tmp_path / "store")
    nyu_mat.import_nyu_mat(tmp_path / "out" / nyu_mat.LABELED_FILE, store, "back", "1.0.0",
                           support=tmp_path / "out" / nyu_mat.SUPPORT_FILE)
    back = store.open("back", "1.0.0")
    for fid in ds.frame_ids:
        assert set(back.read_annotation(fid).support) == set(ds.read_annotation(fid).support)
    bad = tmp_path / "bad_support.mat"
    cell = np.empty((2, 1), dtype=object)
    cell[0, 0], cell[1, 0] = np.zeros((0, 3)), np.zeros((0, 3))
    scipy.io.savemat(bad, {"supportLabels": cell})
    with pytest.raises(InputFormatError, match="one cell per frame"):
        nyu_mat.import_nyu_mat(tmp_path / "out" / nyu_mat.LABELED_FILE, store, "back2", "1.0.0",
                               support=bad)


def test_import_new_version_follows_the_version_rules(tmp_path):
    data = official_like_arrays(5, seed=1)
    store = DatasetStore(tmp_path / "store")
    nyu_mat.import_nyu_mat(write_official_like(tmp_path / "a.mat", data), store, "nyu", "1.0.0")
    data["labels"][2][0, :7] = 3  # a corrected label
    fixed = write_official_like(tmp_path / "b.mat", data)
    with pytest.raises(DatasetError, match="patch change") as info:
        nyu_mat.import_nyu_mat(fixed, store, "nyu", "1.1.0")
    assert info.value.expected == "1.0.1" and store.versions("nyu") == ["1.0.0"]
    report = nyu_mat.import_nyu_mat(fixed, store, "nyu", "1.0.1")
    assert any("latest version, 1.0.0" in n for n in report.notes)
    log = (store.path("nyu", "1.0.1") / "CHANGELOG.md").read_text()
    assert "changed labels" in log and "7 px" in log


def test_export_is_byte_reproducible(tmp_path):
    _, ds = make_dataset(tmp_path / "store", n=3, unannotated=0)
    nyu_mat.export_nyu_mat(ds, tmp_path / "a")
    time.sleep(1.1)  # header times come from the dataset, not the clock
    nyu_mat.export_nyu_mat(ds, tmp_path / "b")
    for name in (nyu_mat.LABELED_FILE, nyu_mat.SPLITS_FILE):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


def test_import_reads_files_chunked_across_frames(tmp_path):
    # MATLAB may chunk across frames; the importer must give the same arrays
    data = official_like_arrays(5, seed=7)
    plain = write_official_like(tmp_path / "plain.mat", data)
    chunked = write_official_like(tmp_path / "chunked.mat", data, frames_per_chunk=3)
    with h5py.File(chunked) as f:
        assert f["images"].chunks == (3, 3, 16, 12) and f["images"].compression == "gzip"
    store = DatasetStore(tmp_path / "store")
    nyu_mat.import_nyu_mat(plain, store, "a", "1.0.0")
    nyu_mat.import_nyu_mat(chunked, store, "b", "1.0.0")
    assert store.open("a", "1.0.0").content_hash == store.open("b", "1.0.0").content_hash
