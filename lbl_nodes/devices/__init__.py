"""Room: devices (ROS-free device code). Serial devices of a surface node and their emulators, in
pure Python (no rclpy).

- :mod:`.udb9000_dialect`: every command string and reply format of the UDB-9000 deck box.
- :mod:`.udb9000`: the deck-box driver; :mod:`.udb9000_emulator`: an emulated box on a pty.
- :mod:`.nmea`: GPS (NMEA 0183) reader and local tangent plane; :mod:`.gps_emulator`: an
  emulated Garmin GPS 17x.
- :mod:`.framing`: line framing and port plumbing shared by the drivers; :mod:`.pty`: ptys.
- :mod:`.closing`: the ``with`` block of the objects that hold a port or a pty.
- :mod:`.ports`: the port strategy a node is given (plain serial ports in the field).
- :mod:`.ranging_schedule`: the ranging node's window schedule, a pure state machine;
  :mod:`.selfcheck`: its start-up self-check; :mod:`.reconnect`: when to reopen a lost device.
"""

from lbl_nodes.devices.framing import DeviceError, LineFramer
from lbl_nodes.devices.gps_emulator import GpsEmulator, drifting_buoy
from lbl_nodes.devices.nmea import GpsFix, LocalTangentPlane, NmeaReader, parse_nmea_line
from lbl_nodes.devices.pty import PtyPair, open_pty
from lbl_nodes.devices.udb9000 import DeckBoxDriver, DeckBoxSettings, PingResult, open_deck_box
from lbl_nodes.devices.udb9000_dialect import (
    DeckBoxDialect,
    DeckBoxReply,
    ParseFailure,
    ReplyFormat,
    format_reply,
    parse_reply_line,
)
from lbl_nodes.devices.udb9000_emulator import DeckBoxEmulator

__all__ = [
    "DeckBoxDialect",
    "DeckBoxDriver",
    "DeckBoxEmulator",
    "DeckBoxReply",
    "DeckBoxSettings",
    "DeviceError",
    "GpsEmulator",
    "GpsFix",
    "LineFramer",
    "LocalTangentPlane",
    "NmeaReader",
    "ParseFailure",
    "PingResult",
    "PtyPair",
    "ReplyFormat",
    "drifting_buoy",
    "format_reply",
    "open_deck_box",
    "open_pty",
    "parse_nmea_line",
    "parse_reply_line",
]
