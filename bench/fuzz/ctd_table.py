"""A CTD table (``sound_speed.ctd_path`` of the estimator configuration) into
``SoundSpeedProfile.from_csv``; see ``_csv_tables``. The valid table is a Port Susan-like cast
(the field day's) with a comment line and an extra column, both of which the reader skips."""

from __future__ import annotations

from collections.abc import Iterator

from bench.fuzz import Case, _csv_tables
from lbl_estimator.sound_speed import CTD_COLUMNS, SoundSpeedProfile

FORMAT = "ctd-table"

_CAST = (
    (0.0, 14.0, 25.5), (2.0, 13.2, 26.6), (5.0, 11.8, 28.2), (10.0, 10.6, 29.3),
    (15.0, 10.1, 29.7), (20.0, 9.8, 29.9), (30.0, 9.6, 30.0), (50.0, 9.4, 30.1),
    (75.0, 9.2, 30.2), (100.0, 9.1, 30.3), (110.0, 9.1, 30.3),
)  # fmt: skip


def cases(seed: int) -> Iterator[Case]:
    """Endless CTD-table cases, deterministic for ``seed``."""
    header = [*CTD_COLUMNS, "pressure_dbar"]
    rows = [["# cast 2010-07-15 Port Susan", "", "", ""]]
    rows += [[f"{d:g}", f"{t:g}", f"{s:g}", f"{d * 1.005:.2f}"] for d, t, s in _CAST]
    return _csv_tables.cases(FORMAT, header, rows, seed)


def run(case: Case) -> object:
    """The file through the CTD reader (Mackenzie 1981)."""
    return _csv_tables.run(SoundSpeedProfile.from_csv, case)
