"""Benchmarks of the synthetic capture generator (``make bench``).

* ``test_target_8_rgbd_pairs_per_s_per_core_640x480_all_artifacts`` — the issue's target "at
  least 8 RGB-D frame pairs per second per core at 640x480 with every sensor artifact": one pair
  on one core, everything included: IR ray cast, projector shadows, raw-depth artifacts and PGM
  encoding; RGB ray cast, shading, camera model (blur, noise) and PPM encoding. frames/s = 1 /
  mean (``extra_info``: ``frames_per_second``, ``frames_per_cpu_second``, ``target``, ``met``).
* ``test_obvious_rgbd_pairs_naive_shadows`` — the same the obvious way, for the ratio: open3d's
  Embree ``cast_rays`` for every pixel of both cameras (instead of the grid caster of
  nyud.synth.raster) and a shadow ray to the projector from every valid pixel (instead of the
  pre-filtered candidates). Same scene, poses and sensor models.
* ``test_demo_set`` — ``nyud synth --preset demo --seed 0`` (12 scenes) end to end as a
  subprocess (local dask, one worker per CPU): wall time, CPU time of the process tree and peak
  memory (largest process, and the sampled sum over the process tree) in ``extra_info``.
* ``test_preset_fraction`` — the first ``$NYUD_BENCH_PRESET_SCENES`` (default 24) scenes of the
  ``benchmark`` and ``nyu-v2`` presets (their scene-type mix; ``--scenes`` overrides the count),
  with the per-scene figures and the extrapolation to the whole preset (150 and 464 scenes).
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from nyud.camera import CameraParams
from nyud.parallel import tune_malloc
from nyud.rawdump import encode_depth_pgm, encode_rgb_ppm
from nyud.synth.generator import SynthConfig, _Capture
from nyud.synth.render import SceneRenderer, shade
from nyud.synth.rig import PROJECTOR_BASELINE
from nyud.synth.scene import build_scene
from nyud.synth.sensor import DepthModel, raw_depth, rgb_image

#: the issue's rendering target: RGB-D frame pairs per second on one core, every artifact included
TARGET_PAIRS_PER_SECOND = 8.0


@pytest.fixture(scope="module")
def capture():
    tune_malloc()  # as generate_scene does in every worker
    scene = build_scene("living_room_0001", "living_room", 5)
    return _Capture(scene, CameraParams.nyu_v2(), SynthConfig(nthreads=1), np.random.default_rng(0))


@pytest.fixture(scope="module")
def obvious_capture():
    """The same capture with every camera ray cast by open3d's Embree."""
    tune_malloc()
    scene = build_scene("living_room_0001", "living_room", 5)
    cap = _Capture(scene, CameraParams.nyu_v2(), SynthConfig(nthreads=1), np.random.default_rng(0))
    cap.renderer = SceneRenderer(scene, nthreads=1, caster="embree")
    return cap


def _frame(cap, k: int, rng, naive: bool = False) -> int:
    t = (k % 30) / 30.0
    r_wd, c_d = cap.depth_pose(t)
    hits = cap.renderer.cast(cap.ir_rays, r_wd, c_d)
    projector = c_d + r_wd @ np.array([PROJECTOR_BASELINE, 0.0, 0.0])
    if naive:
        model = DepthModel(shadows=False)
        raw = raw_depth(cap.renderer, hits, projector, rng, model)
        valid = np.isfinite(hits.z)
        shadow = cap.renderer.occluded_from(hits, projector, valid)
        raw[shadow] = 2047
    else:
        raw = raw_depth(cap.renderer, hits, projector, rng)
    size = len(encode_depth_pgm(raw))
    r_wr, c_r = cap.rgb_pose(t)
    hits = cap.renderer.cast(cap.rgb_rays, r_wr, c_r)
    rgb = rgb_image(shade(cap.renderer, hits), rng, cap.rgb_model, cap.image_motion(t))
    return size + len(encode_rgb_ppm(rgb))


def _measure(benchmark, capture, naive: bool) -> None:
    rng = np.random.default_rng(1)
    counter = iter(range(10**6))
    cpu = []

    def one():
        start = time.process_time()
        _frame(capture, next(counter), rng, naive)
        cpu.append(time.process_time() - start)

    benchmark.pedantic(one, rounds=15, warmup_rounds=2)
    benchmark.extra_info["frames_per_second"] = 1.0 / benchmark.stats["mean"]
    # CPU time is what one free core would need: robust to other load on a shared machine
    benchmark.extra_info["frames_per_cpu_second"] = 1.0 / float(np.median(cpu[2:]))
    benchmark.extra_info["target"] = TARGET_PAIRS_PER_SECOND
    benchmark.extra_info["met"] = bool(benchmark.extra_info["frames_per_second"] >= TARGET_PAIRS_PER_SECOND)


def test_target_8_rgbd_pairs_per_s_per_core_640x480_all_artifacts(benchmark, capture):
    _measure(benchmark, capture, naive=False)


def test_obvious_rgbd_pairs_naive_shadows(benchmark, obvious_capture):
    _measure(benchmark, obvious_capture, naive=True)


def _tree_rss(pid: int) -> int:
    import psutil

    try:
        proc = psutil.Process(pid)
        procs = [proc] + proc.children(recursive=True)
    except psutil.NoSuchProcess:
        return 0
    total = 0
    for p in procs:
        try:
            total += p.memory_info().rss
        except psutil.NoSuchProcess:
            pass
    return total


def _run_synth(tmp_path, args: list[str]) -> dict:
    """Run ``nyud synth ARGS`` as a subprocess: wall seconds, CPU seconds, peak memory."""
    nyud = Path(sys.executable).with_name("nyud")
    results = {}
    out = tmp_path / f"synth-{time.monotonic_ns()}"
    before = os.times()
    start = time.perf_counter()
    proc = subprocess.Popen([str(nyud), "--quiet", "synth", *args, "-o", str(out)], stdout=subprocess.DEVNULL)
    peak = [0]

    def sample():
        while proc.poll() is None:
            peak[0] = max(peak[0], _tree_rss(proc.pid))
            time.sleep(0.2)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    code = proc.wait()
    sampler.join()
    assert code == 0
    after = os.times()
    results["seconds"] = time.perf_counter() - start
    # dask workers are grandchildren: their CPU time is counted once they are reaped
    results["cpu_seconds"] = (after.children_user - before.children_user) + (after.children_system - before.children_system)
    results["peak_tree_rss_mb"] = peak[0] / 2**20
    return results


@pytest.mark.parametrize("preset,total", [("benchmark", 150), ("nyu-v2", 464)])
def test_preset_fraction(benchmark, tmp_path, preset, total):
    scenes = int(os.environ.get("NYUD_BENCH_PRESET_SCENES", "24"))
    results = {}

    def run():
        results.update(_run_synth(tmp_path, ["--preset", preset, "--scenes", str(scenes), "--calibration-views", "0"]))

    benchmark.pedantic(run, rounds=1, iterations=1)
    results["scenes"] = scenes
    results["extrapolated_seconds"] = results["seconds"] * total / scenes
    results["extrapolated_cpu_seconds"] = results["cpu_seconds"] * total / scenes
    results["cpus"] = os.cpu_count()
    benchmark.extra_info.update(results)


def test_demo_set(benchmark, tmp_path):
    nyud = Path(sys.executable).with_name("nyud")
    results = {}

    def run():
        out = tmp_path / f"synth-{len(results)}"
        start = time.perf_counter()
        proc = subprocess.Popen([str(nyud), "--quiet", "synth", "--preset", "demo", "--seed", "0", "-o", str(out)],
                                stdout=subprocess.DEVNULL)
        peak = [0]

        def sample():
            while proc.poll() is None:
                peak[0] = max(peak[0], _tree_rss(proc.pid))
                time.sleep(0.2)

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        code = proc.wait()
        sampler.join()
        assert code == 0
        results["seconds"] = time.perf_counter() - start
        results["peak_tree_rss_mb"] = peak[0] / 2**20

    benchmark.pedantic(run, rounds=1, iterations=1)
    import resource

    results["max_single_process_rss_mb"] = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    results["cpus"] = os.cpu_count()
    benchmark.extra_info.update(results)
