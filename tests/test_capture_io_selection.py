"""Frame selection: every k seconds, NYU V2 distinct viewpoints, blur rejection, labelled."""

from __future__ import annotations

import itertools

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nyud.capture import selection as sel
from nyud.errors import UserError


def test_select_every_hand_case():
    assert sel.select_every([0.0, 0.9, 2.0, 2.5, 4.1, 5.0], 2.0) == [0, 2, 4]
    assert sel.select_every([], 2.0) == []
    assert sel.select_every([5.0, 5.0, 5.0], 0.5) == [0]
    with pytest.raises(UserError):
        sel.select_every([1.0], 0)


def test_sharpness_hand_computed():
    img = np.zeros((5, 5), np.uint8)
    img[2, 2] = 1
    # Laplacian: -4 at the centre, +1 at its 4 neighbours, 0 elsewhere; mean 0
    assert sel.sharpness(img) == pytest.approx((16 + 4) / 25)


def test_blur_lowers_sharpness_and_is_rejected():
    rng = np.random.default_rng(0)
    sharp = (rng.random((120, 160, 3)) * 255).astype(np.uint8)
    sharp = cv2.resize(sharp[::4, ::4], (160, 120), interpolation=cv2.INTER_NEAREST)
    blurred = cv2.GaussianBlur(sharp, (0, 0), 3)
    scores = [sel.sharpness(sharp), sel.sharpness(sharp), sel.sharpness(blurred)]
    assert scores[2] < 0.2 * scores[0]
    assert sel.sharp_mask(scores).tolist() == [True, True, False]
    assert sel.sharp_mask(scores, relative=None, absolute=scores[0] + 1).tolist() == [False] * 3
    assert sel.sharp_mask([], relative=0.5).tolist() == []


def test_farthest_point_hand_case():
    x = np.array([[0.0], [1.0], [2.0], [10.0]])
    dist = sel.descriptor_distances(x)
    # total distances 13, 11, 11, 27 -> start at 10; farthest from it is 0; then 2 (min dist 2)
    assert sel.farthest_point_order(dist, 3) == [3, 0, 2]
    assert sel.select_distinct_viewpoints(x, 2) == [0, 3]
    assert sel.select_distinct_viewpoints(x, 10) == [0, 1, 2, 3]
    assert sel.select_distinct_viewpoints(np.zeros((0, 4)), 3) == []


def _min_pairwise(dist, idx):
    return min(dist[i, j] for i, j in itertools.combinations(idx, 2))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(-50, 50), st.integers(-50, 50)), min_size=3, max_size=8,
                unique=True))
def test_greedy_is_within_factor_two_of_brute_force(points):
    """Greedy max-min dispersion is a 2-approximation of the exhaustive optimum."""
    x = np.array(points, float)
    dist = sel.descriptor_distances(x)
    chosen = sel.select_distinct_viewpoints(x, 3)
    assert len(chosen) == 3 and len(set(chosen)) == 3
    best = max(_min_pairwise(dist, c) for c in itertools.combinations(range(len(x)), 3))
    assert _min_pairwise(dist, chosen) >= best / 2 - 1e-9


def test_viewpoint_descriptor_separates_views():
    rng = np.random.default_rng(1)

    def texture(seed):
        g = np.random.default_rng(seed)
        return cv2.resize((g.random((12, 16, 3)) * 255).astype(np.uint8), (160, 120))

    view_a, view_b = texture(10), texture(11)
    frames = [view_a, np.clip(view_a + rng.normal(0, 3, view_a.shape), 0, 255).astype(np.uint8),
              (view_a * 0.7).astype(np.uint8), view_b]
    desc = np.stack([sel.viewpoint_descriptor(f) for f in frames])
    # exposure change (x0.7) and noise do not count: a second view must be picked as distinct
    chosen = sel.select_distinct_viewpoints(desc, 2)
    assert 3 in chosen and len(chosen) == 2
    depth = np.full((120, 160), np.nan, np.float32)
    depth[:, 80:] = 2.0
    depth[:, :80] = 1.0
    with_depth = sel.viewpoint_descriptor(view_a, depth)
    assert with_depth.shape == (2 * 32 * 24,) and np.isfinite(with_depth).all()


def test_select_labelled(tmp_path):
    (tmp_path / "kitchen_0001").mkdir()
    (tmp_path / "kitchen_0001" / "d-2.0-1.xml").write_text("<annotation/>")
    (tmp_path / "kitchen_0001" / "d-3.0-1.jpg").write_text("")
    stems = ["d-1.0-1", "d-2.0-1", "d-3.0-1"]
    assert sel.select_labelled("kitchen_0001", stems, tmp_path) == [1]
    assert sel.select_labelled("other_0001", stems, tmp_path) == []


def test_parse_policy(tmp_path):
    assert sel.parse_policy("all").kind == "all"
    assert sel.parse_policy("every:2.5").period == 2.5
    assert sel.parse_policy("nyu-v2").count == 3
    assert sel.parse_policy("nyu-v2:2", reject_blur=0.5).needs_images
    pol = sel.parse_policy(f"labelled:{tmp_path}")
    assert pol.kind == "labelled" and pol.folder == tmp_path
    for bad in ("every:0", "every:x", "nyu-v2:0", "labelled:/nonexistent/x", "sometimes"):
        with pytest.raises(UserError):
            sel.parse_policy(bad)
    with pytest.raises(UserError):
        sel.parse_policy(f"labelled:{tmp_path}", reject_blur=0.5)


@pytest.mark.slow
def test_distinct_viewpoints_on_synthetic_capture_spread_true_poses(tmp_path):
    """On a generated scene the image-descriptor choice spreads the TRUE camera rotations almost
    as well as the exhaustive best triple, and far better than random triples."""
    import json

    from nyud.camera import CameraParams
    from nyud.capture.extract import ExtractOptions, plan_scene
    from nyud.capture.reader import scan_scene
    from nyud.synth.generator import SynthConfig, generate_scene, scene_specs

    config = SynthConfig(scenes=1, seed=3, duration=1.0, labelled_per_scene=0, calibration_views=0)
    spec = scene_specs(config)[0]
    generate_scene(spec, tmp_path, config)
    scene = tmp_path / "scenes" / spec.scene_id
    poses = json.loads((tmp_path / "truth" / spec.scene_id / "poses.json").read_text())

    def angle(a, b):
        ra, rb = np.array(poses[a]["rotation"]), np.array(poses[b]["rotation"])
        return np.degrees(np.arccos(np.clip((np.trace(ra @ rb.T) - 1) / 2, -1, 1)))

    def spread(names):
        return min(angle(a, b) for a, b in itertools.combinations(names, 2))

    scan = scan_scene(scene)
    cam = CameraParams.nyu_v2()
    chosen, _ = plan_scene(scan, ExtractOptions(camera=cam, policy=sel.parse_policy("nyu-v2:3")))
    every, _ = plan_scene(scan, ExtractOptions(camera=cam))
    names = [f.depth for f in every]
    best = max(spread(c) for c in itertools.combinations(names, 3))
    rng = np.random.default_rng(0)
    random_mean = np.mean([spread(list(rng.choice(names, 3, replace=False))) for _ in range(200)])
    got = spread([f.depth for f in chosen])
    assert len(chosen) == 3
    assert got >= 0.6 * best and got >= 2 * random_mean, (got, best, random_mean)
