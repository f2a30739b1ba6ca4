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

import errno
import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from nyud.camera import CameraParams
from nyud.errors import DatasetError, UserError
from nyud.store.semver import parse_version
from nyud.store.version import DatasetVersion, VerifyReport, verify_version
from nyud.store.writer import VersionWriter, remove_tree

TEMP_PREFIX = ".tmp-"


def dataset_name_problem(name) -> str | None:
    """Why ``name`` cannot name a dataset, or ``None``.

    A dataset name is one folder name that the command line can address as ``NAME@VERSION``:
    no ``@``, no path separators, no leading ``.``, no whitespace or control characters,
    valid UTF-8, and not ``latest``.
    """
    if not isinstance(name, str) or not name:
        return "a dataset name is a non-empty string"
    if "@" in name:
        return "a dataset name cannot contain '@' (NAME@VERSION could not address it)"
    if "/" in name or "\\" in name or name.startswith(".") or name in ("latest",):
        return "a dataset name is a plain folder name (no '/', no leading '.', not 'latest')"
    if any(c.isspace() or not c.isprintable() for c in name):
        return "a dataset name has no whitespace or control characters"
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:
        return "a dataset name is valid UTF-8"
    return None


def check_dataset_name(name) -> None:
    """Raise :class:`UserError` unless :func:`dataset_name_problem` accepts ``name``."""
    problem = dataset_name_problem(name)
    if problem is not None:
        raise UserError(problem, field="name", expected="e.g. nyu_v2 or synthetic-2", got=name)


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
            # a symbolic link is never a version (``ln -s 1.0.0 9.0.0`` would become "latest")
            if entry.name.startswith(".") or entry.is_symlink() or not (entry / "manifest.json").is_file():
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
            known = self.datasets()
            raise DatasetError("no such dataset in the store "
                               + (f"(it has {', '.join(known)})" if known else "(it is empty or missing)")
                               + "; another store: --store ROOT or NYUD_HOME=ROOT",
                               path=self.root, field="dataset", got=name)
        if version == "latest":
            return versions[-1]
        parse_version(version)
        if version not in versions:
            extra = ""
            if (self.root / name / version).is_symlink():
                extra = f" ({self.root / name / version} is a symbolic link, never a version)"
            raise DatasetError(f"no such version in the store{extra}; another store: --store ROOT "
                               "or NYUD_HOME=ROOT",
                               path=self.root / name, field="version",
                               expected=f"one of {versions}", got=version)
        return version

    def path(self, name: str, version: str) -> Path:
        return self.root / name / self.resolve(name, version)

    @contextmanager
    def _lock(self, name: str, *, exclusive: bool) -> Iterator[bool]:
        """Hold a lock on the folder ``<root>/<name>``: shared (writers) or exclusive without
        waiting (``clean``); yields whether the lock was obtained (``flock`` on the folder
        itself, so no lock file appears)."""
        import fcntl

        folder = self.root / name
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(folder, os.O_RDONLY)
        try:
            try:
                fcntl.flock(fd, (fcntl.LOCK_EX | fcntl.LOCK_NB) if exclusive else fcntl.LOCK_SH)
            except OSError as exc:
                if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise
                yield False
                return
            yield True
        finally:
            os.close(fd)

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
        check_dataset_name(name)
        parse_version(version)
        target = self.root / name / version
        if target.exists():
            raise DatasetError("version already exists (versions are immutable; make a new version)",
                               path=target)
        if parent is not None and parent not in self.versions(name):
            raise DatasetError("parent version does not exist", path=self.root / name, field="parent",
                               expected=f"one of {self.versions(name)}", got=parent)
        target.parent.mkdir(parents=True, exist_ok=True)
        with self._lock(name, exclusive=False):
            temp = target.parent / f"{TEMP_PREFIX}{version}-{secrets.token_hex(4)}"
            temp.mkdir()
            try:
                writer = VersionWriter(target, temp, name=name, version=version, names=tuple(names),
                                       camera=camera or CameraParams.nyu_v2(), parent=parent,
                                       config=config, changelog=changelog)
            except BaseException:
                remove_tree(temp)
                raise
            try:
                yield writer
                writer._finish()
            except BaseException:
                writer._abort()
                raise

    def leftovers(self) -> list[Path]:
        """Temporary folders of writers that did not finish (killed, crashed, disk full)."""
        if not self.root.is_dir():
            return []
        return sorted(entry for dataset in self.root.iterdir() if dataset.is_dir()
                      for entry in dataset.iterdir() if entry.name.startswith(TEMP_PREFIX))

    def clean(self) -> list[Path]:
        """Remove the temporary folders left by writers that did not finish; returns them.

        Refused (:class:`DatasetError`, nothing removed from that dataset) while a writer of the
        dataset is running: it holds the dataset's lock.
        """
        removed = []
        busy = []
        for dataset in sorted({p.parent for p in self.leftovers()}):
            with self._lock(dataset.name, exclusive=True) as got:
                if not got:
                    busy.append(dataset.name)
                    continue
                for entry in sorted(dataset.iterdir()):
                    if entry.name.startswith(TEMP_PREFIX):
                        remove_tree(entry)
                        removed.append(entry)
        if busy:
            raise DatasetError("a build is writing to this dataset (it holds the lock); run clean "
                               "when it has finished", path=self.root / busy[0],
                               got=f"{len(removed)} leftover(s) of other datasets removed")
        return removed
