"""A quick seeded slice of the Seaglider fuzz cases (bench/fuzz/seaglider.py): every case
ends in a value or the project's own one-line error; the full run is the runner's."""

import itertools
from collections import Counter
from pathlib import Path

import pytest

from bench.fuzz import Case, seaglider, verdict


def _outcome(case: Case) -> str | None:
    try:
        seaglider.run(case)
    except Exception as err:  # the verdict is what is under test: any exception is judged
        return verdict(err)
    return None


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_seeded_slice_has_no_failure(seaglider_dir: Path, seed: int) -> None:
    cases = list(itertools.islice(seaglider.cases(seed), 150))
    kinds = Counter(case.suffix for case in cases)
    assert set(kinds) == {".eng", ".log", ".nc"}
    failures = [(case.name, problem) for case in cases if (problem := _outcome(case))]
    assert failures == []


def test_cases_are_deterministic_and_structured(seaglider_dir: Path) -> None:
    first = [(c.name, c.data) for c in itertools.islice(seaglider.cases(3), 40)]
    again = [(c.name, c.data) for c in itertools.islice(seaglider.cases(3), 40)]
    assert first == again
    names = [name for name, _ in first]
    assert all(name.split(":")[0] in {"eng", "log", "nc"} for name in names)
    # The systematic cases start with the first .eng header key and every odd value.
    systematic = [n for n in names if n.startswith("eng:p5610002:%version.0:")]
    assert systematic, names[:5]


def test_a_case_given_as_a_path_is_read(seaglider_dir: Path, tmp_path: Path) -> None:
    path = tmp_path / "case.eng"
    path.write_bytes((seaglider_dir / "p5610003.eng").read_bytes())
    record = seaglider.run(Case("eng:p5610003:unchanged", str(path), ".eng"))
    assert record.dives[0].dive_number == 3
