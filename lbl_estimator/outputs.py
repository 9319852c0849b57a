"""Write an :class:`~lbl_estimator.pipeline.EstimateResult` to a folder, all or nothing.

Files: ``filter.csv`` and ``smoothed.csv`` (columns ``pipeline.TRACK_COLUMNS``, one row per
measurement epoch), ``fixes.csv`` (``FIX_COLUMNS``), ``summary.json`` and, with ``plot``, the
PNG figures of :mod:`lbl_estimator.plots`.

Everything is written into a temporary sibling folder that is renamed into place at the end,
so the target never holds a partial result. An existing target is refused unless ``force``,
in which case it is replaced only once the new result is complete.
"""

from __future__ import annotations

import csv
import json
import shutil
import uuid
from collections.abc import Iterable, Sequence
from pathlib import Path

from lbl_estimator.pipeline import TRACK_COLUMNS, CycleFix, EstimateResult, TrackRow

__all__ = ["FIX_COLUMNS", "write_result"]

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


def _number(value: float | int) -> str:
    """Shortest text that reads back as the same number (GPS epoch times need 13+ digits)."""
    return repr(int(value)) if isinstance(value, int) else repr(float(value))


def _write_csv(path: Path, columns: Sequence[str], rows: Iterable[Sequence[float | int]]) -> None:
    with path.open("w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream, lineterminator="\n")
        writer.writerow(columns)
        writer.writerows([_number(value) for value in row] for row in rows)


def _fix_row(cycle_fix: CycleFix) -> tuple[float | int, ...]:
    fix = cycle_fix.fix
    covariance = fix.covariance
    return (
        fix.time_s,
        fix.north_m,
        fix.east_m,
        float(covariance[0, 0]),
        float(covariance[1, 1]),
        float(covariance[0, 1]),
        fix.iterations,
        len(cycle_fix.beacon_ids),
    )


def _track_csv(path: Path, rows: Sequence[TrackRow]) -> None:
    _write_csv(path, TRACK_COLUMNS, rows)


def _sibling(target: Path, tag: str) -> Path:
    """A new empty hidden folder next to ``target`` (permissions from the umask)."""
    folder = target.parent / f".{target.name}.{uuid.uuid4().hex[:12]}.{tag}"
    folder.mkdir()
    return folder


def _write_all(result: EstimateResult, folder: Path, plot: bool) -> None:
    _track_csv(folder / "filter.csv", result.filter_rows)
    _track_csv(folder / "smoothed.csv", result.smoothed_rows)
    _write_csv(folder / "fixes.csv", FIX_COLUMNS, [_fix_row(f) for f in result.fixes])
    text = json.dumps(result.summary, indent=2, allow_nan=False)
    (folder / "summary.json").write_text(text + "\n", encoding="utf-8")
    if plot:
        from lbl_estimator.plots import write_plots  # noqa: PLC0415 (optional extra)

        write_plots(result, folder)


def write_result(
    result: EstimateResult, out_dir: str | Path, plot: bool = False, force: bool = False
) -> Path:
    """Write the result files into ``out_dir`` atomically; returns ``out_dir``.

    Args:
        result: What ``pipeline.estimate`` returned.
        out_dir: Target folder; its parent is created if needed.
        plot: Also write the PNG figures (needs matplotlib: ``lbl-glider[plot]``).
        force: Replace an existing ``out_dir`` (only after the new one is complete).

    Raises:
        FileExistsError: ``out_dir`` exists and ``force`` is False (nothing is written).
        PlottingUnavailableError: ``plot`` without matplotlib (nothing is written).
    """
    target = Path(out_dir)
    if target.exists() and not force:
        raise FileExistsError(f"{target} exists; use --force to replace it")
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = _sibling(target, "tmp")
    try:
        _write_all(result, staging, plot)
        if target.exists():
            retired = _sibling(target, "old")
            target.rename(retired / target.name)
            staging.rename(target)
            shutil.rmtree(retired)
        else:
            staging.rename(target)
    finally:
        if staging.exists():
            shutil.rmtree(staging)
    return target
