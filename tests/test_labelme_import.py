"""LabelMe import on the real samples (MIT LabelMe XML, labelme JSON of every version)."""

from __future__ import annotations

import base64
import json
import shutil

import cv2
import numpy as np
import pytest
from PIL import Image, ImageDraw

from nyud.annotations import vocab
from nyud.annotations.importer import import_labelme
from nyud.annotations.labelme import Shape, composite, parse_file, shape_mask


@pytest.fixture(scope="module")
def wk(anchors):
    return anchors / "labelme" / "wkentaro-labelme"


@pytest.fixture(scope="module")
def voc_names(wk):
    lines = (wk / "instance_segmentation/data_dataset_voc/class_names.txt").read_text().split()
    return lines[1:]  # drop _background_


def _ring(mask: np.ndarray) -> np.ndarray:
    # pixels within one pixel (8-neighbourhood) of a change of value
    kernel = np.ones((3, 3), np.uint8)
    m = mask.astype(np.uint8)
    return cv2.dilate(m, kernel) != cv2.erode(m, kernel)


def test_matches_labelme2voc_reference_up_to_a_boundary_rim(wk, voc_names):
    anns, report = import_labelme(wk / "instance_segmentation/data_annotated", vocabulary=voc_names)
    assert not report.problems
    a = anns["data_annotated/2011_000003"]
    ref_class = np.array(Image.open(wk / "instance_segmentation/data_dataset_voc/SegmentationClass/2011_000003.png"))
    ref_obj = np.array(Image.open(wk / "instance_segmentation/data_dataset_voc/SegmentationObject/2011_000003.png"))
    ref = np.where(ref_class == 255, 0, ref_class).astype(int)  # __ignore__ is unlabelled for us
    differ = ref != a.labels
    # every differing pixel is on a region boundary of the reference, and they are few
    boundary = np.zeros_like(differ)
    for value in np.unique(ref_class):
        boundary |= _ring(ref_class == value)
    assert not (differ & ~boundary).any()
    assert differ.sum() / (ref > 0).sum() < 0.01  # measured: 188 of 33753 = 0.56 %
    # same instances: reference object ids <-> our (label, instance), one to one off the rim
    ours = a.labels.astype(int) * 1000 + a.instances
    agree = ~boundary & (ref_obj > 0) & (ref_obj != 255)
    pairs = set(zip(ref_obj[agree].tolist(), ours[agree].tolist()))
    assert len(pairs) == len({p for p, _ in pairs}) == len({q for _, q in pairs}) == 3
    person, bottle = voc_names.index("person") + 1, voc_names.index("bottle") + 1
    # the two polygons with group_id 0 are one person instance, the null-group one another
    assert sorted(a.region_keys()) == [(bottle, 1), (person, 1), (person, 2)]


def test_opencv_raster_covers_pil_plus_a_thin_rim(wk):
    doc = json.loads((wk / "instance_segmentation/data_annotated/2011_000003.json").read_text())
    h, w = doc["imageHeight"], doc["imageWidth"]
    for k, raw in enumerate(doc["shapes"]):
        points = np.array(raw["points"])
        pil = Image.new("L", (w, h), 0)
        ImageDraw.Draw(pil).polygon([tuple(p) for p in points], outline=1, fill=1)
        pil = np.array(pil) > 0
        ours = shape_mask(Shape("x", "polygon", points, f"shape {k}"), h, w)
        assert not (pil & ~ours).any()  # everything PIL fills, we fill
        extra = ours & ~pil
        assert not (extra & ~_ring(pil)).any()  # the rest hugs PIL's boundary
        assert extra.sum() <= 0.01 * pil.sum()  # measured 0 to 0.7 %


def test_legacy_versions_and_embedded_image(wk, tmp_path, voc_names):
    # 2018 file: no version, no size, no group_id; instances in the label ("person-2")
    folder = tmp_path / "scene_0001"
    folder.mkdir()
    shutil.copy(wk / "legacy_4f2e6524_2018/2011_000003.json", folder / "f1.json")
    shutil.copy(wk / "instance_segmentation/data_annotated/2011_000003.jpg", folder / "2011_000003.jpg")
    shutil.copy(wk / "legacy_3936c550_v3.22.0/2011_000003.json", folder / "f2.json")
    # v4 file with the image embedded as base64 and no imagePath on disk
    doc = json.loads((wk / "instance_segmentation/data_annotated/2011_000025.json").read_text())
    doc["imageData"] = base64.b64encode(
        (wk / "instance_segmentation/data_annotated/2011_000025.jpg").read_bytes()).decode()
    doc["imagePath"] = "elsewhere/missing.jpg"
    (folder / "f3.json").write_text(json.dumps(doc))
    anns, report = import_labelme(tmp_path, vocabulary=voc_names)
    assert not report.problems, report.problems
    person = voc_names.index("person") + 1
    legacy = anns["scene_0001/f1"]
    assert legacy.shape == (338, 500)
    # person-1 and person-2 (two polygons) -> instances 1 and 2
    assert {k for k in legacy.region_keys() if k.label == person} == {(person, 1), (person, 2)}
    v3 = anns["scene_0001/f2"]
    assert sorted(v3.region_keys()) == sorted(anns["scene_0001/f2"].region_keys())
    assert anns["scene_0001/f3"].shape == (375, 500)
    bus = voc_names.index("bus") + 1
    # two bus polygons without group_id are two instances (labelme's own rule)
    assert {k for k in anns["scene_0001/f3"].region_keys() if k.label == bus} == {(bus, 1), (bus, 2)}


def test_all_shape_types_of_labelme_5(wk):
    parsed = parse_file(wk / "primitives/primitives.json")
    assert not parsed.problems
    assert [s.kind for s in parsed.shapes] == ["rectangle", "circle", "rectangle", "polygon",
                                              "line", "point", "linestrip", "mask"]
    h, w = parsed.height, parsed.width
    masks = {k: shape_mask(s, h, w) for k, s in enumerate(parsed.shapes)}
    assert masks[0].sum() == 101 * 101  # corners (32,35)-(132,135) inclusive
    ys, xs = np.nonzero(masks[0])
    assert (xs.min(), xs.max(), ys.min(), ys.max()) == (32, 132, 35, 135)
    radius = np.hypot(225 - 195, 125 - 84)
    assert abs(masks[1].sum() - np.pi * radius**2) / (np.pi * radius**2) < 0.03
    assert masks[1][84, 195] and not masks[1][84, 195 + 53]
    assert masks[5].sum() == pytest.approx(np.pi * 25, rel=0.25)  # point: disc of radius 5
    length = np.hypot(188 - 160, 224 - 178)
    # 10 px wide line; OpenCV draws round caps (PIL, in labelme, flat ones): + pi * 5^2
    assert masks[4].sum() == pytest.approx(length * 10 + np.pi * 25, rel=0.15)
    raw_mask = parsed.shapes[7].mask
    assert masks[7].sum() == raw_mask.sum() > 0
    ys, xs = np.nonzero(masks[7])
    assert xs.min() >= 417 and ys.min() >= 305
    names = ["rectangle", "circle", "polygon", "line", "point", "line strip", "octagon"]
    anns, report = import_labelme(wk / "primitives", vocabulary=names)
    keys = anns["primitives/primitives"].region_keys()
    assert {k.label for k in keys} == set(range(1, 8))
    assert (1, 1) in keys and (1, 2) in keys  # the two rectangles are two instances


def test_mit_labelme_xml_polygons_masks_deleted_and_parts(anchors):
    csail = anchors / "labelme" / "csail-labelme-tool"
    anns, report = import_labelme(csail / "Annotations")
    a = anns["example_folder/img1"]
    assert a.shape == (1920, 2560)
    window = vocab.names_to_ids["window"]
    mask = (a.labels == window)
    ys, xs = np.nonzero(mask)
    assert (xs.min(), xs.max(), ys.min(), ys.max()) == (1078, 1126, 854, 940)
    # the <segm> object comes from Masks/example_folder/img1_mask_1.png (alpha channel)
    rgba = cv2.imread(str(csail / "Masks/example_folder/img1_mask_1.png"), cv2.IMREAD_UNCHANGED)
    segm = (a.labels > 0) & ~mask
    assert segm.sum() == (rgba[..., 3] > 0).sum()
    assert report.renamed["license plate"][1] == "reduced"  # WordNet-style head-noun reduction
    # 2014 file with parts, odd names and a 2-point polygon
    anns, report = import_labelme(csail / "legacy_d45ea03_parts")
    errors = [p for p in report.problems if p.severity == "error"]
    assert len(errors) == 1 and errors[0].object == 'object 9 "sdsdasd"'
    assert "at least 3 points, got 2" in errors[0].message
    assert "bbbdfsfsd" in report.unknown_names
    assert anns["legacy_d45ea03_parts/img1"].region_keys() == [(window, 1)]
    # shuffler webtool files: deleted objects are skipped
    anns, report = import_labelme(anchors / "labelme" / "shuffler-testdata" / "w55-e04-images1")
    assert [f.deleted for f in report.files] == [0, 2, 1]
    car = vocab.names_to_ids["car"]
    assert all(a.region_keys() == [(car, 1)] for a in anns.values())
    assert all(a.shape == (64, 64) for a in anns.values())


def test_overlap_rules():
    big = Shape("a", "polygon", np.array([[0, 0], [19, 0], [19, 19], [0, 19]], float), "big")
    small = Shape("b", "polygon", np.array([[5, 5], [9, 5], [9, 9], [5, 9]], float), "small")
    masks = [shape_mask(small, 20, 20), shape_mask(big, 20, 20)]
    keys = [(2, 1), (1, 1)]
    labels, _ = composite(masks, keys, 20, 20, "later")
    assert (labels == 1).all()  # the big one was drawn later and hides the small one
    labels, inst = composite(masks, keys, 20, 20, "smaller")
    assert (labels[5:10, 5:10] == 2).all() and (labels == 2).sum() == 25
    assert (inst[labels > 0] == 1).all()
    labels, _ = composite(masks[::-1], keys[::-1], 20, 20, "later")
    assert (labels == 2).sum() == 25
    labels, _ = composite([], [], 4, 5)
    assert labels.shape == (4, 5) and not labels.any()
