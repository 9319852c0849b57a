"""The glider's files on the command lines of ``lbl field-day`` and ``lbl launch sim``: `.eng`
and `.nc`, several dives joined, and every mistake one line with exit status 2, before any node
starts (no DDS here)."""

from __future__ import annotations

from pathlib import Path

import pytest

from lbl_nodes.cli import field_day, launch
from lbl_nodes.harness.day import (
    duration_text,
    field_day_from_args,
    multi_process_settings,
    node_configs,
)
from lbl_nodes.nodes.simulated.glider import build_trajectory


def test_several_dives_make_one_day_as_long_as_their_record(seaglider_dir: Path) -> None:
    one = field_day_from_args(None, 1, [str(seaglider_dir / "p5610002.eng")], seed=0)
    two = field_day_from_args(
        None, 1, [str(seaglider_dir / "p5610003.eng"), str(seaglider_dir / "p5610002.eng")], 0
    )
    assert len(two.glider_files) == 2
    assert two.glider_offset_s == one.glider_offset_s  # both start at dive 2, the earlier
    assert two.duration_s > 2 * one.duration_s  # dive 3, and the surface time between


@pytest.mark.parametrize("name", ["p5610003.eng", "p5610004.eng", "p2360003.nc"])
def test_a_whole_record_flies_without_hours(name: str, seaglider_dir: Path, tmp_path: Path) -> None:
    """The day of a whole record leaves the glider the trajectory it runs on past the day's
    end (before, it ended there and the glider's configuration was refused)."""
    day = field_day_from_args(None, 1, [str(seaglider_dir / name)], seed=0)
    glider = node_configs(day, multi_process_settings(day), tmp_path).glider
    trajectory = build_trajectory(glider)
    assert trajectory.time_s[-1] - 1.0 < day.glider_offset_s + glider.duration_s
    assert glider.duration_s > day.duration_s


def test_a_basestation_nc_is_read_as_nc(seaglider_dir: Path) -> None:
    day = field_day_from_args(None, 1, [str(seaglider_dir / "p2360003.nc")], seed=0)
    assert day.duration_s > 3600.0  # sg236 dive 3: more than an hour of flight


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--glider-log", "missing.eng"], "missing.eng, file: no such file or folder"),
        (["--hours", "9", "--glider-log", "{dir}/p5610002.eng"], "(1 dive, 25 min 30 s)"),
    ],
    ids=["missing-file", "hours-beyond-the-record"],
)
def test_field_day_glider_mistakes_are_one_line(
    argv: list[str],
    expected: str,
    seaglider_dir: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    argv = [arg.replace("{dir}", str(seaglider_dir)) for arg in argv]
    assert field_day.main([*argv, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and expected in err, err
    assert not (tmp_path / "out").exists()


def test_launch_sim_reports_a_bad_glider_file_at_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "p5610002.eng"
    bad.write_text("%start: not a date\n", encoding="utf-8")
    (tmp_path / "p5610002.log").write_text("", encoding="utf-8")
    assert launch.main(["sim", "--eng", str(bad), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bad) in err, err
    assert not (tmp_path / "out").exists()  # no node was started


def test_durations_read_as_people_say_them() -> None:
    assert [duration_text(s) for s in (40.4, 725.0, 6720.0)] == ["40 s", "12 min 5 s", "1 h 52 min"]
