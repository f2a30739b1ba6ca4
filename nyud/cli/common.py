"""Argument helpers shared by subcommands."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from nyud.errors import UserError


@dataclass(frozen=True)
class DatasetRef:
    """A ``name@version`` reference to a dataset version (``version`` may be ``latest``)."""

    name: str
    version: str

    def __str__(self) -> str:
        return f"{self.name}@{self.version}"


def parse_dataset_ref(text: str) -> DatasetRef:
    """Parse ``NAME@VERSION`` (``NAME`` alone means the latest version)."""
    name, sep, version = text.partition("@")
    if not name or (sep and not version):
        raise UserError("a dataset is named NAME@VERSION, e.g. synthetic@1.0.0", field="dataset",
                        expected="NAME@VERSION", got=text)
    return DatasetRef(name, version or "latest")


def default_store_root() -> Path:
    """The dataset store root: ``$NYUD_HOME`` if set, else ``./datasets``."""
    return Path(os.environ.get("NYUD_HOME", "datasets"))


def add_store_argument(parser) -> None:
    parser.add_argument("--store", type=Path, default=None,
                        help="dataset store root (default: $NYUD_HOME or ./datasets)")


def store_root(args) -> Path:
    return args.store if getattr(args, "store", None) else default_store_root()


def describe_os_error(exc: OSError) -> str:
    """``PATH: reason`` for an operating-system error (``[Errno 30] Read-only file system``).

    HDF5 errors reach Python as ``OSError`` without a file name; their first line is kept.
    """
    from nyud.io import display_path

    reason = exc.strerror or (str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    names = [display_path(n) for n in (exc.filename, getattr(exc, "filename2", None)) if n]
    return ": ".join([*names, reason]) if names else reason
