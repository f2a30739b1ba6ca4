"""The geometry pass on a real NYU Depth V2 frame, and the reference's local-plane normals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nyud.baselines.geometry.normals import local_plane_normals
from nyud.baselines.geometry.scene import analyse_scene
from nyud.camera import CameraParams, Intrinsics

FRAME = Path(__file__).resolve().parents[2] / "shared" / "anchors" / "nyu" / "rcnn-depth-demo-data"
if not FRAME.exists():
    FRAME = Path("/work/shared/anchors/nyu/rcnn-depth-demo-data")


def brute_force_normal(points, r, c, widths, thresh):
    """The local plane of one pixel, written out: gather the stencil, gate by depth, PCA."""
    h, w = points.shape[:2]
    offs = sorted({0, *widths, *(-x for x in widths)})
    z0 = points[r, c, 2]
    nb = [points[r + a, c + b] for a in offs for b in offs
          if 0 <= r + a < h and 0 <= c + b < w and np.isfinite(points[r + a, c + b, 2])
          and abs(points[r + a, c + b, 2] - z0) < z0 * thresh]
    if len(nb) < 3:
        return None, 0.0
    x = np.array(nb, dtype=np.float64)
    evals, evecs = np.linalg.eigh(np.cov(x.T, bias=True))
    return evecs[:, 0], 1 - np.sqrt(max(evals[0], 0) / evals[1])


def test_local_plane_normals_match_a_per_pixel_fit():
    rng = np.random.default_rng(3)
    h, w = 24, 30
    v, u = np.mgrid[0:h, 0:w].astype(float)
    # two planes meeting at a depth step (the gate must keep them apart), plus noise and holes
    z = np.where(u < 15, 2.0 + 0.01 * v, 3.0 + 0.02 * u) + rng.normal(0, 0.002, (h, w))
    pts = np.stack([(u - 15) * z / 500, (v - 12) * z / 500, z], axis=-1)
    pts[rng.random((h, w)) < 0.05] = np.nan
    normals, conf = local_plane_normals(pts.astype(np.float32), (1, 3, 6), 0.05)
    for r, c in [(0, 0), (5, 7), (12, 14), (12, 15), (23, 29), (10, 22)]:
        ref, ref_conf = brute_force_normal(pts, r, c, (1, 3, 6), 0.05)
        if ref is None or not np.isfinite(pts[r, c, 2]):
            assert np.isnan(normals[r, c]).all()
            continue
        assert abs(abs(float(normals[r, c] @ ref)) - 1) < 1e-4
        assert float(normals[r, c] @ pts[r, c]) < 0          # faces the camera
        assert conf[r, c] == pytest.approx(ref_conf, abs=1e-3)


def test_local_plane_normals_strips_give_the_one_pass_result(monkeypatch):
    """The row strips (cache blocking) do the same arithmetic per pixel as one full pass: a strip
    edge every 7 rows (stencil reaching across it) gives bit-identical normals and confidences."""
    import nyud.baselines.geometry.normals as normals_module

    rng = np.random.default_rng(5)
    h, w = 30, 26
    z = 2.0 + 0.3 * rng.random((h, w))
    v, u = np.mgrid[0:h, 0:w].astype(float)
    pts = np.stack([(u - 13) * z / 500, (v - 15) * z / 500, z], axis=-1).astype(np.float32)
    pts[rng.random((h, w)) < 0.05] = np.nan
    monkeypatch.setattr(normals_module, "_STRIP_ROWS", h)
    one = local_plane_normals(pts, (1, 3, 6), 0.05)
    monkeypatch.setattr(normals_module, "_STRIP_ROWS", 7)
    strips = local_plane_normals(pts, (1, 3, 6), 0.05)
    assert np.array_equal(one[0], strips[0], equal_nan=True) and np.array_equal(one[1], strips[1])
    assert np.isfinite(one[0]).any()


@pytest.fixture(scope="module")
def real_scene():
    cv2 = pytest.importorskip("cv2")
    depth = cv2.imread(str(FRAME / "depth.png"), cv2.IMREAD_UNCHANGED)
    if depth is None:
        pytest.skip(f"real frame not found under {FRAME}")
    rgb = CameraParams.nyu_v2().rgb
    # Gupta's crop keeps rows 46-470 and columns 41-600 (1-based): the principal point moves
    intr = Intrinsics(fx=rgb.fx, fy=rgb.fy, cx=rgb.cx - 40, cy=rgb.cy - 45)
    return analyse_scene(depth.astype(np.float32) / 1000.0, intr)


def test_real_frame_floor_table_top_and_wall(real_scene):
    s = real_scene
    assert s.floor_found
    # the floor is the large horizontal plane at height 0 after the floor shift
    floor_pixels = (s.plane_map >= 0) & (np.abs(s.room_points[..., 2]) < 0.03)
    assert floor_pixels.mean() > 0.2
    heights = [-(p.offset + p.normal[2] * s.floor_height) / p.normal[2] for p in s.planes
               if abs(p.normal[2]) > 0.95]
    assert any(0.75 <= h <= 0.85 for h in heights), heights       # the dining table's top
    assert len(s.walls) >= 1
    for normal, _ in s.walls:
        assert abs(normal[2]) < 0.1                                 # walls are vertical


def test_block_widths_shrink_with_the_image():
    from nyud.baselines.geometry.scene import scaled_block_widths

    f = 518.8579
    assert scaled_block_widths((1, 3, 6, 9), f) == (1, 3, 6, 9)
    assert scaled_block_widths((1, 3, 6, 9), 2 * f) == (1, 3, 6, 9)
    assert scaled_block_widths((1, 3, 6, 9), f / 2) == (1, 2, 3, 4)
    assert scaled_block_widths((1, 3, 6, 9), f / 4) == (1, 2)
