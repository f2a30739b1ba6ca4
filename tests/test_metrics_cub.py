"""CUB: the integer program's optimum equals brute force over every cut of random small trees."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nyud.errors import ValidationError
from nyud.metrics.coverage import coverage_scores, surrogate_loss
from nyud.metrics.cub import CUBAccumulator, SegmentationTree, coverage_upper_bound


@st.composite
def trees(draw, max_leaves=6, shape=(4, 5)):
    """A random tree: random leaves over a small image, merged in random groups of 2-3."""
    n_leaves = draw(st.integers(1, max_leaves))
    leaf_map = np.array(draw(st.lists(st.integers(0, n_leaves - 1), min_size=shape[0] * shape[1],
                                      max_size=shape[0] * shape[1]))).reshape(shape)
    parent = [-1] * n_leaves
    active = list(range(n_leaves))
    while len(active) > 1 and draw(st.integers(0, 5)) > 0:  # sometimes a forest
        k = draw(st.integers(2, min(3, len(active))))
        picked = [active.pop(draw(st.integers(0, len(active) - 1))) for _ in range(k)]
        parent.append(-1)
        for p in picked:
            parent[p] = len(parent) - 1
        active.append(len(parent) - 1)
    return SegmentationTree(leaf_map, np.array(parent))


def all_cuts(tree, complete):
    """Every cut, by recursion: a node alone, or (incomplete) nothing, or a cut of each child."""
    children = {i: [] for i in range(tree.num_nodes)}
    for i, p in enumerate(tree.parent):
        if p >= 0:
            children[int(p)].append(i)

    def cuts(node):
        options = [[node]] + ([] if complete else [[]])
        if children[node]:
            for combo in itertools.product(*(cuts(c) for c in children[node])):
                options.append([x for part in combo for x in part])
        return options

    result = [[]]
    for root in np.flatnonzero(tree.parent < 0):
        result = [a + b for a in result for b in cuts(int(root))]
    return result


def cut_image(tree, cut):
    # the CUB's region image convention: node + 1, 0 = no region
    out = np.zeros(tree.leaf_map.shape, dtype=np.int64)
    for node in cut:
        out[tree.region_map(node)] = node + 1
    return out


def brute_force(tree, gt, complete, weighted=True):
    best = -1.0
    for cut in all_cuts(tree, complete):
        r = coverage_scores(cut_image(tree, cut), gt)
        best = max(best, r.weighted if weighted else r.unweighted)
    return best


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(trees(), st.data(), st.booleans(), st.booleans())
def test_optimum_equals_brute_force(tree, data, complete, weighted):
    gt = np.array(data.draw(st.lists(st.integers(0, 3), min_size=20, max_size=20))).reshape(4, 5)
    if not np.any(gt):
        gt[0, 0] = 1
    result = coverage_upper_bound(tree, gt, complete=complete, weighted=weighted)
    assert result.status == "OPTIMAL"
    # the vectorised paths (one climb per level) are the leaf-to-root walks, as sets
    walks = [sorted(tree.path(int(leaf))) for leaf in tree.leaves]
    assert [p.tolist() for p in tree.leaf_paths()] == walks
    assert result.score == pytest.approx(brute_force(tree, gt, complete, weighted), abs=1e-9)
    # the returned cut is a valid cut and reaches the returned score
    on_path = [sum(int(n in set(result.cut.tolist())) for n in tree.path(int(leaf)))
               for leaf in tree.leaves]
    assert all(c == 1 for c in on_path) if complete else all(c <= 1 for c in on_path)
    assert np.array_equal(result.cut_map, cut_image(tree, result.cut.tolist()))
    again = coverage_scores(result.cut_map, gt)
    assert again.weighted == result.weighted


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(trees(max_leaves=5), st.data())
def test_scip_agrees(tree, data):
    gt = np.array(data.draw(st.lists(st.integers(1, 3), min_size=20, max_size=20))).reshape(4, 5)
    a = coverage_upper_bound(tree, gt)
    b = coverage_upper_bound(tree, gt, solver="scip")
    assert b.score == pytest.approx(a.score, abs=1e-9)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(trees(max_leaves=6), st.data(), st.booleans())
def test_lp_relaxation_path_agrees_with_cp_sat_and_its_fallback(tree, data, weighted):
    # the default accepts the LP relaxation's cut only when it is integral and reaches the bound;
    # forcing the fallback (no relaxed value counts as integral) must give the same optimum
    import nyud.metrics.cut_program as cut_program

    gt = np.array(data.draw(st.lists(st.integers(0, 3), min_size=20, max_size=20))).reshape(4, 5)
    gt[0, 0] = 1
    lp = coverage_upper_bound(tree, gt, weighted=weighted)
    exact = coverage_upper_bound(tree, gt, weighted=weighted, solver="cp-sat")
    saved = cut_program._INTEGRAL_TOLERANCE
    cut_program._INTEGRAL_TOLERANCE = -1.0
    try:
        fallback = coverage_upper_bound(tree, gt, weighted=weighted)
    finally:
        cut_program._INTEGRAL_TOLERANCE = saved
    assert lp.status == fallback.status == "OPTIMAL"
    assert lp.score == pytest.approx(exact.score, abs=1e-9)
    assert fallback.score == pytest.approx(exact.score, abs=1e-9)


def test_hand_built_tree_and_surrogate_loss():
    # leaves 0 | 1 | 2 over a 1x6 image; node 3 = {0, 1}; node 4 = root {0, 1, 2}
    leaf_map = np.array([[0, 0, 1, 1, 2, 2]])
    tree = SegmentationTree(leaf_map, np.array([3, 3, 4, 4, -1]))
    gt = np.array([[1, 1, 1, 1, 2, 2]])
    r = coverage_upper_bound(tree, gt)
    assert r.cut.tolist() == [2, 3] and r.weighted == 1.0
    assert r.best_region.tolist() == [3, 2]
    assert surrogate_loss(r.cut_map, gt, r.cut_map) == 0.0
    assert surrogate_loss(np.zeros_like(gt), gt, r.cut_map) > 0
    # incomplete cuts may leave pixels out, and are never worse than complete ones
    gt2 = np.array([[1, 1, 0, 0, 0, 0]])
    inc = coverage_upper_bound(tree, gt2, complete=False)
    assert inc.score == 1.0 and 0 not in inc.cut_map[0, :2]


def test_surrogate_loss_when_node_0_is_in_the_optimal_cut():
    # node 0 is the leaf {pixels 0-1}, and it is in the best cut: {0, 3}
    leaf_map = np.array([[0, 0, 1, 1, 2, 2]])
    tree = SegmentationTree(leaf_map, np.array([4, 3, 3, 4, -1]))
    gt = np.array([[1, 1, 2, 2, 2, 2]])
    r = coverage_upper_bound(tree, gt)
    assert r.cut.tolist() == [0, 3] and r.weighted == 1.0
    assert r.cut_map.tolist() == [[1, 1, 4, 4, 4, 4]]
    # a perfect prediction (any ids) has surrogate loss 0, never negative (eq. 5.22)
    perfect = np.array([[7, 7, 9, 9, 9, 9]])
    assert surrogate_loss(perfect, gt, r.cut_map) == 0.0
    assert surrogate_loss(r.cut_map, gt, r.cut_map) == 0.0
    # eq. 5.16 by hand for the root alone: region 1 (2 px) overlaps 2/6, region 2 4/6
    root = np.ones_like(gt)
    by_hand = (2 * (1 - 2 / 6) + 4 * (1 - 4 / 6)) / 6
    assert surrogate_loss(root, gt, r.cut_map, normalize="image") == pytest.approx(by_hand)


def test_from_levels_and_validation():
    fine = np.array([[1, 2, 3, 4]])
    mid = np.array([[1, 1, 3, 4]])
    coarse = np.array([[0, 0, 0, 0]])
    tree = SegmentationTree.from_levels([fine, mid, mid.copy(), coarse])
    # 4 leaves, {1,2}, root; the duplicate mid level and single-child copies are merged away
    assert tree.num_nodes == 6
    assert coverage_upper_bound(tree, np.array([[5, 5, 6, 7]])).weighted == 1.0
    with pytest.raises(ValidationError, match="nested"):
        SegmentationTree.from_levels([np.array([[1, 2]]), np.array([[1, 1]]), np.array([[1, 2]])])
    with pytest.raises(ValidationError, match="cycle"):
        SegmentationTree(np.array([[0]]), np.array([1, 2, 1]))
    with pytest.raises(ValidationError, match="children"):
        SegmentationTree(np.array([[1]]), np.array([1, -1]))


def test_accumulator_mean_and_merge():
    leaf_map = np.array([[0, 0, 1, 1, 2, 2]])
    tree = SegmentationTree(leaf_map, np.array([3, 3, 4, 4, -1]))
    gts = [np.array([[1, 1, 1, 1, 2, 2]]), np.array([[1, 2, 2, 2, 2, 2]]), np.array([[0, 0, 0, 0, 0, 0]])]
    whole, a, b = CUBAccumulator(), CUBAccumulator(), CUBAccumulator()
    scores, unweighted = [], []
    for k, gt in enumerate(gts):
        w, u = whole.update(tree, gt)
        (a if k % 2 else b).update(tree, gt)
        if w.gt_ids.size:
            scores.append(brute_force(tree, gt, True, True))
            unweighted.append(brute_force(tree, gt, True, False))
    out = whole.compute()
    assert out["images"] == 2 and out["weighted_cub"] == pytest.approx(np.mean(scores))
    # the unweighted CUB is its own optimum, not the unweighted coverage of the weighted cut
    assert out["unweighted_cub"] == pytest.approx(np.mean(unweighted))
    assert out["images_not_optimal"] == 0
    assert a.merge(b).compute() == out


def test_accumulator_never_averages_a_merely_feasible_cut_as_the_optimum():
    import dataclasses

    leaf_map = np.array([[0, 0, 1, 1, 2, 2]])
    tree = SegmentationTree(leaf_map, np.array([3, 3, 4, 4, -1]))
    gt = np.array([[1, 1, 1, 1, 2, 2]])
    acc = CUBAccumulator()
    w, u = acc.update(tree, gt)
    stopped = dataclasses.replace(w, status="FEASIBLE")  # what a time limit returns
    acc.add(stopped, u)
    out = acc.compute()
    assert "weighted_cub" not in out and out["images_not_optimal"] == 1
    assert out["weighted_cub_lower_bound"] == pytest.approx(w.score)
