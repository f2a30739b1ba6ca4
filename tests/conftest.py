"""Shared test fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import settings as hypothesis_settings

# Property tests draw the same examples on every run (CI included): a failure is then
# reproducible from the commit alone, not from a random seed
hypothesis_settings.register_profile("nyud", derandomize=True)
hypothesis_settings.load_profile("nyud")

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
ANCHORS = SHARED / "anchors"


@pytest.fixture(scope="session")
def anchors() -> Path:
    """The real NYU / LabelMe sample files (../shared/anchors)."""
    if not ANCHORS.is_dir():
        pytest.fail(f"real sample files not found at {ANCHORS}")
    return ANCHORS
