"""The project's exceptions: one root, a few subclasses with structured fields."""

from __future__ import annotations

import sys
from collections.abc import Callable

__all__ = [
    "ConfigError",
    "EstimationError",
    "FileFormatError",
    "InputError",
    "LblError",
    "exit_status",
]


class LblError(Exception):
    """Root of every error this project raises on purpose."""


class InputError(LblError):
    """Malformed input file: names the file, the 1-based line and the column."""

    def __init__(self, path: str, line: int, column: str, reason: str) -> None:
        self.path = path
        self.line = line
        self.column = column
        self.reason = reason
        super().__init__(f"{path}, line {line}, column {column!r}: {reason}")


class FileFormatError(LblError):
    """Malformed file that has no lines to name (HDF5/netCDF, or the file as a whole): names the
    file, the place in it (a variable, an attribute, a byte offset, "file") and the problem."""

    def __init__(self, path: str, place: str, reason: str) -> None:
        self.path = path
        self.place = place
        self.reason = reason
        super().__init__(f"{path}, {place}: {reason}")


class ConfigError(LblError):
    """Invalid configuration value: names the key and what is wrong with it, and the file and
    its 1-based line when it came from one (``key`` "" for the file as a whole)."""

    def __init__(
        self, key: str, reason: str, *, path: str | None = None, line: int | None = None
    ) -> None:
        self.key = key
        self.reason = reason
        self.path = path
        self.line = line
        if path is None and line is None:
            what = f"option {key}" if key.startswith("--") else f"configuration key {key!r}"
            super().__init__(f"{what}: {reason}")
            return
        where = [path or "configuration", *([f"line {line}"] if line is not None else [])]
        where += [f"key {key!r}"] if key else []
        super().__init__(f"{', '.join(where)}: {reason}")


class EstimationError(LblError):
    """An estimator cannot produce a result (e.g. too few beacons for a fix)."""


def exit_status(prog: str, run: Callable[[], object]) -> int:
    """Run a command's body: 0, or 2 after one line on stderr for a project or OS error."""
    try:
        run()
    except (LblError, OSError) as err:
        message = str(err).replace("\n", " ")
        print(f"{prog}: error: {message}", file=sys.stderr)
        return 2
    return 0
