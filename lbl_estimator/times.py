"""Room: the estimation core (no ROS). Times as people read them in messages.

The core counts time in seconds: seconds since the Unix epoch on a real or simulated day (GPS /
UTC time), or seconds since the start of a synthetic record (the report's Section 5 scenario
starts at 0). :func:`time_text` writes either so that a warning says ``2010-07-15 18:20:04.5
UTC``, not ``1279218004.5 s``.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime

__all__ = ["EPOCH_TIMES_FROM_S", "EPOCH_TIMES_TO_S", "time_text"]

#: Times from this on (1973-03-03) to the next (the year 3237) are read as seconds since the
#: Unix epoch; earlier ones as seconds since the start of a record, later ones as numbers.
EPOCH_TIMES_FROM_S, EPOCH_TIMES_TO_S = 1e8, 4e10


def time_text(time_s: float) -> str:
    """``2010-07-15 18:20:04.5 UTC`` for an epoch time, ``t = 12.5 s`` for a record's time (to
    0.1 s); a non-finite or absurd time as a number."""
    if not math.isfinite(time_s):
        return f"t = {time_s}"
    if abs(time_s) < EPOCH_TIMES_FROM_S:
        return f"t = {time_s:.1f} s"
    if not EPOCH_TIMES_FROM_S <= time_s < EPOCH_TIMES_TO_S:
        return f"t = {time_s:g} s"
    moment = datetime.fromtimestamp(round(time_s, 1), UTC)
    return f"{moment:%Y-%m-%d %H:%M:%S}.{moment.microsecond // 100_000} UTC"
