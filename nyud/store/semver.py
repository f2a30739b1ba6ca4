"""Semantic version numbers of dataset versions (``MAJOR.MINOR.PATCH``, https://semver.org)."""

from __future__ import annotations

import re
from functools import total_ordering
from typing import NamedTuple

from nyud.errors import DatasetError

#: the whole text must match (``fullmatch``: ``$`` alone would accept a trailing newline)
_SEMVER = re.compile(r"(0|[1-9]\d*)\.(0|[1-9]\d*)\.(0|[1-9]\d*)")


@total_ordering
class SemVer(NamedTuple):
    """A parsed ``MAJOR.MINOR.PATCH`` version; compares numerically (``1.10.0 > 1.9.0``)."""

    major: int
    minor: int
    patch: int

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}.{self.patch}"

    def bump(self, part: str) -> SemVer:
        """The next version for a ``major``, ``minor`` or ``patch`` change."""
        if part == "major":
            return SemVer(self.major + 1, 0, 0)
        if part == "minor":
            return SemVer(self.major, self.minor + 1, 0)
        if part == "patch":
            return SemVer(self.major, self.minor, self.patch + 1)
        raise ValueError(f"unknown version part {part!r}")


def parse_version(text: str) -> SemVer:
    """Parse ``MAJOR.MINOR.PATCH``; raise :class:`DatasetError` otherwise."""
    match = _SEMVER.fullmatch(str(text))
    if not match:
        raise DatasetError("a dataset version is a semantic version", field="version",
                           expected="MAJOR.MINOR.PATCH, e.g. 1.0.0", got=str(text))
    return SemVer(*(int(g) for g in match.groups()))
