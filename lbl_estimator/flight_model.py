"""The Seaglider's steady-flight hydrodynamic model: speed through the water and glide angle.

Estimation-core room (lbl_estimator): pure functions on NumPy arrays, no ROS, no files.

The model is that of Eriksen et al. (2001), *Seaglider: a long-range autonomous underwater
vehicle for oceanographic research*, IEEE J. Oceanic Eng. 26(4), Sec. II-B, as the Seaglider
basestation documents it. In steady, unaccelerated flight along a path at angle θ to the
horizontal (climbing positive), with pitch φ (nose up positive) and attack angle α = φ − θ
(degrees in the coefficients), dynamic pressure q = ρ₀U²/2 and reference area l² (hull length
l):

    lift  L = a α q l²                       (a = HD_A, 1/deg)
    drag  D = (b q^s + c α²) q l²            (b = HD_B, c = HD_C 1/deg², s = HD_S = −1/4)

balance the net buoyancy force B g (B = ρV − m, kg, positive up):

    across the path   a α q l² = −B g cos θ
    along the path    (b q^s + c α²) q l² = B g sin θ

so that c α² + a α tan θ + b q^s = 0. Two ways in:

- **From buoyancy and pitch** (the basestation's "hdm"): q = −B g cos θ / (a α l²) and the
  quadratic leave one unknown, α.
- **From vertical speed and pitch** (its "glide-slope model"): w = U sin θ gives
  q = ρ₀ w² / (2 sin²θ), and the quadratic again leaves α.

Each is solved here exactly, not by fixed-point iteration: the residual of the quadratic as a
function of |α| is positive as |α| → 0 (the b q^s term dominates) and the flight solution is its
first zero (the smaller root, the one the published iteration converges to; the larger is the
stalled branch). It is bracketed on a logarithmic grid of attack angles and refined by
bisection to 1e-9 deg. Where pitch and buoyancy (or vertical speed) have opposite signs, or no
root exists below ``MAX_ATTACK_DEG`` (nor below a vertical path), the glider is not in steady
flight (stalled, or turning at apogee): speed and angle are NaN. The cap is the range of attack
angles over which the Seaglider's lift and drag coefficients were regressed in flume tests
(0.5–10°, per the basestation documentation); beyond it the linear lift law does not hold. In
steady flight the attack angle is 1–3° (sg236 dive 3); the equations do have roots of 8–40° at
apogee (pitch −1° to −4° with the glider still heavy), which are not flight.

Speed U is referred to the reference density ρ₀ (the `.log`'s RHO), as the basestation does;
g = ``GRAVITY_M_S2``. ``lagged_flight`` adds the basestation's approximation of unsteady flight
(its steady speeds smoothed over ``UNSTEADY_LAG_S``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lbl_estimator.readers.seaglider import FlightModelParams

__all__ = [
    "GRAVITY_M_S2",
    "MAX_ATTACK_DEG",
    "UNSTEADY_LAG_S",
    "SteadyFlight",
    "lagged_flight",
    "steady_flight_from_buoyancy",
    "steady_flight_from_vertical_speed",
]

#: Gravity, m/s² (the basestation uses 9.82; the difference moves speeds by 0.07 %).
GRAVITY_M_S2 = 9.81
#: Largest attack angle the model holds for, deg.
MAX_ATTACK_DEG = 10.0
#: The basestation's lag of unsteady flight behind the steady solution, s (its `tau_i`).
UNSTEADY_LAG_S = 20.0
_GRID_POINTS = 600
_BISECTIONS = 60
_SMALLEST_ATTACK_DEG = 1e-6


@dataclass(frozen=True, eq=False)
class SteadyFlight:
    """The model's solution at each sample; NaN where the glider is not in steady flight.

    Attributes:
        speed_mps: Speed through the water along the path, m/s.
        glide_angle_rad: Path angle from the horizontal, climbing positive, rad.
        attack_angle_rad: Pitch minus glide angle, rad.
    """

    speed_mps: np.ndarray
    glide_angle_rad: np.ndarray
    attack_angle_rad: np.ndarray

    @property
    def horizontal_speed_mps(self) -> np.ndarray:
        """Horizontal speed through the water, m/s."""
        return self.speed_mps * np.cos(self.glide_angle_rad)

    @property
    def vertical_speed_mps(self) -> np.ndarray:
        """Vertical speed through the water, m/s, up positive."""
        return self.speed_mps * np.sin(self.glide_angle_rad)

    @property
    def flying(self) -> np.ndarray:
        """Where the model has a steady-flight solution."""
        return np.isfinite(self.speed_mps)


def _first_root(residual, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Smallest x in (low, high) per row where residual(x) turns from positive to ≤ 0, NaN where
    it does not on the grid. residual(x) takes and returns arrays of shape (rows, k)."""
    fraction = np.geomspace(1e-7, 1.0, _GRID_POINTS)
    grid = low[:, None] + (high - low)[:, None] * fraction[None, :]
    values = residual(grid)
    crossing = (values[:, :-1] > 0.0) & (values[:, 1:] <= 0.0)
    found = crossing.any(axis=1)
    first = np.argmax(crossing, axis=1)
    rows = np.arange(grid.shape[0])
    lo, hi = grid[rows, first], grid[rows, first + 1]
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        positive = residual(mid[:, None])[:, 0] > 0.0
        lo, hi = np.where(positive, mid, lo), np.where(positive, hi, mid)
    return np.where(found, 0.5 * (lo + hi), np.nan)


def _solve(
    pitch_rad: np.ndarray, sign: np.ndarray, q_of, params: FlightModelParams
) -> SteadyFlight:
    """Solve c α² + a α tan θ + b q^s = 0 for the attack-angle magnitude β = |α| (deg), with
    α = sign·β (sign = +1 descending), θ = φ − α and q = q_of(θ rad, α deg)."""
    pitch_deg = np.degrees(pitch_rad)
    ok = np.isfinite(pitch_deg) & (sign != 0.0) & (np.sign(pitch_deg) == -sign)
    pitch_deg, sign = np.where(ok, pitch_deg, -1.0), np.where(ok, sign, 1.0)
    # β ≤ MAX_ATTACK_DEG, and β < 90 − |φ| so that the path stays short of vertical.
    high = np.clip(90.0 - np.abs(pitch_deg) - 1e-9, 2.0 * _SMALLEST_ATTACK_DEG, MAX_ATTACK_DEG)

    def angles(beta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        alpha = sign[:, None] * beta
        theta = np.radians(pitch_deg[:, None] - alpha)
        return alpha, theta, q_of(theta, alpha, ok)

    def residual(beta: np.ndarray) -> np.ndarray:
        alpha, theta, q = angles(beta)
        with np.errstate(divide="ignore", invalid="ignore"):
            value = (
                params.hd_c * alpha**2
                + params.hd_a * alpha * np.tan(theta)
                + params.hd_b * q**params.hd_s
            )
        return np.where(np.isfinite(value), value, 1.0)

    beta = _first_root(residual, np.full(pitch_deg.shape, _SMALLEST_ATTACK_DEG), high)
    beta = np.where(ok, beta, np.nan)
    alpha, theta, q = (values[:, 0] for values in angles(beta[:, None]))
    speed = np.sqrt(2.0 * q / params.rho_kg_m3)
    flying = np.isfinite(speed) & (speed > 0.0)
    return SteadyFlight(
        speed_mps=np.where(flying, speed, np.nan),
        glide_angle_rad=np.where(flying, theta, np.nan),
        attack_angle_rad=np.where(flying, np.radians(alpha), np.nan),
    )


def _rows(*arrays: np.ndarray) -> list[np.ndarray]:
    broadcast = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in arrays))
    return [a.reshape(-1) for a in broadcast]


def steady_flight_from_buoyancy(
    buoyancy_kg: np.ndarray, pitch_rad: np.ndarray, params: FlightModelParams
) -> SteadyFlight:
    """Steady flight from net buoyancy B = ρV − m (kg, positive up) and pitch (rad)."""
    buoyancy, pitch = _rows(buoyancy_kg, pitch_rad)
    force = buoyancy * GRAVITY_M_S2
    area = params.length_m**2

    def q_of(theta: np.ndarray, alpha: np.ndarray, ok: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return (
                -np.where(ok, force, np.nan)[:, None] * np.cos(theta) / (params.hd_a * alpha * area)
            )

    return _solve(pitch, -np.sign(buoyancy), q_of, params)


def steady_flight_from_vertical_speed(
    vertical_speed_mps: np.ndarray, pitch_rad: np.ndarray, params: FlightModelParams
) -> SteadyFlight:
    """Steady flight from the observed vertical speed (m/s, up positive: −dz/dt) and pitch
    (rad). Internal waves and sensor noise in dz/dt pass straight into the speed."""
    w, pitch = _rows(vertical_speed_mps, pitch_rad)

    def q_of(theta: np.ndarray, _alpha: np.ndarray, ok: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            w_ok = np.where(ok, w, np.nan)[:, None]
            return 0.5 * params.rho_kg_m3 * w_ok**2 / np.sin(theta) ** 2

    return _solve(pitch, -np.sign(w), q_of, params)


def lagged_flight(
    time_s: np.ndarray, flight: SteadyFlight, lag_s: float = UNSTEADY_LAG_S
) -> SteadyFlight:
    """The basestation's approximation of unsteady flight: the steady solution's horizontal and
    vertical velocities, linearly interpolated onto a 1 s grid over the flying samples, smoothed
    by a centred triangular window of half-width lag_s (normalised by its area inside the
    record at the ends) and sampled back. Samples not flying stay NaN; attack angle is kept.
    time_s strictly increasing, s."""
    time_s = np.asarray(time_s, dtype=float)
    flying = flight.flying
    if np.count_nonzero(flying) < 2 or not lag_s >= 1.0:
        return flight
    t = time_s[flying]
    fine = np.arange(math.floor(t[0]), t[-1] + 1.0, 1.0)
    half = int(lag_s)
    window = 1.0 - np.abs(np.arange(-half + 1, half)) / half
    area = np.convolve(np.ones(fine.size), window, mode="same")
    smoothed = []
    for component in (flight.horizontal_speed_mps, flight.vertical_speed_mps):
        on_grid = np.interp(fine, t, component[flying])
        smoothed.append(np.interp(t, fine, np.convolve(on_grid, window, mode="same") / area))
    horizontal, vertical = smoothed
    speed = np.full(time_s.shape, np.nan)
    angle = np.full(time_s.shape, np.nan)
    speed[flying] = np.hypot(horizontal, vertical)
    angle[flying] = np.arctan2(vertical, horizontal)
    return SteadyFlight(speed, angle, flight.attack_angle_rad)
