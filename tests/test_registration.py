"""Registration (toolbox ``project_depth_map.m``) against a literal per-pixel transcription.

The transcriptions below follow the toolbox's steps (nyu-formats.md sections 2-5) one pixel at a
time with Python floats, independently of the vectorised implementation, and run on the real
NYU raw frame in ``anchors/nyu/open3d``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nyud.camera import CameraParams, Intrinsics
from nyud.capture import registration as reg
from nyud.capture.undistort import undistort_depth, undistort_image, undistort_map
from nyud.errors import ValidationError


# -- reading the real frame ----------------------------------------------------------------------
def _read_real_frame(anchors):
    folder = anchors / "nyu" / "open3d"
    try:
        from nyud.rawdump import read_depth_pgm, read_rgb_ppm

        return read_depth_pgm(folder / "NYU_depth.pgm"), read_rgb_ppm(folder / "NYU_color.ppm")
    except ImportError:  # pragma: no cover - the decoder lives in another part of the tree
        depth = np.frombuffer((folder / "NYU_depth.pgm").read_bytes()[17:], "<u2").reshape(480, 640)
        rgb = np.frombuffer((folder / "NYU_color.ppm").read_bytes()[15:], np.uint8).reshape(480, 640, 3)
        return depth, rgb


@pytest.fixture(scope="module")
def real_frame(anchors):
    raw, rgb = _read_real_frame(anchors)
    assert raw.dtype == np.uint16 and raw.min() == 839 and raw.max() == 2047  # nyu-formats.md 14
    return raw, rgb


@pytest.fixture(scope="module")
def registered(real_frame):
    raw, rgb = real_frame
    return reg.register_depth_to_rgb(raw, rgb, CameraParams.nyu_v2())


# -- literal transcriptions -------------------------------------------------------------------
def _rect_source(u: int, v: int, k: Intrinsics):
    """Bouguet rect.m for one 0-based output pixel: source (x0, y0, ax, ay) or None."""
    x = (u - k.cx) / k.fx
    y = (v - k.cy) / k.fy
    r2 = x * x + y * y
    cdist = 1 + k.k1 * r2 + k.k2 * r2 ** 2 + k.k3 * r2 ** 3
    xd = x * cdist + 2 * k.p1 * x * y + k.p2 * (r2 + 2 * x * x)
    yd = y * cdist + k.p1 * (r2 + 2 * y * y) + 2 * k.p2 * x * y
    px = k.fx * xd + k.cx
    py = k.fy * yd + k.cy
    x0, y0 = math.floor(px), math.floor(py)
    if not (0 <= x0 <= k.width - 2 and 0 <= y0 <= k.height - 2):
        return None
    return x0, y0, px - x0, py - y0


def _literal_undistort(img, u, v, k, init):
    src = _rect_source(u, v, k)
    if src is None:
        return init
    x0, y0, ax, ay = src
    return ((1 - ay) * (1 - ax) * img[y0][x0] + (1 - ay) * ax * img[y0][x0 + 1]
            + ay * (1 - ax) * img[y0 + 1][x0] + ay * ax * img[y0 + 1][x0 + 1])


def _literal_undistort_depth(img, noise, u, v, k):
    src = _rect_source(u, v, k)
    if src is None:
        return 0.0
    x0, y0, ax, ay = src
    taps = [((1 - ay) * (1 - ax), y0, x0), ((1 - ay) * ax, y0, x0 + 1),
            (ay * (1 - ax), y0 + 1, x0), (ay * ax, y0 + 1, x0 + 1)]
    taps = [(0.0 if noise[r][c] else w, r, c) for w, r, c in taps]
    total = sum(w for w, _, _ in taps)
    if total == 0:
        return 0.0
    return sum(w * img[r][c] for w, r, c in taps) / total


def _matlab_round(x: float) -> float:
    if math.isnan(x) or math.isinf(x):
        return x
    return math.copysign(math.floor(abs(x) + 0.5), x) if abs(x) % 1 == 0.5 else float(round(x))


def _sample_pixels(height, width, seed=0, n=3000):
    rng = np.random.default_rng(seed)
    us = rng.integers(0, width, n).tolist() + [0, width - 1, 0, width - 1, width // 2]
    vs = rng.integers(0, height, n).tolist() + [0, 0, height - 1, height - 1, height // 2]
    return list(zip(us, vs))


# -- tests: undistortion --------------------------------------------------------------------------
def test_rgb_undistortion_matches_literal_rect(real_frame, registered):
    raw, rgb = real_frame
    k = CameraParams.nyu_v2().rgb
    channels = [rgb[:, :, c].astype(float).tolist() for c in range(3)]
    for u, v in _sample_pixels(480, 640):
        for c in range(3):
            expected = _literal_undistort(channels[c], u, v, k, 255.0)
            expected = min(255, max(0, _matlab_round(expected)))
            assert registered.rgb[v, u, c] == expected, (u, v, c)


def test_depth_undistortion_matches_literal_rect(real_frame, registered):
    raw, _ = real_frame
    k = CameraParams.nyu_v2().depth
    mask_in = (255.0 * (raw == raw.max())).tolist()
    raw_list = raw.astype(float).tolist()
    umap = undistort_map(k, raw.shape)
    ours_raw = undistort_depth(raw.astype(float), umap, registered.noise_mask)
    noise = registered.noise_mask.tolist()
    n_noise_checked = 0
    for u, v in _sample_pixels(480, 640, seed=1):
        expected_noise = _literal_undistort(mask_in, u, v, k, 255.0) > 0
        assert registered.noise_mask[v, u] == expected_noise, (u, v)
        n_noise_checked += expected_noise
        # the toolbox passes the *undistorted* noise mask as the source-pixel mask
        expected = _literal_undistort_depth(raw_list, noise, u, v, k)
        assert ours_raw[v, u] == pytest.approx(expected, rel=1e-12, abs=1e-9), (u, v)
    assert n_noise_checked > 50  # the sample does exercise noise pixels and the border


def test_undistortion_with_zero_distortion_is_identity_except_last_row_and_column():
    k = Intrinsics(fx=500.0, fy=500.0, cx=31.5, cy=23.5, width=64, height=48)
    img = np.random.default_rng(3).uniform(0, 255, (48, 64))
    out = undistort_image(img, undistort_map(k, (48, 64)), init=255.0)
    np.testing.assert_allclose(out[:-1, :-1], img[:-1, :-1], rtol=0, atol=1e-12)
    assert (out[-1] == 255).all() and (out[:, -1] == 255).all()  # x0 <= W-2, y0 <= H-2


# -- tests: projection and z-buffer ------------------------------------------------------------
def test_projection_matches_literal_toolbox_loop(real_frame, registered):
    raw, _ = real_frame
    cam = CameraParams.nyu_v2()
    height, width = raw.shape
    # steps 3-5 on the library's undistorted raw values (checked pixel by pixel above)
    undist = undistort_depth(raw.astype(float), undistort_map(cam.depth, raw.shape), registered.noise_mask)
    noise = registered.noise_mask
    R = cam.rotation.tolist()
    T = cam.translation.tolist()
    kd, kr = cam.depth, cam.rgb
    writes = []  # (-depth, linear index, y, x) for goodInds
    und = undist.tolist()
    for j in range(width):  # MATLAB linear index order: column-major
        for i in range(height):
            r = und[i][j]
            if r < 600 or noise[i, j]:
                r = 2047.0
            z = 351.3 / (1092.5 - r)
            z = 10.0 if z > 10 else (0.0 if z < 0 else z)
            xw = ((j + 1) - kd.cx) * z / kd.fx  # 1-based back-projection
            yw = ((i + 1) - kd.cy) * z / kd.fy
            p = [R[a][0] * xw + R[a][1] * yw + R[a][2] * z + T[a] for a in range(3)]
            if p[2] == 0:
                continue
            xp = _matlab_round(p[0] * kr.fx / p[2] + kr.cx)
            yp = _matlab_round(p[1] * kr.fy / p[2] + kr.cy)
            if 0 < xp < width and 0 < yp < height:
                writes.append((-z, j * height + i, int(yp), int(xp)))
    out = np.zeros((height, width))
    for neg_z, _, yp, xp in sorted(writes, key=lambda w: w[0]):  # stable, like MATLAB sort
        out[yp - 1, xp - 1] = -neg_z
    out[out > 10] = 10
    expected = np.where(out > 0, out, np.nan).astype(np.float32)
    np.testing.assert_array_equal(registered.depth, expected)
    assert np.isnan(registered.depth[:, -1]).all() and np.isnan(registered.depth[-1]).all()


def test_zbuffer_nearest_wins():
    # three points on pixel (x=2, y=1), 1-based; one alone on (x=1, y=2); one outside (x=0)
    x = np.array([2.0, 2.0, 2.0, 1.0, 0.0, 2.0])
    y = np.array([1.0, 1.0, 1.0, 2.0, 1.0, 2.0])
    z = np.array([3.0, 1.5, 2.0, 4.0, 0.5, 1.0])
    out = reg.zbuffer(x, y, z, (3, 3))
    assert out[0, 1] == 1.5 and out[1, 0] == 4.0 and out[1, 1] == 1.0
    assert out[0, 0] == 0 and out[2].sum() == 0  # nothing written; x = 0 is outside (1-based)
    # x = W or y = H (1-based) is outside too: the toolbox tests x < W, y < H
    out = reg.zbuffer(np.array([3.0, 1.0]), np.array([1.0, 3.0]), np.array([2.0, 2.0]), (3, 3))
    assert out.sum() == 0


def test_identity_camera_registration_is_the_metric_depth():
    """With no distortion, R = I, T = 0 and equal intrinsics every pixel maps onto itself."""
    k = Intrinsics(fx=300.0, fy=300.0, cx=40.0, cy=30.0, width=80, height=60)
    cam = CameraParams(rgb=k, depth=k)
    rng = np.random.default_rng(5)
    raw = rng.integers(600, 1000, (60, 80)).astype(np.uint16)
    raw[10:20, 30:40] = 2047
    rgb = rng.integers(0, 256, (60, 80, 3)).astype(np.uint8)
    out = reg.register_depth_to_rgb(raw, rgb, cam)
    expected = (351.3 / (1092.5 - raw.astype(float))).astype(np.float32)
    # raw 2047 is the frame maximum -> noise; its undistorted mask also flags the four
    # neighbours' interpolation but with weight 0 away from integer positions: exact mapping here
    expected[raw == 2047] = np.nan
    expected[-1, :] = np.nan
    expected[:, -1] = np.nan
    np.testing.assert_allclose(out.depth, expected, rtol=1e-6, equal_nan=True)
    np.testing.assert_array_equal(out.rgb[:-1, :-1], rgb[:-1, :-1])
    assert (out.rgb[-1] == 255).all()


# -- tests: statistics against a real published rawDepths frame ------------------------------------
def _hole_stats(depth):
    holes = ~np.isfinite(depth)
    inner = holes[1:-1, 1:-1]
    isolated = inner & ~holes[:-2, 1:-1] & ~holes[2:, 1:-1] & ~holes[1:-1, :-2] & ~holes[1:-1, 2:]
    dx = np.abs(np.diff(depth, axis=1))
    dx = dx[np.isfinite(dx)]
    values = depth[np.isfinite(depth)]
    return holes.mean(), isolated.sum() / max(holes.sum(), 1), float(np.median(dx)), values


def test_registered_real_frame_has_the_statistics_of_published_raw_depths(anchors, registered):
    import cv2

    published = cv2.imread(str(anchors / "nyu" / "rcnn-depth-demo-data" / "rawdepth.png"), cv2.IMREAD_UNCHANGED)
    assert published.shape == (425, 560)
    published = np.where(published > 0, published / 1000.0, np.nan)
    ours = registered.depth[45:470, 40:600]  # the same (Gupta) crop, a different frame
    for depth in (published, ours):
        hole_frac, isolated, median_dx, values = _hole_stats(depth)
        assert 0.02 < hole_frac < 0.3
        assert isolated < 0.02  # no speckle of one-pixel gaps left by the projection
        assert median_dx < 0.005  # neighbouring projected depths are nearly equal
        assert 0.7 < values.min() and values.max() <= 10.0
    # the valid region: every row/column of the ECCV'12 crop's interior receives depth
    valid = registered.valid
    inside = valid[reg.VALID_REGION]
    assert inside.mean() > 0.9
    assert valid[:40].mean() < 0.05 and valid[:, :30].mean() == 0


# -- crop helpers and errors ---------------------------------------------------------------------
def test_valid_region_crop_and_mask():
    img = np.arange(480 * 640, dtype=np.float64).reshape(480, 640)
    crop = reg.crop_valid_region(img)
    assert crop.shape == reg.VALID_REGION_SHAPE == (427, 561)
    assert crop[0, 0] == img[44, 40] and crop[-1, -1] == img[470, 600]  # MATLAB (45,41) .. (471,601)
    mask = reg.projection_mask()
    assert mask.sum() == 427 * 561 and mask[44, 40] and not mask[43, 40] and not mask[44, 601]
    back = reg.uncrop_valid_region(crop)
    np.testing.assert_array_equal(back[mask], img[mask])
    assert np.isnan(back[~mask]).all()
    k = reg.crop_intrinsics(CameraParams.nyu_v2().rgb)
    assert k.cx == pytest.approx(325.58244941119034 - 40) and (k.height, k.width) == (427, 561)


def test_matlab_round():
    values = np.array([0.5, -0.5, 1.5, 2.5, -2.5, 1.4999, np.nan])
    out = reg.matlab_round(values)
    np.testing.assert_array_equal(out[:-1], [1, -1, 2, 3, -3, 1])
    assert np.isnan(out[-1])


def test_bad_inputs_raise_validation_errors(real_frame):
    raw, rgb = real_frame
    with pytest.raises(ValidationError, match="same height and width"):
        reg.register_depth_to_rgb(raw[:-1], rgb)
    with pytest.raises(ValidationError, match="uint8"):
        reg.register_depth_to_rgb(raw, rgb.astype(np.float32))
    with pytest.raises(ValidationError, match="mode"):
        reg.register_depth_to_rgb(raw, rgb, mode="opencv")
    with pytest.raises(ValidationError):
        reg.crop_valid_region(np.zeros((10, 10)))
