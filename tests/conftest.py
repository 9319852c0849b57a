"""Test-wide settings (DDS discovery on loopback, one ROS domain per test process, seeded
property tests) and the fixture that finds the real Seaglider files."""

import os
from pathlib import Path

import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
# Parallel test runs on one machine must not see each other's nodes: pick a domain per process
# (valid Fast DDS domains on Linux are 0-101; 1-99 here).
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 99))
# Jazzy skips field type checks unless asked; unchecked wrong types serialize as garbage.
os.environ.setdefault("ROS_PYTHON_CHECK_FIELDS", "1")

# Property tests are seeded like everything else (the same examples on every run), and never
# fail on a loaded machine for taking long.
from hypothesis import settings

settings.register_profile("project", derandomize=True, deadline=None, print_blob=True)
settings.load_profile("project")


@pytest.fixture(scope="session")
def seaglider_dir() -> Path:
    """Directory of the real dive files: $LBL_SEAGLIDER_DATA or <repo>/../shared/data/seaglider
    (read in place; the test is skipped without them)."""
    default = Path(__file__).resolve().parents[2] / "shared" / "data" / "seaglider"
    directory = Path(os.environ.get("LBL_SEAGLIDER_DATA", default))
    if not (directory / "p5610002.eng").is_file():
        pytest.skip(f"real Seaglider files not found in {directory} (set LBL_SEAGLIDER_DATA)")
    return directory
