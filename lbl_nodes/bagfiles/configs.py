"""The day's configurations travel in its bags, on the topic ``/lbl/config``.

Room: ``bagfiles`` (ROS-free). Each message is a ``std_msgs/String`` holding one YAML document
``{name: NAME, config: MAPPING}``. The recorder is given its configurations as ``NAME PATH``
entries (:attr:`lbl_nodes.params.RecorderConfig.configs`) and writes one message per entry at
the start of every split (log time: the split's first message, so the bag's time span is the
data's), in the split's first chunk with the definitions, before any data. A plain topic
survives what a bag goes through: every split holds it, ``lbl merge`` and ``lbl bag recover``
copy it like any message, ``metadata.yaml`` may be lost without it, and Foxglove shows it
(Raw Messages panel); its QoS is recorded as latched (transient local), so a player republishes
it to late subscribers.

The name ``estimator`` is the estimator's configuration (the ``lbl estimate`` YAML, sound-speed
profile included), stored resolved: every key with its value, defaults filled in, a CTD file
inlined as its cast, so the bag depends on no file and no default of another version.
``lbl smooth`` and ``lbl report`` use it when they are given no ``--config``
(:func:`estimator_config`); ``--config`` wins. Any other name (``ranging_1``, ``estimator_node``,
...) is a node's YAML as given, kept as the record of the day.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from lbl_estimator.config import (
    EstimatorConfig,
    config_from_mapping,
    config_to_mapping,
    load_config,
)
from lbl_estimator.errors import ConfigError, LblError
from lbl_estimator.readers.csv_logs import cell_number, csv_rows
from lbl_estimator.sound_speed import CTD_COLUMNS, SoundSpeedProfile
from lbl_nodes.bagfiles import BagError

__all__ = [
    "CONFIG_QOS",
    "CONFIG_TYPE",
    "ESTIMATOR",
    "UNREADABLE",
    "config_document",
    "config_name",
    "estimator_config",
    "load_entry",
    "parse_document",
]

#: Type of ``/lbl/config``.
CONFIG_TYPE = "std_msgs/msg/String"
#: The configuration name of the estimator's (``lbl estimate``) configuration.
ESTIMATOR = "estimator"
#: The name under which ``/lbl/config`` texts that are no configuration document are kept.
UNREADABLE = "(unreadable)"
#: Longest configuration document read from a bag or a file, characters.
MAX_DOCUMENT_CHARS = 2**20
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's when PyYAML has it
_NO_TIME = QosTime(sec=0, nsec=0)
#: The offered QoS recorded for ``/lbl/config``: latched (transient local, the last one kept).
CONFIG_QOS = Qos(
    history=QosHistory.KEEP_LAST,
    depth=1,
    reliability=QosReliability.RELIABLE,
    durability=QosDurability.TRANSIENT_LOCAL,
    deadline=_NO_TIME,
    lifespan=_NO_TIME,
    liveliness=QosLiveliness.AUTOMATIC,
    liveliness_lease_duration=_NO_TIME,
    avoid_ros_namespace_conventions=False,
)


def _load_yaml(text: str, where: str) -> Any:
    """A YAML document of bounded size, without anchors or aliases (ConfigError otherwise)."""
    if len(text) > MAX_DOCUMENT_CHARS:
        raise ConfigError(where, f"longer than {MAX_DOCUMENT_CHARS} characters")
    try:
        events = yaml.parse(text, Loader=_LOADER)
        if any(isinstance(event, yaml.AliasEvent) for event in events):
            raise ConfigError(where, "YAML aliases are not accepted")
        return yaml.load(text, Loader=_LOADER)
    except (yaml.YAMLError, RecursionError) as err:
        reason = str(err).replace("\n", " ")[:120]
        raise ConfigError(where, f"invalid YAML: {reason}") from err


def config_document(name: str, mapping: Mapping[str, Any]) -> str:
    """The ``/lbl/config`` text of configuration ``name``."""
    return yaml.safe_dump({"name": name, "config": dict(mapping)}, sort_keys=False)


def parse_document(text: str) -> tuple[str, dict[str, Any]]:
    """The name and mapping of a ``/lbl/config`` text.

    Raises:
        BagError: The text is not such a document.
    """
    try:
        document = _load_yaml(text, "/lbl/config")
    except ConfigError as err:
        raise BagError(f"a /lbl/config message is damaged ({err.reason[:60]})") from err
    if (
        not isinstance(document, dict)
        or not isinstance(document.get("name"), str)
        or not isinstance(document.get("config"), dict)
    ):
        raise BagError("a /lbl/config message is not a {name, config} document")
    return document["name"], document["config"]


def config_name(text: str) -> str:
    """The name of a ``/lbl/config`` text, or :data:`UNREADABLE` when it is not such a document
    (kept, so that only a command that needs the configuration refuses the bag)."""
    try:
        return parse_document(text)[0]
    except BagError:
        return UNREADABLE


def _inline_cast(config: EstimatorConfig) -> EstimatorConfig:
    """The configuration with a CTD file's cast written inline (depth, temperature, salinity)."""
    sound = config.sound_speed
    if sound.ctd_path is None:
        return config
    path = Path(sound.ctd_path)
    SoundSpeedProfile.from_csv(path, sound.equation)  # InputError naming the bad line, if any
    rows = csv_rows(path, CTD_COLUMNS, ignore_unknown=True, comment_prefix="#")
    table = [tuple(cell_number(path, row, column) for column in CTD_COLUMNS) for row in rows]
    depth_m, temperature_c, salinity_psu = zip(*table, strict=True)
    inline = dataclasses.replace(
        sound,
        ctd_path=None,
        depth_m=depth_m,
        temperature_c=temperature_c,
        salinity_psu=salinity_psu,
    )
    return dataclasses.replace(config, sound_speed=inline)


def load_entry(entry: str) -> tuple[str, str]:
    """The name and ``/lbl/config`` text of a recorder's ``NAME PATH`` entry.

    ``estimator``: the file is loaded as ``lbl estimate`` reads it and stored resolved (see
    the module docstring); any other name: the file's YAML mapping as it is.

    Raises:
        LblError: A malformed entry, an unreadable or invalid file.
    """
    name, _, path = entry.strip().partition(" ")
    path = path.strip()
    if not name or not path:
        raise ConfigError("configs", f"{entry!r} is not a 'NAME PATH' entry")
    if name == ESTIMATOR:
        config = _inline_cast(load_config(path))
        return name, config_document(name, config_to_mapping(config))
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError("configs", f"{path}: cannot read ({err})") from err
    mapping = _load_yaml(text, path)
    if not isinstance(mapping, dict):
        raise ConfigError("configs", f"{path}: not a YAML mapping")
    return name, config_document(name, mapping)


def estimator_config(
    recorded: Mapping[str, tuple[str, ...]], config_path: str | Path | None
) -> tuple[EstimatorConfig, str]:
    """The estimator configuration for a recorded day, and where it came from.

    ``config_path`` when given; else the one recorded in the bags (``recorded``: name -> the
    distinct texts, :attr:`~lbl_nodes.bagfiles.read.RecordedDay.configs`); else the defaults.

    Raises:
        LblError: An unreadable ``config_path``; bags that recorded different estimator
            configurations, one this version cannot read, or a ``/lbl/config`` message that
            is not a configuration document (give ``--config``).
    """
    if config_path is not None:
        return load_config(config_path), str(config_path)
    if recorded.get(UNREADABLE):
        raise BagError(
            f"{len(recorded[UNREADABLE])} /lbl/config message(s) of the bags are no "
            "configuration document (damaged or edited): give --config"
        )
    texts = recorded.get(ESTIMATOR, ())
    if not texts:
        return config_from_mapping(), "defaults (none recorded in the bag)"
    if len(texts) > 1:
        raise BagError(
            f"the bags recorded {len(texts)} different estimator configurations (changed "
            "during the day, or bags of different days): choose one with --config"
        )
    _, mapping = parse_document(texts[0])
    try:
        return config_from_mapping(mapping), "recorded in the bag"
    except LblError as err:
        raise BagError(f"the estimator configuration in the bag: {err}; give --config") from err
