"""Stage 2 (§6.1.2): pixel-to-exemplar and transition features by hand, the CRF's joint feature
against its score, the no-edge reduction, and BCFW training on hand-made chains."""

from __future__ import annotations

import numpy as np
import pytest

from nyud.baselines.instance.assignment import (
    GROUND_BIN,
    PAIR_FEATURES,
    UNARY_FEATURES,
    AssignmentInput,
    AssignmentModel,
    assignment_features,
    transition_features,
)
from nyud.baselines.learning.bcfw import BCFWConfig, fit_bcfw

SP = np.array([[0, 0, 1, 1]])
MASKS = np.array([[[1, 1, 0, 0]], [[0, 0, 1, 1]]], dtype=bool)
RGB = np.array([[[255, 0, 0], [255, 0, 0], [0, 0, 255], [0, 0, 255]]], dtype=np.uint8)


def test_assignment_features_by_hand():
    f = assignment_features(SP, MASKS, RGB)
    col = {name: i for i, name in enumerate(UNARY_FEATURES)}
    np.testing.assert_allclose(f[:, :, col["bias"]], 1.0)
    np.testing.assert_allclose(f[:, :, col["inside"]], [[1, 0], [0, 1]])
    diag = np.hypot(1, 4)
    np.testing.assert_allclose(f[:, :, col["distance_2d"]], [[0, 1.5 / diag], [1.5 / diag, 0]])
    np.testing.assert_allclose(f[0, 1, [col["rgb_r"], col["rgb_g"], col["rgb_b"]]], [1, 0, 1])
    np.testing.assert_allclose(f[0, 0, col["rgb_r"]:col["lab_b"] + 1], 0.0, atol=1e-12)


def test_transition_features_by_hand():
    edges, g = transition_features(SP, RGB, np.array([[0.0, 0.2, 0.6, 0.0]]))
    col = {name: i for i, name in enumerate(PAIR_FEATURES)}
    np.testing.assert_array_equal(edges, [[0, 1]])
    assert g[0, col["boundary"]] == pytest.approx(0.4)
    assert g[0, col["lab_difference"]] > 0.5  # red vs blue
    assert np.all(g >= 0)


def _chain(rng, n=8):
    """A chain of superpixels: the first half inside exemplar 0 (class 1), the rest in 1 (class 2)."""
    y = (np.arange(n) >= n // 2).astype(int)
    f = np.zeros((n, 2, len(UNARY_FEATURES)))
    f[..., 0] = 1.0
    f[np.arange(n), y, 1] = 0.8 + 0.2 * rng.random(n)
    f[np.arange(n), 1 - y, 1] = 0.3 * rng.random(n)
    f[..., 2] = rng.random((n, 2)) * 0.2
    edges = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
    g = np.zeros((n - 1, len(PAIR_FEATURES)))
    g[:, 0], g[:, 1] = 1.0, rng.random(n - 1)
    return AssignmentInput(f, np.array([1, 2]), edges, g), y


def test_joint_feature_gives_the_score():
    rng = np.random.default_rng(0)
    x, _ = _chain(rng)
    model = AssignmentModel(num_classes=2)
    w = rng.normal(size=model.size)
    w[-len(PAIR_FEATURES):] = np.abs(w[-len(PAIR_FEATURES):])  # Potts weights >= 0: no clipping
    for y in (np.zeros(8, int), np.array([0, 1, 0, 1, 1, 1, 0, 0])):
        assert w @ model.joint_feature(x, y) == pytest.approx(model.score(x, w, y))


def test_without_edges_inference_is_the_unary_argmax():
    rng = np.random.default_rng(1)
    x, _ = _chain(rng)
    x = AssignmentInput(x.features, x.exemplar_classes, np.zeros((0, 2), int), np.zeros((0, len(PAIR_FEATURES))))
    model = AssignmentModel(num_classes=2)
    w = rng.normal(size=model.size)
    np.testing.assert_array_equal(model.predict(x, w), model.unary_score(x, w).argmax(axis=1))


def test_bcfw_learns_the_assignment():
    rng = np.random.default_rng(0)
    data = [_chain(rng) for _ in range(3)]
    model = AssignmentModel(num_classes=2)
    res = fit_bcfw(model, [d[0] for d in data], [d[1] for d in data],
                   BCFWConfig(slack_weight=100.0, max_passes=10, gap_tolerance=1e-3))
    x, y = _chain(np.random.default_rng(5))
    np.testing.assert_array_equal(model.predict(x, res.w), y)


def _direct_features(sp, masks, rgb, points, normals, plane_map, egbs, kinds):
    """Table 6.1's features exemplar by exemplar and site by site, from the pixels (the obvious way)."""
    from scipy import ndimage
    from skimage.color import rgb2lab

    from nyud.baselines.instance.assignment import CUBOID_MARGIN, PLANE_THRESHOLDS, TRIM_FRACTION

    n, (h, w) = sp.max() + 1, sp.shape
    diag = np.hypot(h, w)
    colour = np.concatenate([rgb / 255.0, rgb2lab(rgb / 255.0) / 100.0], axis=2)
    smooth = []
    for seg in egbs:
        sm = np.zeros_like(colour)
        for v in np.unique(seg):
            sm[seg == v] = colour[seg == v].mean(axis=0)
        smooth.append(sm)
    out = np.zeros((n, len(masks), len(UNARY_FEATURES)))
    for j, mask in enumerate(masks):
        d = ndimage.distance_transform_edt(~mask)
        p = points[mask]
        centre = p.mean(axis=0)
        normal = np.linalg.svd(p - centre)[2][-1]
        cm = colour[mask].mean(axis=0)
        lo, hi = p.min(axis=0), p.max(axis=0)
        # E4: per ground axis, drop the floor(q n) smallest and largest coordinates
        k = int(np.floor(TRIM_FRACTION * len(p)))
        srt = np.sort(p[:, :2], axis=0)
        tlo, thi = srt[k], srt[len(p) - 1 - k]
        on = {k: [(plane_map[mask] == q).sum() if kinds[q] == k else 0 for q in range(len(kinds))] for k in (1, 2)}
        dom = {k: (int(np.argmax(on[k])) if max(on[k]) > 0 else -1) for k in (1, 2)}
        cnt = {k: max(on[k]) for k in (1, 2)}
        cuboid = cnt[1] >= 0.15 * len(p) and cnt[2] >= 0.15 * len(p) and cnt[1] + cnt[2] >= 0.5 * len(p)
        for i in range(n):
            site = sp == i
            q, nq = points[site], normals[site]
            mean = q.mean(axis=0)
            rms = np.sqrt(np.mean(((q - centre) @ normal) ** 2))
            gap = np.maximum(np.maximum(lo[:2] - mean[:2], mean[:2] - hi[:2]), 0)
            row = [1.0, mask[site].mean(), (d[site] / diag).mean(), np.sqrt(d[site] / diag).mean(),
                   (np.log1p(d[site]) / np.log1p(diag)).mean(),
                   *np.abs(colour[site].mean(axis=0) - cm)]
            for sm in smooth:
                diff = sm[site].mean(axis=0) - cm
                row += [np.linalg.norm(diff[:3]), np.linalg.norm(diff[3:])]
            tgap = np.maximum(np.maximum(tlo - mean[:2], mean[:2] - thi), 0)
            row += [rms, *[float(rms < t) for t in PLANE_THRESHOLDS], np.linalg.norm(gap), np.linalg.norm(tgap),
                    1 - np.mean((nq @ normal) ** 2),
                    *[(plane_map[site] == dom[k]).mean() if dom[k] >= 0 else 0.0 for k in (1, 2)],
                    np.isin(plane_map[site], np.flatnonzero(kinds > 0)).mean(),
                    float(cuboid and np.all((mean >= lo - CUBOID_MARGIN) & (mean <= hi + CUBOID_MARGIN))),
                    max(mean[2] - hi[2], 0), max(lo[2] - mean[2], 0)]
            out[i, j] = row
    return out


def _scene():
    rng = np.random.default_rng(3)
    sp = np.repeat(np.repeat(np.arange(12).reshape(3, 4), 4, axis=0), 5, axis=1)   # 12 x 20 image
    rgb = rng.integers(0, 256, size=(12, 20, 3)).astype(np.uint8)
    yy, xx = np.mgrid[:12, :20]
    points = np.stack([xx * 0.1, yy * 0.05 + rng.normal(0, 0.01, (12, 20)), 2 - yy * 0.1 + xx * 0.02], axis=2)
    normals = rng.normal(size=(12, 20, 3))
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    plane_map = np.full((12, 20), -1)
    plane_map[:6, :8] = 0        # horizontal (its normals point up)
    plane_map[6:, 2:12] = 1      # vertical
    plane_map[:4, 14:] = 2       # tilted: neither
    normals[plane_map == 0] = [0, 0.05, 1]
    normals[plane_map == 1] = [1, 0.1, 0]
    normals[plane_map == 2] = [0.6, 0, 0.8]
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    masks = np.stack([xx < 7, (yy > 5) & (xx > 9), (xx + yy) % 3 == 0, (xx < 10) & (yy > 2)])
    egbs = [(xx // 6) + 4 * (yy // 5), (xx + 2 * yy) // 9, yy // 3, (xx * yy) % 5]
    return sp, rgb, points, normals, plane_map, masks, egbs


def test_vectorised_features_match_the_direct_computation():
    from nyud.baselines.instance.assignment import plane_kinds

    sp, rgb, points, normals, plane_map, masks, egbs = _scene()
    kinds = plane_kinds(plane_map, normals)
    np.testing.assert_array_equal(kinds, [1, 2, 0])
    want = _direct_features(sp, masks, rgb, points, normals, plane_map, egbs, kinds)
    got = assignment_features(sp, masks, rgb, points, normals, plane_map, egbs=egbs)
    col = {name: i for i, name in enumerate(UNARY_FEATURES)}
    assert got[..., col["cuboid"]].any() and not got[..., col["cuboid"]].all()   # the case is exercised
    assert got[..., col["dominant_vertical_plane"]].any()
    e4 = col["ground_distance_trimmed"]
    # E4 from 1 cm histograms: the footprint is rounded outwards, so at most one bin·√2 short
    short = want[..., e4] - got[..., e4]
    assert np.all(short >= -1e-9) and np.all(short <= GROUND_BIN * np.sqrt(2) + 1e-9)
    assert np.any(want[..., e4] > want[..., col["ground_distance"]] + 0.02)   # trimming acts here
    for name, c in col.items():
        if c != e4:
            np.testing.assert_allclose(got[..., c], want[..., c], atol=1e-9, err_msg=name)
    # pixel sites: every pixel its own site, colours through the SLIC-like segments sp
    pix = np.arange(sp.size).reshape(sp.shape)
    got_pix = assignment_features(pix, masks[:2], rgb, points, normals, plane_map, egbs=egbs, colour_segments=sp)
    assert got_pix.shape == (sp.size, 2, len(UNARY_FEATURES))
    np.testing.assert_allclose(got_pix[..., col["inside"]].reshape(12, 20, 2), np.moveaxis(masks[:2], 0, 2))
    coarse = assignment_features(sp, masks, rgb, points, normals, plane_map, egbs=egbs, distance_step=2)
    d = [col["distance_2d"], col["distance_2d_sqrt"], col["distance_2d_log"]]
    assert np.all(np.abs(coarse[..., d[0]] - want[..., d[0]]) <= 2 * np.sqrt(2) / np.hypot(12, 20) + 1e-12)
    np.testing.assert_allclose(np.delete(coarse, d + [e4], axis=2), np.delete(want, d + [e4], axis=2), atol=1e-9)


def test_tree_exemplars_use_the_tree_leaves():
    """Through a tree's ancestor matrix (the methods' path) the features equal the mask path's."""
    from nyud.baselines.instance.assignment import exemplar_features, site_table
    from nyud.metrics.cub import SegmentationTree

    sp, rgb, points, normals, plane_map, _, egbs = _scene()
    leaves = np.repeat(np.repeat(np.arange(6).reshape(2, 3), 6, axis=0), 7, axis=1)[:12, :20]
    tree = SegmentationTree(leaves, np.array([6, 6, 7, 7, 8, 8, 9, 9, 9, -1]))
    nodes = np.array([0, 6, 7, 9])
    table = site_table(sp, tree.leaf_map, rgb, points, normals, plane_map, egbs=egbs, num_leaves=tree.num_nodes)
    got = exemplar_features(table, tree.ancestor_matrix()[nodes])
    masks = np.stack([tree.region_map(v) for v in nodes])
    want = assignment_features(sp, masks, rgb, points, normals, plane_map, egbs=egbs)
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_lazy_pixel_input_trains_the_same_model():
    """The pixel model's block-by-block input gives the eager input's scores, joint features,
    inference and BCFW weights (here in blocks of 50 of the 168 sites used)."""
    from nyud.baselines.instance.assignment import LazyAssignmentInput, mask_leaves, site_table

    sp, rgb, points, normals, plane_map, masks, egbs = _scene()
    pix = np.arange(sp.size).reshape(sp.shape)
    leaf_map, membership = mask_leaves(masks[:3])
    table = site_table(pix, leaf_map, rgb, points, normals, plane_map, colour_segments=sp, egbs=egbs)
    edges, g = transition_features(pix, rgb, np.zeros(sp.shape), points)
    classes = np.array([1, 2, 1])
    rows = np.flatnonzero(masks[:3].any(axis=0).ravel())          # the sites with a target
    index = np.full(pix.size, -1)
    index[rows] = np.arange(rows.size)
    keep = (index[edges[:, 0]] >= 0) & (index[edges[:, 1]] >= 0)
    eager = AssignmentInput(assignment_features(pix, masks[:3], rgb, points, normals, plane_map, egbs=egbs,
                                                colour_segments=sp)[rows], classes, index[edges[keep]], g[keep])
    lazy = LazyAssignmentInput(lambda: (table, edges, g), membership, classes, rows.size, rows, block=50)
    np.testing.assert_array_equal(lazy.features, eager.features)
    np.testing.assert_array_equal(lazy.edges, eager.edges)
    model = AssignmentModel(num_classes=2)
    rng = np.random.default_rng(4)
    w = rng.normal(size=model.size)
    np.testing.assert_array_equal(model.unary_score(lazy, w), model.unary_score(eager, w))
    y = np.argmax(masks[:3].reshape(3, -1)[:, rows], axis=0)
    np.testing.assert_array_equal(model.joint_feature(lazy, y), model.joint_feature(eager, y))
    y2 = np.roll(y, 5)
    lazy2 = LazyAssignmentInput(lambda: (table, edges, g), membership, classes, rows.size, rows, block=50)
    cfg = BCFWConfig(slack_weight=10.0, max_passes=2)
    a = fit_bcfw(model, [eager, eager], [y, y2], cfg)
    b = fit_bcfw(model, [lazy, lazy2], [y, y2], cfg)
    np.testing.assert_array_equal(a.w, b.w)
    np.testing.assert_array_equal(model.predict(lazy, a.w), model.predict(eager, a.w))
