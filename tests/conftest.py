"""Shared fixtures. Real data lies in ../shared/data beside the checkout; tests that need it skip
with a reason where it is absent, so the suite passes on a fresh clone."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The shared data folder, or skip the test."""
    if not (SHARED_DATA / "SOURCES.md").is_file():
        pytest.skip(f"shared data not found at {SHARED_DATA}")
    return SHARED_DATA
