"""Room: report. ``lbl report BAG [BAG ...] --out DIR``: the day at a glance, as one
self-contained HTML page.

Reads the bags (:mod:`lbl_nodes.bagfiles.read`: several bags of one day, e.g. one per field
laptop, read as one; with ``--glider PATH...`` the attitude from the glider's own dive files,
:mod:`lbl_nodes.bagfiles.glider_files`), runs the offline estimator on it
(:func:`lbl_estimator.pipeline.estimate`, as ``lbl smooth`` does) and writes ``DIR/report.html``
with every figure embedded as a base64 PNG (one file that opens anywhere, no network), after
the report's figures (Techy, Morgansen, Woolsey 2010):

1. round-trip times per node, raw and after the screens (lockout, window, difference
   filter) (Fig. 2);
2. valid responses and no responses per node, all depths and glider deeper than 20 m (Fig. 10);
3. glider depth over time (Fig. 11b);
4. planar track: static LS fixes, EKF, the smoother, dead reckoning, the nodes, the live
   estimator's ``/lbl/pose`` and the truth when recorded (Fig. 12a-c);
5. tr(P) of the EKF and the smoother (Fig. 12d);
6. flow-relative speed and current estimates (Fig. 12e);
7. with the glider's files: its flight parameters along the smoothed track, speed through the
   water and glide-path angle against the Seaglider flight model, turn rate against roll
   (Fig. 12f; per dive in the table);
8. planar error against the truth, simulated days only (Fig. 8b);

then a table of the figures: pings, valid, rejected by reason, ranges used, fixes, RMSE of the
EKF and the smoother (truth only), duration, messages per topic. Times are UTC clock times.

It tells the truth at a glance: an estimate is *observed* when a valid response lies within
:data:`OBSERVED_WITHIN_S` of it; elsewhere (at the surface, between dives) the filter coasts on
its model, and the page says so: the smoother's error is given where ranges exist, with the
glider deeper than 20 m, and apart where there are none (never one figure over both); the
coasting parts of the track are drawn grey and dotted, the unobserved spans shaded in the
error and covariance figures. On a day without truth the headline gives the surfacing check
(when the estimate has one) and the smoother's covariance where ranges exist.
The smoother is the EKF + RTS, or with ``smoother.method: batch`` the batch MAP smoother: the
figures and the table name it, and a table row gives its solve (evaluations, convergence,
ranges down-weighted; on a glider's day the GPS fixes and surfacings it took) or why it failed
(the RTS track is shown then).
If the estimator cannot start (no static fix), the page still shows figures 1-3 and says why.
The estimator configuration is ``--config`` when given, else the one recorded in the bags
(:mod:`lbl_nodes.bagfiles.configs`), else the defaults.

A Foxglove layout is not part of this module (the bags open in Foxglove as they are).
"""

from __future__ import annotations

import argparse
import base64
import html
import io
import os
import sys
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from lbl_estimator.config import EstimatorConfig
from lbl_estimator.constants import CYCLE_S, SURFACE_LOSS_DEPTH_M
from lbl_estimator.errors import (
    EstimationError,
    LblError,
    OutputPathError,
    one_line,
    warnings_summarised,
)
from lbl_estimator.flight_parameters import (
    DiveFlight,
    FlightParameters,
    by_dive,
    turn_rate_by_roll,
)
from lbl_estimator.outputs import check_apart_from_inputs
from lbl_estimator.pipeline import EstimateResult, position_error_m, smoothed_by_batch
from lbl_estimator.plots import position_errors_m, require_matplotlib
from lbl_estimator.preprocess import AttitudeTrack, RangePreprocessor
from lbl_estimator.types import Ping, Rejection, StateIndex
from lbl_nodes.bagfiles.configs import estimator_config
from lbl_nodes.bagfiles.glider_files import (
    HINT,
    GliderFiles,
    add_post_dive_arguments,
    estimate_day,
    track_flight,
)
from lbl_nodes.bagfiles.read import BagPaths, RecordedDay, read_day

__all__ = [
    "OBSERVED_WITHIN_S",
    "REPORT_FILE",
    "Report",
    "SmootherErrors",
    "build_report",
    "main",
    "observed",
    "render_html",
    "smoother_errors",
    "write_report",
]

#: Name of the page written into DIR.
REPORT_FILE = "report.html"
#: Glider depth above which acoustic replies are poor (report Sec. 2.1), m.
SHALLOW_DEPTH_M = SURFACE_LOSS_DEPTH_M
#: An estimate is observed when a valid response is at most this far from it in time, s (three
#: ranging cycles); elsewhere (at the surface, between dives) the filter coasts on its model.
OBSERVED_WITHIN_S = 3.0 * CYCLE_S

_PROG = "lbl report"
_EKF = {"color": "tab:blue", "linestyle": "-", "label": "EKF"}
_SMOOTHED = {"color": "tab:red", "linestyle": "-."}
_TRUTH = {"color": "black", "linestyle": "--", "label": "truth"}
_LIVE = {"color": "tab:purple", "linestyle": ":", "label": "live estimator (bag)"}
_FIXES = {"color": "tab:green", "marker": "d", "linestyle": "none", "markersize": 3, "label": "LS"}


def _smoother_name(result: EstimateResult) -> str:
    """The smoother whose track the page shows: "batch" (``smoother.method`` batch) or
    "EKF + RTS" (also when a batch solve failed and the RTS track was kept)."""
    return "batch" if smoothed_by_batch(result.summary) else "EKF + RTS"


def _smoothed_style(result: EstimateResult) -> dict[str, str]:
    return {**_SMOOTHED, "label": _smoother_name(result)}


@dataclass(frozen=True)
class Report:
    """A day's report: title, one-line verdict, figures (caption, PNG bytes), table rows."""

    title: str
    headline: str
    figures: tuple[tuple[str, bytes], ...]
    table: tuple[tuple[str, str], ...]


def _utc(time_s: float) -> datetime:
    return datetime.fromtimestamp(time_s, UTC)


def _dates(time_s: Any) -> np.ndarray:
    """Epoch seconds to matplotlib date numbers (days since 1970-01-01 UTC)."""
    from matplotlib.dates import date2num  # noqa: PLC0415 (optional extra)

    return np.asarray(time_s, dtype=float) / 86400.0 + date2num(datetime(1970, 1, 1, tzinfo=UTC))


def _figure(rows: int = 1, columns: int = 1, height: float = 4.0, **kwargs: Any) -> Any:
    figure_class, canvas_class = require_matplotlib()
    figure = figure_class(figsize=(9.0, height), layout="constrained")
    canvas_class(figure)
    axes = figure.subplots(rows, columns, squeeze=False, **kwargs)
    return figure, axes


def _clock_axis(axes: Any) -> None:
    from matplotlib.dates import AutoDateLocator, DateFormatter  # noqa: PLC0415 (optional extra)

    axes.xaxis.set_major_locator(AutoDateLocator(minticks=4, maxticks=9))
    axes.xaxis.set_major_formatter(DateFormatter("%H:%M", tz=UTC))
    axes.set_xlabel("time (UTC)")


def _png(figure: Any) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=100)
    return buffer.getvalue()


def _node_colors(nodes: Iterable[int]) -> dict[int, str]:
    palette = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")
    return {node: palette[k % len(palette)] for k, node in enumerate(sorted(nodes))}


def _ping_outcomes(
    pings: Sequence[Ping], day: RecordedDay, config: EstimatorConfig
) -> list[bool] | None:
    """Per estimator ping: did the preprocessing screens accept it (None: no attitude)."""
    if not day.attitude:
        return None
    preprocessor = RangePreprocessor(config)
    track = AttitudeTrack(day.attitude, config.attitude_max_gap_s)
    return [
        not isinstance(preprocessor.process_with_track(ping, track), Rejection) for ping in pings
    ]


def _rtt_figure(day: RecordedDay, config: EstimatorConfig) -> bytes:
    pings = day.estimator_pings()
    accepted = _ping_outcomes(pings, day, config)
    figure, axes = _figure(1, 2, height=4.0, sharey=True)
    colors = _node_colors({p.beacon_id for p in pings})
    for node, color in colors.items():
        answered = [(k, p) for k, p in enumerate(pings) if p.beacon_id == node and p.rtt_s]
        raw_t = [p.time_s for _, p in answered]
        axes[0, 0].plot(_dates(raw_t), [p.rtt_s for _, p in answered], ".", ms=2, color=color,
                        label=f"node {node}")  # fmt: skip
        if accepted is not None:
            kept = [p for k, p in answered if accepted[k]]
            axes[0, 1].plot(_dates([p.time_s for p in kept]), [p.rtt_s for p in kept], ".",
                            ms=2, color=color, label=f"node {node}")  # fmt: skip
    axes[0, 0].set(title="Raw round-trip times", ylabel="RTT (s)")
    axes[0, 1].set(title="After lockout, window and difference filter")
    for ax in axes[0]:
        _clock_axis(ax)
        ax.grid(True, alpha=0.3)
    if colors:
        axes[0, 0].legend(loc="best", markerscale=4)
    return _png(figure)


def _depth_at_pings(day: RecordedDay) -> np.ndarray | None:
    if not day.attitude:
        return None
    times = np.array([a.time_s for a in day.attitude])
    depths = np.array([a.depth_m for a in day.attitude])
    return np.interp([p.ping.time_s for p in day.pings], times, depths)


def observed(day: RecordedDay, time_s: np.ndarray) -> np.ndarray:
    """Which of ``time_s`` are observed: a valid response within OBSERVED_WITHIN_S."""
    answered = sorted(p.ping.time_s for p in day.pings if p.valid)
    padded = np.array([-np.inf, *answered, np.inf])
    time_s = np.asarray(time_s, dtype=float)
    k = np.searchsorted(padded, time_s)
    nearest = np.minimum(time_s - padded[k - 1], padded[k] - time_s)
    return nearest <= OBSERVED_WITHIN_S


def _unobserved_spans(day: RecordedDay, time_s: np.ndarray) -> list[tuple[float, float]]:
    """(start, end) s of the runs of ``time_s`` that are not observed."""
    seen = observed(day, time_s)
    spans, start = [], None
    for t, known in zip(time_s, seen, strict=True):
        if not known and start is None:
            start = float(t)
        elif known and start is not None:
            spans.append((start, float(t)))
            start = None
    if start is not None:
        spans.append((start, float(time_s[-1])))
    return spans


def _shade_unobserved(ax: Any, day: RecordedDay, time_s: np.ndarray) -> None:
    for k, (start, end) in enumerate(_unobserved_spans(day, time_s)):
        label = "no ranges: the estimate coasts" if k == 0 else None
        ax.axvspan(*_dates([start, end]), color="tab:gray", alpha=0.2, label=label)


def _response_figure(day: RecordedDay) -> bytes:
    depth = _depth_at_pings(day)
    figure, axes = _figure(1, 2, height=3.6, sharey=True)
    nodes = sorted({p.ping.beacon_id for p in day.pings})
    panels = [("All depths", np.ones(len(day.pings), dtype=bool))]
    if depth is not None:
        panels.append((f"Glider deeper than {SHALLOW_DEPTH_M:.0f} m", depth > SHALLOW_DEPTH_M))
    kinds = (
        ("valid response", "tab:green", lambda p: p.valid),
        ("no response", "tab:gray", lambda p: p.rejection_reason == Rejection.NO_RESPONSE.value),
        ("rejected by node", "tab:orange", lambda p: not p.valid and p.rejection_reason
         != Rejection.NO_RESPONSE.value),
    )  # fmt: skip
    shown = [kind for kind in kinds if any(kind[2](p) for p in day.pings)]
    x = np.arange(len(nodes))
    width = 0.8 / max(len(shown), 1)
    for ax, (title, chosen) in zip(axes[0], panels, strict=False):
        selected = [p for p, keep in zip(day.pings, chosen, strict=True) if keep]
        for k, (label, color, test) in enumerate(shown):
            counts = Counter(p.ping.beacon_id for p in selected if test(p))
            offset = (k - (len(shown) - 1) / 2) * width
            ax.bar(x + offset, [counts[n] for n in nodes], width, color=color, label=label)
        ax.set(title=title, xticks=x, xticklabels=[f"node {n}" for n in nodes])
        ax.grid(True, axis="y", alpha=0.3)
    if depth is None:
        axes[0, 1].text(0.5, 0.5, "no depth record", ha="center", transform=axes[0, 1].transAxes)
    axes[0, 0].set_ylabel("pings")
    figure.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside lower center", ncols=3)
    return _png(figure)


def _depth_figure(day: RecordedDay) -> bytes:
    figure, axes = _figure(height=3.2)
    ax = axes[0, 0]
    times = _dates([a.time_s for a in day.attitude])
    ax.plot(times, [a.depth_m for a in day.attitude], color="tab:blue", label="glider depth")
    ax.axhspan(0.0, SHALLOW_DEPTH_M, color="tab:gray", alpha=0.15,
               label=f"< {SHALLOW_DEPTH_M:.0f} m: poor acoustic returns")  # fmt: skip
    answered = [p.ping.time_s for p in day.pings if p.valid]
    ax.plot(_dates(answered), np.zeros(len(answered)), "|", color="tab:green", ms=8,
            label="valid responses")  # fmt: skip
    ax.invert_yaxis()
    ax.set(ylabel="depth (m)", title="Depth over time")
    _clock_axis(ax)
    ax.grid(True, alpha=0.3)
    figure.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncols=3)
    return _png(figure)


def _track_figure(day: RecordedDay, result: EstimateResult) -> bytes:
    """Left: the whole array with the nodes; right: the glider's track, zoomed (Fig. 12a, b)."""
    figure, axes = _figure(1, 2, height=5.0)
    overview, zoom = axes[0]
    n, e = StateIndex.NORTH, StateIndex.EAST
    fixes = result.fixes
    seen = observed(day, result.smoothed.time_s)
    for ax in (overview, zoom):
        if day.truth is not None:
            ax.plot(day.truth.east_m, day.truth.north_m, **_TRUTH)
        ax.plot(*_split(result.smoothed, seen), **_smoothed_style(result))
        if not seen.all():
            unseen = _split(result.smoothed, ~seen)
            ax.plot(*unseen, color="tab:gray", linestyle=":", label="no ranges: coasting")
    zoom.plot([f.fix.east_m for f in fixes], [f.fix.north_m for f in fixes], **_FIXES)
    zoom.plot(result.filter.x[:, e], result.filter.x[:, n], **_EKF)
    if len(result.dead_reckoning):
        dr = result.dead_reckoning
        zoom.plot(dr[:, 2], dr[:, 1], color="tab:orange", linestyle=":", label="dead reckoning")
    if day.pose is not None:
        zoom.plot(day.pose.east_m, day.pose.north_m, **_LIVE)
    zoom.plot(*result.smoothed.x[0, [e, n]], "o", color="tab:red", ms=6, label="start")
    nodes = {p.ping.beacon_id: p.ping for p in day.pings}
    for node, ping in sorted(nodes.items()):
        overview.plot(ping.beacon_east_m, ping.beacon_north_m, "k^", ms=8)
        overview.annotate(f"node {node}", (ping.beacon_east_m, ping.beacon_north_m),
                          textcoords="offset points", xytext=(6, 6))  # fmt: skip
    overview.set_title("Nodes and the glider's track")
    zoom.set_title("Glider track")
    for ax in (overview, zoom):
        ax.set(xlabel="east (m)", ylabel="north (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
    zoom.legend(loc="best", fontsize="small")
    return _png(figure)


def _split(track: Any, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """East and north of ``track`` where ``keep``, NaN elsewhere (a broken line)."""
    east = np.where(keep, track.x[:, StateIndex.EAST], np.nan)
    north = np.where(keep, track.x[:, StateIndex.NORTH], np.nan)
    return east, north


def _covariance_figure(day: RecordedDay, result: EstimateResult) -> bytes:
    figure, axes = _figure(height=3.4)
    ax = axes[0, 0]
    for track, style in ((result.filter, _EKF), (result.smoothed, _smoothed_style(result))):
        ax.semilogy(_dates(track.time_s), np.trace(track.P, axis1=1, axis2=2), **style)
    _shade_unobserved(ax, day, result.smoothed.time_s)
    ax.set(ylabel="tr(P)", title="Trace of the state covariance")
    _clock_axis(ax)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best")
    return _png(figure)


def _velocity_figure(day: RecordedDay, result: EstimateResult) -> bytes:
    figure, axes = _figure(3, 1, height=6.5, sharex=True)
    truth = day.truth
    panels = (
        (StateIndex.SPEED, "speed_mps", "Va (m/s)", None),
        (StateIndex.CURRENT_NORTH, "current_north_mps", "current north (m/s)", "north_mps"),
        (StateIndex.CURRENT_EAST, "current_east_mps", "current east (m/s)", "east_mps"),
    )
    for ax, (index, truth_column, label, live_column) in zip(axes[:, 0], panels, strict=True):
        if truth is not None and getattr(truth, truth_column) is not None:
            ax.plot(_dates(truth.time_s), getattr(truth, truth_column), **_TRUTH)
        if live_column is not None and day.current is not None:
            ax.plot(_dates(day.current.time_s), getattr(day.current, live_column), **_LIVE)
        ax.plot(_dates(result.filter.time_s), result.filter.x[:, index], **_EKF)
        ax.plot(_dates(result.smoothed.time_s), result.smoothed.x[:, index],
                **_smoothed_style(result))  # fmt: skip
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_title("Glider speed through the water and current")
    axes[0, 0].legend(loc="best", fontsize="small")
    _clock_axis(axes[-1, 0])
    return _png(figure)


def _flight_figure(flight: FlightParameters) -> bytes:
    """Speed through the water and glide-path angle (track and model) over time; the compass
    turn rate against roll, descents and climbs apart, with the table's bin means."""
    figure, axes = _figure(1, 3, height=3.8)
    speed, angle, turn = axes[0]
    times = _dates(flight.time_s)
    speed.plot(times, flight.track_speed_mps, ".", color="tab:red", ms=3, label="track")
    speed.plot(times, flight.model_speed_mps, ".", color="tab:blue", ms=3, label="flight model")
    speed.set(ylabel="speed through the water (m/s)", title="Speed")
    angle.plot(times, flight.track_glide_angle_deg, ".", color="tab:red", ms=3, label="track")
    angle.plot(times, flight.model_glide_angle_deg, ".", color="tab:blue", ms=3,
               label="flight model")  # fmt: skip
    angle.set(ylabel="glide-path angle (deg, climbing +)", title="Glide-path angle")
    for ax in (speed, angle):
        _clock_axis(ax)
    bins = turn_rate_by_roll(flight)
    for phase, color in (("descent", "tab:green"), ("climb", "tab:orange")):
        mine = [b for b in bins if b.phase == phase]
        if mine:
            turn.plot([b.roll_mean_deg for b in mine], [b.turn_rate_mean_dps for b in mine],
                      "o-", color=color, label=f"{phase} (bin means)")  # fmt: skip
    turn.plot(flight.roll_deg, flight.turn_rate_dps, ".", color="tab:gray", ms=2, label="samples")
    turn.set(xlabel="roll (deg, starboard down +)", ylabel="turn rate (deg/s)",
             title="Turn rate against roll")  # fmt: skip
    for ax in (speed, angle, turn):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    return _png(figure)


def _error_figure(day: RecordedDay, result: EstimateResult) -> bytes:
    assert day.truth is not None
    figure, axes = _figure(height=3.4)
    ax = axes[0, 0]
    _shade_unobserved(ax, day, result.smoothed.time_s)
    errors = position_errors_m(day.truth, result)
    smoothed = _smoothed_style(result)
    for name, style in (("fixes", _FIXES), ("filter", _EKF), ("smoothed", smoothed)):
        t, error = errors[name]
        ax.plot(_dates(t), error, **style)
    ax.set(ylabel="‖error‖ (m)", title="Planar position error against the truth")
    ax.set_ylim(bottom=0.0)
    _clock_axis(ax)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    return _png(figure)


def _duration(seconds: float) -> str:
    hours, minutes = divmod(round(seconds / 60.0), 60)
    return f"{hours} h {minutes:02d} min"


def _metres(value: float | None) -> str:
    return "—" if value is None else f"{value:.2f} m"


class SmootherErrors(NamedTuple):
    """RMS planar error of the smoother against the truth, m (None: no such epoch): where
    ranges exist, there while the glider is deeper than 20 m, and where there are none (at
    the surface, between dives: the estimate coasts)."""

    observed: float | None
    deep: float | None
    unobserved: float | None


def smoother_errors(day: RecordedDay, result: EstimateResult) -> SmootherErrors | None:
    """The smoother's errors split as :class:`SmootherErrors` says; None without truth."""
    if day.truth is None:
        return None
    track = result.smoothed
    t, error = position_error_m(
        day.truth, track.time_s, track.x[:, StateIndex.NORTH], track.x[:, StateIndex.EAST]
    )
    seen = observed(day, t)
    deep = seen.copy()
    if day.attitude:
        times = np.array([a.time_s for a in day.attitude])
        deep &= np.interp(t, times, [a.depth_m for a in day.attitude]) > SHALLOW_DEPTH_M
    else:
        deep[:] = False

    def rms(keep: np.ndarray) -> float | None:
        return float(np.sqrt(np.mean(error[keep] ** 2))) if keep.any() else None

    return SmootherErrors(rms(seen), rms(deep), rms(~seen))


def _surfacing_row(summary: dict[str, Any]) -> tuple[str, str] | None:
    """(name, value) of the held-out surfacing check's median, when the estimate has one
    (summary ``surfacing_check``, :func:`lbl_estimator.pipeline.surfacing_summary`)."""
    check = summary.get("surfacing_check") or {}
    reached = [c for c in check.get("checks", ()) if c["distance_m"] is not None]
    if check.get("median_distance_m") is None or not reached:
        return None
    surfacings = "surfacing" if len(reached) == 1 else "surfacings"
    return (
        "surfacing check",
        f"median {check['median_distance_m']:.1f} m over {len(reached)} {surfacings} "
        "(the glider's GPS fix against the track without it)",
    )


def _covariance_row(day: RecordedDay, result: EstimateResult) -> tuple[str, str] | None:
    """(name, value) of the smoother's median 1-sigma position (sqrt of P_NN + P_EE, m) where
    ranges exist."""
    track = result.smoothed
    seen = observed(day, track.time_s)
    if not seen.any():
        return None
    sigma = np.sqrt(track.P[seen, StateIndex.NORTH, StateIndex.NORTH]
                    + track.P[seen, StateIndex.EAST, StateIndex.EAST])  # fmt: skip
    return "smoother 1-sigma", f"{float(np.median(sigma)):.1f} m (median, where ranges exist)"


def _rows_without_truth(day: RecordedDay, result: EstimateResult) -> list[tuple[str, str]]:
    """What a day without truth is judged by: the surfacing check and the covariance."""
    rows = (_surfacing_row(result.summary), _covariance_row(day, result))
    return [row for row in rows if row is not None]


def _batch_row(smoother: dict[str, Any]) -> str:
    """The table's word on ``smoother.method: batch`` (summary.json's ``smoother``), with the
    GPS fixes and surfacings it took on a glider's day."""
    if "batch_failed" in smoother:
        return f"EKF + RTS: the batch solve failed ({smoother['batch_failed']})"
    state = "converged" if smoother["converged"] else "not converged"
    row = (
        f"batch MAP, {smoother['evaluations']} evaluations, {state}; "
        f"{smoother['ranges_down_weighted']} of {smoother['ranges']} ranges down-weighted"
    )
    if "position_fixes" in smoother:
        row += (
            f"; GPS fixes taken: {smoother['position_fixes']}, surfacings: {smoother['surfacings']}"
        )
    return row


def _table(
    day: RecordedDay, result: EstimateResult | None, config_source: str
) -> list[tuple[str, str]]:
    nodes = Counter(p.ping.beacon_id for p in day.pings)
    valid = Counter(p.ping.beacon_id for p in day.pings if p.valid)
    start, end = _utc(day.start_s), _utc(day.end_s)
    rows = [
        ("Recorded", f"{start:%Y-%m-%d %H:%M:%S} to {end:%H:%M:%S} UTC"),
        ("Duration", _duration(day.end_s - day.start_s)),
        ("Estimator configuration", config_source),
        ("Pings", f"{len(day.pings)} (" + ", ".join(
            f"node {n}: {c}" for n, c in sorted(nodes.items())) + ")"),
        ("Valid responses", f"{sum(valid.values())} (" + ", ".join(
            f"node {n}: {valid[n]}" for n in sorted(nodes)) + ")"),
    ]  # fmt: skip
    rows += [(f"Rejected by the nodes: {reason}", str(count))
             for reason, count in sorted(day.node_rejections().items())]  # fmt: skip
    if result is not None:
        summary = result.summary
        rows += [
            (f"Rejected by the estimator: {reason}", str(count))
            for reason, count in summary["ranges_rejected"].items()
            if count and reason != Rejection.NO_RESPONSE.value
        ]
        rows += [
            ("Ranges used by the filter", str(summary["ranges_used"])),
            ("Static fixes (LS)", str(summary["fixes"])),
        ]
        final = summary["final_smoothed"]
        rows.append(("Final speed, current (smoother)",
                     f"Va {final['speed_mps']:.3f} m/s, current north "
                     f"{final['current_north_mps']:.3f} m/s, east "
                     f"{final['current_east_mps']:.3f} m/s"))  # fmt: skip
        smoother = summary["smoother"]
        if smoothed_by_batch(summary) or "batch_failed" in smoother:
            rows.append(("Smoother", _batch_row(smoother)))
        truth = summary.get("truth")
        errors = smoother_errors(day, result)
        name = _smoother_name(result)
        if truth is not None and errors is not None:
            rows += [
                ("RMSE static fixes (where ranges exist by definition)",
                 _metres(truth["rmse_fixes_m"])),
                (f"RMSE {name} smoother, where ranges exist", _metres(errors.observed)),
                (f"RMSE {name} smoother, glider deeper than {SHALLOW_DEPTH_M:.0f} m",
                 _metres(errors.deep)),
                (f"RMSE {name} smoother, no ranges (surface, coasting)",
                 _metres(errors.unobserved)),
                ("RMSE EKF, all epochs", _metres(truth["rmse_filter_m"])),
            ]  # fmt: skip
        rows += [(name.capitalize(), value) for name, value in _rows_without_truth(day, result)]
    if day.duplicates_dropped:
        rows.append(("Duplicate records ignored", str(day.duplicates_dropped)))
    rows += [(f"Messages on {topic}", str(count))
             for topic, count in sorted(day.message_counts.items())]  # fmt: skip
    return rows


def _headline(day: RecordedDay, result: EstimateResult | None, failure: str | None) -> str:
    answered = sum(p.valid for p in day.pings)
    share = answered / len(day.pings) if day.pings else 0.0
    nodes = len({p.ping.beacon_id for p in day.pings})
    text = (
        f"{_duration(day.end_s - day.start_s)} recorded, {nodes} nodes, "
        f"{share:.0%} of {len(day.pings)} pings answered"
    )
    if result is None:
        return f"{text}. No estimate: {failure}"
    errors = smoother_errors(day, result)
    if errors is not None and errors.observed is not None:
        text += f"; smoother error {errors.observed:.1f} m RMS where ranges exist"
        if errors.deep is not None:
            text += f" ({errors.deep:.1f} m with the glider deeper than {SHALLOW_DEPTH_M:.0f} m)"
        if errors.unobserved is not None:
            text += f", {errors.unobserved:.1f} m apart where there are none (the track coasts)"
    else:
        text += "".join(f"; {name} {value}" for name, value in _rows_without_truth(day, result))
    return text + "."


def build_report(
    bags: BagPaths, config_path: str | Path | None = None, glider: GliderFiles | None = None
) -> Report:
    """Read ``bags`` (one or several; and the glider's files, when given: their attitude
    instead of the bags'), estimate, and draw the figures (module docstring).

    Raises:
        LblError: unreadable bag, glider file or configuration, glider files not overlapping
            the pings. PlottingUnavailableError: no matplotlib.
    """
    require_matplotlib()
    day = read_day(bags)
    config, config_source = estimator_config(day.configs, config_path)
    record = None
    if glider is not None:
        day, record = glider.attach(day)
    result: EstimateResult | None = None
    failure: str | None = None
    flight_rows: tuple[DiveFlight, ...] = ()
    if not day.attitude:
        failure = f"the bag has no glider attitude (depth, compass) records; give {HINT}"
    else:
        try:
            result = estimate_day(day, config, record)
        except EstimationError as err:
            failure = str(err)
    figures = [
        (
            "Round-trip times per node, raw and cleaned (cf. report Fig. 2)",
            _rtt_figure(day, config),
        ),
        ("Valid responses and no responses per node (cf. Fig. 10)", _response_figure(day)),
    ]
    if day.attitude:
        figures.append(("Glider depth; ticks: valid responses (cf. Fig. 11b)", _depth_figure(day)))
    if result is not None:
        figures += [
            ("Planar track: LS fixes, EKF, smoother, dead reckoning (cf. Fig. 12a-c)",
             _track_figure(day, result)),
            ("Trace of the covariance (cf. Fig. 12d); grey: no ranges",
             _covariance_figure(day, result)),
            ("Speed through the water and current (cf. Fig. 12e)", _velocity_figure(day, result)),
        ]  # fmt: skip
        if record is not None:
            flight = track_flight(record, result.smoothed)
            figures.append(("The glider's flight: speed through the water and glide-path angle "
                            "from the track against the flight model; turn rate against roll "
                            "(cf. Fig. 12f)", _flight_figure(flight)))  # fmt: skip
            flight_rows = by_dive(flight)
        if day.truth is not None:
            figures.append(
                (
                    "Error against the truth (cf. Fig. 8b); grey: no ranges, the estimate coasts",
                    _error_figure(day, result),
                )
            )
    start = _utc(day.start_s)
    table = _table(day, result, config_source)
    for dive in flight_rows:
        table.append(
            (
                f"Dive {dive.dive}: speed through the water, track / model",
                f"{dive.track_speed_mps:.3f} / {dive.model_speed_mps:.3f} m/s (RMS difference "
                f"{dive.speed_rms_difference_mps:.3f} m/s, {dive.samples} samples)",
            )
        )
        table.append((
            f"Dive {dive.dive}: glide-path angle, track / model",
            f"{dive.track_glide_angle_deg:.1f} / {dive.model_glide_angle_deg:.1f} deg (RMS "
            f"difference {dive.glide_angle_rms_difference_deg:.1f} deg)",
        ))  # fmt: skip
    return Report(
        title=f"LBL day {start:%Y-%m-%d} ({', '.join(Path(bag).name for bag in _listed(bags))})",
        headline=_headline(day, result, failure),
        figures=tuple(figures),
        table=tuple(table),
    )


_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 960px; color: #222; }
h1 { font-size: 1.5em; } p.headline { font-size: 1.15em; background: #eef4fa;
  padding: .6em 1em; border-left: 4px solid #1f77b4; }
figure { margin: 1.5em 0; } figure img { max-width: 100%; }
figcaption { color: #555; font-size: .95em; }
table { border-collapse: collapse; } td { border-bottom: 1px solid #ddd; padding: .25em 1em; }
td:first-child { color: #555; }
"""


def render_html(report: Report) -> str:
    """The report as one HTML document with the PNGs inline (base64)."""
    figures = "\n".join(
        f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,'
        f'{base64.b64encode(png).decode("ascii")}"><figcaption>{k}. {html.escape(caption)}'
        "</figcaption></figure>"
        for k, (caption, png) in enumerate(report.figures, start=1)
    )
    rows = "\n".join(
        f"<tr><td>{html.escape(name)}</td><td>{html.escape(value)}</td></tr>"
        for name, value in report.table
    )
    return (
        f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(report.title)}</title><style>{_STYLE}</style></head><body>\n"
        f"<h1>{html.escape(report.title)}</h1>\n"
        f'<p class="headline">{html.escape(report.headline)}</p>\n{figures}\n'
        f"<h2>The day in figures</h2>\n<table>\n{rows}\n</table>\n</body></html>\n"
    )


def _listed(bags: BagPaths) -> list[str | Path]:
    return [bags] if isinstance(bags, str | Path) else list(bags)


def write_report(
    bags: BagPaths,
    out_dir: str | Path,
    config_path: str | Path | None = None,
    force: bool = False,
    glider: GliderFiles | None = None,
) -> Path:
    """Write ``out_dir/report.html`` (atomically: written beside, then renamed); its path.

    Raises:
        LblError: as :func:`build_report`, or the page exists and ``force`` is False.
        OutputPathError: ``out_dir`` is, holds or lies inside a bag or the configuration
            (even with ``force``), or the page's name is taken by a folder (checked first).
    """
    inputs = (*_listed(bags), config_path, *(glider.paths if glider is not None else ()))
    target = check_apart_from_inputs(out_dir, inputs) / REPORT_FILE
    if target.exists() and not target.is_file():
        raise OutputPathError(str(target), "is not a file; not replacing it")
    if target.exists() and not force:
        raise LblError(f"{target} exists; use --force to replace it")
    page = render_html(build_report(bags, config_path, glider))
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = target.with_name(f".{REPORT_FILE}.{os.getpid()}.tmp")
    staging.write_text(page, encoding="utf-8")
    staging.replace(target)
    return target


def main(argv: list[str] | None = None) -> int:
    """``lbl report``; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog=_PROG,
        description="One self-contained HTML page of a recorded day (figures after the report).",
        epilog="Errors: one line on stderr, exit status 2.",
    )
    add_post_dive_arguments(
        parser, out_help="folder for report.html", force_help="replace an existing report.html"
    )
    args = parser.parse_args(argv)
    try:
        with warnings_summarised(_PROG):  # a degenerate cycle repeated: one line, counted
            glider = GliderFiles.of(args)
            path = write_report(args.bags, args.out, args.config, args.force, glider)
    except LblError as err:
        print(f"{_PROG}: {one_line(str(err))}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0
