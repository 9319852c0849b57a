"""Hybrid EKF: exact discretisation against eqs. 17-18 integrated, updates, gate, ordering."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from lbl_estimator import ekf
from lbl_estimator.config import EstimatorConfig, RangeBias
from lbl_estimator.ekf import FilterState
from lbl_estimator.errors import ConfigError, EstimationError
from lbl_estimator.supervisor import TrackSupervisor
from lbl_estimator.types import MotionModel, RangeMeasurement, Rejection
from sim.section5 import Section5Config, filter_config, simulate, truth_state

# --- reference: eqs. 17-19 integrated numerically (test only) --------------------------------


def _f(x: np.ndarray, turn_rate: float) -> np.ndarray:
    """Eqs. 8-13 (and ω̇ = 0 for the 7-state model)."""
    dx = np.zeros_like(x)
    dx[0] = x[3] * math.cos(x[2]) + x[4]
    dx[1] = x[3] * math.sin(x[2]) + x[5]
    dx[2] = x[6] if len(x) == 7 else turn_rate
    return dx


def _a(x: np.ndarray) -> np.ndarray:
    """Eq. 19 (with ∂ψ̇/∂ω = 1 for the 7-state model)."""
    a = np.zeros((len(x), len(x)))
    a[0, 2], a[0, 3], a[0, 4] = -x[3] * math.sin(x[2]), math.cos(x[2]), 1.0
    a[1, 2], a[1, 3], a[1, 5] = x[3] * math.cos(x[2]), math.sin(x[2]), 1.0
    if len(x) == 7:
        a[2, 6] = 1.0
    return a


def _riccati_rhs(x: np.ndarray, P: np.ndarray, w: np.ndarray, u: float):
    a = _a(x)
    return _f(x, u), a @ P + P @ a.T + w


def _rk4_predict(
    state: FilterState, time_s: float, w: np.ndarray, u: float, step_s: float = 0.05
) -> FilterState:
    """Eqs. 17-18 by classical RK4 in steps of at most ``step_s``."""
    dt = time_s - state.time_s
    n = max(1, math.ceil(dt / step_s))
    h = dt / n
    x, P = state.x.copy(), state.P.copy()
    for _ in range(n):
        k1 = _riccati_rhs(x, P, w, u)
        k2 = _riccati_rhs(x + 0.5 * h * k1[0], P + 0.5 * h * k1[1], w, u)
        k3 = _riccati_rhs(x + 0.5 * h * k2[0], P + 0.5 * h * k2[1], w, u)
        k4 = _riccati_rhs(x + h * k3[0], P + h * k3[1], w, u)
        x = x + h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        P = P + h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    x[2] = ekf.wrap_angle(x[2])
    return FilterState(time_s, x, P)


def _w_diag(config: EstimatorConfig) -> np.ndarray:
    psd = list(config.noise.process_noise_psd)
    if config.motion_model is MotionModel.TURN_RATE_STATE:
        psd.append(config.noise.turn_rate_psd)
    return np.diag(psd)


def _events(run):
    items = [(r.time_s, 0, r) for r in run.ranges] + [(a.time_s, 1, a) for a in run.attitude]
    return sorted(items, key=lambda item: item[:2])


def _run_filter(run, config: EstimatorConfig) -> TrackSupervisor:
    track = TrackSupervisor(config)
    for _, kind, item in _events(run):
        if kind == 0:
            track.add_range(item)
        else:
            track.add_heading(item.time_s, item.heading_rad)
    return track


def _random_state(rng: np.random.Generator, dim: int) -> FilterState:
    x = np.array([120.0, -40.0, 3.0, 0.3, 0.1, -0.2, 0.03][:dim])
    root = rng.standard_normal((dim, dim)) * 0.1
    return FilterState(5.0, x, root @ root.T + 0.01 * np.eye(dim))


MODELS = [MotionModel.REPORT, MotionModel.TURN_RATE_STATE]


# --- exact discretisation --------------------------------------------------------------------


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
@pytest.mark.parametrize("turn_rate", [0.0, 1e-9, 0.05], ids=["straight", "tiny", "turning"])
def test_predict_matches_tightly_integrated_riccati_ode(model, turn_rate):
    """One long interval (60 s, up to 3 rad of turn: several panels) against eqs. 17-18."""
    rng = np.random.default_rng(1)
    config = filter_config({"motion_model": model, "noise": {"turn_rate_psd": 1e-6}})
    state = _random_state(rng, ekf.state_dimension(model))
    if model is MotionModel.TURN_RATE_STATE:
        state.x[6] = turn_rate
    w = _w_diag(config)
    d = len(state.x)

    def rhs(_t, y):
        dx, dP = _riccati_rhs(y[:d], y[d:].reshape(d, d), w, turn_rate)
        return np.concatenate([dx, dP.ravel()])

    y0 = np.concatenate([state.x, state.P.ravel()])
    sol = solve_ivp(rhs, (0.0, 60.0), y0, method="DOP853", rtol=1e-12, atol=1e-13)
    x_ref, P_ref = sol.y[:d, -1], sol.y[d:, -1].reshape(d, d)

    predicted, _ = ekf.predict(state, state.time_s + 60.0, config.noise, turn_rate_rps=turn_rate)
    assert np.abs(predicted.x[:2] - x_ref[:2]).max() < 1e-8
    assert ekf.wrap_angle(predicted.x[2] - x_ref[2]) == pytest.approx(0.0, abs=1e-11)
    scale = np.sqrt(np.outer(np.diag(P_ref), np.diag(P_ref)))
    assert np.abs(predicted.P - P_ref).max() / scale.max() < 1e-9
    assert np.abs((predicted.P - P_ref) / scale).max() < 1e-8


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_transition_is_the_jacobian_of_the_flow(model):
    rng = np.random.default_rng(2)
    noise = filter_config().noise
    state = _random_state(rng, ekf.state_dimension(model))
    _, phi = ekf.predict(state, state.time_s + 7.0, noise, turn_rate_rps=0.02)
    eps = 1e-6
    for j in range(len(state.x)):
        step = np.zeros(len(state.x))
        step[j] = eps
        up, _ = ekf.predict(state._replace(x=state.x + step), 12.0, noise, 0.02)
        down, _ = ekf.predict(state._replace(x=state.x - step), 12.0, noise, 0.02)
        column = (up.x - down.x) / (2 * eps)
        np.testing.assert_allclose(phi[:, j], column, atol=1e-7)


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_exact_filter_equals_fine_step_integration_over_a_section5_run(model):
    """Same updates, propagation by RK4 at 50 ms: every posterior agrees (1 mm, 0.1 %)."""
    config = filter_config({"motion_model": model})
    run = simulate(seed=3)
    track = _run_filter(run, config)
    history = track.history()
    w = _w_diag(config)

    state = FilterState(history.time_s[0], history.x_post[0], history.P_post[0])
    posteriors = [state]
    for time_s, kind, item in _events(run):
        if time_s <= history.time_s[0]:
            continue
        prior = _rk4_predict(state, time_s, w, 0.0)
        if kind == 0:
            result = ekf.update_range(prior, item, ekf.gate_threshold(0.9973))
        else:
            result = ekf.update_heading(prior, item.heading_rad, 7.6e-5)
        if result.accepted:
            state = result.state
            posteriors.append(state)

    assert len(posteriors) == len(history.time_s) > 550
    x_ref = np.array([s.x for s in posteriors])
    P_ref = np.array([s.P for s in posteriors])
    assert np.abs(history.x_post[:, :2] - x_ref[:, :2]).max() < 1e-3
    diag = np.sqrt(np.einsum("nii->ni", P_ref))
    relative = np.abs(history.P_post - P_ref) / (diag[:, :, None] * diag[:, None, :])
    assert relative.max() < 1e-3


def test_series_coefficients_match_closed_forms():
    """z(0) and ∫|z|² against their closed forms away from θ = 0."""
    for theta in (0.1, 0.3, 0.5, -0.45):
        values = ekf._series_values(theta)
        z0 = (np.exp(1j * theta) - 1.0) / (1j * theta)
        assert abs(values[ekf._Z0] - z0) < 1e-14
        za = 2.0 * (theta - math.sin(theta)) / theta**3
        assert abs(values[ekf._ZA] - za) < 1e-13


# --- updates ---------------------------------------------------------------------------------


def test_heading_update_wraps_innovation_and_state_across_pi():
    config = filter_config()
    x = np.array([0.0, 0.0, math.pi - 0.01, 0.3, 0.0, 0.0])
    state = FilterState(0.0, x, np.diag([1.0, 1.0, 0.01, 0.01, 0.01, 0.01]))
    result = ekf.update_heading(state, -math.pi + 0.03, config.noise.heading_variance_rad2)
    assert result.innovation == pytest.approx(0.04)
    assert result.accepted
    heading = result.state.x[2]
    assert -math.pi < heading <= math.pi
    assert heading < -math.pi + 0.03  # moved across the cut towards the reading
    # the prediction crosses the cut too and stays wrapped
    turned, _ = ekf.predict(state, 10.0, config.noise, turn_rate_rps=0.01)
    assert turned.x[2] == pytest.approx(-math.pi + 0.09)


def test_range_update_equals_joseph_form():
    rng = np.random.default_rng(4)
    state = _random_state(rng, 6)
    m = RangeMeasurement(5.0, 1, 1000.0, 0.0, 880.0, 10.0, 880.0)
    result = ekf.update_range(state, m)  # no gate
    h = np.zeros(6)
    delta = state.x[:2] - (1000.0, 0.0)
    h[:2] = delta / np.hypot(*delta)
    b = state.P @ h
    gain = b / (h @ b + 10.0)
    a = np.eye(6) - np.outer(gain, h)
    expected = a @ state.P @ a.T + 10.0 * np.outer(gain, gain)
    np.testing.assert_allclose(result.state.P, expected, atol=1e-12)
    np.testing.assert_allclose(result.state.x, state.x + gain * (880.0 - np.hypot(*delta)))
    assert result.innovation == pytest.approx(880.0 - np.hypot(*delta))


def test_in_plane_range_update_carries_the_slant_range_bias():
    """With a range bias state an in-plane range predicts sqrt((R3D + b)² − δz²), δz² from its
    own slant and in-plane ranges, and H is that prediction's gradient (central differences);
    without a bias in the layout the update is the plain in-plane one."""
    rng = np.random.default_rng(6)
    plain = _random_state(rng, 6)
    x = np.append(plain.x, 1.5)  # N, E, ψ, Va, Vx, Vy, bias
    state = FilterState(5.0, x, np.eye(7) + 0.05 * np.ones((7, 7)))
    depth_difference = 300.0
    in_plane = 880.0
    m = RangeMeasurement(5.0, 1, 1000.0, 0.0, in_plane, 10.0, math.hypot(in_plane, 300.0))
    layout = ekf.StateLayout(MotionModel.REPORT, bias=RangeBias.COMMON)

    def predicted(xs: np.ndarray) -> float:
        slant = math.hypot(math.hypot(xs[0] - 1000.0, xs[1]), depth_difference) + xs[6]
        return math.sqrt(slant**2 - depth_difference**2)

    result = ekf.update_range(state, m, layout=layout)
    assert result.innovation == pytest.approx(in_plane - predicted(x), abs=1e-9)
    step = 1e-4
    gradient = [
        (predicted(x + step * np.eye(7)[k]) - predicted(x - step * np.eye(7)[k])) / (2 * step)
        for k in range(7)
    ]
    np.testing.assert_allclose(result.h_row, gradient, atol=1e-8)
    assert result.h_row[6] > 1.0  # a slant metre is more than an in-plane metre
    without = ekf.update_range(state, m, layout=ekf.StateLayout(MotionModel.REPORT))
    assert without.innovation == pytest.approx(in_plane - np.hypot(x[0] - 1000.0, x[1]))
    assert without.h_row[6] == 0.0


def test_heading_update_equals_joseph_form():
    rng = np.random.default_rng(5)
    state = _random_state(rng, 7)
    result = ekf.update_heading(state, float(state.x[2]) + 0.05, 1e-3)  # no gate
    h = np.zeros(7)
    h[2] = 1.0
    gain = state.P @ h / (state.P[2, 2] + 1e-3)
    a = np.eye(7) - np.outer(gain, h)
    expected = a @ state.P @ a.T + 1e-3 * np.outer(gain, gain)
    np.testing.assert_allclose(result.state.P, expected, atol=1e-12)
    assert result.state.x[3] == pytest.approx(state.x[3] + gain[3] * 0.05, abs=1e-12)


def test_config_validation_names_the_key():
    with pytest.raises(ConfigError, match=r"gates\.innovation_gate_probability"):
        filter_config({"gates": {"innovation_gate_probability": 0.0}})
    with pytest.raises(ConfigError, match=r"noise\.process_noise_psd\[2\]"):
        filter_config({"noise": {"process_noise_psd": [0.0, 0.0, -1.0, 0.0, 0.0, 0.0]}})
    with pytest.raises(ConfigError, match=r"initial_state\.std"):
        filter_config({"initial_state": {"std": [1.0] * 6}})
    assert ekf.gate_threshold(0.9973) == pytest.approx(9.0, abs=0.01)
    gate = ekf.gate_threshold(0.9973)
    m = RangeMeasurement(5.0, 1, 1000.0, 0.0, 2000.0, 10.0, 2000.0)
    state = FilterState(5.0, np.array([0.0, 0.0, 0.0, 0.3, 0.0, 0.0]), np.eye(6))
    assert not ekf.update_range(state, m, gate).accepted  # 1000 m off: NIS far beyond the gate
    assert ekf.update_range(state, m).accepted
    assert ekf.gate_threshold(1.0) == math.inf


@pytest.mark.parametrize(
    ("where", "value", "finite"),
    [
        (None, 0.0, True),
        ("x", math.nan, False),
        ("x", -math.inf, False),
        ("P_off_diagonal", math.inf, False),
        ("P_off_diagonal", math.nan, False),
        ("P_diagonal", -1e-3, False),
    ],
)
def test_is_finite_refuses_nan_inf_and_negative_variance(where, value, finite):
    x, P = np.arange(6.0), np.eye(6)
    if where == "x":
        x[3] = value
    elif where == "P_off_diagonal":
        P[1, 4] = value
    elif where == "P_diagonal":
        P[2, 2] = value
    assert ekf.is_finite(FilterState(0.0, x, P)) is finite
    assert ekf.all_finite(P) is (where != "P_off_diagonal")


def test_predict_backwards_raises():
    state = _random_state(np.random.default_rng(5), 6)
    with pytest.raises(EstimationError):
        ekf.predict(state, 4.0, filter_config().noise)


# --- streaming filter ------------------------------------------------------------------------


def test_initialises_from_first_static_fix_and_latest_heading():
    run = simulate(seed=0)
    track = TrackSupervisor(filter_config())
    assert track.state is None
    assert not track.initialised
    track.add_heading(0.0, run.attitude[0].heading_rad)
    for m in run.ranges[:2]:
        assert track.add_range(m) is None
        assert not track.initialised
    track.add_range(run.ranges[2])
    assert track.initialised
    state = track.state
    assert state.time_s == run.ranges[2].time_s
    truth = truth_state(run.config, state.time_s)
    assert np.hypot(*(state.x[:2] - truth[:2])) < 15.0
    np.testing.assert_allclose(state.x[3:], (0.2, 0.0, 0.0))
    assert track.history().kind.tolist() == ["init"]


@pytest.mark.parametrize(("cycle_s", "starts"), [(12.0, True), (6.0, False)])
def test_the_start_up_fix_takes_the_ranges_of_one_configured_cycle(cycle_s, starts):
    """Ranges 4 s apart in round robin: three beacons span 8 s, within a 12 s cycle, never
    within a 6 s one (the cycle is cycle_s, not a fixed 12 s)."""
    run = simulate(seed=0)
    track = TrackSupervisor(filter_config({"cycle_s": cycle_s}))
    track.add_heading(0.0, run.attitude[0].heading_rad)
    for m in run.ranges[:30]:
        track.add_range(m)
    assert track.initialised is starts


def test_gate_rejects_a_100_m_outlier_and_counts_it():
    run = simulate(seed=1)
    events = _events(run)
    outlier_index = next(i for i, e in enumerate(events) if e[0] > 600 and e[1] == 0)
    bad = dataclasses.replace(
        events[outlier_index][2], range_m=events[outlier_index][2].range_m + 100
    )
    track = TrackSupervisor(filter_config())
    results = {}
    for i, (_, kind, item) in enumerate(events):
        if kind == 0:
            results[i] = track.add_range(bad if i == outlier_index else item)
        else:
            track.add_heading(item.time_s, item.heading_rad)
    assert results[outlier_index] is Rejection.INNOVATION_GATE
    assert track.rejections[Rejection.INNOVATION_GATE] >= 1
    assert bad.time_s not in track.history().time_s
    truth = truth_state(run.config, track.state.time_s)
    assert np.hypot(*(track.state.x[:2] - truth[:2])) < 6.0


def test_out_of_order_and_non_finite_are_counted_not_fatal():
    run = simulate(seed=2)
    track = _run_filter(run, filter_config())
    before = track.state
    old = run.ranges[10]
    assert track.add_range(old) is Rejection.OUT_OF_ORDER
    assert track.add_heading(5.0, 0.1) is Rejection.OUT_OF_ORDER
    assert track.add_heading(math.nan, 0.1) is Rejection.NON_FINITE
    assert track.add_range(dataclasses.replace(old, range_m=math.inf)) is Rejection.NON_FINITE
    assert track.rejections[Rejection.OUT_OF_ORDER] == 2
    assert track.rejections[Rejection.NON_FINITE] == 2
    assert track.state is before


@pytest.mark.slow
def test_update_keeps_covariance_symmetric_positive_definite_over_a_long_run():
    run = simulate(Section5Config(duration_s=4 * 3600.0), seed=6)
    history = _run_filter(run, filter_config()).history()
    assert len(history.time_s) > 7000
    for P in (history.P_post, history.P_prior):
        asymmetry = np.abs(P - P.transpose(0, 2, 1)).max(axis=(1, 2))
        assert (asymmetry <= 1e-12 * np.abs(P).max(axis=(1, 2))).all()
        assert np.linalg.eigvalsh(P).min() > 0.0


def test_known_turn_rate_input_reduces_heading_error():
    run = simulate(seed=4)
    errors = {}
    for known in (False, True):
        track = TrackSupervisor(filter_config())
        u = run.config.turn_rate_rps if known else None
        for _, kind, item in _events(run):
            if kind == 0:
                track.add_range(item)
            else:
                track.add_heading(item.time_s, item.heading_rad, turn_rate_rps=u)
        history = track.history()
        truth = truth_state(run.config, history.time_s)
        late = history.time_s > 300
        errors[known] = np.abs(
            np.angle(np.exp(1j * (history.x_post[late, 2] - truth[late, 2])))
        ).mean()
    assert errors[True] < 0.5 * errors[False]


def test_turn_rate_state_estimates_the_turn_rate():
    run = simulate(seed=5)
    track = _run_filter(run, filter_config({"motion_model": "turn_rate_state"}))
    assert track.state.x[6] == pytest.approx(run.config.turn_rate_rps, abs=1e-3)


def test_gap_longer_than_max_gap_reinitialises():
    run = simulate(seed=7)
    track = TrackSupervisor(filter_config({"health": {"max_gap_s": 60.0}}))
    for time_s, kind, item in _events(run):
        if 400.0 < time_s < 500.0:
            continue
        if kind == 0:
            track.add_range(item)
        else:
            track.add_heading(item.time_s, item.heading_rad)
    kinds = track.history().kind
    assert (kinds == "init").sum() == 2
    truth = truth_state(run.config, track.state.time_s)
    assert np.hypot(*(track.state.x[:2] - truth[:2])) < 10.0


def test_explicit_initial_state_is_checked():
    with pytest.raises(ConfigError, match="initial"):
        TrackSupervisor(filter_config(), FilterState(0.0, np.zeros(7), np.eye(7)))
    track = TrackSupervisor(filter_config(), FilterState(0.0, np.zeros(6), np.eye(6)))
    assert track.initialised
    assert track.history().kind.tolist() == ["init"]


@pytest.mark.parametrize(("max_range_gap_s", "restarts"), [(None, 0), (300.0, 1)])
def test_ranges_resuming_after_a_long_gap_restart_the_filter(max_range_gap_s, restarts) -> None:
    """Ten minutes without ranges (at the surface): with max_range_gap_s a fresh static fix."""
    run = simulate(seed=4)
    gap = (300.0, 900.0)
    ranges = tuple(r for r in run.ranges if not gap[0] <= r.time_s < gap[1])
    filt = _run_filter(
        dataclasses.replace(run, ranges=ranges),
        filter_config({"health": {"max_range_gap_s": max_range_gap_s}}),
    )
    assert filt.status.reinitialisations == restarts
    assert filt.state is not None
    error = filt.state.x[:2] - truth_state(run.config, filt.state.time_s)[:2]
    assert np.hypot(*error) < 10.0
