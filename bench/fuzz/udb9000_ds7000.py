"""UDB-9000 detection lines in the DS-7000 emulation (4 fields); see ``_deck_box``."""

from __future__ import annotations

from collections.abc import Iterator

from bench.fuzz import Case, _deck_box
from lbl_nodes.devices.udb9000_dialect import DS7000_DIALECT

FORMAT = "udb9000-ds7000"


def cases(seed: int) -> Iterator[Case]:
    """Endless DS-7000 cases, deterministic for ``seed``."""
    return _deck_box.cases(DS7000_DIALECT, FORMAT, seed)


def run(case: Case) -> object:
    """One line through the DS-7000 parser."""
    return _deck_box.run(DS7000_DIALECT, case)
