"""Speed and memory of the chapter-4 semantic baselines (issue 17 targets), one core.

- descriptors + sparse coding + eq. 4.3 superpixel aggregation on a 640x480 frame, RGBD-SIFT
  (target <= 1 s), against the obvious per-patch Python loop (one SIFT call, one sparse code and
  one superpixel update per grid point); S_RGBD superpixels and Depth-SPIN timed apart;
- alpha-expansion with 13 labels at 640x480 (target <= 2 s per frame), on the REAL energies of
  ``bench/data/semantic_crf_cases.npz`` (``bench/make_semantic_crf_cases.py``: two test frames of
  the demo dataset synthetic@1.0.0 under a trained RGBD-SIFT + 3D priors model, random_00):
  ``test_alpha_expansion_13_labels_trained_640x480[<variant>-<frame>]``, one benchmark per
  transition variant of Table 4.3 (eqs. 4.4-4.5, eta0 = 100) and frame; beside it the obvious
  implementations in the same run: the same moves built from the edge list with a fresh graph per
  move (RGB edges) and PyMaxflow's ``aexpansion_grid`` (the "None" variant, the one it can solve);
- a SYNTHETIC STRESS case, not the target's energy (``test_synthetic_stress_*``): unaries drawn
  per superpixel from Dirichlet(0.5) (far noisier than a trained model's), which makes the RGB-edges
  variant take 15-20x the real energies' time;
- peak memory of training (target <= 2 GB) on what fits here: see ``test_training_peak_memory``.

The descriptor frame and the stress case use the real NYU Depth V2 frame of
``shared/anchors/nyu/rcnn-depth-demo-data`` (425x560, in-painted depth in mm) resized to 640x480.

Run: ``OMP_NUM_THREADS=1 .venv/bin/python -m pytest -q -s bench/bench_semantic.py --benchmark-only
--benchmark-timer=time.process_time`` (``-k trained`` for the CRF target alone)
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from nyud.baselines.features.grid import grid_points, superpixel_descriptors
from nyud.baselines.features.sift import SiftCodebook, sift_at
from nyud.baselines.features.spin import spin_images
from nyud.baselines.geometry.normals import estimate_normals
from nyud.baselines.geometry.pointcloud import backproject
from nyud.baselines.inference.expansion import alpha_expansion
from nyud.baselines.inference.potts import PottsEnergy
from nyud.baselines.semantic.descriptors import combine, depth_image
from nyud.baselines.semantic.potentials import VARIANTS, EdgeInputs, edge_weights, intensity
from nyud.baselines.semantic.priors import lookup_prior3d
from nyud.baselines.semantic.superpixels import superpixels_rgbd
from nyud.camera import CameraParams

CASES = Path(__file__).parent / "data" / "semantic_crf_cases.npz"
ANCHOR = Path(__file__).resolve().parents[2] / "shared" / "anchors" / "nyu" / "rcnn-depth-demo-data"
if not ANCHOR.exists():
    ANCHOR = Path("/work/shared/anchors/nyu/rcnn-depth-demo-data")


@pytest.fixture(scope="module", autouse=True)
def one_core():
    with threadpool_limits(1):
        yield


@pytest.fixture(scope="module")
def frame():
    rgb = cv2.cvtColor(cv2.imread(str(ANCHOR / "images.png")), cv2.COLOR_BGR2RGB)
    depth = cv2.imread(str(ANCHOR / "depth.png"), cv2.IMREAD_UNCHANGED).astype(np.float32) / 1000.0
    rgb = cv2.resize(rgb, (640, 480), interpolation=cv2.INTER_LINEAR)
    depth = cv2.resize(depth, (640, 480), interpolation=cv2.INTER_NEAREST)
    camera = CameraParams.nyu_v2()
    points = backproject(depth, camera.rgb)
    return {"rgb": rgb, "depth": depth, "points": points, "normals": estimate_normals(points),
            "grey": cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), "superpixels": superpixels_rgbd(rgb, depth)}


@pytest.fixture(scope="module")
def codebook(frame):
    grid = grid_points((480, 640))
    desc = combine("rgbd-sift", {"rgb_sift": sift_at(frame["grey"], grid), "depth_sift":
                                 sift_at(depth_image(frame["depth"]), grid)})
    return SiftCodebook.learn(desc, atoms=256, nonzero=3, max_samples=4000, seed=0)


def test_descriptors_coding_aggregation_rgbd_sift_640x480(benchmark, frame, codebook):
    grid = grid_points((480, 640))

    def run():
        parts = {"rgb_sift": sift_at(frame["grey"], grid), "depth_sift": sift_at(depth_image(frame["depth"]), grid)}
        codes = codebook.encode(combine("rgbd-sift", parts))
        return superpixel_descriptors(codes, grid, frame["superpixels"])

    f = benchmark.pedantic(run, rounds=3, iterations=1)
    assert np.allclose(f.sum(axis=1), 1.0)
    print(f"\n  grid points {len(grid)}, superpixels {len(f)}, atoms {codebook.size}")


def test_per_patch_loop_rgbd_sift_640x480(benchmark, frame, codebook):
    """The obvious alternative: one SIFT call, one code and one update per grid point."""
    from sklearn.decomposition import sparse_encode

    grid = grid_points((480, 640))
    sift = cv2.SIFT_create()
    dimage = depth_image(frame["depth"])

    def run():
        out = np.zeros((int(frame["superpixels"].max()) + 1, codebook.size))
        for r, c in grid:
            kp = [cv2.KeyPoint(float(c), float(r), 40.0)]
            a = sift.compute(frame["grey"], kp)[1][0]
            b = sift.compute(dimage, kp)[1][0]
            x = np.concatenate([a / max(np.linalg.norm(a), 1e-12), b / max(np.linalg.norm(b), 1e-12)])
            x = x / max(np.linalg.norm(x), 1e-6)
            code = sparse_encode(x[None], codebook.atoms, algorithm="omp", n_nonzero_coefs=codebook.nonzero)[0]
            out[frame["superpixels"][r, c]] += np.abs(code)
        return out

    benchmark.pedantic(run, rounds=1, iterations=1)


def test_superpixels_rgbd_640x480(benchmark, frame):
    seg = benchmark.pedantic(superpixels_rgbd, args=(frame["rgb"], frame["depth"]), rounds=3, iterations=1)
    assert seg.max() > 100


def test_depth_spin_640x480(benchmark, frame):
    grid = grid_points((480, 640))
    spins = benchmark.pedantic(spin_images, args=(frame["points"], frame["normals"], grid), rounds=3, iterations=1)
    assert spins.shape == (len(grid), 64)


def _crf_unary(frame, n_labels: int = 13) -> np.ndarray:
    rng = np.random.default_rng(0)
    sp = frame["superpixels"]
    probs = rng.dirichlet(np.full(n_labels, 0.5), size=int(sp.max()) + 1)[sp]
    rows = np.linspace(0, 1, 480)[:, None, None]
    smooth = 1.0 + 0.5 * np.sin(rows * np.pi * (1 + np.arange(n_labels))[None, None, :])
    p = probs * smooth
    return -np.log(np.maximum(p / p.sum(axis=2, keepdims=True), 1e-12))


def test_synthetic_stress_alpha_expansion_13_labels_none_640x480(benchmark, frame):
    energy = PottsEnergy.on_grid(_crf_unary(frame), 1.0)
    result = benchmark.pedantic(alpha_expansion, args=(energy,), rounds=2, iterations=1)
    assert result.status == "converged" and all(np.diff(result.trace) <= 1e-9)
    print(f"\n  None: {result.iterations} cycles, {result.info}, energy {result.trace[0]:.1f} -> {result.energy:.1f}")


def test_synthetic_stress_alpha_expansion_13_labels_none_graph_builder_640x480(benchmark, frame):
    """The obvious implementation: the same moves built from the edge list with a fresh graph per
    move (edges permuted so the energy is not detected as a grid)."""
    energy = PottsEnergy.on_grid(_crf_unary(frame), 1.0)
    perm = np.random.default_rng(0).permutation(len(energy.edges))
    plain = PottsEnergy(unary=energy.unary, edges=energy.edges[perm], weights=energy.weights[perm],
                        shape=energy.shape)
    result = benchmark.pedantic(alpha_expansion, args=(plain,), rounds=1, iterations=1)
    assert result.info["builder"] == "graph" and result.status == "converged"
    print(f"\n  graph builder: {result.iterations} cycles, {result.info}, energy {result.energy:.1f}")


def test_synthetic_stress_aexpansion_grid_13_labels_none_640x480(benchmark, frame):
    from maxflow.fastmin import aexpansion_grid

    unary = _crf_unary(frame)
    labels = benchmark.pedantic(aexpansion_grid, args=(unary, 1.0 - np.eye(13)), kwargs={"max_cycles": 10},
                                rounds=2, iterations=1)
    ours = alpha_expansion(PottsEnergy.on_grid(unary, 1.0))
    print(f"\n  same labelling as ours: {np.array_equal(labels, ours.labels)}")


def test_synthetic_stress_alpha_expansion_13_labels_rgb_edges_640x480(benchmark, frame):
    unary = _crf_unary(frame)
    weights = edge_weights("rgb", EdgeInputs(intensity=intensity(frame["rgb"]), depth=frame["depth"],
                                             superpixels=frame["superpixels"]))
    energy = PottsEnergy.on_grid(unary, weights)
    result = benchmark.pedantic(alpha_expansion, args=(energy,), rounds=1, iterations=1)
    assert all(np.diff(result.trace) <= 1e-9)
    print(f"\n  RGB edges: {result.iterations} cycles, status {result.status}, {result.info}")


@pytest.fixture(scope="module")
def trained_cases():
    """Per frame of ``semantic_crf_cases.npz``: the eq. 4.2 unary and the eq. 4.5 edge inputs."""
    z = np.load(CASES)
    cases = []
    for k in range(len(z["frame_ids"])):
        sp = z[f"{k}/superpixels"]
        unary = -np.log(np.maximum(z[f"{k}/appearance"][sp] * lookup_prior3d(z["prior"], z[f"{k}/bins"]), 1e-12))
        depth = z[f"{k}/depth"].astype(np.float64) / 1000.0
        depth[depth == 0] = np.nan
        cases.append((unary, EdgeInputs(intensity=intensity(z[f"{k}/rgb"]), depth=depth, superpixels=sp)))
    return cases


@pytest.mark.parametrize("frame", [0, 1])
@pytest.mark.parametrize("variant", list(VARIANTS))
def test_alpha_expansion_13_labels_trained_640x480(benchmark, trained_cases, variant, frame):
    """THE TARGET (<= 2 s per frame): one frame's CRF of one transition variant, real unaries."""
    unary, inputs = trained_cases[frame]
    energy = PottsEnergy.on_grid(unary, edge_weights(variant, inputs))
    assert unary.shape == (480, 640, 13)
    result = benchmark.pedantic(alpha_expansion, args=(energy,), kwargs={"max_cycles": 10}, rounds=1, iterations=1)
    assert result.status == "converged" and all(np.diff(result.trace) <= 1e-9)
    print(f"\n  {variant} frame {frame}: {result.iterations} cycles, {result.info}, "
          f"energy {result.trace[0]:.1f} -> {result.energy:.1f}")


def test_alpha_expansion_13_labels_trained_rgb_edges_graph_builder_640x480(benchmark, trained_cases):
    """The obvious implementation of the edge variants: the same moves built from the edge list
    with a fresh graph per move (edges permuted so the energy is not detected as a grid)."""
    unary, inputs = trained_cases[0]
    energy = PottsEnergy.on_grid(unary, edge_weights("rgb", inputs))
    perm = np.random.default_rng(0).permutation(len(energy.edges))
    plain = PottsEnergy(unary=energy.unary, edges=energy.edges[perm], weights=energy.weights[perm],
                        shape=energy.shape)
    result = benchmark.pedantic(alpha_expansion, args=(plain,), kwargs={"max_cycles": 10}, rounds=1, iterations=1)
    ours = alpha_expansion(energy, max_cycles=10)
    assert result.info["builder"] == "graph"
    print(f"\n  graph builder: {result.info}, energy {result.energy:.1f} (grid builder {ours.energy:.1f})")


def test_aexpansion_grid_13_labels_trained_none_640x480(benchmark, trained_cases):
    from maxflow.fastmin import aexpansion_grid

    unary, _ = trained_cases[0]
    labels = benchmark.pedantic(aexpansion_grid, args=(unary, 1.0 - np.eye(13)), kwargs={"max_cycles": 10},
                                rounds=1, iterations=1)
    ours = alpha_expansion(PottsEnergy.on_grid(unary, 1.0), max_cycles=10)
    print(f"\n  same labelling as ours: {np.array_equal(labels, ours.labels)}")


_TRAIN = textwrap.dedent('''
    import json, resource, sys, tempfile, time
    import numpy as np
    from threadpoolctl import threadpool_limits
    from nyud.baselines.interface import Sample, TrainingSet
    from nyud.baselines.semantic.methods import SemanticRgbdSift3dPriorCrf
    from nyud.baselines.toyscenes import random_scene, render
    from nyud.camera import CameraParams
    n = int(sys.argv[1])
    rng = np.random.default_rng(0)
    samples = []
    for k in range(n):
        f, a, intr = render(random_scene(rng), seed=k, frame_id=f"s{k}/d-{k}.0-0", pitch_deg=15,
                            names=("floor", "wall", "table", "cup", "picture", "bed"))
        samples.append(Sample(f, a))
    train = TrainingSet.from_samples(samples, CameraParams(rgb=intr, depth=intr))
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with threadpool_limits(1), tempfile.TemporaryDirectory() as cache:
        # epochs do not change the peak (one mini-batch at a time); 20 keep the benchmark short
        model = SemanticRgbdSift3dPriorCrf(SemanticRgbdSift3dPriorCrf.Config(mlp_max_iter=20))
        model.cache = type("C", (), {"directory": cache})()
        t = time.perf_counter()
        model.train(train)
        seconds = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"frames": n, "peak_mb": peak / 1024, "before_mb": before / 1024, "seconds": seconds}))
''')


@pytest.mark.parametrize("frames", [8, 16])
def test_training_peak_memory(benchmark, frames):
    """Peak RSS of training RGBD-SIFT + 3D priors (default config) on ``frames`` 640x480 frames,
    in a fresh process; the growth per frame is what extrapolates to the benchmark preset."""
    def run():
        out = subprocess.run([sys.executable, "-c", _TRAIN, str(frames)], capture_output=True, text=True, check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])

    stats = benchmark.pedantic(run, rounds=1, iterations=1)
    print(f"\n  {stats}")
    assert stats["peak_mb"] < 2048
