"""Array planning: figure of merit and error maps, slot-window coverage, the added buoy."""

import math
from pathlib import Path

import numpy as np
import pytest

from lbl_estimator.errors import EstimationError, InputError
from lbl_estimator.planning import (
    Area,
    Beacon,
    Objective,
    SlotWindow,
    error_maps,
    read_beacons,
    slot_coverage,
    suggest_buoy,
)
from lbl_estimator.static_fix import least_squares_covariance


def equilateral(radius_m: float = 1000.0) -> tuple[Beacon, ...]:
    return tuple(
        Beacon(i + 1, radius_m * math.cos(angle), radius_m * math.sin(angle), 2.0)
        for i, angle in enumerate(np.radians([0.0, 120.0, 240.0]))
    )


def test_centre_of_an_equilateral_triangle_matches_the_closed_form() -> None:
    # Unit-vector rows at 120°: HᵀH = (3/2) I, so Cθ = (2σ²/3) I and |Cθ| = (2σ²/3)².
    variance = 1.023
    maps = error_maps(equilateral(), 0.0, 0.0, variance)
    assert float(maps.figure_of_merit_m4) == pytest.approx((2 * variance / 3) ** 2, rel=1e-12)
    assert float(maps.drms_m) == pytest.approx(math.sqrt(4 * variance / 3), rel=1e-12)
    assert float(maps.semi_major_m) == pytest.approx(math.sqrt(2 * variance / 3), rel=1e-6)
    assert float(maps.semi_minor_m) == pytest.approx(math.sqrt(2 * variance / 3), rel=1e-6)


def test_error_maps_agree_with_the_least_squares_covariance() -> None:
    beacons = (
        Beacon(1, 0.0, 0.0, 0.0),
        Beacon(2, 900.0, 150.0, 0.0),
        Beacon(3, 200.0, 1100.0, 0.0),
    )
    rng = np.random.default_rng(4)
    points = rng.uniform(-1500.0, 2500.0, size=(20, 2))
    maps = error_maps(beacons, points[:, 0], points[:, 1], 2.5)
    planar = [(b.north_m, b.east_m) for b in beacons]
    for i, point in enumerate(points):
        covariance = least_squares_covariance(planar, point, [2.5] * 3)
        eigenvalues = np.linalg.eigvalsh(covariance)
        assert maps.figure_of_merit_m4[i] == pytest.approx(np.linalg.det(covariance), rel=1e-9)
        assert maps.drms_m[i] == pytest.approx(math.sqrt(np.trace(covariance)), rel=1e-9)
        assert maps.semi_major_m[i] == pytest.approx(math.sqrt(eigenvalues[1]), rel=1e-6)
        assert maps.semi_minor_m[i] == pytest.approx(math.sqrt(eigenvalues[0]), rel=1e-6)


def test_error_maps_are_infinite_on_a_beacon_and_refuse_a_bad_variance() -> None:
    maps = error_maps(equilateral(), 1000.0, 0.0, 1.0)
    assert math.isinf(float(maps.figure_of_merit_m4)) and math.isinf(float(maps.drms_m))
    with pytest.raises(EstimationError):
        error_maps(equilateral(), 0.0, 0.0, 0.0)


def test_slot_window_range_is_about_3_km() -> None:
    window = SlotWindow()  # 4 s window, 0.4 s lockout, 20 ms TAT, 1480 m/s
    assert window.max_slant_range_m == pytest.approx(1480.0 * 3.98 / 2.0)
    assert 2900.0 < window.max_slant_range_m < 3000.0
    assert window.min_slant_range_m == pytest.approx(1480.0 * 0.38 / 2.0)


def test_coverage_follows_the_slant_range_with_the_glider_depth() -> None:
    window = SlotWindow()
    beacon = (Beacon(1, 0.0, 0.0, 0.0),)
    depth = 500.0
    edge = math.sqrt(window.max_slant_range_m**2 - depth**2)
    hole = math.sqrt(window.min_slant_range_m**2 - 100.0**2)
    north = np.array([0.0, hole - 1.0, hole + 1.0, edge - 1.0, edge + 1.0])
    # 500 m down, even the point under the node is beyond the lockout's 281 m
    assert slot_coverage(beacon, north, 0.0, depth, window).tolist() == [
        True, True, True, True, False,
    ]  # fmt: skip
    shallow = slot_coverage(beacon, north, 0.0, 100.0, window)
    assert shallow.tolist() == [False, False, True, True, True]
    two = (*beacon, Beacon(2, 3000.0, 0.0, 0.0))
    assert slot_coverage(two, np.array([1500.0, -200.0]), 0.0, 0.0, window).tolist() == [
        True, False,
    ]  # fmt: skip


def test_added_buoy_lies_off_a_nearly_collinear_array() -> None:
    beacons = (Beacon(1, 0.0, -1000.0, 2.0), Beacon(2, 20.0, 0.0, 2.0), Beacon(3, 0.0, 1000.0, 2.0))
    area = Area.around(beacons, 600.0, points=41)
    for objective in Objective:
        suggestion = suggest_buoy(
            beacons, area, 1.0, objective=objective, candidates=11, coverage=(100.0, SlotWindow())
        )
        assert abs(suggestion.north_m) > 400.0  # well off the line north ≈ 0
        assert suggestion.after_m4 < suggestion.before_m4 / 10.0
        assert suggestion.depth_m == 2.0


def test_added_buoy_keeps_the_covered_points_within_its_window() -> None:
    window = SlotWindow(window_s=2.0)  # ~1465 m
    beacons = equilateral(600.0)
    area = Area.around(beacons, 1500.0, points=31)
    suggestion = suggest_buoy(beacons, area, 1.0, candidates=15, coverage=(50.0, window))
    north, east = area.mesh()
    covered = slot_coverage(beacons, north, east, 50.0, window)
    farthest = np.max(
        np.hypot(north[covered] - suggestion.north_m, east[covered] - suggestion.east_m)
    )
    assert math.hypot(farthest, 50.0 - suggestion.depth_m) <= window.max_slant_range_m


def test_suggestion_without_coverage_searches_the_whole_area() -> None:
    beacons = equilateral()
    area = Area(-1500.0, 1500.0, -1500.0, 1500.0, points=21)
    suggestion = suggest_buoy(beacons, area, 1.0, objective=Objective.WORST, candidates=9)
    assert area.north_min_m <= suggestion.north_m <= area.north_max_m
    assert suggestion.after_m4 < suggestion.before_m4


def test_area_refuses_an_empty_rectangle() -> None:
    with pytest.raises(EstimationError):
        Area(0.0, 0.0, 0.0, 10.0)


def test_read_beacons(tmp_path: Path) -> None:
    path = tmp_path / "b.csv"
    path.write_text("beacon_id,north_m,east_m,depth_m\n1,0,0,2\n2,100.5,-20,3\n")
    assert read_beacons(path) == (Beacon(1, 0.0, 0.0, 2.0), Beacon(2, 100.5, -20.0, 3.0))


@pytest.mark.parametrize(
    ("text", "line", "column"),
    [
        ("beacon_id,north_m,east_m,depth_m\n1,0,0,2\n2,x,0,2\n", 3, "north_m"),
        ("beacon_id,north_m,east_m,depth_m\n1,0,0,2\n1,5,0,2\n", 3, "beacon_id"),
        ("beacon_id,north_m,east_m\n1,0,0\n", 1, "depth_m"),
        ("beacon_id,north_m,east_m,depth_m\n1.5,0,0,2\n", 2, "beacon_id"),
        ("beacon_id,north_m,east_m,depth_m\n1,0,0,2\n", 2, ""),
    ],
)
def test_read_beacons_names_line_and_column(
    tmp_path: Path, text: str, line: int, column: str
) -> None:
    path = tmp_path / "b.csv"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        read_beacons(path)
    assert (err.value.path, err.value.line, err.value.column) == (str(path), line, column)
