"""Calibration of the ranging and the compass against the report's Appendix A numbers."""

import math
from pathlib import Path

import numpy as np
import pytest

from lbl_estimator.calibrate_cli import read_heading_log
from lbl_estimator.calibration import (
    calibrate_compass,
    calibrate_rtt,
    compass_config_fragment,
    fragment_yaml,
    pooled_variance,
    read_heading_csv,
    read_rtt_calibration,
    rtt_config_fragment,
    wrap_angle_rad,
)
from lbl_estimator.config import load_config
from lbl_estimator.errors import EstimationError, InputError
from lbl_estimator.ranging import slant_variance_m2

# Report Fig. 14: TAT 19.8875 ms, c 1441.5 m/s; three clusters (sizes and std as printed there;
# distances from the RTT levels of Fig. 15). The stds are scaled so that the pooled variance is
# the report's 1.868 ms² (the printed, raw stds pool to 2.032 ms²: the report's value is after
# the outlier removal of Fig. 16b).
TAT_S = 0.0198875
SPEED_MPS = 1441.5
DISTANCES_M = (52.0, 92.0, 162.0)
SIZES = (1330, 2115, 1618)
FIG14_STD_S = np.array([1.3964, 0.9443, 1.8951]) * 1e-3
REPORT_RTT_VARIANCE_S2 = 1.868e-6


def report_like_samples(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    scale = math.sqrt(REPORT_RTT_VARIANCE_S2 / pooled_variance(SIZES, FIG14_STD_S**2))
    distance = np.repeat(DISTANCES_M, SIZES)
    std = np.repeat(FIG14_STD_S * scale, SIZES)
    rng = np.random.default_rng(seed)
    return distance, TAT_S + 2.0 * distance / SPEED_MPS + rng.normal(0.0, std), std


def test_pooled_variance_is_the_size_weighted_mean() -> None:
    assert pooled_variance([2, 6], [1.0, 3.0]) == pytest.approx((2 * 1.0 + 6 * 3.0) / 8)
    assert pooled_variance(SIZES, FIG14_STD_S**2) * 1e6 == pytest.approx(2.0324, abs=1e-4)
    with pytest.raises(EstimationError):
        pooled_variance([2, 0], [1.0, 1.0])


def test_calibration_pools_the_cluster_sample_variances() -> None:
    distance, rtt, _ = report_like_samples(seed=3)
    calibration = calibrate_rtt(distance, rtt)
    expected = [rtt[distance == d].var(ddof=1) for d in DISTANCES_M]
    assert [c.variance_s2 for c in calibration.clusters] == pytest.approx(expected)
    assert [c.size for c in calibration.clusters] == list(SIZES)
    assert calibration.rtt_variance_s2 == pytest.approx(pooled_variance(SIZES, expected))
    assert calibration.rtt_variance_s2 == pytest.approx(REPORT_RTT_VARIANCE_S2, rel=0.05)


def test_report_slant_variance() -> None:
    # Appendix A: σ²_R3D = (1480 / 2)² · 1.868 ms² = 1.023 m²
    assert slant_variance_m2(REPORT_RTT_VARIANCE_S2, 1480.0) == pytest.approx(1.023, abs=5e-4)


def test_recovers_tat_and_speed_within_the_interval() -> None:
    distance, rtt, _ = report_like_samples(seed=11)
    calibration = calibrate_rtt(distance, rtt)
    assert calibration.tat_ci_s[0] <= TAT_S <= calibration.tat_ci_s[1]
    assert calibration.sound_speed_ci_mps[0] <= SPEED_MPS <= calibration.sound_speed_ci_mps[1]
    assert calibration.tat_std_s < 1e-4
    assert calibration.sound_speed_std_mps < 1.0


@pytest.mark.slow
def test_95_percent_intervals_cover_the_truth_about_95_percent_of_the_time() -> None:
    runs = 400
    covered_tat = covered_speed = 0
    for seed in range(runs):
        distance, rtt, _ = report_like_samples(seed)
        calibration = calibrate_rtt(distance, rtt)
        covered_tat += calibration.tat_ci_s[0] <= TAT_S <= calibration.tat_ci_s[1]
        low, high = calibration.sound_speed_ci_mps
        covered_speed += low <= SPEED_MPS <= high
    # binomial σ at 95 % over 400 runs is 1.1 %; ±4 % is a tolerant band
    assert 0.91 <= covered_tat / runs <= 0.99
    assert 0.91 <= covered_speed / runs <= 0.99


def test_cluster_variance_intervals_are_wider_than_a_common_variance_would_give() -> None:
    # The noisiest cluster is the farthest, so the slope's uncertainty exceeds the OLS value.
    distance, rtt, _ = report_like_samples(seed=5)
    calibration = calibrate_rtt(distance, rtt)
    X = np.column_stack((np.ones_like(distance), distance))
    residual = rtt - X @ np.array([calibration.tat_s, calibration.slope_s_per_m])
    classical = residual.var(ddof=2) * np.linalg.inv(X.T @ X)
    assert calibration.slope_std_s_per_m > 1.1 * math.sqrt(classical[1, 1])


def test_outlier_band_removes_multipath_replies() -> None:
    distance, rtt, _ = report_like_samples(seed=8)
    rtt = rtt.copy()
    rtt[::50] += 0.015  # late multipath arrivals, 15 ms
    raw = calibrate_rtt(distance, rtt)
    banded = calibrate_rtt(distance, rtt, outlier_band_s=0.008)
    assert banded.samples_removed == len(rtt[::50])
    assert raw.rtt_variance_s2 > 2 * REPORT_RTT_VARIANCE_S2
    assert banded.rtt_variance_s2 == pytest.approx(REPORT_RTT_VARIANCE_S2, rel=0.1)


@pytest.mark.parametrize(
    ("distance", "rtt", "message"),
    [
        ([10.0, 10.0, 10.0], [0.03, 0.031, 0.032], "2 or more distinct distances"),
        ([10.0, 10.0, 20.0], [0.03, 0.031, 0.05], "at least 2"),
        ([10.0, 10.0, 20.0, 20.0], [0.05, 0.051, 0.03, 0.031], "does not grow"),
    ],
)
def test_rtt_calibration_refuses_unusable_data(
    distance: list[float], rtt: list[float], message: str
) -> None:
    with pytest.raises(EstimationError, match=message):
        calibrate_rtt(distance, rtt)


def test_rtt_fragment_reads_back_with_load_config(tmp_path: Path) -> None:
    distance, rtt, _ = report_like_samples(seed=2)
    calibration = calibrate_rtt(distance, rtt)
    path = tmp_path / "rtt.yaml"
    path.write_text(fragment_yaml(rtt_config_fragment(calibration, 1480.0), ["test"]))
    config = load_config(path)
    assert config.tat_s == pytest.approx(calibration.tat_s, rel=1e-12)
    assert config.sound_speed.constant_mps == 1480.0
    assert config.noise.rtt_variance_s2 == pytest.approx(calibration.rtt_variance_s2, rel=1e-12)
    assert config.noise.range_variance_m2 is None
    default_speed = rtt_config_fragment(calibration)["sound_speed"]["constant_mps"]
    assert default_speed == calibration.sound_speed_mps


def test_compass_fragment_reads_back_with_load_config(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    calibration = calibrate_compass(1.0 + rng.normal(0.0, math.sqrt(7.6e-5), 4408))
    path = tmp_path / "compass.yaml"
    path.write_text(fragment_yaml(compass_config_fragment(calibration), ["compass"]))
    config = load_config(path)
    assert config.noise.heading_variance_rad2 == pytest.approx(calibration.variance_rad2)


def test_compass_recovers_mean_and_variance() -> None:
    rng = np.random.default_rng(7)
    heading = math.radians(123.0) + rng.normal(0.0, math.sqrt(7.6e-5), 4408)
    calibration = calibrate_compass(heading)
    assert math.degrees(calibration.mean_rad) == pytest.approx(123.0, abs=0.05)
    # variance of a sample variance: 2σ⁴/n, so 5 σ is 10 % here
    assert calibration.variance_rad2 == pytest.approx(7.6e-5, rel=0.11)
    assert calibration.variance_rad2 == pytest.approx(np.var(heading))


def test_compass_works_across_the_0_360_wrap() -> None:
    rng = np.random.default_rng(9)
    deviation = rng.normal(0.0, math.radians(0.5), 2000)
    away = calibrate_compass(math.radians(180.0) + deviation)
    wrapped = np.mod(math.radians(359.8) + deviation, 2.0 * math.pi)  # values near 0 and 2π
    assert np.any(wrapped < 0.1) and np.any(wrapped > 6.2)
    near = calibrate_compass(wrapped)
    shift = math.degrees(near.mean_rad) - 359.8
    assert shift == pytest.approx(math.degrees(away.mean_rad) - 180.0, abs=1e-6)
    assert near.variance_rad2 == pytest.approx(away.variance_rad2, rel=1e-9)
    assert near.variance_rad2 < 1e-4  # a naive variance of the raw values would be ~10 rad²


def test_compass_refuses_too_few_or_bad_headings() -> None:
    with pytest.raises(EstimationError):
        calibrate_compass([1.0])
    with pytest.raises(EstimationError):
        calibrate_compass([1.0, math.nan])


def test_readers_name_file_line_and_column(tmp_path: Path) -> None:
    calib = tmp_path / "calib.csv"
    calib.write_text("distance_m,rtt_s\n10,0.034\n20,abc\n")
    with pytest.raises(InputError) as err:
        read_rtt_calibration(calib)
    assert (err.value.path, err.value.line, err.value.column) == (str(calib), 3, "rtt_s")
    heading = tmp_path / "heading.csv"
    heading.write_text("time_s,heading\n0,10\n")
    with pytest.raises(InputError) as err:
        read_heading_csv(heading)
    assert (err.value.line, err.value.column) == (1, "heading")


def test_heading_csv_in_degrees(tmp_path: Path) -> None:
    path = tmp_path / "heading.csv"
    path.write_text("time_s,heading_deg\n0,359\n1,1\n")
    record = read_heading_csv(path)
    assert record.heading_rad == pytest.approx(np.radians([359.0, 1.0]))
    calibration = calibrate_compass(record.heading_rad)
    assert abs(float(wrap_angle_rad(calibration.mean_rad))) < 1e-9  # north, not 180°
    assert calibration.variance_rad2 == pytest.approx(math.radians(1.0) ** 2)


def test_real_sg561_eng_runs(seaglider_dir: Path) -> None:
    # The glider is diving, not stationary: only check the pipeline runs and stays finite.
    record = read_heading_log(seaglider_dir / "p5610002.eng")
    calibration = calibrate_compass(record.heading_rad)
    assert calibration.count == len(record.heading_rad) > 10
    assert math.isfinite(calibration.variance_rad2) and calibration.variance_rad2 > 0.0
    assert 0.0 <= calibration.mean_rad < 2.0 * math.pi
