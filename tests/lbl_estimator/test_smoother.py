"""RTS smoother: equals the batch Gaussian solution on a linear sub-problem, wraps heading."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lbl_estimator.config import EstimatorConfig
from lbl_estimator.ekf import FilterHistory, FilterState
from lbl_estimator.errors import EstimationError
from lbl_estimator.smoother import rts_smooth
from lbl_estimator.supervisor import TrackSupervisor
from sim.section5 import filter_config, simulate, truth_state


def _run_filter(run, config: EstimatorConfig, skip=lambda _t: False) -> TrackSupervisor:
    items = [(r.time_s, 0, r) for r in run.ranges] + [(a.time_s, 1, a) for a in run.attitude]
    track = TrackSupervisor(config)
    for time_s, kind, item in sorted(items, key=lambda i: i[:2]):
        if skip(time_s):
            continue
        if kind == 0:
            track.add_range(item)
        else:
            track.add_heading(item.time_s, item.heading_rad)
    return track


def test_heading_random_walk_smoothing_equals_batch_gaussian_posterior():
    """Compass-only updates: ψ is a scalar random walk, so RTS must equal the batch solution."""
    rng = np.random.default_rng(11)
    config = filter_config()
    q, r = config.noise.process_noise_psd[2], config.noise.heading_variance_rad2
    m0, p0 = 0.3, 0.01
    initial = FilterState(
        0.0, np.array([0.0, 0.0, m0, 0.3, 0.0, 0.0]), np.diag([1.0, 1, p0, 1, 1, 1])
    )
    track = TrackSupervisor(config, initial)
    times = np.cumsum(rng.uniform(1.0, 6.0, 40))
    readings = m0 + 0.2 * np.sin(times / 30.0) + math.sqrt(r) * rng.standard_normal(40)
    for t, y in zip(times, readings, strict=True):
        assert track.add_heading(float(t), float(y)) is None
    smoothed = rts_smooth(track.history())

    all_times = np.concatenate([[0.0], times])
    cov = p0 + q * np.minimum.outer(all_times, all_times)
    cov_y = cov[:, 1:]
    solve = np.linalg.solve(cov[1:, 1:] + r * np.eye(40), np.column_stack([readings - m0, cov_y.T]))
    mean = m0 + cov_y @ solve[:, 0]
    variance = np.diag(cov - cov_y @ solve[:, 1:])
    np.testing.assert_allclose(smoothed.time_s, all_times)
    np.testing.assert_allclose(smoothed.x[:, 2], mean, atol=1e-10)
    np.testing.assert_allclose(smoothed.P[:, 2, 2], variance, rtol=1e-8)


@pytest.mark.slow
def test_smoother_wraps_heading_through_a_section5_run():
    """The Section 5 turn crosses ±π three times; smoothed heading follows it without 2π jumps."""
    run = simulate(seed=12)
    history = _run_filter(run, filter_config()).history()
    smoothed = rts_smooth(history)
    truth = truth_state(run.config, smoothed.time_s)
    heading_error = np.angle(np.exp(1j * (smoothed.x[:, 2] - truth[:, 2])))
    assert np.abs(heading_error).max() < 0.05
    assert (smoothed.x[:, 2] > -math.pi).all() and (smoothed.x[:, 2] <= math.pi).all()
    crossings = np.abs(np.diff(truth[:, 2])) > math.pi
    assert crossings.sum() >= 3


def test_smoothed_covariance_is_no_larger_and_ends_at_the_filter():
    history = _run_filter(simulate(seed=13), filter_config()).history()
    smoothed = rts_smooth(history)
    np.testing.assert_array_equal(smoothed.x[-1], history.x_post[-1])
    np.testing.assert_array_equal(smoothed.P[-1], history.P_post[-1])
    filtered_var = np.einsum("nii->ni", history.P_post)
    smoothed_var = np.einsum("nii->ni", smoothed.P)
    assert (smoothed_var <= filtered_var * (1 + 1e-9)).all()
    assert (smoothed_var[:100, :2] < 0.7 * filtered_var[:100, :2]).all()
    assert np.linalg.eigvalsh(smoothed.P).min() > 0.0


def test_reinitialisation_starts_an_independent_segment():
    run = simulate(seed=14)
    history = _run_filter(
        run, filter_config({"health": {"max_gap_s": 60.0}}), lambda t: 400.0 < t < 500.0
    ).history()
    split = int(np.flatnonzero(history.kind == "init")[1])
    whole = rts_smooth(history)
    first = rts_smooth(FilterHistory(*(a[:split] for a in history)))
    second = rts_smooth(FilterHistory(*(a[split:] for a in history)))
    np.testing.assert_array_equal(whole.x, np.concatenate([first.x, second.x]))
    np.testing.assert_array_equal(whole.P, np.concatenate([first.P, second.P]))


def test_empty_history_raises():
    empty = TrackSupervisor(filter_config()).history()
    with pytest.raises(EstimationError):
        rts_smooth(empty)
