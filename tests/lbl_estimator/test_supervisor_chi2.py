"""The static-fix gate of the supervisor is the chi-square quantile of n − 2 degrees of freedom:
closed forms for three and four beacons (no scipy at start-up), scipy's beyond."""

from __future__ import annotations

import pytest
from scipy.stats import chi2

from lbl_estimator.config import load_config
from lbl_estimator.supervisor import Gates


@pytest.mark.parametrize("beacons", [3, 4, 5, 7])
@pytest.mark.parametrize("probability", [0.01, 0.5, 0.95, 0.99, 0.9999])
def test_fix_gate_is_the_chi_square_quantile(beacons: int, probability: float) -> None:
    gates = Gates.from_config(load_config())._replace(fix_probability=probability)
    limit = float(chi2.ppf(probability, beacons - 2))
    assert gates.fix_consistent(limit * (1.0 - 1e-13), beacons)
    assert not gates.fix_consistent(limit * (1.0 + 1e-13), beacons)


def test_fewer_than_three_beacons_are_not_checked() -> None:
    gates = Gates.from_config(load_config())
    assert gates.fix_consistent(1e9, 2)
