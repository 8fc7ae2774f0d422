"""Shared test fixtures."""

from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
GADEN_FIXTURES = SHARED / "fixtures" / "gaden"


@pytest.fixture
def gaden_fixtures() -> Path:
    """The shared GADEN fixture folder; skips the test when ../shared is absent."""
    if not GADEN_FIXTURES.is_dir():
        pytest.skip("../shared/fixtures/gaden is absent (fresh clone)")
    return GADEN_FIXTURES
