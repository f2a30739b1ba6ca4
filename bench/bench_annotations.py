"""LabelMe import throughput (files/s) on synthetic-capture-like XML files, against the obvious way.

``N_FILES`` MIT LabelMe XML files of 640x480 frames are generated once, each with ``N_OBJECTS``
polygons of 12-40 vertices named like the synthetic annotators' (``cup2``, ``night stand1``,
some in several pieces), listed far to near. Measured:

- ``nyud``: :func:`nyud.annotations.importer.import_labelme` (parse, name normalisation,
  instance numbering, OpenCV rasterisation, compositing, self-intersection checks);
- ``obvious``: what labelme2voc does: ElementTree parse, one full-size PIL ``ImageDraw.polygon``
  canvas per polygon, converted to a boolean mask and painted into the label and instance maps
  in file order (names looked up exactly, no checks).

Run: ``make bench`` or ``.venv/bin/python -m pytest bench/bench_annotations.py --benchmark-only``.
Files/s = ``N_FILES / mean seconds`` (in ``extra_info``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from nyud.annotations import vocab
from nyud.annotations.importer import import_labelme
from nyud.annotations.labelme import labelme_xml

N_FILES = 24
N_OBJECTS = 40
H, W = 480, 640
CLASSES = ("wall", "floor", "ceiling", "table", "chair", "cup", "book", "night stand", "picture",
           "lamp", "pillow", "bottle", "cabinet", "window")


def _blob(rng: np.random.Generator, cx: float, cy: float, r: float, n: int) -> np.ndarray:
    # a star-shaped (simple) polygon around (cx, cy), like a traced object outline
    angles = np.sort(rng.uniform(0, 2 * np.pi, n))
    radii = r * rng.uniform(0.6, 1.0, n)
    return np.round(np.c_[cx + radii * np.cos(angles), cy + radii * np.sin(angles)], 1)


@pytest.fixture(scope="module")
def labelme_dir(tmp_path_factory) -> Path:
    return make_files(tmp_path_factory.mktemp("bench_labelme"))


def make_files(root: Path) -> Path:
    """Write the benchmark's LabelMe files into ``root``."""
    rng = np.random.default_rng(0)
    for f in range(N_FILES):
        scene = root / f"office_{f // 3 + 1:04d}"
        scene.mkdir(exist_ok=True)
        objects, counts = [], {}
        for k in range(N_OBJECTS):
            cls = CLASSES[int(rng.integers(len(CLASSES)))]
            counts[cls] = counts.get(cls, 0) + 1
            name = f"{cls}{counts[cls]}"
            r = rng.uniform(10, 160) * (1 - k / (1.5 * N_OBJECTS))  # far (big) to near (small)
            cx, cy = rng.uniform(0, W), rng.uniform(0, H)
            pieces = 2 if rng.random() < 0.15 else 1
            for p in range(pieces):
                objects.append((name, np.clip(_blob(rng, cx + 40 * p, cy, r, int(rng.integers(12, 41))),
                                              0, [W - 1, H - 1])))
        (scene / f"d-{f}.0-{f}.xml").write_bytes(labelme_xml(objects, H, W, filename=f"d-{f}.jpg"))
    return root


def obvious_import(folder: Path) -> dict:
    """labelme2voc-style import: PIL canvas per polygon, exact names, no checks."""
    from PIL import Image, ImageDraw

    ids = vocab.names_to_ids
    out = {}
    for path in sorted(folder.rglob("*.xml")):
        root = ET.parse(path).getroot()
        h, w = int(root.find("imagesize/nrows").text), int(root.find("imagesize/ncols").text)
        labels = np.zeros((h, w), np.uint16)
        instances = np.zeros((h, w), np.uint16)
        for obj in root.iter("object"):
            name = obj.find("name").text
            base = name.rstrip("0123456789")
            inst = int(name[len(base):] or 1)
            points = [(float(pt.find("x").text), float(pt.find("y").text))
                      for pt in obj.find("polygon").findall("pt")]
            canvas = Image.new("L", (w, h), 0)
            ImageDraw.Draw(canvas).polygon(points, outline=1, fill=1)
            mask = np.array(canvas, dtype=bool)
            labels[mask], instances[mask] = ids.get(base, 0), inst
        out[f"{path.parent.name}/{path.stem}"] = (labels, instances)
    return out


def test_import_nyud(benchmark, labelme_dir):
    anns, report = benchmark.pedantic(lambda: import_labelme(labelme_dir), rounds=3, iterations=1)
    assert len(anns) == N_FILES and report.skipped == 0
    benchmark.extra_info["files_per_s"] = N_FILES / benchmark.stats.stats.mean
    benchmark.extra_info["objects_per_file"] = N_OBJECTS


def test_import_obvious(benchmark, labelme_dir):
    out = benchmark.pedantic(lambda: obvious_import(labelme_dir), rounds=3, iterations=1)
    assert len(out) == N_FILES
    benchmark.extra_info["files_per_s"] = N_FILES / benchmark.stats.stats.mean


def test_same_result_as_obvious(labelme_dir):
    # not a timing: the two agree except on a thin rim (see docs/annotations.md)
    ours, _ = import_labelme(labelme_dir)
    theirs = obvious_import(labelme_dir)
    for frame_id, (labels, _) in theirs.items():
        assert np.mean(ours[frame_id].labels == labels) > 0.97
