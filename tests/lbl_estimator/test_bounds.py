"""Tests for the Cramér–Rao bounds and the NEES statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lbl_estimator.batch import BatchConfig, build_record
from lbl_estimator.bounds import (
    chi2_band,
    constant_turn_crb,
    nees,
    posterior_crb,
    random_walk_crb,
    rmse_bound,
)
from lbl_estimator.errors import EstimationError
from sim.section5 import Section5Config, simulate, truth_state


def test_static_position_bound_is_the_hand_computed_one() -> None:
    # Glider at the origin, beacons north, east and south: unit vectors (−1,0), (0,−1), (1,0).
    sigma2, n_epochs = 10.0, 50
    h = np.array([[-1.0, 0.0], [0.0, -1.0], [1.0, 0.0]])
    transitions = np.broadcast_to(np.eye(2), (n_epochs, 2, 2))
    process = np.zeros((n_epochs, 2, 2))
    filtered, smoothed = posterior_crb(
        transitions,
        process,
        [h] * n_epochs,
        [np.full(3, sigma2)] * n_epochs,
        prior_covariance=1e12 * np.eye(2),
    )
    # (HᵀV⁻¹H)⁻¹ / N = diag(σ²/2, σ²) / N.
    expected = np.diag([sigma2 / 2.0, sigma2]) / n_epochs
    np.testing.assert_allclose(filtered[-1], expected, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(smoothed, np.broadcast_to(expected, smoothed.shape), rtol=1e-6)
    np.testing.assert_allclose(filtered[0], expected * n_epochs, rtol=1e-6)
    assert rmse_bound(smoothed) == pytest.approx(math.sqrt(1.5 * sigma2 / n_epochs), rel=1e-6)


def _batch_information(transitions, process, jacobians, variances, prior, *, last):
    """Fisher information of the stacked states x_0..x_last, measurements up to ``last``."""
    d = prior.shape[0]
    size = d * (last + 1)
    info = np.zeros((size, size))
    info[:d, :d] += np.linalg.inv(prior)
    for k in range(last + 1):
        block = slice(d * k, d * (k + 1))
        info[block, block] += jacobians[k].T @ np.diag(1.0 / variances[k]) @ jacobians[k]
        if k > 0:
            # Residual x_k − Φ_k x_{k−1}: Jacobian [−Φ_k, I] on (x_{k−1}, x_k).
            g = np.zeros((d, size))
            g[:, d * (k - 1) : d * k] = -transitions[k]
            g[:, block] = np.eye(d)
            info += g.T @ np.linalg.inv(process[k]) @ g
    return info


def test_pcrb_recursion_matches_the_batch_fisher_information() -> None:
    rng = np.random.default_rng(7)
    n, d = 6, 3
    transitions = np.eye(d) + 0.3 * rng.standard_normal((n, d, d))
    roots = 0.4 * rng.standard_normal((n, d, d))
    process = roots @ np.swapaxes(roots, 1, 2) + 0.05 * np.eye(d)
    jacobians = [rng.standard_normal((1 + k % 2, d)) for k in range(n)]
    variances = [rng.uniform(0.5, 2.0, size=len(h)) for h in jacobians]
    prior = np.diag([2.0, 1.0, 3.0])

    filtered, smoothed = posterior_crb(transitions, process, jacobians, variances, prior)

    full = np.linalg.inv(
        _batch_information(transitions, process, jacobians, variances, prior, last=n - 1)
    )
    for k in range(n):
        np.testing.assert_allclose(smoothed[k], full[d * k : d * (k + 1), d * k : d * (k + 1)],
                                   rtol=1e-9, atol=1e-12)  # fmt: skip
        partial = np.linalg.inv(
            _batch_information(transitions, process, jacobians, variances, prior, last=k)
        )
        np.testing.assert_allclose(filtered[k], partial[-d:, -d:], rtol=1e-9, atol=1e-12)


def _short_section5() -> tuple:
    config = Section5Config(duration_s=240.0)
    run = simulate(config, seed=0)
    record = build_record(run.ranges, run.attitude, BatchConfig())
    truth = np.column_stack(
        [truth_state(config, record.time_s), np.full(len(record.time_s), config.turn_rate_rps)]
    )
    return record, truth


def test_constant_turn_crb_equals_the_recursion_without_process_noise() -> None:
    record, truth = _short_section5()
    prior = np.diag(np.square([10.0, 10.0, 0.1, 0.1, 0.2, 0.2, 0.02]))
    direct = constant_turn_crb(record, truth, prior)
    recursion = random_walk_crb(record, truth, (0.0,) * 7, prior, turn_rate_state=True)
    np.testing.assert_allclose(direct.smoothed, recursion.smoothed, rtol=1e-6, atol=1e-10)
    np.testing.assert_allclose(direct.filtered, recursion.filtered, rtol=1e-6, atol=1e-10)


def test_random_walks_only_loosen_the_bound() -> None:
    record, truth = _short_section5()
    prior = np.diag(np.square([10.0, 10.0, 0.1, 0.1, 0.2, 0.2, 0.02]))
    constant = rmse_bound(constant_turn_crb(record, truth, prior).smoothed)
    small = rmse_bound(random_walk_crb(record, truth, (1e-8,) * 7, prior, True).smoothed)
    report = random_walk_crb(
        record, truth, (0.0, 0.0, 7.6e-5, 1e-6, 1e-6, 1e-6), prior[:6, :6], False
    )
    assert report.smoothed.shape == (len(record.time_s), 6, 6)
    assert constant < small < rmse_bound(report.smoothed)
    # Filtering never beats smoothing.
    assert rmse_bound(report.filtered) > rmse_bound(report.smoothed)


def test_random_walk_crb_rejects_a_wrong_truth_shape() -> None:
    record, truth = _short_section5()
    with pytest.raises(EstimationError):
        random_walk_crb(record, truth[:, :6], (0.0,) * 7, np.eye(7), True)


def test_nees_of_known_errors() -> None:
    errors = np.array([[1.0, 2.0], [0.0, 3.0]])
    covariances = np.array([np.diag([1.0, 4.0]), np.array([[2.0, 1.0], [1.0, 2.0]])])
    # Second: eᵀ P⁻¹ e with P⁻¹ = [[2, −1], [−1, 2]] / 3 → 9·2/3 = 6.
    np.testing.assert_allclose(nees(errors, covariances), [2.0, 6.0])


def test_chi2_band_numbers() -> None:
    assert chi2_band(2, 1) == pytest.approx((0.050636, 7.377759), rel=1e-5)
    # M = 20 runs of χ²(2): chi2.ppf([0.025, 0.975], 40) / 20.
    assert chi2_band(2, 20) == pytest.approx((24.433 / 20, 59.342 / 20), rel=1e-4)
    low, high = chi2_band(6, 50, probability=0.99)
    assert low < 6.0 < high
    with pytest.raises(EstimationError):
        chi2_band(0, 10)
