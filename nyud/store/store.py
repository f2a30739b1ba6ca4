"""The dataset store: a folder of immutable, versioned datasets.

Layout::

    <root>/<name>/<version>/data.h5        frames and annotations (see nyud.store.encoding)
    <root>/<name>/<version>/manifest.json  name, version, parent, creation time, build config,
                                           nyud version, counts, vocabulary, camera, splits,
                                           SHA-256 of every stored array and file, content hash
    <root>/<name>/<version>/CHANGELOG.md

Versions are semantic versions (``MAJOR.MINOR.PATCH``); ``latest`` is the highest.
"""

from __future__ import annotations

import secrets
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from nyud.camera import CameraParams
from nyud.errors import DatasetError, UserError
from nyud.store.semver import parse_version
from nyud.store.version import DatasetVersion, VerifyReport, verify_version
from nyud.store.writer import VersionWriter

TEMP_PREFIX = ".tmp-"


class DatasetStore:
    """A dataset store rooted at ``root`` (created on first write)."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def __repr__(self) -> str:
        return f"DatasetStore({str(self.root)!r})"

    def datasets(self) -> list[str]:
        """Names of the datasets that have at least one version."""
        if not self.root.is_dir():
            return []
        return sorted(p.name for p in self.root.iterdir() if p.is_dir() and self.versions(p.name))

    def versions(self, name: str) -> list[str]:
        """Complete versions of ``name``, oldest first (by semantic version)."""
        folder = self.root / name
        if not folder.is_dir():
            return []
        found = []
        for entry in folder.iterdir():
            if entry.name.startswith(".") or not (entry / "manifest.json").is_file():
                continue
            try:
                found.append(parse_version(entry.name))
            except DatasetError:
                continue
        return [str(v) for v in sorted(found)]

    def resolve(self, name: str, version: str = "latest") -> str:
        """The concrete version string for ``version`` (``latest`` = highest)."""
        versions = self.versions(name)
        if not versions:
            raise DatasetError("no such dataset in the store", path=self.root, field="dataset",
                               got=name, expected=f"one of {self.datasets()}")
        if version == "latest":
            return versions[-1]
        parse_version(version)
        if version not in versions:
            raise DatasetError("no such version", path=self.root / name, field="version",
                               expected=f"one of {versions}", got=version)
        return version

    def path(self, name: str, version: str) -> Path:
        return self.root / name / self.resolve(name, version)

    def open(self, name: str, version: str = "latest") -> DatasetVersion:
        """Open a version for reading (its manifest is checked)."""
        return DatasetVersion(self.path(name, version))

    def verify(self, name: str, version: str = "latest") -> VerifyReport:
        """Re-hash everything of a version (see :func:`nyud.store.version.verify_version`)."""
        return verify_version(self.path(name, version))

    @contextmanager
    def create(self, name: str, version: str, *, names: tuple[str, ...] | list[str],
               camera: CameraParams | None = None, parent: str | None = None,
               config: dict | None = None, changelog: str = "") -> Iterator[VersionWriter]:
        """Write a new version atomically.

        ::

            with store.create("synthetic", "1.0.0", names=vocabulary, camera=camera) as writer:
                writer.add_frame(frame, annotation)
                writer.set_splits({"default": {"train": [...], "test": [...]}})

        The version appears only when the block completes; on any exception (or Ctrl-C) nothing
        is left behind. Writing an existing version is refused.
        """
        if not name or "/" in name or name.startswith("."):
            raise UserError("invalid dataset name", field="name", expected="a plain folder name", got=name)
        parse_version(version)
        target = self.root / name / version
        if target.exists():
            raise DatasetError("version already exists (versions are immutable; make a new version)",
                               path=target)
        if parent is not None and parent not in self.versions(name):
            raise DatasetError("parent version does not exist", path=self.root / name, field="parent",
                               expected=f"one of {self.versions(name)}", got=parent)
        target.parent.mkdir(parents=True, exist_ok=True)
        temp = target.parent / f"{TEMP_PREFIX}{version}-{secrets.token_hex(4)}"
        temp.mkdir()
        writer = VersionWriter(target, temp, name=name, version=version, names=tuple(names),
                               camera=camera or CameraParams.nyu_v2(), parent=parent, config=config,
                               changelog=changelog)
        try:
            yield writer
            writer._finish()
        except BaseException:
            writer._abort()
            raise

    def clean(self) -> list[Path]:
        """Remove temporary folders left by killed writers; returns what was removed."""
        removed = []
        if not self.root.is_dir():
            return removed
        for dataset in self.root.iterdir():
            if not dataset.is_dir():
                continue
            for entry in dataset.iterdir():
                if entry.name.startswith(TEMP_PREFIX):
                    shutil.rmtree(entry, ignore_errors=True)
                    removed.append(entry)
        return removed
