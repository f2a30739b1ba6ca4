"""Shared test fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
ANCHORS = SHARED / "anchors"


@pytest.fixture(scope="session")
def anchors() -> Path:
    """The real NYU / LabelMe sample files (../shared/anchors)."""
    if not ANCHORS.is_dir():
        pytest.fail(f"real sample files not found at {ANCHORS}")
    return ANCHORS
