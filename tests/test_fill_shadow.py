"""The projector-shadow rule of the default-mode fills, on hand-made frames.

A near box (1 m, red) in front of a far wall (3 m, beige); the Kinect's projector, 7.5 cm right
of the camera, cannot light the wall just left of the box, so the wall there has no depth: a
hole ``f b (1/1 - 1/3)`` = 25 px wide left of the box. The fill must give it the wall's depth.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nyud.capture import fill
from nyud.capture.fill_colorization import cut_shadow_affinities
from nyud.capture.fill_cross_bf import (
    SHADOW_FOCAL_BASELINE,
    _refined_pass,
    projector_shadow_floor,
    refined_fill,
)

WALL, BOX = 3.0, 1.0
BOX_ROWS, BOX_COLS = slice(30, 90), slice(80, 130)


def _scene(height=120, width=160):
    truth = np.full((height, width), WALL, np.float32)
    rgb = np.empty((height, width, 3), np.uint8)
    rgb[:] = (180, 170, 150)
    truth[BOX_ROWS, BOX_COLS] = BOX
    rgb[BOX_ROWS, BOX_COLS] = (150, 60, 50)
    return rgb, truth


def _shadow_frame():
    rgb, truth = _scene()
    shadow_width = int(SHADOW_FOCAL_BASELINE * (1 / BOX - 1 / WALL))
    assert shadow_width == 25
    depth = truth.copy()
    depth[BOX_ROWS, BOX_COLS.start - shadow_width:BOX_COLS.start] = np.nan
    return rgb, depth, truth


def _guide(rgb):
    return (rgb.astype(np.float32) / 255).transpose(2, 0, 1)


def test_floor_marks_exactly_the_shadow_with_the_geometric_midpoint():
    rgb, depth, _ = _shadow_frame()
    floor = projector_shadow_floor(depth, _guide(rgb))
    np.testing.assert_array_equal(floor > 0, np.isnan(depth))
    np.testing.assert_allclose(floor[floor > 0], np.sqrt(WALL * BOX), rtol=1e-6)


def test_holes_that_are_not_projector_shadows_get_no_floor():
    rgb, truth = _scene()
    # same width but right of the box (near side on the left): not a projector shadow
    right = truth.copy()
    right[BOX_ROWS, BOX_COLS.stop:BOX_COLS.stop + 25] = np.nan
    assert not projector_shadow_floor(right, _guide(rgb)).any()
    # left of the box but 3x wider than the geometry allows: a drop-out
    wide = truth.copy()
    wide[BOX_ROWS, BOX_COLS.start - 75:BOX_COLS.start] = np.nan
    assert not projector_shadow_floor(wide, _guide(rgb)).any()
    # the box's own left edge missing (coloured like the box): flicker on the occluder
    edge = truth.copy()
    edge[BOX_ROWS, BOX_COLS.start:BOX_COLS.start + 4] = np.nan
    assert not projector_shadow_floor(edge, _guide(rgb)).any()
    # without colour test the same run counts (the depths alone look like a shadow)
    assert (projector_shadow_floor(edge) > 0).sum() == 60 * 4


@pytest.mark.parametrize("method", ["colorization", "cross-bf"])
def test_default_fill_gives_the_shadow_the_walls_depth(method):
    rgb, depth, truth = _shadow_frame()
    holes = np.isnan(depth)
    out = fill.fill_depth(rgb, depth, method, "default").depth
    err = np.abs(out - truth)[holes]
    assert err.mean() < 0.01 * WALL and err.max() < 0.05 * WALL, (err.mean(), err.max())


def test_without_the_rule_the_cross_bf_fill_averages_the_box_in():
    # the reason for the rule: colour weights alone leave a large error in this shadow
    rgb, depth, truth = _shadow_frame()
    holes = np.isnan(depth)
    plain, _ = refined_fill(np.where(holes, 0, depth).astype(np.float32), _guide(rgb), holes)
    assert np.abs(plain - truth)[holes].max() > 0.5


def test_floor_restriction_falls_back_when_no_source_is_beyond_it():
    rgb, truth = _scene()
    depth = truth.copy()
    depth[50:60, 60:70] = np.nan
    holes = np.isnan(depth)
    floor = np.where(holes, 100.0, 0.0).astype(np.float32)  # nothing is that far
    plain, _ = refined_fill(np.where(holes, 0, depth).astype(np.float32), _guide(rgb), holes)
    ruled, _ = refined_fill(np.where(holes, 0, depth).astype(np.float32), _guide(rgb), holes, shadow_floor=floor)
    np.testing.assert_allclose(ruled, plain, rtol=1e-6)


def test_cut_shadow_affinities_by_hand():
    depth = np.array([[3.0, np.nan, 1.0],
                      [3.0, np.nan, 1.0]])
    floor = np.array([[0.0, 1.7, 0.0],
                      [0.0, 1.7, 0.0]])
    weights = np.full((8, 2, 3), 1.0)
    out = cut_shadow_affinities(weights, depth, floor)
    # offsets (di, dj) in row-major order without (0, 0); pixel (0, 1): neighbours inside the
    # image are (0,0) 3 m, (0,2) 1 m, (1,0) 3 m, (1,1) missing, (1,2) 1 m; links to 1 m cut
    offsets = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if (di, dj) != (0, 0)]
    cut = {(0, 1), (1, 1)}
    for k, off in enumerate(offsets):
        assert (out[k, 0, 1] == 0) == (off in cut), off
    assert out[:, 0, 1].sum() == pytest.approx(1.0)
    np.testing.assert_array_equal(out[:, :, 0], weights[:, :, 0])  # no floor: unchanged


# -- against slow obvious implementations --------------------------------------------------------------
def _direct_floor(depth, guide, min_ratio=1.1, max_width_factor=2.5, colour_margin=0.25):
    """The shadow rule run by run, row by row."""
    h, w = depth.shape
    out = np.zeros((h, w))
    for y in range(h):
        x = 0
        while x < w:
            if np.isfinite(depth[y, x]):
                x += 1
                continue
            start = x
            while x < w and not np.isfinite(depth[y, x]):
                x += 1
            lx, rx = start - 1, x  # the measured ends of the run
            if lx < 0 or rx >= w:
                continue
            zl, zr = float(depth[y, lx]), float(depth[y, rx])
            if not (zl > min_ratio * zr and rx - lx - 1 <= max_width_factor * SHADOW_FOCAL_BASELINE * (1 / zr - 1 / zl)):
                continue
            for px in range(start, x):
                dl = sum((float(guide[c, y, px]) - float(guide[c, y, lx])) ** 2 for c in range(3))
                dr = sum((float(guide[c, y, px]) - float(guide[c, y, rx])) ** 2 for c in range(3))
                if dl <= colour_margin * dr:
                    out[y, px] = math.sqrt(zl * zr)
    return out


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(1, 12), st.integers(2, 40), st.integers(0, 2**31 - 1))
def test_floor_matches_the_run_by_run_rule(h, w, seed):
    rng = np.random.default_rng(seed)
    depth = rng.choice([0.8, 1.0, 2.5, 4.0], (h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.5] = np.nan
    guide = rng.choice([0.1, 0.9], (3, h, w)).astype(np.float32)
    np.testing.assert_allclose(projector_shadow_floor(depth, guide), _direct_floor(depth, guide), rtol=1e-6)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(2, 12), st.integers(2, 12), st.integers(1, 5), st.integers(0, 2**31 - 1))
def test_floor_restricted_pass_matches_the_direct_weighted_mean(h, w, rad, seed):
    rng = np.random.default_rng(seed)
    values = rng.uniform(0.5, 8.0, (h, w)).astype(np.float32)
    guide = rng.random((3, h, w)).astype(np.float32)
    confidence = rng.choice([0.0, 0.02, 1.0], (h, w)).astype(np.float32)
    targets = rng.random((h, w)) < 0.6
    floor = np.where(rng.random((h, w)) < 0.5, rng.uniform(0.5, 8.0, (h, w)), 0).astype(np.float32)
    sigma_s, sigma_r = float(rng.uniform(1, 8)), float(rng.uniform(0.05, 0.5))
    ours = _refined_pass(values, guide, confidence, targets, sigma_s, sigma_r, rad, floor=floor)
    expected = np.full((h, w), np.nan)
    for y, x in zip(*np.nonzero(targets)):
        num = den = 0.0
        for qy in range(max(0, y - rad), min(h, y + rad + 1)):
            for qx in range(max(0, x - rad), min(w, x + rad + 1)):
                if values[qy, qx] < floor[y, x]:
                    continue
                d2 = sum((float(guide[c, qy, qx]) - float(guide[c, y, x])) ** 2 for c in range(3)) / 3
                wgt = (confidence[qy, qx] * math.exp(-((qy - y) ** 2 + (qx - x) ** 2) / (2 * sigma_s ** 2))
                       * math.exp(-d2 / (2 * sigma_r ** 2)))
                num += wgt * values[qy, qx]
                den += wgt
        if den > 0:
            expected[y, x] = num / den
    assert np.array_equal(np.isnan(ours), np.isnan(expected))
    np.testing.assert_allclose(ours[targets], expected[targets], rtol=2e-5, equal_nan=True)
