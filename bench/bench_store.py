"""Random-access frame reads from a 640x480 dataset version: frames/s and peak memory.

The dataset holds 120 annotated 640x480 frames (rgb, depth, filled depth, raw depth, labels,
instances): about 400 MB uncompressed. Reading one frame must touch only that frame; the peak
resident memory while reading random frames is reported next to the dataset's size.
Run: ``make bench`` or ``.venv/bin/python -m pytest bench/bench_store.py --benchmark-only``.
"""

from __future__ import annotations

import numpy as np
import pytest

from nyud.records import Annotation, Frame
from nyud.store import DatasetStore

N_FRAMES = 120
H, W = 480, 640


def _peak_rss_reset() -> None:
    with open("/proc/self/clear_refs", "w") as handle:
        handle.write("5")


def _peak_rss_mb() -> float:
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _rss_mb() -> float:
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("store")
    store = DatasetStore(root)
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:H, 0:W]
    with store.create("bench", "1.0.0", names=("wall", "floor", "table")) as writer:
        for i in range(N_FRAMES):
            # smooth images with noise: compress like real frames, not like white noise
            rgb = np.stack([(xx + i) % 256, (yy * 2) % 256, (xx + yy) % 256], -1).astype(np.uint8)
            rgb = np.clip(rgb + rng.integers(0, 8, rgb.shape), 0, 255).astype(np.uint8)
            depth = (1.0 + yy / H * 3 + rng.normal(0, 0.01, (H, W))).astype(np.float32)
            depth[rng.random((H, W)) < 0.05] = np.nan
            labels = np.ones((H, W), np.uint16)
            labels[H // 2:] = 2
            labels[200:300, 200:400] = 3
            frame = Frame(rgb=rgb, depth=depth, filled_depth=np.nan_to_num(depth, nan=2.0),
                          raw_depth=np.full((H, W), 800, np.uint16), frame_id=f"s_{i % 10:04d}/d-{i}",
                          scene_id=f"s_{i % 10:04d}", scene_type="s")
            writer.add_frame(frame, Annotation(labels, (labels > 0).astype(np.uint16), ("wall", "floor", "table")))
    return store.open("bench", "1.0.0")


def test_random_access_frame_reads(benchmark, dataset):
    rng = np.random.default_rng(1)
    ids = dataset.frame_ids
    dataset.read_frame(ids[0])  # open the file outside the timing
    baseline = _rss_mb()
    _peak_rss_reset()

    def read_one():
        fid = ids[int(rng.integers(len(ids)))]
        frame = dataset.read_frame(fid)
        ann = dataset.read_annotation(fid)
        return frame.rgb.shape, ann.labels.shape

    benchmark.pedantic(read_one, rounds=60, iterations=1)
    peak = _peak_rss_mb()
    bytes_per_frame = H * W * (3 + 4 + 4 + 2 + 2 + 2)
    benchmark.extra_info.update({
        "frames_per_s": round(1.0 / benchmark.stats.stats.median, 1),
        "peak_rss_mb": round(peak, 1),
        "rss_before_reads_mb": round(baseline, 1),
        "dataset_uncompressed_mb": round(N_FRAMES * bytes_per_frame / 2**20, 1),
        "file_mb": round((dataset.directory / "data.h5").stat().st_size / 2**20, 1),
    })
    print("\nstore random access:", benchmark.extra_info)
    # reading one frame must not load the dataset: the peak stays far below its size
    assert peak - baseline < 0.25 * N_FRAMES * bytes_per_frame / 2**20
