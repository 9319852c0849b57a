"""The configuration: declarations, documented defaults, YAML reading, errors naming file,
line and key, range checks."""

import dataclasses
import enum
import re
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml

from lbl_estimator.config import (
    DEFAULT_CONFIG_PATH,
    EstimatorConfig,
    Range,
    SmootherConfig,
    config_from_mapping,
    config_to_mapping,
    default_config_text,
    describe,
    from_mapping,
    load,
    load_config,
    render_yaml,
    setting,
    settle,
    sound_speed_model,
    to_mapping,
    with_overrides,
)
from lbl_estimator.errors import MAX_MESSAGE_CHARS, ConfigError, InputError, LblError
from lbl_estimator.offline_cli import main as estimate_main
from lbl_estimator.pipeline import estimate
from lbl_estimator.sound_speed import ConstantSoundSpeed, SoundSpeedProfile
from lbl_estimator.supervisor import SURFACE_SPEED_STD_MPS
from sim.section5 import simulate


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
        (b"tat_s: " + b"9" * 400 + b"\n", "line 1, key 'tat_s': .*integer of 1329 bits"),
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
    silent_fifo: Callable[[str], Path],
) -> None:
    fifo = silent_fifo("c.yaml")
    with pytest.raises(ConfigError, match="no data for"):
        load_config(fifo)


def test_a_wrong_value_is_quoted_shortened() -> None:
    with pytest.raises(ConfigError) as caught:
        config_from_mapping({"tat_s": list(range(100_000))})
    assert caught.value.key == "tat_s" and len(str(caught.value)) <= MAX_MESSAGE_CHARS


# --- the declarations are the one source --------------------------------------------------------


def test_the_packaged_file_and_print_config_are_the_declarations(
    capsys: pytest.CaptureFixture[str],
) -> None:
    text = DEFAULT_CONFIG_PATH.read_text(encoding="utf-8")
    assert text == default_config_text(), "regenerate default_config.yaml from the declarations"
    assert estimate_main(["--print-config"]) == 0
    assert capsys.readouterr().out == text
    assert load_config(DEFAULT_CONFIG_PATH) == EstimatorConfig()
    assert yaml.safe_load(text).keys() == config_to_mapping(EstimatorConfig()).keys()
    assert leaf_keys(yaml.safe_load(text)) == leaf_keys(config_to_mapping(EstimatorConfig()))


def test_the_smoother_method_says_what_the_batch_takes_on_a_glider_day() -> None:
    text = describe(SmootherConfig)["method"].description
    assert "surface GPS fixes the filter applied as updates" in text
    assert "each dive's start and end" in text
    assert f"each surfacing ({SURFACE_SPEED_STD_MPS} m/s)" in text  # the filter's, as the batch's


def test_every_number_has_a_unit_or_is_dimensionless_and_a_range() -> None:
    for section in (EstimatorConfig, *(type(v) for v in vars(EstimatorConfig()).values()
                                       if dataclasses.is_dataclass(v))):  # fmt: skip
        for key, declared in describe(section).items():
            assert declared.description.endswith("."), key
            if isinstance(getattr(section(), key), float | int) and not isinstance(
                getattr(section(), key), bool
            ):
                assert declared.within is not None, key


# --- YAML as people write it, errors naming file, line and key ----------------------------------


def test_numbers_are_read_as_people_write_them(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("noise:\n  heading_variance_rad2: 1e-05\n  turn_rate_psd: 2E-9\ncycle_s: 12\n")
    config = load_config(path)
    assert config.noise.heading_variance_rad2 == 1e-05
    assert config.noise.turn_rate_psd == 2e-9
    assert config.cycle_s == 12.0 and isinstance(config.cycle_s, float)


@pytest.mark.parametrize(
    ("text", "line", "key", "words"),
    [
        (
            "sound_speed:\n  constant_mps: 1e-300\n",
            2,
            "sound_speed.constant_mps",
            "[1300, 1800] m/s",
        ),
        ("sound_speed:\n  constant_mps: 1e308\n", 2, "sound_speed.constant_mps", "got 1e+308"),
        ("tat_s: 1" + "0" * 400 + "\n", 1, "tat_s", "integer of 1329 bits"),
        ("health:\n  nis_window: 99999999999999999999999\n", 2, "health.nis_window", "[1, 100000]"),
        ("gates:\n  lockout_s: .nan\n", 2, "gates.lockout_s", "must be finite"),
        ("gates:\n  lockout_s: '0.4'\n", 2, "gates.lockout_s", "must be a number, got '0.4'"),
        ("gates:\n  lokout_s: 0.4\n", 2, "gates.lokout_s", "did you mean 'lockout_s'"),
        ("gates: 3\n", 1, "gates", "must be a mapping"),
        ("tat_s: 0.02\nnoise: {}\ntat_s: 0.03\n", 3, "tat_s", "given twice"),
        (
            "noise:\n  process_noise_psd: [[0], 0, 0, 0, 0, 0]\n",
            2,
            "noise.process_noise_psd",
            "must be a list",
        ),
        (
            "sound_speed:\n  temperature_c:\n    - 10\n    - -9999\n  depth_m: [0, 1]\n"
            "  salinity_psu: [30, 30]\n",
            4,
            "sound_speed.temperature_c[1]",
            "[-2.5, 40] °C",
        ),
        (
            "sound_speed:\n  depth_m:\n    - 0\n    - 10\n    - 5\n  temperature_c: [9, 9, 9]\n"
            "  salinity_psu: [30, 30, 30]\n",
            5,
            "sound_speed.depth_m[2]",
            "increase strictly",
        ),
        ("noise:\n  rtt_variance_s2: 1.868e-6\n", 1, "noise.range_variance_m2", "exactly one"),
        ("motion_model: bicycle\n", 1, "motion_model", "report | turn_rate_state"),
        ("- tat_s\n", 1, "", "must be a mapping of keys"),
        ("tat_s: [0.02\n", 2, "", "invalid YAML"),
    ],
    ids=lambda value: str(value)[:24],
)
def test_errors_name_the_file_the_line_and_the_key(
    tmp_path: Path, text: str, line: int, key: str, words: str
) -> None:
    path = tmp_path / "c.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    err = caught.value
    assert (err.path, err.line, err.key) == (str(path), line, key)
    message = str(err)
    assert message.startswith(f"{path}, line {line}")
    assert words in message
    assert "\n" not in message and len(message) <= 200 + len(str(path))


def test_a_binary_or_missing_file_is_one_clear_error(tmp_path: Path) -> None:
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"tat_s: 0.02\n\xff\xfe\x00\x01")
    with pytest.raises(ConfigError, match=r"binary\.yaml, byte 12: not UTF-8 text"):
        load_config(binary)
    with pytest.raises(ConfigError, match=r"missing\.yaml: cannot open"):
        load_config(tmp_path / "missing.yaml")


def test_a_ctd_fill_value_names_the_ctd_file_line_and_column(tmp_path: Path) -> None:
    ctd = tmp_path / "cast.csv"
    ctd.write_text("depth_m,temperature_c,salinity_psu\n0,12,29\n10,-9.99e29,30\n20,9,30\n")
    (tmp_path / "c.yaml").write_text("sound_speed:\n  ctd_path: cast.csv\n")
    config = load_config(tmp_path / "c.yaml")
    with pytest.raises(InputError) as caught:
        sound_speed_model(config.sound_speed)
    assert (caught.value.path, caught.value.line, caught.value.column) == (
        str(ctd),
        3,
        "temperature_c",
    )
    assert "fill value" in str(caught.value)


def test_overrides_are_range_checked_and_name_the_option() -> None:
    with pytest.raises(ConfigError) as caught:
        with_overrides(load_config(), sound_speed_mps=1e-300)
    assert caught.value.key == "--sound-speed"
    with pytest.raises(ConfigError) as caught:
        with_overrides(load_config(), tat_s=-0.1)
    assert caught.value.key == "--tat"


def test_values_set_in_code_are_checked_too() -> None:
    config = load_config()
    with pytest.raises(ConfigError, match="'cycle_s'"):
        dataclasses.replace(config, cycle_s=0.0)
    with pytest.raises(ConfigError, match="'max_fix_disagreements'"):
        dataclasses.replace(config.health, max_fix_disagreements=2.5)
    health = dataclasses.replace(config.health, max_range_gap_s=60)
    assert health.max_range_gap_s == 60.0 and isinstance(health.max_range_gap_s, float)


# --- the declaration helper on its own (as the node configurations would use it) ----------------


class _Dialect(enum.Enum):
    NATIVE = "native"
    DS7000 = "ds7000"


@dataclasses.dataclass(frozen=True)
class _NodeLike:
    node_id: int = setting(1, "Surface node identifier.", within=Range(1, 255))
    holdover_s: float | None = setting(30.0, "Holdover.", unit="s", within=Range(0.0, 600.0))
    dialect: _Dialect = setting(_Dialect.NATIVE, "Reply format.")
    url: str = setting("/dev/ttyUSB0", "Port.")
    configure: bool = setting(True, "Configure at start.")
    topics: tuple[str, ...] = setting(("/lbl/ranges",), "Topics.")

    def __post_init__(self) -> None:
        settle(self)


def test_the_declaration_helper_serves_any_frozen_dataclass(tmp_path: Path) -> None:
    node = from_mapping(_NodeLike, {"node_id": 7, "dialect": "ds7000", "topics": ["/a", "/b"]})
    assert (node.node_id, node.dialect, node.topics) == (7, _Dialect.DS7000, ("/a", "/b"))
    assert to_mapping(node)["dialect"] == "ds7000"
    assert describe(_NodeLike)["holdover_s"].unit == "s"
    path = tmp_path / "node.yaml"
    path.write_text(render_yaml(node, "A node."), encoding="utf-8")
    assert load(_NodeLike, path) == node
    for bad, key in (({"node_id": True}, "node_id"), ({"configure": 1}, "configure"),
                     ({"node_id": 300}, "node_id"), ({"topics": [1]}, "topics[0]")):  # fmt: skip
        with pytest.raises(ConfigError) as caught:
            from_mapping(_NodeLike, bad)
        assert caught.value.key == key
    with pytest.raises(ConfigError, match="'holdover_s'"):
        _NodeLike(holdover_s=1e9)


# --- every declared key reaches the code that uses it -------------------------------------------


def _reading_tracked(instance: object, prefix: str, reads: set[str]) -> object:
    """A copy of a configuration whose sections record the dotted keys read from them, except
    by the configuration's own checks and dump (settle, to_mapping)."""
    cls = type(instance)
    names = {f.name for f in dataclasses.fields(cls)}
    machinery = {settle.__code__, to_mapping.__code__}

    def __getattribute__(self: object, name: str) -> object:  # noqa: N807
        if name in names:
            frame = sys._getframe(1)
            while frame is not None and frame.f_code not in machinery:
                frame = frame.f_back
            if frame is None:
                reads.add(f"{prefix}{name}")
        return object.__getattribute__(self, name)

    tracked = type(f"Reading{cls.__name__}", (cls,), {"__getattribute__": __getattribute__})
    values = {}
    for name in names:
        value = getattr(instance, name)
        if dataclasses.is_dataclass(value):
            value = _reading_tracked(value, f"{prefix}{name}.", reads)
        values[name] = value
    return tracked(**values)


@pytest.mark.slow
def test_every_declared_key_reaches_the_code_that_uses_it() -> None:
    """Each key is read by the preprocessor, the supervisor, the filter or the pipeline
    themselves (no second mapping in between that could drop one): four runs of lbl
    estimate's pipeline that take every branch of the configuration (constant sound speed and
    a TEOS-10 cast, range and RTT variance, both motion models, the report's in-plane range
    and the slant range with the kinematic start, the range-bias and depth states, both
    smoothers)."""
    run = simulate(seed=2)
    cast = {"depth_m": [0, 50, 100], "temperature_c": [12, 10, 9], "salinity_psu": [29, 30, 30]}
    users = (
        None,
        {
            "motion_model": "turn_rate_state",
            "noise": {"estimate": True},
            "smoother": {"method": "batch"},
        },
        {
            "sound_speed": {**cast, "equation": "teos10"},
            "noise": {"rtt_variance_s2": 1.868e-6, "range_variance_m2": None},
            "initial_state": {"start": "kinematic_fit"},
        },
        {"range_model": "slant", "range_bias": "per_beacon", "vehicle": {"depth": "state"}},
    )
    reads: set[str] = set()
    for user in users:
        config = _reading_tracked(config_from_mapping(user), "", reads)
        estimate(run.pings, run.attitude, config)
    declared = set(leaf_keys(to_mapping(EstimatorConfig())))
    assert declared - reads == set(), "declared keys no code reads"
