"""Readers for the logged CSV files that ``lbl estimate`` takes (readers room), and the CSV
row helpers the other tables (CTD casts, beacons, calibration runs) are read with.

Formats (header line first, one record a line, blank lines skipped):

* pings: ``time_s,beacon_id,beacon_north_m,beacon_east_m,beacon_depth_m,rtt_s``; an empty
  ``rtt_s`` means the node got no response; optionally ``tat_s`` (that beacon's turn-around
  time, s) and ``beacon_north_rx_m,beacon_east_rx_m`` (the beacon when the reply reached it).
  Time non-decreasing.
* attitude: ``time_s,depth_m,heading_deg`` and optionally ``roll_deg,pitch_deg,turn_rate_dps``
  (heading true, from north, clockwise; depth positive down). Time strictly increasing.
* truth: ``time_s,north_m,east_m`` and optionally ``speed_mps,current_north_mps,current_east_mps``.
  Time strictly increasing.
* position fixes: ``time_s,north_m,east_m,sigma_m`` (surface GPS fixes in the array's frame,
  their stated accuracy per axis). Time strictly increasing.

Every malformed value raises :class:`~lbl_estimator.errors.InputError` naming the file, the
1-based line and the column; so does a number outside its column's plausible range
(:data:`COLUMN_RANGES`: a position of 1e308 m is a broken log, not a place). The file is read
through :func:`~lbl_estimator.readers.text_input.read_bytes` (at most :data:`MAX_CSV_BYTES`, a
FIFO or device waited on at most its timeout), whose failures are a
:class:`~lbl_estimator.errors.ReadError`. Units: s, m, degrees in the files; radians in the
records.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import NamedTuple, TypeVar

import numpy as np

from lbl_estimator.errors import InputError, excerpt
from lbl_estimator.readers.csv_columns import (
    ATTITUDE_COLUMNS,
    ATTITUDE_OPTIONAL_COLUMNS,
    PING_COLUMNS,
    PING_OPTIONAL_COLUMNS,
    POSITION_FIX_COLUMNS,
    TRUTH_COLUMNS,
    TRUTH_OPTIONAL_COLUMNS,
)
from lbl_estimator.readers.text_input import DEFAULT_MAX_BYTES, read_bytes
from lbl_estimator.types import AttitudeSample, Ping, PositionFix

__all__ = [
    "ATTITUDE_COLUMNS",
    "ATTITUDE_OPTIONAL_COLUMNS",
    "COLUMN_RANGES",
    "MAX_CSV_BYTES",
    "PING_COLUMNS",
    "PING_OPTIONAL_COLUMNS",
    "POSITION_FIX_COLUMNS",
    "TRUTH_COLUMNS",
    "TRUTH_OPTIONAL_COLUMNS",
    "CsvRow",
    "Truth",
    "cell_integer",
    "cell_number",
    "csv_rows",
    "read_attitude",
    "read_pings",
    "read_position_fixes",
    "read_truth",
]

#: Largest CSV file read, bytes.
MAX_CSV_BYTES = DEFAULT_MAX_BYTES

_POSITION_M = (-1.0e7, 1.0e7)  # 10,000 km: beyond it a local frame is not local
_DEPTH_M = (-1.0e3, 1.2e4)  # positive down; the deepest ocean is 11 km
_SPEED_MPS = (-100.0, 100.0)
#: Plausible (low, high) of every numeric column the project's CSV tables have, in the
#: column's unit; a number outside is an InputError where it is read (a CTD table's
#: temperature and salinity: ``sound_speed.CTD_LIMITS``).
COLUMN_RANGES: dict[str, tuple[float, float]] = {
    "time_s": (-1.0e10, 1.0e10),  # ±317 years about the epoch: GPS times and relative times
    "beacon_id": (0, 2**31 - 1),
    "beacon_north_m": _POSITION_M,
    "beacon_east_m": _POSITION_M,
    "north_m": _POSITION_M,
    "east_m": _POSITION_M,
    "beacon_depth_m": _DEPTH_M,
    "depth_m": _DEPTH_M,
    "distance_m": (0.0, 1.0e6),
    "rtt_s": (0.0, 3600.0),
    "heading_deg": (-3600.0, 3600.0),  # ten turns either way; logs use 0..360 or ±180
    "roll_deg": (-180.0, 180.0),
    "pitch_deg": (-180.0, 180.0),
    "turn_rate_dps": (-360.0, 360.0),
    "speed_mps": _SPEED_MPS,
    "current_north_mps": _SPEED_MPS,
    "current_east_mps": _SPEED_MPS,
}


class Truth(NamedTuple):
    """A reference track: arrays of shape (n,); optional columns are None when absent.

    Attributes:
        time_s: Strictly increasing times, s.
        north_m, east_m: Position, m.
        speed_mps: Flow-relative speed, m/s, or None.
        current_north_mps, current_east_mps: Current, m/s, or None.
    """

    time_s: np.ndarray
    north_m: np.ndarray
    east_m: np.ndarray
    speed_mps: np.ndarray | None = None
    current_north_mps: np.ndarray | None = None
    current_east_mps: np.ndarray | None = None


_Record = TypeVar("_Record")


class CsvRow(NamedTuple):
    """One data row: its 1-based line number and column -> stripped text."""

    line: int
    cells: dict[str, str]


def _records(
    name: str, reader: Iterator[list[str]], line_num: Callable[[], int]
) -> Iterator[list[str]]:
    """The reader's records; a CSV syntax error (e.g. an overlong field) becomes InputError."""
    while True:
        try:
            cells = next(reader)
        except StopIteration:
            return
        except csv.Error as err:
            raise InputError(name, line_num(), "", f"malformed CSV: {err}") from err
        yield cells


def _check_header(
    name: str,
    line: int,
    columns: list[str],
    required: Sequence[str],
    optional: Sequence[str] | None,
) -> None:
    """Every required column present once; others only from ``optional`` (None: any)."""
    for column in columns:
        if optional is not None and column not in required and column not in optional:
            allowed = ",".join((*required, *optional))
            shown = allowed if len(allowed) <= 90 else "the format's columns (see --help)"
            raise InputError(name, line, column, f"unknown column; allowed: {shown}")
        if columns.count(column) > 1:
            raise InputError(name, line, column, "column appears twice")
    for column in required:
        if column not in columns:
            header = excerpt(",".join(columns), 80)
            raise InputError(name, line, column, f"missing column (header: {header})")


def csv_rows(
    path: Path,
    required: Sequence[str],
    optional: Sequence[str] = (),
    *,
    ignore_unknown: bool = False,
    comment_prefix: str | None = None,
) -> Iterator[CsvRow]:
    """Check the header and yield each non-blank data row as column -> stripped text.

    Columns outside ``required`` and ``optional`` are an error unless ``ignore_unknown``; lines
    starting with ``comment_prefix`` (when given) are skipped. Bytes that are not UTF-8 are kept
    as lone surrogates, so they fail the number check of their column (or the header check) with
    the exact line; a leading byte-order mark is skipped.

    Raises:
        ReadError: the file cannot be read, or is larger than :data:`MAX_CSV_BYTES`.
        InputError: a malformed header or row.
    """
    name = str(path)
    data = read_bytes(path, max_bytes=MAX_CSV_BYTES)
    with io.StringIO(data.decode("utf-8-sig", errors="surrogateescape"), newline="") as stream:
        reader = csv.reader(stream)
        records: Iterator[list[str]] = _records(name, reader, lambda: reader.line_num)
        if comment_prefix is not None:
            records = (
                cells for cells in records if not (cells and cells[0].startswith(comment_prefix))
            )
        header = next(records, None)
        while header is not None and not any(cell.strip() for cell in header):
            header = next(records, None)
        if header is None:
            raise InputError(name, 1, "", f"empty file; expected the header {','.join(required)}")
        header_line = reader.line_num
        columns = [cell.strip() for cell in header]
        _check_header(
            name, header_line, columns, required, (*optional,) if not ignore_unknown else None
        )
        count = 0
        for cells in records:
            if not any(cell.strip() for cell in cells):
                continue
            line = reader.line_num
            if len(cells) != len(columns):
                column = columns[len(cells)] if len(cells) < len(columns) else ""
                raise InputError(
                    name, line, column, f"{len(cells)} fields, the header has {len(columns)}"
                )
            count += 1
            yield CsvRow(line, {c: v.strip() for c, v in zip(columns, cells, strict=True)})
        if count == 0:
            raise InputError(name, header_line + 1, "", "no data rows after the header")


def _check_range(path: Path, row: CsvRow, column: str, value: float) -> None:
    low, high = COLUMN_RANGES.get(column, (-math.inf, math.inf))
    if not low <= value <= high:
        reason = f"{value:g} outside the plausible range [{low:g}, {high:g}]"
        raise InputError(str(path), row.line, column, reason)


def cell_number(path: Path, row: CsvRow, column: str) -> float:
    """The finite number in ``column`` of ``row``, within :data:`COLUMN_RANGES` for a column
    listed there; InputError naming file, line and column."""
    text = row.cells[column]
    try:
        value = float(text)
    except ValueError as err:
        raise InputError(str(path), row.line, column, f"not a number: {excerpt(text)}") from err
    if not math.isfinite(value):
        raise InputError(str(path), row.line, column, f"not a finite number: {excerpt(text)}")
    _check_range(path, row, column, value)
    return value


def _optional_number(path: Path, row: CsvRow, column: str) -> float | None:
    if not row.cells.get(column, ""):
        return None
    return cell_number(path, row, column)


def cell_integer(path: Path, row: CsvRow, column: str) -> int:
    """The integer in ``column`` of ``row``, within :data:`COLUMN_RANGES` for a column listed
    there; InputError naming file, line and column."""
    text = row.cells[column]
    try:
        value = int(text) if len(text) <= 20 else None
    except ValueError:
        value = None
    if value is None:
        raise InputError(str(path), row.line, column, f"not an integer: {excerpt(text)}")
    _check_range(path, row, column, value)
    return value


def _check_time(
    path: Path, row: CsvRow, previous: float | None, time_s: float, strict: bool
) -> None:
    if previous is None:
        return
    if time_s < previous or (strict and time_s == previous):
        order = "increase strictly" if strict else "not decrease"
        raise InputError(
            str(path), row.line, "time_s", f"time must {order} ({time_s} after {previous})"
        )


def _read(
    path: Path,
    required: Sequence[str],
    optional: Sequence[str],
    parse: Callable[[Path, CsvRow], tuple[float, _Record]],
    strict_time: bool,
) -> list[tuple[int, _Record]]:
    """Parse every row; returns (line, record) pairs."""
    records: list[tuple[int, _Record]] = []
    previous: float | None = None
    for row in csv_rows(path, required, optional):
        time_s, record = parse(path, row)
        _check_time(path, row, previous, time_s, strict_time)
        previous = time_s
        records.append((row.line, record))
    return records


def _parse_ping(path: Path, row: CsvRow) -> tuple[float, Ping]:
    rtt = _optional_number(path, row, "rtt_s")
    if rtt is not None and rtt <= 0.0:
        raise InputError(str(path), row.line, "rtt_s", f"round-trip time must be positive: {rtt}")
    ping = Ping(
        time_s=cell_number(path, row, "time_s"),
        beacon_id=cell_integer(path, row, "beacon_id"),
        beacon_north_m=cell_number(path, row, "beacon_north_m"),
        beacon_east_m=cell_number(path, row, "beacon_east_m"),
        beacon_depth_m=cell_number(path, row, "beacon_depth_m"),
        rtt_s=rtt,
        tat_s=_optional_number(path, row, "tat_s"),
        beacon_north_rx_m=_optional_number(path, row, "beacon_north_rx_m"),
        beacon_east_rx_m=_optional_number(path, row, "beacon_east_rx_m"),
    )
    if ping.tat_s is not None and not 0.0 <= ping.tat_s < 10.0:
        raise InputError(
            str(path), row.line, "tat_s", f"turn-around time outside [0, 10) s: {ping.tat_s}"
        )
    if ping.tat_s is not None and rtt is not None and rtt < ping.tat_s:
        reason = f"round-trip time {rtt} s shorter than the turn-around time {ping.tat_s} s"
        raise InputError(str(path), row.line, "rtt_s", reason)
    return ping.time_s, ping


def _radians(value: float | None) -> float | None:
    return None if value is None else math.radians(value)


def _parse_attitude(path: Path, row: CsvRow) -> tuple[float, AttitudeSample]:
    sample = AttitudeSample(
        time_s=cell_number(path, row, "time_s"),
        depth_m=cell_number(path, row, "depth_m"),
        heading_rad=math.radians(cell_number(path, row, "heading_deg")),
        roll_rad=_radians(_optional_number(path, row, "roll_deg")),
        pitch_rad=_radians(_optional_number(path, row, "pitch_deg")),
        turn_rate_rps=_radians(_optional_number(path, row, "turn_rate_dps")),
    )
    return sample.time_s, sample


def _parse_truth(path: Path, row: CsvRow) -> tuple[float, tuple[float | None, ...]]:
    required = tuple(cell_number(path, row, column) for column in TRUTH_COLUMNS)
    optional = tuple(_optional_number(path, row, column) for column in TRUTH_OPTIONAL_COLUMNS)
    return required[0], required + optional


def read_pings(path: str | Path) -> tuple[Ping, ...]:
    """Read a pings CSV (one row per interrogation, :data:`PING_OPTIONAL_COLUMNS` optional)
    into Ping records."""
    rows = _read(Path(path), PING_COLUMNS, PING_OPTIONAL_COLUMNS, _parse_ping, strict_time=False)
    return tuple(ping for _, ping in rows)


def _parse_position_fix(path: Path, row: CsvRow) -> tuple[float, PositionFix]:
    time_s, north, east, sigma = (cell_number(path, row, c) for c in POSITION_FIX_COLUMNS)
    if not sigma > 0.0:
        raise InputError(str(path), row.line, "sigma_m", f"accuracy must be positive: {sigma}")
    return time_s, PositionFix(time_s, north, east, sigma * sigma)


def read_position_fixes(path: str | Path) -> tuple[PositionFix, ...]:
    """Read a position-fix CSV (:data:`POSITION_FIX_COLUMNS`: time s, north and east m in the
    array's frame, the stated accuracy per axis m) into PositionFix records."""
    rows = _read(Path(path), POSITION_FIX_COLUMNS, (), _parse_position_fix, strict_time=True)
    return tuple(fix for _, fix in rows)


def read_attitude(path: str | Path) -> tuple[AttitudeSample, ...]:
    """Read an attitude CSV (degrees) into AttitudeSample records (radians)."""
    rows = _read(
        Path(path), ATTITUDE_COLUMNS, ATTITUDE_OPTIONAL_COLUMNS, _parse_attitude, strict_time=True
    )
    return tuple(sample for _, sample in rows)


def read_truth(path: str | Path) -> Truth:
    """Read a truth CSV; an optional column must be filled on every row or on none."""
    rows = _read(Path(path), TRUTH_COLUMNS, TRUTH_OPTIONAL_COLUMNS, _parse_truth, strict_time=True)
    lines = [line for line, _ in rows]
    table = list(zip(*(values for _, values in rows), strict=True))
    optional: list[np.ndarray | None] = []
    for column, values in zip(TRUTH_OPTIONAL_COLUMNS, table[len(TRUTH_COLUMNS) :], strict=True):
        missing = [line for line, value in zip(lines, values, strict=True) if value is None]
        if len(missing) == len(values):
            optional.append(None)
        elif missing:
            raise InputError(str(path), missing[0], column, "empty here but filled on other rows")
        else:
            optional.append(np.asarray(values, dtype=float))
    time_s, north, east = (np.asarray(values, dtype=float) for values in table[:3])
    return Truth(time_s, north, east, *optional)
