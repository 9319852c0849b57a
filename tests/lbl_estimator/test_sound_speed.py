"""Sound speed: check values, validity handling, harmonic-mean effective speed, CTD CSV."""

import gsw
import numpy as np
import pytest
from scipy.integrate import quad

from lbl_estimator.errors import ConfigError, InputError, ReadError
from lbl_estimator.sound_speed import (
    ConstantSoundSpeed,
    SoundSpeedDomainError,
    SoundSpeedProfile,
    SoundSpeedRangeWarning,
    mackenzie_mps,
    teos10_mps,
)


def test_mackenzie_check_value():
    # Mackenzie (1981) check value, shared/notes/devices.md.
    assert float(mackenzie_mps(10.0, 35.0, 1000.0)) == pytest.approx(1506.264, abs=5e-4)


def test_mackenzie_is_vectorised():
    speeds = mackenzie_mps([10.0, 10.0], 35.0, np.array([[0.0], [1000.0]]))
    assert speeds.shape == (2, 2)
    assert speeds[1, 0] == pytest.approx(1506.264, abs=5e-4)
    assert speeds[0, 0] == pytest.approx(1448.96 + 4.591 * 10 - 5.304e-2 * 100 + 2.374e-4 * 1000)


def test_mackenzie_out_of_range_warns_or_raises():
    with pytest.warns(SoundSpeedRangeWarning, match="salinity_psu"):
        mackenzie_mps(10.0, 10.0, 5.0)
    with pytest.raises(SoundSpeedDomainError, match="temperature_c"):
        mackenzie_mps(35.0, 35.0, 5.0, strict=True)


def test_mackenzie_non_finite_raises_value_error():
    with pytest.raises(ValueError, match="non-finite"):
        mackenzie_mps(np.nan, 35.0, 5.0)


def test_gsw_check_value_and_teos10_conversion():
    assert gsw.sound_speed(35.0, 10.0, 1000.0) == pytest.approx(1506.40, abs=5e-3)
    # SP→SA, t→CT and depth→pressure shift the result a little from the raw call,
    # and TEOS-10 agrees with Mackenzie to well under 1 m/s here.
    speed = float(teos10_mps(35.0, 10.0, 1000.0, latitude_deg=47.0))
    assert speed != pytest.approx(1506.40, abs=1e-3)
    assert speed == pytest.approx(float(mackenzie_mps(10.0, 35.0, 1000.0)), abs=0.5)


def test_constant_sound_speed():
    model = ConstantSoundSpeed(1480.0)
    assert model.speed_at(55.0) == 1480.0
    assert model.effective_speed_mps(0.0, 100.0) == 1480.0
    with pytest.raises(ConfigError):
        ConstantSoundSpeed(-1.0)


PROFILE = SoundSpeedProfile(
    np.array([0.0, 10.0, 30.0, 100.0]), np.array([1440.0, 1470.0, 1470.0, 1520.0])
)


def test_profile_interpolates_and_extrapolates_constant():
    assert PROFILE.speed_at(5.0) == pytest.approx(1455.0)
    assert PROFILE.speed_at(-3.0) == 1440.0
    assert PROFILE.speed_at(500.0) == 1520.0
    assert PROFILE.effective_speed_mps(20.0, 20.0) == 1470.0


@pytest.mark.parametrize(
    ("depth_a", "depth_b"), [(0.0, 100.0), (3.0, 57.0), (-20.0, 140.0), (80.0, 12.0)]
)
def test_effective_speed_is_harmonic_mean(depth_a, depth_b):
    low, high = sorted((depth_a, depth_b))
    slowness, _ = quad(
        lambda z: 1.0 / PROFILE.speed_at(z), low, high, points=[0.0, 10.0, 30.0, 100.0], limit=200
    )
    harmonic = (high - low) / slowness
    arithmetic, _ = quad(PROFILE.speed_at, low, high, points=[0.0, 10.0, 30.0, 100.0], limit=200)
    arithmetic /= high - low
    effective = PROFILE.effective_speed_mps(depth_a, depth_b)
    assert effective == pytest.approx(harmonic, rel=1e-12)
    assert effective < arithmetic - 0.01  # harmonic < arithmetic mean for a varying c


def test_effective_speed_close_depths_tends_to_local_speed():
    assert PROFILE.effective_speed_mps(5.0, 5.0 + 1e-6) == pytest.approx(1455.0, abs=1e-5)


def test_profile_rejects_bad_arrays():
    with pytest.raises(ConfigError, match="must increase by at least"):
        SoundSpeedProfile(np.array([0.0, 0.0]), np.array([1500.0, 1500.0]))
    with pytest.raises(ConfigError):
        SoundSpeedProfile(np.array([0.0]), np.array([1500.0, 1500.0]))


def test_from_ctd_equations():
    depth, temperature, salinity = [20.0, 60.0, 100.0], [10.0, 9.0, 8.5], [29.0, 30.0, 30.5]
    mackenzie = SoundSpeedProfile.from_ctd(depth, temperature, salinity)
    teos = SoundSpeedProfile.from_ctd(depth, temperature, salinity, equation="teos10")
    np.testing.assert_allclose(mackenzie.speeds_mps, mackenzie_mps(temperature, salinity, depth))
    np.testing.assert_allclose(teos.speeds_mps, mackenzie.speeds_mps, atol=1.0)
    with pytest.raises(ConfigError, match="equation"):
        SoundSpeedProfile.from_ctd(depth, temperature, salinity, equation="wilson")


def test_from_csv_round_trip(tmp_path):
    path = tmp_path / "ctd.csv"
    path.write_text(
        "# Port Susan cast\ndepth_m,temperature_c,salinity_psu,extra\n"
        "20,10.0,29.0,x\n\n60,9.0,30.0,y\n"
    )
    profile = SoundSpeedProfile.from_csv(path)
    np.testing.assert_allclose(profile.depths_m, [20.0, 60.0])
    np.testing.assert_allclose(
        profile.speeds_mps, mackenzie_mps([10.0, 9.0], [29.0, 30.0], [20.0, 60.0])
    )


@pytest.mark.parametrize(
    ("text", "line", "column"),
    [
        ("depth_m,temperature_c\n1,2\n", 1, "salinity_psu"),
        ("depth_m,temperature_c,salinity_psu\n1,2,30\n2,abc,30\n", 3, "temperature_c"),
        ("depth_m,temperature_c,salinity_psu\n1,2,30\n1,2,30\n", 3, "depth_m"),
        ("depth_m,temperature_c,salinity_psu\n1,2\n", 2, "salinity_psu"),
        ("depth_m,temperature_c,salinity_psu\n1,nan,30\n", 2, "temperature_c"),
        ("depth_m,temperature_c,salinity_psu\n1,1e308,30\n", 2, "temperature_c"),
        ("depth_m,temperature_c,salinity_psu\n1e300,10,30\n", 2, "depth_m"),
        ("depth_m,temperature_c,salinity_psu\n0,10,30\n1e-320,10,30\n", 3, "depth_m"),
    ],
    ids=[
        "missing-column",
        "not-number",
        "depth-not-increasing",
        "short-row",
        "nan",
        "hot",
        "deep",
        "tiny-step",
    ],
)
def test_from_csv_errors_name_line_and_column(tmp_path, text, line, column):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        SoundSpeedProfile.from_csv(path)
    assert (info.value.path, info.value.line, info.value.column) == (str(path), line, column)


def test_dev_zero_as_a_ctd_table_is_refused_at_the_size_limit(monkeypatch):
    monkeypatch.setattr("lbl_estimator.readers.csv_logs.MAX_CSV_BYTES", 10**6)
    with pytest.raises(ReadError, match="more than 1000000 bytes"):
        SoundSpeedProfile.from_csv("/dev/zero")  # was MemoryError
