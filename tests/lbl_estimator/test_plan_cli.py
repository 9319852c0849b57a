"""``lbl plan`` end to end on small beacon files."""

from pathlib import Path

import pytest

from lbl_estimator.plan_cli import main
from lbl_nodes import cli

TRIANGLE = "beacon_id,north_m,east_m,depth_m\n1,1000,0,2\n2,-500,866.03,2\n3,-500,-866.03,2\n"
SMALL = ["--points", "31", "--candidates", "7"]


def beacons_csv(folder: Path, text: str) -> Path:
    path = folder / "beacons.csv"
    path.write_text(text)
    return path


def test_summary_reports_the_centre_closed_form(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = beacons_csv(tmp_path, TRIANGLE)
    assert main(["--beacons", str(path), "--range-std", "3", "--depth", "100", *SMALL]) == 0
    printed = capsys.readouterr().out
    # σ² = 9 m²: |Cθ| = (2·9/3)² = 36 m⁴, DRMS = sqrt(12) = 3.46 m, ellipse sqrt(6) = 2.45 m
    assert "at the centroid (0.0, 0.0) m: |Cθ| 36 m⁴, DRMS 3.46 m, ellipse 2.45 × 2.45 m" in printed
    assert "slant ranges 281 to 2945 m" in printed
    assert "added buoy: north" in printed


def test_noise_comes_from_the_configuration(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "c.yaml"
    config.write_text("noise:\n  rtt_variance_s2: 1.868e-6\n  range_variance_m2: null\n")
    path = beacons_csv(tmp_path, TRIANGLE)
    assert main(["--beacons", str(path), "--config", str(config), *SMALL]) == 0
    assert "range σ 1.011 m (σ² 1.02292 m²)" in capsys.readouterr().out


@pytest.mark.slow
def test_writes_the_map_and_summary_through_lbl(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    path = beacons_csv(
        tmp_path, "beacon_id,north_m,east_m,depth_m\n1,0,-1000,2\n2,20,0,2\n3,0,1000,2\n"
    )
    out = tmp_path / "plan"
    assert cli.main(["plan", "--beacons", str(path), "--out", str(out), *SMALL]) == 0
    assert (out / "plan.png").stat().st_size > 10_000
    summary = (out / "plan_summary.txt").read_text()
    assert summary.strip() in capsys.readouterr().out
    assert main(["--beacons", str(path), "--out", str(out), *SMALL]) == 2
    assert "--force" in capsys.readouterr().err


def test_malformed_beacons_name_file_line_and_column(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = beacons_csv(tmp_path, "beacon_id,north_m,east_m,depth_m\n1,0,0,2\n2,5,east,2\n")
    assert main(["--beacons", str(path)]) == 2
    error = capsys.readouterr().err
    assert f"{path}, line 3, column 'east_m'" in error and error.count("\n") == 1


def test_bad_area_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = beacons_csv(tmp_path, TRIANGLE)
    assert main(["--beacons", str(path), "--area", "0", "0", "0", "1", *SMALL]) == 2
    assert "empty operating area" in capsys.readouterr().err


def test_out_that_is_the_input_or_a_file_is_refused_even_with_force(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    path = beacons_csv(tmp_path, TRIANGLE)
    assert main(["--beacons", str(path), "--out", str(path), "--force", *SMALL]) == 2
    assert "is the input" in capsys.readouterr().err
    assert main(["--beacons", str(path), "--out", str(tmp_path), "--force", *SMALL]) == 2
    assert "contains the input" in capsys.readouterr().err
    notes = tmp_path / "notes.txt"
    notes.write_text("mine")
    assert main(["--beacons", str(path), "--out", str(notes), "--force", *SMALL]) == 2
    assert "is a file" in capsys.readouterr().err
    assert path.read_text() == TRIANGLE and notes.read_text() == "mine"
