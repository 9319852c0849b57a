"""Fixtures of the bag tool tests: a simulated 20-minute day written as a bag (once)."""

from pathlib import Path

import pytest

from lbl_nodes.bagfiles.simulated import SimulatedDay, day_messages, write_simulated_day

DAY = SimulatedDay(duration_s=1200.0, seed=3)


@pytest.fixture(scope="session")
def day_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A rosbag2 MCAP folder of DAY: ranges, attitude and truth."""
    path = tmp_path_factory.mktemp("bags") / "day"
    write_simulated_day(path, DAY)
    return path


@pytest.fixture(scope="session")
def day_topic_messages() -> list[tuple[str, int, bytes]]:
    """The messages of DAY (topic, log time ns, CDR bytes), in time order."""
    return day_messages(DAY)
