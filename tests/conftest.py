"""Test-wide settings: DDS discovery stays on loopback, one ROS domain per test process."""

import os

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
