"""Recordings written by twin.viz, read back from the .rrd files (Rerun strict mode)."""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np
import pytest
import rerun as rr  # tests read recordings back; in twin/ only viz imports it
from rerun.chunk import RrdReader

from twin import viz
from twin.experiments.runlog import RunRecord
from twin.plant import Measurement
from twin.viz import bench as viz_bench

ROOT = Path(__file__).resolve().parents[1]
T, DT, N_DISKS = 250, 0.02, 10


@pytest.fixture(autouse=True)
def _strict_rerun(monkeypatch):
    """Strict mode (misuse raises instead of silently dropping data) and no analytics."""
    monkeypatch.setenv("CI", "1")  # re_analytics switches itself off when CI is set
    monkeypatch.setenv("RERUN_STRICT", "1")
    viz.set_strict(True)
    yield
    viz.set_strict(False)


def make_run(*, bodies: bool = True, seed: int = 0, phase: float = 0.0) -> RunRecord:
    """A synthetic run: 250 samples at 50 Hz, 10 disks + plate, release at sample 25."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) * DT
    signed = np.deg2rad(9.0) * np.exp(-t / 2.0) * np.cos(2 * np.pi * 1.1 * t + phase)
    signed += np.deg2rad(0.3) * rng.standard_normal(T)
    angle = np.abs(signed)
    direction = np.where(signed >= 0, np.pi, 0.0)  # chamber 0 at azimuth 0: away is pi
    p = np.zeros((T, 6))
    p[:, 0] = 80e3 * np.exp(-t / 0.4)
    p[:, 3] = 20e3 * (1 + np.sin(t))
    valves = np.full((T, 6), 2, dtype=np.int8)
    valves[:25, 0], valves[25:, 0] = 1, 3
    names = [f"disk{i}" for i in range(N_DISKS)] + ["plate"]
    pos = quat = None
    if bodies:
        nb = len(names)
        frac = np.arange(nb) / (nb - 1)
        tilt = signed[:, None] * frac[None, :]
        pos = np.zeros((T, nb, 3))
        pos[..., 0] = -0.05 * np.sin(tilt) * frac
        pos[..., 2] = 0.012 * np.arange(nb)[None, :] * np.cos(tilt)
        quat = np.zeros((T, nb, 4))  # wxyz, rotation about -y
        quat[..., 0], quat[..., 2] = np.cos(tilt / 2), -np.sin(tilt / 2)
    geometry = {
        "disk_radius_m": 0.03,
        "segment_length_m": 0.012,
        "chamber_radius_m": 0.02,
        "chamber_azimuth_rad": [i * math.pi / 3 for i in range(6)],
        "plate_radius_m": 0.04,
        "plate_thickness_m": 0.004,
        "n_disks": N_DISKS,
    }
    return RunRecord(
        dt=DT,
        chamber=0,
        t_s=t,
        angle_rad=angle,
        direction_rad=direction,
        signed_angle_rad=signed,
        reference_rad=np.zeros(T),
        command_pa=-p[:, 0],
        pressure_pa=p,
        valve_state=valves,
        fresh=np.ones(T, bool),
        sample_age_s=np.full(T, 0.004),
        release_index=25,
        controller_signals={"smc_s": np.sin(3 * t), "smc_dhat_rad": 0.02 * np.cos(t)},
        impedance_reference_rad=0.9 * signed,
        body_pos=pos,
        body_quat=quat,
        body_names=names if bodies else [],
        events=[(0.5, "release chamber 0"), (3.0, "fault: sensor stale"), (4.0, "overrun 2 ms")],
        meta={"geometry": geometry, "p_max_pa": 100e3},
    )


def read(path: Path) -> dict[str, list]:
    """Chunks of the recording store by entity path."""
    out: dict[str, list] = {}
    for chunk in RrdReader(path).stream():
        out.setdefault(chunk.entity_path, []).append(chunk)
    return out


def series(chunks: list, component: str) -> tuple[np.ndarray, list]:
    """Time [s] and values of ``component`` over all temporal chunks, sorted by time."""
    ts, vals = [], []
    for c in chunks:
        if c.is_static:
            continue
        b = c.to_record_batch()
        if component not in b.schema.names:
            continue
        ts += [x / 1e9 for x in b.column("time").cast("int64").to_pylist()]
        vals += b.column(component).to_pylist()
    order = np.argsort(ts, kind="stable")
    return np.asarray(ts)[order], [vals[i] for i in order]


def static(chunks: list, component: str):
    for c in chunks:
        b = c.to_record_batch()
        if c.is_static and component in b.schema.names:
            return b.column(component).to_pylist()[0]
    raise KeyError(component)


def csv_column(path: Path, name: str) -> np.ndarray:
    with path.open() as fh:
        next(fh)  # comment line
        rows = list(csv.DictReader(fh))
    return np.array([float(r[name]) for r in rows])


def test_record_run_writes_entities_and_exact_values(tmp_path):
    run = make_run()
    rrd = viz.record_run(tmp_path / "run.rrd", run, name="smc")
    assert rrd == tmp_path / "run.rrd" and rrd.stat().st_size > 0
    ents = read(rrd)
    expected = [
        "/world/smc/disks",
        "/world/smc/plate",
        "/world/smc/plate/imu",
        "/world/smc/chambers",
        "/world/smc/tip",
        "/world/smc/tip_trace",
        "/plots/angle_deg/smc",
        "/plots/signed_angle_deg/smc",
        "/plots/reference_deg/smc",
        "/plots/impedance_reference_deg/smc",
        "/plots/command_kpa/smc",
        "/plots/pressure_kpa/smc",
        "/plots/valve_state/smc",
        "/plots/smc_s/smc",
        "/plots/smc_dhat_deg/smc",
        "/plots/angle_histogram_deg/smc",
        "/events/smc",
    ]
    assert set(expected) <= set(ents), sorted(set(expected) - set(ents))

    run.write_csv(tmp_path / "run.csv")
    t, angle = series(ents["/plots/angle_deg/smc"], "Scalars:scalars")
    assert len(angle) == T
    np.testing.assert_allclose(t, csv_column(tmp_path / "run.csv", "time_s"), atol=1e-9)
    for plot, col in [("angle_deg", "angle_deg"), ("signed_angle_deg", "signed_angle_deg"),
                      ("reference_deg", "reference_deg")]:  # fmt: skip
        _, v = series(ents[f"/plots/{plot}/smc"], "Scalars:scalars")
        got = np.array([x[0] for x in v])
        np.testing.assert_allclose(got, csv_column(tmp_path / "run.csv", col), atol=1e-6)
    _, cmd = series(ents["/plots/command_kpa/smc"], "Scalars:scalars")
    np.testing.assert_allclose([x[0] for x in cmd], csv_column(tmp_path / "run.csv", "command_kpa"),
                               atol=1e-6)  # fmt: skip
    _, p = series(ents["/plots/pressure_kpa/smc"], "Scalars:scalars")
    assert np.shape(p) == (T, 6)
    np.testing.assert_allclose(p, run.pressure_pa * 1e-3, atol=1e-9)
    _, valves = series(ents["/plots/valve_state/smc"], "Scalars:scalars")
    np.testing.assert_array_equal(valves, run.valve_state)
    _, dhat = series(ents["/plots/smc_dhat_deg/smc"], "Scalars:scalars")
    dhat_deg = np.rad2deg(run.controller_signals["smc_dhat_rad"])
    np.testing.assert_allclose([x[0] for x in dhat], dhat_deg, atol=1e-9)

    # disks: one cylinder per disk at its pose (xyzw), plate centre as the tip
    _, centres = series(ents["/world/smc/disks"], "Cylinders3D:centers")
    _, quats = series(ents["/world/smc/disks"], "Cylinders3D:quaternions")
    assert len(centres) == T and len(centres[0]) == N_DISKS
    lengths = static(ents["/world/smc/disks"], "Cylinders3D:lengths")
    seg = np.linalg.norm(np.diff(run.body_pos[0], axis=0), axis=1)  # frame to next frame
    np.testing.assert_allclose(lengths, seg, rtol=1e-6)
    # a segment runs from its frame along its +z: centre = frame + R (0, 0, L/2)
    k, d = 100, 6
    ang = 2 * math.atan2(run.body_quat[k, d, 2], run.body_quat[k, d, 0])  # about +y
    ez = np.array([math.sin(ang), 0.0, math.cos(ang)])
    np.testing.assert_allclose(centres[k][d], run.body_pos[k, d] + 0.5 * seg[d] * ez, atol=1e-6)
    np.testing.assert_allclose(quats[100], run.body_quat[100, :N_DISKS][:, [1, 2, 3, 0]], atol=1e-6)
    _, tip = series(ents["/world/smc/tip"], "Points3D:positions")
    tilt = 2 * np.arctan2(run.body_quat[:, -1, 2], run.body_quat[:, -1, 0])
    top = run.body_pos[:, -1] + 0.004 * np.stack([np.sin(tilt), 0 * tilt, np.cos(tilt)], -1)
    np.testing.assert_allclose(np.array(tip)[:, 0], top, atol=1e-6)  # centre of the top face

    # events as a text log at their times, faults as errors
    te, text = series(ents["/events/smc"], "TextLog:text")
    _, level = series(ents["/events/smc"], "TextLog:level")
    assert [x[0] for x in text] == [e[1] for e in run.events]
    np.testing.assert_allclose(te, [e[0] for e in run.events])
    assert [x[0] for x in level] == ["INFO", "ERROR", "WARN"]


def test_chambers_follow_disk_poses_and_pressure_colours(tmp_path):
    run = make_run()
    ents = read(viz.record_run(tmp_path / "run.rrd", run, name="r"))
    _, strips = series(ents["/world/r/chambers"], "LineStrips3D:strips")
    _, colors = series(ents["/world/r/chambers"], "LineStrips3D:colors")
    # base point, one per disk, one on the plate's lower face
    assert len(strips) == T and len(strips[0]) == 6 and len(strips[0][0]) == N_DISKS + 2
    g = run.meta["geometry"]
    k, c, d = 120, 2, 4  # sample, chamber, disk: rotate the chamber's offset by the disk pose
    az = g["chamber_azimuth_rad"][c]
    off = np.array([g["chamber_radius_m"] * math.cos(az), g["chamber_radius_m"] * math.sin(az), 0])
    w, y = run.body_quat[k, d, 0], run.body_quat[k, d, 2]
    ang = 2 * math.atan2(y, w)  # rotation about +y
    rot = np.array(
        [[math.cos(ang), 0, math.sin(ang)], [0, 1, 0], [-math.sin(ang), 0, math.cos(ang)]]
    )
    np.testing.assert_allclose(strips[k][c][d + 1], run.body_pos[k, d] + rot @ off, atol=1e-6)
    np.testing.assert_allclose(strips[k][c][0], off, atol=1e-7)
    # colour 0 kPa = dark purple, p_max = yellow (viridis ends), chamber 0 at t=0 is 80 kPa
    rgba = viz.pressure_colors(run.pressure_pa, 100e3)
    packed = [int.from_bytes(bytes(x), "big") for x in rgba[k]]
    assert colors[k] == packed
    assert tuple(viz.pressure_colors(np.array([0.0, 100e3]), 100e3)[:, 0]) == (68, 253)


def test_histogram_counts_equal_numpy(tmp_path):
    run = make_run()
    ents = read(viz.record_run(tmp_path / "run.rrd", run, name="r"))
    values = static(ents["/plots/angle_histogram_deg/r"], "BarChart:values")
    counts = np.asarray(values[0]["buffer"])
    after = np.rad2deg(run.signed_angle_rad[run.release_index :])
    expected, edges = np.histogram(after, bins=np.arange(-10, 11, 1.0))
    assert len(edges) == 21
    np.testing.assert_array_equal(counts, expected)
    assert counts.sum() == np.sum(np.abs(after) <= 10)


def test_blueprint_is_in_the_file(tmp_path):
    reader = RrdReader(viz.record_run(tmp_path / "run.rrd", make_run(), name="r"))
    [store] = reader.blueprints()
    classes, names = [], []
    for chunk in reader.stream(store=store):
        b = chunk.to_record_batch()
        for col in b.schema.names:
            if col.endswith(":class_identifier"):
                classes += [x[0] for x in b.column(col).to_pylist()]
            if col.endswith("ViewBlueprint:display_name"):
                names += [x[0] for x in b.column(col).to_pylist()]
    assert "3D" in classes and "BarChart" in classes and "TextLog" in classes
    assert classes.count("TimeSeries") >= 4
    assert any("[deg]" in n for n in names) and any("[kPa]" in n for n in names)


def test_record_runs_overlays_each_run(tmp_path):
    runs = {"open_loop": make_run(seed=1), "smc_b20": make_run(seed=2, phase=0.3),
            "rig": make_run(seed=3, bodies=False)}  # fmt: skip
    ents = read(viz.record_runs(tmp_path / "compare.rrd", runs))
    for name, run in runs.items():
        _, v = series(ents[f"/plots/angle_deg/{name}"], "Scalars:scalars")
        np.testing.assert_allclose([x[0] for x in v], np.rad2deg(run.angle_rad), atol=1e-9)
        assert f"/plots/angle_histogram_deg/{name}" in ents
    _, text = series(ents["/events/smc_b20"], "TextLog:text")
    assert text[0] == ["smc_b20: release chamber 0"]  # several runs: events name their run
    # robots side by side along x
    xs = [static(ents[f"/world/{n}"], "Transform3D:translation")[0][0] for n in runs]
    assert xs[0] == 0.0 and xs[1] > 0.05 and xs[2] > xs[1]
    # the run without a 3D model: an arrow along the top-plate normal
    assert "/world/rig/disks" not in ents
    _, vec = series(ents["/world/rig/plate_normal"], "Arrows3D:vectors")
    v = np.array(vec)[:, 0]
    n = viz.plate_normals(runs["rig"].angle_rad, runs["rig"].direction_rad)
    np.testing.assert_allclose(v / np.linalg.norm(v, axis=1)[:, None], n, atol=1e-6)


def test_live_recorder_chunks_add_up(tmp_path):
    run = make_run()
    n = 101
    live = viz.LiveRecorder("rig", chunk=16)
    assert live.open(tmp_path / "live.rrd", signals=["smc_s"]) is None
    for k in range(n):
        if k == run.release_index:
            live.event(run.t_s[k], "release chamber 0")
        live.log_sample(
            run.t_s[k],
            angle_rad=run.angle_rad[k],
            direction_rad=run.direction_rad[k],
            signed_angle_rad=run.signed_angle_rad[k],
            reference_rad=0.0,
            command_pa=run.command_pa[k],
            pressure_pa=run.pressure_pa[k],
            valve_state=run.valve_state[k],
            signals={"smc_s": run.controller_signals["smc_s"][k]},
        )
    live.close()
    assert live.chunks_sent == [16] * 6 + [5] and sum(live.chunks_sent) == n
    ents = read(tmp_path / "live.rrd")
    chunks = [c for c in ents["/plots/angle_deg/rig"] if not c.is_static]
    assert sum(c.num_rows for c in chunks) == n
    _, v = series(chunks, "Scalars:scalars")
    np.testing.assert_allclose([x[0] for x in v], np.rad2deg(run.angle_rad[:n]), atol=1e-9)
    _, s = series(ents["/plots/smc_s/rig"], "Scalars:scalars")
    assert len(s) == n
    _, arrows = series(ents["/world/rig/plate_normal"], "Arrows3D:vectors")
    assert len(arrows) == n
    values = static(ents["/plots/angle_histogram_deg/rig"], "BarChart:values")
    after = np.rad2deg(run.signed_angle_rad[run.release_index : n])
    np.testing.assert_array_equal(values[0]["buffer"], np.histogram(after, np.arange(-10, 11.0))[0])
    assert RrdReader(tmp_path / "live.rrd").blueprints()


def test_live_recorder_serves_on_loopback_only(tmp_path):
    import psutil  # comes with rerun-sdk

    me = psutil.Process()
    before = {c.laddr for c in me.net_connections("tcp") if c.status == psutil.CONN_LISTEN}
    live = viz.LiveRecorder("rig", chunk=4)
    url = live.open(tmp_path / "live.rrd", serve=True)
    try:
        assert re.fullmatch(r"rerun\+http://127\.0\.0\.1:\d+/proxy", url)
        for k in range(10):
            live.log_sample(k * DT, angle_rad=0.01 * k)
        listening = {c.laddr for c in me.net_connections("tcp") if c.status == psutil.CONN_LISTEN}
        new = listening - before
        assert new, "no gRPC server listening"
        assert all(a.ip == "127.0.0.1" for a in new), new
        assert int(url.rsplit(":", 1)[1].split("/")[0]) in {a.port for a in new}
        m = Measurement(t_s=0.2, angle_rad=0.1, direction_rad=math.pi, pressure_pa=np.zeros(6),
                        valve_state=np.full(6, 3))  # fmt: skip
        live.log_measurement(m, chamber=0, command_pa=0.0)
    finally:
        live.close()
    assert sum(live.chunks_sent) == 11


def test_record_series_one_plot_per_unit(tmp_path):
    t = np.arange(100) * 0.02
    rrd = viz.record_series(
        tmp_path / "ident.rrd",
        {"input p0": (t, 50 * np.sin(t)), "output angle": (t, np.cos(t)),
         "model prediction": (t, 0.9 * np.cos(t))},
        {"input p0": "kPa", "output angle": "deg", "model prediction": "deg"},
        title="Identification",
    )  # fmt: skip
    ents = read(rrd)
    assert {"/plots/kPa/input_p0", "/plots/deg/output_angle", "/plots/deg/model_prediction"} <= set(
        ents
    )
    _, v = series(ents["/plots/deg/model_prediction"], "Scalars:scalars")
    np.testing.assert_allclose([x[0] for x in v], 0.9 * np.cos(t))
    assert len(RrdReader(rrd).blueprints()) == 1


def test_view_resolves_run_folders_and_reports_missing(tmp_path, capsys):
    folder = tmp_path / "run1"
    folder.mkdir()
    assert viz.view(folder) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "run.rrd" in err and "\n" not in err
    assert viz.view(tmp_path / "nope") == 2
    (tmp_path / "x.csv").write_text("a\n")
    assert viz.view(tmp_path / "x.csv") == 2
    capsys.readouterr()
    rrd = viz.record_run(folder / "run.rrd", make_run(), name="r")
    assert viz.resolve_recording(folder) == rrd
    assert viz.resolve_recording(rrd) == rrd
    assert viz.viewer_binary().is_file()
    url = viz.web_viewer_url(9090, "rerun+http://127.0.0.1:9876/proxy")
    assert url.startswith("http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876")


def test_strict_mode_raises_on_misuse():
    rec = rr.RecordingStream("softtwin_test", recording_id="strict")
    rec.memory_recording()
    with pytest.raises(Exception):  # noqa: B017 - any Rerun error, as long as it is raised
        rec.send_columns("x", indexes=[rr.TimeColumn("time", duration=[0.0, 1.0])],
                         columns=rr.Scalars.columns(scalars=[1.0, 2.0, 3.0]))  # fmt: skip


def test_benchmark_rows():
    rows = viz_bench.run_benchmarks(repeats=1, import_time=False)
    assert {r["name"] for r in rows} >= {"viz.record_run_5s_12bodies"}
    for r in rows:
        assert set(r) == {"name", "value", "unit", "note"} and r["value"] > 0


def test_only_viz_imports_rerun():
    pattern = re.compile(r"^\s*(import\s+rerun|from\s+rerun)\b", re.MULTILINE)
    viz = ROOT / "twin" / "viz"
    offenders = [
        str(p.relative_to(ROOT))
        for d in ("twin", "controllers")
        for p in sorted((ROOT / d).rglob("*.py"))
        if p.parent != viz and pattern.search(p.read_text(encoding="utf-8", errors="replace"))
    ]
    assert offenders == []


def test_run_names_become_safe_entity_paths(tmp_path):
    runs = {"SMC b=20": make_run(seed=4), "PID (ZN)": make_run(seed=5)}
    ents = read(viz.record_runs(tmp_path / "c.rrd", runs))
    assert {"/plots/angle_deg/SMC_b_20", "/plots/angle_deg/PID__ZN_"} <= set(ents)
    assert static(ents["/plots/angle_deg/SMC_b_20"], "SeriesLines:names") == ["SMC b=20 angle"]
    with pytest.raises(ValueError, match="collide"):
        viz.record_runs(tmp_path / "d.rrd", {"a b": make_run(), "a_b": make_run()})
