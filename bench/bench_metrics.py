"""Speed of the metrics (``make bench``; figures reported in docs/metrics.md).

1. Coverage + class accuracy over 1449 frames of 640x480 (NYU V2's labelled set), one core:
   the vectorised path (one joint histogram per metric) against the straightforward
   per-region-mask implementation, measured in the same run on a subset and scaled.
2. CUB on segmentation trees of ~200 regions with ~40 ground-truth regions: median seconds per
   image, exact optimum (the default ``highs-lp``: HiGHS's LP relaxation, proven integral, else
   branch and bound), beside CP-SAT's branch and bound (the default before) in the same run,
   which must reach the same optimum; SCIP agrees on the value.

Run: ``.venv/bin/python -m pytest -q bench/bench_metrics.py --benchmark-only -s``
"""

from __future__ import annotations

import statistics
import time

import cv2
import numpy as np
import pytest
from scipy.cluster.hierarchy import linkage
from scipy.spatial import cKDTree

from nyud.metrics.coverage import CoverageAccumulator
from nyud.metrics.cub import SegmentationTree, coverage_upper_bound
from nyud.metrics.semantic import SemanticAccumulator

H, W = 480, 640
FRAMES = 1449
DISTINCT = 12          # distinct synthetic frames, cycled to make 1449
SLOW_SUBSET = 6        # frames timed with the slow implementation (then scaled)
NUM_CLASSES = 40
OBVIOUS_FRAMES = 60    # frames timed with the obvious class-set path (then scaled)


def voronoi(rng, n, pixels):
    seeds = rng.integers(0, [H, W], size=(n, 2))
    return cKDTree(seeds).query(pixels)[1].reshape(H, W), seeds


@pytest.fixture(scope="module")
def frames():
    return make_frames()


def make_frames():
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:H, 0:W]
    pixels = np.c_[yy.ravel(), xx.ravel()]
    out = []
    for _ in range(DISTINCT):
        g, _ = voronoi(rng, 40, pixels)
        gt_labels = rng.integers(1, NUM_CLASSES + 1, 40)[g].astype(np.uint16)
        gt_regions = (g + 1).astype(np.uint16)
        gt_labels[:30], gt_regions[:30] = 0, 0           # an unlabelled band
        p, _ = voronoi(rng, 120, pixels)
        pred_regions = (p * 3 + 5).astype(np.uint16)      # non-contiguous ids
        pred_labels = rng.integers(0, NUM_CLASSES + 1, 120)[p].astype(np.uint16)
        out.append((gt_labels, gt_regions, pred_labels, pred_regions))
    return out


def fast_pass(frames, n):
    sem = SemanticAccumulator(NUM_CLASSES)
    cov = CoverageAccumulator()
    for k in range(n):
        gt_labels, gt_regions, pred_labels, pred_regions = frames[k % len(frames)]
        sem.update(pred_labels, gt_labels)
        cov.update(pred_regions, gt_regions)
    return sem.compute(), cov.compute()


def slow_frame(gt_labels, gt_regions, pred_labels, pred_regions):
    """The straightforward implementation: a boolean mask per class and per region pair."""
    correct = np.zeros(NUM_CLASSES)
    total = np.zeros(NUM_CLASSES)
    for c in range(1, NUM_CLASSES + 1):
        m = gt_labels == c
        total[c - 1] = m.sum()
        correct[c - 1] = (m & (pred_labels == c)).sum()
    best = []
    for g in np.unique(gt_regions):
        if g == 0:
            continue
        rg = gt_regions == g
        o = 0.0
        for s in np.unique(pred_regions[rg]):  # only the predicted regions touching g
            rs = pred_regions == s
            o = max(o, (rg & rs).sum() / (rg | rs).sum())
        best.append((rg.sum(), o))
    weighted = sum(n * o for n, o in best) / sum(n for n, _ in best)
    return correct, total, weighted


def test_coverage_and_class_accuracy_speed(benchmark, frames):
    cv2.setNumThreads(1)  # one core: OpenCV's calcHist must not use a thread pool
    cpu = []

    def timed():
        c0 = time.process_time()
        out = fast_pass(frames, FRAMES)
        cpu.append(time.process_time() - c0)
        return out

    sem, cov = benchmark.pedantic(timed, rounds=3, iterations=1)
    fast_seconds = benchmark.stats.stats.median
    fast_cpu = statistics.median(cpu)
    # the slow implementation on a subset, in the same run, scaled to 1449 frames
    t0, c0 = time.perf_counter(), time.process_time()
    slow = [slow_frame(*frames[k]) for k in range(SLOW_SUBSET)]
    slow_seconds = (time.perf_counter() - t0) / SLOW_SUBSET * FRAMES
    slow_cpu = (time.process_time() - c0) / SLOW_SUBSET * FRAMES
    # both compute the same thing
    one = CoverageAccumulator()
    for k in range(SLOW_SUBSET):
        r = one.update(frames[k][3], frames[k][1])
        assert r.weighted == pytest.approx(slow[k][2], abs=1e-12)
    mpix = FRAMES * H * W / 1e6
    # wall-clock figures, and CPU-time ones (the honest single-core figure on a shared machine)
    info = {"frames": FRAMES, "mpixel_per_s": round(mpix / fast_seconds, 1),
            "fast_seconds": round(fast_seconds, 3), "slow_seconds_scaled": round(slow_seconds, 1),
            "speedup": round(slow_seconds / fast_seconds, 1),
            "cpu_mpixel_per_s": round(mpix / fast_cpu, 1), "cpu_speedup": round(slow_cpu / fast_cpu, 1)}
    benchmark.extra_info.update(info)
    print(f"\ncoverage + class accuracy, {FRAMES} frames 640x480: {info}")
    assert 0 <= sem.class_accuracy <= 1 and 0 <= cov["weighted_coverage"] <= 1


def make_tree_case(seed: int, n_leaves: int = 110, n_gt: int = 40):
    """A spatially coherent binary tree (Ward clustering of leaf seeds): 2 * 110 - 1 = 219 regions."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W]
    pixels = np.c_[yy.ravel(), xx.ravel()]
    leaf_map, seeds = voronoi(rng, n_leaves, pixels)
    merges = linkage(seeds.astype(float), method="ward")
    parent = np.full(2 * n_leaves - 1, -1, dtype=np.int64)
    for k, (a, b, _, _) in enumerate(merges):
        parent[int(a)] = parent[int(b)] = n_leaves + k
    gt, _ = voronoi(rng, n_gt, pixels)
    gt = gt + 1
    gt[:20] = 0
    return SegmentationTree(leaf_map, parent), gt


def test_cub_speed(benchmark):
    cases = [make_tree_case(s) for s in range(12)]
    times, cpu = [], []

    def solve_all():
        times.clear()
        cpu.clear()
        results = []
        for tree, gt in cases:
            t0, c0 = time.perf_counter(), time.process_time()
            results.append(coverage_upper_bound(tree, gt))
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        return results

    results = benchmark.pedantic(solve_all, rounds=1, iterations=1)
    assert all(r.status == "OPTIMAL" for r in results)
    # the obvious alternative in the same run: CP-SAT's branch and bound, the same optimum
    cp_sat_cpu = []
    for (tree, gt), r in zip(cases, results):
        c0 = time.process_time()
        other = coverage_upper_bound(tree, gt, solver="cp-sat")
        cp_sat_cpu.append(time.process_time() - c0)
        assert other.score == pytest.approx(r.score, abs=1e-9)
    # exactness cross-check: SCIP proves the same optimum on a few of them
    for (tree, gt), r in list(zip(cases, results))[:3]:
        assert coverage_upper_bound(tree, gt, solver="scip").score == pytest.approx(r.score, abs=1e-9)
    info = {"trees": len(cases), "regions": int(cases[0][0].num_nodes), "gt_regions": 40,
            "median_s": round(statistics.median(times), 4), "max_s": round(max(times), 4),
            "cpu_median_s": round(statistics.median(cpu), 4),
            "cp_sat_cpu_median_s": round(statistics.median(cp_sat_cpu), 4),
            "mean_cub": round(float(np.mean([r.score for r in results])), 4)}
    benchmark.extra_info.update(info)
    print(f"\nCUB: {info}")


def class_set_frames(frames):
    """The benchmark frames with ground truth in NYU V2's 894 names: for each nyu40 label an
    NYU name of that class. Returns ``(nyu40 ClassSet, [(gt_raw, gt_nyu40, gt_regions,
    pred_labels, pred_regions)])``."""
    from nyud.annotations import vocab
    from nyud.metrics.classsets import resolve_class_set

    nyu40 = resolve_class_set("nyu40", vocab.names)
    rng = np.random.default_rng(1)
    pick = np.zeros(NUM_CLASSES + 1, np.uint16)
    for c in range(1, NUM_CLASSES + 1):
        ids = np.flatnonzero(nyu40.lut == c)
        pick[c] = rng.choice(ids) if ids.size else 0
    return nyu40, [(pick[g], g, r, p, q) for g, r, p, q in frames]


def obvious_confusion(lut, pred, gt_raw):
    """The obvious implementation: map every pixel, then ``np.bincount`` of the pair codes."""
    k1 = NUM_CLASSES + 1
    gt = lut[gt_raw].astype(np.intp)
    conf = np.bincount((gt * k1 + pred).ravel(), minlength=k1 * k1).reshape(k1, k1)
    conf[0] = 0
    return conf


def obvious_histogram(gt_regions, pred_regions):
    """The obvious joint histogram: ``np.unique`` ids, ``np.bincount`` of the pair codes."""
    from nyud.metrics.overlap import JointHistogram

    a, b = gt_regions.astype(np.intp), pred_regions.astype(np.intp)
    a_ids, b_ids = np.unique(a), np.unique(b)
    ia, ib = np.searchsorted(a_ids, a), np.searchsorted(b_ids, b)
    counts = np.bincount((ia * b_ids.size + ib).ravel(), minlength=a_ids.size * b_ids.size)
    return JointHistogram(counts.reshape(a_ids.size, b_ids.size), a_ids, b_ids)


def run_path(kind: str, nyu40, raw, frames: int = FRAMES):
    """Coverage + class accuracy over ``frames`` frames along one path; ``(CPU s, confusion,
    per-image weighted coverage)``."""
    import bench_metrics_pre12 as pre12

    from nyud.metrics.coverage import coverage_from_histogram
    from nyud.metrics.overlap import joint_histogram

    settings = CoverageAccumulator().settings
    conf = np.zeros((NUM_CLASSES + 1,) * 2, np.int64)
    weighted = []
    c0 = time.process_time()
    for k in range(frames):
        gt_raw, gt_set, gt_regions, pred_labels, pred_regions = raw[k % len(raw)]
        if kind == "before":
            conf += pre12.confusion_matrix(pred_labels, gt_set, NUM_CLASSES)
            hist = pre12.joint_histogram(gt_regions, pred_regions)
        elif kind == "obvious":
            conf += obvious_confusion(nyu40.lut, pred_labels, gt_raw)
            hist = obvious_histogram(gt_regions, pred_regions)
        else:
            conf += nyu40.confusion(pred_labels, gt_raw)
            hist = joint_histogram(gt_regions, pred_regions)
        weighted.append(coverage_from_histogram(hist, settings).weighted)
    return time.process_time() - c0, conf, weighted


def test_scoring_path_with_a_declared_class_set_speed(benchmark, frames):
    """Issue 12 target: coverage + class accuracy over 1449 frames of 640x480 >= 300 Mpixel/s on
    one core, with the ground truth in the dataset's 894 NYU V2 names scored in the declared
    class set (nyu40). Three paths in the same run, CPU time of this process (single thread):

    - ``before``: the pre-issue-12 code (``bench_metrics_pre12``), labels already in the
      predicted set (there was no class-set mapping; 372 Mpixel/s on an idle core);
    - ``obvious``: map every pixel ``lut[labels]``, then ``np.bincount`` of the pair codes for
      the confusion matrix and for the region overlaps (timed on 60 frames, scaled);
    - ``after``: what the scorer runs (``ClassSet.confusion`` and ``joint_histogram``: one
      run-length pass each, :mod:`nyud.metrics.runs`, numba kernels that add a run's length to
      its bin once per run of equal pairs; + ``coverage_from_histogram``). A process counts
      per pixel for its first 50 Mpixel before it loads numba (~1 CPU s): the first ``after``
      pass includes that load, the least of three does not.

    A loaded machine inflates CPU time too, so before and after run alternately three times
    (least CPU time of each) and the target is read from the same-run ratio after/before
    (>= 300/372 = 0.81 means >= 300 Mpixel/s where before ran at 372); figures are reported
    (docs/metrics.md), not asserted."""
    cv2.setNumThreads(1)
    nyu40, raw = class_set_frames(frames)
    # before and after alternately, three times each; the least CPU time of each is the one
    # least inflated by other processes (a shared, loaded machine)
    times: dict[str, list[float]] = {"before": [], "after": []}
    out = {}
    for _ in range(3):
        for kind in ("before", "after"):
            seconds, *out[kind] = run_path(kind, nyu40, raw)
            times[kind].append(seconds)
    assert np.array_equal(out["after"][0], out["before"][0])  # the same numbers
    assert out["after"][1] == out["before"][1]
    # the obvious path is ~20x slower: timed on OBVIOUS_FRAMES frames, scaled, checked equal there
    seconds, *obvious = run_path("obvious", nyu40, raw, OBVIOUS_FRAMES)
    _, *subset = run_path("after", nyu40, raw, OBVIOUS_FRAMES)
    assert np.array_equal(subset[0], obvious[0]) and subset[1] == obvious[1]
    cpu = {kind: min(values) for kind, values in times.items()}
    cpu["obvious"] = seconds / OBVIOUS_FRAMES * FRAMES
    benchmark.pedantic(lambda: run_path("after", nyu40, raw), rounds=1, iterations=1)  # wall time
    mpix = FRAMES * H * W / 1e6
    info = {f"cpu_mpixel_per_s_{k}": round(mpix / v, 1) for k, v in cpu.items()}
    info.update({f"cpu_s_{k}": round(v, 3) for k, v in cpu.items()})
    info["after_over_before"] = round(cpu["before"] / cpu["after"], 3)
    info["after_over_obvious"] = round(cpu["obvious"] / cpu["after"], 2)
    info["after_at_idle_before_372"] = round(372 * info["after_over_before"], 1)
    benchmark.extra_info.update(info)
    print(f"\ncoverage + class accuracy, {FRAMES} frames 640x480, GT 894 names -> nyu40 "
          f"(CPU time, one core): {info}")


def test_instance_scoring_with_label_instance_ids_speed(benchmark, frames):
    """The instance task's real target: ``gt_region_ids(labels, instances)``, ids ``label *
    (max instance + 1) + instance`` over NYU V2's 894 names, whose span is too wide for 16-bit
    pair codes. Before (pre-issue-12): int64 ids and a direct ~10^6-cell table counted by
    ``np.bincount``; after: uint16 ids, the present ids renumbered by one 16-bit lookup, 16-bit
    codes. CPU time of 300 frames, before/after alternately, least of three; the same
    coverages (asserted)."""
    import bench_metrics_pre12 as pre12

    from nyud.metrics.coverage import coverage_from_histogram, gt_region_ids
    from nyud.metrics.overlap import joint_histogram

    cv2.setNumThreads(1)
    nyu40, raw = class_set_frames(frames)
    settings = CoverageAccumulator().settings
    cases = []
    for gt_raw, _set, gt_regions, _labels, pred_regions in raw:
        instances = (gt_regions % 7 + 1).astype(np.uint16)
        instances[gt_raw == 0] = 0
        cases.append((gt_raw, instances, pred_regions))
    n = 300

    def run(kind):
        out = []
        c0 = time.process_time()
        for k in range(n):
            labels, instances, pred = cases[k % len(cases)]
            if kind == "before":
                target = labels.astype(np.int64) * (int(instances.max()) + 1) + instances
                hist = pre12.joint_histogram(target, pred)
            else:
                hist = joint_histogram(gt_region_ids(labels, instances), pred)
            out.append(coverage_from_histogram(hist, settings).weighted)
        return time.process_time() - c0, out

    times = {"before": [], "after": []}
    results = {}
    for _ in range(3):
        for kind in times:
            seconds, results[kind] = run(kind)
            times[kind].append(seconds)
    assert results["before"] == results["after"]
    benchmark.pedantic(lambda: run("after"), rounds=1, iterations=1)
    mpix = n * H * W / 1e6
    info = {f"cpu_mpixel_per_s_{k}": round(mpix / min(v), 1) for k, v in times.items()}
    info["speedup"] = round(min(times["before"]) / min(times["after"]), 2)
    benchmark.extra_info.update(info)
    print(f"\ninstance coverage, (label, instance) ids, {n} frames 640x480 (CPU time, one core): {info}")
