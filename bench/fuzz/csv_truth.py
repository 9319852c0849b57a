"""The truth CSV (``lbl estimate --truth``) with its optional columns into ``read_truth``; see
``_csv_tables``."""

from __future__ import annotations

from collections.abc import Iterator

from bench.fuzz import Case, _csv_tables
from lbl_estimator.readers.csv_logs import TRUTH_OPTIONAL_COLUMNS, read_truth

FORMAT = "csv-truth"


def cases(seed: int) -> Iterator[Case]:
    """Endless truth-file cases, deterministic for ``seed``."""
    header, rows = _csv_tables.section5_table("truth")
    header = [*header, *TRUTH_OPTIONAL_COLUMNS]
    rows = [[*row, "0.21", "0.05", "-0.0125"] for row in rows]
    return _csv_tables.cases(FORMAT, header, rows, seed)


def run(case: Case) -> object:
    """The file through the truth reader."""
    return _csv_tables.run(read_truth, case)
