"""Support-inference components on hand-made scenes where the right answer is obvious."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nyud.baselines.features.sift import SiftCodebook, dense_sift
from nyud.baselines.geometry.scene import analyse_frame
from nyud.baselines.support import FURNITURE, GROUND, PROP, STRUCTURE
from nyud.baselines.support.classifiers import (
    BEHIND,
    BELOW,
    IS_GROUND_LABEL,
    NONE,
    TransitionPrior,
    support_design,
    support_targets,
)
from nyud.baselines.support.features import (
    N_PAIR,
    N_STRUCTURE,
    adjacency_matrix,
    below_regions,
    chi2,
    frame_features,
    normal_bins,
    normal_pyramid,
    surrounding_regions,
)
from nyud.baselines.support.labels import HIDDEN, region_truth
from nyud.baselines.support.rules import image_plane_rules, structure_class_rules
from nyud.baselines.toyscenes import default_boxes, render


@pytest.fixture(scope="module")
def toy():
    frame, ann, intr = render(default_boxes(), width=320, height=240, pitch_deg=10)
    truth = region_truth(ann)
    scene = analyse_frame(frame, intr)
    ff = frame_features(frame.rgb, truth.regions, scene)
    ids = {ann.names[k.label - 1] + str(k.instance): r + 1 for r, k in enumerate(truth.keys)}
    return frame, ann, truth, ff, ids


def test_region_truth_of_the_cup_table_scene(toy):
    _, _, truth, _, ids = toy
    assert truth.structure.tolist() == [GROUND, STRUCTURE, STRUCTURE, FURNITURE, PROP, PROP]
    assert truth.support[ids["floor1"]] == (0, 0)
    assert truth.support[ids["cup1"]] == (ids["table1"], 1)
    assert truth.support[ids["table1"]] == (ids["floor1"], 1)
    assert truth.support[ids["picture1"]] == (ids["wall1"], 2)


def test_feature_shapes_and_obvious_pair_features(toy):
    _, _, truth, ff, ids = toy
    n = truth.n_regions
    assert ff.structure.shape == (n, N_STRUCTURE) and ff.pair.shape == (n, n + 1, N_PAIR)
    assert np.isfinite(ff.structure).all() and np.isfinite(ff.pair).all()
    cup, table, floor = ids["cup1"] - 1, ids["table1"] - 1, ids["floor1"] - 1
    # G1: the cup's box touches the table's; G5/G6: it stands inside the table's footprint
    assert ff.pair[cup, table, 0] < 0.05 and ff.pair[cup, table, 1] < 0.05
    assert ff.pair[ids["picture1"] - 1, table, 0] > 0.3        # the picture hangs well above the table
    assert abs(ff.pair[cup, table, 3] - ff.pair[cup, table, 4]) < 0.05 and ff.pair[cup, table, 6] == 1.0 and ff.pair[cup, table, 7] == 1.0
    # the floor is a big horizontal region, the picture has no horizontal pixels
    assert ff.pair[cup, floor, 9] > 0.9
    assert ff.pair[ids["picture1"] - 1, cup, 11] == 0
    # E4: only the last column is the hidden region
    assert (ff.pair[:, n, 18] == 1).all() and (ff.pair[:, :n, 18] == 0).all()
    # N3: heights of the cup (Table 7.2)
    assert ff.structure[cup, 126] == pytest.approx(0.75, abs=0.03)
    assert ff.structure[cup, 127] == pytest.approx(0.87, abs=0.03)
    # C1: the colour histograms are distributions
    np.testing.assert_allclose(ff.structure[:, 0:10].sum(axis=1), 1.0, atol=1e-6)


def test_image_plane_relations_on_a_hand_made_map():
    #  1 1 1 1 1 1 1
    #  1 2 2 1 1 1 1
    #  1 2 2 1 1 1 1
    #  3 3 3 4 4 4 0
    #  5 5 5 5 5 5 5
    rm = np.array([[1] * 7, [1, 2, 2, 1, 1, 1, 1], [1, 2, 2, 1, 1, 1, 1], [3, 3, 3, 4, 4, 4, 0], [5] * 7])
    below = below_regions(rm, 5)
    # region 1's bottom edge: col 0 -> 3, cols 1-2 -> 2, cols 3-5 -> 4 (majority), col 6 -> 5
    # (the unlabelled pixel is skipped); region 5 has nothing below it
    assert below.tolist() == [4, 3, 5, 5, 0]
    adj = adjacency_matrix(rm, 5, reach=1)
    assert adj[0, 1] and adj[1, 2] and not adj[1, 4] and adj[2, 4] and not adj[0, 4]
    from nyud.baselines.geometry.regions3d import split_regions

    idx = split_regions(rm, 5)
    counts = np.bincount(rm.ravel(), minlength=6)[1:]
    sur = surrounding_regions(rm, idx, counts, ring=1, fraction=0.6)
    assert sur[1] == 1          # region 2 sits inside region 1
    assert sur[0] == 0          # the big region is surrounded by nobody


def test_normal_bins_and_pyramid():
    n = np.array([[0, 0, 1.0], [0, 0, -1.0], [0.9, 0.1, 0.0], [np.nan, 0, 0]])
    assert normal_bins(n).tolist() == [4, 5, 0, -1]
    bins = np.array([4, 4, 0, 1])
    rows = np.array([0, 0, 1, 1])
    cols = np.array([0, 1, 0, 1])
    pyr = normal_pyramid(bins, rows, cols, (0, 0, 1, 1))
    assert pyr.shape == (78,)
    assert pyr[:6].tolist() == [0.25, 0.25, 0, 0, 0.5, 0]          # level 0: whole region
    assert pyr[6:6 + 24].sum() == pytest.approx(1.0)                # level 1: 2x2 cells
    assert chi2(np.array([1.0, 0]), np.array([0, 1.0])) == 1.0


def test_support_targets_and_transition_prior(toy):
    _, _, truth, _, ids = toy
    n = truth.n_regions
    y = support_targets(truth)
    cup, table, floor, pic, wall = (ids[k] - 1 for k in ("cup1", "table1", "floor1", "picture1", "wall1"))
    assert y[cup, table] == BELOW and y[pic, wall] == BEHIND and y[floor, n] == IS_GROUND_LABEL
    assert y[cup, floor] == NONE and y[cup, cup] == 0
    assert (y[cup] == BELOW).sum() == 1
    prior = TransitionPrior(alpha=1.0)
    prior.add(truth)
    # from below: prop on furniture once, furniture on ground once, structure on ground twice
    assert prior.counts[0, PROP - 1, FURNITURE - 1] == 1
    assert prior.counts[0, STRUCTURE - 1, GROUND - 1] == 2
    assert prior.counts[1, PROP - 1, STRUCTURE - 1] == 1
    cost = prior.cost
    # psi_TC = -log((count + 1) / (row total + 4)) : (1 + 1) / (1 + 4)
    assert cost[0, PROP - 1, FURNITURE - 1] == pytest.approx(-np.log(2 / 5))
    np.testing.assert_allclose(np.exp(-cost).sum(axis=2), 1.0)


def test_support_design_appends_both_regions_features(toy):
    _, _, truth, ff, _ = toy
    hidden = np.full(N_STRUCTURE, 7.0)
    x = support_design(ff, hidden)
    n = truth.n_regions
    assert x.shape == (n, n + 1, N_PAIR + 2 * N_STRUCTURE)
    np.testing.assert_array_equal(x[2, 4, N_PAIR:N_PAIR + N_STRUCTURE], ff.structure[2])
    np.testing.assert_array_equal(x[2, 4, N_PAIR + N_STRUCTURE:], ff.structure[4])
    assert (x[:, n, N_PAIR + N_STRUCTURE:] == 7.0).all()


def test_image_plane_rules_on_the_cup_table_scene(toy):
    _, _, truth, ff, ids = toy
    floor_prob = (truth.structure == GROUND).astype(float)
    pred = dict(enumerate(image_plane_rules(ff, floor_prob), start=1))
    assert pred[ids["floor1"]] == (0, 0)
    assert pred[ids["cup1"]] == (ids["table1"], 1)
    assert pred[ids["table1"]] == (ids["floor1"], 1)
    assert pred[ids["picture1"]] == (ids["wall1"], 2)


def test_structure_class_rules_with_true_classes(toy):
    _, _, truth, ff, ids = toy
    pred = dict(enumerate(structure_class_rules(ff, truth.structure), start=1))
    assert pred[ids["floor1"]] == (0, 0)
    assert pred[ids["cup1"]] == (ids["table1"], 1)
    assert pred[ids["table1"]] == (ids["floor1"], 1)
    assert pred[ids["wall1"]] == (ids["floor1"], 1)
    # a prop on a wall: the rules put it on whatever is below it in the image, not the wall
    assert pred[ids["picture1"]][1] == 1
    # without any floor region, furniture falls back to the hidden floor
    no_floor = truth.structure.copy()
    no_floor[no_floor == GROUND] = FURNITURE
    assert structure_class_rules(ff, no_floor)[ids["table1"] - 1][0] in (HIDDEN, ids["floor1"])


def test_dense_sift_and_codebook_pooling():
    rng = np.random.default_rng(0)
    gray = rng.integers(0, 255, (64, 80)).astype(np.uint8)
    pos, desc = dense_sift(gray, step=8, size=16)
    assert desc.shape[1] == 128 and len(pos) == len(desc) > 0
    book = SiftCodebook.learn(desc, atoms=8, nonzero=2)
    assert book.atoms.shape == (8, 128)
    codes = book.encode(desc[:5])
    assert ((codes != 0).sum(axis=1) <= 2).all()
    owner = np.array([1, 1, 2, 2, 2])
    pooled = book.pool(owner, desc[:5], 3)
    np.testing.assert_allclose(np.linalg.norm(pooled[:2], axis=1), 1.0, rtol=1e-5)
    assert (pooled[2] == 0).all()                      # region 3 has no keypoints
    np.testing.assert_allclose(pooled[0] * np.linalg.norm(np.abs(codes[:2]).max(axis=0)),
                               np.abs(codes[:2]).max(axis=0), rtol=1e-5)


@pytest.mark.parametrize(("atoms", "nonzero"), [(64, 3), (1000, 3), (16, 5)])
def test_batched_omp_equals_scikit_learns_omp(atoms, nonzero):
    """The batched OMP codes equal scikit-learn's per-descriptor OMP (the obvious implementation)
    on random unit atoms and random SIFT-like descriptors: same atoms, same coefficients."""
    from sklearn.decomposition import sparse_encode

    from nyud.baselines.features.sift import _normalise

    rng = np.random.default_rng(atoms)
    d = rng.normal(size=(atoms, 128)).astype(np.float32)
    book = SiftCodebook(atoms=d / np.linalg.norm(d, axis=1, keepdims=True), nonzero=nonzero)
    desc = rng.integers(0, 256, size=(300, 128)).astype(np.uint8)
    expected = sparse_encode(_normalise(desc).astype(np.float64), book.atoms.astype(np.float64),
                             algorithm="omp", n_nonzero_coefs=nonzero)
    got = book.encode(desc)
    assert ((expected != 0) == (got != 0)).all()
    np.testing.assert_allclose(got, expected, atol=2e-6)


def _below_slow(rm: np.ndarray, n: int) -> list[int]:
    """Obvious version: walk down from every pixel whose next labelled pixel below is another region."""
    h, w = rm.shape
    votes = np.zeros((n + 1, n + 1), int)
    for c in range(w):
        for r in range(h):
            a = rm[r, c]
            if a == 0:
                continue
            for rr in range(r + 1, h):
                b = rm[rr, c]
                if b == 0:
                    continue
                if b != a:
                    votes[a, b] += 1
                break
    out = []
    for a in range(1, n + 1):
        out.append(int(votes[a].argmax()) if votes[a].max() > 0 else 0)
    return out


def _adjacent_slow(rm: np.ndarray, n: int, reach: int) -> np.ndarray:
    adj = np.zeros((n, n), bool)
    h, w = rm.shape
    for r in range(h):
        for c in range(w):
            for d in range(1, reach + 1):
                for rr, cc in ((r + d, c), (r, c + d)):
                    if rr < h and cc < w and rm[r, c] and rm[rr, cc] and rm[r, c] != rm[rr, cc]:
                        adj[rm[r, c] - 1, rm[rr, cc] - 1] = adj[rm[rr, cc] - 1, rm[r, c] - 1] = True
    return adj


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 1_000_000), st.integers(1, 6))
def test_image_plane_relations_match_slow_versions(seed, n):
    rng = np.random.default_rng(seed)
    # blocky random maps: upsampled random labels (with unlabelled gaps)
    small = rng.integers(0, n + 1, (4, 5))
    rm = np.kron(small, np.ones((3, 2), int))
    assert below_regions(rm, n).tolist() == _below_slow(rm, n)
    np.testing.assert_array_equal(adjacency_matrix(rm, n, reach=2), _adjacent_slow(rm, n, 2))


def test_feature_cache_key_covers_the_seed_and_the_whole_camera(toy):
    from dataclasses import replace

    from nyud.baselines.support.methods import SupportLP
    from nyud.camera import CameraParams

    frame, _, truth, _, _ = toy
    intr = render(default_boxes(), width=320, height=240, pitch_deg=10)[2]
    camera = CameraParams(rgb=intr, depth=intr)
    key = SupportLP().feature_cache_key(frame, camera, truth.regions)
    assert SupportLP().feature_cache_key(frame, camera, truth.regions) == key
    seeded = SupportLP(replace(SupportLP.Config(), seed=SupportLP.Config().seed + 1))
    assert seeded.feature_cache_key(frame, camera, truth.regions) != key
    turned = CameraParams(rgb=intr, depth=intr, rotation=np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]))
    assert SupportLP().feature_cache_key(frame, turned, truth.regions) != key
