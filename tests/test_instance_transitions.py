"""Table 6.2's transition features (§6.1.2) on hand-computed tiny images."""

from __future__ import annotations

import numpy as np
import pytest

from nyud.baselines.instance.transitions import (
    PAIR_FEATURES,
    difference_of_gaussians,
    transition_features,
)

COL = {name: i for i, name in enumerate(PAIR_FEATURES)}


def _red(values) -> np.ndarray:
    v = np.asarray(values, np.uint8)
    return np.stack([v, np.zeros_like(v), np.zeros_like(v)], axis=-1)


def _row(values):
    return np.asarray(values)[None, :]


def test_rgb_contrast_by_hand():
    # pixels red 0, 0, 255: pair differences² 0 and 1, their image mean 1/2
    edges, g = transition_features(_row([0, 1, 2]), _red(_row([0, 0, 255])), np.zeros((1, 3)))
    np.testing.assert_array_equal(edges, [[0, 1], [1, 2]])
    rgb = [COL["rgb_s0.5"], COL["rgb_s1"], COL["rgb_s2"]]
    np.testing.assert_allclose(g[0, rgb], 1.0)
    # exp(-1 / (2 s² · 1/2)) for s = 0.5, 1, 2
    np.testing.assert_allclose(g[1, rgb], np.exp([-4.0, -1.0, -0.25]))


def test_superpixel_edge_is_the_mean_over_its_boundary_pairs():
    # 2x2, sites the two columns; only the top-right pixel is red. Pairs: top (Δ²=1), bottom (0),
    # left column (0), right column (1): mean 1/2. The edge has the two horizontal pairs.
    sp = np.array([[0, 1], [0, 1]])
    _, g = transition_features(sp, _red([[0, 255], [0, 0]]), np.array([[0.0, 1.0], [0.5, 0.5]]))
    assert g[0, COL["rgb_s1"]] == pytest.approx((np.exp(-1.0) + 1.0) / 2)
    assert g[0, COL["boundary"]] == pytest.approx((0.5 + 0.5) / 2)


def test_depth_gradient_change_by_hand():
    # two identical rows of range 1,1,1,2,3 (points straight ahead): ∇r along the row by central
    # differences is 0,0,.5,1,1 and 0 across rows. Differences² of the 13 pairs: 0.25 twice per
    # row, so the mean is 1/13.
    r = np.array([1.0, 1.0, 1.0, 2.0, 3.0])
    pts = np.zeros((2, 5, 3))
    pts[..., 1] = r
    sp = np.arange(10).reshape(2, 5)
    edges, g = transition_features(sp, np.zeros((2, 5, 3), np.uint8), np.zeros((2, 5)), pts)
    e = {tuple(x): i for i, x in enumerate(edges.tolist())}
    d1 = [COL["depth_gradient_s0.5"], COL["depth_gradient_s1"], COL["depth_gradient_s2"]]
    np.testing.assert_allclose(g[e[(1, 2)], d1], np.exp(-0.25 / (2 * np.array([0.25, 1.0, 4.0]) / 13)))
    np.testing.assert_allclose(g[e[(0, 1)], d1], 1.0)   # flat part: the gradient does not change
    np.testing.assert_allclose(g[e[(3, 4)], d1], 1.0)   # constant slope: neither
    np.testing.assert_allclose(g[e[(2, 7)], d1], 1.0)   # across the identical rows
    # a constant image: every DoG difference is 0, so every R1 feature is 1
    np.testing.assert_allclose(g[:, [COL["dog0"], COL["dog1"], COL["dog2"]]], 1.0)
    assert np.all(g >= 0)


def test_scene_height_and_missing_depth_by_hand():
    pts = np.zeros((1, 3, 3))
    pts[0, :, 2] = [1.0, 3.0, np.nan]   # heights; the third pixel has no depth
    pts[0, 2, :] = np.nan
    _, g = transition_features(_row([0, 1, 2]), np.zeros((1, 3, 3), np.uint8), np.zeros((1, 3)), pts)
    # top 3, bottom 1, the first pair's mid-height 2
    assert g[0, COL["below_top"]] == pytest.approx(1.0)
    assert g[0, COL["above_bottom"]] == pytest.approx(1.0)
    # the pair with a pixel without depth carries no depth information
    d1 = [COL["depth_gradient_s0.5"], COL["depth_gradient_s1"], COL["depth_gradient_s2"]]
    np.testing.assert_array_equal(g[1, d1 + [COL["below_top"], COL["above_bottom"]]], 0.0)


def test_difference_of_gaussians_against_the_sampled_kernels():
    # D = G_σ1 * I − G_σ2 * I with the normalised Gaussian sampled at the integers up to
    # round(3σ), evaluated pixel by pixel on a one-row image (reflecting borders: along the
    # column the blur is the identity)
    rng = np.random.default_rng(3)
    img = rng.random((1, 40))
    got = difference_of_gaussians(img, (1.0, 1.6))[0][0]

    def blur(x, s):
        rad = int(3.0 * s + 0.5)
        k = np.exp(-np.arange(-rad, rad + 1) ** 2 / (2 * s * s))
        k /= k.sum()
        pad = np.pad(x, rad, mode="symmetric")
        return np.array([pad[i:i + 2 * rad + 1] @ k for i in range(x.size)])

    np.testing.assert_allclose(got, blur(img[0], 1.0) - blur(img[0], 1.6), atol=1e-12)
    # at a step edge the pair across it is the most different in every DoG scale
    step = np.zeros((8, 16), np.uint8)
    step[:, 8:] = 255
    rgb = np.repeat(step[..., None], 3, axis=2)
    sp = np.arange(step.size).reshape(step.shape)
    edges, g = transition_features(sp, rgb, np.zeros(step.shape), pixel_scale=1.0)
    across = np.flatnonzero((edges[:, 0] == 4 * 16 + 7) & (edges[:, 1] == 4 * 16 + 8))[0]
    for j in range(3):
        assert g[across, COL[f"dog{j}"]] == pytest.approx(g[:, COL[f"dog{j}"]].min())
        assert g[across, COL[f"dog{j}"]] < 0.5
