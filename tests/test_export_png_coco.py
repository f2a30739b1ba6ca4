"""PNG and COCO exports: values, layout, pycocotools reading the JSON back."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO

from nyud.errors import DatasetError
from nyud.export import export, metres_to_mm, mm_to_metres, png
from tests.test_export_fixtures import NAMES, make_dataset


def test_metres_to_mm_hand_computed():
    d = np.array([[1.0, 0.0015, np.nan], [65.6, 2.3456, 0.0004]], np.float32)
    np.testing.assert_array_equal(metres_to_mm(d), [[1000, 2, 0], [65535, 2346, 1]])
    back = mm_to_metres(np.array([[1000, 0]], np.uint16))
    assert back[0, 0] == 1.0 and np.isnan(back[0, 1])


def test_png_export_values(tmp_path, anchors):
    _, ds = make_dataset(tmp_path / "store")
    report = export(ds, "png", tmp_path / "png")
    assert report.frames == 6
    fid = ds.split("test")[0]
    frame, ann = ds.read_frame(fid), ds.read_annotation(fid)
    folder = png.frame_folder(tmp_path / "png", fid)
    np.testing.assert_array_equal(png.read_png(folder / "rgb.png"), frame.rgb)
    depth = png.read_png(folder / "depth.png")
    assert depth.dtype == np.uint16
    np.testing.assert_array_equal(depth, metres_to_mm(frame.filled_depth))
    raw = png.read_png(folder / "raw_depth.png")
    assert np.array_equal(raw == 0, np.isnan(frame.depth))
    assert np.abs(raw[raw > 0] / 1000.0 - frame.depth[raw > 0]).max() <= 0.0005 + 1e-6
    labels = png.read_png(folder / "labels.png")
    assert labels.dtype == np.uint16
    np.testing.assert_array_equal(labels, ann.labels)
    np.testing.assert_array_equal(png.read_png(folder / "instances.png"), ann.instances)
    assert (tmp_path / "png" / "names.txt").read_text().splitlines() == list(NAMES)
    test_ids = (tmp_path / "png" / "splits" / "default" / "test.txt").read_text().split()
    assert test_ids == ds.split("test")
    assert json.loads((folder / "frame.json").read_text())["scene_id"] == frame.scene_id
    # same convention as the real Gupta-format NYU frame: 16-bit millimetres, 0 = hole
    real = png.read_png(anchors / "nyu" / "rcnn-depth-demo-data" / "rawdepth.png")
    assert real.dtype == np.uint16 and real.min() == 0 and 1000 < np.median(real[real > 0]) < 10000


def test_coco_export_loads_in_pycocotools(tmp_path):
    _, ds = make_dataset(tmp_path / "store")
    report = export(ds, "coco", tmp_path / "coco")
    assert report.frames == 6
    coco = COCO(str(tmp_path / "coco" / "annotations" / "instances_all.json"))
    assert sorted(coco.getCatIds()) == list(range(1, len(NAMES) + 1))
    assert coco.loadCats(5)[0]["name"] == "chair"
    assert len(coco.getImgIds()) == 6
    for img in coco.loadImgs(coco.getImgIds()):
        ann = ds.read_annotation(img["frame_id"])
        anns = coco.loadAnns(coco.getAnnIds(imgIds=[img["id"]]))
        assert len(anns) == len(ann.region_keys())  # wall, floor, table, cup, chair 1 + 2
        for a in anns:
            mask = coco.annToMask(a).astype(bool)
            want = (ann.labels == a["category_id"]) & (ann.instances == a["instance"])
            np.testing.assert_array_equal(mask, want)
            assert a["area"] == int(want.sum()) == int(mask_utils.area(coco.annToRLE(a)))
            np.testing.assert_allclose(a["bbox"], mask_utils.toBbox(coco.annToRLE(a)))
        assert (tmp_path / "coco" / "images" / img["file_name"]).is_file()
    test = COCO(str(tmp_path / "coco" / "annotations" / "instances_test.json"))
    assert {im["frame_id"] for im in test.loadImgs(test.getImgIds())} == set(ds.split("test"))
    ids = [a["id"] for a in coco.dataset["annotations"]]
    assert len(set(ids)) == len(ids)


def test_coco_supercategories_from_nyu_structure_classes():
    from nyud.export.coco import categories

    cats = categories(("floor", "wall", "chair", "cup", "zzz-not-a-name"))
    assert [c["supercategory"] for c in cats] == ["ground", "structure", "furniture", "prop", "other"]


def test_unknown_format(tmp_path):
    _, ds = make_dataset(tmp_path / "store", n=2, unannotated=0)
    with pytest.raises(DatasetError, match="unknown export format"):
        export(ds, "tiff", tmp_path / "x")


def test_coco_eval_of_the_ground_truth_against_itself_is_perfect(tmp_path):
    from pycocotools.cocoeval import COCOeval

    _, ds = make_dataset(tmp_path / "store")
    export(ds, "coco", tmp_path / "coco", images=False)
    gt = COCO(str(tmp_path / "coco" / "annotations" / "instances_all.json"))
    results = [{"image_id": a["image_id"], "category_id": a["category_id"],
                "segmentation": a["segmentation"], "score": 1.0} for a in gt.dataset["annotations"]]
    evaluation = COCOeval(gt, gt.loadRes(results), "segm")
    evaluation.evaluate()
    evaluation.accumulate()
    evaluation.summarize()
    assert evaluation.stats[0] == pytest.approx(1.0)  # AP@[.5:.95] of perfect masks
    assert not (tmp_path / "coco" / "images").exists()


def test_output_that_is_a_file_is_refused(tmp_path):
    from nyud.errors import UserError

    _, ds = make_dataset(tmp_path / "store", n=2, unannotated=0)
    target = tmp_path / "afile"
    target.write_text("keep me")
    for fmt in ("nyu-mat", "png", "coco"):
        with pytest.raises(UserError, match="not an existing file"):
            export(ds, fmt, target)
    assert target.read_text() == "keep me"
