"""The one configuration system: settings declared once, read from YAML into frozen dataclasses.

Room: the estimation core (no ROS). A *setting* is a field of a frozen dataclass declared with
:func:`setting` (default, description, unit, allowed range); a dataclass of settings is a
*section*, and calls :func:`settle` in its ``__post_init__``, which checks every value's type,
finiteness and range on every construction (from a file or in code) and normalises it (an
integer where a float is declared becomes a float, a list a tuple, a name its Enum member). A
section may hold sections (:func:`section`). From the same declarations come:

- :func:`from_mapping`: a section from nested plain data (unknown keys refused);
- :func:`load`: a section from a YAML file; every error names the file, the line and the
  dotted key, in one line. Numbers are read as people write them (``1e-05`` is a float, not
  the string YAML 1.1's rule makes of it). The file is read and parsed by :func:`read_yaml`
  only;
- :func:`to_mapping`: the plain data back (``summary.json``, ROS parameters);
- :func:`render_yaml`: the commented file of every key with its default, unit and range.

Below the helper, the estimator's configuration :class:`EstimatorConfig` (the packaged
``default_config.yaml`` and ``lbl estimate --print-config`` are its :func:`render_yaml`). The
preprocessor, the filter and the supervisor read it directly: no second mapping.
"""

from __future__ import annotations

import dataclasses
import difflib
import enum
import math
import numbers
import re
import textwrap
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple, TypeVar

import yaml

from lbl_estimator import constants
from lbl_estimator.errors import ConfigError, ReadError
from lbl_estimator.readers.yaml_input import compose_yaml, construct, load_yaml_text
from lbl_estimator.sound_speed import (
    CTD_LIMITS,
    PLAUSIBLE_SPEED_MPS,
    ConstantSoundSpeed,
    SoundSpeedEquation,
    SoundSpeedModel,
    SoundSpeedProfile,
)
from lbl_estimator.types import MotionModel, VehicleRole

__all__ = [
    "DEFAULT_CONFIG_PATH",
    "MOTION_MODELS",
    "DepthSource",
    "EstimatorConfig",
    "GateConfig",
    "HealthConfig",
    "InitialStateConfig",
    "NoiseConfig",
    "PositionFixConfig",
    "Range",
    "RangeBias",
    "RangeModel",
    "Setting",
    "SmootherConfig",
    "SmootherMethod",
    "SoundSpeedConfig",
    "StartMethod",
    "VehicleConfig",
    "config_from_mapping",
    "config_to_mapping",
    "default_config_text",
    "describe",
    "from_mapping",
    "load",
    "load_config",
    "nominal_sound_speed_mps",
    "read_yaml",
    "render_yaml",
    "section",
    "setting",
    "settle",
    "sound_speed_model",
    "to_mapping",
    "with_overrides",
    "with_settings",
]

T = TypeVar("T")

# --- the declaration helper ---------------------------------------------------------------------


@dataclass(frozen=True)
class Range:
    """Interval a number must lie in; both ends included unless ``open_low`` / ``open_high``."""

    low: float
    high: float
    open_low: bool = False
    open_high: bool = False

    def contains(self, value: float) -> bool:
        """Whether ``value`` lies in the interval."""
        above = value > self.low if self.open_low else value >= self.low
        below = value < self.high if self.open_high else value <= self.high
        return above and below

    def __str__(self) -> str:
        return (
            f"{'(' if self.open_low else '['}{self.low:g}, "
            f"{self.high:g}{')' if self.open_high else ']'}"
        )


@dataclass(frozen=True)
class Setting:
    """What a declared key carries besides its default (``field.metadata``).

    Attributes:
        description: What the key does and where its default comes from (one paragraph).
        unit: Unit of the value (of each element of a list); "" for counts, probabilities,
            names and switches.
        within: Allowed interval of a number (of each element of a list of numbers).
        length: Required number of elements of a list; None: any.
    """

    description: str
    unit: str = ""
    within: Range | None = None
    length: int | None = None


_SETTING = "lbl_setting"
_SECTION = "lbl_section"


def setting(
    default: Any,
    description: str,
    *,
    unit: str = "",
    within: Range | None = None,
    length: int | None = None,
) -> Any:
    """Declare one key of a section: a dataclass field carrying its :class:`Setting`.

    The field's annotation is its type: ``bool``, ``int``, ``float``, ``str``, an Enum, a
    ``tuple[float, ...]`` / ``tuple[str, ...]``, any of them ``| None``. Every number needs
    ``within``.
    """
    return field(default=default, metadata={_SETTING: Setting(description, unit, within, length)})


def section(kind: type, description: str) -> Any:
    """Declare a nested section (a dataclass of settings) with its default instance."""
    return field(default_factory=kind, metadata={_SECTION: description})


class _Declared(NamedTuple):
    name: str
    kind: Any  # the resolved annotation
    setting: Setting | None  # None for a section
    description: str


_DECLARED: dict[type, tuple[_Declared, ...]] = {}


def _declarations(cls: type) -> tuple[_Declared, ...]:
    """The declared fields of a section class, in order (computed once per class)."""
    declared = _DECLARED.get(cls)
    if declared is None:
        hints = typing.get_type_hints(cls)
        items = []
        for f in dataclasses.fields(cls):
            if _SECTION in f.metadata:
                items.append(_Declared(f.name, hints[f.name], None, f.metadata[_SECTION]))
            elif _SETTING in f.metadata:
                meta: Setting = f.metadata[_SETTING]
                items.append(_Declared(f.name, hints[f.name], meta, meta.description))
            else:
                raise TypeError(f"{cls.__name__}.{f.name} is not declared with setting()")
        declared = _DECLARED[cls] = tuple(items)
    return declared


def describe(cls: type) -> dict[str, Setting]:
    """Key -> its declaration, of the settings (not the sections) of a section class."""
    return {d.name: d.setting for d in _declarations(cls) if d.setting is not None}


def settle(instance: Any) -> None:
    """Check and normalise every declared field of a frozen dataclass (its ``__post_init__``).

    Raises:
        ConfigError: A value of the wrong type, not finite, out of its range, or a list of the
            wrong length; the key is the field name (``[i]`` appended for a list element).
    """
    for declared in _declarations(type(instance)):
        value = getattr(instance, declared.name)
        if declared.setting is None:
            if not isinstance(value, declared.kind):
                reason = f"must be a mapping of keys, got {_excerpt(value)}"
                raise ConfigError(declared.name, reason)
            continue
        settled = _coerce(declared.name, value, declared.kind, declared.setting)
        object.__setattr__(instance, declared.name, settled)


def _optional(kind: Any) -> tuple[Any, bool]:
    """(the type without None, whether None is allowed)."""
    if isinstance(kind, types.UnionType) or typing.get_origin(kind) is typing.Union:
        others = [arg for arg in typing.get_args(kind) if arg is not type(None)]
        return others[0], len(others) < len(typing.get_args(kind))
    return kind, False


def _coerce(key: str, value: Any, kind: Any, meta: Setting) -> Any:
    base, nullable = _optional(kind)
    if value is None:
        if nullable:
            return None
        raise ConfigError(key, "must be given (null is not allowed here)")
    if typing.get_origin(base) is tuple:
        return _elements(key, value, typing.get_args(base)[0], meta)
    if isinstance(base, type) and issubclass(base, enum.Enum):
        return _member(key, value, base)
    if base not in _SCALARS:
        raise TypeError(f"{key}: unsupported declared type {kind!r}")
    return _SCALARS[base](key, value, meta)


def _boolean(key: str, value: Any, meta: Setting) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(key, f"must be true or false, got {_excerpt(value)}")
    return value


def _text(key: str, value: Any, meta: Setting) -> str:
    if not isinstance(value, str):
        raise ConfigError(key, f"must be text, got {_excerpt(value)}")
    return value


def _integer(key: str, value: Any, meta: Setting) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ConfigError(key, f"must be an integer, got {_excerpt(value)}")
    number = int(value)
    _check_range(key, number, meta)
    return number


def _number(key: str, value: Any, meta: Setting) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(key, f"must be a number, got {_excerpt(value)}")
    try:
        number = float(value)
    except OverflowError:  # an integer beyond the float range
        bits = int(value).bit_length() if isinstance(value, numbers.Integral) else "many"
        reason = f"must be in {_interval(meta)}, got an integer of {bits} bits"
        raise ConfigError(key, reason) from None
    if not math.isfinite(number):
        raise ConfigError(key, f"must be finite, got {number}")
    _check_range(key, number, meta)
    return number


_SCALARS: dict[Any, Any] = {bool: _boolean, int: _integer, float: _number, str: _text}


def _check_range(key: str, number: float, meta: Setting) -> None:
    if meta.within is None:
        raise TypeError(f"{key}: a number declared without its range")
    if not meta.within.contains(number):
        bits = number.bit_length() if isinstance(number, int) else 0
        shown = f"an integer of {bits} bits" if bits > 53 else f"{number:g}"  # beyond a float
        raise ConfigError(key, f"must be in {_interval(meta)}, got {shown}")


def _interval(meta: Setting) -> str:
    return f"{meta.within} {meta.unit}".rstrip()


def _member(key: str, value: Any, kind: type[enum.Enum]) -> enum.Enum:
    if isinstance(value, kind):
        return value
    names = " | ".join(str(member.value) for member in kind)
    if isinstance(value, str):
        try:
            return kind(value)
        except ValueError:
            pass
    raise ConfigError(key, f"must be one of {names}, got {_excerpt(value)}")


def _elements(key: str, value: Any, element: Any, meta: Setting) -> tuple[Any, ...]:
    if not isinstance(value, list | tuple):
        raise ConfigError(key, f"must be a list, got {_excerpt(value)}")
    if meta.length is not None and len(value) != meta.length:
        raise ConfigError(key, f"needs {meta.length} values, got {len(value)}")
    return tuple(_coerce(f"{key}[{i}]", item, element, meta) for i, item in enumerate(value))


def _excerpt(value: Any, limit: int = 40) -> str:
    """A value as errors show it: its repr, cut to ``limit`` characters."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[: limit - 1]}…"


def from_mapping(cls: type[T], data: Any, prefix: str = "") -> T:
    """Build the section ``cls`` from nested plain data giving some of its keys (others default).

    Args:
        cls: A section class.
        data: Mapping of key -> value or nested mapping; None: all defaults.
        prefix: Dotted path of ``cls`` in its parent (for error keys), e.g. ``"health."``.

    Raises:
        ConfigError: Unknown key, wrong type, value out of range; names the dotted key.
    """
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(prefix.rstrip("."), f"must be a mapping of keys, got {_excerpt(data)}")
    declared = {d.name: d for d in _declarations(cls)}
    values = {}
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if key not in declared:
            raise ConfigError(dotted, _unknown(str(key), declared))
        if declared[key].setting is None:
            values[key] = from_mapping(declared[key].kind, value, f"{dotted}.")
        else:
            values[key] = value
    try:
        return cls(**values)
    except ConfigError as err:
        raise ConfigError(f"{prefix}{err.key}", err.reason) from None


def with_settings(instance: T, changes: Mapping[str, Any] | None) -> T:
    """``instance`` (a section) with the keys of ``changes`` (nested mappings for nested
    sections) replaced and the others kept; checked as :func:`from_mapping` checks."""

    def merged(base: dict[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
        result = dict(base)
        for key, value in update.items():
            nested = isinstance(value, Mapping) and isinstance(result.get(key), dict)
            result[key] = merged(result[key], value) if nested else value
        return result

    return from_mapping(type(instance), merged(to_mapping(instance), changes or {}))


def _unknown(key: str, declared: Mapping[str, Any]) -> str:
    close = difflib.get_close_matches(key, declared, n=1)
    if close:
        return f"unknown key (did you mean {close[0]!r}?)"
    return textwrap.shorten(f"unknown key; known here: {', '.join(declared)}", 120)


def to_mapping(instance: Any) -> dict[str, Any]:
    """A section as plain data (Enums as their values, tuples as lists), sections nested."""

    def plain(value: Any) -> Any:
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            return to_mapping(value)
        if isinstance(value, enum.Enum):
            return value.value
        if isinstance(value, tuple):
            return [plain(item) for item in value]
        return value

    return {d.name: plain(getattr(instance, d.name)) for d in _declarations(type(instance))}


# --- YAML: read, locate, render -----------------------------------------------------------------


def read_yaml(path: Path) -> yaml.Node | None:
    """Read and parse one YAML file into its node tree (None: empty), through the bounded
    reader (size, wait, nesting, aliases refused; ``1e-05`` a float). The only place a
    configuration file is read.

    Raises:
        ConfigError: Unreadable, too large, not UTF-8, invalid or refused YAML (with its line).
    """
    try:
        return compose_yaml(path)
    except ReadError as err:
        raise ConfigError.unreadable(err) from err


@dataclass(frozen=True)
class _Unread:
    """A YAML value of a shape no declaration takes there (never constructed)."""

    shape: str

    def __repr__(self) -> str:
        return self.shape


def _node_data(node: yaml.Node, cls: type, prefix: str, lines: dict[str, int], source: str) -> Any:
    """The plain data of a section's node as far as declared (sections, scalars, flat lists),
    and the 1-based line of every dotted key in ``lines``."""
    if not isinstance(node, yaml.MappingNode):
        return _leaf(node, prefix.rstrip("."), lines, source)
    declared = {d.name: d for d in _declarations(cls)}
    data: dict[str, Any] = {}
    for key_node, value_node in node.value:
        key = str(key_node.value) if isinstance(key_node, yaml.ScalarNode) else "(a key)"
        dotted = f"{prefix}{key}"
        lines[dotted] = key_node.start_mark.line + 1
        if key in data:
            raise ConfigError(dotted, "given twice", line=lines[dotted])
        d = declared.get(key)
        if d is not None and d.setting is None:
            data[key] = _node_data(value_node, d.kind, f"{dotted}.", lines, source)
        elif d is not None:
            data[key] = _leaf(value_node, dotted, lines, source)
        else:
            data[key] = _Unread("an unknown key's value")
    return data


def _leaf(node: yaml.Node, key: str, lines: dict[str, int], source: str) -> Any:
    try:
        if isinstance(node, yaml.ScalarNode):
            return construct(node, source)
        if isinstance(node, yaml.SequenceNode):
            if all(isinstance(item, yaml.ScalarNode) for item in node.value):
                for index, item in enumerate(node.value):
                    lines[f"{key}[{index}]"] = item.start_mark.line + 1
                return [construct(item, source) for item in node.value]
            return _Unread("a list of lists or mappings")
    except ReadError as err:  # a value its tag cannot build (an integer too long, a bad date)
        raise ConfigError(key, err.reason, line=err.line) from None
    return _Unread("a mapping")


def _line_of(key: str, lines: Mapping[str, int]) -> int | None:
    """Line of a dotted key, or of the nearest enclosing key the file gives."""
    while key:
        if key in lines:
            return lines[key]
        key = re.sub(r"(\[\d+\]|\.?[^.\[]*)$", "", key)
    return None


def load(cls: type[T], path: str | Path) -> T:
    """Read the section ``cls`` from a YAML file of some of its keys (the others default).

    Raises:
        ConfigError: Unreadable or invalid file, unknown key, wrong type, value out of range;
            names the file, the line and the dotted key.
    """
    path = Path(path)
    node = read_yaml(path)
    lines: dict[str, int] = {}
    try:
        if node is None:
            return from_mapping(cls, None)
        data = _node_data(node, cls, "", lines, str(path))
        return from_mapping(cls, data)
    except ConfigError as err:
        line = err.line if err.line is not None else _line_of(err.key, lines)
        if line is None and node is not None and not err.key:
            line = node.start_mark.line + 1
        raise ConfigError(err.key, err.reason, path=str(path), line=line) from None


def _yaml_value(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, enum.Enum):
        return _yaml_value(value.value)
    if isinstance(value, tuple):
        return f"[{', '.join(_yaml_value(item) for item in value)}]"
    if isinstance(value, str):
        plain = re.fullmatch(r"[A-Za-z_][A-Za-z0-9_./-]*", value)
        loaded = load_yaml_text(value, "a default") if plain else None
        return value if plain and loaded == value else '"' + value.replace('"', '\\"') + '"'
    return repr(value)


def _comment(text: str, indent: str) -> list[str]:
    width = 98 - len(indent)
    return [f"{indent}# {line}" for line in textwrap.wrap(text, width)]


def _value_note(declared: _Declared) -> str:
    meta = declared.setting
    assert meta is not None
    base, nullable = _optional(declared.kind)
    parts = []
    if typing.get_origin(base) is tuple:
        count = "" if meta.length is None else f"{meta.length} "
        parts.append(f"a list of {count}values")
    if isinstance(base, type) and issubclass(base, enum.Enum):
        parts.append("one of " + " | ".join(str(m.value) for m in base))
    if base is str:
        parts.append("text")
    if meta.unit:
        parts.append(meta.unit)
    if meta.within is not None:
        parts.append(f"{'each ' if typing.get_origin(base) is tuple else ''}in {meta.within}")
    if nullable:
        parts.append("or null")
    return "; ".join(parts)


def render_yaml(instance: Any, header: str) -> str:
    """A YAML file of every key of a section with its value, each above a comment saying what it
    does, its unit and its range (``header``: the opening comment)."""
    lines = [f"# {line}".rstrip() for line in header.splitlines()]

    def render(value: Any, indent: str) -> None:
        for index, declared in enumerate(_declarations(type(value))):
            if index or not indent:
                lines.append("")
            lines.extend(_comment(declared.description, indent))
            item = getattr(value, declared.name)
            if declared.setting is None:
                lines.append(f"{indent}{declared.name}:")
                render(item, indent + "  ")
                continue
            note = _value_note(declared)
            if note:
                lines.append(f"{indent}# ({note})")
            lines.append(f"{indent}{declared.name}: {_yaml_value(item)}")

    render(instance, "")
    return "\n".join(lines) + "\n"


# --- the estimator's configuration --------------------------------------------------------------

#: Accepted values of ``motion_model``.
MOTION_MODELS = tuple(model.value for model in MotionModel)


class RangeModel(enum.StrEnum):
    """How the filter uses a round trip (the configuration's ``range_model``).

    SLANT: the 3-D round trip: the mean of its two legs' lengths from the vehicle's transducer
        (depth known, or the depth state) to the beacon's, with the vehicle's motion during
        the round trip and its lever arm (README, Methods).
    IN_PLANE: the report's in-plane range R = sqrt(R3D² − δz²) (Sec. 3.1) against the position.
    """

    SLANT = "slant"
    IN_PLANE = "in_plane"


class RangeBias(enum.StrEnum):
    """Which slant-range bias states the filter carries (the configuration's ``range_bias``).

    NONE: none; the range noise is white.
    COMMON: one bias added to every range.
    PER_BEACON: one bias per beacon (the beacons of the record, offline).
    """

    NONE = "none"
    COMMON = "common"
    PER_BEACON = "per_beacon"


class StartMethod(enum.StrEnum):
    """How the filter (re)starts (``initial_state.start``).

    KINEMATIC_FIT: position and ground velocity fitted to the ranges of
        ``initial_state.fit_window_s`` (any vehicle: the speed comes from the data).
    STATIC_FIX: the report's start: one static fix of one ``cycle_s``, with the configured
        speed and current.
    """

    KINEMATIC_FIT = "kinematic_fit"
    STATIC_FIX = "static_fix"


class DepthSource(enum.StrEnum):
    """Where the vehicle's depth comes from (``vehicle.depth``).

    ATTITUDE: the attitude input (A.csv's depth_m, the glider's files), interpolated.
    STATE: estimated by the filter (depth and its rate as states, from ``vehicle.nominal_depth_m``
        with ``initial_state.depth_std_m``): ranges alone, no attitude (live tracking).
    """

    ATTITUDE = "attitude"
    STATE = "state"


class SmootherMethod(enum.StrEnum):
    """Which smoother writes the offline smoothed track (``smoother.method``).

    RTS: the Rauch-Tung-Striebel smoother over the filter's history.
    BATCH: the batch MAP smoother over the whole record (``lbl_estimator.batch``), started from
        the RTS track, with the noise levels the filter used.
    """

    RTS = "rts"
    BATCH = "batch"


_CTD_RANGES = {name: Range(low, high) for name, (low, high) in CTD_LIMITS.items()}


@dataclass(frozen=True)
class SoundSpeedConfig:
    """Sound speed: a constant, or a profile from a CTD file or an inline cast."""

    constant_mps: float = setting(
        constants.SOUND_SPEED_MPS,
        "Depth-averaged speed of sound, used when no profile is given (Sec. 2.1; Appendix A: "
        "1480 m/s in Port Susan). `--sound-speed M_S` sets it and ignores any profile below.",
        unit="m/s",
        within=Range(*PLAUSIBLE_SPEED_MPS),
    )
    ctd_path: str | None = setting(
        None,
        "Profile from a CTD table: CSV with the header depth_m,temperature_c,salinity_psu, "
        "depth strictly increasing. A relative path is relative to the configuration file. "
        "null: none.",
    )
    svp_path: str | None = setting(
        None,
        "Or a sound-velocity table instead of a cast: CSV with the header depth_m,sound_speed_mps "
        "(or depth,speed as GARPOS writes it), depth strictly increasing. A relative path is "
        "relative to the configuration file. null: none.",
    )
    depth_m: tuple[float, ...] = setting(
        (),
        "Or an inline cast instead of ctd_path: the depths (positive down, strictly "
        "increasing), with as many temperatures and salinities below. Empty lists: none.",
        unit="m",
        within=_CTD_RANGES["depth_m"],
    )
    temperature_c: tuple[float, ...] = setting(
        (),
        "In-situ temperature at each depth of the inline cast.",
        unit="°C",
        within=_CTD_RANGES["temperature_c"],
    )
    salinity_psu: tuple[float, ...] = setting(
        (),
        "Practical salinity at each depth of the inline cast.",
        unit="psu",
        within=_CTD_RANGES["salinity_psu"],
    )
    equation: SoundSpeedEquation = setting(
        SoundSpeedEquation.MACKENZIE,
        "Equation turning a cast into sound speed: mackenzie (Mackenzie 1981) or teos10 "
        "(TEOS-10 through gsw).",
    )
    latitude_deg: float = setting(
        47.0,
        "Latitude of the cast (TEOS-10 only); the default is Puget Sound.",
        unit="degrees",
        within=Range(-90.0, 90.0),
    )
    longitude_deg: float = setting(
        -122.4,
        "Longitude of the cast (TEOS-10 only).",
        unit="degrees",
        within=Range(-180.0, 180.0),
    )

    def __post_init__(self) -> None:
        settle(self)
        cast = {
            "depth_m": self.depth_m,
            "temperature_c": self.temperature_c,
            "salinity_psu": self.salinity_psu,
        }
        if len({len(values) for values in cast.values()}) != 1:
            sizes = ", ".join(f"{name} {len(values)}" for name, values in cast.items())
            raise ConfigError("depth_m", f"the inline cast's lists differ in length: {sizes}")
        for index in range(1, len(self.depth_m)):
            if self.depth_m[index] <= self.depth_m[index - 1]:
                raise ConfigError(f"depth_m[{index}]", "the cast's depths must increase strictly")
        given = [self.ctd_path is not None, bool(self.depth_m), self.svp_path is not None]
        if sum(given) > 1:
            reason = "give one of a CTD file, an inline cast and a sound-velocity table"
            raise ConfigError("svp_path" if self.svp_path is not None else "ctd_path", reason)

    @property
    def has_profile(self) -> bool:
        """True when a CTD file, an inline cast or a sound-velocity table is given."""
        return self.ctd_path is not None or bool(self.depth_m) or self.svp_path is not None


@dataclass(frozen=True)
class NoiseConfig:
    """Measurement and process noise."""

    rtt_variance_s2: float | None = setting(
        None,
        "Round-trip-time variance (Appendix A calibration: 1.868e-6 s²); each range then gets "
        "its own variance (c/2)² σ²_RTT carried onto the plane. Give exactly one of this and "
        "range_variance_m2, the other null.",
        unit="s²",
        within=Range(0.0, 1.0e-2, open_low=True),
    )
    range_variance_m2: float | None = setting(
        constants.RANGE_VARIANCE_M2,
        "In-plane range variance, the same for every range (Sec. 5: 10 m², an order of "
        "magnitude above the calibration, a worst case).",
        unit="m²",
        within=Range(0.0, 1.0e6, open_low=True),
    )
    heading_variance_rad2: float = setting(
        constants.HEADING_VARIANCE_RAD2,
        "Compass heading variance (Sec. 5 and Appendix A: 7.6e-5 rad²).",
        unit="rad²",
        within=Range(0.0, 10.0, open_low=True),
    )
    process_noise_psd: tuple[float, ...] = setting(
        constants.PROCESS_NOISE_PSD,
        "W: the diagonal process-noise spectral density of (N, E, ψ, Va, Vx, Vy), in m²/s, "
        "m²/s, rad²/s, m²/s³, m²/s³, m²/s³ (Sec. 5: 1e-5 × (0, 0, 7.6, 0.1, 0.1, 0.1)).",
        within=Range(0.0, 100.0),
        length=6,
    )
    turn_rate_psd: float = setting(
        1.0e-9,
        "Spectral density of the turn-rate random walk (motion_model turn_rate_state only).",
        unit="rad²/s³",
        within=Range(0.0, 1.0),
    )
    range_bias_std_m: float = setting(
        0.3,
        "Stationary standard deviation of each slant-range bias (range_bias common or "
        "per_beacon): a first-order Gauss-Markov error (a sound speed or a ray path slightly "
        "off, drifting), with range_bias_time_s; a start takes the bias at 0 with this spread.",
        unit="m",
        within=Range(0.0, 1.0e3, open_low=True),
    )
    range_bias_time_s: float = setting(
        300.0,
        "Correlation time of the slant-range biases (first-order Gauss-Markov: the correlation "
        "of one bias over a lag t is exp(-t / range_bias_time_s)).",
        unit="s",
        within=Range(0.1, 1.0e6),
    )
    vertical_speed_psd: float = setting(
        1.0e-4,
        "Spectral density of the random walk of the vertical speed (vehicle.depth state only).",
        unit="m²/s³",
        within=Range(0.0, 100.0),
    )
    estimate: bool = setting(
        False,
        "Offline (lbl estimate, lbl smooth): estimate the process noise W, the range variance "
        "and the compass variance from the record itself, by expectation-maximisation over the "
        "filter and the RTS smoother, starting from the values above (the live node uses them "
        "as they are). summary.json gives the values used.",
    )
    estimate_iterations: int = setting(
        6,
        "Most filter-and-smoother passes of that estimation (it stops earlier when no value "
        "changes by more than 5 %).",
        within=Range(1, 1000),
    )

    def __post_init__(self) -> None:
        settle(self)
        if (self.rtt_variance_s2 is None) == (self.range_variance_m2 is None):
            reason = "give exactly one of rtt_variance_s2 and range_variance_m2"
            raise ConfigError("range_variance_m2", reason)


@dataclass(frozen=True)
class GateConfig:
    """Rejection gates: of the pings, of the filter's updates and of the compass."""

    lockout_s: float = setting(
        constants.NODE_LOCKOUT_S,
        "A reply earlier than this after the ping is rejected (lockout or inhibit time; Sec. "
        "2.3: 400 ms for a glider never within 300 m of a node).",
        unit="s",
        within=Range(0.0, 60.0),
    )
    window_s: float = setting(
        constants.WINDOW_S,
        "A reply later than this is rejected: each node listens for one window (Sec. 2.3: "
        "4 s). Must exceed lockout_s.",
        unit="s",
        within=Range(0.0, 60.0, open_low=True),
    )
    difference_max_speed_mps: float = setting(
        1.0,
        "Difference filter on each node's consecutive replies (Sec. 2.1, Fig. 2): a slant range "
        "may change by at most difference_slack_m + this × the time since the node's last "
        "accepted reply. The largest rate of change of a slant range (glider, current, buoy "
        "drift).",
        unit="m/s",
        within=Range(0.0, 100.0, open_low=True),
    )
    difference_from_data: bool = setting(
        True,
        "Offline: widen difference_max_speed_mps to twice the 90th percentile of the record's "
        "own slant-range rates (consecutive replies of a node) when that is larger: a fast "
        "vehicle (a ship) is not cut by a glider's bound. summary.json gives the bound used.",
    )
    difference_slack_m: float = setting(
        5.0,
        "Range change the difference filter always allows (measurement noise).",
        unit="m",
        within=Range(0.0, 1.0e4),
    )
    difference_reanchor_after: int = setting(
        3,
        "After this many consecutive rejections of a node, a reply that agrees with the "
        "previous rejected one becomes the new reference (a real jump is taken back).",
        within=Range(1, 1000),
    )
    innovation_gate_probability: float = setting(
        0.9973,
        "Chi-square gate on the normalised innovation of each filter update: the probability "
        "inside it (0.9973: 3 sigma); 1.0 disables the gate.",
        within=Range(0.0, 1.0, open_low=True),
    )
    beacon_max_drift_mps: float = setting(
        1.0,
        "A node's position may move between its consecutive answered pings by at most "
        "beacon_jump_slack_m + this × the time between them; a larger move is rejected as "
        "beacon_jump (a GPS glitch). The largest drift speed of a surface node.",
        unit="m/s",
        within=Range(0.0, 100.0),
    )
    beacon_jump_slack_m: float = setting(
        20.0,
        "Node position change always allowed (GPS noise of two fixes).",
        unit="m",
        within=Range(0.0, 1.0e5),
    )
    heading_spike_deg: float | None = setting(
        45.0,
        "A compass reading farther than this from the filter's predicted heading is rejected "
        "as heading_spike; null: no spike check.",
        unit="degrees",
        within=Range(0.0, 180.0, open_low=True),
    )
    max_turn_rate_dps: float = setting(
        11.5,
        "A turn-rate input (the attitude file's turn_rate_dps) beyond ± this is rejected.",
        unit="°/s",
        within=Range(0.0, 360.0, open_low=True),
    )
    gate_headings: bool = setting(
        False,
        "Whether the innovation gate applies to compass readings too. Off by default: with the "
        "turn rate unknown the report's model lags the heading through a steady turn (NIS "
        "about 14 at 0.9 °/s), so a gate would reject every reading of Section 5.",
    )

    def __post_init__(self) -> None:
        settle(self)
        if self.window_s <= self.lockout_s:
            raise ConfigError("window_s", f"must exceed lockout_s ({self.lockout_s} s)")


@dataclass(frozen=True)
class InitialStateConfig:
    """Where the filter starts, besides the position and heading of its first static fix."""

    speed_mps: float = setting(
        constants.INITIAL_SPEED_MPS,
        "Initial flow-relative speed (Sec. 5: Va0 = 0.2 m/s).",
        unit="m/s",
        within=Range(0.0, 10.0),
    )
    current_north_mps: float = setting(
        0.0, "Initial current, north (Sec. 5: 0).", unit="m/s", within=Range(-10.0, 10.0)
    )
    current_east_mps: float = setting(
        0.0, "Initial current, east (Sec. 5: 0).", unit="m/s", within=Range(-10.0, 10.0)
    )
    std: tuple[float, ...] = setting(
        (10.0, 10.0, 0.1, 0.1, 0.2, 0.2, 0.02),
        "Initial standard deviations of (N, E, ψ, Va, Vx, Vy, ω) in m, m, rad, m/s, m/s, m/s, "
        "rad/s (ω: turn_rate_state only). The fix's covariance replaces N, E and the compass "
        "variance replaces ψ; a kinematic fit's ground velocity is split between Va and the "
        "current in proportion to these spreads (wide: any vehicle, from a glider to a ship).",
        within=Range(0.0, 1.0e6, open_low=True),
        length=7,
    )
    start: StartMethod = setting(
        StartMethod.STATIC_FIX,
        "How the filter starts and restarts: kinematic_fit (position and ground velocity "
        "fitted to the ranges of fit_window_s) or static_fix (the report: one cycle's static "
        "fix, with speed_mps and the current above).",
    )
    fit_window_s: float = setting(
        60.0,
        "The kinematic fit's window: the ranges from the first one after a compass reading "
        "until this long after it (at least 6 ranges of 3 beacons).",
        unit="s",
        within=Range(0.0, 3600.0, open_low=True),
    )
    depth_std_m: float = setting(
        30.0,
        "Initial standard deviation of the depth state about vehicle.nominal_depth_m "
        "(vehicle.depth state only).",
        unit="m",
        within=Range(0.0, 1.0e4, open_low=True),
    )
    vertical_speed_std_mps: float = setting(
        0.2,
        "Initial standard deviation of the vertical speed (vehicle.depth state only).",
        unit="m/s",
        within=Range(0.0, 100.0, open_low=True),
    )

    def __post_init__(self) -> None:
        settle(self)


@dataclass(frozen=True)
class HealthConfig:
    """Supervision of the filter: divergence bounds, restarts, static-fix cross-checks."""

    max_position_variance_m2: float = setting(
        1.0e6,
        "Divergence when the position variance var_north + var_east exceeds this (1e6: a 1 km "
        "position error).",
        unit="m²",
        within=Range(0.0, 1.0e12, open_low=True),
    )
    max_consecutive_rejections: int = setting(
        12,
        "Divergence after this many consecutive rejections of the ranges (innovation gate), "
        "of the compass readings (spike), or of everything as out of order (a wrong time stamp "
        "in the filter).",
        within=Range(1, 1_000_000),
    )
    nis_window: int = setting(
        30,
        "Accepted range updates whose mean normalised innovation squared (NIS) is watched.",
        within=Range(1, 100_000),
    )
    nis_mean_limit: float = setting(
        6.0,
        "Divergence when that mean NIS exceeds this (its expectation is 1).",
        within=Range(0.0, 1.0e6, open_low=True),
    )
    max_range_gap_s: float | None = setting(
        300.0,
        "When ranges come back after this long without one (the glider surfaced; Sec. 6: "
        "replies are lost above 20 m), the filter starts again from a static fix instead of "
        "gating the returning ranges against a prediction that drifted meanwhile; null: never.",
        unit="s",
        within=Range(0.0, 1.0e7, open_low=True),
    )
    max_gap_s: float | None = setting(
        None,
        "When an input (range or compass) comes this long after the filter's state, the filter "
        "drops the state and starts again from the next static fix; null: never.",
        unit="s",
        within=Range(0.0, 1.0e7, open_low=True),
    )
    max_fix_disagreements: int | None = setting(
        3,
        "Consecutive ranging cycles whose static fix (from that cycle's own, mutually "
        "consistent ranges) disagrees with the filter's position: the filter is stuck on a "
        "wrong position that a few ranges still fit, and restarts from the fix; null: no check.",
        within=Range(1, 1_000_000),
    )
    fix_gate_probability: float = setting(
        0.9999,
        "Probability inside the chi-square gates of the static-fix check: on the filter-to-fix "
        "distance (2 degrees of freedom) and on the fix's own range residuals.",
        within=Range(0.0, 1.0, open_low=True, open_high=True),
    )
    fix_check_interval_s: float = setting(
        0.0,
        "Least time between two static-fix checks (0: every cycle; each check costs one "
        "least-squares fix).",
        unit="s",
        within=Range(0.0, 1.0e7),
    )
    fix_slack_m: float = setting(
        1.0,
        "Distance between the filter and a static fix that the check always allows, beyond "
        "both covariances (the fix is referred to the filter's time with the filter's own "
        "velocity, whose uncertainty over the lag is allowed for too).",
        unit="m",
        within=Range(0.0, 1.0e4),
    )
    unobserved_after_s: float = setting(
        60.0,
        "An epoch farther than this from every range and position fix of its track segment "
        "(the filter: since the last one) is marked unobserved (the observed column of "
        "filter.csv and smoothed.csv): a prediction across a gap, never to be drawn or "
        "scored as track.",
        unit="s",
        within=Range(0.0, 1.0e7, open_low=True),
    )
    degraded_fraction: float = setting(
        0.5,
        "Past this fraction of any divergence bound above, the filter reports itself degraded.",
        within=Range(0.0, 1.0, open_low=True),
    )

    def __post_init__(self) -> None:
        settle(self)


@dataclass(frozen=True)
class VehicleConfig:
    """The tracked vehicle: its end of the round trip, its transducer, its depth."""

    role: VehicleRole = setting(
        VehicleRole.REPLIES,
        "replies: the beacons interrogate and the vehicle replies (the glider day), the range's "
        "epoch is when the vehicle heard the ping; interrogates: the vehicle interrogates and "
        "the beacons reply (a ship ranging seafloor transponders), the epoch is the mid-point "
        "of its transmit and receive.",
    )
    transducer_offset_frd_m: tuple[float, ...] = setting(
        (0.0, 0.0, 0.0),
        "The vehicle's transducer relative to the tracked point (a ship's GNSS antenna; the "
        "glider's centre), forward, rightward and downward in the vehicle's frame; rotated by "
        "the attitude (heading, pitch, roll of the attitude input; pitch and roll 0 when not "
        "given) at each leg of each round trip (slant range model).",
        unit="m",
        within=Range(-1.0e3, 1.0e3),
        length=3,
    )
    depth: DepthSource = setting(
        DepthSource.ATTITUDE,
        "attitude: the depth of the tracked point from the attitude input; state: estimated "
        "by the filter from the ranges (no attitude input needed for the depth; slant range "
        "model).",
    )
    nominal_depth_m: float = setting(
        50.0,
        "Depth the depth state starts from, and the depth its sound speed is taken at "
        "(vehicle.depth state only).",
        unit="m",
        within=Range(-1.0e3, 1.1e4),
    )

    def __post_init__(self) -> None:
        settle(self)


@dataclass(frozen=True)
class PositionFixConfig:
    """Direct position measurements (the glider's surface GPS fixes), when given."""

    use: bool = setting(
        True,
        "Whether the filter and the smoothers use the position fixes given (each with its own "
        "stated accuracy).",
    )
    gate_probability: float = setting(
        0.9999,
        "Chi-square gate (2 degrees of freedom) on a fix's distance from the filter: the "
        "probability inside it; 1.0 disables the gate.",
        within=Range(0.0, 1.0, open_low=True),
    )

    def __post_init__(self) -> None:
        settle(self)


@dataclass(frozen=True)
class SmootherConfig:
    """The offline smoother: the RTS, or the batch MAP smoother and its own numbers."""

    method: SmootherMethod = setting(
        SmootherMethod.RTS,
        "rts: the Rauch-Tung-Striebel smoother over the filter's history; batch: the batch "
        "maximum-a-posteriori smoother over the whole record (constant-turn model with the turn "
        "rate a state, a robust range loss, range_bias common as its Gauss-Markov bias state), "
        "started from the RTS track, with the noise levels the filter used (estimated ones "
        "with noise.estimate); with range_model slant it takes each round trip as an in-plane "
        "range from the vehicle's mean transducer position. batch needs range_bias none or "
        "common and, with range_model slant, vehicle.depth attitude. On a glider's day (its "
        "dive files given) batch takes, as the filter does, the surface GPS fixes the filter "
        "applied as updates (not those its gate refused or that came before its start; also "
        "lbl estimate --fixes) at their stated accuracy, and each dive's start and end: the "
        "speed through the water freed there (initial_state.std's Va) and held at 0 from "
        "each surfacing (0.02 m/s), so the track drifts with the current at the surface.",
    )
    robust_threshold_sigma: float | None = setting(
        3.0,
        "batch: whitened range residual, in standard deviations, beyond which a range's loss "
        "grows only logarithmically (Cauchy's tail) instead of quadratically, so that a "
        "multipath range pulls less the longer it is; null: plain least squares.",
        within=Range(0.0, 1000.0, open_low=True),
    )
    max_evaluations: int = setting(
        2000,
        "batch: most cost evaluations of its Levenberg-Marquardt solver (summary.json gives "
        "the number used and whether it converged).",
        within=Range(1, 1000000),
    )

    def __post_init__(self) -> None:
        settle(self)


def _check_smoother(config: EstimatorConfig) -> None:
    """ConfigError when ``smoother.method`` batch meets a range model it does not have."""
    if config.smoother.method is not SmootherMethod.BATCH:
        return
    if config.range_model is RangeModel.SLANT and config.vehicle.depth is DepthSource.STATE:
        raise ConfigError("smoother.method", "batch needs vehicle.depth attitude")
    if config.range_bias is RangeBias.PER_BEACON:
        raise ConfigError("smoother.method", "batch carries range_bias none or common only")


@dataclass(frozen=True)
class EstimatorConfig:
    """Everything ``lbl estimate``, ``lbl smooth`` and the estimator node need."""

    tat_s: float = setting(
        constants.TAT_S,
        "Turn-around time of the replying transponder (Sec. 2.3: the glider's, 20 ms); a tat_s "
        "column in the pings overrides it per ping. `--tat S` overrides it.",
        unit="s",
        within=Range(0.0, 1.0),
    )
    sound_speed: SoundSpeedConfig = section(SoundSpeedConfig, "Speed of sound.")
    noise: NoiseConfig = section(NoiseConfig, "Measurement and process noise.")
    gates: GateConfig = section(GateConfig, "Rejection gates.")
    motion_model: MotionModel = setting(
        MotionModel.REPORT,
        "Motion model: report (6 states, eqs. 8-13, the turn rate u an input: the attitude "
        "file's turn_rate_dps, 0 when absent) or turn_rate_state (7 states, the turn rate a "
        "random-walk state).",
    )
    range_model: RangeModel = setting(
        RangeModel.IN_PLANE,
        "slant: each round trip as the mean of its two legs in 3-D (vehicle depth, lever arm, "
        "motion during the round trip, beacons above or below); in_plane: the report's "
        "in-plane range (Sec. 3.1), which needs the beacon above or below by less than the "
        "slant range.",
    )
    range_bias: RangeBias = setting(
        RangeBias.NONE,
        "Slant-range errors correlated in time: none (white range noise only), common (one "
        "bias state added to every slant range) or per_beacon (one bias state per beacon, "
        "offline only: the beacons come from the record); each bias a first-order Gauss-Markov "
        "process of noise.range_bias_std_m and noise.range_bias_time_s. With range_model "
        "in_plane the bias is added to the slant range before its projection onto the plane.",
    )
    vehicle: VehicleConfig = section(VehicleConfig, "The tracked vehicle.")
    position_fixes: PositionFixConfig = section(
        PositionFixConfig, "Direct position measurements (surface GPS fixes)."
    )
    choose_motion_model: bool = setting(
        True,
        "Offline, with noise.estimate: run both motion models (report and turn_rate_state), "
        "each with its noise estimated from the record, and keep the one whose innovations "
        "explain the record best (summary.json gives both scores); false: motion_model.",
    )
    initial_state: InitialStateConfig = section(
        InitialStateConfig, "The filter's initial speed, current and uncertainty."
    )
    cycle_s: float = setting(
        constants.CYCLE_S,
        "Period of a full ranging cycle: a static fix uses the ranges of one cycle (Sec. 2.3: "
        "three 4 s windows, 12 s).",
        unit="s",
        within=Range(0.0, 3600.0, open_low=True),
    )
    attitude_max_gap_s: float = setting(
        90.0,
        "Depth and heading are interpolated from the attitude file at each reply time; across "
        "a gap longer than this (or this far beyond the first or last record) the ping is "
        "rejected as no_glider_depth. A Seaglider logs every 5-60 s, a few s longer across "
        "motor moves and apogee (sg561: 30 s, at most 33.3 s; sg236: 5-10 s, at most 17.9 s); "
        "its depth and heading change steadily between samples. The gap between two dives' "
        "files (the surface interval, minutes) stays a gap.",
        unit="s",
        within=Range(0.0, 86400.0, open_low=True),
    )
    health: HealthConfig = section(
        HealthConfig,
        "Supervision of the filter. When one of the divergence bounds is passed the filter "
        "counts a divergence, drops its track and starts again from the next static fix (past "
        "degraded_fraction of a bound it reports itself degraded).",
    )

    smoother: SmootherConfig = section(
        SmootherConfig, "The offline smoother that writes smoothed.csv (lbl estimate)."
    )

    def __post_init__(self) -> None:
        settle(self)
        _check_smoother(self)


_DEFAULT_HEADER = """\
Configuration of `lbl estimate`, `lbl smooth` and the estimator node: every key with what it
does, its unit, its range and its default. A user file needs only the keys it changes; unknown
keys are an error. Print this file with `lbl estimate --print-config`.
References are to Techy, Morgansen, Woolsey (2010), "Long-baseline ranging system for acoustic
underwater localization of the Seaglider" (UWAATR-2010-0001)."""

#: The packaged default configuration: :func:`default_config_text`, written out (a test keeps
#: the two equal).
DEFAULT_CONFIG_PATH = Path(__file__).with_name("default_config.yaml")


def default_config_text() -> str:
    """Every key of the estimator's configuration with its default, commented (YAML)."""
    return render_yaml(EstimatorConfig(), _DEFAULT_HEADER)


def _relative_to(config: EstimatorConfig, base_dir: Path | None) -> EstimatorConfig:
    """A relative ``sound_speed.ctd_path`` or ``svp_path`` made relative to ``base_dir``."""
    if base_dir is None:
        return config
    changes: dict[str, Any] = {
        key: str(base_dir / path)
        for key in ("ctd_path", "svp_path")
        if (path := getattr(config.sound_speed, key)) is not None and not Path(path).is_absolute()
    }
    if not changes:
        return config
    sound_speed = dataclasses.replace(config.sound_speed, **changes)
    return dataclasses.replace(config, sound_speed=sound_speed)


def config_from_mapping(
    user: Mapping[str, Any] | None = None, base_dir: Path | None = None
) -> EstimatorConfig:
    """The defaults overlaid with ``user`` (nested keys of ``default_config.yaml``, any subset).

    Args:
        user: Nested mapping with the keys of ``default_config.yaml``.
        base_dir: Folder that a relative ``sound_speed.ctd_path`` or ``svp_path`` is relative
            to.

    Raises:
        ConfigError: Unknown key or invalid value (names the dotted key).
    """
    return _relative_to(from_mapping(EstimatorConfig, user), base_dir)


def load_config(path: str | Path | None = None) -> EstimatorConfig:
    """Load a YAML configuration file (None: the defaults).

    Raises:
        ConfigError: Unreadable file, invalid YAML, unknown key or invalid value, naming the
            file, the line and the key.
    """
    if path is None:
        return EstimatorConfig()
    return _relative_to(load(EstimatorConfig, path), Path(path).parent)


def with_overrides(
    config: EstimatorConfig, *, tat_s: float | None = None, sound_speed_mps: float | None = None
) -> EstimatorConfig:
    """Apply the command-line overrides: a TAT (s) and a constant sound speed (m/s).

    A sound-speed override replaces any profile.

    Raises:
        ConfigError: A value out of its declared range (the key is the option).
    """
    try:
        if tat_s is not None:
            config = dataclasses.replace(config, tat_s=tat_s)
    except ConfigError as err:
        raise ConfigError("--tat", err.reason) from None
    if sound_speed_mps is not None:
        try:
            sound_speed = dataclasses.replace(
                config.sound_speed,
                constant_mps=sound_speed_mps,
                ctd_path=None,
                svp_path=None,
                depth_m=(),
                temperature_c=(),
                salinity_psu=(),
            )
        except ConfigError as err:
            raise ConfigError("--sound-speed", err.reason) from None
        config = dataclasses.replace(config, sound_speed=sound_speed)
    return config


def config_to_mapping(config: EstimatorConfig) -> dict[str, Any]:
    """The configuration as plain YAML/JSON data (the same keys as the YAML file)."""
    return to_mapping(config)


def sound_speed_model(config: SoundSpeedConfig) -> SoundSpeedModel:
    """The sound-speed model a configuration describes (constant, or profile from a cast).

    Raises:
        InputError: Malformed CTD file (names its line). ConfigError: invalid cast.
    """
    if config.svp_path is not None:
        return SoundSpeedProfile.from_table_csv(config.svp_path)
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
