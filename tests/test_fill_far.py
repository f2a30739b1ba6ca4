"""The default cross-bf fill far from any measurement: bilinear, NaN-aware upsampling of the coarse estimate."""

from __future__ import annotations

import numpy as np

from nyud.capture.fill_cross_bf import _upsample_linear, refined_fill


def test_upsample_linear_ignores_nan_and_interpolates_between_values():
    coarse = np.array([[1.0, np.nan], [3.0, 5.0]], np.float32)
    up = _upsample_linear(coarse, (4, 4))  # cv2 size: (width, height)
    # cv2 bilinear 2 -> 4 samples at (i + 0.5) / 2 - 0.5 = -0.25, 0.25, 0.75, 1.25 (clamped):
    # row weights (1, 0), (0.75, 0.25), (0.25, 0.75), (0, 1); the NaN corner's weight is renormalised away
    assert up[0, 0] == np.float32(1.0)
    assert np.isclose(up[3, 3], 5.0) and np.isclose(up[3, 0], 3.0)
    # pixel (1, 1): weights 0.75*0.75 on 1, 0.25*0.75 on the NaN, 0.75*0.25 on 3, 0.25*0.25 on 5
    expected = (0.5625 * 1 + 0.1875 * 3 + 0.0625 * 5) / (1 - 0.1875)
    assert np.isclose(up[1, 1], expected, atol=1e-5)
    # (0, 3) only sees the NaN corner: stays NaN (not 0)
    assert np.isnan(up[0, 3])


def test_upsample_linear_keeps_a_constant():
    rng = np.random.default_rng(3)
    coarse = np.full((6, 9), 2.5, np.float32)
    coarse[rng.random(coarse.shape) < 0.3] = np.nan
    up = _upsample_linear(coarse, (36, 24))
    assert np.allclose(up[np.isfinite(up)], 2.5, atol=1e-5)


def _band_fill(smooth_distance):
    h, w = 128, 256
    truth = np.tile(2.0 + np.arange(w, dtype=np.float32) / w * 2.0, (h, 1)).astype(np.float32)
    missing = np.zeros((h, w), bool)
    missing[:, 60:196] = True  # a 136 px band: its centre is 68 px from any measurement
    guide = np.full((3, h, w), 0.5, np.float32)
    filled, unfilled = refined_fill(np.where(missing, 0, truth).astype(np.float32), guide, missing,
                                    smooth_distance=smooth_distance)
    return filled, unfilled, truth, missing


def test_far_pixels_get_no_blocky_steps():
    smooth, unfilled, truth, missing = _band_fill(8.0)
    blocky, _, _, _ = _band_fill(None)
    assert not unfilled.any()
    # measured pixels untouched, filled values within the measured range (a weighted mean of it)
    assert np.array_equal(smooth[~missing], truth[~missing])
    assert truth[~missing].min() - 1e-4 <= smooth[missing].min()
    assert smooth[missing].max() <= truth[~missing].max() + 1e-4
    # nearest upsampling of the coarse scales leaves steps (large second differences) in the
    # band's interior (> 10 px from the data); bilinear upsampling there removes most of them
    inner = slice(70, 186)
    curv_smooth = np.abs(np.diff(smooth[:, inner], 2, axis=1)).max()
    curv_blocky = np.abs(np.diff(blocky[:, inner], 2, axis=1)).max()
    assert curv_smooth < 0.5 * curv_blocky
    # near the data (within 8 px) both give the same result
    near = np.zeros_like(missing)
    near[:, 60:68] = near[:, 188:196] = True
    assert np.allclose(smooth[near], blocky[near], atol=0.05)
