"""Batch maximum-a-posteriori smoother over a whole record (constant-turn model, ω as a state).

The unknowns are the 7-state x = (N, E, ψ, Va, Vx, Vy, ω) at every measurement epoch (m, m, rad,
m/s, m/s, m/s, rad/s). Between epochs the state follows the exact constant-turn solution of the
report's unicycle (eqs. 8-13 with ψ̇ = ω) plus white noise of power spectral density ``psd`` on ψ,
Va, Vx, Vy and ω (random walks; N and E are noise-free kinematics, as in the report). With
``range_bias_std_m`` > 0 an eighth state b (m) is a slant-range bias common to all ranges, a
first-order Gauss-Markov process (stationary σ ``range_bias_std_m``, correlation time
``range_bias_time_s``, as the filter's ``range_bias: common``): b_{k+1} = a_k b_k + w_k with
a_k = exp(−Δt_k/τ) and var w_k = σ²(1 − a_k²), b_0 ~ N(0, σ²); an in-plane range measures
|p + o − beacon| + g b with g = ∂R/∂R3D = R3D/R. Without it, time-correlated range errors would
be treated as white and the covariance would claim far too much. o is the range's known offset
from the estimated point p to the transducer (``MeasurementRecord.transducer_offset_ne``; zero
unless given), e.g. a ship's lever arm from its GNSS antenna rotated by the measured attitude:
p is then the antenna's smooth path, and the transducer's sway with the ship's pitch and roll
is in the model instead of in the errors. The cost is

    |L0⁻¹ (x_0 − x̄_0)|² + Σ_k |Q_k^{-1/2} (x_{k+1} − f(x_k, Δt_k))|² + Σ ρ(ranges) + Σ headings
        + Σ position fixes + Σ surface speeds,

each measurement residual divided by its standard deviation, Q_k the discretised process noise
(fixed at the initial guess). A glider's day adds what the filter takes from its files
(:meth:`~lbl_estimator.supervisor.TrackSupervisor.add_position` and ``add_surfacing``): each
surface GPS fix measures (N, E) with its own variance per axis; where a dive starts or ends, Va
jumps (variance ``speed_release_std_mps``² added to Q on Va of the interval ending there), and
at each surfacing Va = 0 is measured with σ ``surface_speed_std_mps`` (the glider does not fly
at the surface, it drifts with the current). ρ is a robust loss on the whitened range residual
r: plain least squares r² for |r| ≤ c, and beyond c Cauchy's logarithmic tail c² (1 + 2 ln(|r|/c)),
continuous with its slope at c (c = ``robust_threshold_sigma``; None gives ρ(r) = r²). A
Gaussian range is untouched (99.7 % lie inside 3σ), while a multipath range k σ long pulls with
c²/k σ instead of k σ: its influence falls off, where Huber's loss (2c|r| − c² beyond c) would
keep pulling with c σ. It enters by iterative reweighting: at every Levenberg-Marquardt step a
range has the weight w = ρ'(r)/(2r) = min(1, c²/r²) in the gradient and the normal matrix, and
a step is accepted when it lowers the robust cost itself. The cost is minimised by
Levenberg-Marquardt whose normal equations are block tridiagonal and solved exactly by a
banded Cholesky factorisation, O(n) per step.
``scipy.optimize.least_squares`` was tried first: with a sparse Jacobian it only offers the
iterative 'lsmr' trust-region solver, which does not converge on this stiff chain (noise-free
positions give whitening weights ~1e5) — 50 evaluations and 13 s for a 20-minute record without
reaching the minimum — and its exact solvers need a dense Jacobian. The covariance returned is
the inverse of the Gauss-Newton information at the solution (its diagonal 7×7 blocks, by a
block-tridiagonal recursion), with each range's information w Jᵀ J / σ² at its final weight: a
down-weighted range counts as one of variance σ²/w.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
from scipy.linalg import cho_solve_banded, cholesky_banded

from lbl_estimator.constants import HEADING_VARIANCE_RAD2, RANGE_VARIANCE_M2
from lbl_estimator.ekf import bias_step
from lbl_estimator.errors import ConfigError, EstimationError
from lbl_estimator.types import AttitudeSample, PositionFix, RangeMeasurement

__all__ = [
    "BIAS_INDEX",
    "STATE_DIM",
    "BatchConfig",
    "BatchResult",
    "MeasurementRecord",
    "batch_map_smooth",
    "build_record",
    "initial_from_fixes",
    "initial_from_track",
    "turn_process_noise",
    "turn_transition",
    "validate_batch_config",
    "wrap_angle",
]

STATE_DIM = 7
"""Size of the constant-turn state (N, E, ψ, Va, Vx, Vy, ω)."""
BIAS_INDEX = STATE_DIM
"""Index of the range-bias state in the solver's state (after the constant-turn state)."""

_COST_TOLERANCE = 1e-2  # χ² decrease (absolute) below which Levenberg-Marquardt stops
_GAUSS_NODES = 8  # Gauss-Legendre nodes for the process-noise integral over one interval


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray:
    """Angle wrapped to [-π, π), rad."""
    return np.remainder(np.asarray(angle_rad, dtype=float) + math.pi, 2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class BatchConfig:
    """Noise model of the batch smoother.

    Attributes:
        psd: White-noise power spectral densities of (ψ, Va, Vx, Vy, ω) per second: rad²/s,
            m²/s³ (three times), rad²/s³. N and E carry no noise of their own.
        range_variance_m2: Range variance, m²; None uses each measurement's own variance.
        heading_variance_rad2: Compass variance, rad².
        prior_std: Standard deviations of the prior on the first state (N, E, ψ, Va, Vx, Vy, ω).
        merge_tolerance_s: Measurements closer than this in time share one epoch, s.
        max_nfev: Cap on the solver's function evaluations.
        range_bias_std_m: Stationary standard deviation of the common slant-range bias, m;
            0 carries no bias state (ranges' errors white).
        range_bias_time_s: Its correlation time τ, s.
        robust_threshold_sigma: Whitened range residual c, in σ, beyond which the robust
            loss's logarithmic tail takes over from least squares; None for plain least squares.
        speed_release_std_mps: Spread of the jump of Va where a dive starts or ends, m/s.
        surface_speed_std_mps: σ of the measurement Va = 0 at each surfacing, m/s.
    """

    psd: tuple[float, ...] = (1e-4, 1e-4, 1e-8, 1e-8, 1e-8, 1e-8, 1e-10)
    range_variance_m2: float | None = RANGE_VARIANCE_M2
    heading_variance_rad2: float = HEADING_VARIANCE_RAD2
    prior_std: tuple[float, ...] = (30.0, 30.0, 0.2, 0.2, 0.3, 0.3, 0.02)
    merge_tolerance_s: float = 1e-3
    max_nfev: int = 50
    range_bias_std_m: float = 0.0
    range_bias_time_s: float = 300.0
    robust_threshold_sigma: float | None = 3.0
    speed_release_std_mps: float = 0.2
    surface_speed_std_mps: float = 0.02

    @property
    def dim(self) -> int:
        """Size of the solver's state at one epoch: 7, or 8 with the range bias."""
        return STATE_DIM + (self.range_bias_std_m > 0.0)


def validate_batch_config(config: BatchConfig) -> BatchConfig:
    """Return ``config`` unchanged or raise ConfigError naming the bad key."""
    if len(config.psd) != STATE_DIM or not all(math.isfinite(q) and q > 0.0 for q in config.psd):
        raise ConfigError("psd", f"needs {STATE_DIM} finite positive densities, one per state")
    if config.range_variance_m2 is not None and not config.range_variance_m2 > 0.0:
        raise ConfigError("range_variance_m2", "must be positive or None")
    if not config.heading_variance_rad2 > 0.0:
        raise ConfigError("heading_variance_rad2", "must be positive")
    if len(config.prior_std) != STATE_DIM or not all(s > 0.0 for s in config.prior_std):
        raise ConfigError("prior_std", f"needs {STATE_DIM} positive standard deviations")
    if not config.merge_tolerance_s >= 0.0:
        raise ConfigError("merge_tolerance_s", "must be non-negative")
    if config.max_nfev < 1:
        raise ConfigError("max_nfev", "must be at least 1")
    if not (math.isfinite(config.range_bias_std_m) and config.range_bias_std_m >= 0.0):
        raise ConfigError("range_bias_std_m", "must be finite and non-negative")
    if not (math.isfinite(config.range_bias_time_s) and config.range_bias_time_s > 0.0):
        raise ConfigError("range_bias_time_s", "must be finite and positive")
    threshold = config.robust_threshold_sigma
    if threshold is not None and not (math.isfinite(threshold) and threshold > 0.0):
        raise ConfigError("robust_threshold_sigma", "must be finite and positive, or None")
    if not (math.isfinite(config.speed_release_std_mps) and config.speed_release_std_mps >= 0.0):
        raise ConfigError("speed_release_std_mps", "must be finite and non-negative")
    if not (math.isfinite(config.surface_speed_std_mps) and config.surface_speed_std_mps > 0.0):
        raise ConfigError("surface_speed_std_mps", "must be finite and positive")
    return config


class MeasurementRecord(NamedTuple):
    """Ranges, compass readings, position fixes and a glider's dive ends sorted onto epochs
    (strictly increasing times).

    Attributes:
        time_s: Epoch times, s, shape (n,).
        range_epoch: Epoch index of each range, shape (r,).
        range_m: In-plane ranges, m, shape (r,).
        range_variance_m2: Their variances, m², shape (r,).
        beacon_ne: Transponder (north, east) of each range, m, shape (r, 2).
        transducer_offset_ne: Known (north, east) offset of each range from the estimated
            point to the transducer that ranged, m, shape (r, 2); zeros when the state is the
            transducer itself.
        range_bias_gain: ∂range/∂(slant bias) of each range, R3D/R, shape (r,).
        heading_epoch: Epoch index of each compass reading, shape (h,).
        heading_rad: Compass headings, rad, shape (h,).
        heading_variance_rad2: Their variances, rad², shape (h,).
        position_epoch: Epoch index of each position fix, shape (f,).
        position_ne: The fixes (north, east), m, shape (f, 2).
        position_variance_m2: Their variances per axis, m², shape (f,).
        release_epoch: Epoch of each dive's start and end (Va jumps there), shape (e,).
        surface_epoch: Epoch of each dive's end (Va = 0 measured there), shape (s,).
    """

    time_s: np.ndarray
    range_epoch: np.ndarray
    range_m: np.ndarray
    range_variance_m2: np.ndarray
    beacon_ne: np.ndarray
    transducer_offset_ne: np.ndarray
    range_bias_gain: np.ndarray
    heading_epoch: np.ndarray
    heading_rad: np.ndarray
    heading_variance_rad2: np.ndarray
    position_epoch: np.ndarray
    position_ne: np.ndarray
    position_variance_m2: np.ndarray
    release_epoch: np.ndarray
    surface_epoch: np.ndarray


def build_record(
    ranges: Sequence[RangeMeasurement],
    attitude: Sequence[AttitudeSample],
    config: BatchConfig = BatchConfig(),
    transducer_offset_ne: np.ndarray | None = None,
    *,
    position_fixes: Sequence[PositionFix] = (),
    dive_spans_s: Sequence[tuple[float, float]] = (),
) -> MeasurementRecord:
    """Put ranges, compass readings, position fixes and dive ends on common epochs (one epoch
    per distinct time).

    ``transducer_offset_ne`` (r, 2), m: per range, the known horizontal offset (north, east)
    from the point to estimate to the transducer, e.g. a GNSS antenna's lever arm rotated by
    the attitude measured at the range. The smoother then estimates that point's smooth path
    and predicts each range from the point plus its offset. None: no offset.
    ``position_fixes``: direct (N, E) measurements, e.g. a glider's surface GPS fixes.
    ``dive_spans_s``: (start, end) of each of a glider's dives, s: outside them it is at the
    surface (module docstring).
    """
    config = validate_batch_config(config)
    range_t = np.array([m.time_s for m in ranges], dtype=float)
    range_m = np.array([m.range_m for m in ranges], dtype=float)
    slant_m = np.array([m.slant_range_m for m in ranges], dtype=float)
    beacon_ne = np.array([(m.beacon_north_m, m.beacon_east_m) for m in ranges], dtype=float)
    beacon_ne = beacon_ne.reshape(-1, 2)
    if config.range_variance_m2 is None:
        range_var = np.array([m.variance_m2 for m in ranges], dtype=float)
    else:
        range_var = np.full(len(ranges), config.range_variance_m2)
    if transducer_offset_ne is None:
        offset_ne = np.zeros((len(ranges), 2))
    else:
        offset_ne = np.asarray(transducer_offset_ne, dtype=float)
        if offset_ne.shape != (len(ranges), 2):
            raise EstimationError(f"the transducer offsets need shape ({len(ranges)}, 2)")
    heading_t = np.array([a.time_s for a in attitude], dtype=float)
    heading = np.array([a.heading_rad for a in attitude], dtype=float)
    fix_t = np.array([f.time_s for f in position_fixes], dtype=float)
    fix_ne = np.array([(f.north_m, f.east_m) for f in position_fixes], dtype=float).reshape(-1, 2)
    fix_var = np.array([f.variance_m2 for f in position_fixes], dtype=float)
    spans = np.array(dive_spans_s, dtype=float).reshape(-1, 2)
    for name, values in (
        ("range time", range_t),
        ("range", range_m),
        ("slant range", slant_m),
        ("beacon position", beacon_ne),
        ("transducer offset", offset_ne),
        ("range variance", range_var),
        ("compass time", heading_t),
        ("heading", heading),
        ("position fix", np.concatenate([fix_t, fix_ne.reshape(-1), fix_var])),
        ("dive span", spans),
    ):
        if not np.all(np.isfinite(values)):
            raise EstimationError(f"non-finite {name} in the record")
    if not np.all(fix_var > 0.0):
        raise EstimationError("a position fix's variance is not positive")
    if not np.all(range_var > 0.0):
        raise EstimationError("a range variance is not positive")
    if not np.all(range_m > 0.0):
        raise EstimationError("a range is not positive")
    if len(ranges) == 0:
        raise EstimationError("the record holds no ranges")

    all_t = np.concatenate([range_t, heading_t, fix_t, spans[:, 0], spans[:, 1]])
    order = np.argsort(all_t, kind="stable")
    sorted_t = all_t[order]
    new_epoch = np.concatenate([[True], np.diff(sorted_t) > config.merge_tolerance_s])
    epoch_of_sorted = np.cumsum(new_epoch) - 1
    epoch = np.empty_like(epoch_of_sorted)
    epoch[order] = epoch_of_sorted
    n_r, n_h, n_f, n_d = len(range_t), len(heading_t), len(fix_t), len(spans)
    fix_start = n_r + n_h
    ends = epoch[fix_start + n_f + n_d :]
    return MeasurementRecord(
        time_s=sorted_t[new_epoch],
        range_epoch=epoch[:n_r],
        range_m=range_m,
        range_variance_m2=range_var,
        beacon_ne=beacon_ne,
        transducer_offset_ne=offset_ne,
        range_bias_gain=slant_m / range_m,
        heading_epoch=epoch[n_r:fix_start],
        heading_rad=heading,
        heading_variance_rad2=np.full(n_h, config.heading_variance_rad2),
        position_epoch=epoch[fix_start : fix_start + n_f],
        position_ne=fix_ne,
        position_variance_m2=fix_var,
        release_epoch=epoch[fix_start + n_f :],
        surface_epoch=ends,
    )


def _sinc_and_slope(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """sin(a)/a and its derivative d/da, accurate near a = 0."""
    s = np.sinc(a / math.pi)
    small = np.abs(a) < 1e-4
    safe = np.where(small, 1.0, a)
    slope = np.where(small, -a / 3.0, (safe * np.cos(safe) - np.sin(safe)) / safe**2)
    return s, slope


def turn_transition(x: np.ndarray, dt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact constant-turn propagation of states ``x`` (..., 7) over ``dt`` (...,) seconds.

    Returns the propagated states (..., 7) and the Jacobians ∂x(t+dt)/∂x(t), shape (..., 7, 7).
    """
    x = np.asarray(x, dtype=float)
    dt = np.asarray(dt, dtype=float)
    psi, va, omega = x[..., 2], x[..., 3], x[..., 6]
    a = 0.5 * omega * dt
    s, ds = _sinc_and_slope(a)
    psi_mid = psi + a
    cos_m, sin_m = np.cos(psi_mid), np.sin(psi_mid)
    out = x.copy()
    out[..., 0] += va * dt * s * cos_m + x[..., 4] * dt
    out[..., 1] += va * dt * s * sin_m + x[..., 5] * dt
    out[..., 2] += omega * dt
    phi = np.broadcast_to(np.eye(STATE_DIM), (*x.shape[:-1], STATE_DIM, STATE_DIM)).copy()
    phi[..., 0, 2] = -va * dt * s * sin_m
    phi[..., 1, 2] = va * dt * s * cos_m
    phi[..., 0, 3] = dt * s * cos_m
    phi[..., 1, 3] = dt * s * sin_m
    phi[..., 0, 4] = dt
    phi[..., 1, 5] = dt
    phi[..., 0, 6] = va * dt * 0.5 * dt * (ds * cos_m - s * sin_m)
    phi[..., 1, 6] = va * dt * 0.5 * dt * (ds * sin_m + s * cos_m)
    phi[..., 2, 6] = dt
    return out, phi


def turn_process_noise(x: np.ndarray, dt: np.ndarray, psd: Sequence[float]) -> np.ndarray:
    """Discretised process noise ∫₀^Δt Φ(Δt−τ) W Φ(Δt−τ)ᵀ dτ along the constant-turn path.

    ``x`` (n, 7) are the states at the start of each interval, ``dt`` (n,) the intervals, s;
    ``psd`` the densities of (ψ, Va, Vx, Vy, ω). Gauss-Legendre quadrature; shape (n, 7, 7).
    """
    x = np.asarray(x, dtype=float)
    dt = np.asarray(dt, dtype=float)
    w = np.diag(np.asarray(psd, dtype=float))
    nodes, weights = np.polynomial.legendre.leggauss(_GAUSS_NODES)
    tau = 0.5 * dt[:, None] * (nodes[None, :] + 1.0)  # (n, m)
    x_tau, _ = turn_transition(np.repeat(x[:, None, :], _GAUSS_NODES, axis=1), tau)
    _, phi = turn_transition(x_tau, dt[:, None] - tau)  # (n, m, 7, 7)
    integrand = phi @ w @ np.swapaxes(phi, -1, -2)
    return 0.5 * dt[:, None, None] * np.einsum("m,nmij->nij", weights, integrand)


def initial_from_track(
    record: MeasurementRecord, time_s: np.ndarray, states: np.ndarray
) -> np.ndarray:
    """Initial guess (n, 7) at the record's epochs from an estimated track (e.g. EKF+RTS).

    ``states`` has 6 columns (N, E, ψ, Va, Vx, Vy) or 7 (ω appended); with 6, ω is the slope of
    the unwrapped heading over ±30 s. Components are interpolated linearly (heading unwrapped).
    """
    time_s = np.asarray(time_s, dtype=float)
    states = np.asarray(states, dtype=float)
    if states.ndim != 2 or states.shape[1] not in (6, 7) or len(time_s) != len(states):
        raise EstimationError("the initial track needs (m, 6) or (m, 7) states at m times")
    track = states.copy()
    track[:, 2] = np.unwrap(track[:, 2])
    guess = np.column_stack(
        [np.interp(record.time_s, time_s, track[:, i]) for i in range(track.shape[1])]
    )
    if guess.shape[1] == 6:
        omega = _centred_slope(record.time_s, time_s, track[:, 2], 30.0)
        guess = np.column_stack([guess, omega])
    return guess


def _window(at_s: np.ndarray, time_s: np.ndarray, half_window_s: float) -> tuple[np.ndarray, ...]:
    """Window [at − h, at + h] clipped to the samples, and its (non-zero) length."""
    lo = np.clip(at_s - half_window_s, time_s[0], time_s[-1])
    hi = np.clip(at_s + half_window_s, time_s[0], time_s[-1])
    return lo, hi, np.maximum(hi - lo, 1e-9)


def _centred_slope(
    at_s: np.ndarray, time_s: np.ndarray, values: np.ndarray, half_window_s: float
) -> np.ndarray:
    """Slope of linearly interpolated samples by a centred difference over ±``half_window_s``."""
    lo, hi, span = _window(at_s, time_s, half_window_s)
    return (np.interp(hi, time_s, values) - np.interp(lo, time_s, values)) / span


def _centred_mean(
    at_s: np.ndarray, time_s: np.ndarray, values: np.ndarray, half_window_s: float
) -> np.ndarray:
    """Mean of linearly interpolated samples over ±``half_window_s`` (a moving average)."""
    integral = np.concatenate(
        [[0.0], np.cumsum(0.5 * (values[1:] + values[:-1]) * np.diff(time_s))]
    )
    return _centred_slope(at_s, time_s, integral, half_window_s)


def initial_from_fixes(
    record: MeasurementRecord,
    fix_time_s: np.ndarray,
    fix_ne: np.ndarray,
    half_window_s: float = 30.0,
) -> np.ndarray:
    """Initial guess (n, 7) from static fixes and the compass alone (no filter needed).

    Position and unwrapped heading are moving averages over ±``half_window_s`` of the fixes and
    of the compass; ground velocity and turn rate centred differences over the same window; Va
    and the current the least-squares solution of v_ground = Va (cos ψ, sin ψ) + (Vx, Vy) over
    the whole record (the turning glider makes them separable, as the report notes).
    """
    fix_time_s = np.asarray(fix_time_s, dtype=float)
    fix_ne = np.asarray(fix_ne, dtype=float)
    if len(fix_time_s) < 2 or fix_ne.shape != (len(fix_time_s), 2):
        raise EstimationError("need at least two static fixes to start the batch smoother")
    if len(record.heading_rad) < 2:
        raise EstimationError("need at least two compass readings to start the batch smoother")
    t = record.time_s
    position = [_centred_mean(t, fix_time_s, fix_ne[:, i], half_window_s) for i in (0, 1)]
    ground = [_centred_slope(t, fix_time_s, fix_ne[:, i], half_window_s) for i in (0, 1)]
    compass_t = t[record.heading_epoch]
    order = np.argsort(compass_t, kind="stable")
    compass_t, compass = compass_t[order], np.unwrap(record.heading_rad[order])
    heading = _centred_mean(t, compass_t, compass, half_window_s)
    omega = _centred_slope(t, compass_t, compass, half_window_s)
    design = np.zeros((2 * len(t), 3))
    design[0::2, 0], design[1::2, 0] = np.cos(heading), np.sin(heading)
    design[0::2, 1], design[1::2, 2] = 1.0, 1.0
    (speed, current_n, current_e), *_ = np.linalg.lstsq(
        design, np.column_stack(ground).reshape(-1), rcond=None
    )
    ones = np.ones_like(t)
    return np.column_stack(
        [*position, heading, speed * ones, current_n * ones, current_e * ones, omega]
    )


class BatchResult(NamedTuple):
    """Output of the batch smoother.

    Attributes:
        time_s: Epoch times, s, shape (n,).
        x: Smoothed states (N, E, ψ, Va, Vx, Vy, ω), shape (n, 7); ψ unwrapped.
        P: Their marginal covariances from the Gauss-Newton information (the range bias
            marginalised out), shape (n, 7, 7).
        range_bias_m: Smoothed common slant-range bias, m, shape (n,); zeros without a bias state.
        range_bias_variance_m2: Its marginal variance, m², shape (n,); zeros without one.
        range_weight: Each range's final weight min(1, c²/r²), shape (r,); ones for plain least
            squares.
        cost: The cost at the solution: squared whitened residuals, the robust ρ for ranges.
        n_residuals: Number of residuals (prior + process + measurements).
        n_measurements: Number of ranges plus scalar state measurements (compass readings, the
            fixes' N and E, the surface speeds).
        nfev: Residual evaluations used.
        solve_time_s: Wall time of the optimisation, s.
        message: Solver's termination message.
    """

    time_s: np.ndarray
    x: np.ndarray
    P: np.ndarray
    range_bias_m: np.ndarray
    range_bias_variance_m2: np.ndarray
    range_weight: np.ndarray
    cost: float
    n_residuals: int
    n_measurements: int
    nfev: int
    solve_time_s: float
    message: str


class _DirectMeasurements(NamedTuple):
    """Measurements of one state component each: the compass headings (wrapped residuals),
    then each position fix's N and E, then Va = 0 at each surfacing."""

    epoch: np.ndarray
    component: np.ndarray  # the state component measured
    value: np.ndarray
    variance: np.ndarray
    sigma: np.ndarray
    wrapped: np.ndarray  # residual wrapped to [-π, π): the headings

    @classmethod
    def of(cls, record: MeasurementRecord, surface_speed_std_mps: float) -> _DirectMeasurements:
        n_h, n_f, n_s = (
            len(record.heading_rad),
            len(record.position_epoch),
            len(record.surface_epoch),
        )
        variance = np.concatenate(
            [
                record.heading_variance_rad2,
                np.repeat(record.position_variance_m2, 2),
                np.full(n_s, surface_speed_std_mps**2),
            ]
        )
        return cls(
            epoch=np.concatenate(
                [record.heading_epoch, np.repeat(record.position_epoch, 2), record.surface_epoch]
            ),
            component=np.concatenate([np.full(n_h, 2), np.tile([0, 1], n_f), np.full(n_s, 3)]),
            value=np.concatenate(
                [record.heading_rad, record.position_ne.reshape(-1), np.zeros(n_s)]
            ),
            variance=variance,
            sigma=np.sqrt(variance),
            wrapped=np.arange(len(variance)) < n_h,
        )

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """Whitened residuals at the states ``x`` (n, d)."""
        difference = x[self.epoch, self.component] - self.value
        difference[self.wrapped] = wrap_angle(difference[self.wrapped])
        return difference / self.sigma


@dataclass(frozen=True)
class _Problem:
    """Fixed pieces of the least-squares problem: whitening factors and sparsity pattern.

    The solver's state at one epoch is the constant-turn state, then the range bias if any
    (``bias_decay`` not None: its Gauss-Markov factors a_k, shape (n-1,)).
    """

    record: MeasurementRecord
    dt: np.ndarray  # (n-1,)
    bias_decay: np.ndarray | None
    process_whitening: np.ndarray  # (n-1, d, d): Q_k^{-1/2}
    prior_mean: np.ndarray  # (d,)
    prior_whitening: np.ndarray  # (d, d)
    range_sigma: np.ndarray
    direct: _DirectMeasurements
    robust_threshold: float | None
    range_rows: slice  # the range residuals' place in the residual vector
    rows: np.ndarray
    cols: np.ndarray
    shape: tuple[int, int]

    @property
    def dim(self) -> int:
        return len(self.prior_mean)

    @property
    def range_columns(self) -> np.ndarray:
        """State components a range depends on: N, E (and the bias)."""
        return np.array([0, 1] if self.bias_decay is None else [0, 1, BIAS_INDEX])

    def transition(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predicted states (n-1, d) from x_k and the Jacobians ∂x_{k+1}/∂x_k (n-1, d, d)."""
        if self.bias_decay is None:
            return turn_transition(x[:-1], self.dt)
        turned, turn_phi = turn_transition(x[:-1, :STATE_DIM], self.dt)
        predicted = np.column_stack([turned, self.bias_decay * x[:-1, BIAS_INDEX]])
        phi = np.zeros((len(self.dt), self.dim, self.dim))
        phi[:, :STATE_DIM, :STATE_DIM] = turn_phi
        phi[:, BIAS_INDEX, BIAS_INDEX] = self.bias_decay
        return predicted, phi

    def range_model(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predicted ranges (r,), m, and their derivatives along ``range_columns`` (r, 2 or 3)."""
        rec = self.record
        delta = x[rec.range_epoch, :2] + rec.transducer_offset_ne - rec.beacon_ne
        distance = np.hypot(delta[:, 0], delta[:, 1])
        unit = delta / distance[:, None]
        if self.bias_decay is None:
            return distance, unit
        bias = rec.range_bias_gain * x[rec.range_epoch, BIAS_INDEX]
        return distance + bias, np.column_stack([unit, rec.range_bias_gain])

    def residuals(self, z: np.ndarray) -> np.ndarray:
        x = z.reshape(-1, self.dim)
        rec = self.record
        predicted, _ = self.transition(x)
        process = np.einsum("kij,kj->ki", self.process_whitening, x[1:] - predicted)
        ranges = (self.range_model(x)[0] - rec.range_m) / self.range_sigma
        prior = self.prior_whitening @ (x[0] - self.prior_mean)
        return np.concatenate([prior, process.reshape(-1), ranges, self.direct.residuals(x)])

    def range_weights(self, residuals: np.ndarray) -> np.ndarray:
        """Weights min(1, c²/r²) of the whitened range residuals r in ``residuals``."""
        ranges = np.abs(residuals[self.range_rows])
        if self.robust_threshold is None:
            return np.ones_like(ranges)
        return np.minimum(1.0, (self.robust_threshold / np.maximum(ranges, 1e-300)) ** 2)

    def cost(self, residuals: np.ndarray) -> float:
        """Squared residuals, with the robust ρ for the ranges: r² inside c, c² (1 + 2 ln(|r|/c))
        beyond."""
        total = float(np.sum(residuals**2))
        if self.robust_threshold is None:
            return total
        c = self.robust_threshold
        ranges = np.abs(residuals[self.range_rows])
        beyond = ranges[ranges > c]
        return total - float(np.sum(beyond**2 - c**2 * (1.0 + 2.0 * np.log(beyond / c))))

    def jacobian(self, z: np.ndarray) -> sp.csr_matrix:
        x = z.reshape(-1, self.dim)
        _, phi = self.transition(x)
        left = -self.process_whitening @ phi  # ∂r_k/∂x_k
        right = self.process_whitening  # ∂r_k/∂x_{k+1}
        _, slope = self.range_model(x)
        values = np.concatenate(
            [
                self.prior_whitening.reshape(-1),
                np.concatenate([left, right], axis=2).reshape(-1),
                (slope / self.range_sigma[:, None]).reshape(-1),
                1.0 / self.direct.sigma,
            ]
        )
        return sp.csr_matrix((values, (self.rows, self.cols)), shape=self.shape)


def _bias_terms(dt: np.ndarray, config: BatchConfig) -> tuple[np.ndarray | None, np.ndarray, float]:
    """Gauss-Markov factors a_k (None without a bias), their process variances σ²(1 − a_k²), m²,
    and the bias's prior variance σ², m²."""
    if config.range_bias_std_m == 0.0:
        return None, np.zeros(0), 0.0
    std, tau = config.range_bias_std_m, config.range_bias_time_s
    decay, process = np.array([bias_step(std, tau, h) for h in dt.tolist()]).reshape(-1, 2).T
    return decay, process, std**2


def _make_problem(
    record: MeasurementRecord,
    guess: np.ndarray,
    config: BatchConfig,
    prior_mean: np.ndarray,
) -> _Problem:
    n = len(record.time_s)
    d = config.dim
    dt = np.diff(record.time_s)
    q = turn_process_noise(guess[:-1, :STATE_DIM], dt, config.psd)
    released = record.release_epoch[record.release_epoch > 0] - 1  # the intervals ending there
    np.add.at(q[:, 3, 3], released, config.speed_release_std_mps**2)
    decay, bias_process, bias_prior = _bias_terms(dt, config)
    # Q_k^{-1/2} as the inverse of its Cholesky factor (residual L⁻¹ e has unit covariance).
    whitening = np.zeros((n - 1, d, d))
    whitening[:, :STATE_DIM, :STATE_DIM] = np.linalg.inv(np.linalg.cholesky(q))
    prior_std = np.asarray(config.prior_std, dtype=float)
    if decay is not None:
        whitening[:, BIAS_INDEX, BIAS_INDEX] = 1.0 / np.sqrt(bias_process)
        prior_std = np.append(prior_std, math.sqrt(bias_prior))
        prior_mean = np.append(prior_mean, 0.0)
    prior_whitening = np.diag(1.0 / prior_std)
    direct = _DirectMeasurements.of(record, config.surface_speed_std_mps)
    n_r, n_h = len(record.range_m), len(direct.epoch)
    range_columns = 2 if decay is None else 3

    prior_rows, prior_cols = np.divmod(np.arange(d * d), d)
    k = np.arange(n - 1)
    # Process block k: rows d + d k + i, columns d k + j for j in 0..2d-1 (x_k then x_{k+1}).
    i_idx = np.arange(d)[:, None]
    j_idx = np.arange(2 * d)[None, :]
    proc_rows = (d + d * k[:, None, None] + i_idx[None]) + 0 * j_idx[None]
    proc_cols = (d * k[:, None, None] + j_idx[None]) + 0 * i_idx[None]
    base = d + d * (n - 1)
    range_rows = np.repeat(base + np.arange(n_r), range_columns)
    local = np.array([0, 1, BIAS_INDEX][:range_columns])
    range_cols = (d * record.range_epoch[:, None] + local[None, :]).reshape(-1)
    direct_rows = base + n_r + np.arange(n_h)
    direct_cols = d * direct.epoch + direct.component
    rows = np.concatenate([prior_rows, proc_rows.reshape(-1), range_rows, direct_rows])
    cols = np.concatenate([prior_cols, proc_cols.reshape(-1), range_cols, direct_cols])
    return _Problem(
        record=record,
        dt=dt,
        bias_decay=decay,
        process_whitening=whitening,
        prior_mean=prior_mean,
        prior_whitening=prior_whitening,
        range_sigma=np.sqrt(record.range_variance_m2),
        direct=direct,
        robust_threshold=config.robust_threshold_sigma,
        range_rows=slice(base, base + n_r),
        rows=rows,
        cols=cols,
        shape=(base + n_r + n_h, d * n),
    )


def _information_blocks(
    problem: _Problem, x: np.ndarray, range_weight: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Diagonal (n, d, d) and upper off-diagonal (n-1, d, d) blocks of Jᵀ W J at ``x``, W the
    ranges' weights ``range_weight`` (r,) (1 for every other residual)."""
    rec = problem.record
    n, d = x.shape
    _, phi = problem.transition(x)
    left = -problem.process_whitening @ phi
    right = problem.process_whitening
    diag = np.zeros((n, d, d))
    diag[0] += problem.prior_whitening.T @ problem.prior_whitening
    diag[:-1] += np.swapaxes(left, 1, 2) @ left
    diag[1:] += np.swapaxes(right, 1, 2) @ right
    upper = np.swapaxes(left, 1, 2) @ right
    _, slope = problem.range_model(x)
    columns = problem.range_columns
    outer = np.zeros((len(slope), d, d))
    outer[:, columns[:, None], columns[None, :]] = (
        slope[:, :, None]
        * slope[:, None, :]
        * (range_weight / rec.range_variance_m2)[:, None, None]
    )
    np.add.at(diag, rec.range_epoch, outer)
    direct = problem.direct
    np.add.at(diag, (direct.epoch, direct.component, direct.component), 1.0 / direct.variance)
    return diag, upper


def block_tridiagonal_marginals(diag: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Diagonal blocks of the inverse of a symmetric positive block-tridiagonal matrix.

    ``diag`` (n, d, d) are the diagonal blocks, ``upper`` (n-1, d, d) the blocks (k, k+1).
    Forward elimination, then the backward covariance recursion (an RTS pass in information form).
    """
    n = len(diag)
    schur = np.empty_like(diag)
    schur[0] = diag[0]
    for k in range(1, n):
        schur[k] = diag[k] - upper[k - 1].T @ np.linalg.solve(schur[k - 1], upper[k - 1])
    cov = np.empty_like(diag)
    cov[-1] = np.linalg.inv(schur[-1])
    for k in range(n - 2, -1, -1):
        gain = np.linalg.solve(schur[k], upper[k])  # S_k⁻¹ B_k
        cov[k] = np.linalg.inv(schur[k]) + gain @ cov[k + 1] @ gain.T
    return 0.5 * (cov + np.swapaxes(cov, 1, 2))


def _banded_upper(diag: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Upper banded storage (LAPACK 'U', 2d−1 superdiagonals) of a block-tridiagonal matrix."""
    n, d, _ = diag.shape
    bandwidth = 2 * d - 1
    banded = np.zeros((bandwidth + 1, n * d))
    i, j = np.triu_indices(d)
    block_start = d * np.arange(n)[:, None]
    banded[bandwidth + i - j, block_start + j] = diag[:, i, j]
    i, j = np.indices((d, d)).reshape(2, -1)
    block_start = d * np.arange(n - 1)[:, None]
    banded[bandwidth + i - (j + d), block_start + d + j] = upper[:, i, j]
    return banded


def _levenberg_marquardt(
    problem: _Problem, initial: np.ndarray, max_evaluations: int
) -> tuple[np.ndarray, float, int, str]:
    """Minimise the whitened cost by Levenberg-Marquardt with exact banded normal equations.

    Returns the solution (n, d), its cost, the number of residual evaluations and a message.
    The normal matrix Jᵀ W J + λ diag(Jᵀ W J) is block tridiagonal, so each step is one banded
    Cholesky solve: O(n) and exact, however stiff the process model makes the problem. W holds
    the ranges' robust weights at the current residuals (iteratively reweighted; all ones for
    plain least squares), and a step is accepted when it lowers the robust cost.
    """
    x = initial.copy()
    residuals = problem.residuals(x.reshape(-1))
    cost = problem.cost(residuals)
    damping, evaluations = 1e-6, 1
    while evaluations < max_evaluations:
        range_weight = problem.range_weights(residuals)
        weighted = residuals.copy()
        weighted[problem.range_rows] *= range_weight
        gradient = problem.jacobian(x.reshape(-1)).T @ weighted
        diag, upper = _information_blocks(problem, x, range_weight)
        scale = np.einsum("kii->ki", diag).copy()
        while evaluations < max_evaluations:
            damped = diag.copy()
            damped[:, np.arange(problem.dim), np.arange(problem.dim)] += damping * scale
            try:
                factor = cholesky_banded(_banded_upper(damped, upper))
            except np.linalg.LinAlgError as error:
                raise EstimationError(f"batch normal equations not positive: {error}") from error
            step = -cho_solve_banded((factor, False), gradient).reshape(x.shape)
            trial = x + step
            trial_residuals = problem.residuals(trial.reshape(-1))
            trial_cost = problem.cost(trial_residuals)
            evaluations += 1
            if np.isfinite(trial_cost) and trial_cost <= cost:
                break
            damping *= 10.0
        else:
            return x, cost, evaluations, "stopped at the evaluation limit"
        decrease = cost - trial_cost
        x, residuals, cost = trial, trial_residuals, trial_cost
        damping = max(damping / 10.0, 1e-12)
        if decrease <= _COST_TOLERANCE:
            return x, cost, evaluations, "converged: cost decrease below tolerance"
    return x, cost, evaluations, "stopped at the evaluation limit"


def batch_map_smooth(
    record: MeasurementRecord,
    initial: np.ndarray,
    config: BatchConfig = BatchConfig(),
    prior_mean: np.ndarray | None = None,
) -> BatchResult:
    """MAP estimate of the states at all epochs of ``record``, started from ``initial`` (n, 7).

    ``prior_mean`` is the mean of the prior on the first state (default: ``initial[0]``), with
    covariance diag(prior_std²); a range bias starts at 0 with its stationary spread. Raises
    EstimationError on a malformed guess or a failed solve.
    """
    config = validate_batch_config(config)
    n = len(record.time_s)
    initial = np.asarray(initial, dtype=float)
    if initial.shape != (n, STATE_DIM) or not np.all(np.isfinite(initial)):
        raise EstimationError(f"the initial guess must be finite with shape ({n}, {STATE_DIM})")
    if n < 2:
        raise EstimationError("the batch smoother needs at least two epochs")
    mean = initial[0] if prior_mean is None else np.asarray(prior_mean, dtype=float)
    problem = _make_problem(record, initial, config, mean)
    start_state = np.zeros((n, problem.dim))
    start_state[:, :STATE_DIM] = initial
    start = time.perf_counter()
    x, cost, n_evaluations, message = _levenberg_marquardt(problem, start_state, config.max_nfev)
    elapsed = time.perf_counter() - start
    range_weight = problem.range_weights(problem.residuals(x.reshape(-1)))
    covariance = block_tridiagonal_marginals(*_information_blocks(problem, x, range_weight))
    with_bias = problem.bias_decay is not None
    return BatchResult(
        time_s=record.time_s.copy(),
        x=x[:, :STATE_DIM],
        P=covariance[:, :STATE_DIM, :STATE_DIM],
        range_bias_m=x[:, BIAS_INDEX] if with_bias else np.zeros(n),
        range_bias_variance_m2=covariance[:, BIAS_INDEX, BIAS_INDEX] if with_bias else np.zeros(n),
        range_weight=range_weight,
        cost=cost,
        n_residuals=problem.shape[0],
        n_measurements=len(record.range_m) + len(problem.direct.epoch),
        nfev=n_evaluations,
        solve_time_s=elapsed,
        message=message,
    )
