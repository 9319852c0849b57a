"""The configuration: documented defaults, YAML merging, validation naming the key."""

from pathlib import Path

import pytest
import yaml

from lbl_estimator.config import (
    config_from_mapping,
    config_to_mapping,
    default_config_text,
    load_config,
    sound_speed_model,
    with_overrides,
)
from lbl_estimator.errors import ConfigError
from lbl_estimator.sound_speed import ConstantSoundSpeed, SoundSpeedProfile


def leaf_keys(data: dict, prefix: str = "") -> list[str]:
    keys = []
    for key, value in data.items():
        if isinstance(value, dict):
            keys += leaf_keys(value, f"{prefix}{key}.")
        else:
            keys.append(f"{prefix}{key}")
    return keys


def test_defaults_are_the_reports_section5_values() -> None:
    config = load_config()
    assert config.tat_s == 0.020
    assert config.noise.range_variance_m2 == 10.0
    assert config.noise.heading_variance_rad2 == 7.6e-5
    assert config.noise.process_noise_psd == pytest.approx((0, 0, 7.6e-5, 1e-6, 1e-6, 1e-6))
    assert config.initial_state.speed_mps == 0.2
    assert config.cycle_s == 12.0
    assert isinstance(sound_speed_model(config.sound_speed), ConstantSoundSpeed)


def test_every_default_key_is_documented_by_a_comment() -> None:
    lines = default_config_text().splitlines()
    for key in leaf_keys(yaml.safe_load(default_config_text())):
        name = key.rsplit(".", 1)[-1]
        index = next(i for i, line in enumerate(lines) if line.strip().startswith(f"{name}:"))
        above = lines[max(index - 3, 0) : index]  # a cast's three lists share one comment
        assert any(line.strip().startswith("#") for line in above), f"{key}: no comment"


def test_the_mapping_round_trips() -> None:
    config = load_config()
    assert config_from_mapping(config_to_mapping(config)) == config


def test_user_file_overrides_only_its_keys(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("tat_s: 0.03\ngates:\n  lockout_s: 0.5\nmotion_model: turn_rate_state\n")
    config = load_config(path)
    assert (config.tat_s, config.gates.lockout_s, config.motion_model) == (
        0.03,
        0.5,
        "turn_rate_state",
    )
    assert config.gates.window_s == 4.0


def test_inline_cast_and_relative_ctd_path(tmp_path: Path) -> None:
    config = config_from_mapping(
        {
            "sound_speed": {
                "depth_m": [0, 50, 100],
                "temperature_c": [12, 10, 9],
                "salinity_psu": [29, 30, 30.5],
            }
        }
    )
    model = sound_speed_model(config.sound_speed)
    assert isinstance(model, SoundSpeedProfile)
    assert 1470.0 < model.effective_speed_mps(0.0, 100.0) < 1500.0
    (tmp_path / "ctd.csv").write_text("depth_m,temperature_c,salinity_psu\n0,12,29\n100,9,30\n")
    (tmp_path / "c.yaml").write_text("sound_speed:\n  ctd_path: ctd.csv\n  equation: teos10\n")
    from_file = sound_speed_model(load_config(tmp_path / "c.yaml").sound_speed)
    assert isinstance(from_file, SoundSpeedProfile)
    assert from_file.depths_m[-1] == 100.0


def test_overrides_replace_tat_and_any_profile() -> None:
    config = config_from_mapping(
        {"sound_speed": {"depth_m": [0], "temperature_c": [10], "salinity_psu": [30]}}
    )
    changed = with_overrides(config, tat_s=0.05, sound_speed_mps=1500.0)
    assert changed.tat_s == 0.05
    assert not changed.sound_speed.has_profile
    assert sound_speed_model(changed.sound_speed) == ConstantSoundSpeed(1500.0)


@pytest.mark.parametrize(
    ("user", "key"),
    [
        ({"tat": 0.02}, "tat"),
        ({"gates": {"lockout": 1}}, "gates.lockout"),
        ({"gates": 3}, "gates"),
        ({"tat_s": "fast"}, "tat_s"),
        ({"noise": {"rtt_variance_s2": 1e-6}}, "noise.range_variance_m2"),
        ({"noise": {"process_noise_psd": [0, 0, 1]}}, "noise.process_noise_psd"),
        ({"noise": {"process_noise_psd": [0, 0, -1, 0, 0, 0]}}, "noise.process_noise_psd[2]"),
        ({"gates": {"window_s": 0.3}}, "gates.window_s"),
        ({"gates": {"innovation_gate_probability": 1.5}}, "gates.innovation_gate_probability"),
        ({"motion_model": "bicycle"}, "motion_model"),
        ({"sound_speed": {"equation": "unesco"}}, "sound_speed.equation"),
        ({"sound_speed": {"depth_m": [0, 1], "temperature_c": [1]}}, "sound_speed.depth_m"),
        ({"initial_state": {"std": [1, 1, 1]}}, "initial_state.std"),
    ],
)
def test_invalid_values_name_the_key(user: dict, key: str) -> None:
    with pytest.raises(ConfigError) as caught:
        config_from_mapping(user)
    assert caught.value.key == key


def test_bad_yaml_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("tat_s: [0.02\n")
    with pytest.raises(ConfigError, match=r"c\.yaml"):
        load_config(path)
