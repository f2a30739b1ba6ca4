"""Issue 13 speed items, each against the obvious implementation in the same run.

* ``nyud diff`` label comparison of one 480 x 640 frame with the 894-name NYU vocabulary
  renumbered: class names through object arrays (the old code) vs one integer remap table
  (:func:`nyud.store.diff.label_remap`).
* ``nyud extract`` source handling of one 640 x 480 frame (resume hash + decode): reading each
  source file twice (once to hash, once to decode: the old code) vs once
  (:func:`nyud.capture.extract.read_sources`). The files come from the page cache here, so
  this is the CPU/copy cost; on a cold disk or network file system the saved read is larger.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from nyud import __version__, rawdump
from nyud.camera import CameraParams
from nyud.capture.extract import ExtractOptions, decode_sources, input_key_of, read_sources
from nyud.capture.reader import read_raw_frame
from nyud.capture.sync import SyncedFrame
from nyud.records import AccelSample
from nyud.store.diff import label_remap

NAMES = tuple(f"class_{k:03d}" for k in range(894))


@pytest.fixture(scope="module")
def labels():
    rng = np.random.default_rng(0)
    la = rng.integers(0, 895, (480, 640)).astype(np.uint16)
    perm = rng.permutation(894)                      # b = a's names in another order
    names_b = tuple(NAMES[i] for i in perm)
    new_id = np.zeros(895, np.uint16)
    new_id[1 + perm] = np.arange(1, 895)
    lb = new_id[la]
    lb[:10] = 0                                      # ten rows really changed
    return la, lb, names_b, int(np.count_nonzero(la[:10]))


def _by_object_names(la, lb, names_a, names_b):
    a = np.array(("",) + names_a, dtype=object)[la]
    b = np.array(("",) + names_b, dtype=object)[lb]
    return int(np.count_nonzero(a != b))


def _by_remap(la, lb, names_a, names_b):
    return int(np.count_nonzero(label_remap(names_a, names_b)[la] != lb))


@pytest.mark.parametrize("method", ["object-names", "integer-remap"])
def test_diff_label_compare(benchmark, labels, method):
    la, lb, names_b, expected = labels
    run = _by_object_names if method == "object-names" else _by_remap
    assert benchmark(run, la, lb, NAMES, names_b) == expected
    benchmark.extra_info["ms_per_frame"] = 1000 * benchmark.stats.stats.mean


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    folder = tmp_path_factory.mktemp("scene") / "office_0001"
    rng = np.random.default_rng(1)
    with rawdump.RawDumpWriter(folder) as w:
        w.write_accel(1.0, 1, AccelSample(0, -819, 0))
        w.write_depth(1.001, 2, (880 + rng.integers(0, 40, (480, 640))).astype(np.uint16))
        w.write_rgb(1.01, 3, rng.integers(0, 256, (480, 640, 3), dtype=np.uint8))
    names = sorted(p.name for p in folder.iterdir() if p.name != rawdump.INDEX_NAME)
    accel, depth, rgb = names
    return folder, SyncedFrame(depth=depth, rgb=rgb, accel=accel, depth_time=1.001, rgb_time=1.01,
                               accel_time=1.0)


def _read_twice(folder, frame, options):
    """The old code: sha256 of each file's bytes for the key, then read them again to decode."""
    record = {"sources": {k: [n, hashlib.sha256((folder / n).read_bytes()).hexdigest()]
                          for k, n in (("depth", frame.depth), ("rgb", frame.rgb), ("accel", frame.accel))},
              "camera": options.camera.to_dict(), "mode": options.mode, "nyud": __version__}
    key = hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()
    return key, read_raw_frame(folder, frame.depth, frame.rgb, frame.accel)


def _read_once(folder, frame, options):
    sources = read_sources(folder, frame)
    return input_key_of(sources, options), decode_sources(folder, sources)


@pytest.mark.parametrize("method", ["read-twice", "read-once"])
def test_extract_source_reads(benchmark, scene, method):
    folder, frame = scene
    options = ExtractOptions(camera=CameraParams.nyu_v2())
    run = _read_twice if method == "read-twice" else _read_once
    key, raw = benchmark(run, folder, frame, options)
    assert key == _read_once(folder, frame, options)[0] and raw.raw_depth.shape == (480, 640)
    benchmark.extra_info["ms_per_frame"] = 1000 * benchmark.stats.stats.mean
