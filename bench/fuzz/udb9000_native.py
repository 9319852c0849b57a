"""UDB-9000 detection lines in the native dialect (9 fields); see ``_deck_box``."""

from __future__ import annotations

from collections.abc import Iterator

from bench.fuzz import Case, _deck_box
from lbl_nodes.devices.udb9000_dialect import NATIVE_DIALECT

FORMAT = "udb9000-native"


def cases(seed: int) -> Iterator[Case]:
    """Endless native-dialect cases, deterministic for ``seed``."""
    return _deck_box.cases(NATIVE_DIALECT, FORMAT, seed)


def run(case: Case) -> object:
    """One line through the native parser."""
    return _deck_box.run(NATIVE_DIALECT, case)
