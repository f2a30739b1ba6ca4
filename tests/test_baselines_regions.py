"""The shared Table 7.2 region features (baselines/features/regions.py) on a rendered toy room."""

from __future__ import annotations

import numpy as np
import pytest

from nyud.baselines.features.regions import (
    N_STRUCTURE,
    sift_bag,
    structure_class_features,
    structure_features,
)
from nyud.baselines.features.sift import SiftCodebook, region_descriptors
from nyud.baselines.geometry.scene import analyse_frame
from nyud.baselines.support.labels import region_truth
from nyud.baselines.toyscenes import default_boxes, render


def test_structure_features_of_the_toy_room_by_hand():
    frame, ann, intr = render(default_boxes(), width=160, height=120, pitch_deg=10)
    truth = region_truth(ann)
    scene = analyse_frame(frame, intr)
    x = structure_features(frame.rgb, truth.regions, scene)
    assert x.shape == (truth.n_regions, N_STRUCTURE)
    ids = {ann.names[k.label - 1] + str(k.instance): r for r, k in enumerate(truth.keys)}
    cup = ids["cup1"]
    idx = np.flatnonzero(truth.regions.ravel() == cup + 1)
    colours = frame.rgb.reshape(-1, 3)[idx].astype(float)
    # C1/C2 computed here directly from the pixels: 10 bins of width 26 per channel, mean / 255
    expected_hist = np.concatenate([np.bincount(np.minimum(colours[:, c].astype(int) // 26, 9), minlength=10)
                                    for c in range(3)]) / len(idx)
    np.testing.assert_allclose(x[cup, :30], expected_hist, atol=1e-6)
    np.testing.assert_allclose(x[cup, 30:33], colours.mean(axis=0) / 255, atol=1e-5)
    # A2: the 2D box relative to the image; N3: the cup stands 0.75 m up, 0.12 m tall
    rows, cols = np.divmod(idx, 160)
    assert x[cup, 36] == pytest.approx((rows.max() - rows.min() + 1) / 120)
    assert x[cup, 37] == pytest.approx((cols.max() - cols.min() + 1) / 160)
    assert x[cup, 126] == pytest.approx(0.75, abs=0.04) and x[cup, 127] == pytest.approx(0.87, abs=0.04)

    owner, desc = region_descriptors(frame.rgb, truth.regions, step=8, size=16)
    book = SiftCodebook.learn(desc, atoms=8, seed=0)
    bag = sift_bag(book, owner, desc, truth.n_regions)
    full = structure_class_features(x, bag)
    assert full.shape == (truth.n_regions, N_STRUCTURE + 8)
    np.testing.assert_array_equal(full[:, N_STRUCTURE:], bag)


def test_whole_image_structure_features_equal_the_per_region_definition():
    """structure_features (per-pixel blocks over the whole image at once) equals stacking the
    per-region definition region_structure_features, including a region without depth (NaN
    depth entries) and an id with no pixels."""
    from nyud.baselines.features.regions import region_structure_features, room_normal_bins

    frame, ann, intr = render(default_boxes(), width=160, height=120, pitch_deg=10)
    truth = region_truth(ann)
    regions = truth.regions.copy()
    n = int(regions.max())
    regions[regions == 2] = n + 2                  # id 2 is left without pixels
    depth = frame.depth.copy()
    depth[regions == 3] = np.nan                   # region 3 has no depth
    frame = type(frame)(**{**vars(frame), "depth": depth})
    scene = analyse_frame(frame, intr)
    geos, index = scene.regions(regions)
    assert geos[1].n_pixels == 0 and not geos[2].has_depth
    fast = structure_features(frame.rgb, regions, scene, geometry=(geos, index))
    bins = room_normal_bins(scene)
    with np.errstate(invalid="ignore", divide="ignore"), pytest.warns(RuntimeWarning):
        slow = np.stack([region_structure_features(frame.rgb.reshape(-1, 3), idx, g, scene, regions.shape, bins)
                         for idx, g in zip(index, geos)])
    assert fast.shape == slow.shape == (n + 2, N_STRUCTURE)
    np.testing.assert_array_equal(np.isnan(fast), np.isnan(slow))
    np.testing.assert_allclose(np.nan_to_num(fast), np.nan_to_num(slow), atol=1e-5)
    assert np.isnan(fast[2, 38:41]).all() and np.isfinite(fast[2, :38]).all()
