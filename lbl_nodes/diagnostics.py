"""diagnostic_msgs helpers shared by the nodes (building statuses) and ``lbl monitor`` (reading).

Convention of the project: a status is named ``"<node name>: <part>"`` (e.g.
``"ranging_2: GPS fix"``), and its values are ``KeyValue`` strings made with ``f"{value}"``.
"""

from __future__ import annotations

from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

__all__ = ["LEVEL_NAMES", "key_values", "level_name", "node_of", "values_of"]

#: DiagnosticStatus level byte -> name.
LEVEL_NAMES = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


def key_values(**items: Any) -> list[KeyValue]:
    """One KeyValue per keyword, the value formatted with ``f"{value}"``."""
    return [KeyValue(key=key, value=f"{value}") for key, value in items.items()]


def values_of(status: DiagnosticStatus) -> dict[str, str]:
    """A status's KeyValues as a mapping (the last of a repeated key wins)."""
    return {kv.key: kv.value for kv in status.values}


def level_name(status: DiagnosticStatus) -> str:
    """``OK`` / ``WARN`` / ``ERROR`` / ``STALE`` of a status (rclpy gives the level as bytes)."""
    level = status.level
    number = level[0] if isinstance(level, bytes) else int(level)
    return LEVEL_NAMES.get(number, f"level {number}")


def node_of(status_name: str) -> str:
    """The node part of a status name: ``"ranging_2: GPS fix"`` -> ``"ranging_2"``."""
    return status_name.split(":", 1)[0].strip()
