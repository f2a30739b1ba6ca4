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
returns an :class:`ExportReport`. The dataset is never modified.

:func:`export` (what ``nyud export`` runs) writes the whole export into a hidden temporary
folder beside the output (``.<out>.export-<random>``) and renames it into place only when
complete, so a failed export (disk full, Ctrl-C) leaves nothing, and a re-export never mixes
with an earlier one's files. An existing non-empty output is refused unless ``force=True``,
and even then only an earlier nyud export (it has the :data:`EXPORT_MARKER` file) is replaced.
Outputs inside the dataset store (or containing it) are refused.
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from nyud.errors import DatasetError, UserError
from nyud.records import Annotation, Frame

FORMATS = ("nyu-mat", "png", "coco")
#: written into every export folder: what it holds, so ``--force`` replaces only exports
EXPORT_MARKER = ".nyud-export.json"
EXPORT_TEMP_INFIX = ".export-"
EXPORT_OLD_INFIX = ".old-"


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


def iter_records(ds: DatasetLike, frame_ids: Sequence[str],
                 out_dir: str | Path | None = None) -> Iterator[tuple[Frame, Annotation | None]]:
    """Read frames one at a time (an export never holds more than one frame in memory).

    With ``out_dir``, each frame id is checked to be a safe relative path (exports turn ids
    into folders) and the free space of ``out_dir`` must hold the frame's arrays twice.
    """
    from nyud.io import ensure_free_space
    from nyud.store.encoding import frame_id_problem

    for fid in frame_ids:
        problem = frame_id_problem(fid)
        if problem is not None:
            raise DatasetError(problem, frame=fid, field="frame_id")
        frame, annotation = ds.read_frame(fid), ds.read_annotation(fid)
        if out_dir is not None:
            size = sum(a.nbytes for a in (frame.rgb, frame.depth, frame.filled_depth, frame.raw_depth)
                       if a is not None) + (annotation.labels.nbytes * 2 if annotation is not None else 0)
            ensure_free_space(out_dir, 2 * size, what=f"export frame {fid}")
        yield frame, annotation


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


def check_output(out_dir: Path, *, force: bool = False, store_root: str | Path | None = None) -> None:
    """Refuse an output folder an export must not write (see the module docstring)."""
    target = out_dir.resolve()
    if store_root is not None:
        root = Path(store_root).resolve()
        if target == root or root in target.parents or target in root.parents:
            raise UserError("the export output must be outside the dataset store (versions are "
                            "immutable)", path=out_dir, expected=f"a folder outside {store_root}",
                            got=str(out_dir))
    if out_dir.is_symlink() or (out_dir.exists() and not out_dir.is_dir()):
        raise UserError("the export output must be a folder, not an existing file or link", path=out_dir)
    if out_dir.is_dir() and any(out_dir.iterdir()):
        if not force:
            raise UserError("the export output folder is not empty (its old files would mix with "
                            "the new export); choose a new folder or pass --force to replace an "
                            "earlier export", path=out_dir)
        if not (out_dir / EXPORT_MARKER).is_file():
            raise UserError(f"--force replaces only an earlier nyud export (with {EXPORT_MARKER}); "
                            "this folder is not one: remove it yourself", path=out_dir)


def export(ds: DatasetLike, fmt: str, out_dir: str | Path, *, force: bool = False,
           store_root: str | Path | None = None, **options) -> ExportReport:
    """Export ``ds`` in format ``fmt`` (one of :data:`FORMATS`) into ``out_dir``.

    Written into a temporary folder and swapped in when complete (module docstring);
    ``force`` replaces an earlier export in ``out_dir``; ``store_root`` is the dataset store,
    which the output must stay out of.
    """
    from nyud.io import fsync_directory

    run = _exporter(fmt)
    out_dir = Path(out_dir)
    check_output(out_dir, force=force, store_root=store_root)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    token = secrets.token_hex(4)
    temp = out_dir.parent / f".{out_dir.name}{EXPORT_TEMP_INFIX}{token}"
    old = out_dir.parent / f".{out_dir.name}{EXPORT_OLD_INFIX}{token}"
    temp.mkdir()
    try:
        report = run(ds, temp, **options)
        marker = {"format": fmt, "dataset": getattr(ds, "ref", None),
                  "content_hash": getattr(ds, "content_hash", None)}
        from nyud.io import atomic_write_text

        atomic_write_text(temp / EXPORT_MARKER, json.dumps(marker, indent=1) + "\n")
        fsync_directory(temp, strict=True)
        if out_dir.is_dir():
            os.rename(out_dir, old)
        os.rename(temp, out_dir)
    except BaseException:
        _remove(temp)
        if old.exists() and not out_dir.exists():
            os.rename(old, out_dir)  # put the earlier export back
        raise
    fsync_directory(out_dir.parent)
    _remove(old)
    report.out_dir = out_dir
    report.files = [out_dir / Path(f).relative_to(temp) for f in report.files]
    return report


def leftovers(folder: str | Path) -> list[Path]:
    """Temporary files and folders of exports into ``folder`` that did not finish."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if p.name.startswith(".") and (
        EXPORT_TEMP_INFIX in p.name or EXPORT_OLD_INFIX in p.name or p.name.endswith(".tmp")))


def _remove(path: Path) -> None:
    import shutil

    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists():
        path.unlink(missing_ok=True)


def _exporter(fmt: str):
    if fmt == "nyu-mat":
        from nyud.export.nyu_mat import export_nyu_mat as run
    elif fmt == "png":
        from nyud.export.png import export_png as run
    elif fmt == "coco":
        from nyud.export.coco import export_coco as run
    else:
        raise DatasetError("unknown export format", field="format", expected=" | ".join(FORMATS),
                           got=fmt)
    return run
