"""Room: devices (ROS-free). When to try reopening a lost serial device: exponential backoff on the
caller's clock.

Pure and functional (no ports here): :func:`lost` starts an outage, :func:`attempt_due` says
whether to try now, :func:`failed` schedules the next try after a failed one. The clock is
whatever the caller runs on: ``time.monotonic()`` in the field, simulated time in simulation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from lbl_estimator.errors import ConfigError

__all__ = ["Backoff", "Outage", "attempt_due", "failed", "lost"]


@dataclass(frozen=True)
class Backoff:
    """Retry delays: ``first_s``, then times ``factor`` per failed try, at most ``max_s``."""

    first_s: float = 1.0
    factor: float = 2.0
    max_s: float = 30.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.first_s) and self.first_s > 0):
            raise ConfigError("first_s", f"must be finite and > 0 s, got {self.first_s}")
        if not self.factor >= 1.0:
            raise ConfigError("factor", f"must be >= 1, got {self.factor}")
        if not self.max_s >= self.first_s:
            raise ConfigError("max_s", f"must be >= first_s, got {self.max_s}")

    def delay_s(self, failures: int) -> float:
        """Wait after ``failures`` failed tries (0: none yet), s."""
        return min(self.max_s, self.first_s * self.factor**failures)


class Outage(NamedTuple):
    """A device lost since ``since_s``; ``failures`` tries failed; next try at ``next_try_s``."""

    since_s: float
    failures: int
    next_try_s: float


def lost(policy: Backoff, now_s: float) -> Outage:
    """The outage that starts at ``now_s``: first try after ``policy.first_s``."""
    return Outage(now_s, 0, now_s + policy.delay_s(0))


def attempt_due(outage: Outage, now_s: float) -> bool:
    """Whether to try reopening at ``now_s``."""
    return now_s >= outage.next_try_s


def failed(policy: Backoff, outage: Outage, now_s: float) -> Outage:
    """The outage after a failed try at ``now_s``: the next try one longer delay later."""
    failures = outage.failures + 1
    return Outage(outage.since_s, failures, now_s + policy.delay_s(failures))
