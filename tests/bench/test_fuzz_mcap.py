"""A seeded slice of the MCAP fuzzer (bench/fuzz/mcap.py): damaged real bags never end in
anything but a one-line project error, and ``read_day`` refuses what ``check`` refuses."""

import itertools
from collections import Counter

from bench.fuzz import mcap, verdict
from lbl_estimator.errors import LblError


def test_four_hundred_damaged_bags_end_in_one_line_errors() -> None:
    outcomes: Counter[str] = Counter()
    kinds: set[str] = set()
    for case in itertools.islice(mcap.cases(seed=1), 400):
        try:
            outcome = mcap.run(case)
        except LblError as err:  # a refusal whose message breaks the one-line rule
            raise AssertionError(f"{case.name}: {verdict(err)}: {err}") from err
        outcomes["/".join(outcome)] += 1
        kinds.add(case.name.split(":")[1])
    assert outcomes["refused/refused"] > 300 and outcomes["accepted/accepted"] > 0
    assert kinds >= {"opcode", "length", "chunk", "inner", "outside-chunks", "truncate@boundary"}
