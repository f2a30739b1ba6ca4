"""Reading one immutable dataset version: :class:`DatasetVersion`.

Opening a version checks its manifest (format, required fields, the files it lists, and that
the recorded content hash matches the frame hashes it records); every frame read is checked
against its recorded array hashes, so a tampered or corrupted frame is never returned silently.
:func:`verify_version` re-hashes everything, including every file's bytes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nyud.camera import CameraParams
from nyud.errors import DatasetError
from nyud.records import Annotation, Frame
from nyud.store import encoding
from nyud.store.hashing import combine, hash_array, hash_file, hash_json

MANIFEST = "manifest.json"
DATA_FILE = "data.h5"
CHANGELOG = "CHANGELOG.md"
FORMAT = "nyud.dataset/1"
REQUIRED_KEYS = ("format", "name", "version", "parent", "created", "nyud_version", "config",
                 "counts", "names", "camera", "splits", "frames", "files", "content_hash")


def content_hash_of(manifest: dict) -> str:
    """The version's content hash from the parts of its manifest that describe content."""
    return combine({
        "format": hash_json(manifest["format"]),
        "names": hash_json(manifest["names"]),
        "camera": hash_json(manifest["camera"]),
        "splits": hash_json(manifest["splits"]),
        "frames": combine({fid: entry["hash"] for fid, entry in manifest["frames"].items()}),
    })


def frame_hash_of(entry: dict) -> str:
    return combine({**{f"array:{k}": v for k, v in entry["arrays"].items()}, "meta": entry["meta"]})


def load_manifest(directory: Path, *, check_files: bool = True) -> dict:
    path = directory / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError("dataset version has no manifest (not a dataset version, or incomplete)",
                           path=path) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"manifest is not valid JSON ({exc})", path=path) from None
    if not isinstance(manifest, dict):
        raise DatasetError("manifest must be a JSON object", path=path, got=type(manifest).__name__)
    missing = [key for key in REQUIRED_KEYS if key not in manifest]
    if missing:
        raise DatasetError("manifest lacks required fields", path=path, field=", ".join(missing))
    if manifest["format"] != FORMAT:
        raise DatasetError("unsupported dataset format", path=path, field="format",
                           expected=FORMAT, got=manifest["format"])
    for fid, entry in manifest["frames"].items():
        if frame_hash_of(entry) != entry.get("hash"):
            raise DatasetError("manifest entry does not match its recorded hash (edited manifest?)",
                               path=path, frame=fid, field="hash")
    if content_hash_of(manifest) != manifest["content_hash"]:
        raise DatasetError("manifest content hash does not match its contents (edited manifest?)",
                           path=path, field="content_hash",
                           expected=manifest["content_hash"], got=content_hash_of(manifest))
    for name, info in manifest["files"].items() if check_files else ():
        file = directory / name
        if not file.is_file():
            raise DatasetError("file listed in the manifest is missing", path=file)
        if file.stat().st_size != info["size"]:
            raise DatasetError("file size differs from the manifest", path=file, field="size",
                               expected=info["size"], got=file.stat().st_size)
    return manifest


@dataclass
class VerifyReport:
    """Outcome of :func:`verify_version`: every mismatch found, as ``(path or frame, what)``."""

    directory: Path
    checked_files: int = 0
    checked_arrays: int = 0
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


class DatasetVersion:
    """One stored dataset version, read lazily frame by frame.

    Use as a context manager (or call :meth:`close`) to release the HDF5 file. Instances can be
    pickled (e.g. sent to dask workers); the file is reopened on first use.
    """

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        self.manifest = load_manifest(self.directory)
        self._h5 = None

    # -- description ---------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.manifest["name"]

    @property
    def version(self) -> str:
        return self.manifest["version"]

    @property
    def ref(self) -> str:
        return f"{self.name}@{self.version}"

    @property
    def content_hash(self) -> str:
        return self.manifest["content_hash"]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.manifest["names"])

    @property
    def camera(self) -> CameraParams:
        return CameraParams.from_dict(self.manifest["camera"], path=self.directory / MANIFEST)

    @property
    def frame_ids(self) -> list[str]:
        return list(self.manifest["frames"])

    @property
    def splits(self) -> dict[str, dict[str, list[str]]]:
        return self.manifest["splits"]

    @property
    def config(self) -> dict:
        return self.manifest["config"]

    def split(self, part: str, split_set: str = "default") -> list[str]:
        """Frame ids of one part (``train``, ``test``, ...) of a named split set."""
        try:
            return list(self.splits[split_set][part])
        except KeyError:
            available = {s: sorted(p) for s, p in self.splits.items()}
            raise DatasetError("no such split", path=self.directory, field=f"splits.{split_set}.{part}",
                               expected=f"one of {available}", got=f"{split_set}/{part}") from None

    def __len__(self) -> int:
        return len(self.manifest["frames"])

    def __repr__(self) -> str:
        return f"DatasetVersion({self.ref}, {len(self)} frames)"

    # -- reading -------------------------------------------------------------------------------
    def _file(self):
        if self._h5 is None:
            import h5py

            self._h5 = h5py.File(self.directory / DATA_FILE, "r")
        return self._h5

    def _read_arrays(self, frame_id: str, names: tuple[str, ...]) -> tuple[dict[str, np.ndarray], dict]:
        entry = self.manifest["frames"].get(frame_id)
        if entry is None:
            raise DatasetError("no such frame in this version", path=self.directory, frame=frame_id)
        group = self._file()[f"frames/{frame_id}"]
        arrays = {}
        for key in names:
            if key not in entry["arrays"]:
                continue
            array = group[key.replace(":", "_")][()]
            if hash_array(array) != entry["arrays"][key]:
                raise DatasetError("stored array does not match its manifest hash (corrupted or tampered)",
                                   path=self.directory / DATA_FILE, frame=frame_id, field=key)
            arrays[key] = array
        meta = encoding.meta_from_attr(group.attrs["meta"])
        if hash_json(meta) != entry["meta"]:
            raise DatasetError("stored metadata does not match its manifest hash",
                               path=self.directory / DATA_FILE, frame=frame_id, field="meta")
        return arrays, meta

    def read_frame(self, frame_id: str) -> Frame:
        """The frame's images, depth and metadata (hashes checked)."""
        arrays, meta = self._read_arrays(frame_id, encoding.FRAME_ARRAYS)
        return encoding.decode_frame(frame_id, arrays, meta)

    def read_annotation(self, frame_id: str) -> Annotation | None:
        """The frame's labels, instances and support relations, or None if not annotated."""
        arrays, _ = self._read_arrays(frame_id, encoding.ANNOTATION_ARRAYS)
        return encoding.decode_annotation(frame_id, arrays, self.names)

    def extra_names(self, frame_id: str) -> list[str]:
        """Names of the extra ground-truth arrays stored with a frame."""
        entry = self.manifest["frames"].get(frame_id, {"arrays": {}})
        prefix = encoding.EXTRA_PREFIX
        return [k[len(prefix):] for k in entry["arrays"] if k.startswith(prefix)]

    def read_extras(self, frame_id: str) -> dict[str, np.ndarray]:
        """The frame's extra ground-truth arrays by name (hashes checked)."""
        prefix = encoding.EXTRA_PREFIX
        keys = tuple(prefix + name for name in self.extra_names(frame_id))
        arrays, _ = self._read_arrays(frame_id, keys)
        return {k[len(prefix):]: v for k, v in arrays.items()}

    def read_extent(self, frame_id: str) -> np.ndarray | None:
        """The frame's true extent image (bool H x W) for scene-completion scoring, if stored."""
        if "extent" not in self.extra_names(frame_id):
            return None
        return self.read_extras(frame_id)["extent"].astype(bool)

    def close(self) -> None:
        if self._h5 is not None:
            self._h5.close()
            self._h5 = None

    def __enter__(self) -> DatasetVersion:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __getstate__(self) -> dict:
        return {"directory": self.directory, "manifest": self.manifest}

    def __setstate__(self, state: dict) -> None:
        self.directory, self.manifest, self._h5 = state["directory"], state["manifest"], None


def verify_version(directory: str | Path) -> VerifyReport:
    """Re-hash every file and every stored array of a version against its manifest."""
    directory = Path(directory)
    report = VerifyReport(directory)
    try:
        manifest = load_manifest(directory, check_files=False)
    except DatasetError as exc:
        report.problems.append(str(exc))
        return report
    for name, info in manifest["files"].items():
        report.checked_files += 1
        if not (directory / name).is_file():
            report.problems.append(f"{directory / name}: missing")
        elif hash_file(directory / name) != info["sha256"]:
            report.problems.append(f"{directory / name}: file bytes differ from the manifest's sha256")
    extra = sorted(p.name for p in directory.iterdir()
                   if p.name not in manifest["files"] and p.name != MANIFEST)
    for name in extra:
        report.problems.append(f"{directory / name}: file not listed in the manifest")
    import h5py

    try:
        h5 = h5py.File(directory / DATA_FILE, "r")
    except OSError as exc:
        report.problems.append(f"{directory / DATA_FILE}: cannot be opened as HDF5 ({exc})")
        return report
    with h5:
        for fid, entry in manifest["frames"].items():
            group = h5.get(f"frames/{fid}")
            if group is None:
                report.problems.append(f"frame {fid}: missing from {DATA_FILE}")
                continue
            for key, expected in entry["arrays"].items():
                report.checked_arrays += 1
                try:
                    got = hash_array(group[key.replace(":", "_")][()])
                except (KeyError, OSError) as exc:
                    report.problems.append(f"frame {fid}: array '{key}' unreadable ({exc})")
                    continue
                if got != expected:
                    report.problems.append(f"frame {fid}: array '{key}' does not match its hash")
            try:
                meta = encoding.meta_from_attr(group.attrs["meta"])
                if hash_json(meta) != entry["meta"]:
                    report.problems.append(f"frame {fid}: metadata does not match its hash")
            except (KeyError, ValueError) as exc:
                report.problems.append(f"frame {fid}: metadata unreadable ({exc})")
    return report
