"""Table 5.1 features on a hand-made pair of regions, each against a direct computation."""

from __future__ import annotations

import numpy as np
import pytest

from nyud.baselines.features.region_pairs import (
    FEATURES,
    N_FEATURES,
    PixelData,
    feature_columns,
    feature_slices,
    pair_features,
)

H, W = 8, 12


@pytest.fixture(scope="module")
def pair():
    """Left region 0 (columns 0-4) and right region 1 (columns 5-11).

    Region 0: a wall-like plane x = 0 (normal along x) at depth y in [2, 3]; region 1 a floor
    patch z = 0.5 (normal up). Colours: region 0 pure red, region 1 half-grey with one blue column
    at the border. Boundary probability 0.8 on the two border columns, 0.1 elsewhere.
    """
    labels = np.zeros((H, W), np.int64)
    labels[:, 5:] = 1
    rgb = np.zeros((H, W, 3))
    rgb[:, :5] = (1.0, 0.0, 0.0)
    rgb[:, 5:] = 0.5
    rgb[:, 5] = (0.0, 0.0, 1.0)
    prob = np.full((H, W), 0.1)
    prob[:, 4:6] = 0.8
    rows, cols = np.mgrid[0:H, 0:W].astype(float)
    points = np.zeros((H, W, 3))
    normals = np.zeros((H, W, 3))
    left = labels == 0
    points[left] = np.stack([np.zeros(left.sum()), 2 + cols[left] / 5, 1 + rows[left] / 8], axis=1)
    normals[left] = (1.0, 0.0, 0.0)
    right = ~left
    points[right] = np.stack([cols[right] / 10, 2 + rows[right] / 8, np.full(right.sum(), 0.5)], axis=1)
    normals[right] = (0.0, 0.0, 1.0)
    plane_map = np.where(left, 0, 1)
    data = PixelData(rgb=rgb, prob=prob, points=points, normals=normals, plane_map=plane_map)
    adj, x = pair_features(labels, data)
    assert adj.edges.tolist() == [[0, 1]]
    return labels, data, x[0], points


def f(x, name):
    return x[feature_slices()[name]]


def test_feature_table_has_57_columns_and_sets():
    assert N_FEATURES == 8 + 19 + 16 + 14 == sum(w for _, w in FEATURES)
    assert feature_columns("rgb").size == 8 + 19
    assert feature_columns("depth").size == 8 + 2 + 16 + 14


def test_boundary_features(pair):
    labels, data, x, _ = pair
    # B1: mean over the 8 boundary elements of (p + q) / 2 = 0.8
    assert f(x, "B1")[0] == pytest.approx(0.8)
    # B2: perimeters = image-border pixels + shared boundary; region 0: 2*5 + 8 + 0 (left column
    # counted once per border side: top 5, bottom 5, left 8) + 8 shared
    per0 = 5 + 5 + 8 + 8
    per1 = 7 + 7 + 8 + 8
    diag = np.hypot(H, W)
    assert f(x, "B2").tolist() == pytest.approx([per0 / diag, per1 / diag, 8 / per0])
    # B3: a straight vertical boundary of 8 elements spans 8 rows, 0 columns: smoothness 1
    assert f(x, "B3")[0] == pytest.approx(1.0)
    # B4: no junction (only two regions) -> pi/2; B5: one initial boundary
    assert f(x, "B4").tolist() == pytest.approx([np.pi / 2, np.pi / 2])
    assert f(x, "B5")[0] == 1


def test_region_features(pair):
    labels, data, x, _ = pair
    rgb = data.rgb

    def entropy(pixels):
        q = np.minimum((pixels * 8).astype(int), 7)
        _, counts = np.unique(q[:, 0] * 64 + q[:, 1] * 8 + q[:, 2], return_counts=True)
        p = counts / counts.sum()
        return -(p * np.log2(p)).sum()

    a, b = rgb[labels == 0], rgb[labels == 1]
    expected_r1 = entropy(np.vstack([a, b])) - (len(a) * entropy(a) + len(b) * entropy(b)) / (len(a) + len(b))
    assert f(x, "R1")[0] == pytest.approx(expected_r1)
    # R2 border: column 4 (red) vs column 5 (blue); region: means and stds over all pixels
    border = np.abs(rgb[:, 4].mean(0) - rgb[:, 5].mean(0))
    region_mean = np.abs(a.mean(0) - b.mean(0))
    region_std = np.abs(a.std(0) - b.std(0))
    r2 = f(x, "R2")
    assert r2[:3] == pytest.approx(border)
    assert r2[3] == pytest.approx(np.sqrt((border ** 2).mean()))
    assert r2[4:8] == pytest.approx([0, 0, 0, 0])  # both border columns are uniform
    assert r2[8:11] == pytest.approx(region_mean)
    assert r2[12:15] == pytest.approx(region_std)
    assert r2[15] == pytest.approx(np.sqrt((region_std ** 2).mean()))
    assert f(x, "R3").tolist() == pytest.approx([40 / 96, 56 / 96])


def test_surface_features(pair):
    labels, data, x, points = pair
    # S1: the wall (normal x) and the floor patch (normal z) are at 90 degrees
    assert f(x, "S1")[0] == pytest.approx(np.pi / 2)
    # S2: inclination of x-normals = pi/2 (bin 2), of z-normals = 0 (bin 0); azimuth of x = 0
    # (bin 2), of z = atan2(0, 0) = 0 (bin 2): inclination bins differ by 1 in two bins
    assert f(x, "S2").tolist() == pytest.approx([1, 0, 1, 0, 0, 0, 0, 0])
    assert f(x, "S3")[0] == 1.0
    # S4: distances of each region's points to the other's plane (x = 0 and z = 0.5), pooled
    pa, pb = points[labels == 0], points[labels == 1]
    d = np.concatenate([np.abs(pa[:, 2] - 0.5), np.abs(pb[:, 0])])
    s4 = f(x, "S4")
    assert s4[0] == pytest.approx(d.mean(), rel=0.2)  # on up to 64 samples per region
    assert s4[2] <= d.max() + 1e-9
    # S5: every normal is at 90 degrees to the other region's plane normal
    assert f(x, "S5").tolist() == pytest.approx([np.pi / 2] * 3)


def test_position_features(pair):
    labels, data, x, points = pair
    pa, pb = points[labels == 0], points[labels == 1]
    lo_a, hi_a, lo_b, hi_b = pa.min(0), pa.max(0), pb.min(0), pb.max(0)
    vol_a, vol_b = np.prod(hi_a - lo_a), np.prod(hi_b - lo_b)
    inter = np.prod(np.maximum(0, np.minimum(hi_a, hi_b) - np.maximum(lo_a, lo_b)))
    # region 0 is flat in x (volume 0): intersection / max(min volume, 1e-9) = 0
    assert f(x, "P1").tolist() == pytest.approx([inter / max(min(vol_a, vol_b), 1e-9),
                                                 min(vol_a, vol_b) / max(vol_a, vol_b, 1e-9)])
    gap = np.maximum(0, np.maximum(lo_b - hi_a, lo_a - hi_b))
    assert f(x, "P2").tolist() == pytest.approx([np.linalg.norm(gap), np.linalg.norm(pa.mean(0) - pb.mean(0))])
    xy_a, xy_b = np.prod(hi_a[:2] - lo_a[:2]), np.prod(hi_b[:2] - lo_b[:2])
    xy_inter = np.prod(np.maximum(0, np.minimum(hi_a[:2], hi_b[:2]) - np.maximum(lo_a[:2], lo_b[:2])))
    assert f(x, "P3")[0] == pytest.approx(xy_inter / max(min(xy_a, xy_b), 1e-9))
    assert f(x, "P4").tolist() == pytest.approx([np.linalg.norm(gap[:2]),
                                                 np.linalg.norm(pa.mean(0)[:2] - pb.mean(0)[:2])])
    shape = sorted([(hi_a[2] - lo_a[2]) / np.sqrt(max(xy_a, 1e-6)), (hi_b[2] - lo_b[2]) / np.sqrt(max(xy_b, 1e-6))])
    assert f(x, "P5").tolist() == pytest.approx(shape)
    assert f(x, "P6").tolist() == pytest.approx([abs(lo_a[2] - lo_b[2]), abs(hi_a[2] - hi_b[2])])
    assert f(x, "P7").tolist() == pytest.approx([min(lo_a[2], lo_b[2]), max(hi_a[2], hi_b[2])])
    dens = [40 / max(vol_a, 1e-4), 56 / max(vol_b, 1e-4)]
    assert f(x, "P8")[0] == pytest.approx(abs(dens[0] - dens[1]))


def test_junction_continuity_on_a_t_junction():
    # a T: left region 0, right-top 1, right-bottom 2; boundary 0|1 and 0|2 are collinear
    labels = np.zeros((10, 10), np.int64)
    labels[:5, 5:] = 1
    labels[5:, 5:] = 2
    data = PixelData(rgb=np.zeros((10, 10, 3)), prob=np.zeros((10, 10)))
    adj, x = pair_features(labels, data, feature_set="rgb")
    b4 = x[:, feature_slices()["B4"]]
    e01 = adj.edges.tolist().index([0, 1])
    e12 = adj.edges.tolist().index([1, 2])
    assert b4[e01].tolist() == pytest.approx([0.0, 0.0])  # continues straight into 0|2
    assert b4[e12].tolist() == pytest.approx([np.pi / 2, np.pi / 2])  # meets 0|1 and 0|2 at 90 degrees


def _voronoi_scene(seed=0, size=40, seeds=110):
    """Small irregular leaves (Voronoi cells, < 64 pixels each), random pixels, some missing depth."""
    rng = np.random.default_rng(seed)
    rows, cols = np.mgrid[0:size, 0:size]
    centres = rng.uniform(0, size, (seeds, 2))
    d = (rows[..., None] - centres[:, 0]) ** 2 + (cols[..., None] - centres[:, 1]) ** 2
    from nyud.baselines.hierarchy.adjacency import relabel_sequential

    leaves, n = relabel_sequential(d.argmin(axis=2))
    assert np.bincount(leaves.ravel()).max() <= 64
    points = rng.normal(size=(size, size, 3)) + np.stack([cols / 10, rows / 10, np.zeros_like(rows)], axis=2)
    normals = rng.normal(size=(size, size, 3))
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    points[rng.random((size, size)) < 0.1] = np.nan
    data = PixelData(rgb=rng.random((size, size, 3)), prob=rng.random((size, size)), points=points,
                     normals=normals, plane_map=rng.integers(-1, 3, (size, size)))
    return leaves, n, data, rng


def test_merged_leaf_sums_equal_features_recomputed_from_pixels():
    """The greedy stages merge per-leaf sums; that must equal recomputing from the pixels of the
    merged regions (every column; S4/S5 too, since here each leaf keeps all its valid pixels)."""
    from nyud.baselines.features.region_pairs import LeafSums
    from nyud.baselines.hierarchy.adjacency import region_adjacency, relabel_sequential
    from nyud.baselines.hierarchy.merge import greedy_merge

    leaves, n, data, rng = _voronoi_scene()
    adj = region_adjacency(leaves)
    history = greedy_merge(n, adj.edges, rng.random(adj.n_edges), threshold=0.45)
    group, k = relabel_sequential(history.labels())
    assert 5 < k < n / 2
    merged = group[leaves]
    sums = LeafSums.from_pixels(leaves, data)
    pairs, x = sums.features(group)
    direct_pairs, direct = LeafSums.from_pixels(merged, data).features(np.arange(k))
    assert np.array_equal(pairs.edges, direct_pairs.edges)
    b5 = feature_slices()["B5"]
    others = np.ones(N_FEATURES, bool)
    others[b5] = False
    np.testing.assert_allclose(x[:, others], direct[:, others], rtol=1e-9, atol=1e-9, equal_nan=True)
    # B5 = the distinct leaf pairs along each region boundary, counted from the pixels
    chained = {}
    for p_idx, q_idx in (((slice(None), slice(0, -1)), (slice(None), slice(1, None))),
                         ((slice(0, -1), slice(None)), (slice(1, None), slice(None)))):
        lp, lq = leaves[p_idx].ravel(), leaves[q_idx].ravel()
        rp, rq = merged[p_idx].ravel(), merged[q_idx].ravel()
        for a, b, c, d in zip(rp, rq, lp, lq):
            if a != b:
                chained.setdefault((min(a, b), max(a, b)), set()).add((min(c, d), max(c, d)))
    expected = [len(chained[tuple(e)]) for e in pairs.edges.tolist()]
    assert x[:, b5].ravel().tolist() == expected
    # and pair_features (labels + leaves) is the same computation
    _, via_api = pair_features(merged, data, leaves=leaves)
    np.testing.assert_array_equal(via_api, x)
