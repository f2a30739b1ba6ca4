"""TSDF fusion and the plane Hough of thesis section 8.2 on analytic geometry."""

from __future__ import annotations

import numpy as np
import pytest

from nyud.baselines.geometry.hough_planes import HoughPlaneConfig, detect_planes, plane_set_energy
from nyud.baselines.geometry.tsdf import FREE, OCCUPIED, UNKNOWN, Intrinsics, TSDFVolume, VolumeSpec

INTR = Intrinsics(80.0, 80.0, 32.0, 24.0, 64, 48)


def test_tsdf_of_one_plane_crosses_zero_at_its_depth():
    depth = np.full((48, 64), 1.52, np.float32)
    spec = VolumeSpec(origin=(-1.0, -1.0, 0.0), voxel=0.04, resolution=50)
    volume = TSDFVolume(spec).integrate(depth, INTR, np.eye(3), np.zeros(3))
    tsdf, weight = volume.tsdf_and_weight()
    ix = iy = int(1.0 / 0.04)  # the voxel column on the optical axis (x = y = 0)
    column = tsdf[ix, iy]
    z = (np.arange(50) + 0.5) * 0.04
    seen = weight[ix, iy] > 0
    crossing = np.flatnonzero(seen[:-1] & seen[1:] & (column[:-1] > 0) & (column[1:] <= 0))
    assert crossing.size == 1
    k = crossing[0]
    zero = z[k] + column[k] / (column[k] - column[k + 1]) * 0.04  # linear interpolation
    assert zero == pytest.approx(1.52, abs=0.04)
    states = volume.states()
    assert states[ix, iy, 5] == FREE and states[ix, iy, k + 1] == OCCUPIED
    assert states[ix, iy, -1] == UNKNOWN  # far behind the surface: never observed


def test_tsdf_axes_are_x_y_z():
    """A depth ramp along image columns moves the surface along the volume's x axis."""
    cols = np.arange(64)
    depth = np.tile(1.0 + 0.01 * cols, (48, 1)).astype(np.float32)
    spec = VolumeSpec(origin=(-1.0, -1.0, 0.0), voxel=0.04, resolution=50)
    states = TSDFVolume(spec).integrate(depth, INTR, np.eye(3), np.zeros(3)).states()
    first_occupied = np.argmax(states == OCCUPIED, axis=2)  # (x, y)
    iy = 25
    left, right = first_occupied[18, iy], first_occupied[30, iy]
    assert right > left  # further right (larger x) is deeper


def test_integrating_a_frame_twice_moves_no_surface():
    depth = np.full((48, 64), 1.3, np.float32)
    spec = VolumeSpec(origin=(-1.0, -1.0, 0.0), voxel=0.04, resolution=50)
    once = TSDFVolume(spec).integrate(depth, INTR, np.eye(3), np.zeros(3))
    twice = TSDFVolume(spec).integrate(depth, INTR, np.eye(3), np.zeros(3)).integrate(
        depth, INTR, np.eye(3), np.zeros(3))
    t1, w1 = once.tsdf_and_weight()
    t2, w2 = twice.tsdf_and_weight()
    assert np.allclose(t1, t2, atol=1e-6)
    assert np.allclose(w2[w1 > 0], 2 * w1[w1 > 0])


def planted_scene(rng):
    """Floor z = 0, wall x = 3 and a table top z = 0.75, with normals towards a camera at (0, 0, 1.4)."""
    floor = np.column_stack([rng.uniform(0.5, 3, 4000), rng.uniform(-1.5, 1.5, 4000), np.zeros(4000)])
    wall = np.column_stack([np.full(3000, 3.0), rng.uniform(-1.5, 1.5, 3000), rng.uniform(0, 2.5, 3000)])
    table = np.column_stack([rng.uniform(1.0, 1.8, 2000), rng.uniform(-0.4, 0.4, 2000), np.full(2000, 0.75)])
    points = np.vstack([floor, wall, table]) + rng.normal(0, 0.005, (9000, 3))
    normals = np.vstack([np.tile([0, 0, 1.0], (4000, 1)), np.tile([-1.0, 0, 0], (3000, 1)),
                         np.tile([0, 0, 1.0], (2000, 1))]) + rng.normal(0, 0.02, (9000, 3))
    truth = np.repeat([0, 1, 2], [4000, 3000, 2000])
    return points, normals, truth


def test_hough_recovers_planted_planes():
    points, normals, truth = planted_scene(np.random.default_rng(0))
    planes = detect_planes(points, normals, HoughPlaneConfig(min_points=500))
    assert len(planes) == 3
    found = {}
    for plane in planes:
        owner = np.bincount(truth[plane.points], minlength=3).argmax()
        found[owner] = plane
        assert np.mean(truth[plane.points] == owner) > 0.98
    np.testing.assert_allclose(found[0].normal, [0, 0, 1], atol=0.02)
    np.testing.assert_allclose(found[1].normal, [-1, 0, 0], atol=0.02)
    assert found[0].offset == pytest.approx(0.0, abs=0.01)
    assert found[1].offset == pytest.approx(-3.0, abs=0.01)
    assert found[2].offset == pytest.approx(0.75, abs=0.01)


def test_greedy_lowers_eq_8_1_at_every_step():
    points, normals, _ = planted_scene(np.random.default_rng(1))
    config = HoughPlaneConfig(min_points=500)
    planes = detect_planes(points, normals, config)
    energies = [plane_set_energy(points, normals, [(p.normal, p.offset) for p in planes[:k]], config)
                for k in range(len(planes) + 1)]
    assert all(b < a for a, b in zip(energies, energies[1:]))


def test_open3d_integration_matches_the_numpy_definition():
    from nyud.baselines.geometry.tsdf import integrate_numpy, voxel_states

    v, u = np.mgrid[:48, :64]
    depth = (1.2 + 0.004 * u + 0.002 * v).astype(np.float32)
    spec = VolumeSpec(origin=(-1.0, -1.0, 0.0), voxel=0.04, resolution=50)
    ours = TSDFVolume(spec).integrate(depth, INTR, np.eye(3), np.zeros(3)).states()
    t, w = np.ones((50, 50, 50)), np.zeros((50, 50, 50))
    integrate_numpy(t, w, spec, depth, INTR, np.eye(3), np.zeros(3))
    reference = voxel_states(t, w)
    assert np.mean(ours == reference) > 0.995
    assert (reference == OCCUPIED).sum() > 100


def test_fusing_a_sequence_with_true_poses_keeps_one_surface():
    """Two views of the plane z = 1.5 (the second shifted 0.1 m right) fuse into one surface."""
    from nyud.baselines.geometry.tsdf import fuse_sequence

    spec = VolumeSpec(origin=(-1.0, -1.0, 0.0), voxel=0.04, resolution=50)
    depth = np.full((48, 64), 1.5, np.float32)
    poses = [(np.eye(3), np.zeros(3)), (np.eye(3), np.array([0.1, 0.0, 0.0]))]
    fused = fuse_sequence([depth, depth], poses, INTR, spec)
    single = TSDFVolume(spec).integrate(depth, INTR, np.eye(3), np.zeros(3))
    states, one = fused.states(), single.states()
    ix = iy = 25
    assert np.array_equal(states[ix, iy], one[ix, iy])        # same surface on the shared column
    assert (fused.tsdf_and_weight()[1] > 0).sum() > (single.tsdf_and_weight()[1] > 0).sum()
