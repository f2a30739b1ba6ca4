"""Speed of chapter 5's segmentation trees (issue 15 targets, one core), each beside the obvious
alternative, in CPU seconds (``time.process_time``, BLAS/OpenMP pools limited to one thread):

- boundary map + oversegmentation + greedy tree on a 640x480 frame (target <= 2 s): the whole
  per-frame path (geometry pass, local cues, boundary classifier, watershed + plane split, the
  leaves' Table 5.1 sums, five stages of features + boosted scores + merging, the tree); its
  parts are printed. Beside it the five stages two ways: merging the per-leaf sums (nyud) and
  the obvious way, recomputing every feature from the pixels of the current regions at every
  stage; and the merge loop alone, heap-based (:func:`greedy_merge`) against the obvious
  rescan-every-edge loop;
- UCM tree (target <= 1 s): higra's mean-boundary hierarchy + six levels from the boundary map,
  against scikit-image's ``merge_hierarchical`` (RAG of mean boundary) on the same superpixels,
  which needs one run per level (one level is timed; the six-level figure is six times that);
- CUB of a ~200, ~800 and ~2,000-node tree (target: median <= 0.2 s): the default
  ``"highs-lp"`` (HiGHS's LP relaxation, accepted when integral, else branch and bound) against
  the obvious alternative, branch and bound from the start: CP-SAT (the default before), HiGHS
  and SCIP; ``highs-lp`` must reach CP-SAT's optimum.

The three targets have one benchmark each, named for them (``-k target``):

- ``test_target_greedy_path_2s[leaf-sums]`` on real demo frames (the demo's ``synthetic@1.0.0``
  store: ``$NYUD_BENCH_HOME``, else ``$NYUD_HOME``, else ``demo-output/datasets``; skipped with a
  message when absent), the model trained as demo stage 54 trains it (first 4 training frames),
  the median over 3 test frames; beside it ``[stages-recomputed-from-pixels]``, the same path with
  the obvious stages. ``test_greedy_path_toy_640x480`` is the same path on a rendered toy frame
  (no dataset needed);
- ``test_target_ucm_tree_1s`` (beside it ``test_target_ucm_alternative_skimage_one_level``);
- ``test_target_cub_median_02s[highs-lp]``: the median of the ~200/800/2,000-node trees' CUB
  times (beside it ``[cp-sat]``).

Run: ``OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python -m pytest -q -s
bench/bench_segmentation.py --benchmark-only -k target`` (pytest-benchmark's own columns are wall
time; the CPU seconds are printed and stored in ``extra_info``).
"""

from __future__ import annotations

import dataclasses
import os
import statistics
import time
from pathlib import Path

import numpy as np
import pytest

from nyud.baselines.features.region_pairs import LeafSums
from nyud.baselines.hierarchy.adjacency import region_adjacency, relabel_sequential
from nyud.baselines.hierarchy.greedy import tree_of_groups
from nyud.baselines.hierarchy.merge import greedy_merge, naive_greedy_merge
from nyud.baselines.hierarchy.ucm import mean_boundary_hierarchy, smoothed_boundary, ucm_tree
from nyud.baselines.interface import Sample, TrainingSet
from nyud.baselines.segmentation.methods import GreedyRGBDTree, SegmentationConfig, one_thread
from nyud.baselines.segmentation.pipeline import frame_arrays, frame_inputs
from nyud.baselines.toyscenes import VOCABULARY, random_scene, render
from nyud.metrics.cub import coverage_upper_bound
from nyud.regions import region_map

UCM_LEVELS = (0.02, 0.04, 0.08, 0.12, 0.2, 0.3)


@pytest.fixture(autouse=True)
def single_thread():
    with one_thread():
        yield


def _cpu(benchmark, fn, *, rounds: int, label: str):
    """Run ``fn`` ``rounds`` times under pytest-benchmark, record and print the median CPU seconds."""
    cpu: list[float] = []

    def timed():
        c0 = time.process_time()
        out = fn()
        cpu.append(time.process_time() - c0)
        return out

    out = benchmark.pedantic(timed, rounds=rounds, iterations=1)
    benchmark.extra_info["cpu_s_median"] = round(statistics.median(cpu), 4)
    benchmark.extra_info["cpu_s"] = [round(c, 4) for c in cpu]
    print(f"\n{label}: median {statistics.median(cpu):.3f} CPU s over {len(cpu)} runs")
    return out


@pytest.fixture(scope="module")
def trained():
    rng = np.random.default_rng(0)
    samples = []
    for i in range(3):
        frame, ann, intr = render(random_scene(rng), width=320, height=240, seed=i, noise=0.001, names=VOCABULARY,
                                  frame_id=f"toy_{i:04d}/d-{i}.0-0")
        samples.append(Sample(frame, ann))
    with one_thread():
        model = GreedyRGBDTree(SegmentationConfig()).train(TrainingSet.from_samples(samples, intr))
    frame, ann, intr640 = render(random_scene(rng), width=640, height=480, seed=7, noise=0.001, names=VOCABULARY,
                                 frame_id="toy_0100/d-100.0-0")
    # some texture, so the boundary map and the oversegmentation are not trivially clean
    noise = rng.integers(-25, 26, frame.rgb.shape)
    frame = dataclasses.replace(frame, rgb=np.clip(frame.rgb.astype(int) + noise, 0, 255).astype(np.uint8))
    return model, Sample(frame, ann), intr640


def test_greedy_path_toy_640x480(benchmark, trained):
    model, sample, intr = trained
    cfg = model.config
    parts: dict[str, list[float]] = {"geometry + cues": [], "boundary map + oversegmentation": [],
                                     "leaf sums + 5 stages + tree": []}

    def run():
        c0 = time.process_time()
        arrays = frame_arrays(sample, intr, cue_set="rgbd", geometry=cfg.geometry())
        c1 = time.process_time()
        inputs = frame_inputs(arrays, model.boundary_, cfg.oversegment())
        c2 = time.process_time()
        tree = tree_of_groups(model.merger_.groups(inputs), inputs.leaves)
        c3 = time.process_time()
        for key, value in zip(parts, (c1 - c0, c2 - c1, c3 - c2)):
            parts[key].append(value)
        return tree

    tree, _ = _cpu(benchmark, run, rounds=3, label="boundary map + oversegmentation + greedy tree, 640x480")
    for key, values in parts.items():
        benchmark.extra_info[f"cpu_s_{key}"] = round(statistics.median(values), 4)
        print(f"  {key}: {statistics.median(values):.3f} CPU s")
    assert tree.num_nodes > 1000


def _demo_store() -> Path | None:
    for candidate in (os.environ.get("NYUD_BENCH_HOME"), os.environ.get("NYUD_HOME"), "demo-output/datasets"):
        if candidate and (Path(candidate) / "synthetic" / "1.0.0").is_dir():
            return Path(candidate)
    return None


@pytest.fixture(scope="module")
def demo_frames():
    """The greedy RGB-D tree trained as demo stage 54 does (first 4 training frames of the demo
    store) and 3 of its test frames."""
    from nyud.baselines.data import open_split

    root = _demo_store()
    if root is None:
        pytest.skip("no demo store (synthetic@1.0.0): run `make demo` or set NYUD_BENCH_HOME")
    train = open_split(root, "synthetic", "1.0.0", "train")
    test = open_split(root, "synthetic", "1.0.0", "test")
    four = dataclasses.replace(train, frame_ids=train.frame_ids[:4])
    with one_thread():
        model = GreedyRGBDTree(SegmentationConfig()).train(four)
    return model, [test.load(f) for f in test.frame_ids[:3]], test.camera


@pytest.mark.parametrize("stages", ["leaf-sums", "stages-recomputed-from-pixels"])
def test_target_greedy_path_2s(benchmark, demo_frames, stages):
    """Target: boundary map + oversegmentation + greedy tree <= 2 s per 640x480 frame, one core
    (geometry pass and cues included), the median over 3 demo test frames."""
    model, samples, camera = demo_frames
    cfg = model.config
    parts: dict[str, list[float]] = {"geometry + cues": [], "boundary map + oversegmentation": [],
                                     "leaf sums + 5 stages + tree": []}
    cpu: list[float] = []

    def one(sample):
        c0 = time.process_time()
        arrays = frame_arrays(sample, camera, cue_set="rgbd", geometry=cfg.geometry())
        c1 = time.process_time()
        inputs = frame_inputs(arrays, model.boundary_, cfg.oversegment())
        c2 = time.process_time()
        if stages == "leaf-sums":
            tree = tree_of_groups(model.merger_.groups(inputs), inputs.leaves)[0]
        else:
            tree = len(_stages_recomputed_from_pixels(model, inputs))
        c3 = time.process_time()
        for key, value in zip(parts, (c1 - c0, c2 - c1, c3 - c2)):
            parts[key].append(value)
        cpu.append(c3 - c0)
        return tree

    one(samples[0])  # warm-up (imports, first calls)
    cpu.clear()
    for values in parts.values():
        values.clear()
    benchmark.pedantic(lambda: [one(s) for s in samples], rounds=1, iterations=1)
    median = statistics.median(cpu)
    benchmark.extra_info["cpu_s_median"] = round(median, 4)
    benchmark.extra_info["cpu_s"] = [round(c, 4) for c in cpu]
    print(f"\ngreedy path ({stages}), demo frames 640x480: median {median:.3f} CPU s per frame "
          f"({', '.join(f'{c:.3f}' for c in cpu)}); target <= 2 s")
    for key, values in parts.items():
        benchmark.extra_info[f"cpu_s_{key}"] = round(statistics.median(values), 4)
        print(f"  {key}: {statistics.median(values):.3f} CPU s")


@pytest.fixture(scope="module")
def stage_inputs(trained):
    model, sample, intr = trained
    arrays = frame_arrays(sample, intr, cue_set="rgbd", geometry=model.config.geometry())
    return model, frame_inputs(arrays, model.boundary_, model.config.oversegment())


def _stages_recomputed_from_pixels(model, inputs):
    """The obvious way: every stage recomputes the features from the pixels of its regions."""
    labels, n = relabel_sequential(inputs.leaves)
    out = [labels]
    for s, threshold in enumerate(model.merger_.thresholds):
        pairs, x = LeafSums.from_pixels(labels, inputs.data, feature_set="rgbd").features(np.arange(n))
        p = model.merger_.classifiers_[s].predict_proba(x)[:, 1] if pairs.n_edges else np.zeros(0)
        history = greedy_merge(n, pairs.edges, p, threshold=threshold, linkage="max")
        labels, n = relabel_sequential(history.labels()[labels])
        out.append(labels)
    return out


@pytest.mark.parametrize("how", ["merged-leaf-sums", "recomputed-from-pixels"])
def test_five_greedy_stages(benchmark, stage_inputs, how):
    model, inputs = stage_inputs
    if how == "merged-leaf-sums":
        def run():
            inputs._sums.clear()  # the sums are part of the cost
            return [g[inputs.leaves] for g in model.merger_.groups(inputs)]
    else:
        def run():
            return _stages_recomputed_from_pixels(model, inputs)
    levels = _cpu(benchmark, run, rounds=3, label=f"five greedy stages ({how})")
    assert len(levels) == 6 and levels[1].max() < levels[0].max()


@pytest.fixture(scope="module")
def stage1_graph(stage_inputs):
    _, inputs = stage_inputs
    adj = region_adjacency(inputs.leaves)
    strength = adj.boundary_mean(inputs.data.prob)
    return inputs, adj, strength


@pytest.mark.parametrize("loop", ["heap", "rescan"])
def test_greedy_merge_loop_stage1(benchmark, stage1_graph, loop):
    inputs, adj, strength = stage1_graph
    fn = greedy_merge if loop == "heap" else naive_greedy_merge
    history = _cpu(benchmark, lambda: fn(adj.n_regions, adj.edges, strength), rounds=3 if loop == "heap" else 1,
                   label=f"stage-1 merge loop ({loop}, {adj.n_regions} regions)")
    assert len(history.merges) == adj.n_regions - 1


def test_target_ucm_tree_1s(benchmark, stage1_graph):
    """Target: UCM tree <= 1 s per 640x480 frame, one core: as ``proposals-ucm-rgbd`` makes it
    (the map smoothed by ``ucm_smooth_sigma``, higra's hierarchy, the levels)."""
    inputs, _, _ = stage1_graph
    prob = inputs.data.prob
    sigma = SegmentationConfig().ucm_smooth_sigma
    mean_boundary_hierarchy(prob)  # warm-up: higra's first call pays its start-up
    tree, _ = _cpu(benchmark, lambda: ucm_tree(smoothed_boundary(prob, sigma), thresholds=UCM_LEVELS), rounds=3,
                   label=f"UCM tree (map smoothed, sigma {sigma:g}; higra mean-boundary hierarchy + 6 levels)")
    assert tree.num_nodes > 1


def test_target_ucm_alternative_skimage_one_level(benchmark, stage1_graph):
    """The obvious alternative: scikit-image's RAG merging on the same superpixels, one level."""
    from skimage import graph as skgraph

    inputs, _, _ = stage1_graph
    prob = inputs.data.prob.astype(float)
    sp = mean_boundary_hierarchy(prob).superpixels

    def run():
        rag = skgraph.rag_boundary(sp, prob)
        return skgraph.merge_hierarchical(sp, rag, thresh=UCM_LEVELS[2], rag_copy=False, in_place_merge=True,
                                          merge_func=_merge_boundary, weight_func=_weight_boundary)

    _cpu(benchmark, run, rounds=1, label=f"skimage merge_hierarchical, ONE level (x{len(UCM_LEVELS)} for the tree)")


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
    """UCM trees of about 200, 800 and 2,000 nodes (levels of N/2, N/4, ... regions) and the truth."""
    _, sample, _ = trained
    inputs, _, _ = stage1_graph
    truth, _ = region_map(sample.annotation.labels, sample.annotation.instances)
    import higra as hg

    hierarchy = mean_boundary_hierarchy(inputs.data.prob)
    explorer = hg.HorizontalCutExplorer(hierarchy.tree, hierarchy.altitudes)
    trees = {}
    for target in (200, 800, 2000):
        candidates = []
        for scale in (0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0):  # nested duplicates are dropped: aim higher
            top = int(scale * target / 2)
            counts = [top // 2 ** k for k in range(12) if top // 2 ** k >= 2]
            thresholds = sorted({float(explorer.horizontal_cut_from_num_regions(c).altitude()) for c in counts})
            candidates.append(ucm_tree(inputs.data.prob, thresholds=tuple(thresholds), hierarchy=hierarchy)[0])
        trees[target] = min(candidates, key=lambda t: abs(t.num_nodes - target))
    return trees, truth


@pytest.mark.parametrize("solver", ["highs-lp", "cp-sat", "highs", "scip"])
@pytest.mark.parametrize("size", [200, 800, 2000])
def test_cub_of_tree(benchmark, cub_trees, size, solver):
    trees, truth = cub_trees
    tree = trees[size]
    result = _cpu(benchmark, lambda: coverage_upper_bound(tree, truth, solver=solver), rounds=3,
                  label=f"CUB {solver}, tree of {tree.num_nodes} nodes")
    benchmark.extra_info["nodes"] = tree.num_nodes
    assert 0 < result.weighted <= 1 and result.optimal
    if solver == "highs-lp":  # the same optimum as CP-SAT's branch and bound
        assert result.score == pytest.approx(coverage_upper_bound(tree, truth, solver="cp-sat").score, abs=1e-9)


@pytest.mark.parametrize("solver", ["highs-lp", "cp-sat"])
def test_target_cub_median_02s(benchmark, cub_trees, solver):
    """Target: CUB of a 200-2,000-node tree, median <= 0.2 s: per round the three trees (~200,
    ~800, ~2,000 nodes), the median of their CPU times."""
    trees, truth = cub_trees
    per_tree: dict[int, list[float]] = {size: [] for size in trees}

    def run():
        for size, tree in trees.items():
            c0 = time.process_time()
            coverage_upper_bound(tree, truth, solver=solver)
            per_tree[size].append(time.process_time() - c0)

    benchmark.pedantic(run, rounds=3, iterations=1)
    times = {size: statistics.median(v) for size, v in per_tree.items()}
    median = statistics.median(times.values())
    benchmark.extra_info["cpu_s_median"] = round(median, 4)
    benchmark.extra_info["cpu_s_per_tree"] = {f"{trees[s].num_nodes} nodes": round(t, 4) for s, t in times.items()}
    print(f"\nCUB {solver}: median {median:.3f} CPU s over trees of "
          + ", ".join(f"{trees[s].num_nodes} nodes {t:.3f}" for s, t in times.items()) + "; target <= 0.2 s")
