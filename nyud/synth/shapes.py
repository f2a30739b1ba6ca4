"""The 16-prototype planar-surface shape set of thesis section 8.5.1 (Figure 8.4).

"16 prototypical shapes meant to resemble objects like desks, conference tables, beds, kitchen
counters"; the prototypes are split 8 train / 8 test, and each is "randomly rotated and occluded
10 times", giving 80 + 80 top-down images. The thesis prints neither the shapes nor the
occluders; ours are below (polygons in a unit square, drawn at ``size`` pixels) and
:func:`occlude` hides 1-3 random rectangles or discs placed on the shape's boundary, so that
part of every outline must be completed.

Every image is ternary: ``1`` the visible surface, ``0`` visible free space, ``-1`` unknown
(hidden). The truth is the whole surface (bool).

Files (``write_shape_set``; ``nyud synth-shapes -o DIR``)::

    DIR/shapes.json                    {"schema": "nyud.shapes/1", "seed", "size", "per_shape",
                                        "train": [names], "test": [names], "images": [...]}
    DIR/<split>/<NNN>_<name>.png       observed, 8-bit: 0 free, 1 surface, 255 unknown
    DIR/<split>/<NNN>_<name>.truth.png truth, 8-bit 0/1
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from skimage.draw import disk, polygon

from nyud.errors import InputFormatError
from nyud.io import atomic_write_bytes
from nyud.metrics.extent import boundary_pixels

UNKNOWN_PNG = 255


def _arc(cx: float, cy: float, r: float, a0: float, a1: float, n: int = 16) -> list[tuple[float, float]]:
    angles = np.linspace(np.radians(a0), np.radians(a1), n)
    return [(cx + r * np.cos(a), cy + r * np.sin(a)) for a in angles]


def _ellipse(cx, cy, rx, ry, n=48):
    angles = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return [(cx + rx * np.cos(a), cy + ry * np.sin(a)) for a in angles]


def _rounded_rect(x0, y0, x1, y1, r, n=8):
    return (_arc(x1 - r, y0 + r, r, -90, 0, n) + _arc(x1 - r, y1 - r, r, 0, 90, n)
            + _arc(x0 + r, y1 - r, r, 90, 180, n) + _arc(x0 + r, y0 + r, r, 180, 270, n))


#: name -> polygon (x, y) in the unit square, centred near (0.5, 0.5)
PROTOTYPES: dict[str, list[tuple[float, float]]] = {
    "desk": [(0.2, 0.32), (0.8, 0.32), (0.8, 0.68), (0.2, 0.68)],
    "l-desk": [(0.2, 0.2), (0.8, 0.2), (0.8, 0.42), (0.42, 0.42), (0.42, 0.8), (0.2, 0.8)],
    "conference-table": _rounded_rect(0.12, 0.34, 0.88, 0.66, 0.15),
    "round-table": _ellipse(0.5, 0.5, 0.3, 0.3),
    "oval-table": _ellipse(0.5, 0.5, 0.36, 0.22),
    "bed": [(0.27, 0.15), (0.73, 0.15), (0.73, 0.85), (0.27, 0.85)],
    "kitchen-counter": [(0.1, 0.4), (0.9, 0.4), (0.9, 0.6), (0.1, 0.6)],
    "u-counter": [(0.18, 0.18), (0.82, 0.18), (0.82, 0.82), (0.64, 0.82), (0.64, 0.38),
                  (0.36, 0.38), (0.36, 0.82), (0.18, 0.82)],
    "coffee-table": _rounded_rect(0.28, 0.36, 0.72, 0.64, 0.06),
    "kidney-desk": _arc(0.5, 0.95, 0.55, 215, 325, 20) + _arc(0.5, 0.95, 0.3, 325, 215, 20),
    "corner-desk": [(0.2, 0.2), (0.8, 0.2), (0.8, 0.45), (0.45, 0.8), (0.2, 0.8)],
    "t-table": [(0.15, 0.2), (0.85, 0.2), (0.85, 0.4), (0.6, 0.4), (0.6, 0.82), (0.4, 0.82),
                (0.4, 0.4), (0.15, 0.4)],
    "sofa-seat": [(0.15, 0.3), (0.85, 0.3), (0.85, 0.75), (0.72, 0.75), (0.72, 0.5), (0.28, 0.5),
                  (0.28, 0.75), (0.15, 0.75)],
    "night-stand": [(0.35, 0.35), (0.65, 0.35), (0.65, 0.65), (0.35, 0.65)],
    "island-counter": _rounded_rect(0.2, 0.3, 0.8, 0.7, 0.03),
    "half-round-table": [(0.2, 0.62)] + _arc(0.5, 0.62, 0.3, 180, 360, 24) + [(0.8, 0.62)],
}

#: the 8 / 8 prototype split (fixed, chosen so each side has straight, L/U and curved outlines)
TRAIN_SHAPES = ("desk", "l-desk", "round-table", "bed", "u-counter", "kidney-desk", "sofa-seat",
                "island-counter")
TEST_SHAPES = tuple(name for name in PROTOTYPES if name not in TRAIN_SHAPES)


@dataclass(frozen=True)
class ShapeImage:
    name: str          # prototype
    split: str         # "train" | "test"
    index: int         # 0..per_shape*8-1 within the split
    observed: np.ndarray  # (size, size) int8: 1, 0, -1
    truth: np.ndarray     # (size, size) bool


def draw_shape(name: str, *, size: int, angle_deg: float, scale: float = 1.0) -> np.ndarray:
    """The prototype rotated by ``angle_deg`` about the image centre, as a bool mask."""
    pts = np.asarray(PROTOTYPES[name], dtype=float) - 0.5
    a = np.radians(angle_deg)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    pts = (pts @ rot.T) * scale * size + size / 2.0
    mask = np.zeros((size, size), dtype=bool)
    rr, cc = polygon(pts[:, 1], pts[:, 0], mask.shape)
    mask[rr, cc] = True
    return mask


def occlude(truth: np.ndarray, rng: np.random.Generator, *, max_occluders: int = 3) -> np.ndarray:
    """Ternary observation: 1-3 rectangles or discs centred on boundary pixels become unknown."""
    size = truth.shape[0]
    observed = truth.astype(np.int8)
    boundary = np.argwhere(boundary_pixels(truth))
    for _ in range(int(rng.integers(1, max_occluders + 1))):
        r, c = boundary[int(rng.integers(len(boundary)))]
        extent = int(rng.integers(size // 6, size // 3))
        if rng.random() < 0.5:
            h, w = int(extent * rng.uniform(0.6, 1.4)), int(extent * rng.uniform(0.6, 1.4))
            observed[max(r - h // 2, 0):r + h // 2 + 1, max(c - w // 2, 0):c + w // 2 + 1] = -1
        else:
            rr, cc = disk((r, c), extent / 2, shape=truth.shape)
            observed[rr, cc] = -1
    return observed


def shape_set(*, seed: int = 0, size: int = 128, per_shape: int = 10) -> list[ShapeImage]:
    """All 2 x 8 x ``per_shape`` images, reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    images = []
    for split, names in (("train", TRAIN_SHAPES), ("test", TEST_SHAPES)):
        index = 0
        for name in names:
            for _ in range(per_shape):
                truth = draw_shape(name, size=size, angle_deg=float(rng.uniform(0, 360)),
                                   scale=float(rng.uniform(0.85, 1.1)))
                observed = occlude(truth, rng)
                images.append(ShapeImage(name, split, index, observed, truth))
                index += 1
    return images


def _png(array: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", array.astype(np.uint8))
    assert ok
    return buf.tobytes()


def write_shape_set(out: Path, *, seed: int = 0, size: int = 128, per_shape: int = 10) -> int:
    """Write the shape set (module docstring); returns the number of images."""
    images = shape_set(seed=seed, size=size, per_shape=per_shape)
    records = []
    for im in images:
        stem = f"{im.index:03d}_{im.name}"
        observed = np.where(im.observed < 0, UNKNOWN_PNG, im.observed).astype(np.uint8)
        atomic_write_bytes(out / im.split / f"{stem}.png", _png(observed))
        atomic_write_bytes(out / im.split / f"{stem}.truth.png", _png(im.truth))
        records.append({"split": im.split, "stem": stem, "shape": im.name})
    meta = {"schema": "nyud.shapes/1", "seed": seed, "size": size, "per_shape": per_shape,
            "train": list(TRAIN_SHAPES), "test": list(TEST_SHAPES), "images": records}
    atomic_write_bytes(out / "shapes.json", json.dumps(meta, indent=1).encode())
    return len(images)


def read_shape_set(folder: Path) -> list[ShapeImage]:
    """Read a folder written by :func:`write_shape_set` (InputFormatError naming the file)."""
    import cv2

    meta_path = Path(folder) / "shapes.json"
    try:
        meta = json.loads(meta_path.read_text())
        records = meta["images"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputFormatError(f"not a shape set ({exc.__class__.__name__})", path=meta_path,
                               field="images") from None
    images = []
    counters = {"train": 0, "test": 0}
    for rec in records:
        try:
            split, stem, name = rec["split"], rec["stem"], rec["shape"]
        except (KeyError, TypeError):
            raise InputFormatError("image record lacks split/stem/shape", path=meta_path,
                                   field="images") from None
        if split not in counters or "/" in stem or stem.startswith("."):
            raise InputFormatError("bad image record", path=meta_path, field="images", got=rec)
        obs_path = Path(folder) / split / f"{stem}.png"
        truth_path = Path(folder) / split / f"{stem}.truth.png"
        obs = cv2.imread(str(obs_path), cv2.IMREAD_UNCHANGED)
        truth = cv2.imread(str(truth_path), cv2.IMREAD_UNCHANGED)
        for arr, path, allowed in ((obs, obs_path, (0, 1, UNKNOWN_PNG)), (truth, truth_path, (0, 1))):
            if arr is None or arr.ndim != 2 or not np.all(np.isin(arr, allowed)):
                raise InputFormatError("unreadable or not a ternary/binary 8-bit image", path=path,
                                       field="pixels", expected=list(allowed))
        if obs.shape != truth.shape:
            raise InputFormatError("observation and truth differ in size", path=truth_path,
                                   field="shape", expected=obs.shape, got=truth.shape)
        observed = np.where(obs == UNKNOWN_PNG, -1, obs).astype(np.int8)
        images.append(ShapeImage(name, split, counters[split], observed, truth.astype(bool)))
        counters[split] += 1
    return images
