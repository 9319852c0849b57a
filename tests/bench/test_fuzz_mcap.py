"""A seeded slice of the MCAP fuzzer (bench/fuzz/mcap.py): damaged real bags never end in
anything but a one-line project error, and ``read_day`` refuses what ``check`` refuses."""

import itertools
from collections import Counter

import pytest

from bench.fuzz import mcap, verdict
from lbl_estimator.errors import LblError


@pytest.mark.slow
def test_four_hundred_damaged_bags_end_in_one_line_errors() -> None:
    outcomes: Counter[str] = Counter()
    kinds: set[str] = set()
    for case in itertools.islice(mcap.cases(seed=1), 400):
        try:
            outcomes[mcap.run(case)] += 1
        except LblError as err:  # read_day refused it: in one line
            assert verdict(err) is None, f"{case.name}: {verdict(err)}: {err}"
            outcomes["refused"] += 1
        kinds.add(case.name.split(":")[1])
    assert outcomes["refused"] > 300 and outcomes["accepted"] > 0
    assert kinds >= {"opcode", "length", "chunk", "inner", "outside-chunks", "truncate@boundary"}
