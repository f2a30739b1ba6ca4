"""Speed of global tree cutting (thesis section 5.9.4; figures in docs/global-tree-cut.md).

Two kinds of trees of ~200 and ~2,000 regions, 20 classes:

- ``random``: a 240x320 image of Voronoi leaves merged in rounds of random adjacent matchings
  (a UCM-like tree of ~10 levels), random unary scores and random pairwise scores of both signs
  (N(0, 0.5)) on the adjacent coexisting nodes, ~40 ground-truth regions for the coverage loss:
  a frustrated stress case, harder than learned potentials;
- ``learned``: real trees and potentials, when ``bench/data/tree_cut_cases.npz`` is present
  (``bench/make_tree_cut_cases.py`` writes it from trained models; see its docstring).

Per case, in the same run (``solve_tree_cut(solver="auto")`` is ours: the exact reduction of
``dominated_regions``, then CP-SAT for inference and HiGHS for loss-augmented inference):

1. test-time inference with pairwise terms (eqs. 5.7-5.12): ours (target median <= 0.5 s),
   beside HiGHS on the same reduced program and the obvious implementation, CP-SAT on the whole
   program built term by term (the previous default);
2. loss-augmented inference with the coverage loss (eqs. 5.17-5.21): ours (target median
   <= 2 s) beside CP-SAT on the reduced program and CP-SAT on the whole one;
3. without pairwise terms: the A.3 DP (target <= 10 ms) beside HiGHS on the same problem.

Times are process CPU seconds (``time.process_time``: the machine is shared) and every solve is
exact unless its status says ``time_limit``.

Run: ``.venv/bin/python -m pytest -q -s bench/bench_tree_cut.py --benchmark-only``
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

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


CASES_FILE = Path(__file__).parent / "data" / "tree_cut_cases.npz"


def learned_cases() -> list[tuple[str, TreeCutProblem, object]]:
    """The stored real problems (``make_tree_cut_cases.py``), or none."""
    if not CASES_FILE.exists():
        return []
    data = np.load(CASES_FILE, allow_pickle=False)
    out = []
    for name in sorted({k.split("/")[0] for k in data.files}):
        def get(key, name=name):
            return data[f"{name}/{key}"]

        problem = TreeCutProblem(get("parent"), get("region").astype(np.float64),
                                 get("classes").astype(np.float64), get("edges"),
                                 get("pair").astype(np.float64))
        inter = get("inter").astype(np.float64)
        loss = coverage_loss_block(inter, get("iou").astype(np.float64), get("gt_sizes"),
                                   total=float(get("gt_sizes").sum()))
        out.append((f"learned {name}", problem, loss))
    return out


def all_cases():
    out = []
    for nodes in sorted(SIZES):
        _, problem, loss = case(nodes)
        out.append((f"random R={problem.num_nodes}", problem, loss))
    return out + learned_cases()


CASES = all_cases()


def cpu_timed(fn, trials=TRIALS):
    """Median CPU seconds of ``trials`` calls (``time.process_time``) and the last result."""
    out = []
    result = None
    for _ in range(trials):
        t0 = time.process_time()
        result = fn()
        out.append(time.process_time() - t0)
    return statistics.median(out), result


@pytest.fixture(scope="module", params=range(len(CASES)), ids=[c[0] for c in CASES])
def tree_case(request):
    return CASES[request.param]


def _warm_up():
    # the first HiGHS solve of a process loads the library (~0.5 s): not part of a solve
    _, problem, _ = case(200)
    solve_tree_cut(problem, solver="highs")


@pytest.mark.benchmark(timer=time.process_time)
def test_inference_with_pairwise_terms(benchmark, tree_case):
    name, problem, _ = tree_case
    _warm_up()
    paths = tree_paths(problem.parent)
    ours = benchmark.pedantic(lambda: solve_tree_cut(problem, solver="auto", paths=paths,
                                                     time_limit=LIMIT), rounds=TRIALS, iterations=1)
    med = benchmark.stats.stats.median
    other, o = cpu_timed(lambda: solve_tree_cut(problem, solver="highs", paths=paths, time_limit=LIMIT), 1)
    plain, c = cpu_timed(lambda: solve_tree_cut(problem, solver="cp-sat", reduce_regions=False, paths=paths,
                                                time_limit=LIMIT), 1)
    for r in (o, c):
        if r.status == ours.status == "optimal":
            assert ours.energy == pytest.approx(r.energy, abs=1e-6)
    print(f"\n[tree cut {name}, R={problem.num_nodes}, E={len(problem.edges)}] inference: ours "
          f"({ours.info['solver']}, {ours.info['fixed_off']} regions fixed) median {med:.3f} CPU s "
          f"({ours.status}); HiGHS {other:.3f} CPU s ({o.status}); unreduced CP-SAT {plain:.3f} CPU s "
          f"({c.status}); target <= 0.5 s")


@pytest.mark.benchmark(timer=time.process_time)
def test_loss_augmented_inference(benchmark, tree_case):
    from dataclasses import replace

    name, problem, loss = tree_case
    _warm_up()
    aug = replace(problem, loss=loss)
    paths = tree_paths(problem.parent)
    ours = benchmark.pedantic(lambda: solve_tree_cut(aug, solver="auto", paths=paths, time_limit=LIMIT),
                              rounds=TRIALS, iterations=1)
    med = benchmark.stats.stats.median
    other, o = cpu_timed(lambda: solve_tree_cut(aug, solver="cp-sat", paths=paths, time_limit=LIMIT), 1)
    plain, c = cpu_timed(lambda: solve_tree_cut(aug, solver="cp-sat", reduce_regions=False, paths=paths,
                                                time_limit=LIMIT), 1)
    for r in (o, c):
        if r.status == ours.status == "optimal":
            assert ours.energy == pytest.approx(r.energy, abs=1e-6)
    print(f"\n[tree cut {name}, R={problem.num_nodes}, G={len(loss.candidates)}, "
          f"o-vars={sum(len(c) for c in loss.candidates)}] loss-augmented: ours ({ours.info['solver']}, "
          f"{ours.info['fixed_off']} regions fixed) median {med:.3f} CPU s ({ours.status}); CP-SAT "
          f"{other:.3f} CPU s ({o.status}); unreduced CP-SAT {plain:.3f} CPU s ({c.status}); target <= 2 s")


@pytest.mark.benchmark(timer=time.process_time)
def test_a3_dynamic_programme(benchmark, tree_case):
    name, problem, _ = tree_case
    _warm_up()
    unary = replace_pairs(problem)
    order = bottom_up_order(problem.parent)
    node_score, _ = unary.selected_score()  # the A.3 unary: θ^r + max_k θ^s
    dp = benchmark.pedantic(lambda: tree_cut_dp(unary.parent, node_score, order=order), rounds=50,
                            iterations=1)
    ilp, i = cpu_timed(lambda: solve_tree_cut(unary, solver="highs"), 1)
    med = benchmark.stats.stats.median
    assert dp.energy + float(unary.unselected().sum()) == pytest.approx(i.energy, abs=1e-6)
    print(f"\n[tree cut {name}, R={problem.num_nodes}] A.3 DP median {1000 * med:.2f} CPU ms; HiGHS on "
          f"the same problem {ilp:.3f} CPU s; target <= 10 ms")


def replace_pairs(problem):
    from dataclasses import replace

    return replace(problem, edges=np.zeros((0, 2), np.int64), pair_score=np.zeros(0))
