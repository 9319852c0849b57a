"""Cramér–Rao bounds for the tracking problem and filter-consistency statistics (NEES).

Two bounds, both evaluated along the TRUE trajectory (deterministic truth, Jacobians at it):

* ``random_walk_crb`` — the posterior CRB of a random-walk motion model, i.e. the model a filter
  *assumes*: the report's 6-state model (ψ, Va, Vx, Vy random walks, turn rate unknown) or the
  7-state model with ω a random-walk state. It is the Tichavský et al. (1998) recursion for
  additive Gaussian noise, in covariance form because the process noise may be singular (N and
  E carry none in the report): P⁻ = Φ P⁺ Φᵀ + Q, P⁺ = (P⁻⁻¹ + Hᵀ V⁻¹ H)⁻¹; the smoothed bound
  is the RTS recursion of the same matrices. It bounds an estimator *if the world were that model*.
* ``constant_turn_crb`` — the CRB of the TRUE Section 5 motion: a deterministic constant turn
  with seven unknown constants θ = (N0, E0, ψ0, Va, Vx, Vy, ω) at the first epoch. With F the
  Fisher information of all ranges and compass readings plus the prior, the bound on the state
  at epoch k is J(t_k) F⁻¹ J(t_k)ᵀ, J = ∂x(t_k)/∂θ (smoothed: all data; filtered: data up to k).

``rmse_bound`` turns a bound into the scalar compared with a planar RMSE:
sqrt(mean over the evaluation epochs of the trace of the planar 2×2 block).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy.stats import chi2

from lbl_estimator.batch import STATE_DIM, MeasurementRecord, turn_process_noise, turn_transition
from lbl_estimator.errors import EstimationError

__all__ = [
    "BoundTrack",
    "chi2_band",
    "constant_turn_crb",
    "measurement_jacobians",
    "nees",
    "posterior_crb",
    "random_walk_crb",
    "rmse_bound",
]


class BoundTrack(NamedTuple):
    """Bound covariances at each epoch.

    Attributes:
        time_s: Epoch times, s, shape (n,).
        filtered: Bound using the measurements up to and including each epoch, (n, d, d).
        smoothed: Bound using all measurements of the record, (n, d, d).
    """

    time_s: np.ndarray
    filtered: np.ndarray
    smoothed: np.ndarray


def posterior_crb(
    transitions: np.ndarray,
    process_noise: np.ndarray,
    jacobians: Sequence[np.ndarray],
    variances: Sequence[np.ndarray],
    prior_covariance: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Posterior CRB recursion for x_k = Φ_k x_{k-1} + w_k, y_k = H_k x_k + v_k (linearised).

    ``transitions`` (n, d, d) and ``process_noise`` (n, d, d) take epoch k−1 to k (row 0 unused);
    ``jacobians[k]`` (m_k, d) and ``variances[k]`` (m_k,) describe the measurements at epoch k
    (m_k may be 0); ``prior_covariance`` (d, d) is the prior on the state at epoch 0.
    Returns the filtered and the smoothed bound covariances, each (n, d, d).
    """
    n, d = len(transitions), prior_covariance.shape[0]
    predicted = np.empty((n, d, d))
    filtered = np.empty((n, d, d))
    covariance = prior_covariance
    for k in range(n):
        if k > 0:
            covariance = transitions[k] @ filtered[k - 1] @ transitions[k].T + process_noise[k]
        predicted[k] = covariance
        h = np.atleast_2d(jacobians[k])
        if h.shape[0] > 0:  # information form: exact with a vague prior too
            information = np.linalg.inv(covariance) + h.T @ (h / variances[k][:, None])
            covariance = np.linalg.inv(information)
        filtered[k] = 0.5 * (covariance + covariance.T)
    smoothed = np.empty_like(filtered)
    smoothed[-1] = filtered[-1]
    for k in range(n - 2, -1, -1):
        gain = np.linalg.solve(predicted[k + 1], transitions[k + 1] @ filtered[k]).T
        covariance = filtered[k] + gain @ (smoothed[k + 1] - predicted[k + 1]) @ gain.T
        smoothed[k] = 0.5 * (covariance + covariance.T)
    return filtered, smoothed


def measurement_jacobians(
    record: MeasurementRecord, position_ne: np.ndarray, dim: int
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Range and compass Jacobians (rows of length ``dim``) and variances at each epoch.

    ``position_ne`` (n, 2) is where the range Jacobians are evaluated (the truth, for a bound).
    """
    n = len(record.time_s)
    rows: list[list[np.ndarray]] = [[] for _ in range(n)]
    variances: list[list[float]] = [[] for _ in range(n)]
    for epoch, beacon, variance in zip(
        record.range_epoch, record.beacon_ne, record.range_variance_m2, strict=True
    ):
        delta = position_ne[epoch] - beacon
        row = np.zeros(dim)
        row[:2] = delta / np.hypot(*delta)
        rows[epoch].append(row)
        variances[epoch].append(float(variance))
    for epoch, variance in zip(record.heading_epoch, record.heading_variance_rad2, strict=True):
        row = np.zeros(dim)
        row[2] = 1.0
        rows[epoch].append(row)
        variances[epoch].append(float(variance))
    return (
        [np.array(r).reshape(-1, dim) for r in rows],
        [np.array(v, dtype=float) for v in variances],
    )


def _check_truth(record: MeasurementRecord, truth: np.ndarray) -> np.ndarray:
    truth = np.asarray(truth, dtype=float)
    if truth.shape != (len(record.time_s), STATE_DIM) or not np.all(np.isfinite(truth)):
        raise EstimationError(
            f"the truth must be finite (N, E, ψ, Va, Vx, Vy, ω) at the {len(record.time_s)} epochs"
        )
    return truth


def random_walk_crb(
    record: MeasurementRecord,
    truth: np.ndarray,
    psd: Sequence[float],
    prior_covariance: np.ndarray,
    turn_rate_state: bool,
) -> BoundTrack:
    """Posterior CRB of a random-walk model linearised along the true trajectory.

    ``truth`` (n, 7) is the true (N, E, ψ, Va, Vx, Vy, ω) at the record's epochs. With
    ``turn_rate_state`` False this is the report's model as its filter assumes it: 6 states, ψ
    a random walk of density ``psd[0]`` and no turn-rate input (ψ̇ = 0 in the model, but the
    Jacobians follow the true turning heading); ``psd`` = (ψ, Va, Vx, Vy) densities. With it True,
    7 states and ``psd`` = (ψ, Va, Vx, Vy, ω). ``prior_covariance`` is the filter's initial one.
    """
    truth = _check_truth(record, truth)
    dim = STATE_DIM if turn_rate_state else STATE_DIM - 1
    densities = tuple(psd) if turn_rate_state else (*psd, 0.0)
    if len(densities) != STATE_DIM or prior_covariance.shape != (dim, dim):
        raise EstimationError(f"need {dim} densities and a {dim}×{dim} prior covariance")
    dt = np.diff(record.time_s)
    _, phi = turn_transition(truth[:-1], dt)
    q = turn_process_noise(truth[:-1], dt, densities)
    transitions = np.concatenate([np.eye(STATE_DIM)[None], phi])[:, :dim, :dim]
    process_noise = np.concatenate([np.zeros((1, STATE_DIM, STATE_DIM)), q])[:, :dim, :dim]
    jacobians, variances = measurement_jacobians(record, truth[:, :2], dim)
    filtered, smoothed = posterior_crb(
        transitions, process_noise, jacobians, variances, prior_covariance
    )
    return BoundTrack(record.time_s.copy(), filtered, smoothed)


def constant_turn_crb(
    record: MeasurementRecord, truth: np.ndarray, prior_covariance: np.ndarray
) -> BoundTrack:
    """CRB of the true constant-turn motion with unknown constants at the first epoch.

    ``truth`` (n, 7) is the true state at the epochs (only ``truth[0]`` defines the motion; the
    rest must be its constant-turn propagation); ``prior_covariance`` (7, 7) is on θ = x(t_0).
    Filtered: J_k F_k⁻¹ J_kᵀ with F_k the information up to epoch k; smoothed: F of the record.
    """
    truth = _check_truth(record, truth)
    if prior_covariance.shape != (STATE_DIM, STATE_DIM):
        raise EstimationError("the prior covariance must be 7×7 on (N, E, ψ, Va, Vx, Vy, ω)")
    elapsed = record.time_s - record.time_s[0]
    _, sensitivity = turn_transition(np.tile(truth[0], (len(elapsed), 1)), elapsed)  # (n, 7, 7)
    jacobians, variances = measurement_jacobians(record, truth[:, :2], STATE_DIM)
    information = np.empty((len(record.time_s), STATE_DIM, STATE_DIM))
    total = np.linalg.inv(prior_covariance)
    for k, (h, v) in enumerate(zip(jacobians, variances, strict=True)):
        g = h @ sensitivity[k]
        total = total + g.T @ (g / v[:, None])
        information[k] = total
    filtered = sensitivity @ np.linalg.solve(information, np.swapaxes(sensitivity, 1, 2))
    smoothed = sensitivity @ np.linalg.solve(information[-1], np.swapaxes(sensitivity, 1, 2))
    return BoundTrack(record.time_s.copy(), filtered, smoothed)


def rmse_bound(covariances: np.ndarray, mask: np.ndarray | None = None) -> float:
    """sqrt(mean over epochs (``mask``) of trace of the planar 2×2 block), m."""
    planar = covariances[:, 0, 0] + covariances[:, 1, 1]
    if mask is not None:
        planar = planar[mask]
    if planar.size == 0:
        raise EstimationError("no epochs in the evaluation window")
    return float(np.sqrt(np.mean(planar)))


def nees(errors: np.ndarray, covariances: np.ndarray) -> np.ndarray:
    """NEES eᵀ P⁻¹ e per row of ``errors`` (n, d) with ``covariances`` (n, d, d)."""
    errors = np.asarray(errors, dtype=float)
    solved = np.linalg.solve(covariances, errors[..., None])[..., 0]
    return np.einsum("ni,ni->n", errors, solved)


def chi2_band(dof: int, n_runs: int, probability: float = 0.95) -> tuple[float, float]:
    """Two-sided ``probability`` band of the average over ``n_runs`` runs of a χ²(``dof``) NEES.

    The sum of M independent χ²(d) is χ²(M·d), so the band is chi2.ppf([α/2, 1−α/2], M·d) / M.
    """
    if dof < 1 or n_runs < 1 or not 0.0 < probability < 1.0:
        raise EstimationError("chi2_band needs dof ≥ 1, n_runs ≥ 1 and 0 < probability < 1")
    alpha = 1.0 - probability
    low, high = chi2.ppf([alpha / 2.0, 1.0 - alpha / 2.0], n_runs * dof) / n_runs
    return float(low), float(high)
