"""Supervision of the track filter: what to feed it, when to start it and when to start again.

Room: the streaming estimator around the pure filter of :mod:`lbl_estimator.ekf`. A
:class:`TrackSupervisor` takes time-ordered ranges and compass readings and

- *screens* them (:class:`InputScreen`): NON_FINITE (a NaN or inf input), OUT_OF_RANGE (a
  negative range, an absurd turn rate), DUPLICATE (the same range of a beacon or the same compass
  reading again), OUT_OF_ORDER (older than the state);
- *gates* the filter's updates (:class:`Gates`): INNOVATION_GATE, HEADING_SPIKE;
- *starts* the filter from a static fix (:class:`CycleFixes`: one range of each of >= 3 beacons
  within one ``cycle_s``, once a compass heading has been seen), and cross-checks it against the
  static fix of each later cycle (``health.max_fix_disagreements``);
- *restarts* it (:class:`HealthWatch`): after an input gap (``health.max_gap_s``), when ranges
  resume after ``health.max_range_gap_s``, and on divergence (position variance, a run of
  rejections, the windowed mean NIS, static fixes disagreeing cycle after cycle).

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
from typing import NamedTuple

import numpy as np

from lbl_estimator import ekf, static_fix
from lbl_estimator.config import EstimatorConfig
from lbl_estimator.errors import ConfigError, EstimationError
from lbl_estimator.types import RangeMeasurement, Rejection

__all__ = [
    "CycleFix",
    "CycleFixes",
    "DivergenceCause",
    "FilterHealth",
    "FilterStatus",
    "Gates",
    "HealthWatch",
    "InputScreen",
    "TrackSupervisor",
]

_LOG = logging.getLogger(__name__)

#: A static fix starts its Gauss-Newton iterations from the previous cycle's fix when that is at
#: most this many cycles old (a few steps instead of many; the same fix within the iterations'
#: tolerance).
_WARM_START_CYCLES = 5
#: Beacons needed for a planar static fix.
_FIX_BEACONS = 3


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


# Runs of consecutive rejections are counted per stream; OUT_OF_ORDER counts in its own run.
# The range and heading streams are named as the history's epochs ("range", "heading").
_RANGE, _HEADING, _TIME = "range", "heading", "time"


@functools.cache
def _chi2_quantile(probability: float, dof: int) -> float:
    """Chi-square quantile (cached: scipy's costs ~0.1 ms a call)."""
    from scipy.stats import chi2  # noqa: PLC0415 (start-up: scipy.stats takes ~1.5 s to import)

    return float(chi2.ppf(probability, dof))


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
    """

    range_nis: float
    heading_nis: float
    heading_spike_rad: float | None
    max_turn_rate_rps: float
    fix_probability: float
    fix_distance2: float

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
            fix_distance2=-2.0 * math.log1p(-fix_probability),
        )

    def fix_consistent(self, residual2: float, beacons: int) -> bool:
        """Whether a static fix's normalised squared residuals pass the chi-square gate of
        n − 2 degrees of freedom (three beacons give one; fewer cannot be checked)."""
        dof = beacons - 2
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
            return Rejection.NON_FINITE, f"heading {heading_rad} at {time_s}"
        if turn_rate_rps is not None and abs(turn_rate_rps) > self._max_turn_rate_rps:
            return Rejection.OUT_OF_RANGE, f"turn rate {turn_rate_rps} rad/s"
        if self._last_compass == (time_s, heading_rad):
            return Rejection.DUPLICATE, f"heading {heading_rad} at {time_s}"
        self._last_compass = (time_s, heading_rad)
        return None


class CycleFix(NamedTuple):
    """A static fix of one ranging cycle, the sum of its squared normalised range residuals
    (dimensionless) and the number of beacons (ranges) it used."""

    fix: static_fix.StaticFix
    residual2: float
    beacons: int


class CycleFixes:
    """Collects the ranges of one ranging cycle (the latest range of each beacon within
    ``cycle_s``) and makes a least-squares static fix once >= 3 beacons are in."""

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

    def add(self, m: RangeMeasurement) -> CycleFix | None:
        """Collect ``m``; the static fix once the cycle holds ranges of >= 3 beacons, else None
        (also when the fix fails: singular geometry, no convergence)."""
        candidates = self._candidates
        candidates[m.beacon_id] = m
        for beacon_id in [b for b, c in candidates.items() if c.time_s < m.time_s - self._cycle_s]:
            del candidates[beacon_id]
        if len(candidates) < _FIX_BEACONS:
            return None
        ranges = list(candidates.values())
        variances = [r.variance_m2 for r in ranges]
        recent = m.time_s - self._last_fix_s < _WARM_START_CYCLES * self._cycle_s
        try:
            with np.errstate(all="ignore"):
                fix = static_fix.least_squares_fix(
                    np.array([(r.beacon_north_m, r.beacon_east_m) for r in ranges]),
                    np.array([r.range_m for r in ranges]),
                    np.array(variances),
                    # fixes never start from the filter's state
                    initial_ne=self._last_fix_ne if recent else None,
                    time_s=float(np.mean([r.time_s for r in ranges])),
                )
        except EstimationError as err:
            _LOG.warning("static fix failed at %.3f s: %s", m.time_s, err)
            return None
        candidates.clear()  # the next fix uses the next cycle's ranges
        self._last_fix_ne, self._last_fix_s = (fix.north_m, fix.east_m), m.time_s
        residual2 = float(np.sum(np.asarray(fix.residuals_m) ** 2 / np.asarray(variances)))
        return CycleFix(fix, residual2, len(ranges))


class HealthWatch:
    """The restart policy's indicators: runs of consecutive rejections per stream, the window
    of accepted ranges' NIS, consecutive static fixes disagreeing with the filter; and the
    counts of starts and divergences. :meth:`indicators` gives each as a fraction of its limit
    (``config.health``); at 1 the filter has diverged."""

    def __init__(self, config: EstimatorConfig) -> None:
        health = config.health
        self._max_position_variance_m2 = health.max_position_variance_m2
        self._max_rejections = health.max_consecutive_rejections
        self._nis_mean_limit = health.nis_mean_limit
        self._max_fix_disagreements = health.max_fix_disagreements
        self._nis_window = health.nis_window
        self._degraded_fraction = health.degraded_fraction
        self._runs = {_RANGE: 0, _HEADING: 0, _TIME: 0}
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

    def indicators(self, state: ekf.FilterState) -> dict[DivergenceCause, float]:
        """Each divergence indicator as a fraction of its limit (>= 1: diverged)."""
        nis_mean = self.nis_mean()
        limit = self._max_fix_disagreements
        return {
            DivergenceCause.POSITION_VARIANCE: ekf.position_variance_m2(state)
            / self._max_position_variance_m2,
            DivergenceCause.REJECTION_RUN: self.rejection_run / self._max_rejections,
            DivergenceCause.NIS: 0.0 if nis_mean is None else nis_mean / self._nis_mean_limit,
            DivergenceCause.FIX_DISAGREEMENT: 0.0
            if limit is None
            else self.fix_disagreements / limit,
        }

    def divergence(self, state: ekf.FilterState) -> tuple[DivergenceCause, float] | None:
        """The indicator at or past its limit (the largest; the first of equals) with its
        fraction, or None."""
        indicators = self.indicators(state)
        cause = max(indicators, key=indicators.__getitem__)
        if indicators[cause] < 1.0:
            return None
        self.divergences += 1
        self.last_divergence = cause
        return cause, indicators[cause]

    def health(self, state: ekf.FilterState | None) -> FilterHealth:
        """The condition to report (see :class:`FilterHealth`)."""
        if state is None:
            return FilterHealth.DIVERGED if self.diverged else FilterHealth.UNINITIALISED
        if max(self.indicators(state).values()) >= self._degraded_fraction:
            return FilterHealth.DEGRADED
        if self.starts > 1 and self.ranges_since_start < self._nis_window:
            return FilterHealth.REINITIALISED
        return FilterHealth.OK


class TrackSupervisor:
    """Streaming hybrid EKF over time-ordered ranges and compass headings (module docstring).

    Without ``initial`` the filter starts from the first static fix once a compass heading has
    been seen; ranges before that only feed the fix. With ``initial`` (a saved state of the
    configured motion model) it continues from there.

    Raises:
        ConfigError: ``initial`` of the wrong dimension or not finite.
    """

    def __init__(self, config: EstimatorConfig, initial: ekf.FilterState | None = None) -> None:
        self._config = config
        self._model = config.motion_model
        self._dim = ekf.state_dimension(config.motion_model)
        self._noise = config.noise
        self._gates = Gates.from_config(config)
        self._screen = InputScreen(self._gates.max_turn_rate_rps)
        self._fixes = CycleFixes(config.cycle_s)
        self._watch = HealthWatch(config)
        self._state: ekf.FilterState | None = None
        self._turn_rate_rps = 0.0
        self._last_heading_rad: float | None = None
        self._start_heading_variance_rad2 = config.noise.heading_variance_rad2
        self._last_range_time_s = -math.inf
        self._next_fix_check_s = -math.inf
        self._rejections: dict[Rejection, int] = {}
        self._history = ekf.HistoryBuffer(self._dim)
        if initial is not None:
            x, P = np.asarray(initial.x, dtype=float), np.asarray(initial.P, dtype=float)
            if x.shape != (self._dim,) or P.shape != (self._dim, self._dim):
                raise ConfigError(
                    "initial", f"state must have {self._dim} components for {self._model.name}"
                )
            if not (
                math.isfinite(initial.time_s) and np.isfinite(x).all() and np.isfinite(P).all()
            ):
                raise ConfigError("initial", "time, mean and covariance must be finite")
            self._start(ekf.FilterState(float(initial.time_s), x.copy(), P.copy()))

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

    def add_range(self, measurement: RangeMeasurement) -> Rejection | None:
        """Filter one in-plane range (with its own variance); return the rejection or None."""
        m = measurement
        problem = self._screen.range(m)
        if problem is not None:
            return self._reject(*problem)
        if self._state is None:
            self._try_start(m)
            return None
        rejection = self._check_time(m.time_s)
        if rejection is None:
            self._check_range_gap(m.time_s)
        if rejection is not None or self._state is None:
            if self._state is None:
                self._try_start(m)
            return rejection
        prior = self._predict(m.time_s, _RANGE)
        if isinstance(prior, Rejection):
            return prior
        try:
            result = ekf.update_range(prior[0], m, self._gates.range_nis)
        except EstimationError as err:
            return self._reject_step(Rejection.NUMERICAL_FAILURE, str(err), _RANGE)
        outcome = self._accept(*prior, result, _RANGE)
        self._check_against_fix(m)
        return outcome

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
            return self._reject_step(
                Rejection.HEADING_SPIKE,
                f"heading at {time_s} s, innovation {innovation:.3f} rad",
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
        """OUT_OF_ORDER for old input; drops the state after a gap longer than max_gap_s."""
        assert self._state is not None
        dt = time_s - self._state.time_s
        if dt < 0.0:
            return self._reject_step(
                Rejection.OUT_OF_ORDER,
                f"time {time_s} s before state {self._state.time_s} s",
                _TIME,
            )
        max_gap = self._config.health.max_gap_s
        if max_gap is not None and dt > max_gap:
            _LOG.warning("gap of %.1f s > max_gap_s: re-initialising", dt)
            self._drop_state(diverged=False)
        return None

    def _check_range_gap(self, time_s: float) -> None:
        """Drop the state when ranges resume after more than max_range_gap_s without one."""
        max_gap = self._config.health.max_range_gap_s
        gap = time_s - self._last_range_time_s
        if max_gap is not None and gap > max_gap:
            _LOG.info("no range for %.0f s > max_range_gap_s: re-initialising", gap)
            self._drop_state(diverged=False)

    def _predict(
        self, time_s: float, stream: str
    ) -> tuple[ekf.FilterState, np.ndarray] | Rejection:
        """Propagate to ``time_s``, or reject NUMERICAL_FAILURE if the prior is not finite."""
        state = self._state
        assert state is not None
        try:
            with np.errstate(all="ignore"):
                prior, phi = ekf.predict(state, time_s, self._noise, self._turn_rate_rps)
        except EstimationError as err:
            return self._reject_step(Rejection.NUMERICAL_FAILURE, str(err), stream)
        if not (ekf.is_finite(prior) and np.isfinite(phi).all()):
            return self._reject_step(
                Rejection.NUMERICAL_FAILURE, f"prediction to {time_s} s is not finite", stream
            )
        return prior, phi

    def _accept(
        self, prior: ekf.FilterState, phi: np.ndarray, result: ekf.UpdateResult, stream: str
    ) -> Rejection | None:
        if not result.accepted:
            return self._reject_step(
                Rejection.INNOVATION_GATE,
                f"{stream} at {prior.time_s} s, innovation {result.innovation:.4g}, "
                f"NIS {result.nis:.4g}",
                stream,
            )
        if not (ekf.is_finite(result.state) and math.isfinite(result.nis)):
            return self._reject_step(
                Rejection.NUMERICAL_FAILURE, f"{stream} update at {prior.time_s} s", stream
            )
        self._history.append(prior.time_s, prior, result.state, phi, stream)
        self._state = result.state
        self._watch.accepted(stream, result.nis)
        if stream == _RANGE:
            self._last_range_time_s = result.state.time_s
        self._check_divergence()
        return None

    def _check_divergence(self) -> None:
        if self._state is None:
            return
        divergence = self._watch.divergence(self._state)
        if divergence is None:
            return
        cause, fraction = divergence
        _LOG.warning(
            "divergence #%d at %.3f s (%s at %.3g × its limit): re-initialising from the next "
            "static fix",
            self._watch.divergences,
            self._state.time_s,
            cause.value,
            fraction,
        )
        self._drop_state(diverged=True)

    def _drop_state(self, *, diverged: bool) -> None:
        self._state = None
        self._watch.dropped(diverged=diverged)
        self._fixes.clear()
        self._last_heading_rad = None

    def _start(self, state: ekf.FilterState) -> None:
        self._state = state
        self._last_range_time_s = state.time_s
        self._watch.started()
        self._history.append(state.time_s, state, state, np.eye(self._dim), "init")

    def _try_start(self, m: RangeMeasurement) -> None:
        """Collect ranges for a static fix and start the filter when one is available."""
        if self._last_heading_rad is None:
            self._fixes.collect(m)
            return
        cycle = self._fixes.add(m)
        if cycle is not None:
            self._start_from_fix(cycle.fix, m.time_s, self._last_heading_rad)

    def _start_from_fix(self, fix: static_fix.StaticFix, time_s: float, heading: float) -> None:
        state = ekf.start_state(
            time_s,
            (fix.north_m, fix.east_m),
            fix.covariance,
            heading,
            model=self._model,
            initial=self._config.initial_state,
            heading_variance_rad2=self._start_heading_variance_rad2,
        )
        if not ekf.is_finite(state):
            self._reject(Rejection.NUMERICAL_FAILURE, f"static fix at {time_s} s")
            return
        self._start(state)

    def _check_against_fix(self, m: RangeMeasurement) -> None:
        """Count cycles whose static fix disagrees with the filter; restart from the fix."""
        health = self._config.health
        limit = health.max_fix_disagreements
        if limit is None or self._state is None or m.time_s < self._next_fix_check_s:
            return
        cycle = self._fixes.add(m)
        if cycle is None:
            return
        fix = cycle.fix
        self._next_fix_check_s = fix.time_s + health.fix_check_interval_s
        if not self._gates.fix_consistent(cycle.residual2, cycle.beacons):
            return  # the cycle's ranges disagree with each other (an outlier): no verdict
        state = self._state
        lag_s = abs(state.time_s - fix.time_s)
        allowance_m = health.fix_slack_m + health.fix_speed_mps * lag_s
        combined = state.P[:2, :2] + np.asarray(fix.covariance) + np.eye(2) * allowance_m**2
        offset = state.x[:2] - np.array([fix.north_m, fix.east_m])
        try:
            distance2 = float(offset @ np.linalg.solve(combined, offset))
        except np.linalg.LinAlgError:
            return
        if not (math.isfinite(distance2) and distance2 > self._gates.fix_distance2):
            self._watch.fix_agrees()
            return
        if self._watch.fix_disagrees() >= limit:
            heading = float(state.x[ekf.HEADING])
            self._check_divergence()  # counts it and drops the state
            if self._state is None:
                self._start_from_fix(fix, state.time_s, heading)
