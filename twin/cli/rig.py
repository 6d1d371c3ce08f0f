"""Command-line glue of the rig: ``twin emulate`` and the plant of ``--rig PORT``.

``twin.cli.main`` registers ``emulate`` here (:func:`register_emulate`); ``twin.cli.commands``
opens the rig of ``simulate --rig PORT`` (and compare, trajectory, identify) with
:func:`open_rig_plant`.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from twin.cli.args import bounded_int
from twin.plant import Plant
from twin.rig import RigError
from twin.rig.board.emulator import EmulatorConfig, emulate, resolve_plant_factory
from twin.rig.board.regulator import TAU_MAX_US, RegulatorConfig
from twin.rig.protocol import codec


def _mask(text: str) -> int:
    t = text.strip().lower()
    if t in ("none", "no", "0"):
        return 0
    if t in ("all", "yes"):
        return 0x3F
    try:
        v = int(t, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"chamber mask = {text!r}; allowed: none, all or an integer 0..0x3f"
        ) from None
    if not 0 <= v <= 0x3F:
        raise argparse.ArgumentTypeError(f"chamber mask = {text!r}; allowed: 0..0x3f")
    return v


def _prob(text: str) -> float:
    v = float(text)
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"probability = {text}; allowed: 0..1")
    return v


def add_emulate_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``twin emulate`` (the virtual rig)."""
    d = codec.Caps()
    g = parser.add_argument_group("virtual rig")
    g.add_argument("--plant", default="twin", help="twin (MuJoCo twin) or MODULE:CALLABLE")
    g.add_argument(
        "--firmware",
        nargs="?",
        const="auto",
        default=None,
        metavar="ELF",
        help="run the built firmware (default firmware/build/softtwin_rig_sensors.elf) in simavr"
        " as the board, the plant behind its pins and sensor UART",
    )
    g.add_argument(
        "--plant-config",
        default=None,
        help="config passed to the plant factory (default: none, the paper preset)",
    )
    g.add_argument(
        "--chambers-fitted",
        type=_mask,
        default=d.chambers_fitted,
        metavar="MASK",
        help="chambers with a valve fitted: none, all or a bit mask",
    )
    g.add_argument(
        "--pressure-sensors",
        type=_mask,
        default=0x3F,
        metavar="MASK",
        help="chambers with a pressure sensor: none, all or a bit mask (default all: the"
        " controllers command pressures)",
    )
    g.add_argument(
        "--angle-limit-deg",
        type=float,
        default=d.angle_limit_cdeg / 100,
        help="firmware trip: exhaust all above this bending angle [deg]",
    )
    g.add_argument(
        "--max-pressure-kpa",
        type=float,
        default=d.max_pressure_dapa / 100,
        help="firmware trip: exhaust a chamber above this gauge pressure [kPa]",
    )
    g.add_argument(
        "--pressure-band-kpa",
        type=float,
        default=d.pressure_band_dapa / 100,
        help="half-width of the on-board pressure regulator's hold band [kPa]",
    )
    g.add_argument(
        "--regulator",
        choices=("firmware", "twin"),
        default="firmware",
        help="who realises SET_PRESSURES: the board's predictive regulator (firmware, default)"
        " or the twin's own (twin)",
    )
    r = RegulatorConfig()
    for flag, default, what in (
        ("--valve-dead-time-ms", r.dead_time_us, "valve dead time, command to flow"),
        ("--valve-fill-time-ms", r.fill_time_us, "linearised inflation time constant"),
        ("--valve-vent-time-ms", r.vent_time_us, "linearised exhaust time constant"),
    ):
        what = f"board regulator's model: {what} [ms] (default {default / 1e3:g})"
        g.add_argument(flag, type=float, default=default / 1e3, help=what)
    g.add_argument(
        "--supply-kpa",
        type=float,
        default=r.supply_dapa / 100,
        help="board regulator's model: supply gauge pressure [kPa]",
    )
    g.add_argument(
        "--no-realtime",
        action="store_true",
        help="do not ask for SCHED_FIFO / nice, locked memory and a frozen GC",
    )
    g.add_argument(
        "--watchdog-ms",
        type=bounded_int(1, 65535),  # uint16 in the board's CAPS
        default=d.watchdog_ms,
        help="exhaust all this long after the last valid command [ms]",
    )
    g.add_argument(
        "--link-timeout-ms",
        type=bounded_int(1, 65535),  # uint16 in the board's CAPS
        default=d.link_timeout_ms,
        help="sensor link declared lost after this long without a sample [ms]",
    )
    g.add_argument(
        "--protocol-version",
        type=int,
        default=codec.PROTOCOL_VERSION,
        help="version to announce (to test a host against an old/new firmware)",
    )
    f = parser.add_argument_group("sensor link and fault injection")
    f.add_argument(
        "--sensor-latency-ms", type=float, default=0.0, help="age of each angle sample [ms]"
    )
    f.add_argument(
        "--sensor-jitter-ms", type=float, default=0.0, help="random extra sample age [ms]"
    )
    f.add_argument(
        "--sensor-drop", type=_prob, default=0.0, metavar="P", help="probability a sample is lost"
    )
    f.add_argument(
        "--sensor-stop-after-s",
        type=float,
        default=None,
        help="the sensor goes silent after this long [s] (default: never)",
    )
    f.add_argument(
        "--garbage", type=_prob, default=0.0, metavar="P", help="probability of a garbage byte"
    )
    f.add_argument(
        "--drop-frames", type=_prob, default=0.0, metavar="P", help="probability a frame is lost"
    )
    f.add_argument(
        "--split-frames",
        type=_prob,
        default=0.0,
        metavar="P",
        help="probability a frame is written in two pieces",
    )
    f.add_argument(
        "--disconnect-after-s",
        type=float,
        default=None,
        help="drop the link after this long [s] (default: never)",
    )
    f.add_argument(
        "--boot-delay-s",
        type=float,
        default=0.0,
        help="act like a Mega's bootloader for this long after start",
    )
    f.add_argument(
        "--duration-s", type=float, default=None, help="stop after this long [s] (default: Ctrl-C)"
    )
    f.add_argument("--seed", type=int, default=0, help="seed of the fault injection")
    f.add_argument("--event-log", default=None, help="append JSON lines of commands and trips")


INT16_MAX, UINT16_MAX = 32767, 65535


def _board_units(name: str, value: float, scale: float, lo: int, hi: int, unit: str = "") -> int:
    """``round(value * scale)``, the board's integer for a flag given in edge units, checked
    against lo..hi (board units); a non-finite value is out of range."""
    v = round(value * scale) if math.isfinite(value) else lo - 1
    if not lo <= v <= hi:
        raise RigError(f"{name} = {value}; allowed: {lo / scale:g}..{hi / scale:g}{unit}")
    return v


def emulator_config(args: argparse.Namespace) -> EmulatorConfig:
    make = codec.caps_v2 if args.protocol_version >= 2 else codec.Caps
    caps = make(
        protocol_version=args.protocol_version,
        chambers_fitted=args.chambers_fitted,
        pressure_fitted=args.pressure_sensors,
        watchdog_ms=args.watchdog_ms,
        link_timeout_ms=args.link_timeout_ms,
        angle_limit_cdeg=_board_units("--angle-limit-deg", args.angle_limit_deg, 100, 0, INT16_MAX),
        max_pressure_dapa=_board_units(
            "--max-pressure-kpa", args.max_pressure_kpa, 100, 0, INT16_MAX
        ),
        pressure_band_dapa=_board_units(
            "--pressure-band-kpa", args.pressure_band_kpa, 100, 0, INT16_MAX
        ),
    )
    return EmulatorConfig(
        caps=caps,
        sensor_latency_s=args.sensor_latency_ms * 1e-3,
        sensor_jitter_s=args.sensor_jitter_ms * 1e-3,
        sensor_drop=args.sensor_drop,
        sensor_stop_after_s=args.sensor_stop_after_s,
        garbage=args.garbage,
        drop_frames=args.drop_frames,
        split_frames=args.split_frames,
        disconnect_after_s=args.disconnect_after_s,
        boot_delay_s=args.boot_delay_s,
        duration_s=args.duration_s,
        seed=args.seed,
        event_log=args.event_log,
        regulator=args.regulator,
        valve_model=RegulatorConfig(
            dead_time_us=_board_units(
                "--valve-dead-time-ms", args.valve_dead_time_ms, 1e3, 0, UINT16_MAX, " ms"
            ),
            fill_time_us=_board_units(
                "--valve-fill-time-ms", args.valve_fill_time_ms, 1e3, 1, TAU_MAX_US, " ms"
            ),
            vent_time_us=_board_units(
                "--valve-vent-time-ms", args.valve_vent_time_ms, 1e3, 1, TAU_MAX_US, " ms"
            ),
            supply_dapa=_board_units("--supply-kpa", args.supply_kpa, 100, 1, INT16_MAX),
        ),
        realtime=not args.no_realtime,
    )


def _with_controller_check(cfg: EmulatorConfig) -> EmulatorConfig:
    """A v2 virtual board announces the controller on board only if it can run the firmware's
    controller.c here (a C compiler and the source tree); else capabilities 0 and one line."""
    import dataclasses

    if cfg.caps.protocol_version < 2 or not cfg.caps.capabilities:
        return cfg
    from twin.rig.board.c_controller import load_library

    try:
        load_library()
    except RigError as exc:
        print(f"twin emulate: no controller on board ({exc})", file=sys.stderr)
        return dataclasses.replace(cfg, caps=dataclasses.replace(cfg.caps, capabilities=0))
    return cfg


def run_emulate(args: argparse.Namespace, plant_factory: Callable[[], Plant] | None = None) -> int:
    """``twin emulate``: print the pty path on stdout, serve until Ctrl-C; returns exit code."""
    try:
        if args.firmware is not None:
            from twin.cli.rig_firmware import run_firmware_emulate

            return run_firmware_emulate(args, emulator_config, plant_factory)
        cfg = _with_controller_check(emulator_config(args))
        factory = plant_factory or resolve_plant_factory(
            args.plant, args.plant_config, args.regulator
        )
        return emulate(factory, cfg)
    except RigError as exc:
        print(f"twin emulate: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0


def open_rig_plant(
    port: str,
    log_dir: str | Path | None = None,
    chamber: int = 0,
    release_index: int = 0,
    **options: Any,
) -> Any:
    """``twin simulate --rig PORT``: a connected, handshaken :class:`RigPlant`.

    With ``log_dir``, every sample is appended to ``log_dir/rig_stream.csv`` (``timeseries.csv``
    columns) as it is taken and ``log_dir/rig_status.json`` ends as completed, or aborted with the
    reason if ``plant.close()`` runs while an exception propagates (Ctrl-C, lost cable, fault).
    ``options`` go to :class:`twin.rig.host.plant.RigPlant` (``max_missing``, ``inflate_time_s``,
    ``handshake_timeout_s``, ...). Raises :class:`RigError` (one line naming the port).
    """
    from twin.rig.host.plant import RigPlant
    from twin.rig.host.session import StreamingCsvLog

    plant = RigPlant(port, **options)
    if log_dir is not None:
        plant.log = StreamingCsvLog(
            log_dir, dt_s=plant.control_period_s, chamber=chamber, release_index=release_index,
            csv_name="rig_stream.csv",
            status_name="rig_status.json", meta={"plant": f"rig {port}", **_info(plant)},
        )  # fmt: skip
    return plant


def _info(plant: Any) -> dict[str, Any]:
    i = plant.info
    return {"firmware": i.firmware_version, "protocol": i.protocol_version,
            "pressure_fitted": i.pressure_fitted, "chambers_fitted": i.chambers_fitted}  # fmt: skip


def register_emulate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("emulate", help="virtual rig on a pseudo-terminal, the twin behind it")
    add_emulate_arguments(p)
    p.set_defaults(handler=run_emulate)


__all__ = ["add_emulate_arguments", "open_rig_plant", "register_emulate", "run_emulate"]
