"""Static fixes (report Sec. 3): LS, modified Bancroft, figure of merit, cycles, Sec. 3.3 run."""

import math

import numpy as np
import pytest
from scipy import stats

from lbl_estimator.errors import EstimationError
from lbl_estimator.ranging import in_plane_range
from lbl_estimator.static_fix import (
    FixMethod,
    bancroft_fix,
    choose_physical_root,
    common_bias_shift_ne,
    figure_of_merit_grid,
    fix_from_ranges,
    geometry_figure_of_merit,
    group_into_cycles,
    least_squares_covariance,
    least_squares_fix,
    motion_fix,
    slant_fix_covariance,
)
from lbl_estimator.types import RangeMeasurement, RoundTrip

# Report Sec. 3.3 nodes, north/east/depth (the report's z axis points up; its nodes are at z=0).
NODES_NED = np.array([[-500.0, 0.0, 0.0], [500.0, 0.0, 0.0], [0.0, 1000.0, 0.0]])
NODES_NE = NODES_NED[:, :2]


def in_plane_ranges(position_ne, beacons=NODES_NE):
    return np.linalg.norm(beacons - np.asarray(position_ne), axis=1)


@pytest.mark.parametrize(
    "truth", [(300.0, 400.0), (0.0, 0.0), (-1500.0, 2500.0), (20.0, 999.0)], ids=str
)
def test_least_squares_exact_ranges_returns_truth(truth):
    fix = least_squares_fix(NODES_NE, in_plane_ranges(truth), [1.0, 1.0, 1.0], time_s=12.5)
    np.testing.assert_allclose([fix.north_m, fix.east_m], truth, atol=1e-6)
    assert fix.iterations <= 8
    np.testing.assert_allclose(fix.residuals_m, 0.0, atol=1e-6)
    assert fix.method is FixMethod.LEAST_SQUARES and fix.time_s == 12.5
    expected = least_squares_covariance(NODES_NE, truth, [1.0] * 3)
    np.testing.assert_allclose(fix.covariance, expected, rtol=1e-6, atol=1e-12)


def test_least_squares_covariance_is_eq_4():
    position = np.array([100.0, 300.0])
    variances = np.array([1.0, 2.0, 4.0])
    H = (position - NODES_NE) / in_plane_ranges(position)[:, None]
    expected = np.linalg.inv(H.T @ np.diag(1.0 / variances) @ H)
    np.testing.assert_allclose(least_squares_covariance(NODES_NE, position, variances), expected)


def test_least_squares_falls_back_to_closed_form():
    # Starting on a beacon makes the Jacobian undefined; the closed form rescues the fix.
    truth = (250.0, 600.0)
    fix = least_squares_fix(NODES_NE, in_plane_ranges(truth), [1.0] * 3, initial_ne=NODES_NE[0])
    np.testing.assert_allclose([fix.north_m, fix.east_m], truth, atol=1e-6)


def test_least_squares_two_beacons_needs_initial_guess():
    beacons = NODES_NE[:2]
    truth = (100.0, 300.0)
    with pytest.raises(EstimationError, match="2 give a mirror pair"):
        least_squares_fix(beacons, in_plane_ranges(truth, beacons), [1.0, 1.0])
    fix = least_squares_fix(
        beacons, in_plane_ranges(truth, beacons), [1.0, 1.0], initial_ne=(0.0, 250.0)
    )
    np.testing.assert_allclose([fix.north_m, fix.east_m], truth, atol=1e-6)


@pytest.mark.parametrize(
    ("beacons", "ranges", "variances", "match"),
    [
        ([[0.0, 0.0]], [1.0], [1.0], "at least 2"),
        (NODES_NE, [1.0, 2.0], [1.0] * 3, "3 values"),
        (NODES_NE, [1.0, math.nan, 3.0], [1.0] * 3, "non-finite"),
        (NODES_NE, [1.0, 2.0, 3.0], [1.0, 0.0, 1.0], "positive"),
        ([[0.0, 0.0], [100.0, 0.0], [200.0, 0.0]], [150.0, 100.0, 120.0], [1.0] * 3, "collinear"),
    ],
    ids=["one-beacon", "shape", "nan", "zero-variance", "collinear"],
)
def test_least_squares_errors(beacons, ranges, variances, match):
    with pytest.raises(EstimationError, match=match):
        least_squares_fix(beacons, ranges, variances)


def test_bancroft_returns_truth_and_mirror():
    truth = np.array([300.0, 400.0, 200.0])
    deeper, shallower = bancroft_fix(NODES_NED, np.linalg.norm(NODES_NED - truth, axis=1))
    np.testing.assert_allclose(deeper, truth, atol=1e-6)
    np.testing.assert_allclose(shallower, truth * [1.0, 1.0, -1.0], atol=1e-6)
    np.testing.assert_allclose(choose_physical_root((shallower, deeper)), truth, atol=1e-6)
    np.testing.assert_allclose(choose_physical_root((deeper, shallower), -190.0), shallower)


def test_bancroft_beacons_off_one_plane():
    beacons = np.array(
        [[-500.0, 0.0, 20.0], [500.0, 0.0, 21.5], [0.0, 1000.0, 19.0], [100.0, -800.0, 22.0]]
    )
    truth = np.array([120.0, 250.0, 90.0])
    weights = [1.0, 2.0, 0.5, 1.0]
    roots = bancroft_fix(beacons, np.linalg.norm(beacons - truth, axis=1), weights)
    np.testing.assert_allclose(choose_physical_root(roots), truth, atol=1e-6)


def test_bancroft_negative_discriminant_is_clipped():
    # Ranges too short to reach each other's spheres off the plane: a single in-plane point.
    truth = np.array([0.0, 300.0, 0.0])
    ranges = np.linalg.norm(NODES_NED - truth, axis=1) - 5.0
    deeper, shallower = bancroft_fix(NODES_NED, ranges)
    np.testing.assert_allclose(deeper, shallower)
    assert np.all(np.isfinite(deeper)) and abs(deeper[2]) < 1e-9


def test_bancroft_errors():
    with pytest.raises(EstimationError, match="at least 3"):
        bancroft_fix(NODES_NED[:2], [1.0, 2.0])
    collinear = np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [300.0, 0.0, 0.0]])
    with pytest.raises(EstimationError, match="collinear"):
        bancroft_fix(collinear, [200.0, 150.0, 210.0])


def test_figure_of_merit_centre_of_equilateral_triangle():
    # Three beacons 120° apart: HᵀH = (3/2) I, so |Cθ| = (2σ²/3)².
    angles = np.deg2rad([90.0, 210.0, 330.0])
    beacons = 1000.0 * np.column_stack((np.cos(angles), np.sin(angles)))
    variance = 1.023
    assert geometry_figure_of_merit(beacons, (0.0, 0.0), [variance] * 3) == pytest.approx(
        (2.0 * variance / 3.0) ** 2
    )
    north, east = np.meshgrid(np.linspace(-2000, 2000, 41), np.linspace(-2000, 2000, 41))
    grid = figure_of_merit_grid(beacons, north, east, variance)
    assert grid.shape == north.shape
    assert grid[20, 20] == pytest.approx((2.0 * variance / 3.0) ** 2)
    assert np.min(grid) == pytest.approx(grid[20, 20])  # the centre is the optimum (Fig. 4a)
    point = (north[3, 7], east[3, 7])
    expected = np.linalg.det(least_squares_covariance(beacons, point, [variance] * 3))
    assert grid[3, 7] == pytest.approx(expected)


def test_figure_of_merit_singular_points_are_infinite():
    grid = figure_of_merit_grid(NODES_NE, np.array([-500.0, 0.0]), np.array([0.0, -300.0]), 1.0)
    assert grid[0] == math.inf and np.isfinite(grid[1])
    two = figure_of_merit_grid(NODES_NE[:2], 0.0, 0.0, 1.0)  # on the baseline between two nodes
    assert two == math.inf


def measurement(time_s, beacon_id):
    north, east = NODES_NE[beacon_id]
    return RangeMeasurement(time_s, beacon_id, north, east, 700.0, 1.0, 710.0)


def test_group_into_cycles_one_range_per_beacon():
    ranges = [measurement(t, b) for t, b in [(0.5, 0), (4.5, 1), (8.5, 2), (12.5, 0), (16.5, 1)]]
    ranges += [measurement(28.5, 1), measurement(33.0, 2), measurement(48.0, 2)]
    cycles = group_into_cycles(list(reversed(ranges)))
    assert [[m.time_s for m in cycle] for cycle in cycles] == [
        [0.5, 4.5, 8.5],
        [12.5, 16.5],
        [28.5, 33.0],
        [48.0],
    ]


def test_fix_from_ranges_stamps_mean_time():
    truth = np.array([300.0, 400.0])
    ranges = [
        RangeMeasurement(4.0 * i, i, *NODES_NE[i], float(r), 1.0, float(r))
        for i, r in enumerate(in_plane_ranges(truth))
    ]
    fix = fix_from_ranges(ranges)
    assert fix.time_s == pytest.approx(4.0)
    np.testing.assert_allclose([fix.north_m, fix.east_m], truth, atol=1e-6)


@pytest.mark.parametrize("slant", [False, True], ids=["in-plane", "slant"])
@pytest.mark.parametrize("truth", [(0.0, 300.0), (-1500.0, 2500.0)], ids=str)
def test_common_bias_shift_is_how_far_one_bias_on_every_range_moves_the_fix(truth, slant):
    """Inside and outside the nodes, unequal variances, in-plane ranges or round trips to nodes
    1,300 m below: the shift per metre is the fix's own move when 1 cm is added to every range
    (in the plane 1.32 and 1.02 m per m; slant 3.01 and 1.17)."""
    variances = [1.0, 4.0, 0.25]
    depth_m = 1300.0 if slant else 0.0

    def cycle(bias_m):
        ranges = []
        for i, variance in enumerate(variances):
            node = (*NODES_NE[i], depth_m)
            trip = RoundTrip((node, node), ((0.0,) * 3,) * 2, (0.0, 0.0), (0.0, 0.0))
            length = float(np.linalg.norm(np.subtract(node, (*truth, 0.0))))
            ranges.append(
                RangeMeasurement(
                    4.0 * i,
                    i,
                    *NODES_NE[i],
                    length + bias_m,
                    variance,
                    length,
                    round_trip=trip if slant else None,
                )
            )
        return ranges

    def fix(ranges):
        return motion_fix(ranges, 4.0) if slant else fix_from_ranges(ranges)

    at, moved = fix(cycle(0.0)), fix(cycle(0.01))
    shift = common_bias_shift_ne(cycle(0.0), at)
    measured = np.array([moved.north_m - at.north_m, moved.east_m - at.east_m]) / 0.01
    np.testing.assert_allclose(shift, measured, rtol=1e-3, atol=1e-4)
    assert np.linalg.norm(shift) > 0.5


@pytest.mark.parametrize("truth", [(0.0, 300.0), (-1500.0, 2500.0)], ids=str)
def test_common_bias_shift_of_in_plane_ranges_is_for_a_bias_on_their_slant_ranges(truth):
    """In-plane ranges projected from slant ranges to nodes 1,300 m below: the shift per metre
    is the fix's own move when 1 cm is added to every slant range before the projection (each
    in-plane range moves by R3D/R per metre: 2.93 and 1.17 m per m)."""
    variances = [1.0, 4.0, 0.25]
    depth_m = 1300.0

    def cycle(bias_m):
        ranges = []
        for i, variance in enumerate(variances):
            slant = float(np.linalg.norm(np.subtract((*NODES_NE[i], depth_m), (*truth, 0.0))))
            in_plane, _ = in_plane_range(slant + bias_m, 0.0, depth_m, variance)
            ranges.append(
                RangeMeasurement(4.0 * i, i, *NODES_NE[i], in_plane, variance, slant + bias_m)
            )
        return ranges

    at, moved = fix_from_ranges(cycle(0.0)), fix_from_ranges(cycle(0.01))
    shift = common_bias_shift_ne(cycle(0.0), at)
    measured = np.array([moved.north_m - at.north_m, moved.east_m - at.east_m]) / 0.01
    np.testing.assert_allclose(shift, measured, rtol=1e-3, atol=1e-4)
    assert np.linalg.norm(shift) > 1.1


def section_3_3_run(seed=33, duration_s=120.0):
    """Report Sec. 3.3: turning descent from (300, 400) m at 200 m depth, ω = 0.05 rad/s,
    V0 = 2 m/s, descending 0.2 m/s (heading north at t = 0), ranges + U(−2, 2) m, 1 s sampling.
    Returns (truth (n,3), LS errors (n,2), LS NEES, Bancroft errors (n,3), Bancroft NEES)."""
    omega, speed, descent = 0.05, 2.0, 0.2
    t = np.arange(0.0, duration_s, 1.0)
    truth = np.column_stack(
        (
            300.0 + speed / omega * np.sin(omega * t),
            400.0 + speed / omega * (1.0 - np.cos(omega * t)),
            200.0 + descent * t,
        )
    )
    variance = 4.0**2 / 12.0
    rng = np.random.default_rng(seed)
    ls_errors, ls_nees, bancroft_errors, bancroft_nees = [], [], [], []
    initial = None
    for position in truth:
        slant = np.linalg.norm(NODES_NED - position, axis=1) + rng.uniform(-2.0, 2.0, 3)
        projected = [in_plane_range(s, position[2], 0.0, variance) for s in slant]
        fix = least_squares_fix(
            NODES_NE, [r for r, _ in projected], [v for _, v in projected], initial_ne=initial
        )
        initial = (fix.north_m, fix.east_m)  # report Sec. 3.1: previous solution as the guess
        error = np.array(initial) - position[:2]
        ls_errors.append(error)
        ls_nees.append(error @ np.linalg.solve(fix.covariance, error))
        root = choose_physical_root(bancroft_fix(NODES_NED, slant))
        error3 = root - position
        covariance3 = slant_fix_covariance(NODES_NED, root, [variance] * 3)
        bancroft_errors.append(error3)
        bancroft_nees.append(error3 @ np.linalg.solve(covariance3, error3))
    return (
        truth,
        np.array(ls_errors),
        np.array(ls_nees),
        np.array(bancroft_errors),
        np.array(bancroft_nees),
    )


def test_section_3_3_example_errors_match_predicted_covariance():
    truth, ls_errors, ls_nees, bancroft_errors, bancroft_nees = section_3_3_run()
    n = len(truth)
    # Mean NEES inside the 99 % band of chi²(dof·n)/n; fixes inside the 3σ ellipse/ellipsoid.
    ls_band = stats.chi2.ppf([0.005, 0.995], 2 * n) / n
    bancroft_band = stats.chi2.ppf([0.005, 0.995], 3 * n) / n
    assert ls_band[0] < np.mean(ls_nees) < ls_band[1]
    assert bancroft_band[0] < np.mean(bancroft_nees) < bancroft_band[1]
    assert np.mean(ls_nees <= 9.0) >= 0.95
    assert np.mean(bancroft_nees <= stats.chi2.ppf(stats.chi2.cdf(9.0, 2), 3)) >= 0.95
    # Both recover the path to a couple of metres (σ of the noise is 1.15 m).
    assert np.sqrt(np.mean(np.sum(ls_errors**2, axis=1))) < 2.5
    assert np.sqrt(np.mean(np.sum(bancroft_errors[:, :2] ** 2, axis=1))) < 2.5
