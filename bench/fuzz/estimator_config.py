"""The estimator configuration (``lbl estimate --config``, the estimator node's
``estimator_config``) into ``load_config`` and the sound-speed model it describes, as
``lbl estimate`` and ``lbl plan`` read it; the valid files are the packaged
``default_config.yaml`` and a calibration fragment as ``lbl calibrate rtt`` writes it. See
``_yaml_docs``."""

from __future__ import annotations

from collections.abc import Iterator

from bench.fuzz import Case, _yaml_docs
from lbl_estimator.config import default_config_text, load_config, sound_speed_model

FORMAT = "estimator-config"

_FRAGMENT = """\
# lbl calibrate rtt calib.csv: 900 samples at 3 distances.
tat_s: 0.0199
sound_speed:
  constant_mps: 1480.0
noise:
  rtt_variance_s2: 1.868e-06
  range_variance_m2: null
"""


def cases(seed: int) -> Iterator[Case]:
    """Endless estimator-configuration cases, deterministic for ``seed``."""
    documents = {"default": default_config_text(), "calibration": _FRAGMENT}
    return _yaml_docs.cases(documents, seed, FORMAT)


def _load(path: object) -> object:
    config = load_config(path)  # type: ignore[arg-type]
    return sound_speed_model(config.sound_speed)


def run(case: Case) -> object:
    """The file through the configuration loader, then the sound-speed model built."""
    return _yaml_docs.run(_load, case)
