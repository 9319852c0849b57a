"""What the ranging-node tests on real ptys share: the buoy's position and the field
configuration of one node alone in its cycle, on an emulated deck box and GPS."""

from __future__ import annotations

from typing import Any

from lbl_nodes.params import RangingNodeConfig

#: The buoy's (latitude, longitude), deg: Port Susan, also the array's origin.
POSITION = (48.1501, -122.4210)


def lone_node_config(
    deck_box_path: str, gps_path: str, slot_length_s: float, **overrides: Any
) -> RangingNodeConfig:
    """A ranging node alone in its cycle (one window of ``slot_length_s``), pinging at once at
    the window start, on the ptys ``deck_box_path`` and ``gps_path``; ``overrides`` other keys."""
    return RangingNodeConfig(
        **{
            "node_id": 1,
            "slot_index": 0,
            "slot_count": 1,
            "slot_length_s": slot_length_s,
            "deck_box_url": deck_box_path,
            "gps_url": gps_path,
            "pre_ping_pause_s": 0.0,
            "origin_latitude_deg": POSITION[0],
            "origin_longitude_deg": POSITION[1],
            **overrides,
        }
    )
