"""Configuration of the offline estimator: typed records, YAML loading and validation.

The packaged ``default_config.yaml`` documents every key with its unit and default; a user
file is merged over it (only the keys it changes), unknown keys and bad values raise
:class:`~lbl_estimator.errors.ConfigError` naming the dotted key.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from lbl_estimator.errors import ConfigError
from lbl_estimator.readers.yaml_input import load_yaml
from lbl_estimator.sound_speed import (
    ConstantSoundSpeed,
    SoundSpeedEquation,
    SoundSpeedModel,
    SoundSpeedProfile,
)

__all__ = [
    "DEFAULT_CONFIG_PATH",
    "MOTION_MODELS",
    "EstimatorConfig",
    "GateConfig",
    "HealthConfig",
    "InitialStateConfig",
    "NoiseConfig",
    "SoundSpeedConfig",
    "config_from_mapping",
    "config_to_mapping",
    "default_config_text",
    "load_config",
    "nominal_sound_speed_mps",
    "sound_speed_model",
    "with_overrides",
]

#: The packaged default configuration, with a comment on every key.
DEFAULT_CONFIG_PATH = Path(__file__).with_name("default_config.yaml")

#: Accepted values of ``motion_model`` (the names of ``ekf.MotionModel``, lower case).
MOTION_MODELS = ("report", "turn_rate_state")


@dataclass(frozen=True)
class SoundSpeedConfig:
    """Sound speed: a constant, or a profile from a CTD file or an inline cast (m/s, m, °C, psu)."""

    constant_mps: float
    ctd_path: str | None
    depth_m: tuple[float, ...]
    temperature_c: tuple[float, ...]
    salinity_psu: tuple[float, ...]
    equation: SoundSpeedEquation
    latitude_deg: float
    longitude_deg: float

    @property
    def has_profile(self) -> bool:
        """True when a CTD file or an inline cast is given."""
        return self.ctd_path is not None or bool(self.depth_m)


@dataclass(frozen=True)
class NoiseConfig:
    """Measurement and process noise (s², m², rad², W per second)."""

    rtt_variance_s2: float | None
    range_variance_m2: float | None
    heading_variance_rad2: float
    process_noise_psd: tuple[float, ...]
    turn_rate_psd: float


@dataclass(frozen=True)
class GateConfig:
    """Rejection gates: lockout / window (s), difference filter (m/s, m, count), EKF gate,
    node position jumps (m/s, m), compass spikes (degrees, None: off), turn rate (°/s)."""

    lockout_s: float
    window_s: float
    difference_max_speed_mps: float
    difference_slack_m: float
    difference_reanchor_after: int
    innovation_gate_probability: float
    beacon_max_drift_mps: float
    beacon_jump_slack_m: float
    heading_spike_deg: float | None
    max_turn_rate_dps: float


@dataclass(frozen=True)
class HealthConfig:
    """Filter divergence bounds: position variance (m²), rejection run (count), NIS window
    (count) and the limit of its mean (dimensionless); the range gap after which the filter
    starts again from a static fix (s, None: never)."""

    max_position_variance_m2: float
    max_consecutive_rejections: int
    nis_window: int
    nis_mean_limit: float
    max_range_gap_s: float | None
    max_fix_disagreements: int | None
    fix_gate_probability: float


@dataclass(frozen=True)
class InitialStateConfig:
    """Initial speed and current (m/s) and standard deviations of (N, E, ψ, Va, Vx, Vy, ω)."""

    speed_mps: float
    current_north_mps: float
    current_east_mps: float
    std: tuple[float, ...]


@dataclass(frozen=True)
class EstimatorConfig:
    """Everything ``lbl estimate`` needs; see ``default_config.yaml`` for units and defaults."""

    tat_s: float
    sound_speed: SoundSpeedConfig
    noise: NoiseConfig
    gates: GateConfig
    motion_model: str
    initial_state: InitialStateConfig
    cycle_s: float
    attitude_max_gap_s: float
    health: HealthConfig


def default_config_text() -> str:
    """The packaged, commented default configuration (YAML)."""
    return DEFAULT_CONFIG_PATH.read_text(encoding="utf-8")


def _merge(defaults: Mapping[str, Any], user: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    """Overlay ``user`` on ``defaults``; a key not in ``defaults`` is an error."""
    merged = dict(defaults)
    for key, value in user.items():
        dotted = f"{prefix}{key}"
        if key not in defaults:
            raise ConfigError(dotted, f"unknown key; known: {', '.join(sorted(defaults))}")
        if isinstance(defaults[key], dict):
            if not isinstance(value, Mapping):
                raise ConfigError(dotted, f"must be a mapping, got {value!r}")
            merged[key] = _merge(defaults[key], value, f"{dotted}.")
        else:
            merged[key] = value
    return merged


def _float(key: str, value: Any, *, positive: bool = False, non_negative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(key, f"must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ConfigError(key, f"must be finite, got {value!r}")
    if positive and number <= 0.0:
        raise ConfigError(key, f"must be positive, got {value!r}")
    if non_negative and number < 0.0:
        raise ConfigError(key, f"must be >= 0, got {value!r}")
    return number


def _optional_float(key: str, value: Any, *, positive: bool = False) -> float | None:
    return None if value is None else _float(key, value, positive=positive)


def _floats(key: str, value: Any, *, non_negative: bool = False) -> tuple[float, ...]:
    if not isinstance(value, list | tuple):
        raise ConfigError(key, f"must be a list of numbers, got {value!r}")
    return tuple(
        _float(f"{key}[{index}]", item, non_negative=non_negative)
        for index, item in enumerate(value)
    )


def _sound_speed(data: Mapping[str, Any], base_dir: Path | None) -> SoundSpeedConfig:
    try:
        equation = SoundSpeedEquation(data["equation"])
    except ValueError as err:
        names = ", ".join(member.value for member in SoundSpeedEquation)
        raise ConfigError("sound_speed.equation", f"must be one of {names}") from err
    ctd_path = data["ctd_path"]
    if ctd_path is not None:
        if not isinstance(ctd_path, str):
            raise ConfigError("sound_speed.ctd_path", f"must be a path or null, got {ctd_path!r}")
        if base_dir is not None and not Path(ctd_path).is_absolute():
            ctd_path = str(base_dir / ctd_path)
    cast = {
        name: _floats(f"sound_speed.{name}", data[name])
        for name in ("depth_m", "temperature_c", "salinity_psu")
    }
    if len({len(values) for values in cast.values()}) != 1:
        sizes = {name: len(values) for name, values in cast.items()}
        raise ConfigError("sound_speed.depth_m", f"inline cast lists differ in length: {sizes}")
    if ctd_path is not None and cast["depth_m"]:
        raise ConfigError("sound_speed.ctd_path", "give a CTD file or an inline cast, not both")
    return SoundSpeedConfig(
        constant_mps=_float("sound_speed.constant_mps", data["constant_mps"], positive=True),
        ctd_path=ctd_path,
        equation=equation,
        latitude_deg=_float("sound_speed.latitude_deg", data["latitude_deg"]),
        longitude_deg=_float("sound_speed.longitude_deg", data["longitude_deg"]),
        **cast,
    )


def _noise(data: Mapping[str, Any]) -> NoiseConfig:
    rtt = _optional_float("noise.rtt_variance_s2", data["rtt_variance_s2"], positive=True)
    rng = _optional_float("noise.range_variance_m2", data["range_variance_m2"], positive=True)
    if (rtt is None) == (rng is None):
        raise ConfigError(
            "noise.range_variance_m2", "give exactly one of rtt_variance_s2 and range_variance_m2"
        )
    psd = _floats("noise.process_noise_psd", data["process_noise_psd"], non_negative=True)
    if len(psd) != 6:
        raise ConfigError("noise.process_noise_psd", f"needs 6 values, got {len(psd)}")
    return NoiseConfig(
        rtt_variance_s2=rtt,
        range_variance_m2=rng,
        heading_variance_rad2=_float(
            "noise.heading_variance_rad2", data["heading_variance_rad2"], positive=True
        ),
        process_noise_psd=psd,
        turn_rate_psd=_float("noise.turn_rate_psd", data["turn_rate_psd"], non_negative=True),
    )


def _probability(key: str, value: Any) -> float:
    probability = _float(key, value, positive=True)
    if probability > 1.0:
        raise ConfigError(key, f"must be <= 1, got {probability}")
    return probability


def _count(key: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(key, f"must be an integer >= 1: {value}")
    return value


def _gates(data: Mapping[str, Any]) -> GateConfig:
    lockout = _float("gates.lockout_s", data["lockout_s"], non_negative=True)
    window = _float("gates.window_s", data["window_s"], positive=True)
    if window <= lockout:
        raise ConfigError("gates.window_s", f"must exceed lockout_s ({lockout} s)")
    reanchor = _count("gates.difference_reanchor_after", data["difference_reanchor_after"])
    spike = _optional_float("gates.heading_spike_deg", data["heading_spike_deg"], positive=True)
    if spike is not None and spike > 180.0:
        raise ConfigError("gates.heading_spike_deg", f"must be <= 180 or null, got {spike}")
    probability = _probability(
        "gates.innovation_gate_probability", data["innovation_gate_probability"]
    )
    return GateConfig(
        lockout_s=lockout,
        window_s=window,
        difference_max_speed_mps=_float(
            "gates.difference_max_speed_mps", data["difference_max_speed_mps"], positive=True
        ),
        difference_slack_m=_float(
            "gates.difference_slack_m", data["difference_slack_m"], non_negative=True
        ),
        difference_reanchor_after=reanchor,
        innovation_gate_probability=probability,
        beacon_max_drift_mps=_float(
            "gates.beacon_max_drift_mps", data["beacon_max_drift_mps"], non_negative=True
        ),
        beacon_jump_slack_m=_float(
            "gates.beacon_jump_slack_m", data["beacon_jump_slack_m"], non_negative=True
        ),
        heading_spike_deg=spike,
        max_turn_rate_dps=_float(
            "gates.max_turn_rate_dps", data["max_turn_rate_dps"], positive=True
        ),
    )


def _health(data: Mapping[str, Any]) -> HealthConfig:
    return HealthConfig(
        max_position_variance_m2=_float(
            "health.max_position_variance_m2", data["max_position_variance_m2"], positive=True
        ),
        max_consecutive_rejections=_count(
            "health.max_consecutive_rejections", data["max_consecutive_rejections"]
        ),
        nis_window=_count("health.nis_window", data["nis_window"]),
        nis_mean_limit=_float("health.nis_mean_limit", data["nis_mean_limit"], positive=True),
        max_range_gap_s=_optional_float(
            "health.max_range_gap_s", data["max_range_gap_s"], positive=True
        ),
        max_fix_disagreements=None
        if data["max_fix_disagreements"] is None
        else _count("health.max_fix_disagreements", data["max_fix_disagreements"]),
        fix_gate_probability=_probability(
            "health.fix_gate_probability", data["fix_gate_probability"]
        ),
    )


def _initial_state(data: Mapping[str, Any]) -> InitialStateConfig:
    std = _floats("initial_state.std", data["std"])
    if len(std) != 7 or any(value <= 0.0 for value in std):
        raise ConfigError("initial_state.std", "needs 7 positive values (N, E, ψ, Va, Vx, Vy, ω)")
    return InitialStateConfig(
        speed_mps=_float("initial_state.speed_mps", data["speed_mps"], non_negative=True),
        current_north_mps=_float("initial_state.current_north_mps", data["current_north_mps"]),
        current_east_mps=_float("initial_state.current_east_mps", data["current_east_mps"]),
        std=std,
    )


def config_from_mapping(
    user: Mapping[str, Any] | None = None, base_dir: Path | None = None
) -> EstimatorConfig:
    """Build a validated configuration from the defaults overlaid with ``user``.

    Args:
        user: Nested mapping with the keys of ``default_config.yaml`` (any subset).
        base_dir: Folder that a relative ``sound_speed.ctd_path`` is relative to.

    Raises:
        ConfigError: Unknown key or invalid value (names the dotted key).
    """
    data = _merge(yaml.safe_load(default_config_text()), user or {}, "")
    motion_model = data["motion_model"]
    if motion_model not in MOTION_MODELS:
        raise ConfigError("motion_model", f"must be one of {', '.join(MOTION_MODELS)}")
    return EstimatorConfig(
        tat_s=_float("tat_s", data["tat_s"], non_negative=True),
        sound_speed=_sound_speed(data["sound_speed"], base_dir),
        noise=_noise(data["noise"]),
        gates=_gates(data["gates"]),
        motion_model=motion_model,
        initial_state=_initial_state(data["initial_state"]),
        cycle_s=_float("cycle_s", data["cycle_s"], positive=True),
        attitude_max_gap_s=_float("attitude_max_gap_s", data["attitude_max_gap_s"], positive=True),
        health=_health(data["health"]),
    )


def load_config(path: str | Path | None = None) -> EstimatorConfig:
    """Load a YAML configuration file (None: the defaults).

    Raises:
        ConfigError: Unreadable file, invalid YAML, unknown key or invalid value.
    """
    if path is None:
        return config_from_mapping()
    path = Path(path)
    try:
        user = load_yaml(path)
    except OSError as err:
        raise ConfigError(str(path), f"cannot read: {err.strerror}") from err
    except yaml.YAMLError as err:
        raise ConfigError(str(path), f"invalid YAML: {err}".replace("\n", " ")) from err
    if user is not None and not isinstance(user, Mapping):
        raise ConfigError(str(path), "the file must hold a mapping of keys")
    return config_from_mapping(user, base_dir=path.parent)


def with_overrides(
    config: EstimatorConfig, *, tat_s: float | None = None, sound_speed_mps: float | None = None
) -> EstimatorConfig:
    """Apply the command-line overrides: a TAT (s) and a constant sound speed (m/s).

    A sound-speed override replaces any profile.
    """
    if tat_s is not None:
        config = dataclasses.replace(config, tat_s=_float("--tat", tat_s, non_negative=True))
    if sound_speed_mps is not None:
        speed = _float("--sound-speed", sound_speed_mps, positive=True)
        sound_speed = dataclasses.replace(
            config.sound_speed,
            constant_mps=speed,
            ctd_path=None,
            depth_m=(),
            temperature_c=(),
            salinity_psu=(),
        )
        config = dataclasses.replace(config, sound_speed=sound_speed)
    return config


def config_to_mapping(config: EstimatorConfig) -> dict[str, Any]:
    """The configuration as plain YAML/JSON data (the same keys as the YAML file)."""

    def plain(value: Any) -> Any:
        if isinstance(value, SoundSpeedEquation):
            return value.value
        if isinstance(value, tuple):
            return [plain(item) for item in value]
        if isinstance(value, dict):
            return {key: plain(item) for key, item in value.items()}
        return value

    return plain(dataclasses.asdict(config))  # type: ignore[no-any-return]


def sound_speed_model(config: SoundSpeedConfig) -> SoundSpeedModel:
    """The sound-speed model a configuration describes (constant, or profile from a cast).

    Raises:
        InputError: Malformed CTD file. ConfigError: invalid cast.
    """
    if config.ctd_path is not None:
        return SoundSpeedProfile.from_csv(
            config.ctd_path,
            config.equation,
            latitude_deg=config.latitude_deg,
            longitude_deg=config.longitude_deg,
        )
    if config.depth_m:
        return SoundSpeedProfile.from_ctd(
            config.depth_m,
            config.temperature_c,
            config.salinity_psu,
            config.equation,
            latitude_deg=config.latitude_deg,
            longitude_deg=config.longitude_deg,
        )
    return ConstantSoundSpeed(config.constant_mps)


def nominal_sound_speed_mps(model: SoundSpeedModel) -> float:
    """One representative speed, m/s: the constant, or a profile's harmonic mean over its table."""
    if isinstance(model, SoundSpeedProfile):
        return model.effective_speed_mps(float(model.depths_m[0]), float(model.depths_m[-1]))
    return model.effective_speed_mps(0.0, 0.0)
