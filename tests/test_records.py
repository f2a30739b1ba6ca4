"""Invariants of the core records and the NYU camera constants."""

from __future__ import annotations

import numpy as np
import pytest

from nyud.camera import CameraParams
from nyud.errors import ValidationError
from nyud.records import AccelSample, Annotation, Frame, RegionKey, SupportRelation, SupportType
from nyud.regions import region_keys, region_map


def _frame(**kw):
    base = dict(rgb=np.zeros((4, 5, 3), np.uint8), depth=np.full((4, 5), 2.0, np.float32))
    base.update(kw)
    return Frame(**base)


def test_frame_accepts_nan_holes():
    depth = np.full((4, 5), 2.0, np.float32)
    depth[0, 0] = np.nan
    frame = _frame(depth=depth)
    assert frame.valid_depth.sum() == 19
    assert (frame.height, frame.width) == (4, 5)


@pytest.mark.parametrize("kw, field", [
    (dict(rgb=np.zeros((4, 5), np.uint8)), "rgb"),
    (dict(rgb=np.zeros((4, 5, 3), np.float32)), "rgb"),
    (dict(depth=np.zeros((4, 6), np.float32)), "depth"),
    (dict(depth=np.full((4, 5), 2.0)), "depth"),
    (dict(depth=np.zeros((4, 5), np.float32)), "depth"),
    (dict(depth=np.full((4, 5), np.inf, np.float32)), "depth"),
    (dict(raw_depth=np.full((4, 5), 4000, np.uint16)), "raw_depth"),
])
def test_frame_rejects_bad_fields(kw, field):
    with pytest.raises(ValidationError) as info:
        _frame(**kw)
    assert info.value.field == field


def test_accel_conversion_and_range():
    sample = AccelSample(0, -819, 0, tilt_angle=10)
    np.testing.assert_allclose(sample.acceleration, [0, -9.80665, 0])
    assert sample.tilt_degrees == 5.0
    with pytest.raises(ValidationError):
        AccelSample(40000, 0, 0)


def test_annotation_invariants():
    labels = np.array([[0, 1], [2, 2]], np.uint16)
    instances = np.array([[0, 1], [1, 2]], np.uint16)
    ann = Annotation(labels, instances, ("wall", "cup"))
    assert ann.region_keys() == [RegionKey(1, 1), RegionKey(2, 1), RegionKey(2, 2)]
    with pytest.raises(ValidationError, match="vocabulary"):
        Annotation(labels, instances, ("wall",))
    with pytest.raises(ValidationError, match="instance 0"):
        Annotation(labels, np.ones((2, 2), np.uint16), ("wall", "cup"))
    with pytest.raises(ValidationError):
        Annotation(labels.astype(np.int32), instances, ("wall", "cup"))


def test_support_relation_rules():
    rel = SupportRelation((2, 1), (1, 1), 1)
    assert rel.type is SupportType.FROM_BELOW and isinstance(rel.supported, RegionKey)
    assert SupportRelation((2, 1), None, SupportType.FROM_BEHIND).supporter is None
    with pytest.raises(ValidationError, match="itself"):
        SupportRelation((2, 1), (2, 1), 1)
    with pytest.raises(ValidationError, match="type"):
        SupportRelation((2, 1), (1, 1), 3)


def test_region_map_nyu_order_and_min_pixels():
    labels = np.array([[3, 3, 1], [1, 0, 3]], np.uint16)
    instances = np.array([[2, 2, 1], [1, 0, 1]], np.uint16)
    regions, keys = region_map(labels, instances)
    assert keys == [(1, 1), (3, 1), (3, 2)]
    np.testing.assert_array_equal(regions, [[3, 3, 1], [1, 0, 2]])
    regions, keys = region_map(labels, instances, min_pixels=2)
    assert keys == [(1, 1), (3, 2)]
    np.testing.assert_array_equal(regions, [[2, 2, 1], [1, 0, 0]])
    assert region_keys(labels, instances, min_pixels=2) == keys


def test_nyu_camera_constants_and_quirks():
    cam = CameraParams.nyu_v2()
    expected = [[-0.99997799, 0.00503599, 0.00431966],
                [-0.00505184, -0.99998052, -0.00366624],
                [-0.00430112, 0.00368798, -0.99998395]]
    np.testing.assert_allclose(cam.rotation, expected, atol=1e-8)
    assert np.linalg.det(cam.rotation) == pytest.approx(-1, abs=1e-6)
    np.testing.assert_allclose(cam.translation, [2.5031875059141302e-02, -2.9342312935846411e-04,
                                                 6.6238747008330102e-04])
    metres = cam.raw_to_metres(np.array([839, 2047, 1060, 1100], np.uint16))
    assert metres[0] == pytest.approx(351.3 / (1092.5 - 839), rel=1e-6)
    assert np.isnan(metres[1]) and metres[2] == 10.0 and np.isnan(metres[3])


def test_camera_round_trip(tmp_path):
    cam = CameraParams.nyu_v2()
    cam.save(tmp_path / "cam.json")
    back = CameraParams.load(tmp_path / "cam.json")
    np.testing.assert_array_equal(back.rotation, cam.rotation)
    assert back.rgb == cam.rgb and back.depth == cam.depth
