"""The fast forms of the support features (issue 16's 0.3 s target) equal their definitions bit
for bit: region geometry from one sorted gather, percentiles from one sort, the spherical A4
bins by comparisons, the 6 direction bins column by column."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nyud.baselines.features.regions import (
    _fast_bin,
    normal_bins,
    spherical_angles,
    spherical_bins,
    spherical_pyramid_blocks,
)
from nyud.baselines.geometry.regions3d import (
    region_geometries,
    region_geometry,
    sorted_median,
    sorted_percentiles,
    split_regions,
)
from nyud.baselines.geometry.scene import analyse_frame
from nyud.baselines.support.features import frame_features
from nyud.baselines.support.labels import region_truth
from nyud.baselines.toyscenes import default_boxes, render


def test_region_geometries_equal_the_per_region_summaries():
    frame, ann, intr = render(default_boxes(), width=160, height=120, pitch_deg=10)
    regions = region_truth(ann).regions.copy()
    n = int(regions.max())
    regions[regions == 2] = n + 2                  # id 2 is left without pixels
    depth = frame.depth.copy()
    depth[regions == 3] = np.nan                   # region 3 has no depth
    part = depth[regions == 1]
    part[::3] = np.nan                             # region 1 has some pixels without depth
    depth[regions == 1] = part
    frame = type(frame)(**{**vars(frame), "depth": depth})
    scene = analyse_frame(frame, intr)
    pts, nrm, dep = scene.room_points.reshape(-1, 3), scene.room_normals.reshape(-1, 3), scene.depth.ravel()
    geos, index = region_geometries(regions, room_points=pts, room_normals=nrm, depth=dep)
    slow_index = split_regions(regions)
    assert len(geos) == len(slow_index) == n + 2
    for r, (idx, g) in enumerate(zip(slow_index, geos)):
        np.testing.assert_array_equal(index[r], idx)
        ref = region_geometry(idx, r + 1, shape=regions.shape, room_points=pts, room_normals=nrm, depth=dep)
        for field in dataclasses.fields(ref):
            np.testing.assert_array_equal(np.asarray(getattr(g, field.name)), np.asarray(getattr(ref, field.name)),
                                          err_msg=f"region {r + 1} {field.name}")
    assert geos[1].n_pixels == 0 and not geos[2].has_depth and 0 < geos[0].n_valid


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_sorted_percentiles_and_median_are_numpys_bit_for_bit(dtype):
    rng = np.random.default_rng(0)
    for n in [1, 2, 3, 4, 7, 50, 51, 333, 3000]:
        x = rng.normal(size=(n, 3)).astype(dtype)
        q = [0.0, 2.0, 50.0, 98.0, 100.0]
        np.testing.assert_array_equal(sorted_percentiles(np.sort(x, axis=0), q), np.percentile(x, q, axis=0))
        col = np.abs(x[:, 0])
        assert sorted_median(np.sort(col)) == np.median(col)
        assert sorted_percentiles(np.sort(col), [98.0])[0] == np.percentile(col, [98.0])[0]
        if dtype == np.float64:                    # the depth block's use: float64 residuals, scalar q
            assert sorted_percentiles(np.sort(col), [98.0])[0] == np.percentile(col, 98)


def test_spherical_bins_equal_the_angle_formula_including_the_bin_edges():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(20000, 3))
    edges = []
    for k in range(6):                             # inclinations exactly on the edges k pi / 5
        t = k * np.pi / 5
        edges += [[np.sin(t), 0.0, np.cos(t)], [0.0, -np.sin(t), np.cos(t)]]
    for k in range(9):                             # azimuths on the edges k pi / 4, +-0 included
        t = k * np.pi / 4
        edges += [[np.cos(t), np.sin(t), 0.1], [np.cos(t), np.sin(t), -0.3]]
    edges += [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [-1.0, -0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0],
              [1.0, -0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [1.0, 1.0, 0.0], [-1.0, 1.0, 0.0],
              [1.0, 1e-17, 0.0], [1.0, -1e-17, 0.0], [-1.0, -1e-17, 0.0], [-1.0, 1e-17, 0.0]]
    v = np.vstack([v, np.array(edges)])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    ib, ab = spherical_bins(v[:, 0], v[:, 1], v[:, 2])
    incl, az = spherical_angles(v)
    np.testing.assert_array_equal(ib, _fast_bin(incl, 0.0, 5 / np.pi, 5))
    np.testing.assert_array_equal(ab, _fast_bin(az, 0.0, 8 / (2 * np.pi), 8))
    assert set(ib) == set(range(5)) and set(ab) == set(range(8))


def test_normal_bins_equal_argmax_with_its_tie_rule_and_nan():
    rng = np.random.default_rng(2)
    v = np.vstack([rng.normal(size=(5000, 3)), [[1, 1, 0], [0, -1, 1], [-1, 1, 1], [1, -1, -1], [0, 0, 0]],
                   [[np.nan, 0, 1], [0, np.inf, 0]]])
    finite = np.isfinite(v).all(axis=1)
    safe = np.where(finite[:, None], v, 0.0)
    axis = np.argmax(np.abs(safe), axis=1)
    expected = axis * 2 + (safe[np.arange(len(v)), axis] < 0)
    expected[~finite] = -1
    np.testing.assert_array_equal(normal_bins(v), expected)


def test_spherical_blocks_with_the_region_index_equal_those_without():
    rng = np.random.default_rng(3)
    labels = rng.integers(0, 5, 2000)
    labels[labels == 3] = 0                        # region 3 empty
    normals = rng.normal(size=(2000, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    normals[::17] = np.nan
    points = rng.normal(size=(2000, 3))
    sign = np.where(rng.uniform(size=2000) < 0.5, -1.0, 1.0)
    index = split_regions(labels.reshape(1, -1), 4)
    a = spherical_pyramid_blocks(labels, 4, normals, points, sign)
    b = spherical_pyramid_blocks(labels, 4, normals, points, sign, index=index)
    np.testing.assert_array_equal(a, b)
    assert not a[2].any() and a[0, :13].sum() == pytest.approx(2.0)


@pytest.fixture
def compiled_kernels_on(monkeypatch):
    """The numba kernels from the first call (no warm-up), as after a process's warm-up."""
    from nyud.baselines import compiled

    monkeypatch.setattr(compiled, "_seen", compiled.WARMUP_PIXELS)
    assert compiled.kernels("nyud.baselines.features._kernels") is not None


def test_compiled_kernels_equal_the_numpy_forms_bit_for_bit(compiled_kernels_on):
    """The spherical A4 counts (normals on and near the bin edges, NaN normals and points, an
    empty region), the OMP picks (a zero descriptor, ties), the containment matrix and the region
    centroids: the numba kernels give the NumPy forms' results exactly."""
    from nyud.baselines.features.sift import SiftCodebook
    from nyud.baselines.geometry.regions3d import convex_hull_2d, fractions_inside

    rng = np.random.default_rng(4)
    m = 3000
    labels = rng.integers(0, 6, m)
    labels[labels == 4] = 0                        # region 4 empty
    normals = rng.normal(size=(m, 3))
    t = rng.integers(0, 9, 400) * np.pi / 4        # azimuths on the octant edges, inclinations on theirs
    normals[:400] = np.column_stack([np.cos(t), np.sin(t), np.cos(rng.integers(0, 6, 400) * np.pi / 5)])
    normals[400:420, :2] = 0.0
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    normals = normals.astype(np.float32)
    normals[::37] = np.nan
    points = rng.normal(size=(m, 3)).astype(np.float32)
    points[5::41, 1] = np.nan
    sign = np.where(rng.uniform(size=m) < 0.5, -1.0, 1.0)
    fast = spherical_pyramid_blocks(labels, 5, normals, points, sign)
    slow = spherical_pyramid_blocks(labels, 5, normals, points, sign, compiled=False)
    np.testing.assert_array_equal(fast, slow)
    assert not fast[3].any() and fast[0].any()

    atoms = rng.normal(size=(40, 16)).astype(np.float32)
    atoms[7] = atoms[3]                            # a duplicate atom: tied correlations
    book = SiftCodebook(atoms=atoms / np.linalg.norm(atoms, axis=1, keepdims=True), nonzero=4)
    x = rng.normal(size=(200, 16)).astype(np.float32)
    x[5] = 0.0
    for a, b in zip(book.encode_sparse(x), book.encode_sparse(x, compiled=False)):
        np.testing.assert_array_equal(a, b)

    samples = [rng.normal(scale=1.5, size=(k, 2)).astype(np.float32) for k in (0, 3, 64, 64)]
    hulls = [convex_hull_2d(rng.normal(size=(k, 2))) for k in (2, 5, 40)]
    samples[3][:3] = hulls[2][:3]                  # points on the hull's vertices
    np.testing.assert_array_equal(fractions_inside(samples, hulls), fractions_inside(samples, hulls, compiled=False))

    regions = rng.integers(0, 4, (30, 100))         # region centroids: the kernel's row sums = np.mean's
    pts = (rng.normal(size=(3000, 3)) * 3 + 1).astype(np.float32)
    pts[::7] = np.nan
    geos, index = region_geometries(regions, room_points=pts, room_normals=pts, depth=pts[:, 2])
    for g, idx in zip(geos, index):
        p = pts[idx]
        np.testing.assert_array_equal(g.centroid, p[np.isfinite(p).all(axis=1)].mean(axis=0))


def test_the_kernels_wait_for_the_warm_up(monkeypatch):
    from nyud.baselines import compiled

    monkeypatch.setattr(compiled, "_seen", 0)
    monkeypatch.setattr(compiled.sys, "modules", {k: v for k, v in compiled.sys.modules.items() if k != "numba"})
    assert compiled.kernels("nyud.baselines.features._kernels", compiled.WARMUP_PIXELS - 1) is None
    assert compiled.kernels("nyud.baselines.features._kernels", 1) is None       # the warm-up's last pixel
    assert compiled.kernels("nyud.baselines.features._kernels") is not None


def test_the_scene_cache_rebuilds_the_computed_scene_and_serves_every_region_map(tmp_path, monkeypatch):
    """A frame's geometry pass is cached once (a SceneRecord, arrays + JSON): the scene rebuilt
    from the entry equals the computed one field by field, and features on a second region map
    of the frame (a segmentation) do not run the pass again, with the same features."""
    from nyud.baselines import registry
    from nyud.baselines.support import methods
    from nyud.baselines.support.cache import FeatureCache
    from nyud.camera import CameraParams

    frame, ann, intr = render(default_boxes(), width=160, height=120, pitch_deg=10)
    camera = CameraParams(rgb=intr, depth=intr)
    regions = region_truth(ann).regions
    split = np.where(regions > 0, 2 * regions - (np.arange(160)[None, :] < 80), 0)
    model = registry.get("support-classifier")()
    model.cache = FeatureCache(tmp_path)
    first = model.features(frame, camera, regions)
    passes = []
    monkeypatch.setattr(methods, "analyse_frame", lambda *a, **k: passes.append(1) or analyse_frame(*a, **k))
    again = model.scene(frame, camera, model.cache)
    fresh = analyse_frame(frame, camera, model.geometry_config())
    for f in dataclasses.fields(fresh):
        a, b = getattr(again, f.name), getattr(fresh, f.name)
        if f.name == "planes":
            assert [(p.normal.tolist(), p.offset, p.inliers.tolist()) for p in a] == \
                   [(p.normal.tolist(), p.offset, p.inliers.tolist()) for p in b]
        elif f.name == "walls":
            assert [(n.tolist(), o) for n, o in a] == [(n.tolist(), o) for n, o in b] and b
        elif f.name == "alignment":
            assert all(np.array_equal(getattr(a, g.name), getattr(b, g.name)) for g in dataclasses.fields(b))
        else:
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=f.name)
    second = model.features(frame, camera, split)
    assert not passes and second.n_regions == int(split.max()) > first.n_regions
    direct = frame_features(frame.rgb, split, fresh, **model._feature_params())
    np.testing.assert_array_equal(second.structure, direct.structure)
    np.testing.assert_array_equal(second.pair, direct.pair)
