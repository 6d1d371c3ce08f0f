"""Rerun recordings of runs: the only module that imports Rerun (layouts, logging, screenshots).

rerun-sdk is pinned to 0.41.0 and its API changes every release, so every call lives here.
Everything is logged in bulk with ``send_columns`` on the timeline ``time`` (a duration in s),
into a dedicated ``RecordingStream`` per recording (never the global one). Units are in the
entity names: ``plots/angle_deg/<run>``, ``plots/pressure_kpa/<run>``, ...
Servers and viewers bind 127.0.0.1 only.
"""

from __future__ import annotations

import math
import os
import subprocess
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from twin.runlog import PA2KPA, RAD2DEG, RunRecord
from twin.viz_geometry import (  # noqa: F401  (public names re-exported: twin.viz is the front door)
    AMBER,
    CHAMBER_COLORS,
    GREY,
    HIST_CENTRES_DEG,
    HIST_EDGES_DEG,
    RUN_COLORS,
    _event_level,
    _height,
    _rotate,
    _signal_plot_name,
    angle_histogram,
    chamber_points,
    entity_name,
    plate_normals,
    pressure_colors,
    segment_lengths,
)
from twin.viz_viewer import (  # noqa: F401  (re-exported: twin.viz is the layer's front door)
    _start_web_viewer,
    free_loopback_port,
    resolve_recording,
    view,
    viewer_binary,
    vulkan_available,
    web_viewer_url,
)

APP_ID = "softtwin"
TIME = "time"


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
            name=s,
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
    first = [v for v in signals if v.name in ("s", "d_hat_deg", "smc_s", "smc_dhat_deg")][:2]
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


def set_strict(strict: bool) -> None:
    """Raise on Rerun API misuse instead of warning and dropping data (tests turn this on)."""
    rr.set_strict_mode(strict)


# --- small helpers -------------------------------------------------------------------------------
def _stream(name: str) -> rr.RecordingStream:
    return rr.RecordingStream(APP_ID, recording_id=f"{name}-{uuid.uuid4().hex[:12]}")


def _tcol(t_s: Any) -> list[Any]:
    return [rr.TimeColumn(TIME, duration=np.asarray(t_s, dtype=float))]


def _pack(rgba: Any) -> np.ndarray:
    """RGB(A) 0..255 colours (..., 3|4) as packed uint32 0xRRGGBBAA (Rerun's fast path)."""
    c = np.asarray(rgba, dtype=np.uint32).reshape(-1, np.shape(rgba)[-1])
    a = c[:, 3] if c.shape[1] == 4 else np.full(len(c), 255, np.uint32)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | a


def _strips_array(strips: np.ndarray) -> pa.Array:
    """(n, points, 3) equal-length strips as Rerun's LineStrip3D arrow array (no per-strip loop)."""
    n, k = strips.shape[:2]
    dtype = rr.components.LineStrip3DBatch._ARROW_DATATYPE
    flat = pa.array(np.ascontiguousarray(strips, dtype=np.float32).reshape(-1))
    points = pa.FixedSizeListArray.from_arrays(flat, type=dtype.value_type)
    offsets = pa.array(np.arange(0, n * k + 1, k, dtype=np.int32))
    return pa.ListArray.from_arrays(offsets, points, type=dtype)


def _tensor_1d(x: Any) -> pa.Array:
    """A 1-D int64/float64 array as Rerun's TensorData arrow array, built directly: Rerun's own
    converter casts, which imports pyarrow.compute (~0.1 s on a process's first bar chart)."""
    dtype = rr.components.TensorDataBatch._ARROW_DATATYPE
    shape_t, names_t, buf_t = (dtype.field(i).type for i in range(3))
    x = np.asarray(x)
    kind = "I64" if np.issubdtype(x.dtype, np.integer) else "F64"
    x = np.ascontiguousarray(x.ravel(), dtype=np.int64 if kind == "I64" else np.float64)
    idx = [buf_t.field(i).name for i in range(buf_t.num_fields)].index(kind)
    children = [pa.nulls(0, type=buf_t.field(i).type) for i in range(buf_t.num_fields)]
    offsets = pa.array([0, x.size], pa.int32())
    children[idx] = pa.ListArray.from_arrays(offsets, pa.array(x), type=buf_t.field(idx).type)
    ids, at = pa.array([buf_t.type_codes[idx]], pa.int8()), pa.array([0], pa.int32())
    buf = pa.Array.from_buffers(
        buf_t, 1, [None, ids.buffers()[1], at.buffers()[1]], children=children
    )
    shape = pa.ListArray.from_arrays(pa.array([0, 1], pa.int32()), pa.array([x.size], pa.uint64()),
                                     type=shape_t)  # fmt: skip
    return pa.StructArray.from_arrays([shape, pa.nulls(1, names_t), buf], fields=list(dtype))


def _send_scalars(rec: rr.RecordingStream, path: str, t_s: Any, v: Any) -> None:
    v = np.asarray(v, dtype=float)
    cols = rr.Scalars.columns(scalars=v)
    if v.ndim == 2:  # several series per entity (e.g. one per chamber)
        cols = cols.partition([v.shape[1]] * v.shape[0])
    rec.send_columns(path, indexes=_tcol(t_s), columns=cols)


# --- plots ---------------------------------------------------------------------------------------
def _plot_styles(name: str, color: tuple, nc: int, signals: list[str]) -> dict[str, dict]:
    """Series style (legend names, colours) per plot of one run."""
    light = tuple(int(c + (255 - c) * 0.5) for c in color)
    chambers = _pack(CHAMBER_COLORS[:nc])
    styles = {
        "angle_deg": {"names": f"{name} angle", "colors": _pack(color), "widths": 2.0},
        "signed_angle_deg": {"names": f"{name} signed angle", "colors": _pack(light)},
        "reference_deg": {"names": f"{name} reference", "colors": _pack(GREY)},
        "impedance_reference_deg": {"names": f"{name} impedance ref.", "colors": _pack(AMBER)},
        COMMAND_PLOT: {"names": f"{name} command", "colors": _pack(color)},
        PRESSURE_PLOT: {"names": [f"{name} p{i}" for i in range(nc)], "colors": chambers},
        VALVE_PLOT: {"names": [f"{name} valve{i}" for i in range(nc)], "colors": chambers,
                        "interpolation_mode": "StepAfter"},
    }  # fmt: skip
    for key in signals:
        plot = _signal_plot_name(key)[0]
        styles[plot] = {"names": f"{name} {plot}", "colors": _pack(color)}
    return styles


def _plot_values(angle, signed, ref, imp, cmd, p, valves, signals: dict) -> dict[str, Any]:
    """Plot values in display units from SI arrays (``imp`` may be None)."""
    deg = lambda x: np.asarray(x, float) * RAD2DEG  # noqa: E731
    out = {"angle_deg": deg(angle), "signed_angle_deg": deg(signed), "reference_deg": deg(ref),
           COMMAND_PLOT: np.asarray(cmd, float) * PA2KPA,
           PRESSURE_PLOT: np.asarray(p, float) * PA2KPA, VALVE_PLOT: valves}  # fmt: skip
    if imp is not None:
        out["impedance_reference_deg"] = deg(imp)
    for key, v in signals.items():
        plot, scale = _signal_plot_name(key)
        out[plot] = np.asarray(v, float) * scale
    return out


def _log_styles(rec: rr.RecordingStream, name: str, styles: dict[str, dict]) -> None:
    for plot, style in styles.items():
        rec.log(f"{PLOTS}/{plot}/{name}", rr.SeriesLines(**style), static=True)


def _log_histogram(rec: rr.RecordingStream, name: str, counts: np.ndarray, color: tuple) -> None:
    chart = rr.BarChart(
        _tensor_1d(counts), abscissa=_tensor_1d(HIST_CENTRES_DEG), color=_pack(color)
    )
    rec.log(f"{PLOTS}/{HISTOGRAM}/{name}", chart, static=True)


def _log_events(rec: rr.RecordingStream, name: str, events: list[tuple[float, str]]) -> None:
    if events:
        texts = [str(e[1]) for e in events]
        cols = rr.TextLog.columns(text=texts, level=[_event_level(s) for s in texts])
        rec.send_columns(f"{EVENTS}/{name}", indexes=_tcol([e[0] for e in events]), columns=cols)


def _log_plots(rec, run: RunRecord, name: str, label: str, color: tuple, tag: bool) -> None:
    """All plots of one run under ``plots/<plot>/<name>``, legend entries ``<label> ...``."""
    values = _plot_values(run.angle_rad, run.signed_angle_rad, run.reference_rad,
                          run.impedance_reference_rad, run.command_pa, run.pressure_pa,
                          run.valve_state, run.controller_signals)  # fmt: skip
    styles = _plot_styles(label, color, run.pressure_pa.shape[1], sorted(run.controller_signals))
    _log_styles(rec, name, {k: s for k, s in styles.items() if k in values})
    for plot, v in values.items():
        _send_scalars(rec, f"{PLOTS}/{plot}/{name}", run.t_s, v)
    _log_histogram(rec, name, angle_histogram(run.signed_angle_rad[run.release_index :]), color)
    _log_events(rec, name, [(t, f"{label}: {e}" if tag else e) for t, e in run.events])


# --- 3D ------------------------------------------------------------------------------------------
def _log_body(rec: rr.RecordingStream, run: RunRecord, root: str, name: str, p_max_pa: float):
    """Disks (one cylinder each, one entity), plate with IMU axes, chambers, tip trace."""
    g, t = run.meta["geometry"], run.t_s
    rd = float(g["disk_radius_m"])
    rp, tp = float(g["plate_radius_m"]), float(g["plate_thickness_m"])
    xyzw = run.body_quat[..., [1, 2, 3, 0]]  # MuJoCo wxyz -> Rerun xyzw
    disks = [j for j, b in enumerate(run.body_names) if b.startswith("disk")]
    T, nd, j = t.size, len(disks), run.body_names.index("plate")
    # one entity, one cylinder per segment from the disk's frame along its +z, at its pose
    seg_len = segment_lengths(run)
    centres = run.body_pos[:, disks] + _rotate(
        run.body_quat[:, disks], np.stack([0 * seg_len, 0 * seg_len, 0.5 * seg_len], axis=-1)
    )
    disk_style = rr.Cylinders3D.from_fields(
        lengths=seg_len, radii=[rd], colors=_pack([200, 180, 150, 90])
    )
    rec.log(f"{root}/disks", disk_style, static=True)
    cyl = rr.Cylinders3D.columns(centers=centres.reshape(T * nd, 3),
                                 quaternions=xyzw[:, disks].reshape(T * nd, 4))  # fmt: skip
    rec.send_columns(f"{root}/disks", indexes=_tcol(t), columns=cyl.partition([nd] * T))
    z0 = float(run.body_pos[0, disks[0], 2])  # clamped base below the first joint
    base = rr.Cylinders3D(lengths=[z0 + 0.005], centers=[[0, 0, 0.5 * z0 - 0.0025]],
                          radii=[1.4 * rd], colors=_pack([80, 80, 80, 255]))  # fmt: skip
    rec.log(f"{root}/base", base, static=True)
    pose = rr.Transform3D.columns(translation=run.body_pos[:, j], quaternion=xyzw[:, j])
    rec.send_columns(f"{root}/plate", indexes=_tcol(t), columns=pose)
    plate = rr.Cylinders3D(lengths=[tp], radii=[rp], centers=[[0, 0, 0.5 * tp]],
                           colors=_pack([60, 110, 200, 230]))  # fmt: skip
    rec.log(f"{root}/plate", plate, static=True)
    imu = [
        rr.Transform3D(translation=[0.0, 0.0, tp]),  # the IMU sits on the plate's top face
        rr.TransformAxes3D(axis_length=0.8 * rp),
    ]
    rec.log(f"{root}/plate/imu", *imu, static=True)
    pts = chamber_points(run)  # (T, 6, nb, 3)
    nc = pts.shape[1]
    rec.log(f"{root}/chambers", rr.LineStrips3D.from_fields(radii=[0.05 * rd]), static=True)
    colors = _pack(pressure_colors(run.pressure_pa, p_max_pa).reshape(T * nc, 4))
    strips = rr.LineStrips3D.columns(
        strips=_strips_array(pts.reshape(T * nc, -1, 3)), colors=colors
    )
    rec.send_columns(f"{root}/chambers", indexes=_tcol(t), columns=strips.partition([nc] * T))
    top = run.body_pos[:, j] + _rotate(run.body_quat[:, j], np.array([0.0, 0.0, tp]))
    _log_tip(rec, root, t, top, name, 0.06 * rp)


def _log_tip(rec, root: str, t: np.ndarray, tip: np.ndarray, name: str, r: float) -> None:
    """The whole path of the plate centre (static, labelled) and the current tip point."""
    trace = rr.LineStrips3D([tip], radii=[0.25 * r], colors=_pack((255, 170, 0)), labels=[name],
                            show_labels=True)  # fmt: skip
    rec.log(f"{root}/tip_trace", trace, static=True)
    rec.log(
        f"{root}/tip", rr.Points3D.from_fields(radii=[r], colors=_pack((255, 80, 0))), static=True
    )
    rec.send_columns(f"{root}/tip", indexes=_tcol(t), columns=rr.Points3D.columns(positions=tip))


def _log_arrow(rec, root: str, t: Any, normals: np.ndarray, length: float, style: bool = True):
    """The top-plate normal as an arrow from the base, when there are no body poses."""
    v = normals * length
    if style:
        arrow = rr.Arrows3D.from_fields(radii=[0.02 * length], colors=_pack((120, 160, 210)))
        rec.log(f"{root}/plate_normal", arrow, static=True)
    cols = rr.Arrows3D.columns(vectors=v, origins=np.zeros_like(v))
    rec.send_columns(f"{root}/plate_normal", indexes=_tcol(t), columns=cols)


def _eye(runs: dict[str, RunRecord], dx: float) -> tuple[tuple, tuple]:
    """Camera (position, target) [m] that frames all robots side by side."""
    h = max(
        float(np.nanmax(r.body_pos[..., 2]))
        if r.body_pos is not None
        else _height(r.meta.get("geometry"))
        for r in runs.values()
    )
    h, width = max(h, 1e-3), (len(runs) - 1) * dx
    d = max(1.6 * h, 1.0 * width + 1.2 * h)
    return (0.5 * width + 0.4 * d, -0.9 * d, 0.5 * h + 0.3 * d), (0.5 * width, 0.0, 0.5 * h)


# --- recordings ----------------------------------------------------------------------------------
def record_runs(path: Path, runs: dict[str, RunRecord], *, p_max_pa: float | None = None) -> Path:
    """One recording of several runs: overlaid plots, robots side by side along x in 3D.

    ``p_max_pa``: pressure of the top chamber colour (default: ``meta["p_max_pa"]``, else the
    geometry's ``supply_pressure_pa``, else the highest pressure in the runs).
    """
    if not runs:
        raise ValueError("runs = {}; allowed: at least one run")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if p_max_pa is None:
        p_max_pa = max(
            float(r.meta.get("p_max_pa", 0.0))
            or float(r.meta.get("geometry", {}).get("supply_pressure_pa", 0.0))
            or float(np.nanmax(np.r_[r.pressure_pa.ravel(), 1.0]))
            for r in runs.values()
        )
    signals = sorted({_signal_plot_name(k)[0] for r in runs.values() for k in r.controller_signals})
    dx = 4.0 * max(
        float(r.meta.get("geometry", {}).get("plate_radius_m", 0.05)) for r in runs.values()
    )
    names = [entity_name(r) for r in runs]
    if len(set(names)) < len(names):
        raise ValueError(f"run names {list(runs)} collide as entity paths {names}")
    layout = run_blueprint(names, signals, has_3d=True, eye=_eye(runs, dx),
                              p_max_kpa=p_max_pa * PA2KPA)  # fmt: skip
    rec = _stream(entity_name(next(iter(runs))) if len(runs) == 1 else "compare")
    try:
        rec.save(path, default_blueprint=layout)
        rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for k, (label, run) in enumerate(runs.items()):
            name, color = entity_name(label), RUN_COLORS[k % len(RUN_COLORS)]
            root = f"{WORLD}/{name}"
            rec.log(root, rr.Transform3D(translation=[k * dx, 0.0, 0.0]), static=True)
            if run.body_pos is not None and run.body_quat is not None and "geometry" in run.meta:
                _log_body(rec, run, root, label, p_max_pa)
            else:
                n = plate_normals(run.angle_rad, run.direction_rad)
                h = _height(run.meta.get("geometry"))
                _log_arrow(rec, root, run.t_s, n, h)
                _log_tip(rec, root, run.t_s, n * h, label, 0.02 * h)
            _log_plots(rec, run, name, label, color, tag=len(runs) > 1)
        rec.flush()
    finally:
        rec.disconnect()
    return path


def record_run(path: Path, run: RunRecord, *, name: str) -> Path:
    """Write one run's recording (3D body, chambers, plots, histogram, events) to ``path``."""
    return record_runs(path, {name: run})


def record_series(path: Path, series: dict[str, tuple[np.ndarray, np.ndarray]],
                  units: dict[str, str], title: str) -> Path:  # fmt: skip
    """Plain time series (e.g. identification input, output, model free-run prediction), one
    plot per unit: ``series[name] = (t [s], values)``, ``units[name]`` e.g. "kPa" or "deg"."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    slug = lambda s, keep: "".join(c if c.isalnum() or c in keep else "_" for c in s)  # noqa: E731
    entity = {
        n: f"{PLOTS}/{slug(units.get(n, ''), '_-') or 'value'}/{slug(n, '_-/')}" for n in series
    }
    groups: dict[str, list[str]] = {}
    for n in series:
        groups.setdefault(units.get(n, ""), []).append(entity[n])
    rec = _stream("series")
    try:
        rec.save(path, default_blueprint=series_blueprint(groups, title))
        for k, (n, (t, v)) in enumerate(series.items()):
            _send_scalars(rec, entity[n], t, v)
            style = rr.SeriesLines(names=n, colors=_pack(RUN_COLORS[k % len(RUN_COLORS)]))
            rec.log(entity[n], style, static=True)
        rec.flush()
    finally:
        rec.disconnect()
    return path


record_identification = record_series


class LiveRecorder:
    """Records a rig run while it happens: buffers samples, sends them every ``chunk`` samples.

    A send (``flush``) costs ~3 ms (up to ~7 ms) for 25 samples: a control loop can pass
    ``chunk=0`` and call ``flush()`` itself where it has slack before the next deadline.

    ``open(path)`` writes an .rrd; ``open(path_or_None, serve=True)`` also hosts the data on a
    gRPC server bound to 127.0.0.1 (``web=True``: plus a loopback web viewer); returns its URL.
    """

    def __init__(self, name: str = "rig", *, chunk: int = 25, geometry: dict | None = None):
        self.label, self.name = name, entity_name(name)
        self.chunk, self.height_m = int(chunk), _height(geometry)
        self.rec: rr.RecordingStream | None = None
        self.url: str | None = None  # the web viewer's (web=True) or else the gRPC server's
        self.grpc_url: str | None = None
        self.chunks_sent: list[int] = []  # samples per chunk sent
        self._web: subprocess.Popen | None = None
        self._buf: list[tuple] = []
        self._signals: list[str] = []
        self._release_t: float | None = None
        self._after_release: list[float] = []

    def open(self, path: Path | None = None, *, serve: bool = False, web: bool = False,
             signals: list[str] | tuple[str, ...] = ()) -> str | None:  # fmt: skip
        """Start recording to ``path`` and/or (``serve``) a loopback gRPC server.

        ``signals``: the controller signal keys (SI, e.g. ``smc_s``) ``log_sample`` will get.
        """
        if path is None and not serve:
            raise ValueError("LiveRecorder.open: give a path, serve=True, or both")
        self._signals = list(signals)
        sinks: list[Any] = []
        if path is not None:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(path)))
        if serve:
            port = free_loopback_port()
            sinks.append(rr.GrpcServerSink(bind_ip="127.0.0.1", port=port))
            self.url = self.grpc_url = f"rerun+http://127.0.0.1:{port}/proxy"
        plots = [_signal_plot_name(s)[0] for s in self._signals]
        self.rec = _stream(self.name)
        self.rec.set_sinks(
            *sinks, default_blueprint=live_blueprint(self.name, plots, self.height_m)
        )
        self.rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        _log_styles(self.rec, self.name, _plot_styles(self.label, RUN_COLORS[0], 6, self._signals))
        arrow = rr.Arrows3D.from_fields(radii=[0.02 * self.height_m], colors=_pack((120, 160, 210)))
        self.rec.log(f"{WORLD}/{self.name}/plate_normal", arrow, static=True)
        if serve and web:
            self._web, self.url = _start_web_viewer(self.url)
        return self.url

    def log_sample(self, t_s: float, *, angle_rad: float, direction_rad: float = 0.0,
                   signed_angle_rad: float = math.nan, reference_rad: float = math.nan,
                   command_pa: float = math.nan, pressure_pa: Any = None, valve_state: Any = None,
                   signals: dict[str, float] | None = None) -> None:  # fmt: skip
        """Buffer one sample (SI units, NaN where unknown); sends a chunk every ``chunk``."""
        if self.rec is None:
            raise RuntimeError("LiveRecorder.log_sample before open()")
        nan6 = np.full(6, math.nan)
        p = nan6 if pressure_pa is None else np.asarray(pressure_pa, float)
        v = nan6 if valve_state is None else np.asarray(valve_state, float)
        s = [float((signals or {}).get(k, math.nan)) for k in self._signals]
        self._buf.append((float(t_s), angle_rad, direction_rad, signed_angle_rad, reference_rad,
                          command_pa, p, v, s))  # fmt: skip
        if self._release_t is not None and t_s >= self._release_t:
            self._after_release.append(signed_angle_rad)
        if 0 < self.chunk <= len(self._buf):
            self.flush()

    def log_measurement(
        self, m: Any, *, chamber: int, reference_rad: float = math.nan,
        command_pa: float = math.nan, signals: dict | None = None,
    ) -> None:  # fmt: skip
        """``log_sample`` from a ``twin.plant.Measurement`` (signed angle for ``chamber``)."""
        self.log_sample(m.t_s, angle_rad=m.angle_rad, direction_rad=m.direction_rad,
                        signed_angle_rad=m.signed_angle_rad(chamber), reference_rad=reference_rad,
                        command_pa=command_pa, pressure_pa=m.pressure_pa,
                        valve_state=m.valve_state, signals=signals)  # fmt: skip

    def event(self, t_s: float, text: str) -> None:
        """Log an event (release, fault, overrun); "release..." starts the angle histogram."""
        if self.rec is None:
            raise RuntimeError("LiveRecorder.event before open()")
        if text.lower().startswith("release") and self._release_t is None:
            self._release_t = float(t_s)
        _log_events(self.rec, self.name, [(t_s, text)])

    def flush(self) -> int:
        """Send the buffered samples, one chunk per entity; returns how many were sent."""
        if not self._buf or self.rec is None:
            return 0
        t, a, d, sa, ref, cmd, p, v, s = zip(*self._buf, strict=True)
        sig = np.array(s, float).reshape(len(t), len(self._signals))
        signals = {k: sig[:, i] for i, k in enumerate(self._signals)}
        values = _plot_values(a, sa, ref, None, cmd, np.stack(p), np.stack(v), signals)
        for plot, x in values.items():
            _send_scalars(self.rec, f"{PLOTS}/{plot}/{self.name}", t, x)
        normals = plate_normals(a, d)
        _log_arrow(self.rec, f"{WORLD}/{self.name}", t, normals, self.height_m, style=False)
        self.chunks_sent.append(len(t))
        self._buf.clear()
        return len(t)

    def close(self) -> None:
        """Send what is buffered and the histogram of the signed angle after release; stop."""
        if self.rec is not None:
            self.flush()
            _log_histogram(self.rec, self.name, angle_histogram(self._after_release), RUN_COLORS[0])
            self.rec.flush()
            self.rec.disconnect()
            self.rec = None
        if self._web is not None:
            self._web.terminate()
            self._web.wait(timeout=10)
            self._web = None

    def __enter__(self) -> LiveRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def run_benchmarks(repeats: int = 7, *, import_time: bool = True) -> list[dict]:
    """See ``twin.viz_bench.run_benchmarks``."""
    from twin.viz_bench import run_benchmarks as bench

    return bench(repeats, import_time=import_time)


# --- screenshot --------------------------------------------------------------------------------
def save_screenshot(rrd: Path, png: Path, *, size: str = "1600x1000", time_s: float | None = None,
                    timeout_s: float = 60.0) -> Path:  # fmt: skip
    """Open ``rrd`` in the bundled viewer headless on 127.0.0.1 and save the window as ``png``.

    Waits until everything is loaded; ``time_s`` moves the time cursor there first. Needs a
    Vulkan driver (Debian: ``mesa-vulkan-drivers``).
    """
    from rerun.experimental import ViewerClient

    rrd, png = Path(rrd).resolve(), Path(png).resolve()
    png.parent.mkdir(parents=True, exist_ok=True)
    port = free_loopback_port()
    args = [str(viewer_binary()), "--headless", "--bind", "127.0.0.1", "--port", str(port),
            "--hide-welcome-screen", "--window-size", size, str(rrd)]  # fmt: skip
    env = {**os.environ, "RUST_LOG": "error", "CI": os.environ.get("CI", "1")}  # CI: no analytics
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        client, deadline = None, time.monotonic() + timeout_s
        while True:
            if proc.poll() is not None:
                err = proc.stderr.read().decode(errors="replace").strip().splitlines()
                raise RuntimeError(f"viewer exited with {proc.returncode}: {err[-1:]}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"viewer did not load {rrd} within {timeout_s} s")
            try:
                client = client or ViewerClient(f"rerun+http://127.0.0.1:{port}/proxy")
                state = client.get_state()
                if not state.loading and any(r.timelines for r in state.recordings):
                    break
            except Exception:  # not listening yet
                pass
            time.sleep(0.2)
        if time_s is not None:
            client.set_time(TIME, duration=float(time_s), play_state="paused")
        time.sleep(0.5)  # a few frames for the plots to fit their axes
        client.save_screenshot(str(png))
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return png
