"""The configuration: documented defaults, YAML merging, validation naming the key."""

import os
import re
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
from lbl_estimator.errors import MAX_MESSAGE_CHARS, ConfigError, LblError, ReadError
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
    with pytest.raises(LblError, match=r"c\.yaml"):
        load_config(path)


def _alias_bomb(levels: int) -> str:
    lines = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    lines += [f"a{k}: &a{k} [{', '.join([f'*a{k - 1}'] * 9)}]" for k in range(1, levels)]
    return "\n".join(lines) + f"\ntat_s: *a{levels - 1}\n"


@pytest.mark.parametrize(
    ("content", "found"),
    [
        (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", "byte 0: not UTF-8"),  # UnicodeDecodeError
        (b"tat_s: " + b"9" * 400 + b"\n", "line 1: integer of 400 characters"),  # OverflowError
        (b"tat_s: " + b"[" * 5000 + b"]" * 5000 + b"\n", "line 1: .*nest"),  # RecursionError
        (
            _alias_bomb(4).encode(),
            r"line 2: alias \*a0 refused",
        ),  # a 40 kB message (9 levels: 312 M)
    ],
    ids=["binary", "huge-integer", "deep-nesting", "alias-bomb"],
)
def test_hostile_yaml_is_one_short_error_naming_file_and_line(
    tmp_path: Path, content: bytes, found: str
) -> None:
    path = tmp_path / "c.yaml"
    path.write_bytes(content)
    with pytest.raises(LblError) as caught:
        load_config(path)
    message = str(caught.value)
    assert message.startswith(f"{path}, ") and re.search(found, message)
    assert len(message) <= MAX_MESSAGE_CHARS


@pytest.mark.timeout(30)
def test_a_fifo_without_a_writer_as_config_is_an_error_not_a_hang(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("lbl_estimator.readers.text_input.DEFAULT_TIMEOUT_S", 0.2)
    fifo = tmp_path / "c.yaml"
    os.mkfifo(fifo)
    with pytest.raises(ReadError, match="no data for"):
        load_config(fifo)


def test_exponent_without_a_dot_is_a_number(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("noise:\n  heading_variance_rad2: 1e-05\n")  # YAML 1.1: the string '1e-05'
    assert load_config(path).noise.heading_variance_rad2 == 1e-05


def test_a_wrong_value_is_quoted_shortened() -> None:
    with pytest.raises(ConfigError) as caught:
        config_from_mapping({"tat_s": list(range(100_000))})
    assert caught.value.key == "tat_s" and len(str(caught.value)) <= MAX_MESSAGE_CHARS
