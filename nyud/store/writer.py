"""Writing a new dataset version atomically: :class:`VersionWriter`.

A version is written into a hidden temporary folder beside its target
(``<root>/<name>/.tmp-<version>-<random>``); only when everything is written and fsync'ed is
the folder renamed to ``<root>/<name>/<version>``. An exception, Ctrl-C or a kill before that
leaves no visible version and never touches an existing one. Leftover temporary folders of
killed writers are invisible to readers and removed by :meth:`DatasetStore.clean`.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
from pathlib import Path

import numpy as np

from nyud import __version__
from nyud.camera import CameraParams
from nyud.errors import DatasetError, ValidationError
from nyud.io import atomic_write_text, ensure_free_space, fsync_directory
from nyud.records import Annotation, Frame
from nyud.store import encoding
from nyud.store.hashing import hash_array, hash_file, hash_json
from nyud.store.version import (
    CHANGELOG,
    DATA_FILE,
    FORMAT,
    MANIFEST,
    content_hash_of,
    frame_hash_of,
    manifest_hash_of,
    verify_version,
)

_COMPRESSION = {"compression": "gzip", "compression_opts": 1, "shuffle": True}


def _chunks(shape: tuple[int, ...]) -> tuple[int, ...] | None:
    if len(shape) < 2 or 0 in shape:
        return None
    rows = max(1, min(shape[0], 120))
    return (rows, *shape[1:])


#: extras that are voxel grids, not images: name -> shape (the completion task's camera grid,
#: ``nyud.metrics.completion.GRID_SHAPE``; tests check the two agree)
GRID_EXTRAS = {"completion_occupied": (128, 96, 128), "completion_evaluated": (128, 96, 128)}


class VersionWriter:
    """Collects frames, splits and metadata of one version; see :meth:`DatasetStore.create`."""

    def __init__(self, target: Path, temp: Path, *, name: str, version: str, names: tuple[str, ...],
                 camera: CameraParams, parent: str | None, config: dict | None, changelog: str) -> None:
        import h5py

        self.target, self.temp = target, temp
        self.name, self.version, self.parent = name, version, parent
        self.names = tuple(names)
        self.camera = camera
        self.config = dict(config or {})
        self.changelog = changelog
        self.splits: dict[str, dict[str, list[str]]] = {}
        self.frames: dict[str, dict] = {}
        self.scenes: set[str] = set()
        self.annotated = 0
        self.relations = 0
        self._h5 = h5py.File(temp / DATA_FILE, "w", track_order=True)
        self._h5.create_group("frames", track_order=True)

    def add_frame(self, frame: Frame, annotation: Annotation | None = None,
                  extras: dict[str, np.ndarray] | None = None) -> None:
        """Store one frame (and its annotation) under ``frame.frame_id``.

        ``extras`` are optional named ground-truth arrays of the frame beyond the annotation,
        e.g. ``{"extent": bool (H, W)}`` for scene-completion scoring.
        """
        fid = frame.frame_id
        problem = encoding.frame_id_problem(fid)
        if problem is not None:
            raise ValidationError(problem, field="frame_id", got=fid)
        if fid in self.frames:
            raise ValidationError("frame added twice", frame=fid, field="frame_id")
        if annotation is not None:
            if annotation.names != self.names:
                raise ValidationError("annotation vocabulary differs from the dataset's", frame=fid,
                                      field="names", expected=f"{len(self.names)} names",
                                      got=f"{len(annotation.names)} names")
            if annotation.shape != (frame.height, frame.width):
                raise ValidationError("annotation size differs from the frame's", frame=fid,
                                      field="labels", expected=(frame.height, frame.width), got=annotation.shape)
        for name, array in (extras or {}).items():
            if not name.isidentifier():
                raise ValidationError("extra array names are identifiers", frame=fid, field="extras", got=name)
            expected = GRID_EXTRAS.get(name)
            if expected is not None:
                if np.asarray(array).shape != expected:
                    raise ValidationError("extra voxel grid has the wrong shape", frame=fid,
                                          field=f"extras.{name}", expected=expected,
                                          got=np.asarray(array).shape)
            elif np.asarray(array).shape[:2] != (frame.height, frame.width):
                raise ValidationError("extra array size differs from the frame's", frame=fid,
                                      field=f"extras.{name}", expected=(frame.height, frame.width),
                                      got=np.asarray(array).shape)
        encoded = encoding.encode(frame, annotation, extras)
        # twice the uncompressed size: HDF5 may still hold the previous frame's chunks
        ensure_free_space(self.temp, 2 * sum(a.nbytes for a in encoded.arrays.values()),
                          what=f"store frame {fid} of {self.name}@{self.version}")
        group = self._h5.create_group(f"frames/{fid}")
        hashes = {}
        for key, array in encoded.arrays.items():
            group.create_dataset(key.replace(":", "_"), data=array, chunks=_chunks(array.shape),
                                 track_times=False, **(_COMPRESSION if array.ndim >= 2 and array.size else {}))
            hashes[key] = hash_array(array)
        group.attrs["meta"] = encoding.meta_to_attr(encoded.meta)
        entry = {"arrays": hashes, "meta": hash_json(encoded.meta), "scene_id": frame.scene_id,
                 "annotated": annotation is not None}
        entry["hash"] = frame_hash_of(entry)
        self.frames[fid] = entry
        self.scenes.add(frame.scene_id)
        if annotation is not None:
            self.annotated += 1
            self.relations += len(annotation.support)

    def set_splits(self, splits: dict[str, dict[str, list[str]]]) -> None:
        """Named split sets, e.g. ``{"default": {"train": [...], "test": [...]}}``."""
        clean: dict[str, dict[str, list[str]]] = {}
        for set_name, parts in splits.items():
            clean[str(set_name)] = {str(part): [str(f) for f in ids] for part, ids in parts.items()}
        self.splits = clean

    def _check_splits(self) -> None:
        for set_name, parts in self.splits.items():
            for part, ids in parts.items():
                unknown = [f for f in ids if f not in self.frames]
                if unknown:
                    raise ValidationError("split names frames that are not in the version",
                                          field=f"splits.{set_name}.{part}", got=unknown[:5])

    def _finish(self) -> Path:
        self._check_splits()
        self._close_data_file()
        changelog = self.changelog or f"- First version of {self.name}.\n"
        atomic_write_text(self.temp / CHANGELOG,
                          f"# {self.name} {self.version}\n\n"
                          f"Parent version: {self.parent or 'none'}\n\n{changelog.rstrip()}\n")
        files = {}
        for file in (DATA_FILE, CHANGELOG):
            path = self.temp / file
            files[file] = {"sha256": hash_file(path), "size": path.stat().st_size}
        manifest = {
            "format": FORMAT,
            "name": self.name,
            "version": self.version,
            "parent": self.parent,
            "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "nyud_version": __version__,
            "config": _jsonable(self.config),
            "counts": {"frames": len(self.frames), "annotated": self.annotated,
                       "scenes": len(self.scenes), "support_relations": self.relations},
            "names": list(self.names),
            "camera": _jsonable(self.camera.to_dict()),
            "splits": self.splits,
            "frames": self.frames,
            "files": files,
        }
        manifest["content_hash"] = content_hash_of(manifest)
        manifest["manifest_hash"] = manifest_hash_of(manifest)
        atomic_write_text(self.temp / MANIFEST, json.dumps(manifest, indent=1) + "\n")
        for file in (DATA_FILE, CHANGELOG, MANIFEST):
            path = self.temp / file
            with open(path, "rb") as handle:
                os.fsync(handle.fileno())
            os.chmod(path, 0o444)
        # the folder's own entries must be durable before its new name is (a power loss must
        # not leave a visible version without all of its files)
        fsync_directory(self.temp, strict=True)
        # a write failure the HDF5 library could not report shows up here, before the rename
        report = verify_version(self.temp, expected_ref=(self.name, self.version))
        if not report.ok:
            raise DatasetError("the written version does not read back as written (disk full or "
                               f"failing?): {report.problems[0]}", path=self.temp)
        os.chmod(self.temp, 0o555)
        try:
            os.rename(self.temp, self.target)
        except OSError:
            raise DatasetError("version already exists (versions are immutable)", path=self.target) from None
        fsync_directory(self.target.parent, strict=True)
        return self.target

    def _close_data_file(self) -> None:
        """Flush and close ``data.h5``, raising the write errors h5py cannot raise elsewhere."""
        try:
            self._h5.flush()
        except (OSError, RuntimeError) as exc:
            raise DatasetError(f"writing the version failed ({str(exc).splitlines()[0]})",
                               path=self.temp / DATA_FILE) from None
        finally:
            h5, self._h5 = self._h5, None
            try:
                h5.close()
            except (OSError, RuntimeError) as exc:
                raise DatasetError(f"writing the version failed ({str(exc).splitlines()[0]})",
                                   path=self.temp / DATA_FILE) from None

    def _abort(self) -> None:
        if self._h5 is not None:
            try:
                self._h5.close()
            except Exception:  # noqa: BLE001 - best effort while already failing
                pass
            self._h5 = None
        remove_tree(self.temp)


def remove_tree(folder: Path) -> None:
    """Remove a (possibly read-only) folder tree; best effort."""
    if not folder.exists():
        return
    for root, dirs, _files in os.walk(folder):
        for name in (root, *(os.path.join(root, d) for d in dirs)):
            try:
                os.chmod(name, 0o755)
            except OSError:
                pass
    shutil.rmtree(folder, ignore_errors=True)


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value
