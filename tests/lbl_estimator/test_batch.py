"""Tests for the batch MAP smoother and its constant-turn kinematics."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.stats import chi2

from lbl_estimator.batch import (
    BatchConfig,
    BatchResult,
    batch_map_smooth,
    block_tridiagonal_marginals,
    build_record,
    initial_from_fixes,
    turn_process_noise,
    turn_transition,
    validate_batch_config,
)
from lbl_estimator.bounds import constant_turn_crb, rmse_bound
from lbl_estimator.errors import ConfigError, EstimationError
from lbl_estimator.static_fix import fix_from_ranges, group_into_cycles
from lbl_estimator.types import AttitudeSample, PositionFix, RangeMeasurement
from sim.section5 import Section5Config, simulate, truth_state


def _fixes(ranges):
    fixes = [
        fix_from_ranges(c) for c in group_into_cycles(ranges) if len({m.beacon_id for m in c}) >= 3
    ]
    return np.array([f.time_s for f in fixes]), np.array([(f.north_m, f.east_m) for f in fixes])


def _with_turn_rate(config: Section5Config, time_s: np.ndarray) -> np.ndarray:
    truth = truth_state(config, time_s)
    return np.column_stack([truth, np.full(len(time_s), config.turn_rate_rps)])


@pytest.mark.parametrize("turn_rate", [math.radians(0.9), 0.0, 1e-7])
def test_turn_transition_reproduces_the_closed_form_truth(turn_rate: float) -> None:
    config = Section5Config(turn_rate_rps=turn_rate, initial_heading_rad=0.4)
    times = np.array([0.7, 4.0, 100.0, 1200.0])
    start = np.tile(_with_turn_rate(config, np.array([0.0]))[0], (len(times), 1))
    propagated, _ = turn_transition(start, times)
    expected = _with_turn_rate(config, times)
    np.testing.assert_allclose(propagated[:, :2], expected[:, :2], atol=1e-9)
    np.testing.assert_allclose(np.cos(propagated[:, 2]), np.cos(expected[:, 2]), atol=1e-12)


@pytest.mark.parametrize("turn_rate", [0.02, 0.0])
def test_turn_transition_jacobian_matches_finite_differences(turn_rate: float) -> None:
    x = np.array([10.0, -5.0, 2.5, 0.3, 0.1, -0.2, turn_rate])
    dt = np.array(6.0)
    _, phi = turn_transition(x, dt)
    eps = 1e-6
    numeric = np.empty((7, 7))
    for j in range(7):
        step = np.zeros(7)
        step[j] = eps
        numeric[:, j] = (turn_transition(x + step, dt)[0] - turn_transition(x - step, dt)[0]) / (
            2 * eps
        )
    np.testing.assert_allclose(phi, numeric, atol=1e-7)


def test_process_noise_of_a_straight_track_is_the_integrated_random_walk() -> None:
    q_position, q_current, dt = 1e-4, 1e-6, 4.0
    x = np.array([[0.0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0]])  # heading north, no turn
    psd = (q_position, 0.0, 0.0, 0.0, q_current, 0.0, 0.0)
    q = turn_process_noise(x, np.array([dt]), psd)[0]
    assert q[0, 0] == pytest.approx(q_position * dt + q_current * dt**3 / 3.0, rel=1e-12)
    assert q[0, 4] == pytest.approx(q_current * dt**2 / 2.0, rel=1e-12)
    assert q[4, 4] == pytest.approx(q_current * dt, rel=1e-12)
    assert np.count_nonzero(np.abs(q) > 1e-15) == 4  # (0,0), (0,4), (4,0), (4,4)


def test_block_tridiagonal_marginals_match_the_dense_inverse() -> None:
    rng = np.random.default_rng(3)
    n, d = 5, 3
    roots = rng.standard_normal((n * d, n * d))
    band = np.abs(np.subtract.outer(np.arange(n * d) // d, np.arange(n * d) // d)) <= 1
    dense = np.where(band, roots @ roots.T, 0.0) + 4.0 * n * d * np.eye(n * d)
    diag = np.array([dense[d * k : d * k + d, d * k : d * k + d] for k in range(n)])
    upper = np.array([dense[d * k : d * k + d, d * k + d : d * k + 2 * d] for k in range(n - 1)])
    inverse = np.linalg.inv(dense)
    expected = np.array([inverse[d * k : d * k + d, d * k : d * k + d] for k in range(n)])
    np.testing.assert_allclose(block_tridiagonal_marginals(diag, upper), expected, atol=1e-12)


def test_build_record_merges_equal_times_and_rejects_non_finite_values() -> None:
    ranges = [
        RangeMeasurement(8.0, 2, 0.0, 1000.0, 900.0, 10.0, 900.0),
        RangeMeasurement(4.0, 1, 1000.0, 0.0, 950.0, 10.0, 1900.0),
    ]
    attitude = [AttitudeSample(4.0, 20.0, 0.1), AttitudeSample(6.0, 20.0, 0.2)]
    record = build_record(ranges, attitude, BatchConfig(range_variance_m2=None))
    np.testing.assert_array_equal(record.time_s, [4.0, 6.0, 8.0])
    np.testing.assert_array_equal(record.range_bias_gain, [1.0, 2.0])  # R3D / R
    np.testing.assert_array_equal(record.range_epoch, [2, 0])
    np.testing.assert_array_equal(record.heading_epoch, [0, 1])
    np.testing.assert_array_equal(record.transducer_offset_ne, np.zeros((2, 2)))
    bad = [*ranges, RangeMeasurement(9.0, 3, 0.0, 0.0, math.nan, 10.0, math.nan)]
    with pytest.raises(EstimationError, match="non-finite range"):
        build_record(bad, attitude)
    with pytest.raises(EstimationError, match="offsets need shape"):
        build_record(ranges, attitude, transducer_offset_ne=np.zeros((3, 2)))
    with pytest.raises(EstimationError, match="non-finite transducer offset"):
        build_record(ranges, attitude, transducer_offset_ne=np.array([[0.0, 1.0], [math.inf, 0.0]]))


def test_config_and_guess_are_validated() -> None:
    with pytest.raises(ConfigError, match="psd"):
        validate_batch_config(BatchConfig(psd=(1e-4,) * 6))
    with pytest.raises(ConfigError, match="prior_std"):
        validate_batch_config(BatchConfig(prior_std=(1.0,) * 6))
    for threshold in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ConfigError, match="robust_threshold_sigma"):
            validate_batch_config(BatchConfig(robust_threshold_sigma=threshold))
    run = simulate(Section5Config(duration_s=60.0), seed=0)
    record = build_record(run.ranges, run.attitude)
    with pytest.raises(EstimationError, match="shape"):
        batch_map_smooth(record, np.zeros((3, 7)))


def test_batch_map_on_section5_is_whitened_and_inside_its_covariance() -> None:
    config = Section5Config()
    run = simulate(config, seed=11)
    record = build_record(run.ranges, run.attitude)
    result = batch_map_smooth(record, initial_from_fixes(record, *_fixes(run.ranges)))
    truth = _with_turn_rate(config, result.time_s)
    errors = result.x - truth
    # Normalised cost ≈ number of measurements (whitened residuals; the truth uses no noise).
    assert 0.85 < result.cost / result.n_measurements < 1.15
    # Constants at the end within 3σ; planar NEES inside its 99.73 % gate at ≥ 99 % of epochs.
    sigma = np.sqrt(np.diagonal(result.P[-1]))
    assert np.all(np.abs(errors[-1, 3:]) < 3.0 * sigma[3:])
    planar = np.einsum("ni,nij,nj->n", errors[:, :2], np.linalg.inv(result.P[:, :2, :2]),
                       errors[:, :2])  # fmt: skip
    assert np.mean(planar < chi2.ppf(0.9973, 2)) > 0.99
    assert np.sqrt(np.mean(np.sum(errors[:, :2] ** 2, axis=1))) < 1.0


@pytest.mark.slow
def test_batch_map_rmse_within_1_3_of_the_true_model_crb() -> None:
    config = Section5Config()
    batch_config = BatchConfig()
    squared, window = [], None
    for seed in range(6):
        run = simulate(config, seed)
        record = build_record(run.ranges, run.attitude, batch_config)
        guess = initial_from_fixes(record, *_fixes(run.ranges))
        result = batch_map_smooth(record, guess, batch_config)
        window = record.time_s >= 180.0
        errors = result.x[window, :2] - truth_state(config, record.time_s[window])[:, :2]
        squared.append(np.mean(np.sum(errors**2, axis=1)))
    truth = _with_turn_rate(config, record.time_s)
    bound = constant_turn_crb(record, truth, np.diag(np.square(batch_config.prior_std)))
    ratio = math.sqrt(np.mean(squared)) / rmse_bound(bound.smoothed, window)
    assert 1.0 < ratio < 1.3


def _variable_turn_record(seed: int):
    """A glider whose turn rate changes sign, through ±π, with a 3-minute gap and lost replies."""
    rng = np.random.default_rng(seed)
    step = 0.05
    t = np.arange(0.0, 1800.0 + step, step)
    omega = np.radians(1.2) * np.sin(2.0 * np.pi * t / 900.0)
    psi = 3.0 + np.concatenate([[0.0], np.cumsum(0.5 * (omega[1:] + omega[:-1]) * step)])
    speed, current = 0.3, np.array([0.1, -0.2])
    velocity = speed * np.column_stack([np.cos(psi), np.sin(psi)]) + current
    position = np.concatenate(
        [[[0.0, 0.0]], np.cumsum(0.5 * (velocity[1:] + velocity[:-1]) * step, axis=0)]
    )
    beacons = np.array([[1000.0, 0.0], [-500.0, 866.0], [-500.0, -866.0]])
    ranges, attitude = [], []
    for k, ping_time in enumerate(np.arange(0.0, 1800.0, 4.0)):
        if 600.0 <= ping_time < 780.0 or rng.uniform() < 0.2:
            continue  # gap and missing replies
        i = round((ping_time + 0.7) / step)
        beacon = beacons[k % 3]
        true_range = float(np.hypot(*(position[i] - beacon)))
        measured = true_range + math.sqrt(10.0) * rng.standard_normal()
        ranges.append(RangeMeasurement(t[i], k % 3 + 1, *beacon, measured, 10.0, measured))
    for compass_time in np.arange(0.0, 1800.0, 4.0):
        i = round(compass_time / step)
        noisy = psi[i] + math.sqrt(7.6e-5) * rng.standard_normal()
        attitude.append(AttitudeSample(t[i], 20.0, float(np.angle(np.exp(1j * noisy)))))
    return ranges, attitude, (t, position, omega)


def test_batch_map_follows_a_variable_turn_with_gaps() -> None:
    ranges, attitude, (t, position, omega) = _variable_turn_record(seed=5)
    # ω changes by up to 1.5e-4 rad/s²: its random walk needs a density near 1e-7 rad²/s³
    # (the default 1e-10 suits steady turns; with it the cost would be ~3× the measurements).
    config = BatchConfig(psd=(1e-4, 1e-4, 1e-7, 1e-8, 1e-8, 1e-8, 1e-7))
    record = build_record(ranges, attitude, config)
    fix_time, fix_ne = _fixes(ranges)
    result = batch_map_smooth(record, initial_from_fixes(record, fix_time, fix_ne), config)
    truth_ne = np.column_stack([np.interp(result.time_s, t, position[:, i]) for i in (0, 1)])
    rmse = np.sqrt(np.mean(np.sum((result.x[:, :2] - truth_ne) ** 2, axis=1)))
    fix_truth = np.column_stack([np.interp(fix_time, t, position[:, i]) for i in (0, 1)])
    fix_rmse = np.sqrt(np.mean(np.sum((fix_ne - fix_truth) ** 2, axis=1)))
    assert rmse < 0.4 * fix_rmse
    assert rmse < 1.5
    assert 0.8 < result.cost / result.n_measurements < 1.2
    np.testing.assert_allclose(result.x[:, 3:6].mean(axis=0), [0.3, 0.1, -0.2], atol=0.01)
    true_omega = np.interp(result.time_s, t, omega)
    assert np.sqrt(np.mean((result.x[:, 6] - true_omega) ** 2)) < np.radians(0.15)


BIAS_STD_M = 1.0
BIAS_TIME_S = 300.0


def _record_with_a_correlated_range_error(seed: int) -> tuple[list, list, np.ndarray]:
    """A 2-hour Section 5 record (0.3 m white range noise) whose ranges all carry one
    first-order Gauss-Markov error of BIAS_STD_M and BIAS_TIME_S; with that error, m."""
    run = simulate(Section5Config(duration_s=7200.0, range_variance_m2=0.09), seed=seed)
    rng = np.random.default_rng(seed + 100)
    bias, last_s, ranges, biases = BIAS_STD_M * rng.standard_normal(), None, [], []
    for m in run.ranges:
        if last_s is not None:
            a = math.exp(-(m.time_s - last_s) / BIAS_TIME_S)
            bias = a * bias + BIAS_STD_M * math.sqrt(1.0 - a * a) * rng.standard_normal()
        last_s = m.time_s
        biases.append(bias)
        ranges.append(
            dataclasses.replace(m, range_m=m.range_m + bias, slant_range_m=m.slant_range_m + bias)
        )
    return ranges, list(run.attitude), np.array(biases)


def _planar_nees(config: BatchConfig, seeds: range) -> tuple[np.ndarray, np.ndarray]:
    """Planar NEES at every epoch of the records of ``seeds``, and the bias's normalised error
    at every range (zeros without a bias state)."""
    nees, bias_errors = [], []
    for seed in seeds:
        ranges, attitude, biases = _record_with_a_correlated_range_error(seed)
        record = build_record(ranges, attitude, config)
        result = batch_map_smooth(record, initial_from_fixes(record, *_fixes(ranges)), config)
        errors = result.x[:, :2] - truth_state(Section5Config(), result.time_s)[:, :2]
        nees.append(np.einsum("ni,nij,nj->n", errors, np.linalg.inv(result.P[:, :2, :2]), errors))
        spread = np.sqrt(result.range_bias_variance_m2[record.range_epoch])
        bias_errors.append(
            (result.range_bias_m[record.range_epoch] - biases) / np.where(spread > 0, spread, 1)
        )
    return np.concatenate(nees), np.concatenate(bias_errors)


@pytest.mark.slow  # six batch solves of 2 h records
def test_a_correlated_range_error_is_carried_by_the_bias_state_and_the_covariance_holds() -> None:
    """With the Gauss-Markov bias state, the planar NEES over three 2 h records has its χ²(2)
    mean (2) within [1, 3] and 90-100 % of the epochs inside the 95 % ellipse, and the bias's
    own normalised error has unit spread; treating the same error as white noise of the same
    marginal variance (what the smoother did before it had the state) claims far too much."""
    seeds = range(3)
    honest = BatchConfig(
        range_variance_m2=0.09, range_bias_std_m=BIAS_STD_M, range_bias_time_s=BIAS_TIME_S
    )
    nees, bias_errors = _planar_nees(honest, seeds)
    assert 1.0 < nees.mean() < 3.0
    assert 0.90 <= np.mean(nees < chi2.ppf(0.95, 2)) <= 1.0
    assert 0.6 < bias_errors.std() < 1.5
    white, _ = _planar_nees(BatchConfig(range_variance_m2=0.09 + BIAS_STD_M**2), seeds)
    assert white.mean() > 10.0
    assert np.mean(white < chi2.ppf(0.95, 2)) < 0.6


PLAIN = BatchConfig(robust_threshold_sigma=None)


def _with_multipath(ranges: list, seed: int) -> tuple[list, np.ndarray]:
    """``ranges`` with 5 % of them long by 5-50 m (multipath: a reflected path is longer), and
    the mask of those. With σ = √10 m the lengths are 1.6-16 σ; those below 3σ (9.5 m) pass
    any 3σ innovation gate, whose innovation spread is at least the range's own."""
    rng = np.random.default_rng(seed + 1000)
    hit = rng.uniform(size=len(ranges)) < 0.05
    extra = np.where(hit, rng.uniform(5.0, 50.0, size=len(ranges)), 0.0)
    longer = [
        dataclasses.replace(m, range_m=m.range_m + e, slant_range_m=m.slant_range_m + e)
        for m, e in zip(ranges, extra.tolist(), strict=True)
    ]
    return longer, hit


def _solve(ranges: list, attitude: list, config: BatchConfig):
    record = build_record(ranges, attitude, config)
    return batch_map_smooth(record, initial_from_fixes(record, *_fixes(ranges)), config)


def _squared_errors(result) -> np.ndarray:
    truth = truth_state(Section5Config(), result.time_s)[:, :2]
    return np.sum((result.x[:, :2] - truth) ** 2, axis=1)


def test_the_robust_loss_leaves_a_clean_record_as_least_squares_has_it() -> None:
    """Gaussian ranges: the few beyond 3σ are barely down-weighted; track and covariance stay
    those of plain least squares to a small fraction of their σ."""
    run = simulate(Section5Config(), seed=4)
    robust = _solve(run.ranges, run.attitude, BatchConfig())
    plain = _solve(run.ranges, run.attitude, PLAIN)
    assert np.all(plain.range_weight == 1.0)
    assert np.mean(robust.range_weight < 1.0) < 0.01
    sigma = np.sqrt(np.einsum("nii->ni", plain.P[:, :2, :2]))
    assert np.max(np.abs(robust.x[:, :2] - plain.x[:, :2]) / sigma) < 0.1
    change = (robust.P[:, :2, :2] - plain.P[:, :2, :2]) / (sigma[:, :, None] * sigma[:, None, :])
    assert np.max(np.abs(change)) < 0.05


@pytest.mark.slow  # nine batch solves of 2 h records
def test_the_robust_loss_gives_multipath_ranges_next_to_no_weight() -> None:
    """Three 2 h Section 5 records with 5 % of the ranges long by 5-50 m: the robust batch's
    RMSE stays near the clean records' and far below plain least squares', its covariance
    near its χ²(2) mean (2) where least squares' claims far too much, and the ranges more than
    30 m long (over 9σ) keep less than a fifth of their weight (a tenth on average)."""
    squared = {"clean": [], "robust": [], "plain": []}
    nees = {"robust": [], "plain": []}
    for seed in range(3):
        run = simulate(Section5Config(duration_s=7200.0), seed=seed)
        ranges, hit = _with_multipath(run.ranges, seed)
        squared["clean"].append(_squared_errors(_solve(run.ranges, run.attitude, BatchConfig())))
        for name, config in (("robust", BatchConfig()), ("plain", PLAIN)):
            result = _solve(ranges, run.attitude, config)
            squared[name].append(_squared_errors(result))
            e = result.x[:, :2] - truth_state(Section5Config(), result.time_s)[:, :2]
            nees[name].append(np.einsum("ni,nij,nj->n", e, np.linalg.inv(result.P[:, :2, :2]), e))
            if name == "robust":
                extra = np.array(
                    [a.range_m - b.range_m for a, b in zip(ranges, run.ranges, strict=True)]
                )
                far = result.range_weight[extra > 30.0]
                assert np.all(far < 0.2) and np.mean(far) < 0.1
                assert np.mean(result.range_weight[~hit] == 1.0) > 0.99
    rmse = {name: math.sqrt(np.mean(np.concatenate(v))) for name, v in squared.items()}
    assert rmse["robust"] < 1.25 * rmse["clean"]
    assert rmse["plain"] > 2.0 * rmse["robust"]
    assert np.mean(np.concatenate(nees["robust"])) < 4.0
    assert np.mean(np.concatenate(nees["plain"])) > 10.0


def test_a_known_transducer_offset_in_the_range_model_gives_the_reference_point_s_path() -> None:
    """Ranges from a transducer 2 m ahead of and 1 m beside the point the state follows, swaying
    ±1 m: given each range's offset, the batch's path is the point's, as good as from ranges
    of the point itself (same noise); without it the path is metres off."""
    config = Section5Config(duration_s=3600.0)
    run = simulate(config, seed=2)
    time_s = np.array([m.time_s for m in run.ranges])
    offset = np.column_stack([2.0 + np.sin(2.0 * np.pi * time_s / 8.0), np.full_like(time_s, -1.0)])
    point = truth_state(config, time_s)[:, :2]
    ranges = []
    for m, p, o in zip(run.ranges, point, offset, strict=True):
        beacon = np.array([m.beacon_north_m, m.beacon_east_m])
        noise = m.range_m - float(np.hypot(*(p - beacon)))
        measured = float(np.hypot(*(p + o - beacon))) + noise
        ranges.append(dataclasses.replace(m, range_m=measured, slant_range_m=measured))
    reference = math.sqrt(np.mean(_squared_errors(_solve(run.ranges, run.attitude, PLAIN))))
    record = build_record(ranges, run.attitude, PLAIN, transducer_offset_ne=offset)
    fixes = _fixes(run.ranges)  # the point's own fixes start both solves alike
    with_offset = batch_map_smooth(record, initial_from_fixes(record, *fixes), PLAIN)
    record = build_record(ranges, run.attitude, PLAIN)
    without = batch_map_smooth(record, initial_from_fixes(record, *fixes), PLAIN)
    assert math.sqrt(np.mean(_squared_errors(with_offset))) < 1.05 * reference
    assert math.sqrt(np.mean(_squared_errors(without))) > 1.5


SURFACE_FIX_SIGMA_M = 3.0
DIVES_S = ((0.0, 600.0), (900.0, 1500.0))  # at the surface in between


def _surfacing_record(seed: int) -> tuple[list, list, list[PositionFix], tuple[np.ndarray, ...]]:
    """A glider day in miniature: it flies (0.3 m/s, turning slowly) in DIVES_S, ranged by three
    beacons, and between them drifts at the surface with the current, silent but for four GPS
    fixes (SURFACE_FIX_SIGMA_M per axis). Ranges, compass, fixes, and (time, position) truth."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 1500.5, 0.5)
    diving = np.zeros(len(t), dtype=bool)
    for start, end in DIVES_S:
        diving |= (t >= start) & (t <= end)
    psi = 0.4 + 0.002 * t
    speed = np.where(diving, 0.3, 0.0)
    velocity = speed[:, None] * np.column_stack([np.cos(psi), np.sin(psi)]) + [0.05, -0.03]
    position = np.concatenate([[[0.0, 0.0]], np.cumsum(0.5 * (velocity[1:] + velocity[:-1]), 0)])
    position *= 0.5
    beacons = np.array([[0.0, 1000.0], [1000.0, 0.0], [-800.0, -600.0]])
    ranges, attitude = [], []
    for k, i in enumerate(range(0, len(t), 8)):  # a ping every 4 s, under water only
        if diving[i]:
            beacon = beacons[k % 3]
            measured = float(np.hypot(*(position[i] - beacon))) + rng.standard_normal()
            ranges.append(RangeMeasurement(t[i], k % 3 + 1, *beacon, measured, 1.0, measured))
            noisy = psi[i] + math.sqrt(7.6e-5) * rng.standard_normal()
            attitude.append(AttitudeSample(t[i], 20.0, float(np.angle(np.exp(1j * noisy)))))
    fixes = []
    for fix_time in (620.0, 700.0, 800.0, 880.0):
        i = round(fix_time / 0.5)
        north, east = position[i] + SURFACE_FIX_SIGMA_M * rng.standard_normal(2)
        fixes.append(PositionFix(fix_time, float(north), float(east), SURFACE_FIX_SIGMA_M**2))
    return ranges, attitude, fixes, (t, position)


def test_at_the_surface_the_batch_takes_the_gps_fixes_and_does_not_fly() -> None:
    """As the filter does (supervisor add_position, add_surfacing): the surface GPS fixes
    measure the position, and between the dives the glider drifts with the current."""
    ranges, attitude, fixes, (t, position) = _surfacing_record(seed=4)
    config = BatchConfig(range_variance_m2=None)
    fix_time = np.array([f.time_s for f in fixes])
    true_at_fixes = np.column_stack([np.interp(fix_time, t, position[:, i]) for i in (0, 1)])

    def solve(**glider) -> tuple[BatchResult, np.ndarray, np.ndarray]:
        """The batch's result, its error at the fixes' times and over its epochs, m."""
        record = build_record(ranges, attitude, config, **glider)
        result = batch_map_smooth(record, initial_from_fixes(record, *_fixes(ranges)), config)
        at_fixes = [np.interp(fix_time, result.time_s, result.x[:, i]) for i in (0, 1)]
        truth = np.column_stack([np.interp(result.time_s, t, position[:, i]) for i in (0, 1)])
        return (
            result,
            np.hypot(*(np.column_stack(at_fixes) - true_at_fixes).T),
            np.hypot(*(result.x[:, :2] - truth).T),
        )

    result, at_fixes_m, error_m = solve(position_fixes=fixes, dive_spans_s=DIVES_S)
    assert np.all(np.isin(fix_time, result.time_s))
    assert np.all(at_fixes_m < SURFACE_FIX_SIGMA_M)  # within the fixes' noise per axis
    surface = (result.time_s > DIVES_S[0][1]) & (result.time_s < DIVES_S[1][0])
    assert np.all(np.abs(result.x[surface, 3]) < 0.05)  # it does not fly there
    assert np.sqrt(np.mean(error_m**2)) < 1.5
    _, flying_on_m, flying_on_error_m = solve()  # ranges and compass alone: 8.8-31 m off
    assert np.all(flying_on_m > SURFACE_FIX_SIGMA_M)
    assert np.sqrt(np.mean(flying_on_error_m**2)) > 10.0 * np.sqrt(np.mean(error_m**2))


@pytest.mark.parametrize(
    "fix", [PositionFix(5.0, math.nan, 0.0, 9.0), PositionFix(5.0, 0.0, 0.0, 0.0)]
)
def test_build_record_rejects_a_bad_position_fix(fix: PositionFix) -> None:
    ranges = [RangeMeasurement(4.0, 1, 1000.0, 0.0, 950.0, 10.0, 950.0)]
    with pytest.raises(EstimationError, match="position fix"):
        build_record(ranges, [AttitudeSample(4.0, 20.0, 0.1)], position_fixes=[fix])
