"""``lbl field-day`` on the command line: a real Seaglider dive flown from its `.eng` and from a
basestation `.nc` (when the shared files are there), and an existing output folder refused
without ``--force``."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

import pytest
from mcap_ros2.reader import read_ros2_messages

from lbl_estimator.readers.seaglider import load_dive
from lbl_nodes.cli.field_day import main

pytestmark = pytest.mark.graph


def _truth(out: Path) -> list[object]:
    """The /sim/glider/truth messages of the run in ``out``."""
    return [
        record.ros_msg
        for path in sorted(out.glob("bag/split_*/*.mcap"))
        for record in read_ros2_messages(str(path), topics=["/sim/glider/truth"])
    ]


def _fly(
    glider_log: Path, hours: str, out: Path, capsys: pytest.CaptureFixture[str]
) -> tuple[dict[str, object], str, str]:
    """``lbl field-day`` flying ``glider_log`` for ``hours`` into ``out``, no report; asserted
    to succeed and to name the log in its summary. The summary, its stdout and its stderr."""
    status = main(
        ["--glider-log", str(glider_log), "--hours", hours, "--out", str(out), "--no-report"]
    )
    captured = capsys.readouterr()
    assert status == 0, captured.err
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["glider"] == str(glider_log)
    return summary, captured.out, captured.err


def test_cli_flies_a_real_seaglider_dive(
    seaglider_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    eng = seaglider_dir / "p5610002.eng"
    out = tmp_path / "sg561"
    summary, printed, err = _fly(eng, "0.1", out, capsys)
    assert "\r" not in err  # no progress line: stderr is not a terminal here
    assert "RMSE to truth" in printed
    assert summary["simulated_s"] == pytest.approx(360.0)
    truth = _truth(out)
    depths = [m.depth_m for m in truth]
    assert len(truth) == 360 // 5 + 1
    assert 0.0 <= min(depths) < max(depths) <= 100.0  # sg561 dive 2 went to 99 m
    start = load_dive(eng).start_utc
    first = truth[0].header.stamp.sec  # type: ignore[attr-defined]
    assert datetime.fromtimestamp(first, UTC).date() == start.date()  # the dive's own date
    assert 0.0 <= first - start.timestamp() < 60.0
    assert not any((out / "glider").glob("*"))  # still under water when the day ended


def test_cli_flies_a_basestation_nc(
    seaglider_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    nc = seaglider_dir / "p2360003.nc"
    out = tmp_path / "sg236"
    # 12 minutes: sg236 dive 3 is below the 20 m surface-loss depth from its 4th minute on.
    _fly(nc, "0.2", out, capsys)
    depths = [m.depth_m for m in _truth(out)]
    assert len(depths) == 720 // 5 + 1
    assert min(depths) < 20.0 and 60.0 < max(depths) < 70.0  # its descent: 1 m to 68 m


def test_cli_refuses_an_existing_output_without_force(tmp_path: Path) -> None:
    (tmp_path / "keep.txt").write_text("precious", encoding="utf-8")
    assert main(["--hours", "0.01", "--out", str(tmp_path)]) == 2
    assert (tmp_path / "keep.txt").read_text(encoding="utf-8") == "precious"
