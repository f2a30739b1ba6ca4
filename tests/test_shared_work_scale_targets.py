"""Shared rooms used by chapters 5 and 6: work_scale resizing and ground-truth region classes."""

from __future__ import annotations

import numpy as np

from nyud.baselines.geometry.work_scale import resize_nearest, scaled_sample, scaled_size
from nyud.baselines.interface import Sample
from nyud.baselines.learning.region_targets import majority_classes, region_classes
from nyud.baselines.toyscenes import VOCABULARY, random_scene, render


def test_majority_classes_by_hand():
    regions = np.array([[1, 1, 1, 2], [2, 2, 0, 3]])
    classes = np.array([[4, 4, 0, 5], [6, 5, 9, 0]])   # region 2: 5, 6, 5 -> 5; region 3: only 0 -> none
    np.testing.assert_array_equal(majority_classes(regions, classes, 9), [0, 4, 5, 0])
    # a tie goes to the smaller class; class 0 never votes
    np.testing.assert_array_equal(majority_classes(np.array([1, 1, 1]), np.array([3, 2, 0]), 3), [0, 2])


def test_region_classes_maps_names_to_inst20():
    frame, ann, _ = render(random_scene(np.random.default_rng(1)), width=64, height=48, names=VOCABULARY)
    regions, cls = region_classes(ann.labels, ann.instances, ann.names)
    assert regions.shape == (48, 64) and cls.shape == (int(regions.max()) + 1,) and cls[0] == 0
    assert np.all((cls >= 0) & (cls <= 20))


def test_scaled_sample_keeps_rays_and_labels():
    frame, ann, intr = render(random_scene(np.random.default_rng(2)), width=160, height=120, names=VOCABULARY)
    small, si = scaled_sample(Sample(frame, ann), intr, 0.5)
    assert small.frame.rgb.shape == (60, 80, 3) and scaled_size((120, 160), 0.5) == (60, 80)
    # the centre of small pixel (u', v') is the full-resolution point (2u' + 0.5, 2v' + 0.5): same ray
    u, v = 13, 7
    ray_small = ((u - si.cx) / si.fx, (v - si.cy) / si.fy)
    ray_full = ((2 * u + 0.5 - intr.cx) / intr.fx, (2 * v + 0.5 - intr.cy) / intr.fy)
    np.testing.assert_allclose(ray_small, ray_full, atol=1e-12)
    # labels are resized nearest: no label is invented
    assert set(np.unique(small.annotation.labels)) <= set(np.unique(ann.labels))
    assert scaled_sample(Sample(frame, ann), intr, 1.0)[0].frame is frame
    back = resize_nearest(small.annotation.labels, (120, 160))
    assert back.shape == (120, 160) and back.dtype == small.annotation.labels.dtype
