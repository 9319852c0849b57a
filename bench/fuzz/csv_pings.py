"""The pings CSV (``lbl estimate --ranges``) into ``read_pings``; see ``_csv_tables``."""

from __future__ import annotations

from collections.abc import Iterator

from bench.fuzz import Case, _csv_tables
from lbl_estimator.readers.csv_logs import read_pings

FORMAT = "csv-pings"


def cases(seed: int) -> Iterator[Case]:
    """Endless pings-file cases (one row without a reply), deterministic for ``seed``."""
    header, rows = _csv_tables.section5_table("ranges")
    rows = [list(row) for row in rows]
    rows[3][-1] = ""  # no response
    return _csv_tables.cases(FORMAT, header, rows, seed)


def run(case: Case) -> object:
    """The file through the pings reader."""
    return _csv_tables.run(read_pings, case)
