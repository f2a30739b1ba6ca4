"""Shared 3D geometry of nyud.baselines on hand-made scenes with known answers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nyud.baselines.geometry.alignment import align_to_room, gravity_seed, refine_up
from nyud.baselines.geometry.normals import estimate_normals
from nyud.baselines.geometry.planes import fit_plane, ransac_planes
from nyud.baselines.geometry.pointcloud import backproject, project
from nyud.baselines.geometry.regions3d import (
    box_gaps,
    convex_hull_2d,
    fraction_inside,
    fractions_inside,
    split_regions,
)
from nyud.baselines.geometry.scene import analyse_frame, relative_depth
from nyud.baselines.toyscenes import camera_axes, default_boxes, render
from nyud.camera import Intrinsics
from nyud.records import AccelSample
from nyud.regions import region_map

K = Intrinsics(fx=500.0, fy=400.0, cx=2.0, cy=1.0, width=5, height=3)


def angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(abs(np.dot(a, b)) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))


def test_backproject_hand_computed_pixel_and_nan():
    depth = np.full((3, 5), 2.0, np.float32)
    depth[0, 0] = np.nan
    pts = backproject(depth, K)
    # pixel (row 2, col 4): X = (4 - 2) * 2 / 500, Y = (2 - 1) * 2 / 400, Z = 2
    np.testing.assert_allclose(pts[2, 4], [0.008, 0.005, 2.0], rtol=1e-6)
    assert np.isnan(pts[0, 0]).all()
    np.testing.assert_allclose(project(pts[2, 4], K), [4.0, 2.0], atol=1e-5)


def test_normals_of_a_tilted_plane_match_the_analytic_normal():
    # plane z = 2 + 0.5 y seen by a pinhole camera: normal ~ (0, 0.5, -1) (towards the camera)
    intr = Intrinsics(fx=300.0, fy=300.0, cx=79.5, cy=59.5, width=160, height=120)
    v = (np.arange(120) - intr.cy) / intr.fy
    z = 2.0 / (1 - 0.5 * v)                     # solve z = 2 + 0.5 * (v z)
    depth = np.repeat(z[:, None], 160, axis=1).astype(np.float32)
    n = estimate_normals(backproject(depth, intr), window=5)
    expected = np.array([0.0, 0.5, -1.0]) / np.linalg.norm([0.0, 0.5, -1.0])
    inner = n[10:-10, 10:-10].reshape(-1, 3)
    assert np.isfinite(inner).all()
    assert np.max(np.degrees(np.arccos(np.clip(inner @ expected, -1, 1)))) < 1.0


def test_gravity_seed_convention_and_fallbacks():
    # nyud.capture.gravity's convention: a level Kinect reads (0, +819, 0)
    up, used = gravity_seed(AccelSample(0, 819, 0))
    np.testing.assert_allclose(up, [0, -1, 0], atol=1e-12)
    assert used
    # pitched down by 20 degrees: up leans towards the camera (negative z)
    from nyud.capture.gravity import accel_sample_for

    p = np.radians(20)
    up, used = gravity_seed(accel_sample_for(np.array([0, np.cos(p), np.sin(p)])))
    assert used and angle_deg(up, [0, -np.cos(p), -np.sin(p)]) < 0.2
    up, used = gravity_seed(None)
    assert not used and up.tolist() == [0, -1, 0]
    up, used = gravity_seed(AccelSample(0, 0, 0))
    assert not used and up @ np.array([0, -1, 0]) == 1
    up, used = gravity_seed(AccelSample(0, -819, 0))  # upside down / other axis convention
    assert not used


@pytest.mark.parametrize("pitch", [5.0, 20.0, 35.0])
@pytest.mark.parametrize("use_accel", [True, False])
def test_room_alignment_recovers_the_true_up_direction(pitch, use_accel):
    frame, _, intr = render(default_boxes(), width=320, height=240, pitch_deg=pitch)
    true_up = camera_axes(pitch) @ np.array([0.0, 0.0, 1.0])
    n = estimate_normals(backproject(frame.depth, intr))
    al = align_to_room(n, frame.accel if use_accel else None)
    assert al.seeded_by_accel == use_accel
    assert angle_deg(al.up, true_up) < 1.0
    assert np.allclose(al.rotation @ al.rotation.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(al.rotation) == pytest.approx(1.0)
    # the Manhattan x axis is the walls' direction: the camera x axis of this scene
    assert angle_deg(al.rotation[0], [1, 0, 0]) < 2.0


def test_refine_up_on_a_synthetic_manhattan_normal_set():
    rng = np.random.default_rng(3)
    tilt = np.radians(12)
    up = np.array([0, -np.cos(tilt), np.sin(tilt)])
    side = np.cross(up, [1, 0, 0])
    side /= np.linalg.norm(side)
    normals = np.vstack([np.tile(up, (500, 1)), np.tile(side, (300, 1)), np.tile(np.cross(up, side), (300, 1))])
    normals += rng.normal(0, 0.02, normals.shape)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    g, n_par, n_perp = refine_up(normals, np.array([0.0, -1.0, 0.0]))
    assert angle_deg(g, up) < 0.5
    assert n_par >= 450 and n_perp >= 550


def test_ransac_finds_two_planes_and_uses_normal_agreement():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-1, 1, (3000, 2))
    floor = np.column_stack([xy, np.zeros(3000)])           # z = 0, normal (0, 0, 1)
    wall = np.column_stack([xy[:, 0], np.full(3000, 1.0), xy[:, 1] + 1])  # y = 1, normal (0, 1, 0)
    noise = rng.uniform(-1, 2, (600, 3))
    pts = np.vstack([floor, wall, noise]) + rng.normal(0, 0.003, (6600, 3))
    normals = np.vstack([np.tile([0, 0, 1.0], (3000, 1)), np.tile([0, 1.0, 0], (3000, 1)),
                         rng.normal(size=(600, 3))])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    planes = ransac_planes(pts, normals, distance=0.02, min_inliers=1000)
    assert len(planes) == 2
    found = sorted(planes, key=lambda p: abs(p.normal[2]), reverse=True)
    assert angle_deg(found[0].normal, [0, 0, 1]) < 1 and abs(found[0].offset) < 0.01
    assert angle_deg(found[1].normal, [0, 1, 0]) < 1
    assert abs(found[1].offset / found[1].normal[1] + 1.0) < 0.01
    # points on the floor but with wall-like normals are not floor inliers
    fooled = normals.copy()
    fooled[:3000] = [0, 1.0, 0]
    planes2 = ransac_planes(pts, fooled, distance=0.02, min_inliers=1000)
    for p in planes2:
        assert not (angle_deg(p.normal, [0, 0, 1]) < 5)


def test_fit_plane_residuals_are_point_to_plane_distances():
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0], [0.5, 0.5, 0.4]])
    normal, offset, res = fit_plane(pts)
    assert angle_deg(normal, [0, 0, 1]) < 1e-6
    np.testing.assert_allclose(np.abs(res), np.abs(pts[:, 2] - pts[:, 2].mean()), atol=1e-9)


def test_scene_floor_heights_and_region_boxes_of_the_cup_table_scene():
    frame, ann, intr = render(default_boxes(), width=320, height=240, pitch_deg=15)
    scene = analyse_frame(frame, intr)
    assert scene.floor_found
    assert scene.floor_height == pytest.approx(-1.3, abs=0.01)   # camera 1.3 m above the floor
    regions, keys = region_map(ann.labels, ann.instances)
    geos, index = scene.regions(regions)
    by_name = {ann.names[k.label - 1] + str(k.instance): g for k, g in zip(keys, geos)}
    cup, table, floor = by_name["cup1"], by_name["table1"], by_name["floor1"]
    assert cup.top == pytest.approx(0.87, abs=0.02)
    assert cup.bottom == pytest.approx(0.75, abs=0.03)
    assert table.top == pytest.approx(0.75, abs=0.02)
    assert abs(floor.top) < 0.02 and abs(floor.bottom) < 0.02
    assert fraction_inside(cup.sample_xy, table.footprint) == 1.0
    assert fraction_inside(cup.sample_xy, table.horizontal_footprint) == 1.0
    assert fraction_inside(by_name["picture1"].sample_xy, table.footprint) == 0.0
    assert table.n_horizontal > 0 and by_name["picture1"].n_horizontal == 0
    assert len(scene.walls) >= 1
    assert sum(len(i) for i in index) == (regions > 0).sum()


def test_relative_depth_is_column_normalised():
    d = np.array([[1.0, 2.0], [4.0, np.nan]], np.float32)
    np.testing.assert_allclose(relative_depth(d), [[0.25, 1.0], [1.0, np.nan]])


def test_split_regions_matches_masks():
    rm = np.array([[0, 1, 1], [2, 2, 0], [3, 1, 2]])
    parts = split_regions(rm)
    for r, idx in enumerate(parts, start=1):
        assert sorted(idx.tolist()) == np.flatnonzero(rm.ravel() == r).tolist()


def test_box_gaps_hand_computed():
    lo = np.array([[0, 0, 0], [2, 0, 1.5], [0.5, 0.5, 0.2]], float)
    hi = np.array([[1, 1, 1], [3, 1, 2], [0.7, 0.7, 0.3]], float)
    v, h = box_gaps(lo, hi)
    assert v[0, 1] == pytest.approx(0.5) and h[0, 1] == pytest.approx(1.0)
    assert v[0, 2] == 0 and h[0, 2] == 0
    assert h[1, 2] == pytest.approx(np.hypot(1.3, 0.0))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000))
def test_fraction_inside_agrees_with_matplotlib_path(seed):
    from matplotlib.path import Path

    rng = np.random.default_rng(seed)
    hull = convex_hull_2d(rng.normal(size=(12, 2)))
    pts = rng.normal(scale=1.5, size=(50, 2))
    expected = Path(hull).contains_points(pts, radius=1e-9).mean()
    got = fraction_inside(pts, hull)
    # points within 1e-6 of an edge may fall either way; none are that close in practice
    assert got == pytest.approx(expected, abs=1 / 50 + 1e-9)


def test_fractions_inside_equals_the_pairwise_loop():
    """The batched containment matrix is exactly the per-pair :func:`fraction_inside` (float32
    inputs as the region summaries hold them; empty samples and degenerate hulls give 0)."""
    rng = np.random.default_rng(3)
    samples = [rng.normal(scale=1.5, size=(int(m), 2)).astype(np.float32) for m in (0, 1, 7, 64, 64)]
    hulls = [convex_hull_2d(rng.normal(size=(int(k), 2))) for k in (2, 3, 12, 40)]
    hulls[2] = hulls[2] + np.float32(0.5)
    got = fractions_inside(samples, hulls)
    expected = np.array([[fraction_inside(p, h) for h in hulls] for p in samples])
    assert got.shape == (5, 4)
    assert np.array_equal(got, expected)
    assert got[:, 0].max() == 0.0 and got[0].max() == 0.0 and got[3:, 1:].max() > 0


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000))
def test_box_gaps_match_a_brute_force_minimum(seed):
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-2, 2, (3, 3))
    hi = lo + rng.uniform(0.1, 1.5, (3, 3))
    v, h = box_gaps(lo, hi)

    def interval_gap(a0, a1, b0, b1):
        return max(0.0, b0 - a1, a0 - b1)

    for i in range(3):
        for j in range(3):
            gx = interval_gap(lo[i, 0], hi[i, 0], lo[j, 0], hi[j, 0])
            gy = interval_gap(lo[i, 1], hi[i, 1], lo[j, 1], hi[j, 1])
            gz = interval_gap(lo[i, 2], hi[i, 2], lo[j, 2], hi[j, 2])
            assert v[i, j] == pytest.approx(gz) and h[i, j] == pytest.approx(np.hypot(gx, gy))
