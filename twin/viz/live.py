"""Live Rerun recordings of a rig run as it happens, and the plant wrapper that feeds one."""

from __future__ import annotations

import math
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from controllers.chamber_map import ChamberMap
from twin.viz.blueprints import PLOTS, WORLD, live_blueprint
from twin.viz.geometry import (
    RUN_COLORS,
    _height,
    _signal_plot_name,
    angle_histogram,
    entity_name,
    plate_normals,
)
from twin.viz.record import (
    _log_arrow,
    _log_events,
    _log_histogram,
    _log_styles,
    _pack,
    _plot_styles,
    _plot_values,
    _send_scalars,
    _stream,
)
from twin.viz.viewer import _start_web_viewer, free_loopback_port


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


class LivePlantView:
    """A plant wrapper that streams every measurement to a live Rerun recording as it arrives.

    For rig runs watched as they happen: ``twin simulate --rig PORT --serve`` serves a web viewer
    on 127.0.0.1 and prints its URL; the samples also go to ``live.rrd`` in the run folder.
    """

    def __init__(self, plant, folder: Path, chamber: int, serve: bool) -> None:
        self.plant = plant
        self.control_period_s = plant.control_period_s
        self.n_chambers = plant.n_chambers
        self.regulates_pressure = plant.regulates_pressure
        self.has_pressure_sensors = plant.has_pressure_sensors
        self.reports_body_poses = plant.reports_body_poses
        self._chamber = chamber
        self._command = 0.0
        self.recorder = LiveRecorder(name="rig", chunk=5)
        self.url = self.recorder.open(folder / "live.rrd", serve=serve, web=serve)

    def reset(self, initial):
        m = self.plant.reset(initial)
        self.recorder.event(m.t_s, "reset done")
        return self._log(m)

    def write(self, command) -> None:
        if command.mode.value == "pressure":
            self._command = ChamberMap(self._chamber).signed_input(command.values)
        self.plant.write(command)

    def advance(self) -> None:
        self.plant.advance()

    def read(self):
        return self._log(self.plant.read())

    def close(self) -> None:
        try:
            self.plant.close()
        finally:
            self.recorder.close()

    def __getattr__(self, name: str):
        return getattr(self.plant, name)

    def _log(self, m):
        self.recorder.log_measurement(m, chamber=self._chamber, reference_rad=0.0,
                                      command_pa=self._command, signals={})  # fmt: skip
        if not m.fresh:
            self.recorder.event(m.t_s, "stale sensor sample (held)")
        return m
