"""``twin rehearse``: the rig rehearsed before the robot is connected.

One command does what a lab would do by hand in two terminals: it designs the controllers on the
nominal twin (as ``twin compare``), starts ``twin emulate --firmware`` (the built image in simavr)
with the plant the robot is believed to be (the nominal twin, or ``--perturb`` for a worn one),
runs the comparison through it (``twin compare --rig PORT [--on-board]``), runs the same
controllers on the twin with board actuation (``pneumatics.actuation = "board"``, the same
perturbed plant), and prints both side by side with the emulator's health (late steps, clock
slips, the board loop's worst time) and the machine's load: under CPU load the emulator falls
behind real time, and a number taken with slips is not the firmware's.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from twin.cli.args import add_config_arguments, add_output_arguments
from twin.cli.config import config_from_args
from twin.cli.control_args import (
    add_perturb_argument,
    add_smc_argument,
    perturbations,
    smc_variant,
)
from twin.cli.output import print_json
from twin.cli.output import progress as _progress
from twin.cli.runfolder import new_run_dir
from twin.rig import RigError

KEYS = ("overshoot_deg", "residual_vibration_deg", "settling_time_s")
START_TIMEOUT_S = 300.0  # simavr and the bridge are built at first use


def _start_emulator(folder: Path, plant_toml: Path, elf: str | None) -> tuple[Any, str]:
    """``twin emulate --firmware`` as a child; (process, its pty path)."""
    argv = [sys.executable, "-m", "twin.cli", "emulate", "--firmware"]
    argv += [elf] if elf else []
    argv += ["--plant-config", str(plant_toml), "--event-log", str(folder / "emulator.jsonl")]
    out, err = (folder / "emulator.out").open("w"), (folder / "emulator.err").open("w")
    proc = subprocess.Popen(argv, stdout=out, stderr=err, text=True)
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline and proc.poll() is None:
        text = (folder / "emulator.out").read_text()
        if text.startswith("/dev/"):
            return proc, text.split()[0]
        time.sleep(0.05)
    proc.kill()
    tail = (folder / "emulator.err").read_text().strip().splitlines()[-1:]
    raise RigError(f"twin emulate --firmware did not start: {' '.join(tail) or 'no output'}")


def _stop_emulator(proc: Any, folder: Path) -> dict[str, Any]:
    """SIGTERM the emulator, wait, and return its summary (the event log's last line)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
    lines = (folder / "emulator.jsonl").read_text().splitlines() if (
        folder / "emulator.jsonl").exists() else []  # fmt: skip
    for line in reversed(lines):
        ev = json.loads(line)
        if "summary" in ev:
            return ev["summary"]
    return {}


def _row(m: dict[str, Any]) -> str:
    o, r, s = (m.get(k) for k in KEYS)
    st = "never" if s is None or not m.get("settled", True) else f"{s:.2f}"
    return f"{o:5.2f} / {r:5.2f} / {st:>5}"


def beats_open(m: dict[str, Any], open_m: dict[str, Any]) -> bool:
    """Issue 21's bar: less overshoot, at most half the residual vibration, and settled sooner
    than open loop on the same plant (a run that never settles does not beat it)."""
    s, s0 = m.get("settling_time_s"), open_m.get("settling_time_s")
    settled = s is not None and m.get("settled", True)
    return (
        m["overshoot_deg"] < open_m["overshoot_deg"]
        and m["residual_vibration_deg"] <= 0.5 * open_m["residual_vibration_deg"]
        and settled
        and (s0 is None or not open_m.get("settled", True) or s < s0)
    )


def format_side_by_side(fw: dict[str, dict], tw: dict[str, dict]) -> str:
    """One row per controller: firmware and board-actuated twin (overshoot / residual [deg] /
    settling [s]), the larger difference of the two angles' metrics [deg], and whether the
    firmware run beats open loop (:func:`beats_open`)."""
    w = max(len(k) for k in fw)
    head = f"{'controller'.ljust(w)}  {'firmware (simavr)':>21}  {'twin, board actuation':>21}"
    lines = [head + "  max|d| deg  beats open (fw)"]
    for name, m in fw.items():
        t = tw.get(name, {})
        d = max(abs(m[k] - t[k]) for k in KEYS[:2]) if t else float("nan")
        beat = "-" if name == "open" else ("yes" if beats_open(m, fw["open"]) else "no")
        lines.append(f"{name.ljust(w)}  {_row(m):>21}  {_row(t) if t else '-':>21}  {d:9.2f}"
                     f"  {beat}")  # fmt: skip
    return "\n".join(lines)


def cmd_rehearse(args: argparse.Namespace) -> int:
    from twin.cli.commands import plant_opener
    from twin.experiments.jobs import compare_jobs, design, metrics_of, perturbed, run_all

    load0 = os.getloadavg()
    nominal = config_from_args(args)
    perturbs = perturbations(args)
    plant_cfg = perturbed(nominal, perturbs)
    # a controller's command reaches the board's regulator this much after the twin's sample
    delay_s = command_path_s(bool(args.on_board), args.tick_phase, nominal.sim.control_period_s)
    board_cfg = plant_cfg.with_overrides({"pneumatics.actuation": "board",
                                          "pneumatics.board_command_delay_s": delay_s})  # fmt: skip
    design_cfg = nominal
    if args.design in ("board", "rig"):  # rig: what an identification through the rig sees
        over = {
            "pneumatics.actuation": "board",
            "pneumatics.board_command_delay_s": delay_s if args.design == "rig" else 0.0,
        }
        design_cfg = nominal.with_overrides(over)
    if args.model:
        from controllers.arx_model import ArxModel

        model = ArxModel.load(args.model)
        _, zn = design(design_cfg, False, True, _progress)
    else:
        model, zn = design(design_cfg, True, True, _progress, variant=args.smc)
    extra = smc_variant(args)
    jobs = compare_jobs(board_cfg, model, zn, smc_extra=extra)
    if args.only:
        names = {j.label for j in jobs}
        want = ["open", *[n for n in args.only.split(",") if n and n != "open"]]
        bad = [n for n in want if n not in names]
        if bad:
            raise RigError(f"--only = {args.only!r}; allowed: a comma list of {sorted(names)}")
        jobs = [j for j in jobs if j.label in want]
    _progress(f"the twin with board actuation: {len(jobs)} deactuations")
    twin_metrics = metrics_of(run_all(jobs))
    folder = new_run_dir("rehearse", args.out)
    plant_toml = folder / "plant.toml"
    plant_toml.write_text(plant_cfg.with_overrides({"pneumatics.actuation": "ideal"}).to_toml())
    proc, port = _start_emulator(folder, plant_toml, args.firmware)
    _progress(f"twin emulate --firmware on {port}: {len(jobs)} deactuations through it")
    try:
        rig_args = argparse.Namespace(**{**vars(args), "rig": port, "live": False,
                                         "serve": False})  # fmt: skip
        opener = plant_opener(rig_args, folder, per_run_folder=True)
        # the board runs each controller (open loop: the host) with --on-board
        records = run_all(jobs, _progress, opener=opener, on_board=bool(args.on_board))
        fw_metrics = metrics_of(records)
    finally:
        summary = _stop_emulator(proc, folder)
    load1 = os.getloadavg()
    us = 1e6 / 16e6
    health = {
        "late_steps": summary.get("late_steps"),
        "slips": summary.get("slips"),
        "slipped_s": summary.get("slipped_s"),
        "board_per_wall": summary.get("board_per_wall"),
        "board_loop_worst_us": round(summary.get("loop_max_cycles", 0) * us),
        "regulator_tick_worst_us": round(summary.get("tick_max_cycles", 0) * us),
        "tx_frames_dropped": summary.get("tx_frames_dropped"),
        # the host's commands: from the sample to their first byte at the board [ms]
        "host_path_ms": None if args.on_board else host_path_ms(folder / "emulator.jsonl"),
        "load_average_1min": [round(load0[0], 2), round(load1[0], 2)],
        "cpus": os.cpu_count(),
    }
    # per run: the board's steps and those on an older step's CTRL_REF (None: the host ran it)
    board = {label: _board_counts(folder / label / "rig_status.json") for label in records}
    info = {"command": "rehearse", "on_board": bool(args.on_board), "design": args.design,
            "board_command_delay_s": delay_s,
            "pace": args.pace, "tick_phase": args.tick_phase,
            "perturb": [str(p) for p in (args.perturb or [])], "emulator": health,
            "firmware": fw_metrics, "twin_board_actuation": twin_metrics, "board": board,
            "run_folder": str(folder)}  # fmt: skip
    (folder / "rehearse.json").write_text(json.dumps(info, indent=2, default=str))
    if args.json:
        print_json(info)
    else:
        print(format_side_by_side(fw_metrics, twin_metrics))
        print(
            f"emulator: {health['late_steps']} late steps, {health['slips']} clock slips"
            f" ({health['slipped_s']} s), board loop worst {health['board_loop_worst_us']} us,"
            f" TX frames dropped {health['tx_frames_dropped']}; load average"
            f" {load0[0]:.2f} -> {load1[0]:.2f} on {os.cpu_count()} CPUs"
            + (
                "  (slips: this machine fell behind real time; rerun on a quiet one)"
                if health["slips"]
                else ""
            )
        )
        hp = health["host_path_ms"]
        if hp:
            sample_s = nominal.sensor.latency_s + nominal.pneumatics.board_sensor_line_s
            print(f"host commands at the board {hp['median']:.1f} ms (p10 {hp['p10']:.1f}, p90"
                  f" {hp['p90']:.1f}) after their sample; the twin's host rows: the sample"
                  f" {sample_s * 1e3:.1f} ms + the command"
                  f" {delay_s * 1e3:.2f} ms to the setpoint")  # fmt: skip
        print(f"run folder: {folder}")
    return 0


# The way of a command to the board's regulator after the board-actuated twin's sample (which
# already has the orientation line's 5.7 ms), measured in simavr while the regulator runs (its
# tick interrupts take most of the CPU, so the loop is slow): the loop acts on the line 2.5 ms
# after its last byte (the on-board step, then the TELEMETRY frame's first byte 2.0 ms after);
# a host adds that frame (52 bytes) and its SET_PRESSURES frame (20 bytes) at 115200 baud, 10
# bits a byte, its tick (F T), the frame's parse until the setpoint (1.4 ms after its last
# byte) and the emulator's 0.5 ms step once each way (0.25 ms each on average) [s].
BOARD_STEP_AFTER_LINE_S = 0.0025
HOST_FRAMES_S = (52 + 20) * 10 / 115200
HOST_BOARD_S = 0.0020 + 0.0014 + 2 * 0.00025


def command_path_s(on_board: bool, tick_phase: float, period_s: float) -> float:
    """``pneumatics.board_command_delay_s`` for a rehearsal [s]: the board's own step after the
    line (on the board), or the host's whole way (frames, its tick, the board's loop)."""
    if on_board:
        return BOARD_STEP_AFTER_LINE_S
    return HOST_FRAMES_S + HOST_BOARD_S + tick_phase * period_s


def host_path_ms(event_log: Path) -> dict[str, float] | None:
    """From the emulator's event log: the board time from each sample to the first byte of the
    host's SET_PRESSURES (20 bytes) that answers it (the first after the sample's TELEMETRY
    has gone out) [ms]: median, p10, p90; None without such commands."""
    import numpy as np

    try:
        ev = [json.loads(line) for line in event_log.read_text().splitlines()]
    except (OSError, ValueError):
        return None
    samples = np.array([e["us"] for e in ev if "sample" in e], dtype=float)
    tx = np.array([e["us"] for e in ev if "host_tx" in e], dtype=float)
    out = []
    for u in (e["us"] for e in ev if e.get("host_rx") == 20):
        sent = tx[tx < u]  # the board's bytes out before the command came in
        if sent.size == 0 or samples.size == 0:
            continue
        # the burst it answers: back over steps with bytes out (0.5 ms apart) to its start
        i = sent.size - 1
        while i > 0 and sent[i] - sent[i - 1] <= 500.0:
            i -= 1
        before = samples[samples < sent[i]]
        if before.size:
            out.append((u - before[-1]) / 1e3)
    if not out:
        return None
    p10, med, p90 = np.percentile(out, [10, 50, 90])
    return {"median": round(float(med), 2), "p10": round(float(p10), 2),
            "p90": round(float(p90), 2), "n": len(out)}  # fmt: skip


def _board_counts(path: Path) -> dict | None:
    """The on-board counts of one rig run's status file (RigPlant.summary), if any."""
    try:
        return json.loads(path.read_text()).get("summary", {}).get("on_board")
    except (OSError, ValueError):
        return None


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "rehearse",
        help="the rig rehearsed: compare through the firmware in simavr, beside the twin with"
        " board actuation",
        conflict_handler="resolve",
    )
    add_config_arguments(p)
    add_output_arguments(p)
    add_perturb_argument(p)
    add_smc_argument(p)
    from twin.cli.commands import add_on_board_arguments

    add_on_board_arguments(p)
    p.set_defaults(pace="board")  # the emulator may run behind real time (a loaded machine)
    p.add_argument("--firmware", metavar="ELF", default=None,
                   help="the image (default firmware/build/softtwin_rig_sensors.elf)")  # fmt: skip
    p.add_argument(
        "--design",
        choices=("nominal", "board", "rig"),
        default="nominal",
        help="design the controllers (ARX model, ZN) on the nominal twin, on the nominal twin"
        " with board actuation (the board's regulator and timing), or (rig) with board"
        " actuation and the rehearsal's command path as well (the host's frames and tick, or"
        " the board's step): what an identification through the rig would see",
    )
    p.add_argument(
        "--model", metavar="ARX.json", help="ARX model for the SMC (default: on the design twin)"
    )
    p.add_argument(
        "--only",
        metavar="LABELS",
        default=None,
        help="run only these of compare's controllers (comma list, e.g. smc_b25,smc_b20; open"
        " loop always runs: it is the bar)",
    )
    p.add_argument("--gain-ratio", type=float, default=None, help=argparse.SUPPRESS)
    p.set_defaults(handler=cmd_rehearse)
