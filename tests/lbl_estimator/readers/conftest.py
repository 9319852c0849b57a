"""Fixture that finds the shared GNSS-A survey files (GARPOS sample data, site SAGA)."""

import os
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def gnssa_dir() -> Path:
    """Directory of the real GNSS-A files: $LBL_GNSSA_DATA or <repo>/../shared/data/gnssa_saga
    (read in place; the test is skipped without them)."""
    default = Path(__file__).resolve().parents[4] / "shared" / "data" / "gnssa_saga"
    directory = Path(os.environ.get("LBL_GNSSA_DATA", default))
    if not (directory / "SAGA.1903.kaiyo_k4-obs.csv").is_file():
        pytest.skip(f"real GNSS-A files not found in {directory} (set LBL_GNSSA_DATA)")
    return directory
