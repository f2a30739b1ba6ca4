"""Tree-cut inference (baselines/inference/tree_cut.py): the ILP (CP-SAT, HiGHS, SCIP and the
GLOP branch and bound; with and without class variables) and the loss-augmented ILP against
brute force over cuts x classes of small random trees; the A.3 DP against the ILP; the coverage loss term against the metric."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nyud.baselines.inference.tree_cut import (
    TreeCutProblem,
    coverage_loss_block,
    dominated_regions,
    hamming_loss,
    loss_slack,
    solve_tree_cut,
    tree_cut_dp,
    with_hamming_loss,
)
from nyud.metrics.coverage import coverage_loss
from nyud.metrics.cub import SegmentationTree, coverage_upper_bound, node_overlaps


@st.composite
def pixel_trees(draw, max_leaves=5, shape=(3, 4)):
    n_leaves = draw(st.integers(1, max_leaves))
    cells = shape[0] * shape[1]
    leaf_map = np.array(draw(st.lists(st.integers(0, n_leaves - 1), min_size=cells, max_size=cells)))
    leaf_map = leaf_map.reshape(shape)
    parent = [-1] * n_leaves
    active = list(range(n_leaves))
    while len(active) > 1 and draw(st.integers(0, 4)) > 0:
        k = draw(st.integers(2, min(3, len(active))))
        picked = [active.pop(draw(st.integers(0, len(active) - 1))) for _ in range(k)]
        parent.append(-1)
        for p in picked:
            parent[p] = len(parent) - 1
        active.append(len(parent) - 1)
    return SegmentationTree(leaf_map, np.array(parent))


def all_cuts(parent, complete):
    children = {i: [] for i in range(len(parent))}
    for i, p in enumerate(parent):
        if p >= 0:
            children[int(p)].append(i)

    def cuts(node):
        options = [[node]] + ([] if complete else [[]])
        if children[node]:
            for combo in itertools.product(*(cuts(c) for c in children[node])):
                options.append([x for part in combo for x in part])
        return options

    result = [[]]
    for root in np.flatnonzero(np.asarray(parent) < 0):
        result = [a + b for a in result for b in cuts(int(root))]
    return result


def cut_image(tree, cut):
    out = np.full(tree.leaf_map.shape, -1)
    for node in cut:
        out[tree.region_map(node)] = node
    return out


def reference_score(tree, problem_arrays, cut, classes, gt=None, total=None):
    """Eq. 5.7 (+ eq. 5.16 via the metric on the cut's pixels), written out independently."""
    theta_r, theta_s, edges, theta_p = problem_arrays
    value = sum(theta_r[i] + theta_s[i, c - 1] for i, c in zip(cut, classes))
    on = set(cut)
    value += sum(theta_p[e] for e, (i, j) in enumerate(edges) if i in on and j in on)
    if gt is not None:
        normalize = "image" if total == gt.size else "target"
        value += coverage_loss(cut_image(tree, cut), gt, normalize=normalize, prediction_void=-1)
    return value


def brute_force(tree, arrays, complete, k, gt=None, total=None):
    best = -np.inf
    for cut in all_cuts(tree.parent, complete):
        for classes in itertools.product(range(1, k + 1), repeat=len(cut)):
            best = max(best, reference_score(tree, arrays, cut, classes, gt, total))
    return best


def random_problem(tree, draw, k, with_pairs):
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    r = tree.num_nodes
    theta_r = rng.normal(size=r).round(2)
    theta_s = rng.normal(size=(r, k)).round(2)
    pairs = [(i, j) for i in range(r) for j in range(i + 1, r)]
    edges = np.array([p for p in pairs if rng.random() < 0.4] if with_pairs else [],
                     dtype=np.int64).reshape(-1, 2)
    theta_p = rng.normal(size=len(edges)).round(2)
    return theta_r, theta_s, edges, theta_p


SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(tree=pixel_trees(), data=st.data(), complete=st.booleans())
def test_ilp_equals_brute_force_over_cuts_and_classes(tree, data, complete):
    k = data.draw(st.integers(1, 3))
    arrays = random_problem(tree, data.draw, k, with_pairs=True)
    problem = TreeCutProblem(tree.parent, arrays[0], arrays[1], arrays[2], arrays[3], complete=complete)
    oracle = brute_force(tree, arrays, complete, k)
    for solver, reduce in (("cp-sat", True), ("cp-sat", False), ("highs", True), ("highs", False),
                           ("scip", True), ("glop-bb", True)):
        result = solve_tree_cut(problem, solver=solver, reduce_classes=reduce)
        assert result.status == "optimal"
        assert result.energy == pytest.approx(oracle, abs=1e-9)  # direct evaluation = oracle
        cut = list(np.flatnonzero(result.labels))
        assert reference_score(tree, arrays, cut, result.labels[cut]) == pytest.approx(oracle, abs=1e-9)
        assert result.bound >= oracle - 1e-6  # sandwich: bound >= oracle = energy


def drawn_ground_truth(tree, draw):
    """A drawn ground-truth map over the tree's pixels (ids 0..3, 0 = unlabelled) and its
    ``node_overlaps``."""
    cells = tree.leaf_map.size
    gt = np.array(draw(st.lists(st.integers(0, 3), min_size=cells, max_size=cells)))
    gt = gt.reshape(tree.leaf_map.shape)
    return gt, node_overlaps(tree, gt)


@SETTINGS
@given(tree=pixel_trees(), data=st.data(), complete=st.booleans(), image_norm=st.booleans())
def test_loss_augmented_ilp_equals_brute_force(tree, data, complete, image_norm):
    k = data.draw(st.integers(1, 2))
    arrays = random_problem(tree, data.draw, k, with_pairs=data.draw(st.booleans()))
    gt, (gt_ids, gt_sizes, _, inter, iou) = drawn_ground_truth(tree, data.draw)
    if gt_ids.size == 0:
        return
    total = gt.size if image_norm else int(gt_sizes.sum())
    block = coverage_loss_block(inter, iou, gt_sizes, total=total)
    problem = TreeCutProblem(tree.parent, arrays[0], arrays[1], arrays[2], arrays[3],
                             complete=complete, loss=block)
    oracle = brute_force(tree, arrays, complete, k, gt, total)
    # (SCIP gets the same rows as HiGHS: its backend is checked in the test above)
    for solver in ("cp-sat", "highs", "glop-bb"):
        result = solve_tree_cut(problem, solver=solver)
        assert result.status == "optimal"
        assert result.energy == pytest.approx(oracle, abs=1e-9)


@SETTINGS
@given(tree=pixel_trees(max_leaves=6), data=st.data(), complete=st.booleans(), with_loss=st.booleans())
def test_dominated_regions_are_unselected_in_every_optimum(tree, data, complete, with_loss):
    arrays = random_problem(tree, data.draw, 1, with_pairs=True)
    gt = total = slack = None
    if with_loss:
        cells = tree.leaf_map.size
        gt = np.array(data.draw(st.lists(st.integers(0, 3), min_size=cells, max_size=cells)))
        gt = gt.reshape(tree.leaf_map.shape)
        gt_ids, gt_sizes, _, inter, iou = node_overlaps(tree, gt)
        if gt_ids.size == 0:
            return
        total = int(gt_sizes.sum())
        slack = loss_slack(coverage_loss_block(inter, iou, gt_sizes, total=total), tree.num_nodes, complete)
    theta_r, theta_s = arrays[0], arrays[1]
    off = dominated_regions(tree.parent, theta_r + theta_s[:, 0], arrays[2], arrays[3],
                            complete=complete, slack=slack)
    scores = {tuple(c): reference_score(tree, arrays, c, [1] * len(c), gt, total)
              for c in all_cuts(tree.parent, complete)}
    best = max(scores.values())
    for cut, value in scores.items():
        if value >= best - 1e-9:  # every optimal cut (ties included) avoids the fixed regions
            assert not off[list(cut)].any()


@SETTINGS
@given(tree=pixel_trees(max_leaves=6), data=st.data(), complete=st.booleans())
def test_dp_equals_ilp_without_pairwise_terms(tree, data, complete):
    k = data.draw(st.integers(1, 3))
    theta_r, theta_s, _, _ = random_problem(tree, data.draw, k, with_pairs=False)
    problem = TreeCutProblem(tree.parent, theta_r, theta_s, complete=complete)
    dp = solve_tree_cut(problem, solver="dp")
    ilp = solve_tree_cut(problem, solver="cp-sat")
    assert dp.energy == pytest.approx(ilp.energy, abs=1e-9)
    assert dp.bound == pytest.approx(dp.energy, abs=1e-9)  # the DP's value is its cut's score
    assert problem.is_cut(dp.labels > 0)


def test_dp_hand_example():
    """Root 4 over {2, 3}; 2 over leaves {0, 1}. Scores: leaves 1 + 1 beat node 2 (1.5), and the
    best of {0, 1, 3} (1 + 1 + 0.5) beats the root (2.4); at most one: negative leaves drop out."""
    parent = np.array([2, 2, 4, 4, -1])
    s = np.array([1.0, 1.0, 1.5, 0.5, 2.4])
    assert np.flatnonzero(tree_cut_dp(parent, s).labels).tolist() == [0, 1, 3]
    assert tree_cut_dp(parent, s).energy == pytest.approx(2.5)
    s2 = np.array([1.0, -1.0, 0.2, -0.5, 0.0])
    exact = tree_cut_dp(parent, s2)  # must cover leaf 3 (-0.5) and {0,1} or 2: 0.2 + -0.5 < 0
    assert np.flatnonzero(exact.labels).tolist() == [4]
    loose = tree_cut_dp(parent, s2, complete=False)  # nothing forced: leaf 0 alone
    assert np.flatnonzero(loose.labels).tolist() == [0]
    assert loose.energy == pytest.approx(1.0)


def test_surrogate_labels_equal_the_cub_cut_and_the_surrogate_loss():
    """Maximising −Δ_W1 with no model scores is the CUB programme: same cut, and the
    surrogate loss Δ_W2 = Δ_W1(y, ȳ) − Δ_W1(y, z) vanishes at z."""
    rng = np.random.default_rng(0)
    leaf_map = rng.integers(0, 6, (6, 8))
    tree = SegmentationTree(leaf_map, np.array([6, 6, 7, 7, 8, 8, 9, 9, 9, -1]))
    gt = np.zeros((6, 8), dtype=int)
    gt[:, :3], gt[:, 3:6], gt[:3, 6:] = 1, 2, 3
    cub = coverage_upper_bound(tree, gt)
    _, gt_sizes, _, inter, iou = node_overlaps(tree, gt)
    block = coverage_loss_block(inter, iou, gt_sizes, total=gt_sizes.sum())
    negated = type(block)(block.iou, -block.theta, -block.theta_none, block.candidates)
    zeros = np.zeros(tree.num_nodes)
    z = solve_tree_cut(TreeCutProblem(tree.parent, zeros, zeros[:, None], loss=negated))
    assert np.flatnonzero(z.labels).tolist() == cub.cut.tolist()
    assert -z.energy == pytest.approx(1.0 - cub.weighted, abs=1e-12)


def test_hamming_loss_augmentation_is_brute_force():
    parent = np.array([3, 3, 4, 4, -1])
    rng = np.random.default_rng(5)
    theta_r, theta_s = rng.normal(size=5), rng.normal(size=(5, 2))
    z = np.array([1, 2, 2, 0, 0])
    base = TreeCutProblem(parent, theta_r, theta_s)
    aug = with_hamming_loss(base, z)
    best = -np.inf
    for cut in all_cuts(parent, True):
        for classes in itertools.product((1, 2), repeat=len(cut)):
            labels = np.zeros(5, dtype=int)
            labels[cut] = classes
            best = max(best, base.score(labels) + hamming_loss(z, labels))
    result = solve_tree_cut(aug, solver="dp")
    assert result.energy == pytest.approx(best)
    assert hamming_loss(z, z) == 0.0 and hamming_loss(z, np.zeros(5)) == pytest.approx(3 / 5)


def test_a_failed_highs_solve_falls_back_to_cp_sat(monkeypatch):
    from ortools.linear_solver.python import model_builder as mb

    tree = SegmentationTree(np.array([[0, 1], [2, 3]]), np.array([4, 4, 5, 5, 6, 6, -1]))
    rng = np.random.default_rng(3)
    edges = np.array([[0, 1], [1, 2], [2, 3], [4, 5]])
    problem = TreeCutProblem(tree.parent, rng.normal(size=7), rng.normal(size=(7, 2)), edges,
                             rng.normal(size=4))
    expected = solve_tree_cut(problem, solver="cp-sat")
    monkeypatch.setattr(mb.Solver, "solve", lambda self, model: mb.SolveStatus.ABNORMAL)
    result = solve_tree_cut(problem, solver="highs")
    assert result.status == "optimal" and result.energy == pytest.approx(expected.energy, abs=1e-9)


@SETTINGS
@given(tree=pixel_trees(max_leaves=6), data=st.data())
def test_epigraph_form_equals_the_overlap_variables(tree, data):
    """Loss-augmented inference (complete cut, coverage loss): the epigraph rows of
    cut_program.sparse_form reach the optimum of eqs. 5.18-5.20 and of brute force."""
    from nyud.metrics.cut_program import CutProgram, _solve_mip, epigraph_applies, sparse_form

    arrays = random_problem(tree, data.draw, 1, with_pairs=data.draw(st.booleans()))
    gt, (gt_ids, gt_sizes, _, inter, iou) = drawn_ground_truth(tree, data.draw)
    if gt_ids.size == 0:
        return
    block = coverage_loss_block(inter, iou, gt_sizes, total=int(gt_sizes.sum()))
    s = arrays[0] + arrays[1][:, 0]
    paths = tuple(np.array(tree.path(int(leaf))) for leaf in tree.leaves)
    program = CutProgram(paths, tree.num_nodes, True, s, None, arrays[2], arrays[3], block)
    assert epigraph_applies(program)
    assert not epigraph_applies(CutProgram(paths, tree.num_nodes, False, s, None, arrays[2], arrays[3],
                                           block))  # incomplete cuts keep the o variables
    cub_theta = block.theta.max() - block.theta  # rises with the overlap: the CUB's direction
    if any(np.ptp(block.iou[g, c]) > 0 for g, c in enumerate(block.candidates) if c.size):
        cub = CutProgram(paths, tree.num_nodes, True, s, None, overlap=type(block)(
            block.iou, cub_theta, block.theta_none, block.candidates))
        assert not epigraph_applies(cub)
    oracle = brute_force(tree, arrays, True, 1, gt, int(gt_sizes.sum()))
    values = []
    for epigraph in (True, False):
        selected, _, _, status = _solve_mip(program, "highs", None,
                                            form=sparse_form(program, epigraph=epigraph))
        assert status == "optimal"
        values.append(program.objective(selected))
    assert values[0] == pytest.approx(oracle, abs=1e-9)
    assert values[1] == pytest.approx(oracle, abs=1e-9)


def test_work_limits_stop_the_solvers_deterministically():
    """A node limit (HiGHS) / deterministic time (CP-SAT) stops a hard solve at the same point
    on every run (not a wall-clock limit): the same cut, reported as not proven optimal."""
    rng = np.random.default_rng(1)
    n = 30  # a frustrated quadratic problem over 30 leaves of one root: HiGHS must branch
    parent = np.array([n] * n + [-1])
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < 0.5])
    problem = TreeCutProblem(parent, rng.normal(size=n + 1), np.zeros((n + 1, 1)), pairs,
                             rng.normal(size=len(pairs)), complete=False)
    exact = solve_tree_cut(problem, solver="highs", reduce_regions=False)
    assert exact.status == "optimal"
    runs = [solve_tree_cut(problem, solver=solver, reduce_regions=False, node_limit=0,
                           deterministic_time=1e-4) for solver in ("highs", "highs", "cp-sat")]
    for r in runs:
        assert r.status == "time_limit" and r.energy <= exact.energy + 1e-9
    assert np.array_equal(runs[0].labels, runs[1].labels)


def test_path_pair_rows_hold_at_every_cut_and_cut_off_the_half_point():
    """cut_program.path_pair_rows: every cut (complete or not) with p_ij = a_i a_j satisfies
    them (enumeration over a 7-node tree), and they forbid the LP's half point: two adjacent
    siblings at 1/2 with their parent at 1/2 and p = 0, which eq. 5.12 alone allows."""
    from nyud.metrics.cut_program import path_pair_rows

    # 0, 1 under 4; 2, 3 under 5; 4, 5 under 6 (root)
    parent = np.array([4, 4, 5, 5, 6, 6, -1])
    tree = SegmentationTree(np.array([[0, 1, 2, 3]]), parent)
    paths = tuple(np.array(tree.path(int(leaf))) for leaf in tree.leaves)
    edges = np.array([[0, 1], [1, 2], [2, 3], [4, 5], [1, 5], [4, 2], [0, 6]])  # (0, 6): nested
    n = parent.size
    row, col, val = path_pair_rows(paths, n, edges, n + np.arange(len(edges)))
    matrix = np.zeros((row.max() + 1, n + len(edges)))
    np.add.at(matrix, (row, col), val)
    assert matrix.shape[0] > 0
    for complete in (True, False):
        for cut in all_cuts(parent, complete):
            a = np.zeros(n)
            a[cut] = 1
            v = np.concatenate([a, a[edges[:, 0]] * a[edges[:, 1]]])
            assert np.all(matrix @ v <= 1 + 1e-12)
    a = np.zeros(n)
    a[[0, 1, 4]] = 0.5  # every path sums to 1
    a[[2, 3]] = 1.0
    assert all(a[path].sum() == 1 for path in paths)
    p = np.maximum(0.0, a[edges[:, 0]] + a[edges[:, 1]] - 1)  # the least p eq. 5.12 allows
    assert (matrix @ np.concatenate([a, p])).max() == pytest.approx(1.5)  # a_0 + a_1 - p_01 + a_4


@SETTINGS
@given(tree=pixel_trees(), data=st.data(), complete=st.booleans())
def test_branch_and_bound_handing_over_to_cp_sat_is_still_exact(tree, data, complete):
    """With a budget of one LP the GLOP branch and bound hands every program it has not proven
    to CP-SAT (from its incumbent): the result is still brute force's optimum, proven."""
    import nyud.metrics.cut_program as cut_program

    k = data.draw(st.integers(1, 2))
    arrays = random_problem(tree, data.draw, k, with_pairs=True)
    gt, (gt_ids, gt_sizes, _, inter, iou) = drawn_ground_truth(tree, data.draw)
    if gt_ids.size == 0:
        return
    block = coverage_loss_block(inter, iou, gt_sizes, total=int(gt_sizes.sum()))
    problem = TreeCutProblem(tree.parent, arrays[0], arrays[1], arrays[2], arrays[3],
                             complete=complete, loss=block)
    oracle = brute_force(tree, arrays, complete, k, gt, int(gt_sizes.sum()))
    budget = cut_program.BB_HANDOVER_NODES
    cut_program.BB_HANDOVER_NODES = 1
    try:
        result = solve_tree_cut(problem, solver="glop-bb", reduce_regions=False)
    finally:
        cut_program.BB_HANDOVER_NODES = budget
    assert result.status == "optimal" and result.info["solver"] in ("glop-bb", "glop-bb+cp-sat")
    assert result.energy == pytest.approx(oracle, abs=1e-9)
    assert result.bound >= oracle - 1e-6


def test_a_program_the_branch_and_bound_leaves_open_is_proven_by_cp_sat(monkeypatch):
    """A frustrated quadratic program whose root LP is fractional: with a one-LP budget the
    branch and bound hands it over ("glop-bb+cp-sat"), which reaches HiGHS's proven optimum."""
    import nyud.metrics.cut_program as cut_program

    rng = np.random.default_rng(1)
    n = 30
    parent = np.array([n] * n + [-1])
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < 0.5])
    problem = TreeCutProblem(parent, rng.normal(size=n + 1), np.zeros((n + 1, 1)), pairs,
                             rng.normal(size=len(pairs)), complete=False)
    exact = solve_tree_cut(problem, solver="highs", reduce_regions=False)
    monkeypatch.setattr(cut_program, "BB_HANDOVER_NODES", 1)
    handed = solve_tree_cut(problem, solver="glop-bb", reduce_regions=False)
    assert handed.info["solver"] == "glop-bb+cp-sat" and handed.status == "optimal"
    assert handed.energy == pytest.approx(exact.energy, abs=1e-9)
    # a node limit within the budget is the caller's work limit: no hand-over, not proven
    limited = solve_tree_cut(problem, solver="glop-bb", reduce_regions=False, node_limit=1)
    assert limited.info["solver"] == "glop-bb" and limited.status == "time_limit"
