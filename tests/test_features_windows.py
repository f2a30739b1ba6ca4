"""Region windows of thesis section 5.9.3 against hand-computed boxes and pixels."""

from __future__ import annotations

import numpy as np
import pytest

from nyud.baselines.features.windows import Box, cut_window, mask_image, region_box, region_windows


def box_mask(r0, r1, c0, c1, shape=(480, 640)):
    m = np.zeros(shape, bool)
    m[r0:r1 + 1, c0:c1 + 1] = True
    return m


def test_small_region_box_margin_then_grown_to_140():
    # h = 50, w = 100: margin 5 rows / 10 cols per side -> y 95..155, x 190..310 (60 x 120),
    # both under 140: grown about the centres (125, 250) -> y 55..195, x 180..320
    assert region_box(box_mask(100, 149, 200, 299)) == Box(180.0, 55.0, 320.0, 195.0)


def test_large_region_box_keeps_its_margin_and_may_leave_the_image():
    # h = 200, w = 300: y 10 - 20 .. 210 + 20, x 0 - 30 .. 300 + 30 (no growth: both >= 140)
    assert region_box(box_mask(10, 209, 0, 299)) == Box(-30.0, -10.0, 330.0, 230.0)
    # one side under 140 only: h = 100 -> 120 with margin -> grown; w = 200 -> 240 kept
    b = region_box(box_mask(0, 99, 100, 299))
    assert (b.x0, b.x1) == (80.0, 320.0) and (b.y0, b.y1) == (-20.0, 120.0)


def test_tiny_regions_are_skipped():
    assert region_box(box_mask(5, 14, 5, 19)) is None      # 10 x 15: inside 20 x 20
    assert region_box(box_mask(5, 14, 5, 29)) is not None  # 10 x 25: wider than 20
    assert region_box(np.zeros((4, 4), bool)) is None
    assert region_windows(np.zeros((480, 640, 3)), box_mask(5, 14, 5, 19)).shape == (0, 244, 244, 3)


def test_cut_window_samples_the_box_exactly():
    rng = np.random.default_rng(0)
    img = rng.random((8, 8, 3)).astype(np.float32)
    np.testing.assert_allclose(cut_window(img, Box(0, 0, 8, 8), size=8), img, atol=1e-6)
    # 2x upsampling of [2, 6): output pixel 0 sits at x = 2 + 0.25 - 0.5 = 1.75 (pixel centres)
    up = cut_window(img, Box(2, 2, 6, 6), size=8)
    expected = (0.25 * 0.25 * img[1, 1] + 0.25 * 0.75 * img[1, 2] + 0.75 * 0.25 * img[2, 1]
                + 0.75 * 0.75 * img[2, 2])
    np.testing.assert_allclose(up[0, 0], expected, atol=1e-4)
    # outside the image: the fill colour; mirrored windows are mirrored
    out = cut_window(img, Box(-8, 0, 0, 8), size=8, fill=np.array([7.0, 8.0, 9.0]))
    np.testing.assert_allclose(out, np.broadcast_to([7.0, 8.0, 9.0], out.shape))
    np.testing.assert_allclose(cut_window(img, Box(0, 0, 8, 8), size=8, flip=True), img[:, ::-1], atol=1e-6)


def test_maskings():
    rng = np.random.default_rng(1)
    img = (rng.random((60, 80, 3)) * 255).astype(np.float32)
    mask = box_mask(20, 39, 30, 49, shape=(60, 80))
    masked = mask_image(img, mask, "masked", mean=np.array([1.0, 2.0, 3.0]))
    np.testing.assert_array_equal(masked[mask], img[mask])
    np.testing.assert_array_equal(masked[~mask], np.broadcast_to([1.0, 2.0, 3.0], masked[~mask].shape))
    blurred = mask_image(img, mask, "blurred")
    np.testing.assert_allclose(blurred[mask], img[mask], atol=1e-3)  # sharp on the mask
    far = blurred[0:5, 0:5]  # > 28 px from the mask: sigma 7+ -> nearly flat
    assert far.std(axis=(0, 1)).max() < 0.3 * img[0:5, 0:5].std(axis=(0, 1)).max()
    np.testing.assert_array_equal(mask_image(img, mask, "normal"), img)
    with pytest.raises(ValueError):
        mask_image(img, mask, "weird")


def test_training_windows_scales_and_flips():
    img = np.random.default_rng(2).random((200, 300, 3)).astype(np.float32)
    mask = box_mask(50, 149, 100, 219, shape=(200, 300))
    train = region_windows(img, mask, "normal", train=True)
    assert train.shape == (10, 244, 244, 3)  # scales 1, 1.1, 1.3, 1.5, 1.7, each mirrored
    np.testing.assert_allclose(train[1], train[0][:, ::-1])
    test = region_windows(img, mask, "normal")
    np.testing.assert_allclose(test[0], train[0])


def test_cropped_windows_equal_whole_image_masking():
    """region_windows masks and warps only the crop under its largest box: the same windows as
    masking the whole image and cutting from it (fill outside the image: the masked image's
    mean), up to OpenCV's 1/32-px fixed-point bilinear weights."""
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (120, 160, 3)).astype(np.uint8)
    for r0, r1, c0, c1 in [(0, 30, 0, 25), (50, 119, 100, 159), (40, 70, 60, 90)]:
        mask = np.zeros((120, 160), bool)
        mask[r0:r1 + 1, c0:c1 + 1] = rng.random((r1 - r0 + 1, c1 - c0 + 1)) < 0.8
        for masking in ("masked", "normal"):
            whole = mask_image(img, mask, masking)
            fill = whole.reshape(-1, 3).mean(axis=0)
            box = region_box(mask)
            expected = np.stack([cut_window(whole, box.scaled(s), flip=f, fill=fill)
                                 for s in (1.0, 1.1, 1.3, 1.5, 1.7) for f in (False, True)])
            got = region_windows(img, mask, masking, train=True)
            assert got.shape == expected.shape
            assert np.abs(got - expected).max() <= 255 / 32
            assert np.abs(got - expected).mean() < 0.05
