"""Output folders written all or nothing, never over an input or someone else's files; and
:func:`write_result`, which writes an :class:`~lbl_estimator.pipeline.EstimateResult` so.

The rule for every command that writes (:func:`check_output_folder`): the output folder must
not be, contain or lie inside any of the command's inputs, and must not be a file, whatever
``force`` says. An existing folder is replaced only with ``force``, and only when it holds
nothing but what the same command wrote there before: each written folder carries a marker
(:data:`OUTPUT_MARKER`) naming the command and every entry it wrote. An empty folder is taken
as it is. :func:`write_output_folder` writes into a temporary sibling folder that is renamed into
place at the end, so the target never holds a partial result, and an existing target is
replaced only once the new one is complete. A command whose output is written by another
process as it runs (``lbl replay``'s recorder, ``lbl field-day``'s graph) uses
:func:`clear_output_folder` before and :func:`mark_output_folder` after instead.

``write_result`` files: ``filter.csv`` and ``smoothed.csv`` (columns ``pipeline.TRACK_COLUMNS``,
one row per measurement epoch), ``fixes.csv`` (``FIX_COLUMNS``), ``summary.json`` (a number
that is not finite is written ``null``) and, with ``plot``, the PNG figures of
:mod:`lbl_estimator.plots`.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import uuid
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from lbl_estimator.errors import LblError, OutputPathError, excerpt, shown_path
from lbl_estimator.pipeline import TRACK_COLUMNS, CycleFix, EstimateResult, TrackRow
from lbl_estimator.readers.text_input import read_bytes

__all__ = [
    "ESTIMATE_COMMAND",
    "FIX_COLUMNS",
    "OUTPUT_MARKER",
    "check_apart_from_inputs",
    "check_output_folder",
    "clear_output_folder",
    "mark_output_folder",
    "sibling_folder",
    "write_output_folder",
    "write_result",
]

#: The file in every output folder naming the command that wrote it and what it wrote (JSON).
OUTPUT_MARKER = ".lbl-output.json"
_MAX_MARKER_BYTES = 2**20
#: The command whose outputs write_result writes.
ESTIMATE_COMMAND = "lbl estimate"

#: Columns of ``fixes.csv``: the fix, its 2×2 covariance, Gauss-Newton iterations, beacon count.
FIX_COLUMNS = (
    "time_s",
    "north_m",
    "east_m",
    "var_north_m2",
    "var_east_m2",
    "cov_north_east_m2",
    "iterations",
    "beacons",
)


def _write_csv(path: Path, columns: Sequence[str], rows: Iterable[Sequence[float | int]]) -> None:
    """A header and one line per row of Python floats and ints, each written as its repr: the
    shortest text that reads back as the same number (GPS epoch times need 13+ digits)."""
    lines = [",".join(columns), *(",".join(map(repr, row)) for row in rows)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8", newline="")


def _fix_row(cycle_fix: CycleFix) -> tuple[float | int, ...]:
    fix = cycle_fix.fix
    covariance = fix.covariance
    return (
        float(fix.time_s),
        float(fix.north_m),
        float(fix.east_m),
        float(covariance[0, 0]),
        float(covariance[1, 1]),
        float(covariance[0, 1]),
        fix.iterations,
        len(cycle_fix.beacon_ids),
    )


def _track_csv(path: Path, rows: Sequence[TrackRow]) -> None:
    _write_csv(path, TRACK_COLUMNS, rows)


def _json_safe(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (JSON has no inf or NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: _json_safe(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(item) for item in value]
    return value


def _write_all(result: EstimateResult, folder: Path, plot: bool) -> None:
    _track_csv(folder / "filter.csv", result.filter_rows)
    _track_csv(folder / "smoothed.csv", result.smoothed_rows)
    _write_csv(folder / "fixes.csv", FIX_COLUMNS, [_fix_row(f) for f in result.fixes])
    text = json.dumps(_json_safe(result.summary), indent=2, allow_nan=False)
    (folder / "summary.json").write_text(text + "\n", encoding="utf-8")
    if plot:
        from lbl_estimator.plots import write_plots  # noqa: PLC0415 (optional extra)

        write_plots(result, folder)


# -- the output-folder rule ----------------------------------------------------------------------
def _entries(folder: Path) -> set[str]:
    """Every file and folder under ``folder`` (relative POSIX paths), the marker excepted."""
    found = set()
    for parent, folders, files in os.walk(folder):
        for name in (*folders, *files):
            found.add((Path(parent) / name).relative_to(folder).as_posix())
    found.discard(OUTPUT_MARKER)
    return found


def _not_owned(folder: Path, entries: set[str], command: str) -> str | None:
    """Why ``folder`` (holding ``entries``) is not ``command``'s to replace, or None when it
    is (or is empty)."""
    marker_path = folder / OUTPUT_MARKER
    if not marker_path.exists():
        return None if not entries else f"no {OUTPUT_MARKER} in it"
    try:
        marker = json.loads(read_bytes(marker_path, max_bytes=_MAX_MARKER_BYTES))
        writer, written = str(marker["command"]), set(map(str, marker["entries"]))
    except (LblError, ValueError, TypeError, KeyError):
        return f"its {OUTPUT_MARKER} is unreadable"
    if writer != command:
        return f"written by {excerpt(writer)}"
    foreign = sorted(entries - written)
    if foreign:
        return f"it holds {excerpt(foreign[0], 60)}, not written by it"
    return None


def check_apart_from_inputs(out: str | Path, inputs: Iterable[str | Path | None]) -> Path:
    """The first half of the output rule: ``out`` is not the root folder, not an input, does not
    contain one and does not lie inside one (None inputs skipped); returns it resolved.

    Raises:
        OutputPathError: naming ``out`` and the input.
    """
    target = Path(out).resolve()
    if target.parent == target:
        raise OutputPathError(str(out), "is the root folder; choose a folder of its own")
    for item in inputs:
        if item is None:
            continue
        source, shown = Path(item).resolve(), shown_path(str(item))
        if source == target:
            raise OutputPathError(str(out), f"is the input {shown}; choose another folder")
        if target in source.parents:
            raise OutputPathError(str(out), f"contains the input {shown}; choose another folder")
        if source in target.parents:
            raise OutputPathError(str(out), f"lies inside the input {shown}")
    return target


def check_output_folder(
    out: str | Path, inputs: Iterable[str | Path | None], *, command: str, force: bool
) -> Path:
    """Apply the output rule (module docstring) to ``out``; returns it resolved.

    Args:
        out: The folder the command is about to write.
        inputs: Every file or folder the command reads (None entries are skipped).
        command: The command's name as its marker records it, e.g. ``"lbl estimate"``.
        force: The user allows replacing the command's own earlier output.

    Raises:
        OutputPathError: ``out`` may not be written.
    """
    target = check_apart_from_inputs(out, inputs)
    if not target.exists():
        return target
    if not target.is_dir():
        reason = f"is a file, not a folder {command} wrote; not replacing it"
        raise OutputPathError(str(out), reason)
    entries = _entries(target)
    not_owned = _not_owned(target, entries, command)
    if not_owned is not None:
        reason = f"not written by {command} ({not_owned}); not replacing it, even with --force"
        raise OutputPathError(str(out), reason)
    if entries and not force:
        raise OutputPathError(str(out), "exists; use --force to replace it")
    return target


def clear_output_folder(
    out: str | Path, inputs: Iterable[str | Path | None], *, command: str, force: bool
) -> Path:
    """Apply the output rule to ``out`` and remove what may be replaced (with ``force``, an
    earlier output of ``command``; an empty folder), so the command can write ``out`` anew;
    returns it resolved. Call :func:`mark_output_folder` once written.

    Raises:
        OutputPathError: ``out`` may not be written (nothing is removed).
    """
    target = check_output_folder(out, inputs, command=command, force=force)
    if target.exists():
        shutil.rmtree(target)
    return target


def mark_output_folder(folder: str | Path, command: str) -> None:
    """Record in ``folder`` that ``command`` wrote everything it now holds (the marker that
    lets a later ``--force`` replace it)."""
    folder = Path(folder)
    marker = {"command": command, "entries": sorted(_entries(folder))}
    (folder / OUTPUT_MARKER).write_text(json.dumps(marker, indent=1) + "\n", "utf-8")


def sibling_folder(target: Path, tag: str) -> Path:
    """A new empty hidden folder next to ``target``, ``.NAME.RANDOM.TAG`` (permissions from the
    umask): where an output is staged before it is renamed into place."""
    folder = target.parent / f".{target.name}.{uuid.uuid4().hex[:12]}.{tag}"
    folder.mkdir()
    return folder


def _swap_into_place(staging: Path, target: Path) -> None:
    """Rename ``staging`` to ``target``; an existing ``target`` is removed only afterwards."""
    if not target.exists():
        staging.rename(target)
        return
    retired = sibling_folder(target, "old")
    try:
        target.rename(retired / target.name)
    except OSError:
        retired.rmdir()
        raise
    try:
        staging.rename(target)
    except OSError:
        (retired / target.name).rename(target)
        retired.rmdir()
        raise
    shutil.rmtree(retired)


def write_output_folder(
    out: str | Path,
    inputs: Iterable[str | Path | None],
    *,
    command: str,
    force: bool,
    write: Callable[[Path], None],
) -> Path:
    """Write a command's output folder all or nothing; returns it (resolved).

    ``write(folder)`` fills a temporary sibling folder; the marker is added and the folder
    renamed into place. The rule of :func:`check_output_folder` is applied first.

    Raises:
        OutputPathError: ``out`` may not be written (nothing is written).
    """
    inputs = tuple(inputs)
    target = check_output_folder(out, inputs, command=command, force=force)
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = sibling_folder(target, "tmp")
    try:
        write(staging)
        mark_output_folder(staging, command)
        _swap_into_place(staging, target)
    finally:
        if staging.exists():
            shutil.rmtree(staging)
    return target


def write_result(
    result: EstimateResult,
    out_dir: str | Path,
    plot: bool = False,
    force: bool = False,
    inputs: Iterable[str | Path | None] = (),
    *,
    command: str = ESTIMATE_COMMAND,
    more: Callable[[Path], object] | None = None,
) -> Path:
    """Write the result files into ``out_dir`` atomically; returns ``out_dir`` (resolved).

    Args:
        result: What ``pipeline.estimate`` returned.
        out_dir: Target folder; its parent is created if needed.
        plot: Also write the PNG figures (needs matplotlib: ``lbl-glider[plot]``).
        force: Replace an earlier output of ``command`` at ``out_dir`` (only after the new
            one is complete).
        inputs: The files the result was computed from (``out_dir`` may not be or hold one).
        command: The command writing it, as the folder's marker records it.
        more: Writes the command's further files into the folder being written.

    Raises:
        OutputPathError: ``out_dir`` may not be written (nothing is written).
        PlottingUnavailableError: ``plot`` without matplotlib (nothing is written).
    """

    def write(folder: Path) -> None:
        _write_all(result, folder, plot)
        if more is not None:
            more(folder)

    return write_output_folder(out_dir, inputs, command=command, force=force, write=write)
