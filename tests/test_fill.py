"""Depth filling: fidelity to the toolbox (literal per-pixel transcriptions) and hand cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nyud.capture import fill
from nyud.errors import ValidationError

GRAY_W = (0.298936021293775, 0.587043074451121, 0.114020904255103)


# -- literal transcription of fill_depth_colorization.m ----------------------------------------------
def literal_colorization(rgb_u8, depth_toolbox, alpha=1.0):
    """``fill_depth_colorization.m`` pixel by pixel (MATLAB loops, dense solve).

    ``depth_toolbox`` uses the toolbox convention (0 or 10 = noise).
    """
    H, W = depth_toolbox.shape
    img = rgb_u8.astype(float) / 255.0
    gray = [[GRAY_W[0] * img[i, j, 0] + GRAY_W[1] * img[i, j, 1] + GRAY_W[2] * img[i, j, 2]
             for j in range(W)] for i in range(H)]
    noise = (depth_toolbox == 0) | (depth_toolbox == 10)
    max_depth = depth_toolbox[~noise].max()
    d = depth_toolbox / max_depth
    d[d > 1] = 1
    n = H * W
    A = np.zeros((n, n))
    lin = lambda i, j: j * H + i  # noqa: E731 - MATLAB column-major linear index (0-based)
    for j in range(W):
        for i in range(H):
            vals, idx = [], []
            for ii in range(max(0, i - 1), min(i + 1, H - 1) + 1):
                for jj in range(max(0, j - 1), min(j + 1, W - 1) + 1):
                    if ii == i and jj == j:
                        continue
                    vals.append(gray[ii][jj])
                    idx.append(lin(ii, jj))
            cur = gray[i][j]
            g = vals + [cur]
            mean = sum(g) / len(g)
            c_var = sum((v - mean) ** 2 for v in g) / len(g)
            csig = c_var * 0.6
            mgv = min((v - cur) ** 2 for v in vals)
            if csig < -mgv / math.log(0.01):
                csig = -mgv / math.log(0.01)
            if csig < 0.000002:
                csig = 0.000002
            w = [math.exp(-((v - cur) ** 2) / csig) for v in vals]
            s = sum(w)
            for k, c in zip(idx, w):
                A[lin(i, j), k] = -c / s
            A[lin(i, j), lin(i, j)] = 1.0
    known = (~noise).T.ravel().astype(float)  # column-major, like knownValMask(:)
    G = np.diag(known * alpha)
    x = np.linalg.solve(A + G, known * alpha * d.T.ravel())
    return x.reshape(W, H).T * max_depth


def _to_toolbox(depth):
    return np.where(np.isfinite(depth), depth, 0.0).astype(float)


def _scene(h, w, seed):
    """Two intensity regions with two depth levels, a ramp, random holes and a block hole."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    left = xx < w // 2
    rgb = np.where(left[..., None], [40, 60, 80], [200, 180, 150]).astype(float)
    rgb += rng.normal(0, 6, rgb.shape)
    rgb = np.clip(rgb, 0, 255).astype(np.uint8)
    depth = np.where(left, 1.5 + 0.02 * yy, 3.0 + 0.01 * xx).astype(np.float32)
    depth[rng.random((h, w)) < 0.15] = np.nan
    depth[h // 3: h // 3 + 3, w // 2 - 2: w // 2 + 2] = np.nan
    return rgb, depth


# -- colorization ------------------------------------------------------------------------------------
def test_colorization_constant_depth_is_reproduced_exactly():
    rgb = np.full((9, 11, 3), 128, np.uint8)
    rgb[:, 5:] = 30  # an edge does not matter when the depth is constant
    depth = np.full((9, 11), 2.0, np.float32)
    depth[3:6, 2:9] = np.nan
    out = fill.fill_depth_colorization(rgb, depth)
    np.testing.assert_allclose(out, 2.0, atol=1e-5)


@pytest.mark.parametrize("shape,seed", [((12, 15), 0), ((7, 20), 1), ((16, 9), 2)])
def test_colorization_matches_literal_toolbox(shape, seed):
    rgb, depth = _scene(*shape, seed)
    depth[0, 0] = 10.0  # the toolbox's clipped value is noise in toolbox mode
    expected = literal_colorization(rgb, _to_toolbox(depth))
    out = fill.fill_depth_colorization(rgb, depth, mode="toolbox")
    assert np.abs(out - expected).max() < 1e-3
    assert np.isfinite(out).all()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(3, 11), st.integers(3, 11), st.integers(0, 2**31 - 1), st.floats(0.2, 2.0))
def test_colorization_matches_literal_on_random_inputs(h, w, seed, alpha):
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (h, w, 3)).astype(np.uint8)
    depth = rng.uniform(0.5, 9.0, (h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.4] = np.nan
    depth[rng.integers(h), rng.integers(w)] = 1.0  # at least one measurement
    expected = literal_colorization(rgb, _to_toolbox(depth), alpha)
    out = fill.fill_depth_colorization(rgb, depth, alpha=alpha)
    assert np.abs(out - expected).max() < 1e-3


def test_colorization_large_frame_solver_matches_direct_solve():
    """The preconditioned GMRES path (used at full size) against SuperLU on the whole system."""
    import scipy.sparse.linalg as spla

    from nyud.capture import fill_colorization as fc

    rgb, depth = _scene(120, 160, 4)
    known = np.isfinite(depth)
    gray = fc.rgb2gray(rgb / 255.0)
    d01 = np.where(known, depth, 0) / np.nanmax(depth)
    A, b = fc.colorization_system(gray, known, d01)
    direct = spla.spsolve(A.tocsc(), b)
    iterative = fc.solve_colorization_system(A, b, known)
    assert np.abs(direct - iterative).max() * np.nanmax(depth) < 1e-6


def test_colorization_default_mode_keeps_10m_readings():
    rgb, depth = _scene(10, 12, 3)
    depth[2, 2] = 10.0  # one far reading among ~1.5 m neighbours
    toolbox = fill.fill_depth_colorization(rgb, depth, mode="toolbox")
    default = fill.fill_depth_colorization(rgb, depth, mode="default")
    # toolbox: a hole, filled from its neighbours; default: a (soft) measurement pulling up
    assert toolbox[2, 2] < 2.5 and default[2, 2] > toolbox[2, 2] + 3


# -- literal transcription of cbf.cpp -------------------------------------------------------------------
def literal_cbf(depth8, gray8, mask, sigma_s, sigma_r):
    """``cbf::cbf`` transcribed loop by loop: column-major buffers, float32 arithmetic."""
    f32 = np.float32
    H, W = depth8.shape
    S = len(sigma_s)
    heights = [int(H / 2.0 ** s) for s in range(S)]
    widths = [int(W / 2.0 ** s) for s in range(S)]
    col = lambda a: [v for v in a.T.ravel()]  # noqa: E731
    d0 = [f32(v / 255.0) for v in col(depth8)]
    i0 = [f32(v / 255.0) for v in col(gray8)]
    m0 = [bool(v) for v in col(mask)]
    depth, inten, miss, valid, result = [d0], [i0], [m0], [[not v for v in m0]], [[f32(0)] * (H * W)]
    for s in range(1, S):
        h, w = heights[s], widths[s]
        dd, ii, mm = [], [], []
        for xx in range(w):
            for yy in range(h):
                ay = int((f32(yy) / f32(h)) * f32(H))
                ax = int((f32(xx) / f32(w)) * f32(W))
                k = ay + H * ax
                dd.append(d0[k]); ii.append(i0[k]); mm.append(m0[k])  # noqa: E702
        depth.append(dd); inten.append(ii); miss.append(mm)  # noqa: E702
        valid.append([not v for v in mm]); result.append([f32(0)] * (h * w))  # noqa: E702
    R = 5
    for s in range(S - 1, -1, -1):
        h, w = heights[s], widths[s]
        n = h * w
        offsets = [yy + h * xx for yy in range(-R, R + 1) for xx in range(-R, R + 1)]
        gs = [f32(math.exp(-(xx * xx + yy * yy) / (2 * f32(sigma_s[s]) * f32(sigma_s[s]))))
              for yy in range(-R, R + 1) for xx in range(-R, R + 1)]
        tot = f32(0)
        for g in gs:
            tot = f32(tot + g)
        gs = [f32(g / tot) for g in gs]
        sr = f32(sigma_r[s])
        valid_in = list(valid[s])
        for p in range(n):
            if not miss[s][p]:
                continue
            py, px = p % h, p // h
            wsum, vsum = f32(0), f32(0)
            for k, off in enumerate(offsets):
                q = p + off
                if q < 0 or q >= n:
                    continue
                qy, qx = q % h, q // h
                if abs(py - qy) > R or abs(px - qx) > R:
                    continue
                if miss[s][q] and not valid_in[q]:
                    continue
                vv = f32(inten[s][q] - inten[s][p])
                gr = f32(math.exp(-(vv * vv) / (f32(2) * sr * sr)))
                wsum = f32(wsum + f32(gs[k] * gr))
                vsum = f32(vsum + f32(f32(depth[s][q] * gs[k]) * gr))
            if wsum == 0:
                continue
            result[s][p] = f32(vsum / wsum)
            valid[s][p] = True
        if s == 0:
            break
        hd, wd = heights[s - 1], widths[s - 1]
        for t in range(hd * wd):
            if not miss[s - 1][t]:
                continue
            xd, yd = t // hd, t % hd
            ys = int(f32(f32(yd) * f32(h)) / f32(hd))
            xs = int(f32(f32(xd) * f32(w)) / f32(wd))
            src = ys + h * xs
            depth[s - 1][t] = depth[s][src] if not miss[s][src] else result[s][src]
            valid[s - 1][t] = valid[s][src]
    out = [int(result[0][p] * f32(255)) if m0[p] else int(col(depth8)[p]) for p in range(H * W)]
    return np.array(out, dtype=np.uint8).reshape(W, H).T


def literal_fill_cross_bf(rgb, depth_toolbox, sigma_s=(12, 5, 8), sigma_r=(0.2, 0.08, 0.02)):
    """``fill_depth_cross_bf.m``: 8-bit depth, uint8 gray, cbf, back to metres."""
    noise = (depth_toolbox == 0) | (depth_toolbox == 10)
    max_obs = depth_toolbox[~noise].max()
    ratio = np.minimum(depth_toolbox / max_obs, 1)
    depth8 = np.floor(ratio * 255 + 0.5).astype(np.uint8)
    gray = rgb.astype(float) @ np.array(GRAY_W)
    gray8 = np.floor(gray + 0.5).astype(np.uint8)
    out = literal_cbf(depth8, gray8, noise, sigma_s, sigma_r)
    return out / 255.0 * max_obs, max_obs


@pytest.mark.parametrize("shape,seed", [((24, 30), 0), ((48, 64), 1), ((13, 40), 2)])
def test_cross_bf_matches_literal_toolbox(shape, seed):
    rgb, depth = _scene(*shape, seed)
    depth[:4, :6] = np.nan  # a corner hole
    expected, max_obs = literal_fill_cross_bf(rgb, _to_toolbox(depth))
    out = fill.fill_depth_cross_bf(rgb, depth, mode="toolbox")
    step = max_obs / 255
    reached = np.isfinite(out)
    # nyud returns NaN exactly where cbf.cpp leaves a hole at 0
    assert (expected[~reached] == 0).all()
    assert np.abs(out[reached] - expected[reached]).max() <= step * (1 + 1e-6)
    # most pixels agree exactly; disagreements are float rounding at a truncation boundary
    assert (np.abs(out[reached] - expected[reached]) < 1e-6).mean() > 0.98


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(4, 30), st.integers(4, 30), st.integers(0, 2**31 - 1))
def test_cross_bf_matches_literal_on_random_inputs(h, w, seed):
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (h, w, 3)).astype(np.uint8)
    depth = rng.uniform(0.5, 9.0, (h, w)).astype(np.float32)
    depth[rng.random((h, w)) < rng.uniform(0.05, 0.8)] = np.nan
    depth[rng.integers(h), rng.integers(w)] = 2.0
    expected, max_obs = literal_fill_cross_bf(rgb, _to_toolbox(depth))
    out = fill.fill_depth_cross_bf(rgb, depth, mode="toolbox")
    reached = np.isfinite(out)
    assert (expected[~reached] == 0).all()
    assert np.abs(out[reached] - expected[reached]).max() <= max_obs / 255 * (1 + 1e-6)


def test_cross_bf_default_mode_is_not_quantised_and_keeps_measurements():
    rgb, depth = _scene(40, 48, 5)
    out = fill.fill_depth_cross_bf(rgb, depth, mode="default")
    known = np.isfinite(depth)
    np.testing.assert_array_equal(out[known], depth[known])
    levels = out[~known] / np.nanmax(depth) * 255
    assert np.mean(np.abs(levels - np.round(levels)) > 1e-3) > 0.5
    toolbox = fill.fill_depth_cross_bf(rgb, depth, mode="toolbox")
    levels = toolbox / np.nanmax(depth) * 255
    np.testing.assert_allclose(levels, np.round(levels), atol=1e-3)


def test_cross_bf_follows_the_intensity_edge():
    """A hole straddling an intensity edge takes each side's depth (hand-derived)."""
    h, w = 40, 40
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[:, 20:] = 255
    depth = np.where(np.arange(w) < 20, 1.0, 4.0)[None, :].repeat(h, 0).astype(np.float32)
    depth[15:25, 14:26] = np.nan
    for mode in ("toolbox", "default"):
        out = fill.fill_depth_cross_bf(rgb, depth, mode=mode)
        # range weight across the edge: exp(-1 / (2 * 0.2^2)) ~ 4e-6 at the finest scale
        assert np.abs(out[15:25, 14:20] - 1.0).max() < 4 / 255 + 1e-3
        assert np.abs(out[15:25, 20:26] - 4.0).max() < 4 / 255 + 1e-3


def test_fill_depth_completes_unreachable_pixels():
    rgb = np.full((64, 64, 3), 100, np.uint8)
    depth = np.full((64, 64), np.nan, np.float32)
    depth[60:, 60:] = 2.5  # coarsest window (radius 5 at 1/4 scale) cannot reach (0, 0)
    raw = fill.fill_depth_cross_bf(rgb, depth)
    assert np.isnan(raw[0, 0])
    result = fill.fill_depth(rgb, depth, method="cross-bf")
    assert np.isfinite(result.depth).all() and result.completed[0, 0]
    np.testing.assert_allclose(result.depth, 2.5, atol=2.5 / 255)


# -- baselines and errors ---------------------------------------------------------------------------------
def test_nearest_baseline():
    depth = np.array([[1.0, np.nan, np.nan, np.nan, np.nan, 5.0]], np.float32)
    np.testing.assert_array_equal(fill.fill_nearest(depth), [[1, 1, 1, 5, 5, 5]])


def test_opencv_inpaint_baseline_fills_everything():
    depth = np.full((30, 30), 2.0, np.float32)
    depth[10:20, 10:20] = np.nan
    for method in ("telea", "ns"):
        out = fill.fill_opencv_inpaint(depth, method=method)
        assert np.isfinite(out).all()
        np.testing.assert_allclose(out, 2.0, atol=3e-3)  # Telea works on whole millimetres


def test_bad_inputs():
    rgb = np.zeros((5, 5, 3), np.uint8)
    with pytest.raises(ValidationError, match="mode"):
        fill.fill_depth_colorization(rgb, np.ones((5, 5), np.float32), mode="matlab")
    with pytest.raises(ValidationError, match="height and width"):
        fill.fill_depth_cross_bf(rgb, np.ones((4, 5), np.float32))
    with pytest.raises(ValidationError, match="no measured depth"):
        fill.fill_depth_colorization(rgb, np.full((5, 5), np.nan, np.float32))
    with pytest.raises(ValidationError, match="uint8"):
        fill.fill_depth_cross_bf(rgb.astype(float), np.ones((5, 5), np.float32))
    with pytest.raises(ValidationError, match="method"):
        fill.fill_depth(rgb, np.ones((5, 5), np.float32), method="median")


def test_telea_baseline_on_a_ramp():
    """OpenCV's float32 Telea is broken; ours (uint16 mm) interpolates a ramp to ~ 0.3 m."""
    depth = np.tile(np.linspace(1, 5, 100, dtype=np.float32), (80, 1))
    holed = depth.copy()
    holed[30:50, 40:60] = np.nan
    out = fill.fill_opencv_inpaint(holed, method="telea")
    assert np.abs(out - depth)[30:50, 40:60].max() < 0.35


def test_colorization_reproduces_the_published_nyu_depths(anchors):
    """Real data: the labelled frame in anchors/nyu/rcnn-depth-demo-data (Gupta's 425 x 560 crop).

    Colorizing its published ``rawDepths`` (mm PNG, 0 = hole) with its RGB gives its published
    in-painted ``depths`` back to about a millimetre away from the crop border (the toolbox
    filled the uncropped 640 x 480 frame, so the border differs) - which also confirms that the
    labelled set's ``depths`` are this colorization of ``rawDepths`` with RGB / 255 and alpha 1.
    """
    import cv2

    folder = anchors / "nyu" / "rcnn-depth-demo-data"
    rgb = np.ascontiguousarray(cv2.imread(str(folder / "images.png"))[:, :, ::-1])
    raw = cv2.imread(str(folder / "rawdepth.png"), cv2.IMREAD_UNCHANGED) / 1000.0
    published = cv2.imread(str(folder / "depth.png"), cv2.IMREAD_UNCHANGED) / 1000.0
    depth = np.where(raw > 0, raw, np.nan).astype(np.float32)
    ours = fill.fill_depth_colorization(rgb, depth, mode="toolbox")
    inner = np.zeros(depth.shape, bool)
    inner[30:-30, 30:-30] = True
    holes = ~np.isfinite(depth) & inner
    assert holes.sum() > 20000  # a real test of the filling, not only of the smoothing
    err = np.abs(ours - published)
    assert np.median(err[holes]) < 0.001 and np.percentile(err[holes], 90) < 0.002
    assert np.median(err[np.isfinite(depth) & inner]) < 0.001  # measured pixels: same smoothing
    # the other method is clearly not what produced them
    other = np.abs(fill.fill_depth_cross_bf(rgb, depth) - published)[holes]
    assert np.nanmedian(other) > 0.05


# -- default mode: the refined cross-bilateral fill and colour affinities ----------------------------
def direct_refined_pass(values, guide, confidence, targets, sigma_s, sigma_r, rad):
    """The weighted mean of ``_refined_pass`` pixel by pixel (float64, no packing)."""
    h, w = values.shape
    out = np.full((h, w), np.nan)
    for y, x in zip(*np.nonzero(targets)):
        num = den = 0.0
        for qy in range(max(0, y - rad), min(h, y + rad + 1)):
            for qx in range(max(0, x - rad), min(w, x + rad + 1)):
                d2 = sum((float(guide[c, qy, qx]) - float(guide[c, y, x])) ** 2 for c in range(3)) / 3
                wgt = (confidence[qy, qx] * math.exp(-((qy - y) ** 2 + (qx - x) ** 2) / (2 * sigma_s ** 2))
                       * math.exp(-d2 / (2 * sigma_r ** 2)))
                num += wgt * values[qy, qx]
                den += wgt
        if den > 0:
            out[y, x] = num / den
    return out


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(2, 14), st.integers(2, 14), st.integers(1, 5), st.integers(0, 2**31 - 1))
def test_refined_pass_matches_the_direct_weighted_mean(h, w, rad, seed):
    from nyud.capture.fill_cross_bf import _refined_pass

    rng = np.random.default_rng(seed)
    values = rng.uniform(0.5, 8.0, (h, w)).astype(np.float32)
    guide = rng.random((3, h, w)).astype(np.float32)
    confidence = rng.choice([0.0, 0.02, 1.0], (h, w)).astype(np.float32)
    targets = rng.random((h, w)) < 0.6
    sigma_s, sigma_r = float(rng.uniform(1, 8)), float(rng.uniform(0.05, 0.5))
    ours = _refined_pass(values, guide, confidence, targets, sigma_s, sigma_r, rad)
    expected = direct_refined_pass(values, guide, confidence, targets, sigma_s, sigma_r, rad)
    assert np.array_equal(np.isnan(ours), np.isnan(expected))
    np.testing.assert_allclose(ours[targets], expected[targets], rtol=2e-5, equal_nan=True)
    assert np.isnan(ours[~targets]).all()


def test_refined_fill_follows_the_colour_edge_of_equal_luminance():
    """Red and green halves of the same gray level: gray cannot separate them, colour can."""
    h, w = 48, 48
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[:, :24] = (200, 80, 90)
    gray_left = fill.rgb2gray_uint8(rgb[:1, :1])[0, 0]
    rgb[:, 24:] = (60, 151, 90)  # same MATLAB rgb2gray level as the left half
    assert abs(int(fill.rgb2gray_uint8(rgb[:1, 24:25])[0, 0]) - int(gray_left)) <= 1
    depth = np.where(np.arange(w) < 24, 1.5, 3.0)[None, :].repeat(h, 0).astype(np.float32)
    depth[16:32, 16:32] = np.nan
    out = fill.fill_depth_cross_bf(rgb, depth, mode="default")
    # range weight across the edge, mean_c diff^2 = 0.126: exp(-39) at the finest scale (sigma_r
    # 0.04), exp(-4.4) at the coarser ones (0.12), whose values only count 0.02: < 1 cm leaks
    assert np.abs(out[16:32, 16:24] - 1.5).max() < 0.02
    assert np.abs(out[16:32, 24:32] - 3.0).max() < 0.02
    toolbox = fill.fill_depth_cross_bf(rgb, depth, mode="toolbox")
    assert np.abs(toolbox[16:32, 20:28] - depth[0, 20:28]).max() > 0.3  # gray mixes the sides


def test_refined_fill_reaches_farther_than_the_toolbox_and_keeps_a_constant():
    rgb = np.full((96, 128, 3), 120, np.uint8)
    depth = np.full((96, 128), np.nan, np.float32)
    depth[:, :16] = 2.25  # one measured column at 1/16 scale, whose window reaches 5 * 16 px
    out = fill.fill_depth_cross_bf(rgb, depth, mode="default")
    reached = np.isfinite(out)
    assert reached[:, :112].all()  # 96 px beyond the measurements (finer scales add more)
    np.testing.assert_allclose(out[reached], 2.25, rtol=1e-6)
    toolbox = fill.fill_depth_cross_bf(rgb, depth, mode="toolbox")
    assert np.isnan(toolbox[:, -40:]).all()  # 3 scales: the 1/4-scale window reaches 20 px


def test_colour_weights_equal_the_toolbox_weights_on_gray_images():
    from nyud.capture.fill_colorization import colour_neighbour_weights, neighbour_weights

    rng = np.random.default_rng(3)
    gray = rng.random((9, 11))
    ours, inside = colour_neighbour_weights(np.repeat(gray[:, :, None], 3, axis=2), variance_factor=0.6)
    toolbox, inside_tb = neighbour_weights(gray)
    assert np.array_equal(inside, inside_tb)
    np.testing.assert_allclose(ours, toolbox, rtol=1e-12, atol=1e-15)


def test_colorization_default_keeps_measurements_and_uses_colour():
    h, w = 20, 24
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[:, :12] = (200, 80, 90)
    rgb[:, 12:] = (60, 151, 90)  # equal gray level
    depth = np.where(np.arange(w) < 12, 1.5, 3.0)[None, :].repeat(h, 0).astype(np.float32)
    depth[5:15, 6:18] = np.nan
    out = fill.fill_depth_colorization(rgb, depth, mode="default")
    known = np.isfinite(depth)
    np.testing.assert_array_equal(out[known], depth[known])
    # across the edge w ~ exp(-D / (1.2 var)) = exp(-3.75) of a same-side weight (3 of 9 window
    # pixels across): a little leaks, gray (equal levels here) cannot separate the sides at all
    assert np.abs(out[5:15, 6:12] - 1.5).max() < 0.15 and np.abs(out[5:15, 12:18] - 3.0).max() < 0.15
    toolbox = fill.fill_depth_colorization(rgb, depth, mode="toolbox")
    assert np.abs(toolbox[5:15, 10:14] - depth[0, 10:14]).max() > 0.5
