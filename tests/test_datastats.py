"""Dataset statistics (nyud.datastats, ``nyud stats``) against hand-made label maps."""

from __future__ import annotations

import io
import json
import tarfile

import cv2
import numpy as np
import pytest
from store_fixtures import fill_version, make_annotation, make_frame

from nyud.cli import main
from nyud.datastats import (
    DatasetStatistics,
    frame_statistics,
    support_chain_depths,
    total_variation,
)
from nyud.datastats.frame import DEPTH_BINS, REGION_SIZE_BINS
from nyud.datastats.report import class_distribution, comparison
from nyud.datastats.sources import annotation_stats, label_map_statistics
from nyud.records import SupportRelation
from nyud.store import DatasetStore


def test_frame_statistics_hand_counted():
    # 4 x 5 map: 3 unlabelled pixels, two instances of class 1, one of class 2
    labels = np.array([[0, 1, 1, 2, 2], [0, 1, 1, 2, 2], [0, 1, 1, 1, 1], [2, 2, 2, 2, 2]], np.uint16)
    instances = np.array([[0, 1, 1, 1, 1], [0, 1, 1, 1, 1], [0, 2, 2, 2, 2], [1, 1, 1, 1, 1]], np.uint16)
    depth = np.full(labels.shape, 2.1, np.float32)
    depth[0, :2] = np.nan
    depth[3] = 0.1
    s = frame_statistics(labels, num_classes=2, instances=instances, depth=depth)
    assert s.class_pixels.tolist() == [3, 8, 9]
    assert s.objects == 3  # (1, 1) 4 px, (1, 2) 4 px, (2, 1) 9 px
    assert s.region_sizes[0] == 3 and s.region_sizes.sum() == 3  # all in [1, 10)
    assert (s.depth_missing, s.depth_pixels) == (2, 20)
    assert s.depth_histogram[8] == 13 and s.depth_histogram[0] == 5 and s.depth_histogram.sum() == 18
    assert s.objects is not None and frame_statistics(labels, num_classes=2).objects is None
    with pytest.raises(ValueError):
        frame_statistics(labels, num_classes=1)


def test_region_size_bins_and_depth_beyond_range():
    labels = np.zeros((40, 40), np.uint16)
    labels[:10, :10] = 1  # 100 px -> bin [100, 316)
    labels[20:, :] = 2    # 800 px -> bin [316, 1000)
    depth = np.full((40, 40), 12.0)
    s = frame_statistics(labels, num_classes=2, instances=(labels > 0).astype(np.uint16), depth=depth)
    assert s.region_sizes[np.searchsorted(REGION_SIZE_BINS, 100, side="right") - 1] == 1
    assert s.region_sizes[np.searchsorted(REGION_SIZE_BINS, 800, side="right") - 1] == 1
    assert s.depth_histogram[-1] == 1600 and len(s.depth_histogram) == len(DEPTH_BINS) - 1


def test_support_chain_depths_and_types():
    rels = [SupportRelation((4, 1), (3, 1), 1),   # cup on book
            SupportRelation((3, 1), (2, 1), 1),   # book on table
            SupportRelation((2, 1), None, 1),     # table on the hidden floor
            SupportRelation((5, 1), (6, 1), 2),   # picture on the wall (wall not supported)
            SupportRelation((7, 1), (7, 2), 1), SupportRelation((7, 2), (7, 1), 1)]  # a cycle
    depths = support_chain_depths(rels)
    assert depths[(4, 1)] == 3 and depths[(3, 1)] == 2 and depths[(2, 1)] == 1 and depths[(5, 1)] == 1
    assert {depths[(7, 1)], depths[(7, 2)]} <= {1, 2}  # cut where it closes, finite
    s = frame_statistics(np.ones((2, 2), np.uint16), num_classes=1, support=rels)
    assert s.support_types.tolist() == [4, 1, 1]  # below, behind, hidden
    assert s.max_chain == 3 and s.chain_depths[3] == 1


def test_merge_equals_one_pass_and_state_round_trip():
    rng = np.random.default_rng(0)
    frames = []
    for i in range(7):
        labels = rng.integers(0, 4, (6, 7)).astype(np.uint16)
        inst = rng.integers(1, 3, (6, 7)).astype(np.uint16)
        depth = rng.uniform(0.3, 9, (6, 7))
        depth[rng.random((6, 7)) < 0.2] = np.nan
        rels = [SupportRelation((1, 1), (2, 1), 1)] if i % 2 else []
        frames.append(frame_statistics(labels, num_classes=3, instances=inst, depth=depth, support=rels,
                                       frame_id=f"s{i % 3}_0001/f{i}", scene_id=f"s{i % 3}_0001",
                                       scene_type=f"s{i % 3}"))
    whole = DatasetStatistics(("a", "b", "c"))
    for f in frames:
        whole.update(f)
    left, right = DatasetStatistics(("a", "b", "c")), DatasetStatistics(("a", "b", "c"))
    for f in frames[:3]:
        left.update(f)
    for f in frames[3:]:
        right.update(f)
    merged = DatasetStatistics.from_state(json.loads(json.dumps(left.state()))).merge(right)
    assert merged.compute() == whole.compute()
    summary = whole.compute()
    assert summary["frames"] == 7 and summary["scenes"] == 3
    assert summary["scene_types"]["s0"] == {"scenes": 1, "frames": 3}
    objs = [f.objects for f in frames]
    assert summary["objects_per_image"]["mean"] == pytest.approx(np.mean(objs))
    assert summary["objects_per_image"]["median"] == pytest.approx(np.median(objs))
    # the range is the frames' own (a min of 0 was reported for frames that all had objects)
    assert min(objs) > 0
    assert (summary["objects_per_image"]["min"], summary["objects_per_image"]["max"]) == (min(objs), max(objs))
    total = sum(f.class_pixels for f in frames)
    assert summary["unlabelled_share"] == pytest.approx(total[0] / total.sum())
    assert summary["support"]["frames"] == 7 and summary["support"]["relations"] == 3


def test_total_variation_hand_computed():
    assert total_variation([1, 0], [0, 1]) == 1.0
    assert total_variation([0.2, 0.3, 0.5], [0.2, 0.3, 0.5]) == 0.0
    assert total_variation([0.6, 0.4, 0.0], [0.3, 0.3, 0.4]) == pytest.approx(0.4)
    a, b = DatasetStatistics(("x", "y")), DatasetStatistics(("x", "y"))
    a.update(frame_statistics(np.array([[0, 1, 1, 2]], np.uint16), num_classes=2))  # labelled: 2/3 x, 1/3 y
    b.update(frame_statistics(np.array([[2, 2, 1, 0]], np.uint16), num_classes=2))  # 1/3 x, 2/3 y
    assert class_distribution(a).tolist() == pytest.approx([2 / 3, 1 / 3])
    cmp = comparison(a, b)
    assert cmp["total_variation"] == pytest.approx(1 / 3)
    assert cmp["unlabelled_share"] == pytest.approx(0.25) and cmp["reference_unlabelled_share"] == pytest.approx(0.25)


def _png(a: np.ndarray) -> bytes:
    return cv2.imencode(".png", a)[1].tobytes()


def test_label_maps_from_folder_and_tgz_agree(tmp_path):
    maps = [np.array([[0, 1], [13, 13]], np.uint8), np.array([[5, 5], [5, 0]], np.uint8)]
    folder = tmp_path / "maps"
    folder.mkdir()
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        for k, m in enumerate(maps):
            (folder / f"m{k}.png").write_bytes(_png(m))
            info = tarfile.TarInfo(f"test/m{k}.png")
            data = _png(m)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    (tmp_path / "maps.tgz").write_bytes(buf.getvalue())
    a = label_map_statistics(folder)
    b = label_map_statistics(tmp_path / "maps.tgz")
    assert a.compute() == b.compute()
    assert a.class_pixels[[0, 1, 5, 13]].tolist() == [2, 1, 3, 2] and a.frames == 2


def test_label_maps_bad_input_names_the_file(tmp_path):
    from nyud.errors import InputFormatError

    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(InputFormatError, match="bad.png"):
        label_map_statistics(tmp_path)
    (tmp_path / "bad.png").write_bytes(_png(np.array([[14]], np.uint8)))
    with pytest.raises(InputFormatError, match="beyond the class set"):
        label_map_statistics(tmp_path)
    assert main(["stats", "x@1.0.0", "--store", str(tmp_path / "none")]) == 2


def test_annotation_maps_to_class_set():
    frame = make_frame(0)
    ann = make_annotation(frame)  # names wall, floor, table, cup
    s = annotation_stats(ann, "nyu13", depth=frame.depth)
    from nyud.annotations.vocab import class_names

    c13 = class_names("nyu13")
    for name, label, target in (("wall", 1, "wall"), ("floor", 2, "floor"), ("table", 3, "table"),
                                ("cup", 4, "objects")):
        assert s.class_pixels[c13.index(target) + 1] == (ann.labels == label).sum(), name
    assert s.objects == 4 and s.scene_type == "bedroom" and s.max_chain == 2


def test_cli_on_a_store_version_with_compare(tmp_path, capsys):
    store = DatasetStore(tmp_path / "store")
    with store.create("toy", "1.0.0", names=("wall", "floor", "table", "cup"), camera=None) as w:
        fill_version(w, n=4)
    maps = tmp_path / "maps"
    maps.mkdir()
    (maps / "a.png").write_bytes(_png(np.full((4, 4), 12, np.uint8)))  # all wall
    out = tmp_path / "out"
    code = main(["stats", "toy@1.0.0", "--store", str(tmp_path / "store"), "--split", "test", "--compare",
                 str(maps), "-o", str(out)])
    assert code == 0
    text = capsys.readouterr().out
    assert "total-variation distance" in text and "labelled objects per image: mean 4.0" in text
    data = json.loads((out / "stats.json").read_text())
    assert data["statistics"]["frames"] == 2 and data["dataset"] == "toy@1.0.0"
    share = dict(zip(data["compare"]["class_names"], data["statistics"]["class_share"]))
    assert data["compare"]["total_variation"] == pytest.approx(1 - share["wall"])
    assert (out / "class-share.png").stat().st_size > 1000 and (out / "depth-histogram.png").is_file()
    # two workers on dask give the same statistics
    out2 = tmp_path / "out2"
    assert main(["stats", "toy@1.0.0", "--store", str(tmp_path / "store"), "--workers", "2", "-o", str(out2)]) == 0
    one = json.loads((out2 / "stats.json").read_text())["statistics"]
    assert main(["stats", "toy@1.0.0", "--store", str(tmp_path / "store"), "-o", str(out)]) == 0
    assert json.loads((out / "stats.json").read_text())["statistics"] == one
