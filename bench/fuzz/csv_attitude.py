"""The attitude CSV (``lbl estimate --attitude``) with its optional columns into
``read_attitude``; see ``_csv_tables``."""

from __future__ import annotations

from collections.abc import Iterator

from bench.fuzz import Case, _csv_tables
from lbl_estimator.readers.csv_logs import ATTITUDE_OPTIONAL_COLUMNS, read_attitude

FORMAT = "csv-attitude"


def cases(seed: int) -> Iterator[Case]:
    """Endless attitude-file cases, deterministic for ``seed``."""
    header, rows = _csv_tables.section5_table("attitude")
    header = [*header, *ATTITUDE_OPTIONAL_COLUMNS]
    rows = [[*row, "1.5", "-12.25", "0.125" if k % 2 else ""] for k, row in enumerate(rows)]
    return _csv_tables.cases(FORMAT, header, rows, seed)


def run(case: Case) -> object:
    """The file through the attitude reader."""
    return _csv_tables.run(read_attitude, case)
