"""The project's exceptions (one root, a few subclasses with structured fields) and how a
command reports them: :func:`exit_status` prints an error as one short line and exit status 2,
and each repeated warning once, with its count."""

from __future__ import annotations

import contextlib
import logging
import sys
from collections.abc import Callable, Iterator

__all__ = [
    "MAX_MESSAGE_CHARS",
    "ConfigError",
    "EstimationError",
    "InputError",
    "LblError",
    "OutputPathError",
    "ReadError",
    "WarningSummary",
    "excerpt",
    "exit_status",
    "one_line",
    "shown_path",
    "warnings_summarised",
]

#: Longest error or warning line a command prints, characters.
MAX_MESSAGE_CHARS = 200

#: Longest excerpt of the input an error message quotes, characters.
EXCERPT_CHARS = 40


def excerpt(value: str | bytes, limit: int = EXCERPT_CHARS) -> str:
    """``repr`` of a piece of input, cut to about ``limit`` characters (its length said)."""
    text = repr(value)
    if len(text) <= limit:
        return text
    return f"{text[:limit]}… ({len(value)} {'bytes' if isinstance(value, bytes) else 'chars'})"


def shown_path(path: str) -> str:
    """A file name as a message shows it: as it is, or quoted when it holds a newline or
    another character that does not print (a name can hold any but ``/`` and NUL)."""
    return path if path.isprintable() else repr(path)


def one_line(message: str, limit: int = MAX_MESSAGE_CHARS) -> str:
    """``message`` on one line, at most ``limit`` characters (the middle elided)."""
    text = " ".join(message.split())
    if len(text) <= limit:
        return text
    head = limit * 2 // 3
    tail = limit - head - 3
    return f"{text[:head]} … {text[-tail:]}"


class LblError(Exception):
    """Root of every error this project raises on purpose."""


class InputError(LblError):
    """Malformed input file: names the file, the 1-based line and the column."""

    def __init__(self, path: str, line: int, column: str, reason: str) -> None:
        self.path = path
        self.line = line
        self.column = column
        self.reason = reason
        super().__init__(f"{shown_path(path)}, line {line}, column {excerpt(column)}: {reason}")


class ReadError(LblError):
    """An input that cannot be read as its format: names the file, folder or port, where (a
    0-based byte offset, a 1-based line, or a ``place`` such as a netCDF variable, an attribute,
    "file" or "folder", when known) and the problem.

    A reason given with a place is often a library's own text (HDF5's): the message cuts it to
    one line of 120 characters."""

    def __init__(
        self,
        source: str,
        reason: str,
        *,
        offset: int | None = None,
        line: int | None = None,
        place: str | None = None,
    ) -> None:
        self.source = source
        self.reason = reason
        self.offset = offset
        self.line = line
        self.place = place
        where = "" if offset is None else f", byte {offset}"
        where += "" if line is None else f", line {line}"
        where += "" if place is None else f", {place}"
        shown = reason if place is None else one_line(reason, 120)
        super().__init__(f"{shown_path(source)}{where}: {shown}")


class OutputPathError(LblError):
    """An output path a command refuses to write: names it and why (it is or holds an input,
    it is a file, it holds something the command did not write)."""

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"{shown_path(path)}: {reason}")


class ConfigError(LblError):
    """Invalid configuration value: names the key and what is wrong with it, and the file and
    its 1-based line (or byte offset) when it came from one (``key`` "" for the file as a
    whole)."""

    def __init__(
        self,
        key: str,
        reason: str,
        *,
        path: str | None = None,
        line: int | None = None,
        offset: int | None = None,
    ) -> None:
        self.key = key
        self.reason = reason
        self.path = path
        self.line = line
        self.offset = offset
        # The key and the reason may quote the input (an unknown key, a wrong value): the key
        # cut to an excerpt, the reason to one line in the room the rest leaves of
        # MAX_MESSAGE_CHARS (the file name is not cut: it is what the user must find).
        shown = excerpt(key, 60)
        if path is None and line is None and offset is None:
            where = f"option {key}" if key.startswith("--") else f"configuration key {shown}"
        else:
            parts = [shown_path(path) if path else "configuration"]
            parts += [f"byte {offset}"] if offset is not None else []
            parts += [f"line {line}"] if line is not None else []
            parts += [f"key {shown}"] if key else []
            where = ", ".join(parts)
        room = max(MAX_MESSAGE_CHARS - len(where) - 2, 60)
        super().__init__(f"{where}: {one_line(reason, room)}")

    @classmethod
    def unreadable(cls, err: ReadError) -> ConfigError:
        """The configuration error of a file that could not be read or parsed (``err``)."""
        return cls("", err.reason, path=err.source, line=err.line, offset=err.offset)


class EstimationError(LblError):
    """An estimator cannot produce a result (e.g. too few beacons for a fix)."""


class WarningSummary(logging.Handler):
    """Collects a command's warnings: each message (by its logging template) once, counted.

    A degenerate situation met on every ranging cycle is then one line with a count instead of
    hundreds of lines, whatever module warns about it.
    """

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self._first: dict[tuple[str, int, str], tuple[str, int]] = {}

    def emit(self, record: logging.LogRecord) -> None:
        key = (record.name, record.levelno, str(record.msg))
        first, count = self._first.get(key, (None, 0))
        self._first[key] = (record.getMessage() if first is None else first, count + 1)

    def lines(self, prog: str) -> list[str]:
        """One line per distinct warning, in order of first appearance."""
        lines = []
        for (_, level, _), (message, count) in self._first.items():
            times = f" ({count} times, the first shown)" if count > 1 else ""
            name = logging.getLevelName(level).lower()
            lines.append(f"{prog}: {name}: {one_line(message, MAX_MESSAGE_CHARS - 40)}{times}")
        return lines


@contextlib.contextmanager
def warnings_summarised(prog: str) -> Iterator[None]:
    """Collect the warnings logged inside the block and print them at its end, each once with
    its count (:class:`WarningSummary`), as ``prog: warning: ...`` lines on stderr."""
    summary = WarningSummary()
    root = logging.getLogger()
    root.addHandler(summary)
    try:
        yield
    finally:
        root.removeHandler(summary)
        for line in summary.lines(prog):
            print(line, file=sys.stderr)


def exit_status(prog: str, run: Callable[[], object]) -> int:
    """Run a command's body: 0, or 2 after one line on stderr for a project or OS error.

    Warnings logged meanwhile are printed at the end, each once with its count. A closed
    standard output (BrokenPipeError) is no error of the command's: it goes on to the ``lbl``
    entry point (:func:`lbl_nodes.cli.main`), which ends the command quietly.
    """
    error: str | None = None
    with warnings_summarised(prog):
        try:
            run()
        except BrokenPipeError:
            raise
        except (LblError, OSError) as err:
            error = f"{prog}: error: {one_line(str(err))}"
    if error is None:
        return 0
    print(error, file=sys.stderr)
    return 2
