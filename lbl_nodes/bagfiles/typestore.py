"""A ROS 2 Jazzy typestore with the lbl_msgs messages registered, and the graph's topic types.

The lbl_msgs types come from the installed ``.msg`` text
(:func:`lbl_msgs.definitions.message_definitions`), so their definitions and RIHS01 hashes
are those the recorder writes into its bags.
"""

from __future__ import annotations

from functools import cache, lru_cache

from lbl_msgs.definitions import message_definitions
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from lbl_nodes.bagfiles.configs import CONFIG_TYPE
from lbl_nodes.params import RecorderConfig
from lbl_nodes.topics import TOPICS

__all__ = ["SMOOTHED_TOPICS", "TOPIC_TYPES", "known_hash", "lbl_typestore", "type_problem"]

#: Topics written by ``lbl smooth`` and their types.
SMOOTHED_TOPICS = {
    "/lbl/smoothed/path": "nav_msgs/msg/Path",
    "/lbl/smoothed/pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
}

#: Topic -> type name of every topic the recorder and ``lbl smooth`` write.
TOPIC_TYPES: dict[str, str] = {
    **dict(entry.split() for entry in RecorderConfig().topics),
    TOPICS["config"]: CONFIG_TYPE,
    **SMOOTHED_TOPICS,
}


@cache
def lbl_typestore() -> Typestore:
    """The Jazzy typestore plus every lbl_msgs message (built once; do not register into it)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    for name, text in message_definitions().items():
        store.register(get_types_from_msg(text, name))
    return store


@lru_cache(maxsize=256)
def known_hash(msgtype: str) -> str | None:
    """The RIHS01 hash of a type of :func:`lbl_typestore`, or None when it is not one."""
    store = lbl_typestore()
    return str(store.hash_rihs01(msgtype)) if msgtype in store.fielddefs else None


def type_problem(topic: str, msgtype: str, digest: str) -> str | None:
    """What is wrong with ``msgtype`` (RIHS01 ``digest``) recorded on ``topic``, or None.

    Wrong when the topic is one of :data:`TOPIC_TYPES` with another type name, or when the type
    is known to the typestore under another hash (a different definition, e.g. an old lbl_msgs).
    An empty digest (not recorded) is not checked.
    """
    expected = TOPIC_TYPES.get(topic)
    if expected is not None and msgtype != expected:
        return f"topic {topic} has type {msgtype}, expected {expected}"
    ours = known_hash(msgtype)
    if digest and ours is not None and digest != ours:
        return (
            f"topic {topic}: {msgtype} was recorded with another definition "
            f"(hash {digest}, installed {ours})"
        )
    return None
