"""Structure-aware fuzzing of every reader of outside input (issue 12): the shared case type
and the verdict rule; one module per input format beside this file, run by
``bench/fuzz_parsers.py``.

Each format module defines ``FORMAT`` (its name), ``cases(seed) -> Iterator[Case]`` (endless,
deterministic for a seed: valid real inputs with one thing mutated at a time) and
``run(case) -> object`` (one case through the project's real reader).
"""

from __future__ import annotations

from typing import NamedTuple

from lbl_estimator.errors import LblError

__all__ = ["MAX_MESSAGE_CHARS", "Case", "verdict"]

#: Longest error message a command may print (one line), characters.
MAX_MESSAGE_CHARS = 200


class Case(NamedTuple):
    """One fuzz input: which mutation made it, its bytes, and the file-name ending the reader
    needs when it reads a file ('' for a line or a byte stream)."""

    name: str
    data: bytes
    suffix: str = ""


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
        return f"message of {len(message)} characters"
    return None
