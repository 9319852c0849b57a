"""Room: lbl_nodes, shared by the nodes and the monitor. diagnostic_msgs helpers shared by the
nodes (building statuses) and ``lbl monitor`` (reading).

Convention of the project: a status is named ``"<node name>: <part>"`` (e.g.
``"ranging_2: GPS fix"``), and its values are ``KeyValue`` strings made with ``f"{value}"``.
Nodes that run on simulated time publish theirs every ``diagnostics_period_s`` of that time,
stamped with it: at the first step, then at the first step at or after each whole multiple of
the period (:func:`next_due_ns`), so every run of one seed publishes the same statuses.
"""

from __future__ import annotations

from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from lbl_nodes.runtime import s_to_ns

__all__ = ["LEVEL_NAMES", "key_values", "level_name", "next_due_ns", "node_of", "values_of"]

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


def next_due_ns(time_ns: int, period_s: float) -> int:
    """The first whole multiple of ``period_s`` after ``time_ns`` (both since the epoch), ns."""
    period_ns = max(1, s_to_ns(period_s))
    return (time_ns // period_ns + 1) * period_ns
