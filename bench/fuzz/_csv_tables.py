"""Whole CSV tables into the project's CSV readers (shared by the per-table modules): a valid
file (the Section 5 simulation's logs as ``sim.section5.write_csv`` writes them, optional
columns added; a CTD cast), with one thing changed: a cell replaced (non-finite, extreme, huge,
empty, typed wrong, overlong), a header cell renamed, removed, repeated or added, a column
removed or added, a row removed, repeated, swapped, cut short or extended, the file cut at every
line boundary and at random bytes, the encoding changed (BOM, CR or CRLF, Latin-1, NUL, quotes);
plus plain byte flips."""

from __future__ import annotations

import csv
import functools
import io
import random
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from bench.fuzz import NUMBER_MUTATIONS, Case, byte_flips, mixed
from sim.section5 import simulate, write_csv

#: Data rows kept of each valid table (enough for every check, small enough to be fast).
ROWS = 12
_HEADER_MUTATIONS = (
    ("renamed", lambda name: name + "_x"),
    ("upper", str.upper),
    ("spaced", lambda name: f" {name} "),
    ("empty", lambda name: ""),
    ("quoted", lambda name: f'"{name}"'),
    ("overlong", lambda name: name * 40),
)


@functools.cache
def section5_table(name: str) -> tuple[list[str], list[list[str]]]:
    """Header and first rows of ``ranges``, ``attitude`` or ``truth`` as the Section 5
    simulation writes them (seed 0)."""
    with tempfile.TemporaryDirectory() as folder:
        path = write_csv(simulate(seed=0), Path(folder))[name]
        with path.open(newline="") as stream:
            header, *rows = list(csv.reader(stream))
    return header, rows[:ROWS]


def table(header: list[str], rows: list[list[str]]) -> bytes:
    """The CSV text of a header and rows, LF line ends."""
    stream = io.StringIO()
    csv.writer(stream, lineterminator="\n").writerows([header, *rows])
    return stream.getvalue().encode("utf-8")


def _systematic(header: list[str], rows: list[list[str]], suffix: str) -> list[Case]:
    cases = []
    for column, name in enumerate(header):
        for row in range(len(rows)):
            for mutation, text in NUMBER_MUTATIONS:
                changed = [list(r) for r in rows]
                changed[row][column] = text
                cases.append(Case(f"cell-{mutation}:{name}:{row}", table(header, changed), suffix))
        for mutation, rename in _HEADER_MUTATIONS:
            renamed = [*header[:column], rename(name), *header[column + 1 :]]
            cases.append(Case(f"header-{mutation}:{name}", table(renamed, rows), suffix))
        cases.append(
            Case(
                f"header-repeated:{name}",
                table([*header, name], [[*r, r[column]] for r in rows]),
                suffix,
            )
        )
        without = [r[:column] + r[column + 1 :] for r in rows]
        cases.append(
            Case(
                f"column-removed:{name}",
                table(header[:column] + header[column + 1 :], without),
                suffix,
            )
        )
    cases.append(Case("column-added", table([*header, "extra"], [[*r, "1"] for r in rows]), suffix))
    for row in range(len(rows)):
        others = rows[:row] + rows[row + 1 :]
        cases += [
            Case(f"row-removed:{row}", table(header, others), suffix),
            Case(
                f"row-repeated:{row}",
                table(header, [*rows[: row + 1], rows[row], *rows[row + 1 :]]),
                suffix,
            ),
            Case(
                f"row-short:{row}",
                table(header, [*rows[:row], rows[row][:-1], *rows[row + 1 :]]),
                suffix,
            ),
            Case(
                f"row-long:{row}",
                table(header, [*rows[:row], [*rows[row], "1"], *rows[row + 1 :]]),
                suffix,
            ),
            Case(f"row-blank:{row}", table(header, [*rows[:row], [], *rows[row:]]), suffix),
        ]
        if row:
            swapped = [list(r) for r in rows]
            swapped[row - 1], swapped[row] = swapped[row], swapped[row - 1]
            cases.append(Case(f"rows-swapped:{row}", table(header, swapped), suffix))
    data = table(header, rows)
    ends = [at + 1 for at, byte in enumerate(data) if byte == ord("\n")]
    cases += [Case(f"truncate-line@{at}", data[:at], suffix) for at in [0, *ends]]
    cases += [Case(f"truncate-line-minus-1@{at}", data[: at - 1], suffix) for at in ends]
    cases += [
        Case("encoding-bom", b"\xef\xbb\xbf" + data, suffix),
        Case("encoding-crlf", data.replace(b"\n", b"\r\n"), suffix),
        Case("encoding-cr", data.replace(b"\n", b"\r"), suffix),
        Case("encoding-latin1", data.replace(b",", b"\xb5,", 3), suffix),
        Case("encoding-nul", data.replace(b",", b"\x00,", 1), suffix),
        Case("encoding-utf16", data.decode("utf-8").encode("utf-16"), suffix),
        Case("quote-open", data.replace(b",", b',"', 1), suffix),
        Case("header-only", data[: ends[0]], suffix),
        Case("empty-file", b"", suffix),
        Case("blank-lines", b"\n\n" + data.replace(b"\n", b"\n\n"), suffix),
    ]
    return cases


def _random_case(header: list[str], rows: list[list[str]], suffix: str, rng: random.Random) -> Case:
    family = rng.randrange(3)
    if family == 0:  # several cells at once
        changed = [list(r) for r in rows]
        for _ in range(rng.randrange(1, 4)):
            row, column = rng.randrange(len(rows)), rng.randrange(len(header))
            changed[row][column] = rng.choice(NUMBER_MUTATIONS)[1]
        return Case("cells-random", table(header, changed), suffix)
    data = table(header, rows)
    if family == 1:
        return Case("byte-flip", byte_flips(rng, data, rng.randrange(1, 6)), suffix)
    return Case(f"truncate@{(at := rng.randrange(len(data)))}", data[:at], suffix)


def cases(
    name: str, header: list[str], rows: list[list[str]], seed: int, suffix: str = ".csv"
) -> Iterator[Case]:
    """Endless cases of one table, deterministic for ``seed``."""
    rows = rows[:ROWS]
    rng = random.Random(f"{seed}:{name}")
    return mixed(
        rng, _systematic(header, rows, suffix), lambda r: _random_case(header, rows, suffix, r)
    )


def run(reader: Callable[[object], object], case: Case) -> object:
    """The case's file through ``reader``."""
    return reader(case.path)
