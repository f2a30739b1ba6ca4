"""Speed of chapter 5's segmentation trees (issue 15 targets, one core), each beside the obvious
alternative:

- boundary map + oversegmentation + greedy tree on a 640x480 frame (target <= 2 s): the whole
  per-frame path (geometry pass, local cues, boundary classifier, watershed + plane split, five
  stages of Table 5.1 features + boosted scores + merging, tree); beside it the merge loop alone,
  heap-based (:func:`greedy_merge`) against the obvious rescan-every-edge loop;
- UCM tree (target <= 1 s): higra's mean-boundary hierarchy + nine thresholds, against
  scikit-image's ``merge_hierarchical`` (RAG of mean boundary, one run per threshold);
- CUB of a 200-2,000-node tree (target: median <= 0.2 s): CP-SAT (default) against SCIP.

Run: ``.venv/bin/python -m pytest -q -s bench/bench_segmentation.py --benchmark-only``
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from nyud.baselines.hierarchy.adjacency import region_adjacency
from nyud.baselines.hierarchy.merge import greedy_merge, naive_greedy_merge
from nyud.baselines.hierarchy.trees import tree_from_levels
from nyud.baselines.hierarchy.ucm import mean_boundary_hierarchy, ucm_tree
from nyud.baselines.interface import Sample, TrainingSet
from nyud.baselines.segmentation.methods import GreedyRGBDTree, SegmentationConfig
from nyud.baselines.segmentation.pipeline import frame_arrays, frame_inputs
from nyud.baselines.toyscenes import VOCABULARY, random_scene, render
from nyud.metrics.cub import coverage_upper_bound
from nyud.regions import region_map


@pytest.fixture(autouse=True)
def one_thread():
    with threadpool_limits(1):
        yield


@pytest.fixture(scope="module")
def trained():
    rng = np.random.default_rng(0)
    samples = []
    for i in range(3):
        frame, ann, intr = render(random_scene(rng), width=320, height=240, seed=i, noise=0.001, names=VOCABULARY,
                                  frame_id=f"toy_{i:04d}/d-{i}.0-0")
        samples.append(Sample(frame, ann))
    with threadpool_limits(1):
        model = GreedyRGBDTree(SegmentationConfig()).train(TrainingSet.from_samples(samples, intr))
    frame, ann, intr640 = render(random_scene(rng), width=640, height=480, seed=7, noise=0.001, names=VOCABULARY,
                                 frame_id="toy_0100/d-100.0-0")
    # some texture, so the boundary map and the oversegmentation are not trivially clean
    noise = rng.integers(-25, 26, frame.rgb.shape)
    frame = dataclasses.replace(frame, rgb=np.clip(frame.rgb.astype(int) + noise, 0, 255).astype(np.uint8))
    return model, Sample(frame, ann), intr640


def test_boundary_overseg_greedy_tree_640x480(benchmark, trained):
    model, sample, intr = trained
    cfg = model.config

    def run():
        arrays = frame_arrays(sample, intr, cue_set="rgbd", geometry=cfg.geometry())
        inputs = frame_inputs(arrays, model.boundary_, cfg.oversegment())
        levels = model.merger_.levels(inputs)
        return tree_from_levels(levels, list(range(len(levels))))

    tree, _ = benchmark.pedantic(run, rounds=3, iterations=1)
    assert tree.num_nodes > 1000


@pytest.fixture(scope="module")
def stage1_graph(trained):
    model, sample, intr = trained
    arrays = frame_arrays(sample, intr, cue_set="rgbd", geometry=model.config.geometry())
    inputs = frame_inputs(arrays, model.boundary_, model.config.oversegment())
    adj = region_adjacency(inputs.leaves)
    strength = adj.boundary_mean(inputs.data.prob)
    return inputs, adj, strength


@pytest.mark.parametrize("loop", ["heap", "rescan"])
def test_greedy_merge_loop_stage1(benchmark, stage1_graph, loop):
    inputs, adj, strength = stage1_graph
    if loop == "heap":
        history = benchmark.pedantic(greedy_merge, (adj.n_regions, adj.edges, strength), rounds=3, iterations=1)
    else:
        history = benchmark.pedantic(naive_greedy_merge, (adj.n_regions, adj.edges, strength), rounds=1,
                                     iterations=1)
    assert len(history.merges) == adj.n_regions - 1


THRESHOLDS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)


def test_ucm_tree_640x480(benchmark, stage1_graph):
    inputs, _, _ = stage1_graph
    tree, _ = benchmark.pedantic(ucm_tree, (inputs.data.prob,), kwargs={"thresholds": THRESHOLDS}, rounds=3,
                                 iterations=1)
    assert tree.num_nodes > 1


def test_ucm_tree_skimage_merge_hierarchical(benchmark, stage1_graph):
    """The obvious alternative: scikit-image's RAG merging on the same superpixels, per threshold."""
    from skimage import graph as skgraph

    inputs, _, _ = stage1_graph
    prob = inputs.data.prob

    def run():
        sp = mean_boundary_hierarchy(prob).superpixels
        levels = []
        for t in THRESHOLDS:
            rag = skgraph.rag_boundary(sp, prob.astype(float))
            levels.append(skgraph.merge_hierarchical(sp, rag, thresh=t, rag_copy=False, in_place_merge=True,
                                                     merge_func=_merge_boundary, weight_func=_weight_boundary))
        return levels

    levels = benchmark.pedantic(run, rounds=1, iterations=1)
    assert len(levels) == len(THRESHOLDS)


def _weight_boundary(graph, src, dst, n):
    default = {"weight": 0.0, "count": 0}
    count_src = graph[src].get(n, default)["count"]
    count_dst = graph[dst].get(n, default)["count"]
    weight_src = graph[src].get(n, default)["weight"]
    weight_dst = graph[dst].get(n, default)["weight"]
    count = count_src + count_dst
    return {"count": count, "weight": (count_src * weight_src + count_dst * weight_dst) / max(count, 1)}


def _merge_boundary(graph, src, dst):
    pass


@pytest.fixture(scope="module")
def cub_trees(trained, stage1_graph):
    """UCM trees of about 200, 800 and 2,000 nodes and the frame's ground truth."""
    model, sample, _ = trained
    inputs, _, _ = stage1_graph
    truth, _ = region_map(sample.annotation.labels, sample.annotation.instances)
    import higra as hg

    hierarchy = mean_boundary_hierarchy(inputs.data.prob)
    explorer = hg.HorizontalCutExplorer(hierarchy.tree, hierarchy.altitudes)
    top = float(np.max(hierarchy.altitudes))
    trees = {}
    for target in (200, 800, 2000):
        # leaves: the cut with ~60% of the nodes as regions; then 7 coarser UCM levels
        t0 = float(explorer.horizontal_cut_from_num_regions(int(0.6 * target)).altitude())
        thresholds = tuple(t0 + (top - t0) * k / 8 for k in range(8))
        trees[target], _ = ucm_tree(inputs.data.prob, thresholds=thresholds, hierarchy=hierarchy)
    return trees, truth


@pytest.mark.parametrize("solver", ["cp-sat", "scip"])
@pytest.mark.parametrize("size", [200, 800, 2000])
def test_cub_of_tree(benchmark, cub_trees, size, solver):
    trees, truth = cub_trees
    tree = trees[size]
    result = benchmark.pedantic(coverage_upper_bound, (tree, truth), kwargs={"solver": solver}, rounds=3,
                                iterations=1)
    benchmark.extra_info["nodes"] = tree.num_nodes
    print(f"\nCUB {solver}: tree of {tree.num_nodes} nodes, weighted CUB {result.weighted:.3f}")
    assert 0 < result.weighted <= 1
