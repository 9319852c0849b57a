"""Room: simulated nodes. The drifting buoy of one surface node, from its emulators' config.

The GPS emulator reports it and the deck-box emulator interrogates from it, so both describe
the same buoy: :func:`buoy_track` of the same :class:`~lbl_nodes.params.BuoyConfig`.
"""

from __future__ import annotations

from lbl_nodes.devices.gps_emulator import PositionSource, drifting_buoy
from lbl_nodes.devices.nmea import LocalTangentPlane
from lbl_nodes.params import BuoyConfig

__all__ = ["buoy_track"]


def buoy_track(config: BuoyConfig) -> PositionSource:
    """The buoy's (latitude, longitude) in degrees at time t (s), from its anchor config."""
    plane = LocalTangentPlane(config.origin_latitude_deg, config.origin_longitude_deg)
    anchor_lat, anchor_lon = plane.to_lat_lon(config.anchor_north_m, config.anchor_east_m)
    return drifting_buoy(
        anchor_lat, anchor_lon, config.anchor_radius_m, config.swing_period_s, config.buoy_seed
    )
