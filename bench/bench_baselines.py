"""Speed of the shared geometry pass, the support features and the support LP.

- the full geometry pass on a 640x480 frame (issue 7 target < 0.5 s on one core), against the
  obvious per-pixel-PCA normal estimate; the reference's local-plane normals against the box
  filter;
- TARGET ``test_target_region_and_pair_features_k1000_640x480`` (issue 16: <= 0.3 s per 640x480
  frame with K = 1000 atoms): the support methods' default features (the ECCV'12 code's grid,
  convolution SIFT of grey + depth, spherical normal pyramid; Gram-form OMP codes) against the
  former pipeline (OpenCV SIFT of grey on the former grid, axis-bin normal pyramid,
  scikit-learn's per-descriptor OMP) and against the reference's lasso codes (lambda 0.1), on
  the toy room's 6 regions and on a 60-region map of the same frame (its regions cut by a
  6 x 6 block grid: exactly 60, the realistic count the target is held at); the older ``test_region_and_pair_features_640x480`` variants stay beside it;
  the whole-image Table 7.2 block against the per-region definition; the containment matrix
  (G5/G6) batched against the per-pair loop;
- TARGET ``test_target_support_lp_60_regions`` (issue 16: <= 0.1 s at R = 60 with the
  hidden-floor constraints): ``infer`` (build, GLOP solve, rounding) pruned (its single-entry
  rows folded into bounds, GLOP without presolve: ``energy._folded``) against unpruned;
  the support LP for R = 10..80 regions, built from a sparse matrix and reduced to the (option, class)
  cases that are not dominated, against the unreduced LP, against building it variable by
  variable through pywraplp, and GLOP against HiGHS and PDLP on the same LP.

Single-threaded CPU time (what the issue's targets mean; OpenCV's own threads are switched off):
``OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python -m pytest -q
bench/bench_baselines.py --benchmark-only --benchmark-timer=time.process_time``
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from nyud.baselines import compiled
from nyud.baselines.features.sift import SiftCodebook
from nyud.baselines.geometry.normals import estimate_normals, local_plane_normals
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

cv2.setNumThreads(1)          # single-threaded CPU time (OpenCV's SIFT would use every core)
# the steady state of a long extraction: the numba kernels from the first frame (a process
# otherwise warms up on NumPy for ~30 frames; the results are the same bit for bit)
compiled.enable()


@pytest.fixture(scope="module")
def frame640():
    return render(default_boxes(), width=640, height=480, pitch_deg=15, noise=0.001)


def _many_regions(regions: np.ndarray, rows: int = 4, cols: int = 5) -> np.ndarray:
    """The regions cut by a ``rows x cols`` block grid, renumbered 1..R (about 60 on the toy room)."""
    from nyud.baselines.segments import renumber

    h, w = regions.shape
    block = (np.arange(h)[:, None] * rows // h) * cols + np.arange(w)[None, :] * cols // w
    return renumber(np.where(regions > 0, regions * rows * cols + block + 1, 0))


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


def test_normals_reference_local_planes_640x480(benchmark, frame640):
    frame, _, intr = frame640
    pts = backproject(frame.depth, intr)
    benchmark(local_plane_normals, pts)


def _book(k: int) -> SiftCodebook:
    atoms = np.random.default_rng(0).normal(size=(k, 128)).astype(np.float32)
    return SiftCodebook(atoms=atoms / np.linalg.norm(atoms, axis=1, keepdims=True))


def _sklearn_pool(book: SiftCodebook, owner, desc, n):
    """The former pooling: scikit-learn's OMP (a Python loop per descriptor), dense max.at."""
    from sklearn.decomposition import sparse_encode

    from nyud.baselines.features.sift import _normalise

    codes = np.abs(sparse_encode(_normalise(desc), book.atoms, algorithm="omp", n_nonzero_coefs=book.nonzero))
    out = np.zeros((n, book.size), np.float32)
    np.maximum.at(out, owner - 1, codes.astype(np.float32))
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-9)


@pytest.mark.parametrize(("k", "grid", "pooling", "cut"), [
    (64, "former", "sklearn", False), (1000, "former", "sklearn", False),
    (64, "reference", "batched", False), (1000, "reference", "batched", False),
    (1000, "reference", "batched", True)])
def test_region_and_pair_features_640x480(benchmark, frame640, k, grid, pooling, cut):
    frame, ann, intr = frame640
    regions, _ = region_map(ann.labels, ann.instances)
    if cut:
        regions = _many_regions(regions)
    scene = analyse_frame(frame, intr)
    step, size = (12, 16) if grid == "former" else (10, 40 / 6)
    book = _book(k)

    def run():
        ff = frame_features(frame.rgb, regions, scene, sift_step=step, sift_size=size)
        if pooling == "sklearn":
            bag = _sklearn_pool(book, ff.sift_owner, ff.sift_desc, ff.n_regions)
        else:
            bag = book.pool(ff.sift_owner, ff.sift_desc, ff.n_regions)
        return ff, bag

    ff, bag = benchmark.pedantic(run, rounds=3, iterations=1)
    benchmark.extra_info.update(descriptors=int(len(ff.sift_desc)), atoms=k, regions=int(ff.n_regions))
    assert bag.shape == (ff.n_regions, k)


def _random_book(k: int, dim: int) -> SiftCodebook:
    atoms = np.random.default_rng(0).normal(size=(k, dim)).astype(np.float32)
    return SiftCodebook(atoms=atoms / np.linalg.norm(atoms, axis=1, keepdims=True))


@pytest.mark.parametrize("cut", [False, True], ids=["6-regions", "60-regions"])
@pytest.mark.parametrize("variant", ["defaults-omp", "former-opencv-sklearn-omp", "reference-lasso"])
def test_target_region_and_pair_features_k1000_640x480(benchmark, frame640, variant, cut):
    """Issue 16 target: region + pair features (Tables 7.1/7.2 incl. the pooled SIFT bag) of one
    640x480 frame with K = 1000 atoms, given the frame's geometry pass."""
    import dataclasses

    from nyud.baselines.support.methods import FeatureConfig

    if variant == "reference-lasso" and cut:
        pytest.skip("the lasso codes do not depend on the region count; one size is enough")
    frame, ann, intr = frame640
    regions, _ = region_map(ann.labels, ann.instances)
    if cut:
        regions = _many_regions(regions, 6, 6)      # exactly 60 regions
    assert int(regions.max()) == (60 if cut else 6)
    scene = analyse_frame(frame, intr)
    cfg = FeatureConfig()
    if variant == "former-opencv-sklearn-omp":
        kw = dict(sift_descriptor="opencv", sift_step=12, sift_size=16, normal_histogram="axis")
        book = _random_book(1000, 128)
    else:
        kw = dict(sift_descriptor=cfg.sift_descriptor, sift_step=cfg.sift_step, sift_margin=cfg.sift_margin,
                  sift_patch=cfg.sift_patch, sift_depth=cfg.sift_depth, normal_histogram=cfg.normal_histogram)
        book = _random_book(1000, 256 if cfg.sift_depth else 128)
        if variant == "reference-lasso":
            book = dataclasses.replace(book, coding="lasso", lam=cfg.sift_lambda, pooling="sum")

    def run():
        ff = frame_features(frame.rgb, regions, scene, **kw)
        if variant == "former-opencv-sklearn-omp":
            bag = _sklearn_pool(book, ff.sift_owner, ff.sift_desc, ff.n_regions)
        else:
            bag = book.pool(ff.sift_owner, ff.sift_desc, ff.n_regions)
        return ff, bag

    rounds = 1 if variant != "defaults-omp" else 5
    ff, bag = benchmark.pedantic(run, rounds=rounds, iterations=1, warmup_rounds=0 if rounds == 1 else 1)
    benchmark.extra_info.update(descriptors=int(len(ff.sift_desc)), dim=int(ff.sift_desc.shape[1]), atoms=1000,
                                regions=int(ff.n_regions))
    assert bag.shape == (ff.n_regions, 1000)


@pytest.mark.parametrize("prune", [True, False], ids=["pruned", "unpruned"])
def test_target_support_lp_60_regions(benchmark, prune):
    """Issue 16 target: the support LP at R = 60 with the hidden-floor constraints, the whole
    ``infer`` (coefficients, build, GLOP solve, rounding and repair) against the unpruned LP."""
    problem = _problem(60)
    result = benchmark.pedantic(infer, args=(problem,), kwargs={"prune": prune}, rounds=5, iterations=1,
                                warmup_rounds=1)
    benchmark.extra_info.update(n_variables=result.n_variables, n_constraints=result.n_constraints)


@pytest.mark.parametrize("prune", [True, False])
@pytest.mark.parametrize("exclusive", [True, False])
def test_support_lp_60_regions_pruning(benchmark, prune, exclusive):
    problem = _problem(60)
    coef = coefficients(problem, EnergyWeights(hidden_floor_exclusive=exclusive))

    def run():
        return solve_lp(build_lp(coef, prune=prune))

    benchmark.pedantic(run, rounds=3, iterations=1)


@pytest.mark.parametrize("form", ["whole-image", "per-region"])
def test_table_7_2_block_60_regions_640x480(benchmark, frame640, form):
    from nyud.baselines.features.regions import (
        region_structure_features,
        room_normal_bins,
        structure_features,
    )

    frame, ann, intr = frame640
    regions = _many_regions(region_map(ann.labels, ann.instances)[0])
    scene = analyse_frame(frame, intr)
    geos, index = scene.regions(regions)
    bins = room_normal_bins(scene)
    if form == "whole-image":
        def run():
            return structure_features(frame.rgb, regions, scene, geometry=(geos, index), bins_flat=bins)
    else:
        def run():
            return np.stack([region_structure_features(frame.rgb.reshape(-1, 3), idx, g, scene, regions.shape, bins)
                             for idx, g in zip(index, geos)])
    benchmark.pedantic(run, rounds=3, iterations=1)


@pytest.mark.parametrize("form", ["batched", "per-pair"])
def test_containment_matrix_60_regions(benchmark, frame640, form):
    from nyud.baselines.geometry.regions3d import fraction_inside, fractions_inside

    frame, ann, intr = frame640
    regions = _many_regions(region_map(ann.labels, ann.instances)[0])
    geos, _ = analyse_frame(frame, intr).regions(regions)
    samples, hulls = [g.sample_xy for g in geos], [g.footprint for g in geos]
    if form == "batched":
        benchmark(fractions_inside, samples, hulls)
    else:
        benchmark(lambda: [[fraction_inside(p, h) for h in hulls] for p in samples])


@pytest.mark.parametrize("solver", ["glop", "highs", "pdlp"])
def test_support_lp_60_regions_solvers(benchmark, solver):
    """The same pruned LP (hidden-floor constraints on) through OR-Tools' GLOP, HiGHS and PDLP."""
    lp = build_lp(coefficients(_problem(60), EnergyWeights()))
    _, reference = solve_lp(lp)
    _, value = benchmark.pedantic(solve_lp, args=(lp, solver), rounds=3, iterations=1)
    assert value == pytest.approx(reference, rel=1e-4)


@pytest.mark.parametrize("structure", ["reused", "rebuilt"])
def test_support_lp_60_regions_build(benchmark, structure):
    """Assembling the R = 60 LP (hidden-floor constraints on): the constraint structure reused
    across frames (the default) against rebuilding it for every frame."""
    from nyud.baselines.support.energy import _structure

    coef = coefficients(_problem(60), EnergyWeights())
    build_lp(coef)

    def run():
        if structure == "rebuilt":
            _structure.cache_clear()
        return build_lp(coef)

    benchmark.pedantic(run, rounds=5, iterations=1)
