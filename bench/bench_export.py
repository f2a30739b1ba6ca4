"""nyu-mat import and export throughput (frames/s) and peak memory, against the obvious way.

A v7.3-like ``nyu_depth_v2_labeled.mat`` of ``N_FRAMES`` 640x480 frames (~4 MB of arrays per
frame, the official file's per-frame size) is generated once. Measured:

- ``import``: :func:`nyud.export.nyu_mat.import_nyu_mat` streaming frame by frame into the
  store, versus the obvious loader that reads every variable whole (``np.array(f["images"])``,
  as the NICR converter does) before storing the frames;
- ``export``: :func:`nyud.export.nyu_mat.export_nyu_mat` (gzip level 1 and uncompressed),
  versus the obvious writer that stacks all frames into full arrays and writes each variable
  in one call.

Peak memory is the child process's peak resident set (``VmHWM``), each variant in a fresh
process so they do not share a high-water mark; the official 1449-frame file would need
~5.6 GB for the whole-array approach, and the streaming figures do not grow with N.
Run: ``make bench`` or ``.venv/bin/python -m pytest bench/bench_export.py --benchmark-only``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

HERE = Path(__file__).resolve()
N_FRAMES = 40
H, W = 480, 640
NAMES = ("wall", "floor", "table", "chair", "cup")


def _peak_rss_mb() -> float:
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def make_source(path: Path, n: int = N_FRAMES) -> Path:
    """An official-layout labelled file of smooth, noisy frames (compress like real ones)."""
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:H, 0:W]
    with h5py.File(path, "w", userblock_size=512) as f:
        images = f.create_dataset("images", (n, 3, W, H), np.uint8)
        depths = f.create_dataset("depths", (n, W, H), np.float32)
        raws = f.create_dataset("rawDepths", (n, W, H), np.float32)
        labels = f.create_dataset("labels", (n, W, H), np.uint16)
        instances = f.create_dataset("instances", (n, W, H), np.uint8)
        refs = f.create_group("#refs#")
        string_refs = {k: [] for k in ("scenes", "sceneTypes", "rawRgbFilenames", "rawDepthFilenames")}
        for i in range(n):
            rgb = np.stack([(xx + i) % 256, (yy * 2) % 256, (xx + yy) % 256], -1).astype(np.uint8)
            rgb = np.clip(rgb + rng.integers(0, 8, rgb.shape), 0, 255).astype(np.uint8)
            depth = (1.0 + yy / H * 3 + rng.normal(0, 0.01, (H, W))).astype(np.float32)
            raw = depth.copy()
            raw[rng.random((H, W)) < 0.05] = 0
            lab = np.ones((H, W), np.uint16)
            lab[H // 2:] = 2
            lab[200:300, 200:400] = 3
            images[i] = rgb.transpose(2, 1, 0)
            depths[i], raws[i], labels[i] = depth.T, raw.T, lab.T
            instances[i] = (lab > 0).astype(np.uint8).T
            scene = f"office_{i // 3:04d}"
            for key, text in (("scenes", scene), ("sceneTypes", "office"),
                              ("rawRgbFilenames", f"{scene}/r-{i}.5-{i}.ppm"),
                              ("rawDepthFilenames", f"{scene}/d-{i}.5-{i}.pgm")):
                ds = refs.create_dataset(f"{key}{i}", data=np.array([ord(c) for c in text], np.uint16)[:, None])
                string_refs[key].append(ds.ref)
        for key, values in string_refs.items():
            f.create_dataset(key, data=np.array([values], dtype=h5py.ref_dtype))
        names = [refs.create_dataset(f"n{k}", data=np.array([ord(c) for c in s], np.uint16)[:, None]).ref
                 for k, s in enumerate(NAMES)]
        f.create_dataset("names", data=np.array([names], dtype=h5py.ref_dtype))
        f.create_dataset("accelData", data=np.tile([[1.0], [-800.0], [20.0], [2.0]], (1, n)))
    return path


# -- what each child process runs --------------------------------------------------------------

def child_import_streaming(src: str, root: str) -> dict:
    from nyud.export.nyu_mat import import_nyu_mat
    from nyud.store import DatasetStore

    t0 = time.perf_counter()
    import_nyu_mat(src, DatasetStore(root), "bench", "1.0.0")
    return {"seconds": time.perf_counter() - t0, "peak_mb": _peak_rss_mb()}


def child_import_whole(src: str, root: str) -> dict:
    """The obvious importer: read every variable whole, then store the frames."""
    from nyud.export.nyu_mat import NyuMatFile, NyuMatFrame, record_to_frame
    from nyud.store import DatasetStore

    t0 = time.perf_counter()
    with NyuMatFile(src) as mat:
        f = mat.h5
        images = np.array(f["images"]).transpose(0, 3, 2, 1)
        depths = np.array(f["depths"]).transpose(0, 2, 1)
        raws = np.array(f["rawDepths"]).transpose(0, 2, 1)
        labels = np.array(f["labels"]).transpose(0, 2, 1)
        instances = np.array(f["instances"]).transpose(0, 2, 1)
        accel = mat.accel()
        with DatasetStore(root).create("bench", "1.0.0", names=mat.names) as w:
            for i in range(mat.n):
                rec = NyuMatFrame(np.ascontiguousarray(images[i]), depths[i], raws[i], labels[i],
                                  instances[i], accel[:, i], scene="office_0000")
                frame, ann, _ = record_to_frame(rec, mat.names, f"office_0000/d-{i}")
                w.add_frame(frame, ann)
    return {"seconds": time.perf_counter() - t0, "peak_mb": _peak_rss_mb()}


def child_export_streaming(root: str, out: str, compression: str) -> dict:
    from nyud.export.nyu_mat import export_nyu_mat
    from nyud.store import DatasetStore

    ds = DatasetStore(root).open("bench", "1.0.0")
    t0 = time.perf_counter()
    export_nyu_mat(ds, out, compression=None if compression == "none" else "gzip",
                   support=False)
    return {"seconds": time.perf_counter() - t0, "peak_mb": _peak_rss_mb()}


def child_export_whole(root: str, out: str, compression: str) -> dict:
    """The obvious writer: stack every frame into full arrays, write each variable at once."""
    from nyud.store import DatasetStore

    ds = DatasetStore(root).open("bench", "1.0.0")
    t0 = time.perf_counter()
    frames = [ds.read_frame(fid) for fid in ds.frame_ids]
    anns = [ds.read_annotation(fid) for fid in ds.frame_ids]
    Path(out).mkdir(parents=True, exist_ok=True)
    opts = {} if compression == "none" else {"compression": "gzip", "compression_opts": 1}
    with h5py.File(Path(out) / "whole.mat", "w", userblock_size=512) as f:
        f.create_dataset("images", data=np.stack([fr.rgb for fr in frames]).transpose(0, 3, 2, 1), **opts)
        f.create_dataset("depths", data=np.stack([fr.filled_depth for fr in frames]).transpose(0, 2, 1), **opts)
        f.create_dataset("rawDepths", data=np.nan_to_num(np.stack([fr.depth for fr in frames])).transpose(0, 2, 1),
                         **opts)
        f.create_dataset("labels", data=np.stack([a.labels for a in anns]).transpose(0, 2, 1), **opts)
        f.create_dataset("instances", data=np.stack([a.instances for a in anns]).astype(np.uint8).transpose(0, 2, 1),
                         **opts)
    return {"seconds": time.perf_counter() - t0, "peak_mb": _peak_rss_mb()}


def run_child(name: str, *args: str) -> dict:
    code = (f"import runpy, json; m = runpy.run_path({str(HERE)!r}); "
            f"print(json.dumps(m[{name!r}](*{list(args)!r})))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    return make_source(tmp_path_factory.mktemp("mat") / "labeled.mat")


def test_import_throughput_and_memory(benchmark, source, tmp_path):
    counter = iter(range(100))

    def once():
        return run_child("child_import_streaming", str(source), str(tmp_path / f"s{next(counter)}"))

    result = benchmark.pedantic(once, rounds=2, iterations=1)
    whole = run_child("child_import_whole", str(source), str(tmp_path / "whole"))
    mb = N_FRAMES * H * W * (3 + 4 + 4 + 2 + 1) / 2**20
    benchmark.extra_info.update({
        "frames": N_FRAMES, "file_arrays_mb": round(mb, 1),
        "streaming_frames_per_s": round(N_FRAMES / result["seconds"], 1),
        "streaming_peak_mb": round(result["peak_mb"], 1),
        "whole_frames_per_s": round(N_FRAMES / whole["seconds"], 1),
        "whole_peak_mb": round(whole["peak_mb"], 1),
        "peak_memory_ratio_whole_over_streaming": round(whole["peak_mb"] / result["peak_mb"], 2),
    })
    print(json.dumps(benchmark.extra_info))


@pytest.mark.parametrize("compression", ["gzip", "none"])
def test_export_throughput_and_memory(benchmark, source, tmp_path, compression):
    root = tmp_path / "store"
    run_child("child_import_streaming", str(source), str(root))
    counter = iter(range(100))

    def once():
        return run_child("child_export_streaming", str(root), str(tmp_path / f"o{next(counter)}"),
                         compression)

    result = benchmark.pedantic(once, rounds=2, iterations=1)
    whole = run_child("child_export_whole", str(root), str(tmp_path / "whole"), compression)
    size = (tmp_path / "o0" / "nyu_depth_v2_labeled.mat").stat().st_size / 2**20
    benchmark.extra_info.update({
        "frames": N_FRAMES, "compression": compression, "file_mb": round(size, 1),
        "streaming_frames_per_s": round(N_FRAMES / result["seconds"], 1),
        "streaming_peak_mb": round(result["peak_mb"], 1),
        "whole_frames_per_s": round(N_FRAMES / whole["seconds"], 1),
        "whole_peak_mb": round(whole["peak_mb"], 1),
        "peak_memory_ratio_whole_over_streaming": round(whole["peak_mb"] / result["peak_mb"], 2),
    })
    print(json.dumps(benchmark.extra_info))
