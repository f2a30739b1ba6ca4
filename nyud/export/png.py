"""``--format png``: one folder per frame, as the common NYU PNG derivatives lay it out.

::

    OUT/index.json                          dataset ref, content hash, frame list, depth scale
    OUT/names.txt                           line k = class name of label k (1-based)
    OUT/splits/<split set>/<part>.txt       frame ids, one per line
    OUT/<scene_id>/<depth stem>/rgb.png          8-bit RGB
    OUT/<scene_id>/<depth stem>/depth.png        16-bit, millimetres: filled depth if the frame
                                                 has it (NYU ``depths``), else measured depth
    OUT/<scene_id>/<depth stem>/raw_depth.png    16-bit, millimetres, 0 = no measurement
                                                 (NYU ``rawDepths``)
    OUT/<scene_id>/<depth stem>/labels.png       16-bit class labels (0 = unlabelled)
    OUT/<scene_id>/<depth stem>/instances.png    16-bit instance within class
    OUT/<scene_id>/<depth stem>/frame.json       scene, timestamps, accelerometer

Depth in millimetres is ``round(1000 * metres)`` (:func:`nyud.export.metres_to_mm`), the
convention of Gupta's ``depth.png`` / ``rawdepth.png`` and the NICR and curfil converters.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from nyud.errors import InputFormatError
from nyud.export import (
    DatasetLike,
    ExportReport,
    iter_records,
    metres_to_mm,
    prepare_output,
    select_frames,
)
from nyud.io import atomic_write_bytes, atomic_write_text
from nyud.records import Annotation, Frame

DEPTH_SCALE = 1000  # PNG units per metre


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of a uint8 (H, W) / (H, W, 3 RGB) or uint16 (H, W) image (OpenCV)."""
    import cv2

    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    ok, data = cv2.imencode(".png", np.ascontiguousarray(image))
    if not ok:  # pragma: no cover - OpenCV fails only on unsupported dtypes
        raise InputFormatError("PNG encoding failed", field="image", got=str(image.dtype))
    return data.tobytes()


def read_png(path: str | Path) -> np.ndarray:
    """Read a PNG written by :func:`encode_png` (RGB order, 16-bit kept)."""
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputFormatError("not a readable PNG", path=path)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return image


def frame_folder(out_dir: str | Path, frame_id: str) -> Path:
    scene, _, stem = frame_id.partition("/")
    return Path(out_dir) / scene / stem


def write_frame_pngs(folder: Path, frame: Frame, annotation: Annotation | None) -> list[Path]:
    """Write one frame's PNGs and ``frame.json`` into ``folder``; returns the paths."""
    depth = frame.filled_depth if frame.filled_depth is not None else frame.depth
    images = {"rgb.png": frame.rgb, "depth.png": metres_to_mm(depth),
              "raw_depth.png": metres_to_mm(frame.depth)}
    if annotation is not None:
        images["labels.png"] = annotation.labels.astype(np.uint16)
        images["instances.png"] = annotation.instances.astype(np.uint16)
    written = []
    for name, image in images.items():
        atomic_write_bytes(folder / name, encode_png(image))
        written.append(folder / name)
    accel = frame.accel
    meta = {"frame_id": frame.frame_id, "scene_id": frame.scene_id,
            "scene_type": frame.scene_type, "rgb_time": frame.rgb_time,
            "depth_time": frame.depth_time, "accel_time": frame.accel_time,
            "accel": None if accel is None else [accel.x, accel.y, accel.z, accel.tilt_angle,
                                                 accel.tilt_status],
            "depth_is_filled": frame.filled_depth is not None,
            "depth_scale": DEPTH_SCALE}
    atomic_write_text(folder / "frame.json", json.dumps(meta, indent=1) + "\n")
    written.append(folder / "frame.json")
    return written


def export_png(ds: DatasetLike, out_dir: str | Path, *, annotated_only: bool = True,
               split_set: str | None = None, part: str | None = None) -> ExportReport:
    """Write the PNG layout of the module docstring for the selected frames."""
    from nyud.progress import track

    out_dir = prepare_output(out_dir)
    report = ExportReport("png", out_dir)
    ids = select_frames(ds, split_set=split_set, part=part, annotated_only=annotated_only)
    for frame, annotation in track(iter_records(ds, ids, out_dir), total=len(ids), desc="png"):
        report.files.extend(write_frame_pngs(frame_folder(out_dir, frame.frame_id), frame,
                                             annotation))
    report.frames = len(ids)
    atomic_write_text(out_dir / "names.txt", "".join(f"{n}\n" for n in ds.names))
    chosen = set(ids)
    for set_name, parts in ds.splits.items():
        for part_name, members in parts.items():
            kept = [f for f in members if f in chosen]
            atomic_write_text(out_dir / "splits" / set_name / f"{part_name}.txt",
                              "".join(f"{f}\n" for f in kept))
    index = {"dataset": getattr(ds, "ref", None), "content_hash": getattr(ds, "content_hash", None),
             "depth_scale": DEPTH_SCALE, "frames": ids}
    atomic_write_text(out_dir / "index.json", json.dumps(index, indent=1) + "\n")
    report.files.extend([out_dir / "names.txt", out_dir / "index.json"])
    return report
