"""Depth and course from the slant ranges alone (lbl_estimator.range_depth)."""

import math

import numpy as np
import pytest

from lbl_estimator.range_depth import RangeDepth, cycle_position

NODES = np.array([[577.0, 0.0], [-288.7, 500.0], [-288.7, -500.0]])  # 1 km triangle
TRANSDUCER_M = 20.0


def _slants(north: float, east: float, depth: float) -> np.ndarray:
    horizontal2 = ((NODES - [north, east]) ** 2).sum(axis=1)
    return np.sqrt(horizontal2 + (depth - TRANSDUCER_M) ** 2)


@pytest.mark.parametrize("depth", [25.0, 60.0, 100.0])
def test_cycle_position_is_exact_without_noise(depth: float) -> None:
    solved = cycle_position(NODES, TRANSDUCER_M, _slants(120.0, -80.0, depth))
    assert solved == pytest.approx((120.0, -80.0, depth), abs=1e-6)


def test_collinear_nodes_and_inconsistent_ranges_give_none() -> None:
    line = np.array([[0.0, 0.0], [100.0, 0.0], [200.0, 0.0]])
    assert cycle_position(line, TRANSDUCER_M, np.array([50.0, 60.0, 70.0])) is None
    assert cycle_position(NODES, TRANSDUCER_M, np.array([1.0, 1.0, 1.0])) is None


def test_descent_depth_and_course_from_noisy_ranges() -> None:
    """A glider descending from 60 m at 0.07 m/s and heading 60°, 1 m range noise: once the
    window is full (15 cycles) the fitted depth within a few metres, the course within a few
    degrees. (A cycle's depth alone is off by ~R/δz times the range noise: ~12 m here.)"""
    rng = np.random.default_rng(3)
    estimator = RangeDepth(cycle_s=12.0)
    assert estimator.depth_at(0.0) is None
    heading = math.radians(60.0)
    errors = []
    for cycle in range(40):
        for node in range(3):
            t = cycle * 12.0 + node * 4.0
            north, east = 0.3 * t * math.cos(heading), 0.3 * t * math.sin(heading)
            depth = 60.0 + 0.07 * t
            slant = _slants(north, east, depth)[node] + rng.normal(0.0, 1.0)
            estimator.add(t, node + 1, tuple(NODES[node]), TRANSDUCER_M, float(slant))
        if cycle >= 15:
            fitted, std = estimator.depth_at(t)
            errors.append(fitted - (60.0 + 0.07 * t))
            assert std >= 2.0
    assert np.sqrt(np.mean(np.square(errors))) < 4.0
    course = estimator.course_rad(t)
    assert course is not None and abs(math.degrees(course - heading)) < 5.0


def test_nodes_at_different_depths_give_no_cycle() -> None:
    estimator = RangeDepth(cycle_s=12.0)
    slants = _slants(0.0, 0.0, 80.0)
    for node, depth in enumerate((20.0, 20.0, 25.0)):
        cycle = estimator.add(node * 4.0, node + 1, tuple(NODES[node]), depth, float(slants[node]))
    assert cycle is None
