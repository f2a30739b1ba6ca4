"""Fixtures for the export tests: a v7.3-like labelled file written independently of nyud,
and small datasets in a store. (Helpers, plus checks that the fixture file has the layout of
nyu-formats.md section 9.)"""

from __future__ import annotations

import struct
from pathlib import Path

import h5py
import numpy as np

from nyud.records import AccelSample, Annotation, Frame, SupportRelation
from nyud.store import DatasetStore

NAMES = ("wall", "floor", "table", "cup", "chair")
SCENES = ("bedroom_0001", "bedroom_0002", "kitchen_0001a", "office_0003")


def official_like_arrays(n: int, h: int = 48, w: int = 64, seed: int = 0) -> dict:
    """Row-major frames as the official file holds them (metres, 0 = hole)."""
    rng = np.random.default_rng(seed)
    out = {"rgb": [], "depths": [], "raw": [], "labels": [], "instances": [], "accel": [],
           "scenes": [], "types": [], "rgbnames": [], "depthnames": []}
    for i in range(n):
        scene = SCENES[i % len(SCENES)]
        out["rgb"].append(rng.integers(0, 256, (h, w, 3), dtype=np.uint8))
        filled = rng.uniform(0.7, 9.0, (h, w)).astype(np.float32)
        raw = filled.copy()
        raw[rng.random((h, w)) < 0.1] = 0.0
        out["depths"].append(filled)
        out["raw"].append(raw)
        labels = np.zeros((h, w), np.uint16)
        labels[: h // 3] = 1
        labels[-h // 4:] = 2
        labels[h // 3: h // 2, 5: w // 2] = 3
        labels[h // 3: h // 3 + 4, 8:14] = 4
        labels[h // 3: h // 2, w // 2 + 2: w - 2] = 5
        inst = (labels > 0).astype(np.uint8)
        inst[h // 3: h // 2, 3 * w // 4: w - 2] = 2  # second chair
        inst[labels == 0] = 0
        out["labels"].append(labels)
        out["instances"].append(inst)
        out["accel"].append([float(rng.integers(-50, 50)), float(-800 + i), 20.0, float(i % 5)])
        out["scenes"].append(scene)
        out["types"].append(scene.rsplit("_", 1)[0])
        out["depthnames"].append(f"{scene}/d-{1316653580 + i}.471513-{1316138413 + i}.pgm")
        out["rgbnames"].append(f"{scene}/r-{1316653580 + i}.484909-{1316500621 + i}.ppm")
    return out


def write_official_like(path: Path, data: dict, names=NAMES, frames_per_chunk: int = 0) -> Path:
    """A MATLAB v7.3-like file with the official layout, written with plain h5py.

    Deliberately unlike our exporter: contiguous (unchunked, uncompressed) arrays, whole-array
    writes, refs named ``r<k>``; or, with ``frames_per_chunk``, gzip chunks that span several
    frames and a quarter of each image axis (as MATLAB may chunk).
    """
    n = len(data["rgb"])

    def array(f, name, values):
        opts = {}
        if frames_per_chunk:
            opts = {"compression": "gzip", "chunks": (frames_per_chunk, *[
                max(1, s // 4) if k >= values.ndim - 2 else s
                for k, s in enumerate(values.shape[1:], start=1)])}
        f.create_dataset(name, data=values, **opts)

    with h5py.File(path, "w", userblock_size=512) as f:
        array(f, "images", np.stack(data["rgb"]).transpose(0, 3, 2, 1))
        array(f, "depths", np.stack(data["depths"]).transpose(0, 2, 1))
        array(f, "rawDepths", np.stack(data["raw"]).transpose(0, 2, 1))
        array(f, "labels", np.stack(data["labels"]).transpose(0, 2, 1))
        array(f, "instances", np.stack(data["instances"]).transpose(0, 2, 1))
        f.create_dataset("accelData", data=np.array(data["accel"], dtype=np.float64).T)
        refs = f.create_group("#refs#")
        counter = [0]

        def char(text):
            counter[0] += 1
            ds = refs.create_dataset(f"r{counter[0]}", data=np.array([ord(c) for c in text],
                                                                      np.uint16).reshape(-1, 1))
            ds.attrs["MATLAB_class"] = np.bytes_("char")
            return ds.ref

        for var, key, count in (("names", None, len(names)), ("scenes", "scenes", n),
                                ("sceneTypes", "types", n), ("rawRgbFilenames", "rgbnames", n),
                                ("rawDepthFilenames", "depthnames", n)):
            values = names if key is None else data[key]
            cell = f.create_dataset(var, shape=(1, count), dtype=h5py.ref_dtype)
            cell[0, :] = [char(v) for v in values]
            cell.attrs["MATLAB_class"] = np.bytes_("cell")
        for var, cls in (("images", "uint8"), ("depths", "single"), ("rawDepths", "single"),
                         ("labels", "uint16"), ("instances", "uint8"), ("accelData", "double")):
            f[var].attrs["MATLAB_class"] = np.bytes_(cls)
    header = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jun  4 12:00:00 2012 HDF5 schema 1.00 ."
    with open(path, "r+b") as fh:
        fh.write(header.ljust(116, b" ") + b"\x00" * 8 + struct.pack("<H", 0x200) + b"IM")
    return path


def make_frame(i: int, scene: str, h: int = 48, w: int = 64, filled: bool = True) -> Frame:
    rng = np.random.default_rng(100 + i)
    depth = rng.uniform(0.5, 8.0, (h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.15] = np.nan
    return Frame(rgb=rng.integers(0, 256, (h, w, 3), dtype=np.uint8), depth=depth,
                 filled_depth=np.nan_to_num(depth, nan=2.5) if filled else None,
                 accel=AccelSample(5 - i, -810, 33, i % 3, 0), rgb_time=10.0 + i, depth_time=10.01 + i,
                 frame_id=f"{scene}/d-{1000 + i}.500000-{77 + i}", scene_id=scene,
                 scene_type=scene.rsplit("_", 1)[0])


def make_annotation(frame: Frame, names=NAMES) -> Annotation:
    h, w = frame.height, frame.width
    labels = np.zeros((h, w), np.uint16)
    labels[: h // 3] = 1
    labels[-h // 4:] = 2
    labels[h // 3: h // 3 + 10, 10:40] = 3
    labels[h // 3 - 4: h // 3, 15:20] = 4
    labels[h // 2: h // 2 + 6, 45:60] = 5
    instances = (labels > 0).astype(np.uint16)
    instances[h // 2: h // 2 + 6, 53:60] = 2
    support = (SupportRelation((4, 1), (3, 1), 1), SupportRelation((3, 1), (2, 1), 1),
               SupportRelation((5, 1), None, 1), SupportRelation((5, 2), (1, 1), 2))
    return Annotation(labels, instances, names, support=support, frame_id=frame.frame_id)


def make_dataset(root: Path, name: str = "tiny", version: str = "1.0.0", n: int = 6,
                 unannotated: int = 1):
    """A store with one version: ``n`` annotated frames over 3 scenes (+ unannotated ones)."""
    store = DatasetStore(root)
    ids = []
    with store.create(name, version, names=NAMES) as w:
        for i in range(n + unannotated):
            frame = make_frame(i, SCENES[i % 3])
            w.add_frame(frame, make_annotation(frame) if i < n else None)
            ids.append(frame.frame_id)
        annotated = ids[:n]
        train = [f for f in annotated if not f.startswith(SCENES[2])]
        test = [f for f in annotated if f.startswith(SCENES[2])]
        w.set_splits({"default": {"train": train, "test": test}})
    return store, store.open(name, version)


def test_official_like_file_has_the_section_9_layout(tmp_path):
    path = write_official_like(tmp_path / "x.mat", official_like_arrays(3))
    assert open(path, "rb").read(19) == b"MATLAB 7.3 MAT-file"
    with h5py.File(path, "r") as f:
        assert f["images"].shape == (3, 3, 64, 48) and f["images"].dtype == np.uint8
        assert f["depths"].shape == (3, 64, 48) and f["depths"].dtype == np.float32
        assert f["labels"].dtype == np.uint16 and f["instances"].dtype == np.uint8
        assert f["accelData"].shape == (4, 3)
        assert "".join(map(chr, f[f["scenes"][0, 2]][:, 0])) == "kitchen_0001a"
