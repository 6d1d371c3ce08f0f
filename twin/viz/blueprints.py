"""Rerun layouts (blueprints) and the entity paths they show: one screen for every run."""

from __future__ import annotations

import rerun.blueprint as rrb

from twin.viz.geometry import plot_title

# --- layouts (blueprints) ----------------------------------------------------------------------
# Entity paths. Units are part of the names; each run logs its own leaf: ``plots/angle_deg/<run>``.
WORLD = "world"
PLOTS = "plots"
EVENTS = "events"
ANGLE_PLOTS = ("angle_deg", "signed_angle_deg", "reference_deg", "impedance_reference_deg")
COMMAND_PLOT = "command_kpa"
PRESSURE_PLOT = "pressure_kpa"
VALVE_PLOT = "valve_state"  # 1 inflate, 2 hold, 3 exhaust
HISTOGRAM = "angle_histogram_deg"


def _plot_paths(*names: str) -> list[str]:
    return [f"+ /{PLOTS}/{n}/**" for n in names]


def run_blueprint(
    run_names: list[str],
    signal_plots: list[str],
    *,
    has_3d: bool,
    eye: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None,
    p_max_kpa: float | None = None,
) -> rrb.Blueprint:
    """3D robot(s) and event log on the left, time-series plots on the right, histogram below.

    ``signal_plots``: the plot names of the controller's extra signals (e.g. ``smc_s``);
    ``eye``: (camera position, look target) [m] framing all robots.
    """
    left: list[rrb.Container | rrb.View] = []
    if has_3d:
        scale = f"chambers: purple 0 .. yellow {p_max_kpa:.0f} kPa" if p_max_kpa else "3D"
        controls = None
        if eye is not None:
            controls = rrb.EyeControls3D(position=eye[0], look_target=eye[1], eye_up=(0, 0, 1))
        left.append(rrb.Spatial3DView(origin=WORLD, name=f"Robot ({scale})", eye_controls=controls))
    left.append(rrb.TextLogView(origin=EVENTS, name="Events"))

    angle = rrb.TimeSeriesView(
        origin=PLOTS,
        contents=_plot_paths(*ANGLE_PLOTS),
        name="Angle [deg]",
        plot_legend=rrb.PlotLegend(corner=rrb.Corner2D.RightTop),
    )
    command = rrb.TimeSeriesView(
        origin=PLOTS,
        contents=_plot_paths(COMMAND_PLOT),
        name="Controller command [kPa]",
        plot_legend=rrb.PlotLegend(corner=rrb.Corner2D.RightTop),
    )
    pressure = rrb.TimeSeriesView(
        origin=PLOTS,
        contents=_plot_paths(PRESSURE_PLOT),
        name="Chamber pressure [kPa]",
        plot_legend=rrb.PlotLegend(corner=rrb.Corner2D.RightTop),
    )
    valves = rrb.TimeSeriesView(
        origin=PLOTS,
        contents=_plot_paths(VALVE_PLOT),
        name="Valve state (1 inflate, 2 hold, 3 exhaust)",
        axis_y=rrb.ScalarAxis(range=(0.5, 3.5)),
        plot_legend=rrb.PlotLegend(corner=rrb.Corner2D.RightTop),
    )
    signals = [
        rrb.TimeSeriesView(
            origin=PLOTS,
            contents=_plot_paths(s),
            name=plot_title(s),
            plot_legend=rrb.PlotLegend(corner=rrb.Corner2D.RightTop),
        )
        for s in signal_plots
    ]
    hists = [
        rrb.BarChartView(
            origin=f"{PLOTS}/{HISTOGRAM}/{r}",
            name=f"Angle after release, 1 deg bins [count] ({r})",
        )
        for r in run_names
    ]
    hist: rrb.Container | rrb.View = hists[0] if len(hists) == 1 else rrb.Tabs(*hists)

    # the sliding variable and the disturbance estimate first; any further internals in tabs so
    # that a compare with several controllers does not split the row into slivers
    first = [v for v in signals if v.name in ("s [deg]", "d_hat [deg]")][:2]
    rest = [v for v in signals if v not in first]
    bottom: list[rrb.Container | rrb.View] = [valves, *first]
    if rest:
        bottom.append(rest[0] if len(rest) == 1 else rrb.Tabs(*rest))
    right = rrb.Vertical(
        angle,
        rrb.Horizontal(command, pressure),
        rrb.Horizontal(*bottom) if len(bottom) > 1 else valves,
        row_shares=[3, 2, 2],
    )
    if has_3d:
        left_col = rrb.Vertical(left[0], rrb.Horizontal(left[1], hist), row_shares=[3, 1])
    else:
        left_col = rrb.Vertical(hist, left[0], row_shares=[1, 1])
    return rrb.Blueprint(
        rrb.Horizontal(left_col, right, column_shares=[2, 3]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="time", play_state="following"),
    )


def series_blueprint(units_to_paths: dict[str, list[str]], title: str) -> rrb.Blueprint:
    """One time-series view per unit, stacked: for identification data and other plain series."""
    views = [
        rrb.TimeSeriesView(
            origin="/",
            contents=[f"+ /{p}" for p in paths],
            name=f"{title} [{unit}]" if unit else title,
        )
        for unit, paths in units_to_paths.items()
    ]
    return rrb.Blueprint(
        rrb.Vertical(*views),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="time"),
    )


def live_blueprint(name: str, signal_plots: list[str], height_m: float) -> rrb.Blueprint:
    """Layout of a live rig run: the same screen as a finished run, with the top-plate arrow."""
    eye = ((1.5 * height_m, -2.5 * height_m, 1.5 * height_m), (0.0, 0.0, 0.5 * height_m))
    return run_blueprint([name], signal_plots, has_3d=True, eye=eye)
