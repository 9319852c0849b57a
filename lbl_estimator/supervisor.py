"""Supervision of the track filter: what to feed it, when to start it and when to start again.

Room: the streaming estimator around the pure filter of :mod:`lbl_estimator.ekf`. A
:class:`TrackSupervisor` takes time-ordered ranges and compass readings and

- *screens* them (:class:`InputScreen`): NON_FINITE (a NaN or inf input), OUT_OF_RANGE (a
  negative range, an absurd turn rate), DUPLICATE (the same range of a beacon or the same compass
  reading again), OUT_OF_ORDER (older than the state);
- *gates* the filter's updates (:class:`Gates`): INNOVATION_GATE, HEADING_SPIKE;
- *starts* the filter (:class:`Starter`, once a compass heading has been seen): from a kinematic
  fit of position and ground velocity to the ranges of ``initial_state.fit_window_s`` (any
  vehicle; the velocity's covariance includes how far the motion model lets it wander from the
  window's mean), or from the static fix of one ``cycle_s`` (the report); or from a position fix;
- *cross-checks* it against the fix of each later cycle, referred to the filter's time with the
  filter's own velocity (``health.max_fix_disagreements``);
- *restarts* it (:class:`HealthWatch`): after an input gap (``health.max_gap_s``), when an input
  comes more than ``health.max_range_gap_s`` after the last range or position fix (an
  observation gap: the prediction across it is dropped, and the next compass reading seeds the
  heading again), when a compass reading beyond the heading-spike bound comes more than
  ``health.unobserved_after_s`` after the last one (the vehicle turned unobserved: a shorter
  observation gap; the reading seeds the heading), and on divergence (position variance, a
  run of rejections, the windowed mean NIS, fixes disagreeing cycle after cycle). Every start
  is listed with its cause (:attr:`TrackSupervisor.starts`).

Ranges with a round trip (the slant-range model) update the filter through ``ekf.update_slant``,
in-plane ranges through ``ekf.update_range``; position fixes through ``ekf.update_position``.

A step the filter cannot take (a non-finite result, an undefined Jacobian, an absurd turn) is
rejected NUMERICAL_FAILURE and the previous state kept, so the state is always finite. Every
rejection is counted by reason. Every number comes from :class:`~lbl_estimator.config.
EstimatorConfig` (``motion_model``, ``noise``, ``gates``, ``initial_state``, ``cycle_s``,
``health``).

The seams: the motion model is the filter's (``ekf.predict`` / ``ekf.start_state`` for
``motion_model``); the gating policy is :class:`Gates`; the restart policy is
:class:`HealthWatch` with the gap checks of :meth:`TrackSupervisor._check_time` and
:meth:`TrackSupervisor._check_range_gap`.
"""

from __future__ import annotations

import enum
import functools
import logging
import math
from collections import deque
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from lbl_estimator import ekf, static_fix
from lbl_estimator.config import DepthSource, EstimatorConfig, StartMethod
from lbl_estimator.errors import ConfigError, EstimationError
from lbl_estimator.times import time_text
from lbl_estimator.types import PositionFix, RangeMeasurement, Rejection

__all__ = [
    "SURFACE_SPEED_STD_MPS",
    "CycleFix",
    "CycleFixes",
    "DivergenceCause",
    "FilterHealth",
    "FilterStart",
    "FilterStatus",
    "Gates",
    "HealthWatch",
    "InputScreen",
    "StartCause",
    "StartPoint",
    "Starter",
    "TrackSupervisor",
]

_LOG = logging.getLogger(__name__)

#: A static fix starts its Gauss-Newton iterations from the previous cycle's fix when that is at
#: most this many cycles old (a few steps instead of many; the same fix within the iterations'
#: tolerance).
_WARM_START_CYCLES = 5
#: Beacons needed for a planar static fix.
_FIX_BEACONS = 3
#: Ranges needed for a kinematic fit (4 unknowns), and the most it may leave out as outliers.
_FIT_RANGES = 6
_FIT_OUTLIERS = 3


class FilterHealth(enum.Enum):
    """Condition of the supervised filter, for a node to publish. Values are stable strings."""

    UNINITIALISED = "uninitialised"  # no state yet: before the first static fix, after a gap
    OK = "ok"
    DEGRADED = "degraded"  # a divergence indicator is past health.degraded_fraction of its limit
    DIVERGED = "diverged"  # divergence detected: state dropped, waiting for a static fix
    REINITIALISED = "reinitialised"  # restarted, until nis_window ranges have been accepted


class DivergenceCause(enum.Enum):
    """Which indicator declared a divergence."""

    POSITION_VARIANCE = "position_variance"
    REJECTION_RUN = "consecutive_rejections"
    NIS = "nis_window_mean"
    FIX_DISAGREEMENT = "static_fix_disagreement"


_DIVERGENCE_CAUSES = tuple(DivergenceCause)


class StartCause(enum.Enum):
    """Why the filter (re)started. Values are stable strings."""

    FIRST = "first"  # the record's first start
    # no range or position fix for health.max_range_gap_s, or a compass reading beyond the
    # heading-spike bound after more than health.unobserved_after_s without one (a turn unseen)
    OBSERVATION_GAP = "observation_gap"
    INPUT_GAP = "input_gap"  # no input at all for health.max_gap_s
    DIVERGENCE = "divergence"  # a divergence (its cause in FilterStart.divergence)
    SAVED_STATE = "saved_state"  # continued from a saved state


class FilterStart(NamedTuple):
    """One start of the filter: its time (s), why, the divergence that caused it (or None),
    and what it started from ("kinematic_fit", "static_fix", "position_fix", "saved_state")."""

    time_s: float
    cause: StartCause
    divergence: DivergenceCause | None
    method: str


class FilterStatus(NamedTuple):
    """Health of the supervised filter and its counters.

    Attributes:
        health: Current condition.
        divergences: Divergences detected so far.
        reinitialisations: Starts after the first (after a divergence or a gap).
        last_divergence: Cause of the latest divergence, or None.
        rejection_run: Longest current run of consecutive rejections.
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


#: Speed through the water of a glider at the surface (1σ), m/s: it does not fly there; wind and
#: waves move it a little through the water.
SURFACE_SPEED_STD_MPS = 0.02

# Runs of consecutive rejections are counted per stream; OUT_OF_ORDER counts in its own run.
# The range and heading streams are named as the history's epochs ("range", "heading").
_RANGE, _HEADING, _POSITION, _TIME = "range", "heading", "position", "time"


@functools.cache
def _chi2_quantile(probability: float, dof: int) -> float:
    """Chi-square quantile: closed forms for 1 and 2 degrees of freedom (fixes of three and
    four beacons; scipy's within 2e-14), else scipy's (cached: it costs ~0.1 ms a call)."""
    if dof == 1:
        return ekf.gate_threshold(probability)
    if dof == 2:
        return -2.0 * math.log1p(-probability)
    from scipy.stats import chi2  # noqa: PLC0415 (start-up: scipy.stats takes ~1.5 s to import)

    return float(chi2.ppf(probability, dof))


def _chi2_2dof(probability: float) -> float:
    """Chi-square (2 dof) quantile −2 ln(1 − p); inf for p = 1."""
    return math.inf if probability >= 1.0 else -2.0 * math.log1p(-probability)


class Gates(NamedTuple):
    """The gating policy: which updates the filter takes.

    Attributes:
        range_nis: NIS limit of a range update (chi-square, 1 dof; inf: no gate).
        heading_nis: NIS limit of a compass update (inf unless ``gates.gate_headings``).
        heading_spike_rad: A compass innovation beyond this is a HEADING_SPIKE, rad (None: off).
        max_turn_rate_rps: A turn-rate input beyond ± this is OUT_OF_RANGE, rad/s.
        fix_probability: Probability inside the gates of the static-fix check.
        fix_distance2: Limit of the squared normalised filter-to-fix distance (chi-square,
            2 dof: the exponential distribution's −2 ln(1 − p)).
        position_nis: NIS limit of a position fix (chi-square, 2 dof; inf: no gate).
    """

    range_nis: float
    heading_nis: float
    heading_spike_rad: float | None
    max_turn_rate_rps: float
    fix_probability: float
    fix_distance2: float
    position_nis: float

    @classmethod
    def from_config(cls, config: EstimatorConfig) -> Gates:
        """The chi-square gates and bounds of ``config.gates`` and ``config.health``."""
        gates = config.gates
        spike_deg = gates.heading_spike_deg
        range_nis = ekf.gate_threshold(gates.innovation_gate_probability)
        fix_probability = config.health.fix_gate_probability
        return cls(
            range_nis=range_nis,
            heading_nis=range_nis if gates.gate_headings else math.inf,
            heading_spike_rad=None if spike_deg is None else math.radians(spike_deg),
            max_turn_rate_rps=math.radians(gates.max_turn_rate_dps),
            fix_probability=fix_probability,
            fix_distance2=_chi2_2dof(fix_probability),
            position_nis=_chi2_2dof(config.position_fixes.gate_probability),
        )

    def fix_consistent(self, residual2: float, beacons: int) -> bool:
        """Whether a static fix's normalised squared residuals pass the chi-square gate of
        n − 2 degrees of freedom (three beacons give one; fewer cannot be checked)."""
        return self.fit_consistent(residual2, beacons - 2)

    def fit_consistent(self, residual2: float, dof: int) -> bool:
        """Whether normalised squared residuals pass the chi-square gate of ``dof`` degrees of
        freedom (< 1: cannot be checked)."""
        return dof < 1 or residual2 <= _chi2_quantile(self.fix_probability, dof)


class InputScreen:
    """Rejects what no filter can use, before any filtering: non-finite or negative values,
    absurd turn rates, and the same message twice."""

    def __init__(self, max_turn_rate_rps: float) -> None:
        self._max_turn_rate_rps = max_turn_rate_rps
        self._last_ranges: dict[int, tuple[float, float]] = {}
        self._last_compass: tuple[float, float] | None = None

    def range(self, m: RangeMeasurement) -> tuple[Rejection, str] | None:
        """NON_FINITE, OUT_OF_RANGE (negative) or DUPLICATE with a detail, else None (and the
        range is remembered)."""
        numbers = (m.time_s, m.range_m, m.beacon_north_m, m.beacon_east_m, m.variance_m2)
        if not (all(map(math.isfinite, numbers)) and m.variance_m2 > 0.0):
            return Rejection.NON_FINITE, f"range {m}"
        if m.range_m < 0.0:
            return Rejection.OUT_OF_RANGE, f"negative range {m}"
        if self._last_ranges.get(m.beacon_id) == (m.time_s, m.range_m):
            return Rejection.DUPLICATE, f"range {m}"
        self._last_ranges[m.beacon_id] = (m.time_s, m.range_m)
        return None

    def position(self, fix: PositionFix) -> tuple[Rejection, str] | None:
        """NON_FINITE (or a variance not positive), else None."""
        numbers = (fix.time_s, fix.north_m, fix.east_m, fix.variance_m2)
        if not (all(map(math.isfinite, numbers)) and fix.variance_m2 > 0.0):
            return Rejection.NON_FINITE, f"position fix {fix}"
        return None

    def turn_rate(self, rps: float) -> tuple[Rejection, str] | None:
        """NON_FINITE or OUT_OF_RANGE for a turn-rate input (rad/s), else None."""
        if not math.isfinite(rps):
            return Rejection.NON_FINITE, f"turn rate {rps}"
        if abs(rps) > self._max_turn_rate_rps:
            return Rejection.OUT_OF_RANGE, f"turn rate {rps} rad/s"
        return None

    def heading(
        self, time_s: float, heading_rad: float, turn_rate_rps: float | None
    ) -> tuple[Rejection, str] | None:
        """NON_FINITE, OUT_OF_RANGE (turn rate) or DUPLICATE, else None (and remembered)."""
        if not (math.isfinite(time_s) and math.isfinite(heading_rad)) or (
            turn_rate_rps is not None and not math.isfinite(turn_rate_rps)
        ):
            return Rejection.NON_FINITE, f"heading {heading_rad} at {time_text(time_s)}"
        if turn_rate_rps is not None and abs(turn_rate_rps) > self._max_turn_rate_rps:
            return Rejection.OUT_OF_RANGE, f"turn rate {turn_rate_rps} rad/s"
        if self._last_compass == (time_s, heading_rad):
            return Rejection.DUPLICATE, f"heading {heading_rad} at {time_text(time_s)}"
        self._last_compass = (time_s, heading_rad)
        return None


class CycleFix(NamedTuple):
    """A fix of one ranging cycle, the sum of its squared normalised range residuals
    (dimensionless) and the number of ranges it used."""

    fix: static_fix.StaticFix
    residual2: float
    beacons: int


class CycleFixes:
    """Collects the ranges of one ranging cycle (the latest range of each beacon within
    ``cycle_s``) and makes a least-squares fix once >= 3 beacons are in: the report's static
    fix, or with a ground velocity (or slant ranges) :func:`static_fix.motion_fix` at a given
    time."""

    def __init__(self, cycle_s: float) -> None:
        self._cycle_s = cycle_s
        self._candidates: dict[int, RangeMeasurement] = {}
        self._last_fix_ne: tuple[float, float] | None = None
        self._last_fix_s = -math.inf

    def collect(self, m: RangeMeasurement) -> None:
        """Keep ``m`` for the next fix (replacing its beacon's earlier range)."""
        self._candidates[m.beacon_id] = m

    def clear(self) -> None:
        """Forget the ranges collected (the next fix starts from the next cycle)."""
        self._candidates.clear()

    @property
    def ranges(self) -> list[RangeMeasurement]:
        """The ranges collected so far."""
        return list(self._candidates.values())

    def add(
        self,
        m: RangeMeasurement,
        *,
        velocity_ne: tuple[float, float] | None = None,
        time_s: float | None = None,
        depth_m: float | None = None,
    ) -> CycleFix | None:
        """Collect ``m``; the fix once the cycle holds ranges of >= 3 beacons, else None (also
        when the fix fails: singular geometry, no convergence). The fix refers to ``time_s``
        (default: the ranges' mean time) with the vehicle moving at ``velocity_ne`` (m/s;
        default: still); ``depth_m`` is the depth of slant ranges without their own."""
        candidates = self._candidates
        candidates[m.beacon_id] = m
        for beacon_id in [b for b, c in candidates.items() if c.time_s < m.time_s - self._cycle_s]:
            del candidates[beacon_id]
        if len(candidates) < _FIX_BEACONS:
            return None
        ranges = list(candidates.values())
        variances = [r.variance_m2 for r in ranges]
        recent = m.time_s - self._last_fix_s < _WARM_START_CYCLES * self._cycle_s
        initial_ne = self._last_fix_ne if recent else None  # never the filter's state
        fix_time_s = float(np.mean([r.time_s for r in ranges])) if time_s is None else time_s
        try:
            with np.errstate(all="ignore"):
                if velocity_ne is None and m.round_trip is None:
                    fix = static_fix.least_squares_fix(
                        np.array([(r.beacon_north_m, r.beacon_east_m) for r in ranges]),
                        np.array([r.range_m for r in ranges]),
                        np.array(variances),
                        initial_ne=initial_ne,
                        time_s=fix_time_s,
                    )
                else:
                    fix = static_fix.motion_fix(
                        ranges,
                        fix_time_s,
                        velocity_ne or (0.0, 0.0),
                        depth_m=depth_m,
                        initial_ne=initial_ne,
                    )
        except EstimationError as err:
            _LOG.warning("static fix failed at %s: %s", time_text(m.time_s), err)
            return None
        candidates.clear()  # the next fix uses the next cycle's ranges
        self._last_fix_ne, self._last_fix_s = (fix.north_m, fix.east_m), m.time_s
        residuals = np.asarray(fix.residuals_m).tolist()  # a few: Python numbers are cheaper
        residual2 = sum(r * r / v for r, v in zip(residuals, variances, strict=True))
        return CycleFix(fix, residual2, len(ranges))


class StartPoint(NamedTuple):
    """Where a filter can start: at ``time_s`` (s), position (m) or position and ground velocity
    (m, m/s) in ``mean`` with its covariance, from ``method`` ("static_fix", "kinematic_fit",
    "position_fix")."""

    time_s: float
    mean: np.ndarray
    covariance: np.ndarray
    method: str


class Starter:
    """Collects ranges until the filter can start: a kinematic fit of position and ground
    velocity to the ranges of ``initial_state.fit_window_s`` (at least 6 ranges of 3 beacons;
    a range whose residual fails the chi-square gate of ``health.fix_gate_probability`` is left
    out, at most three), or the report's static fix of one cycle."""

    def __init__(self, config: EstimatorConfig, gates: Gates, depth_m: float | None) -> None:
        self._kinematic = config.initial_state.start is StartMethod.KINEMATIC_FIT
        self._psd = config.noise.process_noise_psd
        self._window_s = config.initial_state.fit_window_s
        self._fixes = CycleFixes(config.cycle_s)
        self._gates = gates
        self._depth_m = depth_m
        self._ranges: list[RangeMeasurement] = []

    def clear(self) -> None:
        """Forget the ranges collected."""
        self._fixes.clear()
        self._ranges.clear()

    def collect(self, m: RangeMeasurement) -> None:
        """Keep ``m`` for the start (before a compass heading is known)."""
        if self._kinematic:
            self._append(m)
        else:
            self._fixes.collect(m)

    def add(self, m: RangeMeasurement, heading_rad: float) -> StartPoint | None:
        """Collect ``m``; where to start once the ranges allow it, else None. ``heading_rad``:
        the vehicle's heading (rad), for the kinematic fit's motion noise."""
        if not self._kinematic:
            cycle = self._fixes.add(m, depth_m=self._depth_m)
            if cycle is None:
                return None
            fix = cycle.fix
            return StartPoint(
                m.time_s, np.array([fix.north_m, fix.east_m]), fix.covariance, "static_fix"
            )
        self._append(m)
        ranges = self._ranges
        if (
            m.time_s - ranges[0].time_s < self._window_s
            or len(ranges) < _FIT_RANGES
            or len({r.beacon_id for r in ranges}) < _FIX_BEACONS
        ):
            return None
        fit = self._fit(list(ranges), m.time_s)
        if fit is None:
            ranges.pop(0)  # slide the window
            return None
        span_s = m.time_s - ranges[0].time_s
        ranges.clear()
        covariance = fit.covariance.copy()
        covariance[2:, 2:] += self._velocity_wander(fit.state[2:], heading_rad, span_s)
        return StartPoint(fit.time_s, fit.state, covariance, "kinematic_fit")

    def _velocity_wander(
        self, velocity_ne: np.ndarray, heading_rad: float, span_s: float
    ) -> np.ndarray:
        """Covariance (m²/s²) of the ground velocity at the end of a fit window of ``span_s``
        (s) about the window's mean velocity, which is what a constant-velocity fit measures:
        the motion model's random walks on ψ, Va, Vx, Vy over the window, q·T/3 for a Wiener
        process (Var[v(T) − mean of v over T] = qT/3), carried onto the ground velocity
        v = Va (cos ψ, sin ψ) + (Vx, Vy) at Va = the fitted velocity along ``heading_rad``."""
        va = float(velocity_ne[0] * math.cos(heading_rad) + velocity_ne[1] * math.sin(heading_rad))
        jacobian = np.zeros((2, 4))  # by ψ, Va, Vx, Vy
        for axis, row in enumerate(_ground_velocity_rows(heading_rad, va)):
            for index, coefficient in row:
                jacobian[axis, index - ekf.HEADING] = coefficient
        density = np.diag(self._psd[ekf.HEADING : ekf.CURRENT_EAST + 1])
        return jacobian @ density @ jacobian.T * (span_s / 3.0)

    def _append(self, m: RangeMeasurement) -> None:
        self._ranges.append(m)
        while m.time_s - self._ranges[0].time_s > 2.0 * self._window_s:
            self._ranges.pop(0)

    def _fit(self, ranges: list[RangeMeasurement], time_s: float) -> static_fix.KinematicFit | None:
        """The kinematic fit of ``ranges`` with up to ``_FIT_OUTLIERS`` of them left out (the
        worst normalised residual first) until its residuals pass the chi-square gate; a fit
        still failing it then (ranges biased alike, e.g. a sound speed off) is kept with its
        covariance scaled by its residuals' variance factor, so that it claims no more than
        its scatter supports; None when the fit fails or too few ranges remain."""
        for _ in range(_FIT_OUTLIERS + 1):
            try:
                with np.errstate(all="ignore"):
                    fit = static_fix.kinematic_fit(ranges, time_s, depth_m=self._depth_m)
            except EstimationError as err:
                _LOG.debug("kinematic fit failed at %.3f s: %s", time_s, err)
                return None
            dof = len(ranges) - 4
            if self._gates.fit_consistent(fit.normalised_residual2, dof):
                return fit
            variances = np.array([r.variance_m2 for r in ranges])
            worst = int(np.argmax(fit.residuals_m**2 / variances))
            fewer = ranges[:worst] + ranges[worst + 1 :]
            if len(fewer) < _FIT_RANGES or len({r.beacon_id for r in fewer}) < _FIX_BEACONS:
                break
            ranges = fewer
        factor = fit.normalised_residual2 / max(dof, 1)
        return fit._replace(covariance=fit.covariance * max(factor, 1.0))


class HealthWatch:
    """The restart policy's indicators: runs of consecutive rejections per stream, the window
    of accepted ranges' NIS, consecutive static fixes disagreeing with the filter; and the
    counts of starts and divergences. :meth:`fractions` gives each as a fraction of its limit
    (``config.health``); at 1 the filter has diverged."""

    def __init__(self, config: EstimatorConfig) -> None:
        health = config.health
        self._max_position_variance_m2 = health.max_position_variance_m2
        self._max_rejections = health.max_consecutive_rejections
        self._nis_mean_limit = health.nis_mean_limit
        self._max_fix_disagreements = health.max_fix_disagreements
        self._nis_window = health.nis_window
        self._degraded_fraction = health.degraded_fraction
        self._runs = {_RANGE: 0, _HEADING: 0, _POSITION: 0, _TIME: 0}
        self._nis: deque[float] = deque(maxlen=health.nis_window)
        self.fix_disagreements = 0
        self.starts = 0
        self.ranges_since_start = 0
        self.divergences = 0
        self.last_divergence: DivergenceCause | None = None
        self.diverged = False

    @property
    def rejection_run(self) -> int:
        """Longest current run of consecutive rejections."""
        return max(self._runs.values())

    def started(self) -> None:
        """A (re)start: the runs, the NIS window and the fix disagreements begin afresh."""
        self.fix_disagreements = 0
        self.starts += 1
        self.ranges_since_start = 0
        self._nis.clear()
        self._runs = dict.fromkeys(self._runs, 0)

    def dropped(self, *, diverged: bool) -> None:
        """The state was dropped, after a divergence or not (a gap)."""
        self.diverged = diverged

    def fix_agrees(self) -> None:
        """A cycle's static fix agreed with the filter: the run of disagreements ends."""
        self.fix_disagreements = 0

    def fix_disagrees(self) -> int:
        """A cycle's static fix disagreed with the filter; the run of disagreements so far."""
        self.fix_disagreements += 1
        return self.fix_disagreements

    def rejected(self, stream: str) -> None:
        """One more rejection in a row of ``stream`` (range, heading or time)."""
        self._runs[stream] += 1

    def accepted(self, stream: str, nis: float) -> None:
        """An update of ``stream`` (range or heading) was taken, with its NIS."""
        self._runs[stream] = self._runs[_TIME] = 0
        if stream == _RANGE:
            self._nis.append(nis)
            self.ranges_since_start += 1

    def nis_mean(self) -> float | None:
        """Mean NIS over the full window, or None before it is full."""
        if len(self._nis) < self._nis_window:
            return None
        return math.fsum(self._nis) / len(self._nis)

    def fractions(self, state: ekf.FilterState) -> list[float]:
        """Each divergence indicator's fraction of its limit (>= 1: diverged), in the order of
        :class:`DivergenceCause` (plain numbers: this runs at every epoch)."""
        nis_mean = self.nis_mean()
        limit = self._max_fix_disagreements
        return [
            ekf.position_variance_m2(state) / self._max_position_variance_m2,
            self.rejection_run / self._max_rejections,
            0.0 if nis_mean is None else nis_mean / self._nis_mean_limit,
            0.0 if limit is None else self.fix_disagreements / limit,
        ]

    def divergence(self, state: ekf.FilterState) -> tuple[DivergenceCause, float] | None:
        """The indicator at or past its limit (the largest; the first of equals) with its
        fraction, or None."""
        fractions = self.fractions(state)
        fraction = max(fractions)
        if fraction < 1.0:
            return None
        cause = _DIVERGENCE_CAUSES[fractions.index(fraction)]
        self.divergences += 1
        self.last_divergence = cause
        return cause, fraction

    def health(self, state: ekf.FilterState | None) -> FilterHealth:
        """The condition to report (see :class:`FilterHealth`)."""
        if state is None:
            return FilterHealth.DIVERGED if self.diverged else FilterHealth.UNINITIALISED
        if max(self.fractions(state)) >= self._degraded_fraction:
            return FilterHealth.DEGRADED
        if self.starts > 1 and self.ranges_since_start < self._nis_window:
            return FilterHealth.REINITIALISED
        return FilterHealth.OK


class TrackSupervisor:
    """Streaming hybrid EKF over time-ordered ranges, compass headings and position fixes (module
    docstring).

    Without ``initial`` the filter starts (:class:`Starter`) once a compass heading has been
    seen; ranges before that only feed the start. With ``initial`` (a saved state of the
    configured states, :attr:`layout`) it continues from there. ``beacons``: the record's
    beacon ids, for ``range_bias: per_beacon``.

    Raises:
        ConfigError: ``initial`` of the wrong dimension or not finite; per-beacon biases
            without ``beacons``.
    """

    def __init__(
        self,
        config: EstimatorConfig,
        initial: ekf.FilterState | None = None,
        beacons: Sequence[int] = (),
    ) -> None:
        self._config = config
        self._layout = ekf.StateLayout.from_config(config, beacons)
        self._dim = self._layout.dimension
        self._noise = config.noise
        self._gates = Gates.from_config(config)
        self._screen = InputScreen(self._gates.max_turn_rate_rps)
        self._depth_m = (
            config.vehicle.nominal_depth_m if config.vehicle.depth is DepthSource.STATE else None
        )
        self._starter = Starter(config, self._gates, self._depth_m)
        self._checks = CycleFixes(config.cycle_s)
        self._watch = HealthWatch(config)
        self._state: ekf.FilterState | None = None
        self._turn_rate_rps = 0.0
        self._last_heading_rad: float | None = None
        self._start_heading_variance_rad2 = config.noise.heading_variance_rad2
        self._last_observation_s = -math.inf
        self._next_fix_check_s = -math.inf
        self._rejections: dict[Rejection, int] = {}
        self._history = ekf.HistoryBuffer(self._dim)
        self._starts: list[FilterStart] = []
        self._next_cause: tuple[StartCause, DivergenceCause | None] = (StartCause.FIRST, None)
        if initial is not None:
            x, P = np.asarray(initial.x, dtype=float), np.asarray(initial.P, dtype=float)
            if x.shape != (self._dim,) or P.shape != (self._dim, self._dim):
                raise ConfigError("initial", f"state must have {self._dim} components")
            if not (
                math.isfinite(initial.time_s) and np.isfinite(x).all() and np.isfinite(P).all()
            ):
                raise ConfigError("initial", "time, mean and covariance must be finite")
            self._next_cause = (StartCause.SAVED_STATE, None)
            self._start(ekf.FilterState(float(initial.time_s), x.copy(), P.copy()), "saved_state")

    @property
    def layout(self) -> ekf.StateLayout:
        """The states the filter carries."""
        return self._layout

    @property
    def state(self) -> ekf.FilterState | None:
        """Latest posterior, or None until started."""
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
    def starts(self) -> tuple[FilterStart, ...]:
        """Every start so far, with its cause."""
        return tuple(self._starts)

    @property
    def health(self) -> FilterHealth:
        """Current condition (see FilterHealth)."""
        return self._watch.health(self._state)

    @property
    def status(self) -> FilterStatus:
        """Health and its counters."""
        watch, state = self._watch, self._state
        return FilterStatus(
            health=watch.health(state),
            divergences=watch.divergences,
            reinitialisations=max(0, watch.starts - 1),
            last_divergence=watch.last_divergence,
            rejection_run=watch.rejection_run,
            nis_mean=watch.nis_mean(),
            position_variance_m2=None if state is None else ekf.position_variance_m2(state),
        )

    def history(self) -> ekf.FilterHistory:
        """Priors, posteriors and transitions of every epoch so far (copies)."""
        return self._history.snapshot()

    def set_turn_rate(self, rps: float) -> Rejection | None:
        """Hold the turn-rate input u (rad/s) from the current state time on (REPORT model)."""
        problem = self._screen.turn_rate(rps)
        if problem is not None:
            return self._reject(*problem)
        self._turn_rate_rps = float(rps)
        return None

    def add_range(  # noqa: PLR0911 (one return per outcome)
        self, measurement: RangeMeasurement
    ) -> Rejection | None:
        """Filter one range (with its own variance; slant with its round trip, or in-plane);
        return the rejection or None."""
        m = measurement
        problem = self._screen.range(m)
        if problem is not None:
            return self._reject(*problem)
        if self._state is not None:
            rejection = self._check_time(m.time_s)
            if rejection is not None:
                return rejection
        if self._state is None:
            self._try_start(m)
            return None
        prior = self._predict(m.time_s, _RANGE)
        if isinstance(prior, Rejection):
            return prior
        if self._check_against_fix(m, prior[0]):
            return None  # restarted from this cycle's ranges
        try:
            if m.round_trip is None:
                result = ekf.update_range(prior[0], m, self._gates.range_nis, self._layout)
            else:
                result = ekf.update_slant(prior[0], m, self._layout, self._gates.range_nis)
        except EstimationError as err:
            return self._reject_step(Rejection.NUMERICAL_FAILURE, str(err), _RANGE)
        return self._accept(*prior, result, _RANGE)

    def add_heading(
        self, time_s: float, heading_rad: float, turn_rate_rps: float | None = None
    ) -> Rejection | None:
        """Filter one compass heading (rad, from north, clockwise); return the rejection or None.

        ``turn_rate_rps`` (rad/s), when given, becomes the turn-rate input held from this
        reading on (REPORT model; ignored by TURN_RATE_STATE).
        """
        problem = self._screen.heading(time_s, heading_rad, turn_rate_rps)
        if problem is not None:
            return self._reject(*problem)
        rejection = None
        if self._state is not None:
            rejection = self._check_time(time_s)
        if self._state is None:
            if rejection is None:
                self._last_heading_rad = heading_rad
                self._start_heading_variance_rad2 = self._noise.heading_variance_rad2
        elif rejection is None:
            rejection = self._filter_heading(time_s, heading_rad)
        if turn_rate_rps is not None and rejection is not Rejection.OUT_OF_ORDER:
            self._turn_rate_rps = float(turn_rate_rps)
        return rejection

    def add_position(self, fix: PositionFix) -> Rejection | None:
        """Filter one position fix (a surface GPS fix; its own variance); return the rejection
        or None. Without a state, a fix starts the filter once a compass heading is known."""
        problem = self._screen.position(fix)
        if problem is not None:
            return self._reject(*problem)
        if self._state is not None:
            rejection = self._check_time(fix.time_s)
            if rejection is not None:
                return rejection
        if self._state is None:
            if self._last_heading_rad is not None:
                covariance = np.eye(2) * fix.variance_m2
                start = StartPoint(
                    fix.time_s, np.array([fix.north_m, fix.east_m]), covariance, "position_fix"
                )
                self._start_at(start, self._last_heading_rad)
            return None
        prior = self._predict(fix.time_s, _POSITION)
        if isinstance(prior, Rejection):
            return prior
        try:
            result = ekf.update_position(prior[0], fix, self._gates.position_nis)
        except EstimationError as err:
            return self._reject_step(Rejection.NUMERICAL_FAILURE, str(err), _POSITION)
        return self._accept(*prior, result, _POSITION)

    def add_surfacing(self, time_s: float, surfaced: bool) -> Rejection | None:
        """The glider's files say it reached the surface (``surfaced``) or left it at
        ``time_s`` (s). Either way its speed through the water changes (it stops, or starts
        flying from rest): Va's variance grows by its initial spread (``initial_state.std``),
        process noise at that epoch, so the smoother stays consistent. At the surface it does
        not fly: then Va = 0 is applied as a measurement (σ :data:`SURFACE_SPEED_STD_MPS`), so
        the track drifts with the current instead of flying on. No state: nothing added."""
        if self._state is None:
            return None
        rejection = self._check_time(time_s)
        if rejection is not None or self._state is None:
            return rejection
        prior = self._predict(time_s, _TIME)
        if isinstance(prior, Rejection):
            return prior
        state, phi = prior
        P = state.P.copy()
        P[ekf.SPEED, ekf.SPEED] += self._config.initial_state.std[ekf.SPEED] ** 2
        state = ekf.FilterState(time_s, state.x, P)
        if not surfaced:
            self._history.append(time_s, state, state, phi, "dived")
            self._state = state
            return None
        result = ekf.update_speed(state, 0.0, SURFACE_SPEED_STD_MPS**2)
        self._history.append(time_s, state, result.state, phi, "surfaced", update=result)
        self._state = result.state
        return None

    def add_epoch(self, time_s: float) -> Rejection | None:
        """Add an epoch without a measurement at ``time_s`` (s): the filter's prediction there,
        which the smoother then fills in (a query: e.g. the position at a held-out fix). No
        state, nothing added; an earlier time is OUT_OF_ORDER."""
        if self._state is None:
            return None
        if time_s < self._state.time_s:
            return self._reject(Rejection.OUT_OF_ORDER, f"epoch {time_s} s")
        prior = self._predict(time_s, _TIME)
        if isinstance(prior, Rejection):
            return prior
        self._history.append(time_s, prior[0], prior[0], prior[1], "epoch")
        self._state = prior[0]
        return None

    def add_start_course(self, course_rad: float, variance_rad2: float) -> bool:
        """Without a compass (ranges only): the heading (rad, variance rad²) to start from at
        the next static fix, if the filter is not running and no compass reading was seen
        since it stopped; whether it was taken."""
        if self._state is not None or not (
            math.isfinite(course_rad) and math.isfinite(variance_rad2) and variance_rad2 > 0.0
        ):
            return False
        if self._last_heading_rad is not None and self._start_heading_variance_rad2 == (
            self._noise.heading_variance_rad2
        ):
            return False  # a compass reading is better
        self._last_heading_rad = course_rad
        self._start_heading_variance_rad2 = variance_rad2
        return True

    # -- internals --

    def _filter_heading(self, time_s: float, heading_rad: float) -> Rejection | None:
        prior = self._predict(time_s, _HEADING)
        if isinstance(prior, Rejection):
            return prior
        spike = self._gates.heading_spike_rad
        innovation = ekf.wrap_angle(heading_rad - float(prior[0].x[ekf.HEADING]))
        if spike is not None and abs(innovation) > spike:
            unobserved_s = time_s - self._last_observation_s
            if unobserved_s > self._config.health.unobserved_after_s:
                # Nothing observed the vehicle meanwhile: it turned, the prediction is wrong.
                _LOG.info(
                    "heading at %s %.0f° from a prediction over %.0f s without ranges: "
                    "re-initialising",
                    time_text(time_s),
                    math.degrees(innovation),
                    unobserved_s,
                )
                self._drop_state(StartCause.OBSERVATION_GAP)
                self._last_heading_rad = heading_rad
                self._start_heading_variance_rad2 = self._noise.heading_variance_rad2
                return None
            return self._reject_step(
                Rejection.HEADING_SPIKE,
                f"heading at {time_text(time_s)}, innovation {innovation:.3f} rad",
                _HEADING,
            )
        result = ekf.update_heading(
            prior[0], heading_rad, self._noise.heading_variance_rad2, self._gates.heading_nis
        )
        return self._accept(*prior, result, _HEADING)

    def _reject(self, reason: Rejection, detail: str) -> Rejection:
        count = self._rejections.get(reason, 0) + 1
        self._rejections[reason] = count
        if count == 1:
            _LOG.warning("first %s rejection: %s", reason.value, detail)
        else:
            _LOG.debug("%s rejection #%d: %s", reason.value, count, detail)
        return reason

    def _reject_step(self, reason: Rejection, detail: str, stream: str) -> Rejection:
        """Reject a measurement the filter tried to use; extends its run of rejections."""
        self._reject(reason, detail)
        self._watch.rejected(stream)
        self._check_divergence()
        return reason

    def _check_time(self, time_s: float) -> Rejection | None:
        """OUT_OF_ORDER for old input; drops the state after a gap longer than max_gap_s, or
        more than max_range_gap_s after the last range or position fix."""
        assert self._state is not None
        dt = time_s - self._state.time_s
        if dt < 0.0:
            return self._reject_step(
                Rejection.OUT_OF_ORDER,
                f"{time_text(time_s)} is before the state's {time_text(self._state.time_s)}",
                _TIME,
            )
        health = self._config.health
        if health.max_gap_s is not None and dt > health.max_gap_s:
            _LOG.warning("gap of %.1f s > max_gap_s: re-initialising", dt)
            self._drop_state(StartCause.INPUT_GAP)
            return None
        gap = time_s - self._last_observation_s
        if health.max_range_gap_s is not None and gap > health.max_range_gap_s:
            _LOG.info("no range or position fix for %.0f s > max_range_gap_s: re-initialising", gap)
            self._drop_state(StartCause.OBSERVATION_GAP)
        return None

    def _predict(
        self, time_s: float, stream: str
    ) -> tuple[ekf.FilterState, np.ndarray] | Rejection:
        """Propagate to ``time_s``, or reject NUMERICAL_FAILURE if the prior is not finite."""
        state = self._state
        assert state is not None
        try:
            with np.errstate(all="ignore"):
                prior, phi = ekf.predict(
                    state, time_s, self._noise, self._turn_rate_rps, self._layout
                )
        except EstimationError as err:
            return self._reject_step(Rejection.NUMERICAL_FAILURE, str(err), stream)
        if not (ekf.is_finite(prior) and ekf.all_finite(phi)):
            return self._reject_step(
                Rejection.NUMERICAL_FAILURE,
                f"prediction to {time_text(time_s)} is not finite",
                stream,
            )
        return prior, phi

    def _accept(
        self, prior: ekf.FilterState, phi: np.ndarray, result: ekf.UpdateResult, stream: str
    ) -> Rejection | None:
        if not result.accepted:
            return self._reject_step(
                Rejection.INNOVATION_GATE,
                f"{stream} at {time_text(prior.time_s)}, innovation {result.innovation:.4g}, "
                f"NIS {result.nis:.4g}",
                stream,
            )
        if not (ekf.is_finite(result.state) and math.isfinite(result.nis)):
            return self._reject_step(
                Rejection.NUMERICAL_FAILURE, f"{stream} update at {time_text(prior.time_s)}", stream
            )
        self._history.append(prior.time_s, prior, result.state, phi, stream, update=result)
        self._state = result.state
        self._watch.accepted(stream, result.nis)
        if stream in (_RANGE, _POSITION):
            self._last_observation_s = result.state.time_s
        self._check_divergence()
        return None

    def _check_divergence(self) -> DivergenceCause | None:
        """Drop the state if an indicator is at its limit; the cause, or None."""
        if self._state is None:
            return None
        divergence = self._watch.divergence(self._state)
        if divergence is None:
            return None
        cause, fraction = divergence
        _LOG.warning(
            "divergence #%d at %s (%s at %.3g × its limit): re-initialising",
            self._watch.divergences,
            time_text(self._state.time_s),
            cause.value,
            fraction,
        )
        self._drop_state(StartCause.DIVERGENCE, cause)
        return cause

    def _drop_state(self, cause: StartCause, divergence: DivergenceCause | None = None) -> None:
        self._state = None
        self._watch.dropped(diverged=divergence is not None)
        self._starter.clear()
        self._checks.clear()
        self._last_heading_rad = None
        self._next_cause = (cause, divergence)

    def _start(self, state: ekf.FilterState, method: str) -> None:
        self._state = state
        self._last_observation_s = state.time_s
        self._watch.started()
        self._history.append(state.time_s, state, state, np.eye(self._dim), "init")
        cause, divergence = self._next_cause
        self._starts.append(FilterStart(state.time_s, cause, divergence, method))

    def _try_start(self, m: RangeMeasurement) -> None:
        """Collect ranges for a start and start the filter when one is available."""
        if self._last_heading_rad is None:
            self._starter.collect(m)
            return
        start = self._starter.add(m, self._last_heading_rad)
        if start is not None:
            self._start_at(start, self._last_heading_rad)

    def _start_at(self, start: StartPoint, heading: float) -> None:
        config = self._config
        common: dict[str, Any] = {
            "initial": config.initial_state,
            "heading_variance_rad2": self._start_heading_variance_rad2,
            "layout": self._layout,
            "depth_m": 0.0 if self._depth_m is None else self._depth_m,
            "bias_std_m": self._noise.range_bias_std_m,
        }
        try:
            with np.errstate(all="ignore"):
                if len(start.mean) == 4:
                    state = ekf.start_from_motion(
                        start.time_s, start.mean, start.covariance, heading, **common
                    )
                else:
                    state = ekf.start_state(
                        start.time_s, tuple(start.mean), start.covariance, heading, **common
                    )
        except np.linalg.LinAlgError:
            state = None
        if state is None or not ekf.is_finite(state):
            self._reject(
                Rejection.NUMERICAL_FAILURE, f"{start.method} at {time_text(start.time_s)}"
            )
            return
        self._start(state, start.method)

    def _check_against_fix(  # noqa: PLR0911 (one return per outcome)
        self, m: RangeMeasurement, prior: ekf.FilterState
    ) -> bool:
        """Count cycles whose fix (referred to the prior's time with its ground velocity)
        disagrees with the prior; after health.max_fix_disagreements in a row, restart from
        that cycle's ranges. True when it restarted (the range is then consumed)."""
        health = self._config.health
        limit = health.max_fix_disagreements
        if limit is None or m.time_s < self._next_fix_check_s:
            return False
        velocity = ekf.ground_velocity(prior.x)
        depth = self._depth_m
        if self._layout.depth_index is not None:
            depth = float(prior.x[self._layout.depth_index])
        cycle_ranges = [*self._checks.ranges, m]
        cycle = self._checks.add(m, velocity_ne=velocity, time_s=prior.time_s, depth_m=depth)
        if cycle is None:
            return False
        fix = cycle.fix
        self._next_fix_check_s = prior.time_s + health.fix_check_interval_s
        if not self._gates.fix_consistent(cycle.residual2, cycle.beacons):
            return False  # the cycle's ranges disagree with each other (an outlier): no verdict
        lag_s = sum(prior.time_s - r.time_s for r in cycle_ranges) / len(cycle_ranges)
        allowance_m2 = health.fix_slack_m**2 + _ground_velocity_variance(prior) * lag_s**2
        (p_nn, p_ne), (_, p_ee) = prior.P[:2, :2].tolist()
        (f_nn, f_ne), (_, f_ee) = np.asarray(fix.covariance).tolist()
        nn, ne, ee = p_nn + f_nn + allowance_m2, p_ne + f_ne, p_ee + f_ee + allowance_m2
        det = nn * ee - ne * ne
        if det == 0.0:
            return False
        d_north, d_east = float(prior.x[0]) - fix.north_m, float(prior.x[1]) - fix.east_m
        distance2 = (ee * d_north**2 - 2.0 * ne * d_north * d_east + nn * d_east**2) / det
        if not (math.isfinite(distance2) and distance2 > self._gates.fix_distance2):
            self._watch.fix_agrees()
            return False
        if self._watch.fix_disagrees() < limit:
            return False
        heading = float(prior.x[ekf.HEADING])
        self._check_divergence()  # counts it and drops the state
        if self._state is not None:
            return False
        self._last_heading_rad = heading
        for r in cycle_ranges[:-1]:
            self._starter.collect(r)
        self._try_start(m)
        return True


def _ground_velocity_rows(
    heading_rad: float, speed_mps: float
) -> tuple[tuple[tuple[int, float], ...], ...]:
    """The Jacobian of the ground velocity Va (cos ψ, sin ψ) + (Vx, Vy) by the state at ψ, Va
    (rad, m/s): its north and east rows as (state index, coefficient) pairs (the rest is 0)."""
    cos_psi, sin_psi = math.cos(heading_rad), math.sin(heading_rad)
    return (
        ((ekf.HEADING, -speed_mps * sin_psi), (ekf.SPEED, cos_psi), (ekf.CURRENT_NORTH, 1.0)),
        ((ekf.HEADING, speed_mps * cos_psi), (ekf.SPEED, sin_psi), (ekf.CURRENT_EAST, 1.0)),
    )


def _ground_velocity_variance(state: ekf.FilterState) -> float:
    """Mean variance per axis (half the trace of the 2x2 covariance) of the ground velocity
    Va (cos ψ, sin ψ) + (Vx, Vy) of a state, m²/s²."""
    P = state.P.tolist()
    rows = _ground_velocity_rows(float(state.x[ekf.HEADING]), float(state.x[ekf.SPEED]))
    variances = (sum(a * b * P[i][j] for i, a in row for j, b in row) for row in rows)
    return sum(variances) / 2.0
