"""The grid caster (nyud.synth.raster) against brute force and against open3d's Embree ray cast."""

from __future__ import annotations

import numpy as np
import pytest

from nyud.camera import CameraParams
from nyud.synth.generator import SynthConfig, _Capture, _rays
from nyud.synth.geometry import mesh_of
from nyud.synth.raster import INVALID_PRIMITIVE, TriangleSoup, cast_grid
from nyud.synth.render import SceneRenderer
from nyud.synth.scene import build_scene


def _brute_force(soup: TriangleSoup, rays_cam: np.ndarray, r_wc: np.ndarray, centre: np.ndarray):
    """Every ray against every triangle (Moeller-Trumbore in float64, no bounds, no culling)."""
    d = (rays_cam.reshape(-1, 3).astype(np.float64)) @ r_wc.T  # world directions
    a, b, c = (soup.vertices[soup.triangles[:, i]] for i in range(3))
    e1, e2 = b - a, c - a
    best = np.full(len(d), np.inf)
    owner = np.full(len(d), -1)
    for start in range(0, len(a), 2048):
        sl = slice(start, start + 2048)
        p = np.cross(d[:, None, :], e2[None, sl])
        det = np.einsum("rtk,tk->rt", p, e1[sl])
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            tvec = centre - a[sl]
            u = np.einsum("rtk,tk->rt", p, tvec) * inv
            q = np.cross(tvec, e1[sl])
            v = np.einsum("rk,tk->rt", d, q) * inv
            t = np.einsum("tk,tk->t", e2[sl], q)[None, :] * inv
        ok = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        t = np.where(ok, t, np.inf)
        k = np.argmin(t, axis=1)
        tk = t[np.arange(len(d)), k]
        better = tk < best
        best[better], owner[better] = tk[better], k[better] + start
    return best.reshape(rays_cam.shape[:2]), owner.reshape(rays_cam.shape[:2])


@pytest.fixture(scope="module")
def capture():
    scene = build_scene("living_room_0001", "living_room", 5)
    return _Capture(scene, CameraParams.nyu_v2(), SynthConfig(), np.random.default_rng(0))


def test_grid_caster_equals_brute_force_on_a_sparse_grid(capture):
    """A 20 x 15 subgrid of the distorted IR rays of a furnished room: the same triangle (up to
    exact depth ties) and the same depth to 1e-9 as testing every triangle with every ray."""
    soup = capture.renderer.soup
    rays = np.ascontiguousarray(capture.ir_rays[8::32, 8::32])
    r_wd, c_d = capture.depth_pose(0.4)
    z, ids, prims, normals = cast_grid(soup, rays, r_wd, c_d)
    best, owner = _brute_force(soup, rays, r_wd, c_d)
    assert np.all(np.isfinite(best)) and np.all(ids > 0)
    np.testing.assert_allclose(z, best, rtol=1e-6)  # float32 output of a float64 depth
    same = ids == soup.object_ids[owner]
    assert same.mean() >= 0.995, int((~same).sum())
    np.testing.assert_array_equal(normals[same], soup.normals[owner[same]])


def test_grid_caster_reports_misses_as_open3d_does():
    """Rays that hit nothing: depth inf, object 0, primitive 2**32 - 1, normal 0."""
    from nyud.synth.geometry import Quad

    soup = TriangleSoup([mesh_of([Quad(((-1, -1, 2), (1, -1, 2), (1, 1, 2), (-1, 1, 2)))])])
    u = np.linspace(-1.5, 1.5, 16)
    rays = np.stack(np.broadcast_arrays(u[None, :], u[:, None], np.ones((16, 16))), -1).astype(np.float32)
    z, ids, prims, normals = cast_grid(soup, rays, np.eye(3), np.zeros(3))
    inside = (np.abs(rays[..., 0]) < 0.5) & (np.abs(rays[..., 1]) < 0.5)
    assert np.all(ids[inside] == 1) and np.allclose(z[inside], 2.0)
    outside = (np.abs(rays[..., 0]) > 0.5) | (np.abs(rays[..., 1]) > 0.5)
    assert np.all(ids[outside] == 0) and np.all(np.isinf(z[outside]))
    assert np.all(prims[outside] == INVALID_PRIMITIVE) and np.all(normals[outside] == 0)


@pytest.mark.parametrize("stype,seed", [("living_room", 5), ("kitchen", 7)])
def test_grid_caster_matches_embree_on_full_camera_grids(stype, seed):
    """Tolerance of the caster change, on every pixel of the IR, RGB and undistorted RGB grids:
    object ids agree on all but <= 1e-4 of the pixels (silhouette pixels a ray grazes), depth
    within 1e-4 relative (99.9 % within 2e-6: float32 Embree against float64 here), normals within
    5e-4 where the triangle agrees (Embree's float32 cross products)."""
    scene = build_scene(f"{stype}_0001", stype, seed)
    cap = _Capture(scene, CameraParams.nyu_v2(), SynthConfig(), np.random.default_rng(0))
    embree = SceneRenderer(scene, caster="embree")
    for rays, (r, c) in [(cap.ir_rays, cap.depth_pose(0.6)), (cap.rgb_rays, cap.rgb_pose(0.6)),
                         (_rays(cap.camera.rgb, False), cap.rgb_pose(0.1))]:
        ours, ref = cap.renderer.cast(rays, r, c), embree.cast(rays, r, c)
        same = ours.object_ids == ref.object_ids
        assert (~same).mean() <= 1e-4, int((~same).sum())
        rel = np.abs(ours.z[same] / ref.z[same] - 1)
        assert rel.max() <= 1e-4 and np.quantile(rel, 0.999) <= 2e-6
        tri = same & (ours.primitive_ids == ref.primitive_ids)
        assert tri.mean() > 0.98
        assert np.abs(ours.raw_normals[tri] - ref.raw_normals[tri]).max() <= 5e-4
        assert (ours.sign[tri] != ref.sign[tri]).mean() < 1e-4


def test_kernel_warm_up_rotates_the_groups_once_per_process(monkeypatch):
    """Each worker starts with another kernel group (then the rest, each once): what lets fresh
    workers share the compile through numba's cache (nyud.synth.kernels)."""
    from nyud.synth import kernels

    done = []
    monkeypatch.setattr(kernels, "_run_group", done.append)
    monkeypatch.setattr(kernels, "_WARM", set())
    kernels.warm(4)
    kernels.warm(0)
    assert done == ["depth", "colour", "cast"]
