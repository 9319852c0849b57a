"""Hybrid extended Kalman filter for the glider (Techy, Morgansen, Woolsey 2010, Sec. 4.2).

State x = (N, E, ψ, Va, Vx, Vy) in m, rad, m/s (eqs. 8-13), optionally with the turn rate ω (rad/s)
appended as a random-walk state. Between measurements the mean follows eq. 17 and the covariance
the Riccati ODE eq. 18; both are solved *exactly* rather than by Euler steps: with the turn rate
constant over an interval the unicycle flow has a closed form, Φ is the Jacobian of that flow map
(the solution of Φ̇ = AΦ, A of eq. 19, along the propagated mean) and the process noise is
Qd = ∫ Φ(t, s) W Φ(t, s)ᵀ ds, evaluated from power series in θ = ω·dt whose coefficients are
computed once (truncation error < 1e-13 relative for |θ| ≤ 0.5 rad; longer turns are split into
panels and composed, which is exact too). Then P⁻ = Φ P Φᵀ + Qd solves eq. 18 exactly.

Measurements are scalar updates (eqs. 20-24): an in-plane range (H of eqs. 21-22) or a compass
heading (innovation wrapped to (−π, π]), with the Joseph-form covariance update and a chi-square
(1 dof) gate on the normalised innovation squared.
"""

from __future__ import annotations

import enum
import functools
import logging
import math
from collections import deque
from dataclasses import dataclass
from statistics import NormalDist
from typing import NamedTuple

import numpy as np
from scipy.stats import chi2

from lbl_estimator import static_fix
from lbl_estimator.errors import ConfigError, EstimationError
from lbl_estimator.types import MotionModel, RangeMeasurement, Rejection

__all__ = [
    "DivergenceCause",
    "EkfConfig",
    "FilterHealth",
    "FilterHistory",
    "FilterState",
    "FilterStatus",
    "MotionModel",
    "TrackFilter",
    "UpdateResult",
    "gate_threshold",
    "predict",
    "state_dimension",
    "update_heading",
    "update_range",
    "validate_ekf_config",
    "wrap_angle",
]

_LOG = logging.getLogger(__name__)

NORTH, EAST, HEADING, SPEED, CURRENT_NORTH, CURRENT_EAST, TURN_RATE = range(7)
_STATIC_FIX_CYCLE_S = 12.0
#: A prediction that would turn by more than this (|ω|·dt, rad) is refused as a numerical
#: failure: it is a wrong time stamp or a diverged turn rate, and would need |ω|·dt / 0.5 panels.
_MAX_PROPAGATION_TURN_RAD = 2000.0


@dataclass(frozen=True)
class EkfConfig:
    """Filter settings; defaults are the report's Section 5 values.

    Attributes:
        model: Process model.
        process_noise_psd: Diagonal of W for (N, E, ψ, Va, Vx, Vy), per second
            (m²/s, rad²/s, m²/s³).
        turn_rate_psd: PSD of the turn-rate random walk, rad²/s³ (TURN_RATE_STATE only).
        range_variance_m2: Range noise variance, m²; None uses each measurement's own variance.
        heading_variance_rad2: Compass noise variance, rad².
        gate_probability: Probability mass inside the chi-square (1 dof) innovation gate;
            1.0 disables the gate.
        gate_headings: Whether compass updates are gated too (default False: with the turn
            rate unknown, the REPORT model lags the heading through a steady turn by about
            u·4 s / K ≈ 0.08 rad at 0.9 °/s, NIS ≈ 14, so a compass gate would reject every
            reading of the report's Section 5; the gate is meant for multipath range outliers).
        initial_speed_mps: Initial flow-relative speed Va0, m/s.
        initial_current_mps: Initial current (Vx0, Vy0), m/s.
        initial_std: Initial standard deviations of (N, E, ψ, Va, Vx, Vy, ω) used when the filter
            initialises itself (the static fix's covariance replaces N, E when it is finite and
            the compass variance replaces ψ).
        max_range_gap_s: When a range arrives this long after the last accepted range (the
            glider was at the surface, or out of reach), the filter drops its state and starts
            again from a static fix instead of gating the returning ranges against a stale
            prediction, s (None: never).
        max_gap_s: When the time since the last epoch exceeds this, the filter drops its state
            and re-initialises from the next static fix (None: never).
        heading_spike_rad: A compass reading whose innovation exceeds this (rad) is rejected
            HEADING_SPIKE, gate or no gate (None: no spike check). 45°: far above the ≈ 0.08 rad
            lag of the REPORT model in a steady turn, far below a random compass error.
        max_turn_rate_rps: A turn-rate input beyond ±this (rad/s) is rejected OUT_OF_RANGE.
        max_position_variance_m2: Divergence when the position variance P_NN + P_EE (m²)
            exceeds this.
        max_consecutive_rejections: Divergence after this many consecutive rejections of the
            ranges (gate, numerical failure), of the headings (spike, gate, numerical failure) or
            of everything for being older than the state (OUT_OF_ORDER: a wrong time stamp).
        nis_window: Number of accepted range updates whose mean NIS is watched.
        nis_mean_limit: Divergence when the mean NIS over a full window exceeds this
            (dimensionless; its expectation is 1).
        max_fix_disagreements: Divergence after this many consecutive ranging cycles whose
            static fix disagrees with the filter's position beyond ``fix_gate_probability``
            (a filter stuck on a wrong position that a few ranges still fit); the filter then
            restarts from that fix. None (the default of the bare filter; ``lbl estimate`` and
            the estimator node set 3): no check.
        fix_gate_probability: Probability mass of the chi-square (2 dof) gate on the distance
            between the filter and a static fix, with both covariances and the glider's motion
            during the cycle (1 m/s) allowed for.
        fix_check_interval_s: Least time between two such checks, s (0: every cycle; each
            check costs one least-squares fix).

    Health: the filter is DEGRADED when any of these divergence indicators is past half
    its limit; on divergence it drops its state and re-initialises from the next static fix.
    """

    model: MotionModel = MotionModel.REPORT
    process_noise_psd: tuple[float, ...] = (0.0, 0.0, 7.6e-5, 1e-6, 1e-6, 1e-6)
    turn_rate_psd: float = 1e-9
    range_variance_m2: float | None = 10.0
    heading_variance_rad2: float = 7.6e-5
    gate_probability: float = 0.9973
    gate_headings: bool = False
    initial_speed_mps: float = 0.2
    initial_current_mps: tuple[float, float] = (0.0, 0.0)
    initial_std: tuple[float, ...] = (10.0, 10.0, 0.1, 0.1, 0.2, 0.2, 0.02)
    max_range_gap_s: float | None = None
    max_gap_s: float | None = None
    heading_spike_rad: float | None = math.pi / 4.0
    max_turn_rate_rps: float = math.radians(11.5)
    max_position_variance_m2: float = 1.0e6
    max_consecutive_rejections: int = 12
    nis_window: int = 30
    nis_mean_limit: float = 6.0
    max_fix_disagreements: int | None = None
    fix_gate_probability: float = 0.9999
    fix_check_interval_s: float = 0.0


def validate_ekf_config(cfg: EkfConfig) -> EkfConfig:
    """Return ``cfg`` unchanged if every value is usable; raise ConfigError naming the key."""
    if not isinstance(cfg.model, MotionModel):
        raise ConfigError("model", f"expected a MotionModel, got {cfg.model!r}")
    if len(cfg.process_noise_psd) != 6:
        raise ConfigError("process_noise_psd", "needs 6 values (N, E, ψ, Va, Vx, Vy)")
    if not all(math.isfinite(w) and w >= 0.0 for w in cfg.process_noise_psd):
        raise ConfigError("process_noise_psd", "values must be finite and >= 0")
    if not (math.isfinite(cfg.turn_rate_psd) and cfg.turn_rate_psd >= 0.0):
        raise ConfigError("turn_rate_psd", "must be finite and >= 0")
    if cfg.range_variance_m2 is not None and not (
        math.isfinite(cfg.range_variance_m2) and cfg.range_variance_m2 > 0.0
    ):
        raise ConfigError("range_variance_m2", "must be finite and > 0, or None")
    if not (math.isfinite(cfg.heading_variance_rad2) and cfg.heading_variance_rad2 > 0.0):
        raise ConfigError("heading_variance_rad2", "must be finite and > 0")
    if not 0.0 < cfg.gate_probability <= 1.0:
        raise ConfigError("gate_probability", "must be in (0, 1]")
    if not math.isfinite(cfg.initial_speed_mps):
        raise ConfigError("initial_speed_mps", "must be finite")
    if len(cfg.initial_current_mps) != 2 or not all(map(math.isfinite, cfg.initial_current_mps)):
        raise ConfigError("initial_current_mps", "needs 2 finite values (Vx, Vy)")
    if len(cfg.initial_std) != 7 or not all(math.isfinite(s) and s > 0 for s in cfg.initial_std):
        raise ConfigError("initial_std", "needs 7 finite values > 0 (N, E, ψ, Va, Vx, Vy, ω)")
    for key in ("max_gap_s", "max_range_gap_s"):
        gap = getattr(cfg, key)
        if gap is not None and not (math.isfinite(gap) and gap > 0):
            raise ConfigError(key, "must be finite and > 0, or None")
    return _validate_robustness(cfg)


def _validate_robustness(cfg: EkfConfig) -> EkfConfig:
    """The spike, turn-rate and divergence settings of ``validate_ekf_config``."""
    if cfg.heading_spike_rad is not None and not 0.0 < cfg.heading_spike_rad <= math.pi:
        raise ConfigError("heading_spike_rad", "must be in (0, π], or None")
    for key in ("max_turn_rate_rps", "max_position_variance_m2", "nis_mean_limit"):
        value = getattr(cfg, key)
        if not (math.isfinite(value) and value > 0.0):
            raise ConfigError(key, f"must be finite and > 0, got {value}")
    for key in ("max_consecutive_rejections", "nis_window", "max_fix_disagreements"):
        value = getattr(cfg, key)
        if key == "max_fix_disagreements" and value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(key, f"must be an integer >= 1, got {value!r}")
    if not 0.0 < cfg.fix_gate_probability < 1.0:
        raise ConfigError("fix_gate_probability", "must be in (0, 1)")
    if not (math.isfinite(cfg.fix_check_interval_s) and cfg.fix_check_interval_s >= 0.0):
        raise ConfigError("fix_check_interval_s", "must be finite and >= 0")
    return cfg


def state_dimension(model: MotionModel) -> int:
    """Number of states of ``model`` (6 or 7)."""
    return 7 if model is MotionModel.TURN_RATE_STATE else 6


@functools.lru_cache(maxsize=16)
def gate_threshold(gate_probability: float) -> float:
    """Chi-square (1 dof) quantile for ``gate_probability``; inf when the gate is disabled."""
    if gate_probability >= 1.0:
        return math.inf
    return NormalDist().inv_cdf(0.5 + 0.5 * gate_probability) ** 2


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle to (−π, π], rad."""
    wrapped = math.remainder(angle_rad, math.tau)
    return math.pi if wrapped == -math.pi else wrapped


class FilterState(NamedTuple):
    """Filter mean and covariance at one instant: time s, x (d,), P (d, d)."""

    time_s: float
    x: np.ndarray
    P: np.ndarray


class UpdateResult(NamedTuple):
    """Outcome of one scalar update: the new state (unchanged if rejected), the innovation
    (m or rad), its normalised square (dimensionless) and whether the gate accepted it."""

    state: FilterState
    innovation: float
    nis: float
    accepted: bool


# --- exact discretisation ---------------------------------------------------------------------
#
# With s = hσ, τ = h − s, the flow Jacobian columns from time s to h contain, for the position
# p = N + iE, the functions z(s) = ∫_s^h e^{iωr} dr and y(s) = ∫_s^h (r − s) e^{iωr} dr. Every
# quantity needed (z(0), y(0) and the moments ∫g, ∫gτ, ∫g², ∫|g|² of g = z, y) is h^k times a
# power series in iθ, θ = ωh; its coefficients are tabulated here once.

_SERIES_TERMS = 18
_MAX_PANEL_TURN_RAD = 0.5
_Z0, _Y0, _Z1, _ZT, _ZZ, _ZA, _Y1, _YT, _YY, _YA = range(10)


def _series_table() -> np.ndarray:
    poly = np.polynomial.polynomial
    n_terms = _SERIES_TERMS
    factorial = [math.factorial(n) for n in range(n_terms)]

    def integral(c: np.ndarray) -> float:
        return float(np.sum(c / np.arange(1, len(c) + 1)))

    def a_poly(n: int) -> np.ndarray:  # ∫_σ^1 ρ^n dρ
        c = np.zeros(n + 2)
        c[0], c[n + 1] = 1.0 / (n + 1), -1.0 / (n + 1)
        return c

    def b_poly(n: int) -> np.ndarray:  # ∫_σ^1 (ρ − σ) ρ^n dρ
        c = np.zeros(n + 3)
        c[0], c[1] = 1.0 / (n + 2), -1.0 / (n + 1)
        c[n + 2] = 1.0 / (n + 1) - 1.0 / (n + 2)
        return c

    tau = np.array([1.0, -1.0])
    table = np.zeros((10, n_terms), dtype=complex)
    for basis, (at0, m1, mt, m2, ma) in (
        (a_poly, (_Z0, _Z1, _ZT, _ZZ, _ZA)),
        (b_poly, (_Y0, _Y1, _YT, _YY, _YA)),
    ):
        for n in range(n_terms):
            g = basis(n) / factorial[n]
            table[at0, n] = g[0]
            table[m1, n] = integral(g)
            table[mt, n] = integral(poly.polymul(g, tau))
            for m in range(n_terms - n):
                gg = integral(poly.polymul(g, basis(m) / factorial[m]))
                table[m2, n + m] += gg
                table[ma, n + m] += (-1) ** m * gg  # ḡ carries (−iθ)^m
    return table


_SERIES = _series_table()
_SERIES_AT_ZERO = _SERIES[:, 0].copy()
_POWERS = np.arange(_SERIES_TERMS)
_IDENTITY = {d: np.eye(d) for d in (6, 7)}


def _series_values(theta: float) -> np.ndarray:
    if theta == 0.0:
        return _SERIES_AT_ZERO
    return _SERIES @ np.power(1j * theta, _POWERS)


def _exact_step(
    x: np.ndarray, P: np.ndarray, h: float, omega: float, w_psd: tuple[float, ...]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One interval of length h (s) with constant turn rate ω (rad/s): (x, P⁻, Φ).

    With p = N + iE and c = e^{iψ0}, the flow is p(h) = p0 + Va c z(0) + (Vx + iVy) h; the
    noise entering at time s reaches p(h) through i·Va·c·z(s) (heading), c·z(s) (speed),
    τ and iτ (current), i·Va·c·y(s) (turn rate), so Qd needs only the moments of z and y.
    """
    d = len(x)
    series = _series_values(omega * h)
    psi0, va = float(x[HEADING]), float(x[SPEED])
    c = complex(math.cos(psi0), math.sin(psi0))
    dz0 = c * series[_Z0] * h  # ∫_0^h e^{iψ(r)} dr

    x_new = x.copy()
    x_new[NORTH] += va * dz0.real + x[CURRENT_NORTH] * h
    x_new[EAST] += va * dz0.imag + x[CURRENT_EAST] * h
    x_new[HEADING] = wrap_angle(psi0 + omega * h)

    phi = _IDENTITY[d].copy()
    phi[NORTH, HEADING], phi[EAST, HEADING] = -va * dz0.imag, va * dz0.real
    phi[NORTH, SPEED], phi[EAST, SPEED] = dz0.real, dz0.imag
    phi[NORTH, CURRENT_NORTH] = phi[EAST, CURRENT_EAST] = h

    h2 = h * h
    if d == 7:
        dy0 = 1j * va * c * (series[_Y0] * h2)  # i·Va ∫_0^h r e^{iψ(r)} dr
        phi[NORTH, TURN_RATE], phi[EAST, TURN_RATE] = dy0.real, dy0.imag
        phi[HEADING, TURN_RATE] = h
    q = _discrete_process_noise(h, c, va, series, w_psd)
    return x_new, phi @ P @ phi.T + q, phi


def _discrete_process_noise(
    h: float, c: complex, va: float, series: np.ndarray, w_psd: tuple[float, ...]
) -> np.ndarray:
    """Qd = ∫_0^h Φ(h, s) W Φ(h, s)ᵀ ds in closed form (c = e^{iψ0}, Va in m/s; the state
    dimension is len(w_psd))."""
    d = len(w_psd)
    w_n, w_e, w_psi, w_va, w_vx, w_vy = w_psd[:6]
    h2, h3 = h * h, h * h * h
    va2 = va * va
    # heading and speed noise: position parts i·Va·c·z and c·z
    c2 = c * c
    sq = (w_va - w_psi * va2) * c2 * (h3 * series[_ZZ])  # ∫ q² summed over both columns
    absq = (w_va + w_psi * va2) * (h3 * series[_ZA].real)  # ∫ |q|²
    cz1 = c * (h2 * series[_Z1])  # c ∫ z ds
    q_nn = 0.5 * (absq + sq.real) + w_n * h + w_vx * h3 / 3.0
    q_ee = 0.5 * (absq - sq.real) + w_e * h + w_vy * h3 / 3.0
    q_ne = 0.5 * sq.imag
    cross_psi = 1j * va * w_psi * cz1
    cross_va = w_va * cz1

    q = np.zeros((d, d))
    q[NORTH, NORTH], q[EAST, EAST] = q_nn, q_ee
    q[NORTH, EAST] = q[EAST, NORTH] = q_ne
    q[NORTH, HEADING] = q[HEADING, NORTH] = cross_psi.real
    q[EAST, HEADING] = q[HEADING, EAST] = cross_psi.imag
    q[NORTH, SPEED] = q[SPEED, NORTH] = cross_va.real
    q[EAST, SPEED] = q[SPEED, EAST] = cross_va.imag
    q[NORTH, CURRENT_NORTH] = q[CURRENT_NORTH, NORTH] = 0.5 * w_vx * h2
    q[EAST, CURRENT_EAST] = q[CURRENT_EAST, EAST] = 0.5 * w_vy * h2
    q[HEADING, HEADING] = w_psi * h
    q[SPEED, SPEED] = w_va * h
    q[CURRENT_NORTH, CURRENT_NORTH] = w_vx * h
    q[CURRENT_EAST, CURRENT_EAST] = w_vy * h

    if d == 7:
        w_omega = w_psd[TURN_RATE]
        # turn-rate noise: position part i·Va·c·y(s), heading part τ
        h4, h5 = h3 * h, h3 * h2
        sq = -w_omega * va2 * c2 * (h5 * series[_YY])
        absq = w_omega * va2 * (h5 * series[_YA].real)
        i_va_c = 1j * va * c
        cross_tau = w_omega * i_va_c * (h4 * series[_YT])
        cross_one = w_omega * i_va_c * (h3 * series[_Y1])
        q[NORTH, NORTH] += 0.5 * (absq + sq.real)
        q[EAST, EAST] += 0.5 * (absq - sq.real)
        q[NORTH, EAST] += 0.5 * sq.imag
        q[EAST, NORTH] = q[NORTH, EAST]
        q[NORTH, HEADING] += cross_tau.real
        q[EAST, HEADING] += cross_tau.imag
        q[HEADING, NORTH], q[HEADING, EAST] = q[NORTH, HEADING], q[EAST, HEADING]
        q[NORTH, TURN_RATE] = q[TURN_RATE, NORTH] = cross_one.real
        q[EAST, TURN_RATE] = q[TURN_RATE, EAST] = cross_one.imag
        q[HEADING, HEADING] += w_omega * h3 / 3.0
        q[HEADING, TURN_RATE] = q[TURN_RATE, HEADING] = 0.5 * w_omega * h2
        q[TURN_RATE, TURN_RATE] = w_omega * h
    return q


def _noise_psd(config: EkfConfig) -> tuple[float, ...]:
    if config.model is MotionModel.TURN_RATE_STATE:
        return (*config.process_noise_psd, config.turn_rate_psd)
    return config.process_noise_psd


def predict(
    state: FilterState, time_s: float, config: EkfConfig, turn_rate_rps: float = 0.0
) -> tuple[FilterState, np.ndarray]:
    """Propagate to ``time_s`` (s) exactly: eqs. 17-18 solved in closed form.

    Args:
        state: Current mean and covariance.
        time_s: Target time, s; must not be earlier than ``state.time_s``.
        config: Filter settings (model and process noise).
        turn_rate_rps: Turn rate u held over the interval, rad/s (REPORT model; the
            TURN_RATE_STATE model uses its ω state instead).

    Returns:
        The propagated state and the transition matrix Φ over the interval.
    """
    dt = time_s - state.time_s
    if dt < 0.0:
        raise EstimationError(f"cannot predict backwards from {state.time_s} s to {time_s} s")
    d = len(state.x)
    if dt == 0.0:
        return FilterState(time_s, state.x, state.P), np.eye(d)
    omega = float(state.x[TURN_RATE]) if d == 7 else turn_rate_rps
    panels = max(1, math.ceil(abs(omega) * dt / _MAX_PANEL_TURN_RAD))
    h = dt / panels
    w_psd = _noise_psd(config)
    x, P, phi = _exact_step(state.x, state.P, h, omega, w_psd)
    for _ in range(panels - 1):
        x, P, phi_panel = _exact_step(x, P, h, omega, w_psd)
        phi = phi_panel @ phi
    return FilterState(time_s, x, P), phi


# --- measurement updates ----------------------------------------------------------------------


def _scalar_update(
    state: FilterState,
    h_row: np.ndarray,
    innovation: float,
    variance: float,
    threshold: float,
) -> UpdateResult:
    """Scalar EKF update (eqs. 20, 23) with the Joseph-form covariance."""
    P = state.P
    ph = P @ h_row
    s = float(h_row @ ph) + variance
    nis = innovation * innovation / s
    if nis > threshold:
        return UpdateResult(state, innovation, nis, False)
    gain = ph / s
    x = state.x + gain * innovation
    if math.isfinite(x[HEADING]):  # a non-finite result is the caller's to reject
        x[HEADING] = wrap_angle(float(x[HEADING]))
    column = gain[:, None]
    a = _IDENTITY[len(x)] - column * h_row
    P_new = a @ P @ a.T + (variance * column) * gain
    return UpdateResult(
        FilterState(state.time_s, x, 0.5 * (P_new + P_new.T)), innovation, nis, True
    )


def update_range(
    state: FilterState, measurement: RangeMeasurement, config: EkfConfig
) -> UpdateResult:
    """Update with one in-plane range (eqs. 20-24, H of eqs. 21-22) at the state's time."""
    dn = float(state.x[NORTH]) - measurement.beacon_north_m
    de = float(state.x[EAST]) - measurement.beacon_east_m
    predicted = math.hypot(dn, de)
    if predicted < 1e-6:
        raise EstimationError(
            f"predicted position coincides with beacon {measurement.beacon_id}: "
            "range Jacobian undefined"
        )
    variance = (
        measurement.variance_m2 if config.range_variance_m2 is None else config.range_variance_m2
    )
    h_row = np.zeros(len(state.x))
    h_row[NORTH], h_row[EAST] = dn / predicted, de / predicted
    return _scalar_update(
        state,
        h_row,
        measurement.range_m - predicted,
        variance,
        gate_threshold(config.gate_probability),
    )


def update_heading(state: FilterState, heading_rad: float, config: EkfConfig) -> UpdateResult:
    """Update with one compass heading (rad); the innovation is wrapped to (−π, π]."""
    h_row = np.zeros(len(state.x))
    h_row[HEADING] = 1.0
    return _scalar_update(
        state,
        h_row,
        wrap_angle(heading_rad - float(state.x[HEADING])),
        config.heading_variance_rad2,
        gate_threshold(config.gate_probability) if config.gate_headings else math.inf,
    )


# --- streaming filter -------------------------------------------------------------------------


class FilterHistory(NamedTuple):
    """One row per measurement epoch (accepted updates and initialisations), oldest first.

    Attributes:
        time_s: Epoch times, s, shape (n,).
        x_prior, P_prior: Predicted mean and covariance at each epoch, (n, d) and (n, d, d).
        x_post, P_post: Updated mean and covariance, (n, d) and (n, d, d).
        transition: Φ from the previous epoch to this one, (n, d, d) (identity at "init" rows).
        kind: "range", "heading" or "init", shape (n,).
    """

    time_s: np.ndarray
    x_prior: np.ndarray
    P_prior: np.ndarray
    x_post: np.ndarray
    P_post: np.ndarray
    transition: np.ndarray
    kind: np.ndarray


class _HistoryBuffer:
    """Preallocated arrays behind FilterHistory, doubled in size when full."""

    def __init__(self, dim: int, capacity: int = 1024) -> None:
        self._n = 0
        # time, x_prior, P_prior, x_post, P_post, transition
        shapes = ((), (dim,), (dim, dim), (dim,), (dim, dim), (dim, dim))
        self._numeric = [np.empty((capacity, *shape)) for shape in shapes]
        self._kind = np.empty(capacity, dtype="<U7")

    def append(
        self,
        time_s: float,
        prior: FilterState,
        post: FilterState,
        transition: np.ndarray,
        kind: str,
    ) -> None:
        n = self._n
        if n == len(self._kind):
            self._numeric = [np.concatenate([a, np.empty_like(a)]) for a in self._numeric]
            self._kind = np.concatenate([self._kind, np.empty_like(self._kind)])
        t, x_prior, P_prior, x_post, P_post, phi = self._numeric
        t[n], x_prior[n], P_prior[n] = time_s, prior.x, prior.P
        x_post[n], P_post[n], phi[n] = post.x, post.P, transition
        self._kind[n] = kind
        self._n = n + 1

    def snapshot(self) -> FilterHistory:
        n = self._n
        t, x_prior, P_prior, x_post, P_post, phi = (a[:n].copy() for a in self._numeric)
        return FilterHistory(t, x_prior, P_prior, x_post, P_post, phi, self._kind[:n].copy())


class FilterHealth(enum.Enum):
    """Condition of a :class:`TrackFilter`, for a node to publish. Values are stable strings."""

    UNINITIALISED = "uninitialised"  # no state yet: before the first static fix, after a gap
    OK = "ok"
    DEGRADED = "degraded"  # a divergence indicator is past half its limit
    DIVERGED = "diverged"  # divergence detected: state dropped, waiting for a static fix
    REINITIALISED = "reinitialised"  # restarted, until nis_window ranges have been accepted


class DivergenceCause(enum.Enum):
    """Which indicator declared a divergence."""

    POSITION_VARIANCE = "position_variance"
    REJECTION_RUN = "consecutive_rejections"
    NIS = "nis_window_mean"
    FIX_DISAGREEMENT = "static_fix_disagreement"


class FilterStatus(NamedTuple):
    """Health of a TrackFilter and its counters.

    Attributes:
        health: Current condition.
        divergences: Divergences detected so far.
        reinitialisations: Initialisations after the first (after a divergence or a gap).
        last_divergence: Cause of the latest divergence, or None.
        rejection_run: Longest current run of consecutive rejections (see EkfConfig).
        nis_mean: Mean NIS of the last nis_window accepted ranges, or None before the window
            is full.
        position_variance_m2: P_NN + P_EE of the state, m², or None without a state.
    """

    health: FilterHealth
    divergences: int
    reinitialisations: int
    last_divergence: DivergenceCause | None
    rejection_run: int
    nis_mean: float | None
    position_variance_m2: float | None


# Runs of consecutive rejections are counted per stream; OUT_OF_ORDER counts in its own run.
_RANGE_RUN, _HEADING_RUN, _TIME_RUN = "range", "heading", "time"


class TrackFilter:
    """Streaming hybrid EKF over time-ordered ranges and compass headings.

    Without ``initial`` the filter initialises itself from the first static fix (one range from
    each of >= 3 distinct beacons within one 12 s cycle, via
    ``static_fix.least_squares_fix``) once a compass heading has been seen; ranges before that
    only feed the fix. Every rejection is counted by reason: NON_FINITE (a NaN or inf input),
    OUT_OF_RANGE (a negative range, an absurd turn rate), DUPLICATE (the same range of a beacon,
    or the same compass reading, again), OUT_OF_ORDER (older than the state), INNOVATION_GATE,
    HEADING_SPIKE, NUMERICAL_FAILURE (the step would give a non-finite state or covariance, or
    is undefined; the previous state is kept). The state is therefore always finite.

    Divergence (see EkfConfig: position variance, a run of rejections, the mean NIS) is
    counted, reported by :attr:`status`, and makes the filter drop its state and re-initialise
    from the next static fix.
    """

    def __init__(self, config: EkfConfig, initial: FilterState | None = None) -> None:
        self._config = validate_ekf_config(config)
        self._dim = state_dimension(config.model)
        self._state: FilterState | None = None
        self._turn_rate_rps = 0.0
        self._last_heading_rad: float | None = None
        self._last_compass: tuple[float, float] | None = None
        self._last_ranges: dict[int, tuple[float, float]] = {}
        self._last_range_time_s = -math.inf
        self._fix_candidates: dict[int, RangeMeasurement] = {}
        self._fix_disagreements = 0
        self._fix_consistent = False
        self._next_fix_check_s = -math.inf
        self._last_fix_ne: tuple[float, float] | None = None
        self._last_fix_s = -math.inf
        # chi-square quantile for 2 dof: the exponential distribution's, −2 ln(1 − p)
        self._fix_gate = -2.0 * math.log1p(-config.fix_gate_probability)
        self._rejections: dict[Rejection, int] = {}
        self._history = _HistoryBuffer(self._dim)
        self._runs = {_RANGE_RUN: 0, _HEADING_RUN: 0, _TIME_RUN: 0}
        self._nis: deque[float] = deque(maxlen=config.nis_window)
        self._initialisations = 0
        self._ranges_since_init = 0
        self._divergences = 0
        self._last_divergence: DivergenceCause | None = None
        self._diverged = False
        if initial is not None:
            x, P = np.asarray(initial.x, dtype=float), np.asarray(initial.P, dtype=float)
            if x.shape != (self._dim,) or P.shape != (self._dim, self._dim):
                raise ConfigError(
                    "initial", f"state must have {self._dim} components for {config.model.name}"
                )
            if not (
                math.isfinite(initial.time_s) and np.isfinite(x).all() and np.isfinite(P).all()
            ):
                raise ConfigError("initial", "time, mean and covariance must be finite")
            self._start(FilterState(float(initial.time_s), x.copy(), P.copy()))

    @property
    def state(self) -> FilterState | None:
        """Latest posterior, or None until initialised."""
        return self._state

    @property
    def initialised(self) -> bool:
        """Whether the filter has a state."""
        return self._state is not None

    @property
    def rejections(self) -> dict[Rejection, int]:
        """Count of rejected inputs by reason (a copy)."""
        return dict(self._rejections)

    @property
    def health(self) -> FilterHealth:
        """Current condition (see FilterHealth)."""
        return self.status.health

    @property
    def status(self) -> FilterStatus:
        """Health and its counters."""
        state = self._state
        if state is None:
            health = FilterHealth.DIVERGED if self._diverged else FilterHealth.UNINITIALISED
        elif max(self._indicators().values()) >= 0.5:
            health = FilterHealth.DEGRADED
        elif self._initialisations > 1 and self._ranges_since_init < self._config.nis_window:
            health = FilterHealth.REINITIALISED
        else:
            health = FilterHealth.OK
        return FilterStatus(
            health=health,
            divergences=self._divergences,
            reinitialisations=max(0, self._initialisations - 1),
            last_divergence=self._last_divergence,
            rejection_run=max(self._runs.values()),
            nis_mean=self._nis_mean(),
            position_variance_m2=None if state is None else _position_variance(state),
        )

    def history(self) -> FilterHistory:
        """Priors, posteriors and transitions of every epoch so far (copies)."""
        return self._history.snapshot()

    def set_turn_rate(self, rps: float) -> Rejection | None:
        """Hold the turn-rate input u (rad/s) from the current state time on (REPORT model)."""
        if not math.isfinite(rps):
            return self._reject(Rejection.NON_FINITE, f"turn rate {rps}")
        if abs(rps) > self._config.max_turn_rate_rps:
            return self._reject(Rejection.OUT_OF_RANGE, f"turn rate {rps} rad/s")
        self._turn_rate_rps = float(rps)
        return None

    def add_range(self, measurement: RangeMeasurement) -> Rejection | None:
        """Filter one in-plane range; return the rejection reason or None."""
        m = measurement
        rejection = self._screen_range(m)
        if rejection is not None:
            return rejection
        if self._state is None:
            self._try_initialise(m)
            return None
        rejection = self._check_time(m.time_s)
        if rejection is None:
            self._check_range_gap(m.time_s)
        if rejection is not None or self._state is None:
            if self._state is None:
                self._try_initialise(m)
            return rejection
        prior = self._predict(m.time_s, _RANGE_RUN)
        if isinstance(prior, Rejection):
            return prior
        try:
            result = update_range(prior[0], m, self._config)
        except EstimationError as err:
            return self._reject_step(Rejection.NUMERICAL_FAILURE, str(err), _RANGE_RUN)
        outcome = self._accept(*prior, result, _RANGE_RUN)
        self._check_against_fix(m)
        return outcome

    def add_heading(
        self, time_s: float, heading_rad: float, turn_rate_rps: float | None = None
    ) -> Rejection | None:
        """Filter one compass heading (rad, from north, clockwise); return the rejection or None.

        ``turn_rate_rps`` (rad/s), when given, becomes the turn-rate input held from this
        reading on (REPORT model; ignored by TURN_RATE_STATE).
        """
        if not (math.isfinite(time_s) and math.isfinite(heading_rad)) or (
            turn_rate_rps is not None and not math.isfinite(turn_rate_rps)
        ):
            return self._reject(Rejection.NON_FINITE, f"heading {heading_rad} at {time_s}")
        if turn_rate_rps is not None and abs(turn_rate_rps) > self._config.max_turn_rate_rps:
            return self._reject(Rejection.OUT_OF_RANGE, f"turn rate {turn_rate_rps} rad/s")
        if self._last_compass == (time_s, heading_rad):
            return self._reject(Rejection.DUPLICATE, f"heading {heading_rad} at {time_s}")
        self._last_compass = (time_s, heading_rad)
        rejection = None
        if self._state is not None:
            rejection = self._check_time(time_s)
        if self._state is None:
            if rejection is None:
                self._last_heading_rad = heading_rad
        elif rejection is None:
            rejection = self._filter_heading(time_s, heading_rad)
        if turn_rate_rps is not None and rejection is not Rejection.OUT_OF_ORDER:
            self._turn_rate_rps = float(turn_rate_rps)
        return rejection

    # -- internals --

    def _screen_range(self, m: RangeMeasurement) -> Rejection | None:
        """NON_FINITE, OUT_OF_RANGE (negative) or DUPLICATE, else None (and remember it)."""
        variance_ok = self._config.range_variance_m2 is not None or (
            math.isfinite(m.variance_m2) and m.variance_m2 > 0.0
        )
        finite = all(map(math.isfinite, (m.time_s, m.range_m, m.beacon_north_m, m.beacon_east_m)))
        if not (finite and variance_ok):
            return self._reject(Rejection.NON_FINITE, f"range {m}")
        if m.range_m < 0.0:
            return self._reject(Rejection.OUT_OF_RANGE, f"negative range {m}")
        if self._last_ranges.get(m.beacon_id) == (m.time_s, m.range_m):
            return self._reject(Rejection.DUPLICATE, f"range {m}")
        self._last_ranges[m.beacon_id] = (m.time_s, m.range_m)
        return None

    def _filter_heading(self, time_s: float, heading_rad: float) -> Rejection | None:
        prior = self._predict(time_s, _HEADING_RUN)
        if isinstance(prior, Rejection):
            return prior
        spike = self._config.heading_spike_rad
        innovation = wrap_angle(heading_rad - float(prior[0].x[HEADING]))
        if spike is not None and abs(innovation) > spike:
            return self._reject_step(
                Rejection.HEADING_SPIKE,
                f"heading at {time_s} s, innovation {innovation:.3f} rad",
                _HEADING_RUN,
            )
        return self._accept(*prior, update_heading(prior[0], heading_rad, self._config), "heading")

    def _reject(self, reason: Rejection, detail: str) -> Rejection:
        count = self._rejections.get(reason, 0) + 1
        self._rejections[reason] = count
        if count == 1:
            _LOG.warning("first %s rejection: %s", reason.value, detail)
        else:
            _LOG.debug("%s rejection #%d: %s", reason.value, count, detail)
        return reason

    def _reject_step(self, reason: Rejection, detail: str, run: str) -> Rejection:
        """Reject a measurement the filter tried to use; extends its run of rejections."""
        self._reject(reason, detail)
        self._runs[run] += 1
        self._check_divergence()
        return reason

    def _check_time(self, time_s: float) -> Rejection | None:
        """OUT_OF_ORDER for old input; drops the state after a gap longer than max_gap_s."""
        assert self._state is not None
        dt = time_s - self._state.time_s
        if dt < 0.0:
            return self._reject_step(
                Rejection.OUT_OF_ORDER,
                f"time {time_s} s before state {self._state.time_s} s",
                _TIME_RUN,
            )
        max_gap = self._config.max_gap_s
        if max_gap is not None and dt > max_gap:
            _LOG.warning("gap of %.1f s > max_gap_s: re-initialising", dt)
            self._drop_state(diverged=False)
        return None

    def _check_range_gap(self, time_s: float) -> None:
        """Drop the state when ranges resume after more than max_range_gap_s without one."""
        max_gap = self._config.max_range_gap_s
        gap = time_s - self._last_range_time_s
        if max_gap is not None and gap > max_gap:
            _LOG.info("no range for %.0f s > max_range_gap_s: re-initialising", gap)
            self._drop_state(diverged=False)

    def _predict(self, time_s: float, run: str) -> tuple[FilterState, np.ndarray] | Rejection:
        """Propagate to ``time_s``, or reject NUMERICAL_FAILURE if the prior is not finite."""
        state = self._state
        assert state is not None
        omega = float(state.x[TURN_RATE]) if self._dim == 7 else self._turn_rate_rps
        if abs(omega) * (time_s - state.time_s) > _MAX_PROPAGATION_TURN_RAD:
            return self._reject_step(
                Rejection.NUMERICAL_FAILURE,
                f"turn of {omega} rad/s over {time_s - state.time_s} s",
                run,
            )
        with np.errstate(all="ignore"):
            prior, phi = predict(state, time_s, self._config, self._turn_rate_rps)
        if not (_finite(prior) and np.isfinite(phi).all()):
            return self._reject_step(
                Rejection.NUMERICAL_FAILURE, f"prediction to {time_s} s is not finite", run
            )
        return prior, phi

    def _accept(
        self, prior: FilterState, phi: np.ndarray, result: UpdateResult, kind: str
    ) -> Rejection | None:
        if not result.accepted:
            return self._reject_step(
                Rejection.INNOVATION_GATE,
                f"{kind} at {prior.time_s} s, innovation {result.innovation:.4g}, "
                f"NIS {result.nis:.4g}",
                kind,
            )
        if not (_finite(result.state) and math.isfinite(result.nis)):
            return self._reject_step(
                Rejection.NUMERICAL_FAILURE, f"{kind} update at {prior.time_s} s", kind
            )
        self._history.append(prior.time_s, prior, result.state, phi, kind)
        self._state = result.state
        self._runs[kind] = self._runs[_TIME_RUN] = 0
        if kind == _RANGE_RUN:
            self._last_range_time_s = result.state.time_s
            self._nis.append(result.nis)
            self._ranges_since_init += 1
        self._check_divergence()
        return None

    def _nis_mean(self) -> float | None:
        if len(self._nis) < self._config.nis_window:
            return None
        return math.fsum(self._nis) / len(self._nis)

    def _indicators(self) -> dict[DivergenceCause, float]:
        """Each divergence indicator as a fraction of its limit (>= 1: diverged)."""
        assert self._state is not None
        cfg = self._config
        nis_mean = self._nis_mean()
        return {
            DivergenceCause.POSITION_VARIANCE: _position_variance(self._state)
            / cfg.max_position_variance_m2,
            DivergenceCause.REJECTION_RUN: max(self._runs.values())
            / cfg.max_consecutive_rejections,
            DivergenceCause.NIS: 0.0 if nis_mean is None else nis_mean / cfg.nis_mean_limit,
            DivergenceCause.FIX_DISAGREEMENT: 0.0
            if cfg.max_fix_disagreements is None
            else self._fix_disagreements / cfg.max_fix_disagreements,
        }

    def _check_divergence(self) -> None:
        if self._state is None:
            return
        indicators = self._indicators()
        cause = max(indicators, key=indicators.__getitem__)
        if indicators[cause] < 1.0:
            return
        self._divergences += 1
        self._last_divergence = cause
        _LOG.warning(
            "divergence #%d at %.3f s (%s at %.3g × its limit): re-initialising from the next "
            "static fix",
            self._divergences,
            self._state.time_s,
            cause.value,
            indicators[cause],
        )
        self._drop_state(diverged=True)

    def _drop_state(self, *, diverged: bool) -> None:
        self._state = None
        self._diverged = diverged
        self._fix_candidates.clear()
        self._last_heading_rad = None

    def _start(self, state: FilterState) -> None:
        self._state = state
        self._fix_disagreements = 0
        self._last_range_time_s = state.time_s
        self._initialisations += 1
        self._ranges_since_init = 0
        self._nis.clear()
        self._runs = dict.fromkeys(self._runs, 0)
        self._history.append(state.time_s, state, state, np.eye(self._dim), "init")

    def _cycle_fix(self, m: RangeMeasurement) -> static_fix.StaticFix | None:
        """Collect ``m``; a static fix once one cycle holds ranges of >= 3 beacons, else None.

        Sets ``_fix_consistent``: the fix's normalised residuals pass the chi-square gate of
        ``fix_gate_probability`` with n − 2 degrees of freedom (three beacons give one).
        """
        candidates = self._fix_candidates
        candidates[m.beacon_id] = m
        for beacon_id in [
            b for b, c in candidates.items() if c.time_s < m.time_s - _STATIC_FIX_CYCLE_S
        ]:
            del candidates[beacon_id]
        if len(candidates) < 3:
            return None
        cfg = self._config
        ranges = list(candidates.values())
        variances = [
            r.variance_m2 if cfg.range_variance_m2 is None else cfg.range_variance_m2
            for r in ranges
        ]
        try:
            with np.errstate(all="ignore"):
                fix = static_fix.least_squares_fix(
                    np.array([(r.beacon_north_m, r.beacon_east_m) for r in ranges]),
                    np.array([r.range_m for r in ranges]),
                    np.array(variances),
                    # Start from the previous cycle's fix when recent (a few Gauss-Newton
                    # steps instead of many): fixes never start from the filter's state.
                    initial_ne=self._last_fix_ne if m.time_s - self._last_fix_s < 60.0 else None,
                    time_s=float(np.mean([r.time_s for r in ranges])),
                )
        except EstimationError as err:
            _LOG.warning("static fix failed at %.3f s: %s", m.time_s, err)
            return None
        candidates.clear()  # the next fix uses the next cycle's ranges
        self._last_fix_ne, self._last_fix_s = (fix.north_m, fix.east_m), m.time_s
        dof = len(ranges) - 2
        residual2 = float(np.sum(np.asarray(fix.residuals_m) ** 2 / np.asarray(variances)))
        self._fix_consistent = dof < 1 or residual2 <= _chi2_quantile(cfg.fix_gate_probability, dof)
        return fix

    def _try_initialise(self, m: RangeMeasurement) -> None:
        """Collect ranges for a static fix and start the filter when one is available."""
        if self._last_heading_rad is None:
            self._fix_candidates[m.beacon_id] = m
            return
        fix = self._cycle_fix(m)
        if fix is not None:
            self._start_from_fix(fix, m.time_s, self._last_heading_rad)

    def _start_from_fix(self, fix: static_fix.StaticFix, time_s: float, heading: float) -> None:
        cfg = self._config
        std = np.array(cfg.initial_std[: self._dim])
        P = np.diag(std**2)
        covariance = np.asarray(fix.covariance, dtype=float)
        if np.isfinite(covariance).all() and np.all(np.linalg.eigvalsh(covariance) > 0.0):
            P[:2, :2] = covariance
        P[HEADING, HEADING] = cfg.heading_variance_rad2
        x = np.zeros(self._dim)
        x[NORTH], x[EAST], x[HEADING] = fix.north_m, fix.east_m, heading
        x[SPEED] = cfg.initial_speed_mps
        x[CURRENT_NORTH], x[CURRENT_EAST] = cfg.initial_current_mps
        state = FilterState(time_s, x, P)
        if not _finite(state):
            self._reject(Rejection.NUMERICAL_FAILURE, f"static fix at {time_s} s")
            return
        self._start(state)

    def _check_against_fix(self, m: RangeMeasurement) -> None:
        """Count cycles whose static fix disagrees with the filter; restart from the fix."""
        limit = self._config.max_fix_disagreements
        if limit is None or self._state is None or m.time_s < self._next_fix_check_s:
            return
        fix = self._cycle_fix(m)
        if fix is None:
            return
        self._next_fix_check_s = fix.time_s + self._config.fix_check_interval_s
        if not self._fix_consistent:
            return  # the cycle's ranges disagree with each other (an outlier): no verdict
        state = self._state
        lag_s = abs(state.time_s - fix.time_s)
        combined = state.P[:2, :2] + np.asarray(fix.covariance) + np.eye(2) * (1.0 + lag_s) ** 2
        offset = state.x[:2] - np.array([fix.north_m, fix.east_m])
        try:
            distance2 = float(offset @ np.linalg.solve(combined, offset))
        except np.linalg.LinAlgError:
            return
        if not (math.isfinite(distance2) and distance2 > self._fix_gate):
            self._fix_disagreements = 0
            return
        self._fix_disagreements += 1
        if self._fix_disagreements >= limit:
            heading = float(state.x[HEADING])
            self._check_divergence()  # counts it and drops the state
            if self._state is None:
                self._start_from_fix(fix, state.time_s, heading)


@functools.cache
def _chi2_quantile(probability: float, dof: int) -> float:
    """Chi-square quantile (cached: scipy's costs ~0.1 ms a call)."""
    return float(chi2.ppf(probability, dof))


def _finite(state: FilterState) -> bool:
    """Mean and covariance finite, variances >= 0 (a NaN or inf anywhere makes a sum non-finite;
    one reduction each is several times cheaper than an element-wise test)."""
    return (
        math.isfinite(float(state.x.sum()))
        and math.isfinite(float(state.P.sum()))
        and float(state.P.diagonal().min()) >= 0.0
    )


def _position_variance(state: FilterState) -> float:
    return float(state.P[NORTH, NORTH] + state.P[EAST, EAST])
