"""The versioned, immutable dataset store (see ``docs/dataset-store.md``).

>>> store = DatasetStore("datasets")
>>> with store.create("synthetic", "1.0.0", names=vocabulary) as writer:   # doctest: +SKIP
...     writer.add_frame(frame, annotation)
>>> ds = store.open("synthetic", "latest")                                    # doctest: +SKIP
"""

from nyud.store.diff import DiffReport, LabelChange, diff
from nyud.store.semver import SemVer, parse_version
from nyud.store.store import DatasetStore
from nyud.store.version import DatasetVersion, VerifyReport, verify_version
from nyud.store.writer import VersionWriter

__all__ = [
    "DatasetStore", "DatasetVersion", "DiffReport", "LabelChange", "SemVer", "VerifyReport",
    "VersionWriter", "diff", "parse_version", "verify_version",
]
