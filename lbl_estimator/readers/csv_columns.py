"""The columns of the CSV files ``lbl estimate`` reads (readers room), in their own module
without numpy, so that ``lbl estimate --help`` names them without loading the readers
(:mod:`lbl_estimator.readers.csv_logs`)."""

from __future__ import annotations

__all__ = [
    "ATTITUDE_COLUMNS",
    "ATTITUDE_OPTIONAL_COLUMNS",
    "PING_COLUMNS",
    "PING_OPTIONAL_COLUMNS",
    "POSITION_FIX_COLUMNS",
    "TRUTH_COLUMNS",
    "TRUTH_OPTIONAL_COLUMNS",
]

PING_COLUMNS = ("time_s", "beacon_id", "beacon_north_m", "beacon_east_m", "beacon_depth_m", "rtt_s")
#: Optional ping columns: the beacon's own turn-around time (s; empty: the configured tat_s) and
#: where the beacon's transducer was when the reply reached it (m; empty: at ping time).
PING_OPTIONAL_COLUMNS = ("tat_s", "beacon_north_rx_m", "beacon_east_rx_m")
#: Columns of a position-fix CSV (surface GPS fixes in the local frame; sigma_m per axis).
POSITION_FIX_COLUMNS = ("time_s", "north_m", "east_m", "sigma_m")
ATTITUDE_COLUMNS = ("time_s", "depth_m", "heading_deg")
ATTITUDE_OPTIONAL_COLUMNS = ("roll_deg", "pitch_deg", "turn_rate_dps")
TRUTH_COLUMNS = ("time_s", "north_m", "east_m")
TRUTH_OPTIONAL_COLUMNS = ("speed_mps", "current_north_mps", "current_east_mps")
