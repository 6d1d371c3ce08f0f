"""Rerun recordings of finished runs (3D body, chambers, plots, histogram, events).

rerun-sdk is pinned to 0.41.0 and its API changes every release, so every call lives here.
Everything is logged in bulk with ``send_columns`` on the timeline ``time`` (a duration in s),
into a dedicated ``RecordingStream`` per recording (never the global one). Units are in the
entity names: ``plots/angle_deg/<run>``, ``plots/pressure_kpa/<run>``, ...
Servers and viewers bind 127.0.0.1 only.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

from twin.experiments.runlog import PA2KPA, RAD2DEG, RunRecord
from twin.viz.blueprints import (
    COMMAND_PLOT,
    EVENTS,
    HISTOGRAM,
    PLOTS,
    PRESSURE_PLOT,
    VALVE_PLOT,
    WORLD,
    run_blueprint,
    series_blueprint,
)
from twin.viz.geometry import (
    AMBER,
    CHAMBER_COLORS,
    GREY,
    HIST_CENTRES_DEG,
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

APP_ID = "softtwin"
TIME = "time"


def set_strict(strict: bool) -> None:
    """Raise on Rerun API misuse instead of warning and dropping data (tests turn this on)."""
    rr.set_strict_mode(strict)


# --- small helpers -------------------------------------------------------------------------------
def _stream(name: str) -> rr.RecordingStream:
    return rr.RecordingStream(APP_ID, recording_id=f"{name}-{uuid.uuid4().hex[:12]}")


def _to_memory(rec: rr.RecordingStream, blueprint: Any) -> Any:
    """Record into memory with ``blueprint`` as the default layout; :func:`_write` saves it.

    Not ``rec.save(path)``: its file sink runs in Rerun's own thread and only logs a failed
    write (a full disk left a truncated run.rrd and a run marked completed)."""
    stream = rec.binary_stream()
    rec.send_blueprint(blueprint, make_active=False, make_default=True)
    return stream


def _write(stream: Any, path: Path) -> None:
    """The recorded bytes to ``path`` (OSError on a full disk, as any other file write)."""
    data = stream.read(flush=True) or b""
    tmp = path.with_name(path.name + ".part")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        tmp.replace(path)
    except OSError as exc:  # name the file (a write error carries none); leave no half file
        tmp.unlink(missing_ok=True)
        raise OSError(exc.errno, exc.strerror, str(path)) from None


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
        stream = _to_memory(rec, layout)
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
        _write(stream, path)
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
        stream = _to_memory(rec, series_blueprint(groups, title))
        for k, (n, (t, v)) in enumerate(series.items()):
            _send_scalars(rec, entity[n], t, v)
            style = rr.SeriesLines(names=n, colors=_pack(RUN_COLORS[k % len(RUN_COLORS)]))
            rec.log(entity[n], style, static=True)
        _write(stream, path)
    finally:
        rec.disconnect()
    return path


record_identification = record_series
