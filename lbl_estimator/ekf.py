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
heading (innovation wrapped to (−π, π]), with the symmetric rank-one covariance update
P − K S Kᵀ (2-D position fixes: the Joseph form) and a limit on the normalised innovation
squared (the gate; the caller chooses it, see :func:`gate_threshold`).
Settings come straight from the configuration's sections (:mod:`lbl_estimator.config`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from statistics import NormalDist
from typing import NamedTuple

import numpy as np

from lbl_estimator.config import (
    DepthSource,
    EstimatorConfig,
    InitialStateConfig,
    NoiseConfig,
    RangeBias,
)
from lbl_estimator.errors import ConfigError, EstimationError
from lbl_estimator.types import MotionModel, PositionFix, RangeMeasurement

__all__ = [
    "MAX_PROPAGATION_TURN_RAD",
    "FilterHistory",
    "FilterState",
    "HistoryBuffer",
    "StateLayout",
    "UpdateResult",
    "all_finite",
    "gate_threshold",
    "ground_velocity",
    "is_finite",
    "position_variance_m2",
    "predict",
    "start_state",
    "state_dimension",
    "update_heading",
    "update_position",
    "update_range",
    "update_slant",
    "update_speed",
    "wrap_angle",
]

NORTH, EAST, HEADING, SPEED, CURRENT_NORTH, CURRENT_EAST, TURN_RATE = range(7)
#: A prediction that would turn by more than this (|ω|·dt, rad) is refused as a numerical
#: failure: it is a wrong time stamp or a diverged turn rate, and would need |ω|·dt / 0.5 panels.
MAX_PROPAGATION_TURN_RAD = 2000.0


def state_dimension(model: MotionModel) -> int:
    """Number of states of ``model`` (6 or 7)."""
    return 7 if model is MotionModel.TURN_RATE_STATE else 6


class StateLayout(NamedTuple):
    """The states a filter carries: the kinematic core of ``model`` (6 or 7: N, E, ψ, Va, Vx,
    Vy and, for TURN_RATE_STATE, ω), then the slant-range biases (m, first-order Gauss-Markov;
    ``bias``: none, one common to every beacon, or one per beacon of ``beacons``), then the
    depth z (m, positive down) and its rate w (m/s, a random walk) if ``depth``."""

    model: MotionModel
    bias: RangeBias = RangeBias.NONE
    depth: bool = False
    beacons: tuple[int, ...] = ()

    @classmethod
    def from_config(cls, config: EstimatorConfig, beacons: Sequence[int] = ()) -> StateLayout:
        """The states ``config`` asks for (``motion_model``, ``range_bias``, ``vehicle.depth``);
        ``beacons``: the beacon ids of the record, for per-beacon biases.

        Raises:
            ConfigError: Per-beacon biases without the beacons.
        """
        if config.range_bias is RangeBias.PER_BEACON and not beacons:
            raise ConfigError("range_bias", "per_beacon needs the record's beacons (offline)")
        return cls(
            config.motion_model,
            bias=config.range_bias,
            depth=config.vehicle.depth is DepthSource.STATE,
            beacons=tuple(sorted(set(beacons)))
            if config.range_bias is RangeBias.PER_BEACON
            else (),
        )

    @property
    def core(self) -> int:
        """Number of kinematic states (6 or 7)."""
        return state_dimension(self.model)

    @property
    def biases(self) -> int:
        """Number of range-bias states."""
        if self.bias is RangeBias.PER_BEACON:
            return len(self.beacons)
        return int(self.bias is RangeBias.COMMON)

    @property
    def dimension(self) -> int:
        """Number of states."""
        return self.core + self.biases + 2 * int(self.depth)

    @property
    def bias_indices(self) -> range:
        """Indices of the range biases (empty without)."""
        return range(self.core, self.core + self.biases)

    def bias_index(self, beacon_id: int) -> int | None:
        """Index of the bias of ``beacon_id``'s ranges, or None without biases.

        Raises:
            EstimationError: Per-beacon biases and a beacon not among :attr:`beacons`.
        """
        if self.bias is RangeBias.COMMON:
            return self.core
        if self.bias is RangeBias.NONE:
            return None
        if beacon_id not in self.beacons:
            raise EstimationError(f"beacon {beacon_id} has no range-bias state")
        return self.core + self.beacons.index(beacon_id)

    @property
    def depth_index(self) -> int | None:
        """Index of the depth (its rate follows), or None."""
        return self.core + self.biases if self.depth else None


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
    """Outcome of one update: the new state (unchanged if rejected), the innovation (m or rad;
    of a position fix its norm, m), its normalised square (dimensionless), whether the gate
    accepted it, and for a scalar update its measurement row H and variance (m², rad²), which
    the history keeps for the noise estimation."""

    state: FilterState
    innovation: float
    nis: float
    accepted: bool
    h_row: np.ndarray | None = None
    variance: float = math.nan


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
_SERIES_AT_ZERO: list[complex] = _SERIES[:, 0].tolist()
_POWERS = np.arange(_SERIES_TERMS)


@functools.cache
def _identity(d: int) -> np.ndarray:
    """The d×d identity, made once per dimension (read-only: copy before writing)."""
    eye = np.eye(d)
    eye.setflags(write=False)
    return eye


def _series_values(theta: float) -> list[complex]:
    """The ten series at θ (rad) as Python numbers: the scalar arithmetic of a step on them
    costs a fraction of numpy scalars' (and gives the same IEEE results)."""
    if theta == 0.0:
        return _SERIES_AT_ZERO
    values: list[complex] = (_SERIES @ np.power(1j * theta, _POWERS)).tolist()
    return values


def _exact_step(
    x: np.ndarray, h: float, omega: float, w_psd: tuple[float, ...]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One interval of length h (s) with constant turn rate ω (rad/s) of the kinematic core
    (6 or 7 states): (x, Φ, Qd).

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

    phi = _identity(d).copy()
    phi[NORTH, HEADING], phi[EAST, HEADING] = -va * dz0.imag, va * dz0.real
    phi[NORTH, SPEED], phi[EAST, SPEED] = dz0.real, dz0.imag
    phi[NORTH, CURRENT_NORTH] = phi[EAST, CURRENT_EAST] = h

    h2 = h * h
    if d == 7:
        dy0 = 1j * va * c * (series[_Y0] * h2)  # i·Va ∫_0^h r e^{iψ(r)} dr
        phi[NORTH, TURN_RATE], phi[EAST, TURN_RATE] = dy0.real, dy0.imag
        phi[HEADING, TURN_RATE] = h
    return x_new, phi, _discrete_process_noise(h, c, va, series, w_psd)


def _discrete_process_noise(
    h: float, c: complex, va: float, series: list[complex], w_psd: tuple[float, ...]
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

    q = [[0.0] * d for _ in range(d)]  # filled as Python numbers: far cheaper than numpy's items
    q[NORTH][NORTH], q[EAST][EAST] = q_nn, q_ee
    q[NORTH][EAST] = q[EAST][NORTH] = q_ne
    q[NORTH][HEADING] = q[HEADING][NORTH] = cross_psi.real
    q[EAST][HEADING] = q[HEADING][EAST] = cross_psi.imag
    q[NORTH][SPEED] = q[SPEED][NORTH] = cross_va.real
    q[EAST][SPEED] = q[SPEED][EAST] = cross_va.imag
    q[NORTH][CURRENT_NORTH] = q[CURRENT_NORTH][NORTH] = 0.5 * w_vx * h2
    q[EAST][CURRENT_EAST] = q[CURRENT_EAST][EAST] = 0.5 * w_vy * h2
    q[HEADING][HEADING] = w_psi * h
    q[SPEED][SPEED] = w_va * h
    q[CURRENT_NORTH][CURRENT_NORTH] = w_vx * h
    q[CURRENT_EAST][CURRENT_EAST] = w_vy * h

    if d == 7:
        w_omega = w_psd[TURN_RATE]
        # turn-rate noise: position part i·Va·c·y(s), heading part τ
        h4, h5 = h3 * h, h3 * h2
        sq = -w_omega * va2 * c2 * (h5 * series[_YY])
        absq = w_omega * va2 * (h5 * series[_YA].real)
        i_va_c = 1j * va * c
        cross_tau = w_omega * i_va_c * (h4 * series[_YT])
        cross_one = w_omega * i_va_c * (h3 * series[_Y1])
        q[NORTH][NORTH] += 0.5 * (absq + sq.real)
        q[EAST][EAST] += 0.5 * (absq - sq.real)
        q[NORTH][EAST] += 0.5 * sq.imag
        q[EAST][NORTH] = q[NORTH][EAST]
        q[NORTH][HEADING] += cross_tau.real
        q[EAST][HEADING] += cross_tau.imag
        q[HEADING][NORTH], q[HEADING][EAST] = q[NORTH][HEADING], q[EAST][HEADING]
        q[NORTH][TURN_RATE] = q[TURN_RATE][NORTH] = cross_one.real
        q[EAST][TURN_RATE] = q[TURN_RATE][EAST] = cross_one.imag
        q[HEADING][HEADING] += w_omega * h3 / 3.0
        q[HEADING][TURN_RATE] = q[TURN_RATE][HEADING] = 0.5 * w_omega * h2
        q[TURN_RATE][TURN_RATE] = w_omega * h
    return np.array(q)


def _noise_psd(noise: NoiseConfig, core: int) -> tuple[float, ...]:
    if core == 7:
        return (*noise.process_noise_psd, noise.turn_rate_psd)
    return noise.process_noise_psd


def bias_step(std_m: float, time_s: float, h: float) -> tuple[float, float]:
    """Transition a = exp(−h/τ) and process variance σ² (1 − a²) (m²) of one range bias over
    h (s): a first-order Gauss-Markov process of stationary σ = ``std_m`` (m) and correlation
    time τ = ``time_s`` (s) (the filter's ``noise.range_bias_*``; the batch smoother's too)."""
    a = math.exp(-h / time_s)
    return a, std_m**2 * -math.expm1(-2.0 * h / time_s)


def _auxiliary_step(
    layout: StateLayout, noise: NoiseConfig, h: float
) -> tuple[np.ndarray, np.ndarray]:
    """Φ and Qd over h (s) of the states after the kinematic core: the range biases
    (:func:`bias_step`) and the depth with its rate (a random walk on the rate, noise-free
    depth)."""
    n = layout.dimension - layout.core
    phi, q = np.eye(n), np.zeros((n, n))
    k = layout.biases
    if k:
        a, variance = bias_step(noise.range_bias_std_m, noise.range_bias_time_s, h)
        phi[range(k), range(k)] = a
        q[range(k), range(k)] = variance
    if layout.depth:
        w = noise.vertical_speed_psd
        phi[k, k + 1] = h
        q[k, k], q[k, k + 1], q[k + 1, k + 1] = w * h**3 / 3.0, w * h * h / 2.0, w * h
        q[k + 1, k] = q[k, k + 1]
    return phi, q


def predict(
    state: FilterState,
    time_s: float,
    noise: NoiseConfig,
    turn_rate_rps: float = 0.0,
    layout: StateLayout | None = None,
) -> tuple[FilterState, np.ndarray]:
    """Propagate to ``time_s`` (s) exactly: eqs. 17-18 solved in closed form.

    Args:
        state: Current mean and covariance of ``layout``.
        time_s: Target time, s; must not be earlier than ``state.time_s``.
        noise: The process noise W (``process_noise_psd``, ``turn_rate_psd`` for 7 core states,
            ``range_bias_psd`` and ``vertical_speed_psd`` for those states).
        turn_rate_rps: Turn rate u held over the interval, rad/s (REPORT; with
            TURN_RATE_STATE the ω state is used instead).
        layout: The states of ``state``; None: the kinematic core alone, the model from the
            state's dimension (6 REPORT, 7 TURN_RATE_STATE).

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
    if layout is None:
        layout = StateLayout(MotionModel.TURN_RATE_STATE if d == 7 else MotionModel.REPORT)
    core = layout.core
    omega = float(state.x[TURN_RATE]) if core == 7 else turn_rate_rps
    if abs(omega) * dt > MAX_PROPAGATION_TURN_RAD:
        raise EstimationError(f"turn of {omega} rad/s over {dt} s")
    panels = max(1, math.ceil(abs(omega) * dt / _MAX_PANEL_TURN_RAD))
    h = dt / panels
    w_psd = _noise_psd(noise, core)
    x, P = state.x[:core], state.P
    if d > core:
        phi_aux, q_aux = _auxiliary_step(layout, noise, h)
        x_aux = phi_aux @ state.x[core:]
        for _ in range(panels - 1):
            x_aux = phi_aux @ x_aux
    phi_total: np.ndarray | None = None
    for _ in range(panels):
        x, phi, q = _exact_step(x, h, omega, w_psd)
        if d > core:
            phi = _block_diagonal(phi, phi_aux)
            q = _block_diagonal(q, q_aux)
        P = phi @ P @ phi.T + q
        phi_total = phi if phi_total is None else phi @ phi_total
    assert phi_total is not None
    if d > core:
        x = np.concatenate([x, x_aux])
    return FilterState(time_s, x, P), phi_total


def _block_diagonal(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    n, m = len(a), len(b)
    out = np.zeros((n + m, n + m))
    out[:n, :n], out[n:, n:] = a, b
    return out


# --- measurement updates ----------------------------------------------------------------------


def _scalar_update(
    state: FilterState,
    h_row: np.ndarray,
    innovation: float,
    variance: float,
    threshold: float,
    *,
    state_index: int | None = None,
) -> UpdateResult:
    """Scalar EKF update (eqs. 20, 23) in the symmetric rank-one form P − K S Kᵀ.

    ``state_index``: the one state a measurement with H = e_k observes (compass, speed); P Hᵀ is
    then P's column k and H P Hᵀ its diagonal entry, read instead of multiplied.

    With u = P Hᵀ / √S (S = H P Hᵀ + R) the gain is K = u / √S and the update is x + K·ν,
    P − u uᵀ: uᵢuⱼ = uⱼuᵢ exactly, so P − u uᵀ is as symmetric as P, and the result is
    symmetrised once against the prediction's rounding. With the optimal gain used here this
    equals the Joseph form (I − K H) P (I − K H)ᵀ + K R Kᵀ in exact arithmetic, at a fifth of
    its numpy calls; its diagonal could only turn negative for R below ~1e-15 H P Hᵀ, and the
    caller refuses any state with a negative variance (:func:`is_finite`).
    """
    P = state.P
    if state_index is None:
        ph = P @ h_row
        s = float(h_row @ ph) + variance
    else:
        ph = P[:, state_index]
        s = float(P[state_index, state_index]) + variance
    nis = innovation * innovation / s
    if nis > threshold:
        return UpdateResult(state, innovation, nis, False, h_row, variance)
    root_s = math.sqrt(s)
    u = ph / root_s
    x = state.x + u * (innovation / root_s)
    if math.isfinite(x[HEADING]):  # a non-finite result is the caller's to reject
        x[HEADING] = wrap_angle(float(x[HEADING]))
    P_new = P - u[:, None] * u
    return UpdateResult(
        FilterState(state.time_s, x, 0.5 * (P_new + P_new.T)),
        innovation,
        nis,
        True,
        h_row,
        variance,
    )


def update_range(
    state: FilterState,
    measurement: RangeMeasurement,
    nis_limit: float = math.inf,
    layout: StateLayout | None = None,
) -> UpdateResult:
    """Update with one in-plane range (eqs. 20-24, H of eqs. 21-22) at the state's time, with
    the measurement's own variance; refused (state unchanged) when its NIS exceeds
    ``nis_limit``.

    With a range bias b in ``layout`` (a slant-range bias, as for :func:`update_slant`) the
    prediction is the in-plane range of the biased slant range, sqrt((R3D + b)² − δz²), with
    R3D = sqrt(p² + δz²) from the horizontal distance p and the depth difference
    δz² = R3D_meas² − R_meas² the measurement was projected with; ∂/∂b = (R3D + b) / R.

    Raises:
        EstimationError: The predicted position is on the beacon (H undefined), or the biased
            slant range is not longer than the depth difference (no in-plane range).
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
    bias = None if layout is None else layout.bias_index(measurement.beacon_id)
    if bias is None:
        h_row[NORTH], h_row[EAST] = dn / predicted, de / predicted
    else:
        slant, in_plane = measurement.slant_range_m, measurement.range_m
        depth_sq = max((slant - in_plane) * (slant + in_plane), 0.0)
        slant_predicted = math.sqrt(predicted * predicted + depth_sq)
        biased = slant_predicted + float(state.x[bias])
        if not biased * biased > depth_sq:
            raise EstimationError(
                f"biased slant range {biased} m to beacon {measurement.beacon_id} is not "
                "longer than the depth difference"
            )
        predicted = math.sqrt(biased * biased - depth_sq)
        by_distance = biased / (predicted * slant_predicted)
        h_row[NORTH], h_row[EAST] = dn * by_distance, de * by_distance
        h_row[bias] = biased / predicted
    return _scalar_update(
        state, h_row, measurement.range_m - predicted, measurement.variance_m2, nis_limit
    )


def ground_velocity(x: np.ndarray) -> tuple[float, float]:
    """Velocity over ground (north, east) of a state, m/s: Va (cos ψ, sin ψ) + (Vx, Vy)."""
    va, psi = float(x[SPEED]), float(x[HEADING])
    return (
        va * math.cos(psi) + float(x[CURRENT_NORTH]),
        va * math.sin(psi) + float(x[CURRENT_EAST]),
    )


def update_slant(
    state: FilterState,
    measurement: RangeMeasurement,
    layout: StateLayout,
    nis_limit: float = math.inf,
) -> UpdateResult:
    """Update with one round trip of the slant-range model at the state's time: the mean of its
    two legs' 3-D lengths (``measurement.round_trip``), the vehicle's transducer on each leg at
    its reference point moved by the ground velocity over the leg's delay, plus its lever arm;
    its depth given, or the depth state (moved by its rate); plus the range bias state if any.
    H carries every state the prediction depends on (position, heading, speed, current, bias,
    depth). Refused (state unchanged) when the NIS exceeds ``nis_limit``.

    Raises:
        EstimationError: No round trip, or a leg of zero length (H undefined).
    """
    trip = measurement.round_trip
    if trip is None:
        raise EstimationError("update_slant needs a range with its round trip")
    x = state.x
    psi, va = float(x[HEADING]), float(x[SPEED])
    cos_psi, sin_psi = math.cos(psi), math.sin(psi)
    v_north, v_east = ground_velocity(x)
    depth_index = layout.depth_index
    h_row = np.zeros(len(x))
    predicted = 0.0
    for leg in (0, 1):
        delay = trip.vehicle_delay_s[leg]
        offset = trip.vehicle_offset_ned_m[leg]
        beacon = trip.beacon_ned_m[leg]
        if trip.vehicle_depth_m is not None:
            depth = trip.vehicle_depth_m[leg]
        elif depth_index is not None:
            depth = float(x[depth_index] + x[depth_index + 1] * delay)
        else:
            raise EstimationError("a range without the vehicle depth needs the depth state")
        dn = float(x[NORTH]) + v_north * delay + offset[0] - beacon[0]
        de = float(x[EAST]) + v_east * delay + offset[1] - beacon[1]
        dz = depth + offset[2] - beacon[2]
        length = math.sqrt(dn * dn + de * de + dz * dz)
        if length < 1e-6:
            raise EstimationError(
                f"vehicle transducer on beacon {measurement.beacon_id}: range Jacobian undefined"
            )
        predicted += 0.5 * length
        un, ue, uz = 0.5 * dn / length, 0.5 * de / length, 0.5 * dz / length
        h_row[NORTH] += un
        h_row[EAST] += ue
        h_row[HEADING] += delay * va * (ue * cos_psi - un * sin_psi)
        h_row[SPEED] += delay * (un * cos_psi + ue * sin_psi)
        h_row[CURRENT_NORTH] += delay * un
        h_row[CURRENT_EAST] += delay * ue
        if trip.vehicle_depth_m is None and depth_index is not None:
            h_row[depth_index] += uz
            h_row[depth_index + 1] += delay * uz
    bias = layout.bias_index(measurement.beacon_id)
    if bias is not None:
        predicted += float(x[bias])
        h_row[bias] = 1.0
    return _scalar_update(
        state, h_row, measurement.range_m - predicted, measurement.variance_m2, nis_limit
    )


def update_position(
    state: FilterState, fix: PositionFix, nis_limit: float = math.inf
) -> UpdateResult:
    """Update with a position fix (north, east, each with ``fix.variance_m2``) at the state's
    time: a 2-D update, Joseph form, refused when its NIS (2 degrees of freedom) exceeds
    ``nis_limit``; ``innovation`` is the distance to the fix, m."""
    x, P = state.x, state.P
    innovation = np.array([fix.north_m - x[NORTH], fix.east_m - x[EAST]])
    s = P[:2, :2] + fix.variance_m2 * np.eye(2)
    try:
        s_inv = np.linalg.inv(s)
    except np.linalg.LinAlgError as err:
        raise EstimationError(f"position fix at {fix.time_s} s: singular S") from err
    nis = float(innovation @ s_inv @ innovation)
    distance = float(np.hypot(*innovation))
    if nis > nis_limit:
        return UpdateResult(state, distance, nis, False)
    gain = P[:, :2] @ s_inv
    x_new = x + gain @ innovation
    if math.isfinite(x_new[HEADING]):
        x_new[HEADING] = wrap_angle(float(x_new[HEADING]))
    a = _identity(len(x)).copy()
    a[:, :2] -= gain
    P_new = a @ P @ a.T + fix.variance_m2 * (gain @ gain.T)
    return UpdateResult(
        FilterState(state.time_s, x_new, 0.5 * (P_new + P_new.T)), distance, nis, True
    )


def update_speed(
    state: FilterState, speed_mps: float, variance_m2s2: float, nis_limit: float = math.inf
) -> UpdateResult:
    """Update with a measurement of the speed through the water Va (m/s, variance (m/s)²; e.g.
    0 at the surface, where the glider does not fly); refused when its NIS exceeds
    ``nis_limit``."""
    h_row = np.zeros(len(state.x))
    h_row[SPEED] = 1.0
    return _scalar_update(
        state, h_row, speed_mps - float(state.x[SPEED]), variance_m2s2, nis_limit, state_index=SPEED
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
        state_index=HEADING,
    )


def start_state(
    time_s: float,
    north_east_m: tuple[float, float],
    covariance_m2: np.ndarray,
    heading_rad: float,
    *,
    initial: InitialStateConfig,
    heading_variance_rad2: float,
    model: MotionModel | None = None,
    layout: StateLayout | None = None,
    depth_m: float = 0.0,
    bias_std_m: float = math.nan,
) -> FilterState:
    """The state a filter starts from at a static fix (position m, its 2x2 covariance m²) and a
    compass heading (rad): speed and current from ``initial``, their spread from
    ``initial.std``; the fix's covariance (when finite and positive definite) and the compass
    variance replace the position's and the heading's. The states after the core (``layout``;
    None: the core of ``model``) start at bias 0 with ``bias_std_m`` (m, the biases' stationary
    spread; needed when there are biases) and at ``depth_m`` (m) with rate 0, with the spreads
    of ``initial``."""
    layout = layout if layout is not None else StateLayout(model or MotionModel.REPORT)
    core = layout.core
    P = np.zeros((layout.dimension, layout.dimension))
    P[:core, :core] = np.diag(np.array(initial.std[:core]) ** 2)
    covariance = np.asarray(covariance_m2, dtype=float)
    if np.isfinite(covariance).all() and np.all(np.linalg.eigvalsh(covariance) > 0.0):
        P[:2, :2] = covariance
    P[HEADING, HEADING] = heading_variance_rad2
    x = np.zeros(layout.dimension)
    x[NORTH], x[EAST], x[HEADING] = north_east_m[0], north_east_m[1], heading_rad
    x[SPEED] = initial.speed_mps
    x[CURRENT_NORTH], x[CURRENT_EAST] = initial.current_north_mps, initial.current_east_mps
    _start_auxiliary(x, P, layout, initial, depth_m=depth_m, bias_std_m=bias_std_m)
    return FilterState(time_s, x, P)


def start_from_motion(
    time_s: float,
    position_velocity: np.ndarray,
    covariance: np.ndarray,
    heading_rad: float,
    *,
    layout: StateLayout,
    initial: InitialStateConfig,
    heading_variance_rad2: float,
    depth_m: float = 0.0,
    bias_std_m: float = math.nan,
) -> FilterState:
    """The state a filter starts from at a kinematic fit: position and ground velocity (north,
    east, v_north, v_east; m, m/s) with their 4x4 covariance, and a compass heading (rad).

    The configured prior on (Va, Vx, Vy) (``initial``: means and ``std``) is conditioned on
    the fitted ground velocity v = Va (cos ψ, sin ψ) + (Vx, Vy), position jointly (information
    form: the position has no prior), so the split between speed through the water and current
    follows the prior's spreads and the sum is the fit's; ω (turn_rate_state) starts at 0.
    """
    state = start_state(
        time_s,
        (0.0, 0.0),
        np.full((2, 2), np.nan),
        heading_rad,
        initial=initial,
        heading_variance_rad2=heading_variance_rad2,
        layout=layout,
        depth_m=depth_m,
        bias_std_m=bias_std_m,
    )
    x, P = state.x.copy(), state.P.copy()
    unknowns = [NORTH, EAST, SPEED, CURRENT_NORTH, CURRENT_EAST]
    prior_mean = x[[SPEED, CURRENT_NORTH, CURRENT_EAST]]
    prior_information = np.zeros((5, 5))
    prior_information[2:, 2:] = np.diag(
        1.0 / np.array([P[k, k] for k in (SPEED, CURRENT_NORTH, CURRENT_EAST)])
    )
    design = np.zeros((4, 5))  # (position, velocity) from (N, E, Va, Vx, Vy)
    design[0, 0] = design[1, 1] = 1.0
    design[2, 2], design[3, 2] = math.cos(heading_rad), math.sin(heading_rad)
    design[2, 3] = design[3, 4] = 1.0
    fit_information = design.T @ np.linalg.solve(covariance, design)
    information = prior_information + fit_information
    rhs = prior_information[:, 2:] @ prior_mean + design.T @ np.linalg.solve(
        covariance, np.asarray(position_velocity, dtype=float)
    )
    posterior = np.linalg.inv(information)
    mean = posterior @ rhs
    x[unknowns] = mean
    P[np.ix_(unknowns, unknowns)] = 0.5 * (posterior + posterior.T)
    return FilterState(time_s, x, P)


def _start_auxiliary(
    x: np.ndarray,
    P: np.ndarray,
    layout: StateLayout,
    initial: InitialStateConfig,
    *,
    depth_m: float,
    bias_std_m: float,
) -> None:
    for k in layout.bias_indices:
        P[k, k] = bias_std_m**2
    if layout.depth_index is not None:
        k = layout.depth_index
        x[k] = depth_m
        P[k, k] = initial.depth_std_m**2
        P[k + 1, k + 1] = initial.vertical_speed_std_mps**2


def all_finite(a: np.ndarray) -> bool:
    """No NaN or inf in ``a`` (one anywhere makes the sum non-finite; on a filter's small arrays
    summing the Python list is several times cheaper than numpy's element-wise test or sum)."""
    return math.isfinite(sum(a.ravel().tolist()))


def is_finite(state: FilterState) -> bool:
    """Mean and covariance finite (:func:`all_finite`), variances >= 0."""
    return all_finite(state.x) and all_finite(state.P) and min(state.P.diagonal().tolist()) >= 0.0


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
        kind: "range", "heading", "position" or "init", shape (n,).
        h_row: Measurement row H of a scalar update (range, heading), (n, d); NaN otherwise.
        innovation: Its innovation (m, rad), (n,); NaN otherwise.
        variance: Its measurement variance (m², rad²), (n,); NaN otherwise.
    """

    time_s: np.ndarray
    x_prior: np.ndarray
    P_prior: np.ndarray
    x_post: np.ndarray
    P_post: np.ndarray
    transition: np.ndarray
    kind: np.ndarray
    h_row: np.ndarray
    innovation: np.ndarray
    variance: np.ndarray


class HistoryBuffer:
    """Epochs appended one at a time into preallocated arrays (doubled when full);
    :meth:`snapshot` gives them as a :class:`FilterHistory`."""

    def __init__(self, dim: int, capacity: int = 1024) -> None:
        self._n = 0
        # time, x_prior, P_prior, x_post, P_post, transition, h_row, innovation, variance
        shapes = ((), (dim,), (dim, dim), (dim,), (dim, dim), (dim, dim), (dim,), (), ())
        self._numeric = [np.empty((capacity, *shape)) for shape in shapes]
        self._kind = np.empty(capacity, dtype="<U8")

    def append(
        self,
        time_s: float,
        prior: FilterState,
        post: FilterState,
        transition: np.ndarray,
        kind: str,
        *,
        update: UpdateResult | None = None,
    ) -> None:
        """One epoch; ``update`` (a scalar update's result) gives its H, innovation and
        variance."""
        n = self._n
        if n == len(self._kind):
            self._numeric = [np.concatenate([a, np.empty_like(a)]) for a in self._numeric]
            self._kind = np.concatenate([self._kind, np.empty_like(self._kind)])
        t, x_prior, P_prior, x_post, P_post, phi, h_row, innovation, variance = self._numeric
        t[n], x_prior[n], P_prior[n] = time_s, prior.x, prior.P
        x_post[n], P_post[n], phi[n] = post.x, post.P, transition
        if update is not None and update.h_row is not None:
            h_row[n], innovation[n], variance[n] = update.h_row, update.innovation, update.variance
        else:
            h_row[n], innovation[n], variance[n] = math.nan, math.nan, math.nan
        self._kind[n] = kind
        self._n = n + 1

    def snapshot(self) -> FilterHistory:
        n = self._n
        arrays = (a[:n].copy() for a in self._numeric)
        t, x_prior, P_prior, x_post, P_post, phi, h_row, innovation, variance = arrays
        return FilterHistory(
            t,
            x_prior,
            P_prior,
            x_post,
            P_post,
            phi,
            self._kind[:n].copy(),
            h_row,
            innovation,
            variance,
        )
