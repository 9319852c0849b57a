"""Fixtures of the bag tool tests: a simulated 20-minute day written as a bag (once), and the
same day as three field laptops record it (one bag per node)."""

from pathlib import Path

import pytest

from lbl_nodes.bagfiles.simulated import SimulatedDay, day_messages
from lbl_nodes.bagfiles.typestore import TOPIC_TYPES, lbl_typestore
from lbl_nodes.bagfiles.write import TopicSpec, write_bag
from lbl_nodes.topics import TOPICS
from tests.lbl_nodes.day_bag import day_bag_fixture

DAY = SimulatedDay(duration_s=1200.0, seed=3)


#: A rosbag2 MCAP folder of DAY: ranges, attitude and truth.
day_bag = day_bag_fixture(DAY, "bags", scope="session")


@pytest.fixture(scope="session")
def day_topic_messages() -> list[tuple[str, int, bytes]]:
    """The messages of DAY (topic, log time ns, CDR bytes), in time order."""
    return day_messages(DAY)


@pytest.fixture(scope="session")
def laptop_bags(
    tmp_path_factory: pytest.TempPathFactory, day_topic_messages: list[tuple[str, int, bytes]]
) -> list[Path]:
    """DAY as three laptops record it: one bag per node with its ranges; the attitude and the
    truth in the first."""
    folder = tmp_path_factory.mktemp("laptops")
    store = lbl_typestore()
    by_node: dict[int, list[tuple[str, int, bytes]]] = {1: [], 2: [], 3: []}
    for topic, log_ns, data in day_topic_messages:
        node = 1
        if topic == TOPICS["ranges"]:
            node = store.deserialize_cdr(data, TOPIC_TYPES[topic]).node_id
        by_node[node].append((topic, log_ns, data))
    bags = []
    for node, own in by_node.items():
        topics = {topic: TopicSpec(TOPIC_TYPES[topic]) for topic, _, _ in own}
        write_bag(folder / f"laptop{node}", topics, own)
        bags.append(folder / f"laptop{node}")
    return bags
