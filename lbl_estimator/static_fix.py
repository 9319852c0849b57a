"""Static position fixes from simultaneous ranges (report Sec. 3) and the geometry figure of merit.

* least_squares_fix: weighted Gauss–Newton on in-plane ranges (Sec. 3.1, eqs. 3–4).
* bancroft_fix: direct algebraic solution from slant ranges (Sec. 3.2, eqs. 5–7), adapted to
  beacons lying in one plane (the report's surface nodes), returning the mirror pair.
* geometry_figure_of_merit / figure_of_merit_grid: |Cθ| (Sec. 3.1, Fig. 4a).
* group_into_cycles: one range per node per ranging cycle (Sec. 2.3, Fig. 5b; Sec. 5 makes a
  static fix after every third range); fix_groups: the ranges of each cycle, a node repeating.
* motion_fix / kinematic_fit: fixes from ranges taken at different instants by a moving
  vehicle: each range refers to the vehicle where it was at that range (its position at the
  fix's time moved by a known ground velocity, or by a velocity fitted with it), in 3-D for
  slant ranges with their round trips (the depth known), in the plane for in-plane ranges.

Frames: north/east (and depth, positive down) in metres.
"""

from __future__ import annotations

import enum
import functools
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from lbl_estimator.constants import CYCLE_S
from lbl_estimator.errors import EstimationError
from lbl_estimator.types import RangeMeasurement

__all__ = [
    "FixMethod",
    "KinematicFit",
    "StaticFix",
    "bancroft_fix",
    "choose_physical_root",
    "common_bias_shift_ne",
    "figure_of_merit_grid",
    "fix_from_ranges",
    "fix_groups",
    "geometry_figure_of_merit",
    "group_into_cycles",
    "kinematic_fit",
    "least_squares_covariance",
    "least_squares_fix",
    "motion_fix",
    "slant_fix_covariance",
]

FloatArray = npt.NDArray[np.float64]

# Information matrices whose reciprocal condition number falls below this are singular.
_RCOND_LIMIT = 1e-10
#: Why a planar fix fails when its ranges do not fix both coordinates.
_NO_2D_INFORMATION = "ranges give no 2-D information"


class FixMethod(enum.Enum):
    """Algorithm that produced a static fix."""

    LEAST_SQUARES = "least_squares"
    BANCROFT = "bancroft"
    MOTION_LEAST_SQUARES = "motion_least_squares"  # motion_fix


@dataclass(frozen=True, slots=True, eq=False)
class StaticFix:
    """A static horizontal position fix.

    Attributes:
        time_s: Time the fix refers to, s (NaN if the caller gave none).
        north_m, east_m: Position, m.
        covariance: 2×2 covariance of (north, east), m² (report eq. 4).
        iterations: Gauss–Newton iterations used (0 for a direct method).
        residuals_m: Measured minus predicted range per beacon at the fix, m.
        method: Algorithm used.
    """

    time_s: float
    north_m: float
    east_m: float
    covariance: FloatArray
    iterations: int
    residuals_m: FloatArray
    method: FixMethod


def _as_points(name: str, points: npt.ArrayLike, dim: int) -> FloatArray:
    array = np.asarray(points, dtype=float)
    if array.ndim != 2 or array.shape[1] != dim:
        raise EstimationError(f"{name} must have shape (n, {dim}), got {array.shape}")
    if not np.isfinite(array).all():
        raise EstimationError(f"{name} contains non-finite values")
    return array


def _as_vector(name: str, values: npt.ArrayLike, n: int, *, positive: bool) -> FloatArray:
    array = np.asarray(values, dtype=float).reshape(-1)
    if array.shape != (n,):
        raise EstimationError(f"{name} must have {n} values, got {array.size}")
    if not np.isfinite(array).all():
        raise EstimationError(f"{name} contains non-finite values")
    if (array <= 0.0).any() if positive else (array < 0.0).any():
        raise EstimationError(f"{name} must be {'positive' if positive else 'non-negative'}")
    return array


def _planar_determinant(a: float, b: float, c: float, what: str) -> float:
    """The determinant of the 2×2 information matrix [[a, b], [b, c]], refusing a (numerically)
    singular geometry."""
    half_trace, spread = (a + c) / 2.0, math.hypot((a - c) / 2.0, b)
    if half_trace - spread < _RCOND_LIMIT * (half_trace + spread):
        raise EstimationError(f"singular geometry: {what}")
    return a * c - b * b


def _solve_information(information: FloatArray, rhs: FloatArray, what: str) -> FloatArray:
    """Solve a symmetric information system, refusing a (numerically) singular geometry."""
    if not (np.isfinite(information).all() and np.isfinite(rhs).all()):
        raise EstimationError(f"non-finite normal equations: {what}")
    if information.shape == (2, 2):  # the planar fix: closed form, ~20x cheaper than LAPACK
        (a, b), (_, c) = information.tolist()
        det = _planar_determinant(a, b, c, what)
        return np.array([c * rhs[0] - b * rhs[1], a * rhs[1] - b * rhs[0]]) / det
    if 1.0 / np.linalg.cond(information) < _RCOND_LIMIT:
        raise EstimationError(f"singular geometry: {what}")
    return np.asarray(np.linalg.solve(information, rhs), dtype=float)


def _range_jacobian(beacons: FloatArray, position: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Rows (x − sᵢ)ᵀ / ‖x − sᵢ‖ (report eq. 3 for in-plane ranges; also 3-D), and the
    distances ‖x − sᵢ‖ (m)."""
    offsets = position - beacons
    distances = np.sqrt(np.add.reduce(offsets * offsets, axis=1))  # np.linalg.norm's sum
    if (distances == 0.0).any():
        raise EstimationError("position coincides with a beacon: range direction undefined")
    return offsets / distances[:, None], distances


def _norm(vector: FloatArray) -> float:
    """‖v‖ of a 1-D vector (as np.linalg.norm computes it, without its overhead)."""
    return math.sqrt(float(vector @ vector))


def _range_covariance(
    beacons: FloatArray, position: npt.ArrayLike, variances_m2: FloatArray, what: str
) -> FloatArray:
    """(Hᵀ V⁻¹ H)⁻¹ for ranges to ``beacons`` (one row each, 2-D or 3-D) at ``position``, m²."""
    dims = beacons.shape[1]
    H, _ = _range_jacobian(beacons, np.asarray(position, dtype=float).reshape(dims))
    information = H.T @ (H / variances_m2[:, None])
    return _solve_information(information, np.eye(dims), what)


def least_squares_covariance(
    beacons_ne: npt.ArrayLike, position_ne: npt.ArrayLike, variances_m2: npt.ArrayLike
) -> FloatArray:
    """Cθ = (Hᵀ V⁻¹ H)⁻¹ for in-plane ranges at a position, m² (report eqs. 3–4)."""
    beacons = _as_points("beacons_ne", beacons_ne, 2)
    variances = _as_vector("variances_m2", variances_m2, len(beacons), positive=True)
    return _range_covariance(beacons, position_ne, variances, _NO_2D_INFORMATION)


def slant_fix_covariance(
    beacons_ned: npt.ArrayLike, position_ned: npt.ArrayLike, slant_variances_m2: npt.ArrayLike
) -> FloatArray:
    """First-order 3×3 covariance of a 3-D fix from slant ranges, m².

    Report eq. (4) with 3-D rows Hᵢ = (x − sᵢ)ᵀ / ‖x − sᵢ‖: the covariance a Bancroft fix
    (which does not use the glider depth) should be judged by.
    """
    beacons = _as_points("beacons_ned", beacons_ned, 3)
    variances = _as_vector("slant_variances_m2", slant_variances_m2, len(beacons), positive=True)
    return _range_covariance(
        beacons, position_ned, variances, "slant ranges give no 3-D information"
    )


def _planar_linear_solution(
    in_plane: FloatArray, out_of_plane: FloatArray, ranges: FloatArray, weights: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Linear part of the Bancroft equations in a beacon-plane frame (report eqs. 5–6).

    With beacon i at (pᵢ, wᵢ) and the unknown at (q, h), ‖x − sᵢ‖² = dᵢ² reads
    pᵢ·q + wᵢ h − λ = rᵢ with λ = ½‖x‖², rᵢ = ½(‖pᵢ‖² + wᵢ² − dᵢ²). For a given h the weighted
    least-squares solution of z = (q, λ) is linear in h: z = a − b h. Returns (a, b).
    """
    M = np.column_stack((in_plane, -np.ones(len(in_plane))))
    information = M.T @ (M * weights[:, None])
    r = 0.5 * (np.sum(in_plane**2, axis=1) + out_of_plane**2 - ranges**2)
    solution = _solve_information(
        information,
        np.column_stack((M.T @ (weights * r), M.T @ (weights * out_of_plane))),
        "beacons are collinear (need three non-collinear beacons)",
    )
    return solution[:, 0], solution[:, 1]


def _closed_form_ne(beacons: FloatArray, ranges: FloatArray, weights: FloatArray) -> FloatArray:
    """Direct 2-D fix from in-plane ranges (the planar Bancroft equations, λ left free)."""
    centroid = beacons.mean(axis=0)
    a, _ = _planar_linear_solution(beacons - centroid, np.zeros(len(beacons)), ranges, weights)
    return np.asarray(centroid + a[:2], dtype=float)


class _PlanarSolution(NamedTuple):
    """A planar Gauss-Newton fix: position (2,) m, iterations, covariance (2, 2) m² at the
    solution, residuals (n,) m (measured minus predicted range)."""

    position: FloatArray
    iterations: int
    covariance: FloatArray
    residuals_m: FloatArray

    def fix(self, time_s: float, method: FixMethod) -> StaticFix:
        """This solution as the static fix at ``time_s``, s, made by ``method``."""
        return StaticFix(
            time_s=time_s,
            north_m=float(self.position[0]),
            east_m=float(self.position[1]),
            covariance=self.covariance,
            iterations=self.iterations,
            residuals_m=self.residuals_m,
            method=method,
        )


def _normal_equations(
    terms: Sequence[tuple[float, float, float, float]], north: float, east: float
) -> tuple[tuple[float, float, float], tuple[float, float], list[float]]:
    """At (north, east), m, for ranges given as (beacon north, beacon east, range, weight): the
    information HᵀV⁻¹H as (nn, ne, ee), the gradient HᵀV⁻¹r as (n, e) and the residuals r, m.
    Scalar arithmetic: with a handful of beacons, numpy's cost per call would dominate."""
    nn = ne = ee = gradient_n = gradient_e = 0.0
    residuals = []
    for beacon_n, beacon_e, measured, weight in terms:
        dn, de = north - beacon_n, east - beacon_e
        distance = math.sqrt(dn * dn + de * de)
        if distance == 0.0:
            raise EstimationError("position coincides with a beacon: range direction undefined")
        un, ue = dn / distance, de / distance
        residual = measured - distance
        nn, ne, ee = nn + weight * un * un, ne + weight * un * ue, ee + weight * ue * ue
        gradient_n, gradient_e = (
            gradient_n + weight * un * residual,
            gradient_e + weight * ue * residual,
        )
        residuals.append(residual)
    if not all(map(math.isfinite, (nn, ne, ee, gradient_n, gradient_e))):
        raise EstimationError(f"non-finite normal equations: {_NO_2D_INFORMATION}")
    return (nn, ne, ee), (gradient_n, gradient_e), residuals


def _range_terms(
    beacons: FloatArray, ranges: FloatArray, weights: FloatArray
) -> list[tuple[float, float, float, float]]:
    """Ranges given as arrays (beacons (n, 2), ranges and weights (n,)) as the (beacon north,
    beacon east, range, weight) numbers of :func:`_normal_equations`."""
    return list(zip(*(column.tolist() for column in (*beacons.T, ranges, weights)), strict=True))


def _gauss_newton(
    terms: Sequence[tuple[float, float, float, float]],
    start: FloatArray,
    *,
    rel_tol: float,
    max_iter: int,
    length_scale: float,
) -> _PlanarSolution:
    """Gauss-Newton of a planar fix to ranges given as (beacon north, beacon east, range,
    weight) from ``start`` with the stopping rule of :func:`least_squares_fix`, and its
    covariance (HᵀV⁻¹H)⁻¹ at the solution."""
    north, east = (float(v) for v in start)
    for iteration in range(1, max_iter + 1):
        (nn, ne, ee), (gradient_n, gradient_e), _ = _normal_equations(terms, north, east)
        det = _planar_determinant(nn, ne, ee, _NO_2D_INFORMATION)
        step_n = (ee * gradient_n - ne * gradient_e) / det
        step_e = (nn * gradient_e - ne * gradient_n) / det
        north, east = north + step_n, east + step_e
        if math.hypot(step_n, step_e) <= rel_tol * max(math.hypot(north, east), length_scale):
            (nn, ne, ee), _, residuals = _normal_equations(terms, north, east)
            det = _planar_determinant(nn, ne, ee, _NO_2D_INFORMATION)
            covariance = np.array([[ee, -ne], [-ne, nn]]) / det
            return _PlanarSolution(
                np.array([north, east]), iteration, covariance, np.array(residuals)
            )
    raise EstimationError(f"Gauss–Newton did not converge in {max_iter} iterations")


def _length_scale(beacons: FloatArray) -> float:
    """L of the stopping rule of :func:`least_squares_fix`: the RMS distance (m) of the beacons
    (n, 2) from their centroid, at least 1 m."""
    return _length_scale_of(tuple(map(tuple, beacons.tolist())))


@functools.lru_cache(maxsize=256)
def _length_scale_of(beacons_ne: tuple[tuple[float, ...], ...]) -> float:
    """:func:`_length_scale` of beacons given as numbers (cached: the cycles of a record keep
    ranging the same beacons, and numpy's cost per call on a few points is most of it)."""
    beacons = np.array(beacons_ne)
    return max(float(np.sqrt(np.mean(np.sum((beacons - beacons.mean(axis=0)) ** 2, axis=1)))), 1.0)


def least_squares_fix(
    beacons_ne: npt.ArrayLike,
    ranges_m: npt.ArrayLike,
    variances_m2: npt.ArrayLike,
    initial_ne: npt.ArrayLike | None = None,
    *,
    rel_tol: float = 1e-6,
    max_iter: int = 20,
    time_s: float = math.nan,
) -> StaticFix:
    """Weighted nonlinear least-squares fix from in-plane ranges (report Sec. 3.1).

    Gauss–Newton: linearise the ranges about the current estimate (eq. 3), solve
    θ = (HᵀV⁻¹H)⁻¹HᵀV⁻¹r with V = diag(σ²ᵢ), update, repeat. Stopping rule (the report's
    ‖θᵢ − θᵢ₋₁‖/‖θᵢ₋₁‖ < ε_LS, made robust near the origin): stop when the update is at most
    rel_tol · max(‖position‖, L), L = RMS distance of the beacons from their centroid.
    Covariance Cθ = (HᵀV⁻¹H)⁻¹ at the solution (eq. 4).

    Start: ``initial_ne`` if given, else the beacon centroid; if that start fails (singular
    geometry on the way, no convergence), the closed-form planar solution (≥ 3 beacons).

    Args:
        beacons_ne: (n, 2) beacon north/east, m.
        ranges_m: (n,) in-plane ranges, m.
        variances_m2: (n,) in-plane range variances, m².
        initial_ne: (2,) start, m, or None.
        rel_tol: ε_LS.
        max_iter: Iteration limit per start.
        time_s: Time stamped on the fix, s.

    Raises:
        EstimationError: fewer than 2 beacons, bad shapes/values, singular geometry or no
            convergence from every start (the message gives each reason).
    """
    beacons = _as_points("beacons_ne", beacons_ne, 2)
    if len(beacons) < 2:
        raise EstimationError(f"a fix needs at least 2 beacons, got {len(beacons)}")
    ranges = _as_vector("ranges_m", ranges_m, len(beacons), positive=False)
    variances = _as_vector("variances_m2", variances_m2, len(beacons), positive=True)
    weights = 1.0 / variances
    centroid = beacons.mean(axis=0)
    length_scale = _length_scale(beacons)
    first_start = centroid if initial_ne is None else np.asarray(initial_ne, dtype=float)
    if first_start.shape != (2,) or not np.all(np.isfinite(first_start)):
        raise EstimationError(f"initial_ne must be 2 finite numbers, got {initial_ne!r}")
    terms = _range_terms(beacons, ranges, weights)
    failures: list[str] = []
    for label in ("initial guess" if initial_ne is not None else "centroid", "closed form"):
        try:
            if label == "closed form":
                if len(beacons) < 3:
                    failures.append("closed form: needs 3 beacons (2 give a mirror pair)")
                    break
                start = _closed_form_ne(beacons, ranges, weights)
            else:
                start = first_start
            solution = _gauss_newton(
                terms,
                start,
                rel_tol=rel_tol,
                max_iter=max_iter,
                length_scale=length_scale,
            )
        except EstimationError as err:
            failures.append(f"{label}: {err}")
            continue
        return solution.fix(time_s, FixMethod.LEAST_SQUARES)
    raise EstimationError("least-squares fix failed; " + "; ".join(failures))


def bancroft_fix(
    beacons_ned: npt.ArrayLike,
    slant_ranges_m: npt.ArrayLike,
    weights: npt.ArrayLike | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Direct 3-D fix from slant ranges: the modified Bancroft algorithm (report Sec. 3.2).

    Eqs. (5)–(6): ⟨sᵢ, x⟩ = λ + rᵢ with λ = ½xᵀx, rᵢ = ½(sᵢᵀsᵢ − dᵢ²). With the beacons
    (nearly) in one plane, as the report's surface nodes are, AᵀWA is singular in 3-D, so the
    problem is solved in the beacons' own frame: origin at their centroid, axes e₁, e₂ along
    their best-fit plane, e₃ its normal (pointing down). The in-plane part q and λ come from the
    weighted linear system, as a linear function of the out-of-plane coordinate h (exact also
    when the beacons are off the plane); the constraint 2λ = ‖q‖² + h² (the role of eq. 7) is
    then a quadratic in h whose two roots are the true position and its mirror image about the
    beacon plane.

    Noise can make the discriminant negative (complex roots: the spheres miss each other near
    the plane); it is then clipped to zero and both roots are the same point.

    Args:
        beacons_ned: (n, 3) beacon north/east/depth, m; n ≥ 3, not collinear.
        slant_ranges_m: (n,) slant ranges, m.
        weights: (n,) weights of the equations (default equal). The error of rᵢ is about
            dᵢ·δdᵢ, so 1 / (dᵢ² σ²ᵢ) is the natural choice for unequal noise.

    Returns:
        (deeper root, shallower root), each (3,) north, east, depth in m; the first lies on
        the far side of the beacon plane in the depth direction.

    Raises:
        EstimationError: fewer than 3 beacons, collinear beacons, bad values.
    """
    beacons = _as_points("beacons_ned", beacons_ned, 3)
    if len(beacons) < 3:
        raise EstimationError(f"Bancroft needs at least 3 beacons, got {len(beacons)}")
    ranges = _as_vector("slant_ranges_m", slant_ranges_m, len(beacons), positive=False)
    weight = (
        np.ones(len(beacons))
        if weights is None
        else _as_vector("weights", weights, len(beacons), positive=True)
    )
    centroid = beacons.mean(axis=0)
    _, _, axes = np.linalg.svd(beacons - centroid)
    if axes[2, 2] < 0.0:
        axes[2] = -axes[2]
    local = (beacons - centroid) @ axes.T
    a, b = _planar_linear_solution(local[:, :2], local[:, 2], ranges, weight)
    # 2(a₃ − b₃h) = ‖a₁₂ − b₁₂h‖² + h²  →  A h² + B h + C = 0, with A ≥ 1.
    quad_a = 1.0 + float(b[:2] @ b[:2])
    quad_b = 2.0 * (float(b[2]) - float(a[:2] @ b[:2]))
    quad_c = float(a[:2] @ a[:2]) - 2.0 * float(a[2])
    root_term = math.sqrt(max(quad_b**2 - 4.0 * quad_a * quad_c, 0.0))
    roots = []
    for h in ((-quad_b + root_term) / (2.0 * quad_a), (-quad_b - root_term) / (2.0 * quad_a)):
        q = a[:2] - b[:2] * h
        roots.append(np.asarray(centroid + axes.T @ np.array([q[0], q[1], h]), dtype=float))
    return roots[0], roots[1]


def choose_physical_root(
    roots: tuple[FloatArray, FloatArray], glider_depth_m: float | None = None
) -> FloatArray:
    """Pick the physical Bancroft root: nearest the known glider depth, else the deeper one."""
    first, second = roots
    if glider_depth_m is None:
        return first if first[2] >= second[2] else second
    if abs(first[2] - glider_depth_m) <= abs(second[2] - glider_depth_m):
        return first
    return second


def geometry_figure_of_merit(
    beacons_ne: npt.ArrayLike, position_ne: npt.ArrayLike, variances_m2: npt.ArrayLike
) -> float:
    """|Cθ| = det((HᵀV⁻¹H)⁻¹), m⁴ (report Sec. 3.1, Fig. 4a); inf for a singular geometry."""
    position = np.asarray(position_ne, dtype=float).reshape(2)
    return float(figure_of_merit_grid(beacons_ne, position[0], position[1], variances_m2))


def figure_of_merit_grid(
    beacons_ne: npt.ArrayLike,
    north_m: npt.ArrayLike,
    east_m: npt.ArrayLike,
    range_variance_m2: npt.ArrayLike,
) -> FloatArray:
    """|Cθ| over a grid of positions, m⁴ (report Fig. 4a).

    Args:
        beacons_ne: (n, 2) beacon north/east, m.
        north_m, east_m: Broadcastable position arrays, m (e.g. from np.meshgrid).
        range_variance_m2: In-plane range variance, m²: one value or one per beacon.

    Returns:
        Array of the broadcast shape; inf where the geometry gives no 2-D information
        (collinear directions, or a grid point on a beacon).
    """
    beacons = _as_points("beacons_ne", beacons_ne, 2)
    variances = np.broadcast_to(np.asarray(range_variance_m2, dtype=float), (len(beacons),))
    _as_vector("range_variance_m2", variances, len(beacons), positive=True)
    north, east = np.broadcast_arrays(
        np.asarray(north_m, dtype=float), np.asarray(east_m, dtype=float)
    )
    dn = north[..., None] - beacons[:, 0]
    de = east[..., None] - beacons[:, 1]
    distance_sq = dn**2 + de**2
    on_beacon = np.any(distance_sq == 0.0, axis=-1)
    weight = np.divide(
        1.0 / variances, distance_sq, out=np.zeros_like(distance_sq), where=distance_sq > 0.0
    )
    info_nn = np.sum(weight * dn**2, axis=-1)
    info_ne = np.sum(weight * dn * de, axis=-1)
    info_ee = np.sum(weight * de**2, axis=-1)
    determinant = info_nn * info_ee - info_ne**2
    singular = on_beacon | (determinant <= _RCOND_LIMIT * (info_nn + info_ee) ** 2)
    safe = np.where(singular, 1.0, determinant)
    return np.asarray(np.where(singular, np.inf, 1.0 / safe), dtype=float)


def group_into_cycles(
    ranges: Sequence[RangeMeasurement], cycle_s: float = CYCLE_S
) -> list[list[RangeMeasurement]]:
    """Split time-ordered ranges into ranging cycles with one range per distinct beacon.

    A cycle starts at a range and collects the following ones until a beacon repeats or
    ``cycle_s`` (report Sec. 2.3: 3 windows of 4 s) has elapsed since its start. Every group is
    returned, whatever its size; a caller making fixes keeps those with enough beacons.
    """
    cycles: list[list[RangeMeasurement]] = []
    current: list[RangeMeasurement] = []
    for measurement in sorted(ranges, key=lambda m: m.time_s):
        if current and (
            measurement.time_s - current[0].time_s >= cycle_s
            or any(m.beacon_id == measurement.beacon_id for m in current)
        ):
            cycles.append(current)
            current = []
        current.append(measurement)
    if current:
        cycles.append(current)
    return cycles


def fix_from_ranges(
    ranges: Sequence[RangeMeasurement],
    initial_ne: npt.ArrayLike | None = None,
    rel_tol: float = 1e-6,
    max_iter: int = 20,
) -> StaticFix:
    """least_squares_fix on one cycle of ranges, stamped with their mean time."""
    return least_squares_fix(
        [(m.beacon_north_m, m.beacon_east_m) for m in ranges],
        [m.range_m for m in ranges],
        [m.variance_m2 for m in ranges],
        initial_ne=initial_ne,
        rel_tol=rel_tol,
        max_iter=max_iter,
        time_s=float(np.mean([m.time_s for m in ranges])) if ranges else math.nan,
    )


def fix_groups(
    ranges: Sequence[RangeMeasurement], cycle_s: float = CYCLE_S
) -> list[list[RangeMeasurement]]:
    """Split time-ordered ranges into groups of one ranging cycle each: a group starts at a
    range and takes every following range within ``cycle_s`` of it, a node that answers twice
    included (a survey ship pings each transponder twice in a row). Every group is returned;
    a fix needs ranges of >= 3 distinct nodes."""
    groups: list[list[RangeMeasurement]] = []
    for measurement in sorted(ranges, key=lambda m: m.time_s):
        if groups and measurement.time_s - groups[-1][0].time_s < cycle_s:
            groups[-1].append(measurement)
        else:
            groups.append([measurement])
    return groups


class KinematicFit(NamedTuple):
    """Position and ground velocity at one instant fitted to ranges over a window.

    Attributes:
        time_s: The instant, s.
        state: (north m, east m, v_north m/s, v_east m/s).
        covariance: Its 4x4 covariance (m², m²/s, m²/s²).
        residuals_m: Measured minus predicted range of each range, m.
        normalised_residual2: Sum of squared residuals over their variances.
        iterations: Gauss-Newton iterations used.
    """

    time_s: float
    state: FloatArray
    covariance: FloatArray
    residuals_m: FloatArray
    normalised_residual2: float
    iterations: int


def _are_slant(ranges: Sequence[RangeMeasurement]) -> bool:
    """Whether the ranges of a fix are slant ranges (with their round trips), not in-plane.

    Raises:
        EstimationError: No ranges, a range or variance not finite and positive, or a mix.
    """
    if not ranges:
        raise EstimationError("a fix needs ranges")
    if not all(math.isfinite(m.range_m) and m.variance_m2 > 0.0 for m in ranges):
        raise EstimationError("ranges and their variances must be finite and positive")
    slant = ranges[0].round_trip is not None
    if any((m.round_trip is not None) != slant for m in ranges):
        raise EstimationError("a fix cannot mix slant and in-plane ranges")
    return slant


class _RangeSet:
    """The ranges of one fix as arrays, and their predicted values for a vehicle at position p
    and ground velocity v at time t0: in 3-D along both legs of each round trip (slant ranges),
    in the plane for in-plane ranges (no round trip)."""

    def __init__(
        self, ranges: Sequence[RangeMeasurement], time_s: float, depth_m: float | None
    ) -> None:
        self.slant = _are_slant(ranges)
        self.measured = np.array([m.range_m for m in ranges], dtype=float)
        self.variance = np.array([m.variance_m2 for m in ranges], dtype=float)
        trips = [m.round_trip for m in ranges]
        lag = np.array([m.time_s - time_s for m in ranges], dtype=float)
        if not self.slant:
            self.beacon = np.array([[(m.beacon_north_m, m.beacon_east_m, 0.0)] for m in ranges])
            self.offset = np.zeros_like(self.beacon)
            self.lag = lag[:, None]
            self.depth = np.zeros((len(ranges), 1))
            return
        self.beacon = np.array([t.beacon_ned_m for t in trips if t is not None], dtype=float)
        self.offset = np.array([t.vehicle_offset_ned_m for t in trips if t is not None])
        delay = np.array([t.vehicle_delay_s for t in trips if t is not None], dtype=float)
        self.lag = lag[:, None] + delay
        depths = []
        for trip in trips:
            assert trip is not None
            if trip.vehicle_depth_m is not None:
                depths.append(trip.vehicle_depth_m)
            elif depth_m is not None:
                depths.append((depth_m, depth_m))
            else:
                raise EstimationError("a slant range without the vehicle depth needs depth_m")
        self.depth = np.array(depths, dtype=float)

    def predict(
        self, position: FloatArray, velocity: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Predicted ranges (n,), and their derivatives by position (n, 2) and by ground
        velocity (n, 2)."""
        if not self.slant:  # one leg in the plane: the same numbers without the 3-D frame
            planar = position + velocity * self.lag - self.beacon[:, 0, :2]
            distance = np.sqrt(np.add.reduce(planar * planar, axis=1))
            if (distance == 0.0).any():
                raise EstimationError("position coincides with a beacon: range direction undefined")
            direction = planar / distance[:, None]
            return distance, direction, direction * self.lag
        legs = self.beacon.shape[1]
        vehicle = position[None, None, :] + velocity[None, None, :] * self.lag[:, :, None]
        delta = (
            np.concatenate(
                [vehicle + self.offset[:, :, :2], (self.depth + self.offset[:, :, 2])[:, :, None]],
                axis=2,
            )
            - self.beacon
        )
        length = np.linalg.norm(delta, axis=2)
        if np.any(length == 0.0):
            raise EstimationError("position coincides with a beacon: range direction undefined")
        unit = delta[:, :, :2] / length[:, :, None] / legs
        return (
            length.sum(axis=1) / legs,
            unit.sum(axis=1),
            (unit * self.lag[:, :, None]).sum(axis=1),
        )

    def planar_start(self) -> FloatArray | None:
        """A start for Gauss-Newton: the closed-form planar fix of the in-plane ranges the
        slant ranges imply at their depths (None if fewer than 3 beacons or degenerate)."""
        beacons = self.beacon[:, 0, :2]
        if len({tuple(b) for b in beacons}) < 3:
            return None
        dz = (self.depth + self.offset[:, :, 2])[:, 0] - self.beacon[:, 0, 2]
        in_plane = np.sqrt(np.maximum(self.measured**2 - (dz if self.slant else 0.0) ** 2, 0.0))
        try:
            return _closed_form_ne(beacons, in_plane, 1.0 / self.variance)
        except EstimationError:
            return None


def _starts(
    range_set: Callable[[], _RangeSet], initial_ne: npt.ArrayLike | None
) -> Iterator[FloatArray]:
    """The Gauss-Newton starts in turn, each computed only if the one before failed (the
    ranges' arrays, ``range_set()``, only after ``initial_ne``)."""
    if initial_ne is not None:
        yield np.asarray(initial_ne, dtype=float).reshape(2)
    ranges = range_set()
    planar = ranges.planar_start()
    if planar is not None:
        yield planar
    yield ranges.beacon[:, 0, :2].mean(axis=0)


def _slant_gauss_newton(
    data: _RangeSet,
    velocity: FloatArray,
    weights: FloatArray,
    start: FloatArray,
    *,
    rel_tol: float,
    max_iter: int,
    length_scale: float,
) -> _PlanarSolution:
    """Gauss-Newton of a motion fix from slant ranges with the stopping rule of
    :func:`least_squares_fix`, and its covariance (HᵀV⁻¹H)⁻¹ at the solution."""
    position = start.copy()
    for iteration in range(1, max_iter + 1):
        predicted, by_position, _ = data.predict(position, velocity)
        information = by_position.T @ (by_position * weights[:, None])
        step = _solve_information(
            information, by_position.T @ (weights * (data.measured - predicted)), _NO_2D_INFORMATION
        )
        position = position + step
        if _norm(step) <= rel_tol * max(_norm(position), length_scale):
            predicted, by_position, _ = data.predict(position, velocity)
            information = by_position.T @ (by_position * weights[:, None])
            covariance = _solve_information(information, np.eye(2), _NO_2D_INFORMATION)
            return _PlanarSolution(position, iteration, covariance, data.measured - predicted)
    raise EstimationError(f"Gauss–Newton did not converge in {max_iter} iterations")


def motion_fix(
    ranges: Sequence[RangeMeasurement],
    time_s: float,
    velocity_ne: npt.ArrayLike = (0.0, 0.0),
    *,
    depth_m: float | None = None,
    initial_ne: npt.ArrayLike | None = None,
    rel_tol: float = 1e-6,
    max_iter: int = 20,
) -> StaticFix:
    """Weighted least-squares position at ``time_s`` (s) of a vehicle moving at the ground
    velocity ``velocity_ne`` (m/s), from ranges taken at their own instants (a static fix when
    the velocity is 0): slant ranges along both legs of their round trips (the vehicle depth
    from each round trip, else ``depth_m``), in-plane ranges in the plane. Gauss-Newton from
    ``initial_ne``, then the closed-form planar solution, then the beacons' centroid; the
    stopping rule and the covariance (HᵀV⁻¹H)⁻¹ of :func:`least_squares_fix`.

    Raises:
        EstimationError: Fewer than 2 ranges, bad values, singular geometry or no convergence.
    """
    if len(ranges) < 2:
        raise EstimationError(f"a fix needs at least 2 ranges, got {len(ranges)}")
    slant = _are_slant(ranges)
    velocity = np.asarray(velocity_ne, dtype=float).reshape(2)
    length_scale = _length_scale_of(tuple((m.beacon_north_m, m.beacon_east_m) for m in ranges))
    if slant:
        data = _RangeSet(ranges, time_s, depth_m)
        weights = 1.0 / data.variance
        range_set: Callable[[], _RangeSet] = lambda: data  # noqa: E731 (the arrays exist already)
    else:  # each range from where the vehicle was then: the beacon moved back instead; in
        # Python numbers, as the arrays of _RangeSet are needed only if the first start fails
        v_north, v_east = velocity.tolist()
        terms = [
            (
                m.beacon_north_m - v_north * (m.time_s - time_s),
                m.beacon_east_m - v_east * (m.time_s - time_s),
                m.range_m,
                1.0 / m.variance_m2,
            )
            for m in ranges
        ]
        range_set = functools.partial(_RangeSet, ranges, time_s, depth_m)
    failures = []
    for start in _starts(range_set, initial_ne):
        try:
            if slant:
                solution = _slant_gauss_newton(
                    data,
                    velocity,
                    weights,
                    start,
                    rel_tol=rel_tol,
                    max_iter=max_iter,
                    length_scale=length_scale,
                )
            else:
                solution = _gauss_newton(
                    terms, start, rel_tol=rel_tol, max_iter=max_iter, length_scale=length_scale
                )
        except EstimationError as err:
            failures.append(str(err))
            continue
        return solution.fix(time_s, FixMethod.MOTION_LEAST_SQUARES)
    raise EstimationError("motion fix failed; " + "; ".join(failures))


def common_bias_shift_ne(
    ranges: Sequence[RangeMeasurement],
    fix: StaticFix,
    velocity_ne: npt.ArrayLike = (0.0, 0.0),
    *,
    depth_m: float | None = None,
) -> FloatArray:
    """How far one slant-range bias common to every range of ``ranges`` (``range_bias:
    common``) moves their least-squares ``fix`` (of :func:`motion_fix` with ``velocity_ne`` m/s
    and ``depth_m``, or of :func:`fix_from_ranges` at velocity 0): (north, east), m per m of
    bias, (HᵀV⁻¹H)⁻¹HᵀV⁻¹·g with H the ranges' derivatives by position at the fix, V their
    variances and g each range's move per metre of bias: 1 for a slant range, R3D/R for an
    in-plane one (R = sqrt(R3D² − δz²)).

    Raises:
        EstimationError: The fix on a beacon (H undefined), or a slant range without depth.
    """
    data = _RangeSet(ranges, fix.time_s, depth_m)
    position = np.array([fix.north_m, fix.east_m])
    velocity = np.asarray(velocity_ne, dtype=float).reshape(2)
    _, by_position, _ = data.predict(position, velocity)
    gain = 1.0 if data.slant else np.array([m.slant_range_m / m.range_m for m in ranges])
    shift: FloatArray = fix.covariance @ (by_position.T @ (gain / data.variance))
    return shift


def kinematic_fit(
    ranges: Sequence[RangeMeasurement],
    time_s: float,
    *,
    depth_m: float | None = None,
    initial_ne: npt.ArrayLike | None = None,
    rel_tol: float = 1e-6,
    max_iter: int = 30,
) -> KinematicFit:
    """Weighted least-squares position and ground velocity at ``time_s`` (s) of a vehicle
    moving straight at constant speed, from ranges over a window (>= 4, of >= 3 beacons): the
    prediction of :func:`motion_fix` with the velocity unknown too. Gauss-Newton from the
    static solution.

    Raises:
        EstimationError: Too few ranges or beacons, singular geometry, no convergence.
    """
    if len(ranges) < 4 or len({m.beacon_id for m in ranges}) < 3:
        raise EstimationError("a kinematic fit needs >= 4 ranges of >= 3 beacons")
    data = _RangeSet(ranges, time_s, depth_m)
    weights = 1.0 / data.variance
    start = motion_fix(ranges, time_s, depth_m=depth_m, initial_ne=initial_ne)
    theta = np.array([start.north_m, start.east_m, 0.0, 0.0])
    for iteration in range(1, max_iter + 1):  # noqa: B007 (iteration is reported)
        predicted, by_position, by_velocity = data.predict(theta[:2], theta[2:])
        jacobian = np.hstack([by_position, by_velocity])
        information = jacobian.T @ (jacobian * weights[:, None])
        step = _solve_information(
            information,
            jacobian.T @ (weights * (data.measured - predicted)),
            "ranges give no position and velocity (too short a window?)",
        )
        theta = theta + step
        if np.linalg.norm(step[:2]) <= rel_tol * max(float(np.linalg.norm(theta[:2])), 1.0):
            break
    else:
        raise EstimationError(f"kinematic fit did not converge in {max_iter} iterations")
    predicted, by_position, by_velocity = data.predict(theta[:2], theta[2:])
    jacobian = np.hstack([by_position, by_velocity])
    information = jacobian.T @ (jacobian * weights[:, None])
    covariance = _solve_information(information, np.eye(4), "no position and velocity")
    residuals = data.measured - predicted
    return KinematicFit(
        time_s, theta, covariance, residuals, float(np.sum(residuals**2 * weights)), iteration
    )
