"""Exports of a dataset version to the formats existing NYU users have code for, and imports.

=============  ===============================================================================
module         format
=============  ===============================================================================
``nyu_mat``    ``nyu_depth_v2_labeled.mat`` (MATLAB v7.3 / HDF5) + ``splits.mat`` +
               ``support_labels.mat``; also the streaming importer of such files
``png``        per-frame folders of RGB PNG, 16-bit depth PNG in millimetres, 16-bit label and
               instance PNGs
``coco``       COCO instance-segmentation JSON with RLE masks (pycocotools-compatible)
=============  ===============================================================================

Every exporter takes an opened :class:`nyud.store.DatasetVersion` (or anything with the same
``names``/``frame_ids``/``splits``/``read_frame``/``read_annotation``), writes into a folder, and
returns an :class:`ExportReport`. Files are written atomically; the dataset is never modified.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from nyud.errors import DatasetError, UserError
from nyud.records import Annotation, Frame

FORMATS = ("nyu-mat", "png", "coco")


class DatasetLike(Protocol):
    """What an exporter needs from a dataset version (:class:`nyud.store.DatasetVersion` has it)."""

    names: tuple[str, ...]
    frame_ids: list[str]
    splits: dict[str, dict[str, list[str]]]

    def read_frame(self, frame_id: str) -> Frame: ...

    def read_annotation(self, frame_id: str) -> Annotation | None: ...


@dataclass
class ExportReport:
    """What an export wrote."""

    format: str
    out_dir: Path
    frames: int = 0
    files: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"format": self.format, "out_dir": str(self.out_dir), "frames": self.frames,
                "files": [str(f) for f in self.files], "notes": list(self.notes)}


def select_frames(ds: DatasetLike, *, split_set: str | None = None, part: str | None = None,
                  annotated_only: bool = True) -> list[str]:
    """The frame ids to export, in the dataset's stored order.

    Parameters
    ----------
    split_set, part
        Restrict to one part of a split set (``part=None``: every frame).
    annotated_only
        Keep only frames that have an annotation (the labelled set), using the manifest's
        ``annotated`` flag when there is one.
    """
    ids = list(ds.frame_ids)
    if part is not None:
        set_name = split_set or "default"
        try:
            wanted = set(ds.splits[set_name][part])
        except KeyError:
            available = {s: sorted(p) for s, p in ds.splits.items()}
            raise DatasetError("no such split", field=f"splits.{set_name}.{part}",
                               expected=f"one of {available}", got=f"{set_name}/{part}") from None
        ids = [f for f in ids if f in wanted]
    if annotated_only:
        manifest = getattr(ds, "manifest", None)
        if manifest is not None and "frames" in manifest:
            ids = [f for f in ids if manifest["frames"][f].get("annotated")]
        else:
            ids = [f for f in ids if ds.read_annotation(f) is not None]
    return ids


def iter_records(ds: DatasetLike, frame_ids: Sequence[str]) -> Iterator[tuple[Frame, Annotation | None]]:
    """Read frames one at a time (an export never holds more than one frame in memory)."""
    for fid in frame_ids:
        yield ds.read_frame(fid), ds.read_annotation(fid)


def metres_to_mm(depth: np.ndarray) -> np.ndarray:
    """Depth in metres (NaN = none) to uint16 millimetres (0 = none), as NYU PNG derivatives.

    ``mm = round(1000 * d)``, clipped to 1..65535 for measured pixels; NaN becomes 0.
    """
    out = np.zeros(depth.shape, dtype=np.uint16)
    valid = np.isfinite(depth)
    out[valid] = np.clip(np.rint(depth[valid].astype(np.float64) * 1000.0), 1, 65535).astype(np.uint16)
    return out


def mm_to_metres(mm: np.ndarray) -> np.ndarray:
    """Inverse of :func:`metres_to_mm`: uint16 millimetres to float32 metres, 0 -> NaN."""
    out = mm.astype(np.float32) / np.float32(1000.0)
    out[mm == 0] = np.nan
    return out


def prepare_output(out_dir: str | Path) -> Path:
    """Create the output folder; refuse a path that is an existing file."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise UserError("the export output must be a folder, not an existing file", path=out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return out_dir


def export(ds: DatasetLike, fmt: str, out_dir: str | Path, **options) -> ExportReport:
    """Export ``ds`` in format ``fmt`` (one of :data:`FORMATS`) into ``out_dir``."""
    if fmt == "nyu-mat":
        from nyud.export.nyu_mat import export_nyu_mat as run
    elif fmt == "png":
        from nyud.export.png import export_png as run
    elif fmt == "coco":
        from nyud.export.coco import export_coco as run
    else:
        raise DatasetError("unknown export format", field="format", expected=" | ".join(FORMATS),
                           got=fmt)
    return run(ds, out_dir, **options)
