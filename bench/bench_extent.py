"""Speed of the chapter-8 pieces (issue 20 targets), each beside the obvious alternative.

- CCRF on a 200 x 200 ternary image with <= 16 detected edge groups (target <= 0.5 s; with their
  hallucinated children): our solver as the pipeline runs it; and on the 8 detected groups alone,
  the exhaustive h search of section 8.3.5 (2^8 min cuts) against our alternation;
- the whole single-frame pipeline on a 640 x 480 frame (target <= 5 s);
- TSDF fusion: a 30-frame sequence at 1 cm voxels into a dense 2.56 m cube (256^3; target <= 10 s;
  peak memory printed), and one frame into a dense 100^3 volume: open3d against the obvious numpy
  per-voxel projection.

Run: ``.venv/bin/python -m pytest -q -s bench/bench_extent.py --benchmark-only``
"""

from __future__ import annotations

import resource

import numpy as np
import pytest

from nyud.baselines.extent.completion import CompletionConfig, complete_frame, rule_classes
from nyud.baselines.extent.edge_groups import EdgeGroupConfig, build_edge_groups
from nyud.baselines.geometry.pointcloud import frame_depth
from nyud.baselines.geometry.scene import analyse_frame
from nyud.baselines.geometry.tsdf import (
    Intrinsics,
    TSDFVolume,
    VolumeSpec,
    fuse_sequence,
    integrate_numpy,
)
from nyud.baselines.inference.ccrf import CCRFProblem, solve_ccrf
from nyud.baselines.toyscenes import default_boxes, render
from nyud.synth.shapes import draw_shape, occlude


@pytest.fixture(scope="module")
def ternary200():
    truth = draw_shape("l-desk", size=200, angle_deg=23.0)
    observed = occlude(truth, np.random.default_rng(4), max_occluders=3)
    groups = build_edge_groups(observed, EdgeGroupConfig(max_lines=8, max_parabolas=8))
    return observed, groups


def test_ccrf_200x200(benchmark, ternary200):
    observed, groups = ternary200
    problem = CCRFProblem(observed, groups.groups, groups.hierarchies, cap=6.0)
    result = benchmark(solve_ccrf, problem)
    print(f"\n   {len(groups.groups)} groups in {len(groups.hierarchies)} hierarchies, "
          f"status {result.status}, {result.iterations} min cuts")
    assert len(groups.hierarchies) <= 16


def _parents_only(observed, groups, count=8):
    """The first ``count`` detected lines/parabolas without their hallucinated children."""
    parents = [h[0] for h in groups.hierarchies[:count]]
    return CCRFProblem(observed, tuple(groups.groups[k] for k in parents),
                       tuple((i,) for i in range(len(parents))), cap=6.0)


def test_ccrf_200x200_8_groups_exhaustive_h_search(benchmark, ternary200):
    """The obvious search of section 8.3.5: every one of the 2^8 h configurations."""
    observed, groups = ternary200
    problem = _parents_only(observed, groups)
    result = benchmark.pedantic(solve_ccrf, args=(problem,), kwargs={"max_configurations": 256},
                                rounds=1, iterations=1)
    print(f"\n   exhaustive: {result.iterations} min cuts, energy {result.energy:.6f}")


def test_ccrf_200x200_8_groups_alternation(benchmark, ternary200):
    observed, groups = ternary200
    problem = _parents_only(observed, groups)
    result = benchmark(solve_ccrf, problem, max_configurations=1)
    exact = solve_ccrf(problem, max_configurations=256).energy
    print(f"\n   alternation: {result.iterations} min cuts, energy {result.energy:.6f} (exhaustive {exact:.6f})")


@pytest.fixture(scope="module")
def frame640():
    return render(default_boxes(), width=640, height=480, pitch_deg=15, noise=0.001)


@pytest.mark.parametrize("score_map", [False, True], ids=["binary", "with-score-map"])
def test_single_frame_pipeline_640x480(benchmark, frame640, score_map):
    """The binary methods' pipeline, and completion-support-scores' (which also builds the
    Table 8.1 score map; the rule classes stand in for the forest's internal probability)."""
    frame, _, intr = frame640
    internal = (lambda f: (rule_classes(f) == 3).astype(float)) if score_map else None

    def run():
        geometry = analyse_frame(frame, intr)
        return complete_frame(frame_depth(frame), intr, geometry, rule_classes, CompletionConfig(),
                              internal_probability=internal)

    result = benchmark.pedantic(run, rounds=3, iterations=1)
    assert result.visible.any()
    assert (result.extrusion_scores is not None) == score_map


def _orbit(n=30):
    poses = []
    for k in range(n):
        a = np.radians(-15 + k)
        r = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        poses.append((r, np.array([0.02 * k, 0.0, 0.0])))
    return poses


def test_fuse_30_frames_at_1cm(benchmark):
    intr = Intrinsics(519.0, 519.0, 320.0, 240.0, 640, 480)
    v, u = np.mgrid[:480, :640]
    depth = (2.5 + 0.3 * np.sin(u / 60.0) + 0.2 * np.cos(v / 50.0)).astype(np.float32)
    poses = _orbit(30)
    spec = VolumeSpec(origin=(-1.28, -1.28, 1.5), voxel=0.01, resolution=256)  # a 2.56 m cube
    volume = benchmark.pedantic(fuse_sequence, args=([depth] * 30, poses, intr, spec), rounds=1, iterations=1)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\n   peak RSS of the benchmark process: {peak:.0f} MB")
    assert len(volume.mesh().triangles) > 0


@pytest.fixture(scope="module")
def dense_case():
    intr = Intrinsics(80.0, 80.0, 32.0, 24.0, 64, 48)
    depth = np.full((48, 64), 1.5, np.float32)
    spec = VolumeSpec(origin=(-1.0, -1.0, 0.0), voxel=0.02, resolution=100)
    return intr, depth, spec


def test_dense_integrate_open3d(benchmark, dense_case):
    intr, depth, spec = dense_case
    benchmark(lambda: TSDFVolume(spec).integrate(depth, intr, np.eye(3), np.zeros(3)))


def test_dense_integrate_numpy(benchmark, dense_case):
    intr, depth, spec = dense_case
    n = spec.resolution

    def run():
        t, w = np.ones((n, n, n)), np.zeros((n, n, n))
        integrate_numpy(t, w, spec, depth, intr, np.eye(3), np.zeros(3))
        return t, w

    benchmark(run)
