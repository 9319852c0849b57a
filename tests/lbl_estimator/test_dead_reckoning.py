"""Dead reckoning: exact for piecewise-constant heading."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lbl_estimator.dead_reckoning import dead_reckon
from lbl_estimator.errors import EstimationError


def test_circle_of_piecewise_constant_heading_closes_on_a_regular_polygon():
    n, speed, dt = 72, 0.3, 4.0
    times = dt * np.arange(n + 1)
    headings = np.angle(np.exp(1j * 2 * math.pi * np.arange(n + 1) / n))  # wrapped on purpose
    track = dead_reckon(times, headings, speed, (10.0, -5.0))
    assert track.shape == (n + 1, 2)
    np.testing.assert_allclose(track[-1], (10.0, -5.0), atol=1e-12)
    side = speed * dt
    radius = side / (2.0 * math.sin(math.pi / n))
    # a right turn (heading grows from north towards east): the centre lies east of the first
    # side, on its perpendicular bisector at the apothem
    centre = np.array([10.0 + 0.5 * side, -5.0 + 0.5 * side / math.tan(math.pi / n)])
    np.testing.assert_allclose(np.hypot(*(track - centre).T), radius, rtol=1e-12)


def test_known_current_adds_a_drift_and_speed_may_vary():
    times = np.array([0.0, 10.0, 30.0])
    track = dead_reckon(times, [0.0, math.pi / 2, 0.0], [1.0, 2.0, 5.0], (0.0, 0.0), (0.1, -0.2))
    np.testing.assert_allclose(track, [[0.0, 0.0], [11.0, -2.0], [13.0, 34.0]])


@pytest.mark.parametrize(
    ("times", "headings"),
    [([0.0, 2.0, 1.0], [0.0, 0.0, 0.0]), ([0.0, 1.0], [0.0]), ([0.0, 1.0], [0.0, math.nan])],
    ids=["decreasing", "mismatched", "nan"],
)
def test_bad_input_raises(times, headings):
    with pytest.raises(EstimationError):
        dead_reckon(times, headings, 0.3, (0.0, 0.0))
