"""Reading one immutable dataset version: :class:`DatasetVersion`.

Opening a version checks its manifest (format, required fields, the files it lists, and that
the recorded content hash matches the frame hashes it records); every frame read is checked
against its recorded array hashes, so a tampered or corrupted frame is never returned silently.
:func:`verify_version` re-hashes everything, including every file's bytes.
"""

from __future__ import annotations

import json
import os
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
#: format 2: frame hashes cover scene and annotated flag, the content hash covers frame order and
#: file provenance, and ``manifest_hash`` covers every other field (format 1 left them unhashed)
FORMAT = "nyud.dataset/2"
REQUIRED_KEYS = ("format", "name", "version", "parent", "created", "nyud_version", "config",
                 "counts", "names", "camera", "splits", "frames", "files", "content_hash",
                 "manifest_hash")


def content_hash_of(manifest: dict) -> str:
    """The version's content hash from the parts of its manifest that describe content.

    It covers everything a reader gets that the inputs decide: the store format, the
    vocabulary, the camera, the split sets, the frames *in their stored order* (exports follow
    it) with each frame's hash (arrays, metadata, scene and annotated flag), and the file
    provenance kept in ``config["nyu_mat"]`` (raw file names, accelerometer values the records
    have no field for; the nyu-mat export writes them back). Not the time, name, version,
    parent or the rest of the build configuration (input paths), so rebuilding the same inputs
    gives the same hash; those are covered by :func:`manifest_hash_of`.
    """
    return combine({
        "format": hash_json(manifest["format"]),
        "names": hash_json(manifest["names"]),
        "camera": hash_json(manifest["camera"]),
        "splits": hash_json(manifest["splits"]),
        "frames": combine({fid: entry["hash"] for fid, entry in manifest["frames"].items()}),
        "frame_order": hash_json(list(manifest["frames"])),
        "provenance": hash_json(provenance_of(manifest)),
    })


def provenance_of(manifest: dict) -> dict:
    """The file provenance of a version (``config["nyu_mat"]``), ``{}`` if it has none."""
    config = manifest.get("config")
    value = config.get("nyu_mat", {}) if isinstance(config, dict) else {}
    return value if isinstance(value, dict) else {"invalid": value}


def manifest_hash_of(manifest: dict) -> str:
    """Hash of every manifest field but itself (name, version, parent, created, counts, config,
    files, ...): an edit of any field is detected even where the content hash does not look."""
    return hash_json({k: v for k, v in manifest.items() if k != "manifest_hash"})


def frame_hash_of(entry: dict) -> str:
    """A frame's hash: its arrays' and metadata's hashes, its scene and its annotated flag."""
    return combine({**{f"array:{k}": v for k, v in entry["arrays"].items()}, "meta": entry["meta"],
                    "scene_id": hash_json(entry.get("scene_id")),
                    "annotated": hash_json(bool(entry.get("annotated")))})


def _expected_ref(directory: Path) -> tuple[str, str]:
    return directory.parent.name, directory.name


def load_manifest(directory: Path, *, check_files: bool = True,
                  expected_ref: tuple[str, str] | None = None) -> dict:
    """Read and check a version's manifest.

    ``expected_ref`` is the ``(name, version)`` the manifest must state (default: the names of
    the folder and its parent, so a copied or renamed version folder is refused).
    """
    if directory.is_symlink():
        raise DatasetError("a dataset version must be a real folder, not a symbolic link "
                           f"(to {os.readlink(directory)})", path=directory)
    path = directory / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError("dataset version has no manifest (not a dataset version, or incomplete)",
                           path=path) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"manifest is not valid JSON ({exc})", path=path) from None
    except OSError as exc:
        raise DatasetError(f"manifest cannot be read ({exc.strerror or exc})", path=path) from None
    if not isinstance(manifest, dict):
        raise DatasetError("manifest must be a JSON object", path=path, got=type(manifest).__name__)
    missing = [key for key in REQUIRED_KEYS if key not in manifest]
    if missing:
        raise DatasetError("manifest lacks required fields", path=path, field=", ".join(missing))
    if manifest["format"] != FORMAT:
        raise DatasetError("unsupported dataset format (a version written by another nyud "
                           "release: rebuild it with this one)", path=path, field="format",
                           expected=FORMAT, got=manifest["format"])
    if not isinstance(manifest["frames"], dict):
        raise DatasetError("manifest frames must be an object", path=path, field="frames")
    for fid, entry in manifest["frames"].items():
        if frame_hash_of(entry) != entry.get("hash"):
            raise DatasetError("manifest entry does not match its recorded hash (edited manifest?)",
                               path=path, frame=fid, field="hash")
        if bool(entry.get("annotated")) != ("labels" in entry["arrays"]):
            raise DatasetError("manifest 'annotated' flag disagrees with the stored arrays",
                               path=path, frame=fid, field="annotated",
                               expected="labels" in entry["arrays"], got=entry.get("annotated"))
    if content_hash_of(manifest) != manifest["content_hash"]:
        raise DatasetError("manifest content hash does not match its contents (edited manifest?)",
                           path=path, field="content_hash",
                           expected=manifest["content_hash"], got=content_hash_of(manifest))
    counts = manifest["counts"]
    frames = manifest["frames"]
    derived = {"frames": len(frames), "annotated": sum(bool(e.get("annotated")) for e in frames.values()),
               "scenes": len({e.get("scene_id") for e in frames.values()})}
    for key, value in derived.items():
        if not isinstance(counts, dict) or counts.get(key) != value:
            raise DatasetError("manifest counts disagree with its frames", path=path,
                               field=f"counts.{key}", expected=value,
                               got=counts.get(key) if isinstance(counts, dict) else counts)
    for key, want in zip(("name", "version"), expected_ref or _expected_ref(directory)):
        if manifest[key] != want:
            raise DatasetError(f"manifest {key} differs from the folder's (a copied or renamed "
                               "version folder?)", path=path, field=key, expected=want,
                               got=manifest[key])
    if manifest_hash_of(manifest) != manifest["manifest_hash"]:
        raise DatasetError("manifest does not match its recorded hash (edited manifest?)",
                           path=path, field="manifest_hash")
    for fname, info in manifest["files"].items() if check_files else ():
        file = directory / fname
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

            try:
                self._h5 = h5py.File(self.directory / DATA_FILE, "r")
            except OSError as exc:
                raise DatasetError(f"cannot be opened as HDF5 ({_h5_reason(exc)})",
                                   path=self.directory / DATA_FILE) from None
        return self._h5

    def _read_arrays(self, frame_id: str, names: tuple[str, ...]) -> tuple[dict[str, np.ndarray], dict]:
        entry = self.manifest["frames"].get(frame_id)
        if entry is None:
            raise DatasetError("no such frame in this version", path=self.directory, frame=frame_id)
        try:
            group = self._file()[f"frames/{frame_id}"]
            raw_meta = group.attrs["meta"]
        except (KeyError, OSError, RuntimeError) as exc:
            raise DatasetError(f"stored frame cannot be read ({_h5_reason(exc)})",
                               path=self.directory / DATA_FILE, frame=frame_id) from None
        arrays = {}
        for key in names:
            if key not in entry["arrays"]:
                continue
            try:
                array = group[key.replace(":", "_")][()]
            except (KeyError, OSError, RuntimeError) as exc:
                raise DatasetError(f"stored array cannot be read ({_h5_reason(exc)})",
                                   path=self.directory / DATA_FILE, frame=frame_id, field=key) from None
            if hash_array(array) != entry["arrays"][key]:
                raise DatasetError("stored array does not match its manifest hash (corrupted or tampered)",
                                   path=self.directory / DATA_FILE, frame=frame_id, field=key)
            arrays[key] = array
        meta = encoding.meta_from_attr(raw_meta)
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


def _h5_reason(exc: BaseException) -> str:
    """The useful part of an h5py error message (``Can't read data (filter returned failure
    during read)`` -> itself, without the error-stack noise)."""
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


def verify_version(directory: str | Path, *, expected_ref: tuple[str, str] | None = None) -> VerifyReport:
    """Re-hash every file and every stored array of a version against its manifest.

    ``expected_ref``: the ``(name, version)`` the manifest must state (default: from the path).
    """
    directory = Path(directory)
    report = VerifyReport(directory)
    try:
        manifest = load_manifest(directory, check_files=False, expected_ref=expected_ref)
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
        report.problems.append(f"{directory / DATA_FILE}: cannot be opened as HDF5 ({_h5_reason(exc)})")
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
                except (KeyError, OSError, RuntimeError) as exc:
                    report.problems.append(f"frame {fid}: array '{key}' unreadable ({_h5_reason(exc)})")
                    continue
                if got != expected:
                    report.problems.append(f"frame {fid}: array '{key}' does not match its hash")
            try:
                meta = encoding.meta_from_attr(group.attrs["meta"])
                if hash_json(meta) != entry["meta"]:
                    report.problems.append(f"frame {fid}: metadata does not match its hash")
            except (KeyError, ValueError, OSError, RuntimeError) as exc:
                report.problems.append(f"frame {fid}: metadata unreadable ({_h5_reason(exc)})")
    return report
