"""nyud extract throughput (frames/s): in-process loop vs dask with 1 and 2 local workers.

Workload: 4 scenes x 10 frames of 640x480 (sync, decode, toolbox registration, hash, write).
Every round writes into a fresh folder, so nothing is skipped by the resume logic; a last
benchmark measures the resume pass itself (everything verified and skipped).
"""

from __future__ import annotations

import itertools

import cv2
import numpy as np
import pytest

from nyud import rawdump
from nyud.camera import CameraParams
from nyud.capture.extract import ExtractOptions, extract
from nyud.records import AccelSample

SCENES, FRAMES = 4, 10
_counter = itertools.count()


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    root = tmp_path_factory.mktemp("bench-scenes")
    rng = np.random.default_rng(0)
    for s in range(SCENES):
        tex = cv2.resize((rng.random((30, 40, 3)) * 255).astype(np.uint8), (640, 480))
        with rawdump.RawDumpWriter(root / f"office_{s + 1:04d}") as w:
            for i in range(FRAMES):
                t = 1300000000.0 + 100 * s + i / 10
                raw = (880 + rng.integers(0, 40, (480, 640))).astype(np.uint16)
                w.write_accel(t, i, AccelSample(0, -819, 0))
                w.write_depth(t + 0.001, i, raw)
                w.write_rgb(t + 0.01, i, np.roll(tex, 5 * i, axis=1))
    return root


def _bench(benchmark, scenes, tmp_path, **kwargs):
    opts = ExtractOptions(camera=CameraParams.nyu_v2())

    def run():
        report = extract(scenes, tmp_path / f"out{next(_counter)}", opts, **kwargs)
        assert report["totals"]["written"] == SCENES * FRAMES

    benchmark.pedantic(run, rounds=2, iterations=1, warmup_rounds=0)
    benchmark.extra_info["frames_per_s"] = SCENES * FRAMES / benchmark.stats.stats.mean


def test_extract_in_process(benchmark, scenes, tmp_path):
    """The obvious implementation: one loop in this process, no dask."""
    _bench(benchmark, scenes, tmp_path, use_dask=False)


def test_extract_dask_1_worker(benchmark, scenes, tmp_path):
    _bench(benchmark, scenes, tmp_path, workers=1)


def test_extract_dask_2_workers(benchmark, scenes, tmp_path):
    _bench(benchmark, scenes, tmp_path, workers=2)


def test_extract_resume_pass(benchmark, scenes, tmp_path):
    opts = ExtractOptions(camera=CameraParams.nyu_v2())
    out = tmp_path / "resume"
    extract(scenes, out, opts, use_dask=False)

    def run():
        report = extract(scenes, out, opts, use_dask=False)
        assert report["totals"]["skipped_verified"] == SCENES * FRAMES

    benchmark.pedantic(run, rounds=3, iterations=1)
    benchmark.extra_info["frames_per_s"] = SCENES * FRAMES / benchmark.stats.stats.mean
