"""The node configurations (``lbl node ranging --config``, ``lbl_nodes/config/*.yaml``) into
``load_node_config`` with their dataclass; the valid files are the shipped ones. See
``_yaml_docs``."""

from __future__ import annotations

from collections.abc import Iterator

from bench.fuzz import Case, _yaml_docs
from lbl_nodes import params

FORMAT = "node-config"

#: Shipped file stem -> the configuration it holds.
CONFIGS = {
    "ranging": params.RangingNodeConfig,
    "gps_emulator": params.GpsEmulatorConfig,
    "deck_box_emulator": params.DeckBoxEmulatorConfig,
    "glider": params.GliderNodeConfig,
    "estimator": params.EstimatorNodeConfig,
    "recorder": params.RecorderConfig,
    "sim_clock": params.SimClockConfig,
}


def cases(seed: int) -> Iterator[Case]:
    """Endless node-configuration cases, deterministic for ``seed``."""
    documents = {
        name: (params.CONFIG_DIR / f"{name}.yaml").read_text(encoding="utf-8") for name in CONFIGS
    }
    return _yaml_docs.cases(documents, seed, FORMAT)


def run(case: Case) -> object:
    """The file through ``load_node_config`` with the class of the file it was made from (the
    ranging node's for whole-file damage)."""
    cls = CONFIGS.get(_yaml_docs.document_of(case), params.RangingNodeConfig)
    return params.load_node_config(cls, case.path)
