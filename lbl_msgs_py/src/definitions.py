"""The .msg text of every lbl_msgs message, for registering the types without rclpy.

The build installs a copy of each ``msg/*.msg`` file next to this module, so the text is
found wherever the package is installed. Typical use, for a rosbags typestore::

    from rosbags.typesys import Stores, get_typestore, get_types_from_msg
    typestore = get_typestore(Stores.ROS2_JAZZY)
    for name, text in message_definitions().items():
        typestore.register(get_types_from_msg(text, name))
"""

from __future__ import annotations

from importlib import resources

__all__ = ["PACKAGE", "message_definitions"]

PACKAGE = "lbl_msgs"


def message_definitions() -> dict[str, str]:
    """Map each full type name (e.g. ``'lbl_msgs/msg/RangeMeasurement'``) to its .msg text.

    Reads the installed files; the order is alphabetical by type name.
    """
    msg_dir = resources.files(PACKAGE).joinpath("msg")
    files = sorted(
        (entry for entry in msg_dir.iterdir() if entry.name.endswith(".msg")),
        key=lambda entry: entry.name,
    )
    return {
        f"{PACKAGE}/msg/{entry.name.removesuffix('.msg')}": entry.read_text(encoding="utf-8")
        for entry in files
    }
