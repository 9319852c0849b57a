"""Fixtures of the node tests: rclpy started for one test and shut down after it."""

from collections.abc import Iterator

import pytest
import rclpy


@pytest.fixture
def ros() -> Iterator[None]:
    """rclpy initialised for the test, shut down after it (whatever the test left)."""
    rclpy.init()
    yield
    rclpy.try_shutdown()
