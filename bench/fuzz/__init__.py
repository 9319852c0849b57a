"""Structure-aware fuzzing of every reader of outside input (issue 12): the shared case type,
the verdict rule and the mutations the format modules share; one module per input format beside
this file (modules whose name starts with ``_`` are helpers, not formats), run by
``bench/fuzz_parsers.py``.

Each format module defines ``FORMAT`` (its name), ``cases(seed) -> Iterator[Case]`` (endless,
deterministic for a seed: valid real inputs with one thing mutated at a time) and
``run(case) -> object`` (one case through the project's real reader). A module whose seeds take
long to build (a bag recorded by a real node, real files read) also defines ``prepare()``, which
builds and caches them: the runner calls it (:func:`prepare`) before any case is timed and
before its watchdog starts, so the first case is not judged by the time the seeds took.

A case's ``name`` starts with its mutation kind, up to the first ``:`` or ``@``
(``field-inf:GGA:7``, ``truncate@37``, ``chunk-crc-flip``): the runner counts by it. ``run``
returns what the reader returned, or lets the project's error out; a returned record whose
``reason`` is an enum member (a device line's rejection) is counted as rejected for that reason.
"""

from __future__ import annotations

import enum
import random
import re
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import ModuleType
from typing import NamedTuple

from lbl_estimator.errors import MAX_MESSAGE_CHARS, LblError

__all__ = [
    "MAX_MESSAGE_CHARS",
    "NUMBER_MUTATIONS",
    "Case",
    "byte_flips",
    "kind_of",
    "mixed",
    "outcome",
    "prepare",
    "run_case",
    "verdict",
]


class Case(NamedTuple):
    """One fuzz input: which mutation made it, its bytes, and the file-name ending the reader
    needs when it reads a file ('' for a line or a byte stream). For a file case the runner
    writes ``data`` to a temporary file and passes its ``path``."""

    name: str
    data: bytes
    suffix: str = ""
    path: Path | None = None


#: Replacements for one numeric field: (mutation kind, text). Non-finite, extreme, huge,
#: empty, negative zero, typed wrong, overlong.
NUMBER_MUTATIONS: tuple[tuple[str, str], ...] = (
    ("empty", ""),
    ("nan", "nan"),
    ("inf", "inf"),
    ("minus-inf", "-inf"),
    ("overflow", "1e999"),
    ("huge", "1e308"),
    ("tiny", "1e-320"),
    ("minus-huge", "-1e308"),
    ("minus-zero", "-0"),
    ("zero", "0"),
    ("minus-one", "-1"),
    ("big-int", "9" * 30),
    ("huge-int", "9" * 5000),
    ("hex", "0x1A"),
    ("underscore", "1_000"),
    ("text", "abc"),
    ("space", " 1 2 "),
    ("two-dots", "1.2.3"),
    ("comma", "1,5"),
    ("quote", '"1"'),
    ("unicode", "١٢٣"),
    ("control", "\x00\x1b"),
    ("overlong", "1" * 300),
)


def kind_of(name: str) -> str:
    """A case's mutation kind: its name up to the first ``:`` or ``@``."""
    return re.split(r"[:@]", name, maxsplit=1)[0]


def byte_flips(rng: random.Random, data: bytes, count: int) -> bytes:
    """``data`` with ``count`` random bits flipped (plain, structure-blind damage)."""
    damaged = bytearray(data)
    for _ in range(count):
        if damaged:
            damaged[rng.randrange(len(damaged))] ^= 1 << rng.randrange(8)
    return bytes(damaged)


def mixed(
    rng: random.Random, systematic: Sequence[Case], random_case: Callable[[random.Random], Case]
) -> Iterator[Case]:
    """Endless cases: the ``systematic`` ones (every field times every mutation, every cut) in a
    shuffled order, each followed by a ``random_case(rng)``, then random cases only. So a short
    slice of the stream samples every family."""
    order = list(systematic)
    rng.shuffle(order)
    for case in order:
        yield case
        yield random_case(rng)
    while True:
        yield random_case(rng)


def prepare(module: ModuleType) -> None:
    """Build what the format module's cases start from (its ``prepare()``, when it has one)."""
    step = getattr(module, "prepare", None)
    if step is not None:
        step()


def run_case(
    run: Callable[[Case], object], case: Case, scratch: Path
) -> tuple[object, BaseException | None]:
    """Feed ``case`` to ``run`` (its bytes written to a file in ``scratch`` first when it has a
    suffix); returns what ``run`` returned and the exception it raised (None when none)."""
    if case.suffix:
        path = scratch / f"case{case.suffix}"
        path.unlink(missing_ok=True)  # a new file: truncating one costs ms on some disks
        path.write_bytes(case.data)
        case = case._replace(path=path)
    try:
        return run(case), None
    except Exception as err:  # the point of a fuzz run: catch what escapes, judge it below
        return None, err


def verdict(error: BaseException | None) -> str | None:
    """None when a case's outcome is acceptable (no exception, or a project error with a short
    one-line message), else what is wrong with it."""
    if error is None:
        return None
    if not isinstance(error, LblError):
        return f"unhandled {type(error).__name__}"
    message = str(error)
    if "\n" in message:
        return "multi-line message"
    if len(message) > MAX_MESSAGE_CHARS:
        return f"message over {MAX_MESSAGE_CHARS} characters"
    return None


_QUOTED = re.compile(r"'[^']*'|\"[^\"]*\"|b'[^']*'")
_NUMBER = re.compile(r"[-+]?(?:\d[\d_.]*(?:e[-+]?\d+)?|inf|nan)", re.IGNORECASE)


def _category(text: str) -> str:
    """A short class of a message: quoted input and numbers replaced, 60 characters at most."""
    text = _NUMBER.sub("N", _QUOTED.sub("'…'", text))
    return " ".join(text.split())[:60] or "error"


def outcome(result: object, error: BaseException | None) -> tuple[str, str]:
    """How a case ended: ("accepted", type of what was returned), ("rejected", reason) or
    ("failure", what :func:`verdict` says)."""
    problem = verdict(error)
    if problem is not None:
        return "failure", problem
    if error is not None:
        return "rejected", _category(str(getattr(error, "reason", error)))
    reason = getattr(result, "reason", None)
    if isinstance(reason, enum.Enum):
        return "rejected", str(reason.value)
    return "accepted", type(result).__name__
