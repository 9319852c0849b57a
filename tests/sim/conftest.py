"""Fixtures for the simulation tests: where the real Seaglider files are (read in place)."""

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def seaglider_dir() -> Path:
    """Directory of the real dive files: $LBL_SEAGLIDER_DATA or <repo>/../shared/data/seaglider."""
    default = REPO_ROOT.parent / "shared" / "data" / "seaglider"
    directory = Path(os.environ.get("LBL_SEAGLIDER_DATA", default))
    if not (directory / "p5610002.eng").is_file():
        pytest.skip(f"real Seaglider files not found in {directory} (set LBL_SEAGLIDER_DATA)")
    return directory
