"""The CLI: nyud build / split / export / import, end to end on small inputs."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
import scipy.io

from nyud.cli import main
from nyud.store import DatasetStore
from tests.test_build import make_inputs
from tests.test_export_fixtures import official_like_arrays, write_official_like


def nyud(*argv):
    return main(["--quiet", *map(str, argv)])


@pytest.mark.parametrize("command", ["build", "split", "export", "import"])
def test_help(command, capsys):
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0
    assert command in capsys.readouterr().out


def test_build_split_export_import_round_trip(tmp_path, capsys):
    frames, ann = make_inputs(tmp_path, n=9)
    store = tmp_path / "store"
    assert nyud("build", "--frames", frames, "--annotations", ann, "--name", "demo",
                "--version", "1.0.0", "--splits", "thirds", "--store", store) == 0
    out = capsys.readouterr().out
    assert "built demo@1.0.0" in out and "split thirds: train" in out and "val 3 frames" in out
    # a wrong bump is a user error (exit 2) naming the expected version
    assert nyud("split", "demo@1.0.0", "--splits", "nyu-v1", "--new-version", "1.1.0",
                "--store", store) == 2
    assert "expected 1.0.1" in capsys.readouterr().err
    assert nyud("split", "demo@1.0.0", "--splits", "nyu-v1", "--new-version", "1.0.1",
                "-o", tmp_path / "splits.json", "--store", store) == 0
    ds = DatasetStore(store).open("demo", "1.0.1")
    assert "random_09" in ds.splits and ds.manifest["parent"] == "1.0.0"
    assert json.loads((tmp_path / "splits.json").read_text())["splits"] == ds.splits
    capsys.readouterr()
    for fmt in ("nyu-mat", "png", "coco"):
        extra = []
        assert nyud("export", "demo@1.0.1", "--format", fmt, "-o", tmp_path / fmt,
                    "--store", store, *extra) == 0, capsys.readouterr().err
    assert nyud("export", "demo@1.0.1", "--format", "png", "--part", "test", "-o",
                tmp_path / "png-test", "--store", store) == 0
    index = json.loads((tmp_path / "png-test" / "index.json").read_text())
    assert index["frames"] == [f for f in ds.frame_ids if f in set(ds.split("test"))]
    assert nyud("export", "demo@1.0.1", "--format", "png", "--part", "nope", "-o",
                tmp_path / "png-x", "--store", store) == 2
    mat = tmp_path / "nyu-mat" / "nyu_depth_v2_labeled.mat"
    assert nyud("import", "nyu-mat", mat, "--name", "back", "--version", "1.0.0",
                "--splits", tmp_path / "nyu-mat" / "splits.mat", "--store", store) == 0
    back = DatasetStore(store).open("back", "1.0.0")
    assert back.frame_ids == ds.frame_ids
    assert back.splits["default"] == ds.splits["default"]
    for fid in ds.frame_ids:
        a, b = ds.read_frame(fid), back.read_frame(fid)
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.depth, b.depth)
        np.testing.assert_array_equal(a.filled_depth, b.filled_depth)
        np.testing.assert_array_equal(ds.read_annotation(fid).labels, back.read_annotation(fid).labels)
    # raw RGB file names recorded by nyud extract survive into the .mat file
    with h5py.File(mat) as f:
        name = "".join(map(chr, f[f["rawRgbFilenames"][0, 0]][:, 0]))
    assert name == f"{ds.frame_ids[0].partition('/')[0]}/r-1000.51-88.ppm"


def test_import_official_like_with_real_split_layout(tmp_path, capsys):
    src = write_official_like(tmp_path / "labeled.mat", official_like_arrays(4))
    scipy.io.savemat(tmp_path / "splits.mat", {"trainNdxs": np.array([[1], [2], [4]], np.uint16),
                                               "testNdxs": np.array([[3]], np.uint16)})
    code = nyud("import", "nyu-mat", src, "--name", "nyu", "--version", "1.0.0", "--splits",
                tmp_path / "splits.mat", "--store", tmp_path / "s", "--json")
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert report["frames"] == 4 and len(report["content_hash"]) == 64


def test_user_errors_exit_2(tmp_path, capsys):
    frames, ann = make_inputs(tmp_path, n=3)
    assert nyud("build", "--frames", frames, "--annotations", tmp_path / "missing", "--name", "d",
                "--version", "1.0.0", "--store", tmp_path / "s") == 2
    assert "annotation folder not found" in capsys.readouterr().err
    assert nyud("export", "nope@1.0.0", "--format", "png", "-o", tmp_path / "o",
                "--store", tmp_path / "s") == 2
    assert nyud("import", "nyu-mat", tmp_path / "none.mat", "--name", "d", "--version", "1.0.0",
                "--store", tmp_path / "s") == 2
    assert "not found" in capsys.readouterr().err


@pytest.mark.slow
def test_full_size_support_round_trip_through_the_nyu_crop(tmp_path, capsys):
    """640x480 frames: support_labels.mat uses the 427x561 NYU crop; what survives comes back."""
    from nyud.annotations import io as ann_io
    from nyud.capture import frames as frames_io
    from nyud.records import Annotation, SupportRelation
    from tests.test_export_fixtures import NAMES, make_annotation, make_frame

    anns = {}
    for i in range(3):
        frame = make_frame(i, f"office_000{i}", h=480, w=640)
        frames_io.write_extracted_frame(tmp_path / "frames", frame)
        a = make_annotation(frame)
        labels = a.labels.copy()
        instances = a.instances.copy()
        labels[260:300, 280:380], instances[260:300, 280:380] = 3, 1  # table part inside the crop
        labels[200:260, 300:360], instances[200:260, 300:360] = 4, 2  # a second cup on it
        support = a.support + (SupportRelation((4, 2), (3, 1), 1),)
        anns[frame.frame_id] = Annotation(labels, instances, NAMES, support, frame_id=frame.frame_id)
    ann_io.write_annotations(tmp_path / "ann", anns, NAMES)
    store = tmp_path / "store"
    assert nyud("build", "--frames", tmp_path / "frames", "--annotations", tmp_path / "ann",
                "--name", "full", "--version", "1.0.0", "--splits", "thirds", "--store", store) == 0
    assert nyud("export", "full@1.0.0", "--format", "nyu-mat", "-o", tmp_path / "mat",
                "--store", store) == 0
    out = capsys.readouterr().out
    # the fixture's cup (rows 12..15) lies above the crop's first row (44): its relation is lost
    assert "support relation(s) have no NYU region id" in out
    assert nyud("import", "nyu-mat", tmp_path / "mat" / "nyu_depth_v2_labeled.mat", "--name", "back",
                "--version", "1.0.0", "--support", tmp_path / "mat" / "support_labels.mat",
                "--store", store) == 0
    ds, back = DatasetStore(store).open("full", "1.0.0"), DatasetStore(store).open("back", "1.0.0")
    for fid in ds.frame_ids:
        original = set(ds.read_annotation(fid).support)
        returned = set(back.read_annotation(fid).support)
        assert returned < original
        assert SupportRelation((4, 2), (3, 1), 1) in returned
        assert all(r.supported != (4, 1) for r in returned)  # the cropped-away cup
