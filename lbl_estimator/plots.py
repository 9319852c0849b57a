"""PNG figures of an estimate, after the report's Figs. 7-9 (Techy, Morgansen, Woolsey 2010).

* ``track.png``: planar track of the static fixes, EKF, EKF + RTS and dead reckoning (Fig. 7,
  Fig. 12c), with the truth when given;
* ``covariance_trace.png``: tr(P) over time, EKF and EKF + RTS (Fig. 8a);
* ``velocities.png``: flow-relative speed and current components (Fig. 9);
* ``error.png`` (truth only): planar position error ‖x̂ − x‖ over time (Fig. 8b).

matplotlib is an optional extra (``pip install 'lbl-glider[plot]'``); it is imported only when
plotting, and drawn with the Agg canvas (no display needed).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from lbl_estimator.errors import LblError
from lbl_estimator.pipeline import EstimateResult, position_error_m
from lbl_estimator.readers.csv_logs import Truth
from lbl_estimator.types import StateIndex

__all__ = [
    "PLOT_FILES",
    "PlottingUnavailableError",
    "position_errors_m",
    "require_matplotlib",
    "write_plots",
]

#: Figure files written by write_plots (error.png only with a truth track).
PLOT_FILES = ("track.png", "covariance_trace.png", "velocities.png", "error.png")

_EKF = {"color": "tab:blue", "linestyle": "-", "label": "EKF"}
_RTS = {"color": "tab:red", "linestyle": "-.", "label": "EKF + RTS"}
_TRUTH = {"color": "black", "linestyle": "--", "label": "truth"}
_FIXES = {"color": "tab:green", "marker": "d", "linestyle": "none", "markersize": 4, "label": "LS"}


class PlottingUnavailableError(LblError):
    """Plots were asked for but matplotlib is not installed."""


def require_matplotlib() -> tuple[Any, Any]:
    """Import matplotlib's Figure and Agg canvas classes, or raise PlottingUnavailableError."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: PLC0415 (optional)
        from matplotlib.figure import Figure  # noqa: PLC0415
    except ImportError as err:
        raise PlottingUnavailableError(
            "--plot needs matplotlib: pip install 'lbl-glider[plot]'"
        ) from err
    return Figure, FigureCanvasAgg


def _new_figure(rows: int = 1, height: float = 4.5) -> tuple[Any, Any]:
    figure_class, canvas_class = require_matplotlib()
    figure = figure_class(figsize=(7.0, height), layout="constrained")
    canvas_class(figure)
    axes = figure.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    return figure, axes


def _track_figure(result: EstimateResult) -> Any:
    figure, (axes,) = _new_figure(height=6.0)
    n, e = StateIndex.NORTH, StateIndex.EAST
    if result.truth is not None:
        axes.plot(result.truth.east_m, result.truth.north_m, **_TRUTH)
    axes.plot([f.fix.east_m for f in result.fixes], [f.fix.north_m for f in result.fixes], **_FIXES)
    axes.plot(result.filter.x[:, e], result.filter.x[:, n], **_EKF)
    axes.plot(result.smoothed.x[:, e], result.smoothed.x[:, n], **_RTS)
    if len(result.dead_reckoning):
        dr = result.dead_reckoning
        axes.plot(dr[:, 2], dr[:, 1], color="tab:orange", linestyle=":", label="dead reckoning")
    axes.set(xlabel="east (m)", ylabel="north (m)", title="Planar position (cf. report Fig. 7)")
    axes.set_aspect("equal", adjustable="datalim")
    axes.grid(True, alpha=0.3)
    axes.legend(loc="best")
    return figure


def _trace_figure(result: EstimateResult) -> Any:
    figure, (axes,) = _new_figure()
    for track, style in ((result.filter, _EKF), (result.smoothed, _RTS)):
        axes.semilogy(track.time_s, np.trace(track.P, axis1=1, axis2=2), **style)
    axes.set(xlabel="time (s)", ylabel="tr(P)", title="Trace of the covariance (cf. Fig. 8a)")
    axes.grid(True, which="both", alpha=0.3)
    axes.legend(loc="best")
    return figure


def _velocity_figure(result: EstimateResult) -> Any:
    figure, axes = _new_figure(rows=3, height=7.0)
    panels = (
        (StateIndex.SPEED, "speed_mps", "Va (m/s)"),
        (StateIndex.CURRENT_NORTH, "current_north_mps", "Vx north (m/s)"),
        (StateIndex.CURRENT_EAST, "current_east_mps", "Vy east (m/s)"),
    )
    truth = result.truth
    for ax, (index, column, label) in zip(axes, panels, strict=True):
        true_values = None if truth is None else getattr(truth, column)
        if truth is not None and true_values is not None:
            ax.plot(truth.time_s, true_values, **_TRUTH)
        ax.plot(result.filter.time_s, result.filter.x[:, index], **_EKF)
        ax.plot(result.smoothed.time_s, result.smoothed.x[:, index], **_RTS)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].set_title("Glider speed and current (cf. Fig. 9)")
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("time (s)")
    return figure


def position_errors_m(
    truth: Truth, result: EstimateResult
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Planar errors against ``truth`` of the static fixes, the filter and the smoother
    ("fixes", "filter", "smoothed"): (times s, errors m) each, inside the truth's span."""
    n, e = StateIndex.NORTH, StateIndex.EAST
    fixes = result.fixes
    errors = {
        "fixes": position_error_m(
            truth,
            np.array([f.fix.time_s for f in fixes]),
            np.array([f.fix.north_m for f in fixes]),
            np.array([f.fix.east_m for f in fixes]),
        )
    }
    for name, track in (("filter", result.filter), ("smoothed", result.smoothed)):
        errors[name] = position_error_m(truth, track.time_s, track.x[:, n], track.x[:, e])
    return errors


def _error_figure(result: EstimateResult) -> Any:
    assert result.truth is not None
    figure, (axes,) = _new_figure()
    errors = position_errors_m(result.truth, result)
    for name, style in (("fixes", _FIXES), ("filter", _EKF), ("smoothed", _RTS)):
        axes.plot(*errors[name], **style)
    axes.set(xlabel="time (s)", ylabel="‖e‖ (m)", title="Planar position error (cf. Fig. 8b)")
    axes.set_ylim(bottom=0.0)
    axes.grid(True, alpha=0.3)
    axes.legend(loc="best")
    return figure


def write_plots(result: EstimateResult, folder: str | Path) -> list[Path]:
    """Write the figures into ``folder``; returns their paths.

    Raises:
        PlottingUnavailableError: matplotlib is not installed.
    """
    folder = Path(folder)
    figures = {
        "track.png": _track_figure,
        "covariance_trace.png": _trace_figure,
        "velocities.png": _velocity_figure,
    }
    if result.truth is not None:
        figures["error.png"] = _error_figure
    paths = []
    for name, draw in figures.items():
        path = folder / name
        draw(result).savefig(path, dpi=120)
        paths.append(path)
    return paths
