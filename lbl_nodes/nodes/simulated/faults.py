"""Room: simulated nodes. The faults a simulated device is told to have, as config entries.

The fault kinds of a fault-injected run (:mod:`lbl_nodes.harness.faults` schedules them); the
emulators run the device faults among them from their ``faults`` config entries, one
``"KIND START_S END_S JUMP_S"`` string each (absolute simulated times, s).
"""

from __future__ import annotations

import enum
from collections.abc import Iterable
from typing import NamedTuple

from lbl_estimator.errors import ConfigError

__all__ = [
    "DEVICE_FAULTS",
    "DeviceFault",
    "FaultKind",
    "active_fault",
    "device_fault_entry",
    "parse_device_faults",
]


class FaultKind(enum.Enum):
    """What goes wrong."""

    UNPLUG_DECK_BOX = "unplug_deck_box"
    GPS_FIX_LOST = "gps_fix_lost"
    GPS_SILENT = "gps_silent"
    GPS_TIME_JUMP = "gps_time_jump"
    KILL_RANGING_NODE = "kill_ranging_node"
    KILL_RECORDER = "kill_recorder"
    RESTART_ESTIMATOR = "restart_estimator"


#: Faults done inside the emulators (the rest are done to processes by the fault injector).
DEVICE_FAULTS = frozenset(
    (
        FaultKind.UNPLUG_DECK_BOX,
        FaultKind.GPS_FIX_LOST,
        FaultKind.GPS_SILENT,
        FaultKind.GPS_TIME_JUMP,
    )
)


class DeviceFault(NamedTuple):
    """A device fault as an emulator runs it: absolute simulated times, s."""

    kind: FaultKind
    start_s: float
    end_s: float
    jump_s: float


def device_fault_entry(fault: DeviceFault) -> str:
    """The ``faults`` config entry of one device fault: ``"KIND START_S END_S JUMP_S"``."""
    return f"{fault.kind.value} {fault.start_s!r} {fault.end_s!r} {fault.jump_s!r}"


def parse_device_faults(entries: Iterable[str]) -> tuple[DeviceFault, ...]:
    """Inverse of :func:`device_fault_entry`; ConfigError on a malformed entry."""
    parsed = []
    for entry in entries:
        parts = entry.split()
        try:
            kind = FaultKind(parts[0])
            start_s, end_s, jump_s = (float(p) for p in parts[1:])
        except (ValueError, IndexError):
            raise ConfigError("faults", f"entry {entry!r} is not 'KIND START END JUMP'") from None
        parsed.append(DeviceFault(kind, start_s, end_s, jump_s))
    return tuple(parsed)


def active_fault(
    faults: Iterable[DeviceFault], kind: FaultKind, time_s: float
) -> DeviceFault | None:
    """The fault of ``kind`` in force at ``time_s`` (start inclusive, end exclusive)."""
    for fault in faults:  # a plain loop: next() of a generator costs 2-3x more
        if fault.kind is kind and fault.start_s <= time_s < fault.end_s:
            return fault
    return None
