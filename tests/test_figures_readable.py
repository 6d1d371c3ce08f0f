"""Readable figures and records: one look per controller family, units on every Rerun panel of
the controllers' signals, one line ending per CSV file, messages that say what was done."""

from __future__ import annotations

import numpy as np

from twin.figures.labels import family, run_styles

COMPARE = ["open", "smc_b20", "smc_b25", "pid_k1_1_k2_1.5", "pid_k1_1.5_k2_0.5", "pid_zn"]


def _dotted(ls) -> bool:
    if ls in (":", "dotted"):
        return True
    if isinstance(ls, tuple):  # (offset, (on, off, ...)): dotted when every dash is short
        return max(ls[1][0::2]) <= 1.5
    return False


def test_every_compare_trace_has_its_own_look_and_none_is_dotted() -> None:
    styles = run_styles(COMPARE)
    looks = {(s["color"], str(s["ls"]), s["marker"], s["lw"]) for s in styles.values()}
    assert len(looks) == len(COMPARE)
    for label, s in styles.items():
        assert not _dotted(s["ls"]), (label, s)  # dotted is the impedance target's
    assert styles["pid_zn"]["ls"] != styles["pid_k1_1_k2_1.5"]["ls"]  # ZN: its own family
    a, b = styles["pid_k1_1_k2_1.5"], styles["pid_k1_1.5_k2_0.5"]
    # two PIDs whose traces coincide: a wide line under a narrow one, markers out of phase
    assert a["lw"] > b["lw"] + 0.5 and a["zorder"] < b["zorder"]
    assert a["markevery"][0] != b["markevery"][0] and a["color"] != b["color"]
    assert styles["smc_b20"]["ls"] == styles["smc_b25"]["ls"]  # one family, one dash pattern
    assert [family(x) for x in COMPARE] == ["open", "smc", "smc", "pid", "pid", "pid_zn"]


def test_every_controller_signal_panel_names_its_unit() -> None:
    from controllers.arx_model import ArxModel
    from controllers.registry import build_controller
    from twin.viz.geometry import _signal_plot_name, plot_title

    model = ArxModel(A=np.array([1.6, -0.7]), B=np.array([2e-6, 1e-6]), dt=0.02,
                     y_unit="rad", u_unit="Pa", noise_std=1e-4, residual_bound=3e-4)  # fmt: skip
    for kind, params in (
        ("smc", {"m": 1, "b": 20, "k_bar": 500}),
        ("pid", {"ku": 1e5, "tu_s": 0.25}),
    ):
        ctrl = build_controller(kind, dt=0.02, model=model, **params)
        ctrl.reset(0.5, 30e3)
        ctrl.step(0.5, 0.4)
        for key in ctrl.signals():
            title = plot_title(_signal_plot_name(key)[0])
            assert title.endswith("]") and not title.endswith("[-]"), (kind, key, title)
    assert plot_title(_signal_plot_name("d_hat")[0]) == "d_hat [deg]"
    name, scale = _signal_plot_name("s")
    assert name == "s_deg" and scale == np.float64(180.0 / np.pi)


def test_run_csv_has_one_line_ending(tmp_path) -> None:
    from twin.experiments.runlog import RunRecord

    n = 5
    z = np.zeros(n)
    rec = RunRecord(dt=0.02, chamber=0, t_s=np.arange(n) * 0.02, angle_rad=z, direction_rad=z,
                    signed_angle_rad=z, reference_rad=z, command_pa=z,
                    pressure_pa=np.zeros((n, 6)), valve_state=np.full((n, 6), 3),
                    fresh=np.ones(n, bool), sample_age_s=z,
                    controller_signals={"s": z})  # fmt: skip
    data = rec.write_csv(tmp_path / "t.csv").read_bytes()
    assert b"\r" not in data and data.count(b"\n") == n + 2


def test_design_message_says_which_twin(monkeypatch) -> None:
    from dataclasses import replace

    import twin.experiments.jobs as jobs
    from twin.physics.config import preset

    cfg = preset("paper")
    other = replace(cfg, body=replace(cfg.body, youngs_modulus_pa=80e3))  # as --config gives
    monkeypatch.setattr(jobs, "_identify", lambda *a: None)  # the message, not the design
    said: list[str] = []
    jobs.design(cfg, True, False, said.append, workers=1)
    jobs.design(other, True, False, said.append, workers=1)
    assert said[0].startswith("designing on the nominal twin")
    assert said[1].startswith("designing on the given twin") and "nominal" not in said[1]


def test_rig_status_gc_frozen_says_what_stderr_said() -> None:
    import gc

    from twin.rig.realtime import enter_realtime

    was = gc.isenabled()
    grant = enter_realtime("test", [], True, fifo=False)  # a nice boost only, no SCHED_FIFO
    line = grant.line
    grant.release()  # the run's summary is written after the release
    assert grant.as_dict()["gc_frozen"] == ("GC frozen" in line)
    assert gc.isenabled() == was
