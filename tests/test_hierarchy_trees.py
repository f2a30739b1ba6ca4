"""Segmentation-tree builders (baselines/hierarchy): merge loop vs brute force, tree invariants,
UCM nesting, biased trees containing the ground truth, height-1 ground-truth trees."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nyud.baselines.hierarchy import (
    biased_tree,
    check_tree,
    greedy_merge,
    ground_truth_tree,
    horizontal_cut,
    region_adjacency,
    stages,
    tree_from_levels,
    ucm_tree,
)
from nyud.baselines.hierarchy.merge import naive_greedy_merge
from nyud.baselines.hierarchy.trees import truncate
from nyud.baselines.hierarchy.ucm import mean_boundary_hierarchy, ucm_level_altitudes
from nyud.errors import ValidationError
from nyud.metrics.cub import SegmentationTree, coverage_upper_bound


@st.composite
def graphs(draw):
    n = draw(st.integers(2, 7))
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n)]
    chosen = draw(st.lists(st.sampled_from(pairs), min_size=1, max_size=len(pairs), unique=True))
    # distinct strengths so the merge order is unique
    values = draw(st.lists(st.integers(0, 10_000), min_size=len(chosen), max_size=len(chosen), unique=True))
    return n, np.array(chosen), np.array(values, float) / 10_000


@settings(max_examples=60, deadline=None)
@given(graphs(), st.floats(0.0, 1.0))
def test_greedy_merge_matches_brute_force_rescan(graph, threshold):
    n, edges, strength = graph
    fast = greedy_merge(n, edges, strength, threshold=threshold, linkage="max")
    slow = naive_greedy_merge(n, edges, strength, threshold=threshold)
    assert np.array_equal(fast.merges, slow.merges)
    assert np.allclose(fast.strengths, slow.strengths)


@settings(max_examples=40, deadline=None)
@given(graphs())
def test_merge_order_is_by_confidence(graph):
    n, edges, strength = graph
    history = greedy_merge(n, edges, strength, linkage="max")
    # max linkage: each merge is the weakest boundary left, so strengths never decrease
    assert np.all(np.diff(history.strengths) >= 0)
    assert history.strengths[0] == strength.min()
    a, b = history.merges[0]
    assert {int(a), int(b)} == set(edges[np.argmin(strength)].tolist())
    # the composite boundary of a merge is the max of its pieces: check against the leaves
    labels_before = np.arange(n)
    for t, (x, y) in enumerate(history.merges):
        leaves_x = _leaves_under(history, x)
        leaves_y = _leaves_under(history, y)
        between = [s for (u, v), s in zip(edges.tolist(), strength) if
                   (u in leaves_x and v in leaves_y) or (u in leaves_y and v in leaves_x)]
        assert history.strengths[t] == pytest.approx(max(between))
    assert labels_before.size == n


def _leaves_under(history, node):
    if node < history.n_leaves:
        return {int(node)}
    a, b = history.merges[node - history.n_leaves]
    return _leaves_under(history, a) | _leaves_under(history, b)


def test_threshold_stops_merging_and_blocked_edges_never_merge():
    edges = np.array([[0, 1], [1, 2], [2, 3]])
    strength = np.array([0.1, 0.5, 0.2])
    history = greedy_merge(4, edges, strength, threshold=0.3)
    assert history.labels().tolist() == [0, 0, 1, 1]
    blocked = greedy_merge(4, edges, strength, blocked=np.array([False, True, False]))
    assert blocked.labels().tolist() == [0, 0, 1, 1]
    mean = greedy_merge(4, edges, strength, lengths=np.array([1, 3, 1]), linkage="mean")
    assert horizontal_cut(mean, 0.2).tolist() == [0, 0, 1, 1]
    assert np.all(np.diff(mean.altitudes[mean.parent[:-1]] - mean.altitudes[:-1]) <= 1)  # defined


def test_tree_from_levels_invariants_and_dedup():
    fine = np.array([[0, 0, 1, 1], [2, 2, 3, 3]])
    mid = np.array([[0, 0, 1, 1], [0, 0, 1, 1]])
    same = mid.copy()  # a level repeating its predecessor adds no node
    tree, alt = tree_from_levels([fine, mid, same])
    check_tree(tree, stages(alt))
    assert tree.num_nodes == 4 + 2 + 1
    assert stages(alt)[tree.parent < 0].tolist() == [3]  # the root sits above the last level
    with pytest.raises(ValidationError):
        tree_from_levels([mid, fine])  # not nested


def test_check_tree_rejects_broken_trees():
    leaf = np.array([[0, 1]])
    with pytest.raises(ValidationError, match="single root"):
        check_tree(SegmentationTree(leaf, np.array([-1, -1])))
    with pytest.raises(ValidationError, match="strict"):
        check_tree(SegmentationTree(np.array([[0, 0]]), np.array([1, -1])))
    with pytest.raises(ValidationError, match="stages decrease"):
        check_tree(SegmentationTree(leaf, np.array([2, 2, -1])), np.array([0, 0, -1]) + np.array([0, 0, 0]))


def _scene(rng, h=40, w=56):
    gt = np.zeros((h, w), np.int64)
    gt[:, w // 2:] = 1
    gt[h // 2:, : w // 3] = 2
    gt[5:15, 35:50] = 3
    gt[30:, 40:] = 0  # unlabelled corner
    from nyud.baselines.features.boundaries import boundary_targets

    edge, _ = boundary_targets(gt + 1)
    prob = np.clip(0.05 + 0.6 * edge + 0.3 * rng.random((h, w)), 0, 1)
    return gt, prob


def test_ucm_tree_levels_nest_and_invariants_hold():
    rng = np.random.default_rng(0)
    gt, prob = _scene(rng)
    hierarchy = mean_boundary_hierarchy(prob)
    cuts = [hierarchy.cut(t) for t in (0.2, 0.4, 0.6)]
    for fine, coarse in zip(cuts, cuts[1:]):  # thresholding the UCM gives nested partitions
        pairs = np.unique(fine.ravel() * (coarse.max() + 1) + coarse.ravel())
        assert pairs.size == np.unique(fine).size
    tree, alt = ucm_tree(prob, hierarchy=hierarchy)
    check_tree(tree, stages(alt, ucm_level_altitudes()))
    child = np.flatnonzero(tree.parent >= 0)
    assert np.all(alt[tree.parent[child]] >= alt[child])


def test_ucm_levels_chosen_on_training_maps_give_the_asked_region_counts():
    """thresholds_for_regions: the mean region count of the training frames at each chosen level
    is the one asked for, counted directly on each frame's UCM cut."""
    from nyud.baselines.hierarchy.ucm import thresholds_for_regions

    rng = np.random.default_rng(4)
    hierarchies = [mean_boundary_hierarchy(_scene(rng)[1]) for _ in range(3)]
    targets = (40, 20, 10, 5)
    thresholds = thresholds_for_regions(hierarchies, targets)
    assert len(thresholds) == len(targets) and np.all(np.diff(thresholds) > 0)
    for t, target in zip(thresholds, targets):
        counts = [np.unique(h.cut(t)).size for h in hierarchies]
        assert abs(np.mean(counts) - target) <= 1.0, (t, counts, target)
    # (n_leaves, merge altitudes) by hand: two frames of 5 leaves; merges at 0.1..0.4 and 0.15..0.45
    hand = [(5, [0.1, 0.2, 0.3, 0.4]), (5, [0.15, 0.25, 0.35, 0.45])]
    # 3 regions on average = 2 merges a frame = the 4th smallest pooled altitude (0.25)
    assert thresholds_for_regions(hand, [3]) == (0.25,)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_biased_tree_contains_the_ground_truth(seed):
    rng = np.random.default_rng(seed)
    gt, prob = _scene(rng)
    prob = np.clip(prob + 0.3 * rng.random(prob.shape), 0, 1)  # boundaries that disagree with gt
    tree, alt = biased_tree(prob, gt, base_threshold=0.3)
    check_tree(tree, stages(alt))
    # a cut equals the ground truth: CUB 1 (unlabelled pixels are their own region)
    result = coverage_upper_bound(tree, gt + 1, target_void=None)
    assert result.weighted == pytest.approx(1.0)
    assert coverage_upper_bound(tree, gt).weighted == pytest.approx(1.0)
    # the plain UCM tree of the same map does not contain it
    plain, _ = ucm_tree(prob)
    assert coverage_upper_bound(plain, gt).weighted < 1.0


def test_ground_truth_tree_has_height_one():
    gt = np.array([[1, 1, 2], [0, 3, 3]])
    tree, alt = ground_truth_tree(gt)
    check_tree(tree, stages(alt))
    assert tree.num_nodes == 5 and int(np.sum(tree.parent < 0)) == 1
    assert coverage_upper_bound(tree, gt).weighted == pytest.approx(1.0)


def test_truncated_tree_is_the_forest_below_a_stage():
    fine = np.array([[0, 1, 2, 3]])
    tree, alt = tree_from_levels([fine, np.array([[0, 0, 1, 1]])])
    sub = truncate(tree, stages(alt), 1)
    assert sub.num_nodes == 6 and int(np.sum(sub.parent < 0)) == 2


def test_region_adjacency_counts_boundary_elements():
    labels = np.array([[0, 0, 1], [2, 2, 1]])
    adj = region_adjacency(labels)
    assert adj.edges.tolist() == [[0, 1], [0, 2], [1, 2]]
    assert adj.boundary_length().tolist() == [1, 2, 1]


def test_absorb_small_equals_the_edge_loop():
    """absorb_small's vectorised choice = the obvious loop over the edges (first weakest boundary,
    a large neighbour preferred), ties included (probabilities rounded to 0.1)."""
    from nyud.baselines.hierarchy.adjacency import region_adjacency, relabel_sequential
    from nyud.baselines.hierarchy.oversegment import absorb_small

    def by_loop(labels, prob, min_size):
        labels, n = relabel_sequential(labels)
        small = np.bincount(labels.ravel(), minlength=n) < min_size
        adj = region_adjacency(labels, n)
        target, best = np.arange(n), np.full(n, np.inf)
        for (a, b), s in zip(adj.edges.tolist(), adj.boundary_mean(prob).tolist()):
            for x, y in ((a, b), (b, a)):
                key = s + (10.0 if small[y] else 0.0)
                if small[x] and key < best[x]:
                    best[x], target[x] = key, y
        for _ in range(8):
            target = np.where(small[target], target[target], target)
        return relabel_sequential(target[labels])[0]

    rng = np.random.default_rng(0)
    for _ in range(10):
        labels = rng.integers(0, 60, (20, 25)).repeat(2, 0).repeat(2, 1)
        labels[rng.random(labels.shape) < 0.05] = rng.integers(60, 400)
        prob = np.round(rng.random(labels.shape), 1).astype(np.float32)
        assert np.array_equal(absorb_small(labels, prob, 6), by_loop(labels, prob, 6))
