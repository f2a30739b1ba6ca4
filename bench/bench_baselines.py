"""Speed of the shared geometry pass and of the support LP (issue 7 targets).

- the full geometry pass on a 640x480 frame (target < 0.5 s on one core), against the obvious
  per-pixel-PCA normal estimate it replaces;
- the support LP for R = 10..80 regions (target < 1 s at R = 60), built from a sparse matrix,
  against building the same LP variable by variable through pywraplp.

Run: ``.venv/bin/python -m pytest -q bench/bench_baselines.py --benchmark-only``
"""

from __future__ import annotations

import numpy as np
import pytest

from nyud.baselines.geometry.normals import estimate_normals
from nyud.baselines.geometry.pointcloud import backproject
from nyud.baselines.geometry.scene import analyse_frame
from nyud.baselines.support.energy import (
    EnergyWeights,
    SupportProblem,
    build_lp,
    coefficients,
    infer,
    solve_lp,
)
from nyud.baselines.support.features import frame_features
from nyud.baselines.toyscenes import default_boxes, render
from nyud.regions import region_map


@pytest.fixture(scope="module")
def frame640():
    return render(default_boxes(), width=640, height=480, pitch_deg=15, noise=0.001)


def test_geometry_pass_640x480(benchmark, frame640):
    frame, _, intr = frame640
    scene = benchmark(analyse_frame, frame, intr)
    assert scene.floor_found


def test_geometry_pass_and_region_summaries_640x480(benchmark, frame640):
    frame, ann, intr = frame640
    regions, _ = region_map(ann.labels, ann.instances)

    def run():
        scene = analyse_frame(frame, intr)
        return scene.regions(regions)

    geos, _ = benchmark(run)
    assert len(geos) == regions.max()


def test_support_features_640x480(benchmark, frame640):
    frame, ann, intr = frame640
    regions, _ = region_map(ann.labels, ann.instances)
    scene = analyse_frame(frame, intr)
    ff = benchmark(frame_features, frame.rgb, regions, scene, sift_step=12)
    assert ff.n_regions == regions.max()


def _pca_normals(points: np.ndarray, window: int = 9) -> np.ndarray:
    """The obvious estimate: smallest-eigenvector of each pixel's neighbourhood covariance."""
    h, w, _ = points.shape
    half = window // 2
    pad = np.pad(points, ((half, half), (half, half), (0, 0)), mode="edge")
    from numpy.lib.stride_tricks import sliding_window_view

    win = sliding_window_view(pad, (window, window), axis=(0, 1)).reshape(h, w, 3, -1)
    centred = win - win.mean(axis=-1, keepdims=True)
    cov = np.einsum("hwik,hwjk->hwij", centred, centred)
    _, vec = np.linalg.eigh(cov)
    return vec[..., 0]


def test_normals_box_filter_640x480(benchmark, frame640):
    frame, _, intr = frame640
    pts = backproject(frame.depth, intr)
    benchmark(estimate_normals, pts)


def test_normals_obvious_per_pixel_pca_160x120(benchmark, frame640):
    # the obvious implementation on a quarter-size crop (the full frame takes far longer)
    frame, _, intr = frame640
    pts = backproject(frame.depth, intr)[:120, :160]
    benchmark.pedantic(_pca_normals, args=(pts,), rounds=3, iterations=1)


def _problem(n: int, seed: int = 0) -> SupportProblem:
    rng = np.random.default_rng(seed)
    bottom = rng.uniform(0, 1.5, n)
    sp = rng.dirichlet(np.full(2 * n + 3, 0.3), size=n)
    return SupportProblem(sp, rng.dirichlet(np.full(4, 0.5), size=n), bottom, bottom + rng.uniform(0, 1, n),
                          rng.uniform(0, 2, (n, n)), rng.uniform(0, 3, (2, 4, 4)))


@pytest.mark.parametrize("n", [10, 20, 40, 60, 80])
def test_support_lp_regions(benchmark, n):
    problem = _problem(n)
    result = benchmark.pedantic(infer, args=(problem,), rounds=3, iterations=1)
    benchmark.extra_info.update(n_variables=result.n_variables, n_constraints=result.n_constraints,
                                tight=result.tight)


def _solve_with_pywraplp(lp) -> float:
    """The obvious construction: one NumVar and SetCoefficient call per entry."""
    from ortools.linear_solver import pywraplp

    solver = pywraplp.Solver.CreateSolver("GLOP")
    x = [solver.NumVar(0.0, float(u), "") for u in lp.ub]
    coo = lp.a.tocoo()
    rows = [solver.Constraint(float(lo) if np.isfinite(lo) else -solver.infinity(), float(hi))
            for lo, hi in zip(lp.lo, lp.hi)]
    for r, c, v in zip(coo.row, coo.col, coo.data):
        rows[r].SetCoefficient(x[c], float(v))
    objective = solver.Objective()
    for var, cost in zip(x, lp.c):
        objective.SetCoefficient(var, float(cost))
    objective.SetMinimization()
    solver.Solve()
    return objective.Value()


def test_support_lp_60_pywraplp_obvious_build(benchmark):
    lp = build_lp(coefficients(_problem(60), EnergyWeights()))
    value = benchmark.pedantic(_solve_with_pywraplp, args=(lp,), rounds=1, iterations=1)
    _, fast = solve_lp(lp)
    assert value == pytest.approx(fast, rel=1e-6)
