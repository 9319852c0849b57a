"""Hybrid extended Kalman filter for the glider (Techy, Morgansen, Woolsey 2010, Sec. 4.2).

Room: the filter itself, as pure functions and records; what decides which measurement is used,
when the filter starts and restarts, is :mod:`lbl_estimator.supervisor`.

State x = (N, E, ψ, Va, Vx, Vy) in m, rad, m/s (eqs. 8-13), optionally with the turn rate ω (rad/s)
appended as a random-walk state. Between measurements the mean follows eq. 17 and the covariance
the Riccati ODE eq. 18; both are solved *exactly* rather than by Euler steps: with the turn rate
constant over an interval the unicycle flow has a closed form, Φ is the Jacobian of that flow map
(the solution of Φ̇ = AΦ, A of eq. 19, along the propagated mean) and the process noise is
Qd = ∫ Φ(t, s) W Φ(t, s)ᵀ ds, evaluated from power series in θ = ω·dt whose coefficients are
computed once (truncation error < 1e-13 relative for |θ| ≤ 0.5 rad; longer turns are split into
panels and composed, which is exact too). Then P⁻ = Φ P Φᵀ + Qd solves eq. 18 exactly.

Measurements are scalar updates (eqs. 20-24): an in-plane range (H of eqs. 21-22) or a compass
heading (innovation wrapped to (−π, π]), with the Joseph-form covariance update and a limit on
the normalised innovation squared (the gate; the caller chooses it, see :func:`gate_threshold`).
Settings come straight from the configuration's sections (:mod:`lbl_estimator.config`).
"""

from __future__ import annotations

import functools
import math
from statistics import NormalDist
from typing import NamedTuple

import numpy as np

from lbl_estimator.config import InitialStateConfig, NoiseConfig
from lbl_estimator.errors import EstimationError
from lbl_estimator.types import MotionModel, RangeMeasurement

__all__ = [
    "MAX_PROPAGATION_TURN_RAD",
    "FilterHistory",
    "FilterState",
    "HistoryBuffer",
    "UpdateResult",
    "gate_threshold",
    "is_finite",
    "position_variance_m2",
    "predict",
    "start_state",
    "state_dimension",
    "update_heading",
    "update_range",
    "wrap_angle",
]

NORTH, EAST, HEADING, SPEED, CURRENT_NORTH, CURRENT_EAST, TURN_RATE = range(7)
#: A prediction that would turn by more than this (|ω|·dt, rad) is refused as a numerical
#: failure: it is a wrong time stamp or a diverged turn rate, and would need |ω|·dt / 0.5 panels.
MAX_PROPAGATION_TURN_RAD = 2000.0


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


def _noise_psd(noise: NoiseConfig, dimension: int) -> tuple[float, ...]:
    if dimension == 7:
        return (*noise.process_noise_psd, noise.turn_rate_psd)
    return noise.process_noise_psd


def predict(
    state: FilterState, time_s: float, noise: NoiseConfig, turn_rate_rps: float = 0.0
) -> tuple[FilterState, np.ndarray]:
    """Propagate to ``time_s`` (s) exactly: eqs. 17-18 solved in closed form.

    Args:
        state: Current mean and covariance; 6 states (REPORT) or 7 (TURN_RATE_STATE).
        time_s: Target time, s; must not be earlier than ``state.time_s``.
        noise: The process noise W (``process_noise_psd``, and ``turn_rate_psd`` for 7 states).
        turn_rate_rps: Turn rate u held over the interval, rad/s (6 states; with 7 the ω state
            is used instead).

    Returns:
        The propagated state and the transition matrix Φ over the interval.

    Raises:
        EstimationError: ``time_s`` before the state, or a turn beyond
            :data:`MAX_PROPAGATION_TURN_RAD`.
    """
    dt = time_s - state.time_s
    if dt < 0.0:
        raise EstimationError(f"cannot predict backwards from {state.time_s} s to {time_s} s")
    d = len(state.x)
    if dt == 0.0:
        return FilterState(time_s, state.x, state.P), np.eye(d)
    omega = float(state.x[TURN_RATE]) if d == 7 else turn_rate_rps
    if abs(omega) * dt > MAX_PROPAGATION_TURN_RAD:
        raise EstimationError(f"turn of {omega} rad/s over {dt} s")
    panels = max(1, math.ceil(abs(omega) * dt / _MAX_PANEL_TURN_RAD))
    h = dt / panels
    w_psd = _noise_psd(noise, d)
    x, P, phi = _exact_step(state.x, state.P, h, omega, w_psd)
    for _ in range(panels - 1):
        x, P, phi_panel = _exact_step(x, P, h, omega, w_psd)
        phi = phi_panel @ phi
    return FilterState(time_s, x, P), phi


# --- measurement updates ----------------------------------------------------------------------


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
    state: FilterState, measurement: RangeMeasurement, nis_limit: float = math.inf
) -> UpdateResult:
    """Update with one in-plane range (eqs. 20-24, H of eqs. 21-22) at the state's time, with
    the measurement's own variance; refused (state unchanged) when its NIS exceeds
    ``nis_limit``.

    Raises:
        EstimationError: The predicted position is on the beacon (H undefined).
    """
    dn = float(state.x[NORTH]) - measurement.beacon_north_m
    de = float(state.x[EAST]) - measurement.beacon_east_m
    predicted = math.hypot(dn, de)
    if predicted < 1e-6:
        raise EstimationError(
            f"predicted position coincides with beacon {measurement.beacon_id}: "
            "range Jacobian undefined"
        )
    h_row = np.zeros(len(state.x))
    h_row[NORTH], h_row[EAST] = dn / predicted, de / predicted
    return _scalar_update(
        state, h_row, measurement.range_m - predicted, measurement.variance_m2, nis_limit
    )


def update_heading(
    state: FilterState, heading_rad: float, variance_rad2: float, nis_limit: float = math.inf
) -> UpdateResult:
    """Update with one compass heading (rad, variance rad²); the innovation is wrapped to
    (−π, π]; refused when its NIS exceeds ``nis_limit``."""
    h_row = np.zeros(len(state.x))
    h_row[HEADING] = 1.0
    return _scalar_update(
        state,
        h_row,
        wrap_angle(heading_rad - float(state.x[HEADING])),
        variance_rad2,
        nis_limit,
    )


def start_state(
    time_s: float,
    north_east_m: tuple[float, float],
    covariance_m2: np.ndarray,
    heading_rad: float,
    *,
    model: MotionModel,
    initial: InitialStateConfig,
    heading_variance_rad2: float,
) -> FilterState:
    """The state a filter starts from at a static fix (position m, its 2x2 covariance m²) and a
    compass heading (rad): speed and current from ``initial``, their spread from
    ``initial.std``; the fix's covariance (when finite and positive definite) and the compass
    variance replace the position's and the heading's."""
    dim = state_dimension(model)
    P = np.diag(np.array(initial.std[:dim]) ** 2)
    covariance = np.asarray(covariance_m2, dtype=float)
    if np.isfinite(covariance).all() and np.all(np.linalg.eigvalsh(covariance) > 0.0):
        P[:2, :2] = covariance
    P[HEADING, HEADING] = heading_variance_rad2
    x = np.zeros(dim)
    x[NORTH], x[EAST], x[HEADING] = north_east_m[0], north_east_m[1], heading_rad
    x[SPEED] = initial.speed_mps
    x[CURRENT_NORTH], x[CURRENT_EAST] = initial.current_north_mps, initial.current_east_mps
    return FilterState(time_s, x, P)


def is_finite(state: FilterState) -> bool:
    """Mean and covariance finite, variances >= 0 (a NaN or inf anywhere makes a sum non-finite;
    one reduction each is several times cheaper than an element-wise test)."""
    return (
        math.isfinite(float(state.x.sum()))
        and math.isfinite(float(state.P.sum()))
        and float(state.P.diagonal().min()) >= 0.0
    )


def position_variance_m2(state: FilterState) -> float:
    """P_NN + P_EE of a state, m²."""
    return float(state.P[NORTH, NORTH] + state.P[EAST, EAST])


# --- history ----------------------------------------------------------------------------------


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


class HistoryBuffer:
    """Epochs appended one at a time into preallocated arrays (doubled when full);
    :meth:`snapshot` gives them as a :class:`FilterHistory`."""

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
