"""Speed of global tree cutting (thesis section 5.9.4; figures in docs/global-tree-cut.md).

Trees of ~200 and ~2,000 regions over a 240x320 image: Voronoi leaves merged in rounds of
random adjacent matchings (a UCM-like tree of ~10 levels, every node with 2+ children), 20
classes, random unary and pairwise scores on the adjacent coexisting nodes, ~40 ground-truth
regions for the coverage loss. Per tree size, in the same run:

1. test-time inference with pairwise terms (eqs. 5.7-5.12): CP-SAT on the class-reduced
   program (ours, target median <= 0.5 s), beside SCIP on it and CP-SAT with the printed class
   variables (eqs. 5.8-5.10);
2. loss-augmented inference with the coverage loss (eqs. 5.17-5.21): CP-SAT (target median
   <= 2 s) beside SCIP;
3. without pairwise terms: the A.3 DP (target <= 10 ms) beside CP-SAT on the same problem.

Run: ``.venv/bin/python -m pytest -q -s bench/bench_tree_cut.py --benchmark-only``
"""

from __future__ import annotations

import statistics
import time

import numpy as np
import pytest
from scipy.spatial import cKDTree

from nyud.baselines.hierarchy.adjacency import region_adjacency
from nyud.baselines.hierarchy.trees import tree_from_levels
from nyud.baselines.inference.tree_cut import (
    TreeCutProblem,
    bottom_up_order,
    coverage_loss_block,
    solve_tree_cut,
    tree_cut_dp,
    tree_paths,
)
from nyud.baselines.segmentation.region_potentials import pair_features
from nyud.metrics.cub import node_overlaps

H, W = 240, 320
K = 20
SIZES = {200: 100, 2000: 1000}  # target nodes -> leaves
TRIALS = 3
LIMIT = 60.0  # seconds per solve; a stopped solve is reported, not hidden


def voronoi(rng, n):
    seeds = rng.integers(0, [H, W], size=(n, 2))
    pixels = np.indices((H, W)).reshape(2, -1).T
    return cKDTree(seeds).query(pixels)[1].reshape(H, W).astype(np.int64)


def random_tree(rng, leaves):
    levels = [voronoi(rng, leaves)]
    while levels[-1].max() > 0:
        lab = levels[-1]
        n = int(lab.max()) + 1
        adj = region_adjacency(lab, n)
        group = np.arange(n)
        used = np.zeros(n, bool)
        for a, b in rng.permutation(adj.edges):
            if not used[a] and not used[b] and rng.random() < 0.8:
                group[b] = a
                used[a] = used[b] = True
        _, nxt = np.unique(group, return_inverse=True)
        if nxt.max() == n - 1:  # nothing merged: merge everything
            nxt = np.zeros(n, np.int64)
        levels.append(nxt[lab])
    tree, altitudes = tree_from_levels(levels, list(range(len(levels))))
    return tree, altitudes


def case(nodes, seed=0):
    rng = np.random.default_rng(seed)
    tree, altitudes = random_tree(rng, SIZES[nodes])
    prob = rng.random((H, W))
    edges, _ = pair_features(tree, altitudes, prob)
    truth = voronoi(rng, 40) + 1
    _, gt_sizes, _, inter, iou = node_overlaps(tree, truth)
    r = tree.num_nodes
    problem = TreeCutProblem(tree.parent, rng.normal(size=r), rng.normal(size=(r, K)), edges,
                             0.5 * rng.normal(size=len(edges)))
    loss = coverage_loss_block(inter, iou, gt_sizes, total=float(gt_sizes.sum()))
    return tree, problem, loss


def timed(fn, trials=TRIALS):
    out = []
    result = None
    for _ in range(trials):
        t0 = time.perf_counter()
        result = fn()
        out.append(time.perf_counter() - t0)
    return statistics.median(out), result


@pytest.fixture(scope="module", params=sorted(SIZES))
def tree_case(request):
    return request.param, case(request.param)


def test_inference_with_pairwise_terms(benchmark, tree_case):
    nodes, (tree, problem, _) = tree_case
    paths = tree_paths(problem.parent)
    ours = benchmark.pedantic(lambda: solve_tree_cut(problem, solver="cp-sat", paths=paths,
                                                     time_limit=LIMIT), rounds=TRIALS, iterations=1)
    scip, s = timed(lambda: solve_tree_cut(problem, solver="scip", paths=paths, time_limit=LIMIT), 1)
    med = benchmark.stats.stats.median
    extra = ""
    if nodes <= 200:  # the printed formulation with 20 class variables per node: small trees only
        full, f = timed(lambda: solve_tree_cut(problem, solver="cp-sat", reduce_classes=False,
                                               paths=paths, time_limit=LIMIT), 1)
        extra = f"; CP-SAT with class variables {full:.3f} s ({f.status})"
        if f.status == ours.status == "optimal":
            assert ours.energy == pytest.approx(f.energy, abs=1e-6)
    if s.status == ours.status == "optimal":
        assert ours.energy == pytest.approx(s.energy, abs=1e-6)
    print(f"\n[tree cut R={tree.num_nodes} E={len(problem.edges)}] inference CP-SAT (class-reduced) "
          f"median {med:.3f} s ({ours.status}, gap {ours.bound - ours.energy:.3g}); SCIP {scip:.3f} s "
          f"({s.status}){extra}")


def test_loss_augmented_inference(benchmark, tree_case):
    from dataclasses import replace

    nodes, (tree, problem, loss) = tree_case
    aug = replace(problem, loss=loss)
    paths = tree_paths(problem.parent)
    ours = benchmark.pedantic(lambda: solve_tree_cut(aug, solver="cp-sat", paths=paths, time_limit=LIMIT),
                              rounds=TRIALS, iterations=1)
    scip, s = timed(lambda: solve_tree_cut(aug, solver="scip", paths=paths, time_limit=LIMIT), 1)
    med = benchmark.stats.stats.median
    if s.status == ours.status == "optimal":
        assert ours.energy == pytest.approx(s.energy, abs=1e-6)
    print(f"\n[tree cut R={tree.num_nodes} G={len(loss.candidates)} "
          f"o-vars={sum(len(c) for c in loss.candidates)}] loss-augmented CP-SAT median {med:.3f} s "
          f"({ours.status}, gap {ours.bound - ours.energy:.3g}); SCIP {scip:.3f} s ({s.status})")


def test_a3_dynamic_programme(benchmark, tree_case):
    nodes, (tree, problem, _) = tree_case
    unary = replace_pairs(problem)
    order = bottom_up_order(problem.parent)
    node_score, _ = unary.selected_score()  # the A.3 unary: θ^r + max_k θ^s
    dp = benchmark.pedantic(lambda: tree_cut_dp(unary.parent, node_score, order=order), rounds=50,
                            iterations=1)
    ilp, i = timed(lambda: solve_tree_cut(unary, solver="cp-sat"), 1)
    med = benchmark.stats.stats.median
    assert dp.energy + float(unary.unselected().sum()) == pytest.approx(i.energy, abs=1e-6)
    print(f"\n[tree cut R={tree.num_nodes}] A.3 DP median {1000 * med:.2f} ms; CP-SAT on the same "
          f"problem {ilp:.3f} s")


def replace_pairs(problem):
    from dataclasses import replace

    return replace(problem, edges=np.zeros((0, 2), np.int64), pair_score=np.zeros(0))
