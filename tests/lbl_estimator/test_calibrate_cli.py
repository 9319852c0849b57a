"""``lbl calibrate rtt|compass`` end to end on small synthetic files and a real .eng file."""

import math
from pathlib import Path

import numpy as np
import pytest

from lbl_estimator.calibrate_cli import main
from lbl_estimator.config import load_config
from lbl_nodes import cli


@pytest.fixture(scope="module")
def calibration_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """RTTs at 3 known distances: TAT 19.9 ms, c 1441.5 m/s, σ 1.37 ms."""
    rng = np.random.default_rng(21)
    distance = np.repeat([52.0, 92.0, 162.0], 300)
    rtt = 0.0199 + 2.0 * distance / 1441.5 + rng.normal(0.0, 1.37e-3, distance.size)
    path = tmp_path_factory.mktemp("calibrate") / "calib.csv"
    lines = ["distance_m,rtt_s", *(f"{d},{t:.7f}" for d, t in zip(distance, rtt, strict=True))]
    path.write_text("\n".join(lines) + "\n")
    return path


def heading_csv(folder: Path, degrees: np.ndarray) -> Path:
    path = folder / "heading.csv"
    rows = (f"{i},{h:.5f}" for i, h in enumerate(degrees))
    path.write_text("time_s,heading_deg\n" + "\n".join(rows) + "\n")
    return path


def test_rtt_writes_a_config_that_load_config_accepts(
    calibration_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cal"
    assert main(["rtt", str(calibration_csv), "--sound-speed", "1480", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "TAT 19." in printed and "95% CI" in printed and "σ²_R3D" in printed
    config = load_config(out / "rtt_calibration.yaml")
    assert config.tat_s == pytest.approx(0.0199, abs=3e-4)
    assert config.sound_speed.constant_mps == 1480.0
    assert config.noise.rtt_variance_s2 == pytest.approx(1.37e-3**2, rel=0.15)
    assert config.noise.range_variance_m2 is None


@pytest.mark.slow
def test_rtt_without_out_prints_the_fragment_and_plot_needs_matplotlib_and_out(
    calibration_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["rtt", str(calibration_csv)]) == 0
    printed = capsys.readouterr().out
    assert "tat_s: 0.0" in printed and "rtt_variance_s2:" in printed
    assert main(["rtt", str(calibration_csv), "--plot"]) == 2
    assert "--plot needs --out" in capsys.readouterr().err
    pytest.importorskip("matplotlib")
    out = tmp_path / "cal"
    assert main(["rtt", str(calibration_csv), "--out", str(out), "--plot"]) == 0
    assert (out / "rtt_calibration.png").stat().st_size > 10_000


def test_existing_output_is_refused_without_force(
    calibration_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["rtt", str(calibration_csv), "--out", str(tmp_path)]) == 0
    assert main(["rtt", str(calibration_csv), "--out", str(tmp_path)]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["rtt", str(calibration_csv), "--out", str(tmp_path), "--force"]) == 0


def test_malformed_csv_names_file_line_and_column(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad.csv"
    path.write_text("distance_m,rtt_s\n10,0.034\n20,0.05x\n")
    assert main(["rtt", str(path)]) == 2
    error = capsys.readouterr().err
    assert f"{path}, line 3, column 'rtt_s'" in error and error.count("\n") == 1
    heading = tmp_path / "bad_heading.csv"
    heading.write_text("time_s,heading_deg\n0,10\n1\n")
    assert main(["compass", str(heading)]) == 2
    assert f"{heading}, line 3, column 'heading_deg'" in capsys.readouterr().err


def test_compass_csv_near_north(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rng = np.random.default_rng(3)
    degrees = np.mod(rng.normal(0.2, math.degrees(math.sqrt(7.6e-5)), 3000), 360.0)
    path = heading_csv(tmp_path, degrees)
    assert main(["compass", str(path), "--out", str(tmp_path / "c")]) == 0
    assert "circular mean heading 0.2" in capsys.readouterr().out
    config = load_config(tmp_path / "c" / "compass_calibration.yaml")
    assert config.noise.heading_variance_rad2 == pytest.approx(7.6e-5, rel=0.1)


def test_compass_on_a_real_eng_file_through_lbl(
    seaglider_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["calibrate", "compass", str(seaglider_dir / "p5610002.eng")]) == 0
    printed = capsys.readouterr().out
    assert "heading_variance_rad2:" in printed
    variance = float(printed.split("heading_variance_rad2:")[1].split()[0])
    assert math.isfinite(variance) and variance > 0.0


@pytest.mark.slow
def test_compass_plot(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    rng = np.random.default_rng(5)
    path = heading_csv(tmp_path, rng.normal(90.0, 0.5, 500))
    assert main(["compass", str(path), "--out", str(tmp_path / "c"), "--plot"]) == 0
    assert (tmp_path / "c" / "compass_calibration.png").stat().st_size > 10_000


def test_out_holding_the_input_or_another_calibration_is_refused_even_with_force(
    calibration_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = tmp_path / "data"
    data.mkdir()
    calib = data / "calib.csv"
    calib.write_bytes(calibration_csv.read_bytes())
    assert main(["rtt", str(calib), "--out", str(data), "--force"]) == 2
    assert "contains the input" in capsys.readouterr().err
    assert main(["rtt", str(calib), "--out", str(calib), "--force"]) == 2
    assert "is the input" in capsys.readouterr().err
    assert calib.read_bytes() == calibration_csv.read_bytes()
    out = tmp_path / "cal"
    assert main(["rtt", str(calib), "--out", str(out)]) == 0
    headings = heading_csv(tmp_path, np.full(50, 10.0))
    assert main(["compass", str(headings), "--out", str(out), "--force"]) == 2
    assert "written by 'lbl calibrate rtt'" in capsys.readouterr().err
    assert (out / "rtt_calibration.yaml").exists()
