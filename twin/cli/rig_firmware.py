"""``twin emulate --firmware [ELF]``: the built firmware in simavr as the virtual rig.

The board configuration (watchdog, limits, fitted chambers, protocol version) is compiled into
the image, so the flags that set it for the Python virtual rig must keep their defaults here;
``--pressure-sensors`` picks the image (all: ``softtwin_rig_sensors.elf``, none: the sketch as
flashed, ``softtwin_rig.elf``). Host-link fault injection acts on the Python rig's frames and is
refused too: the firmware's bytes go out unchanged.
"""

from __future__ import annotations

import argparse
import signal
from collections.abc import Callable
from pathlib import Path

from twin.plant import Plant
from twin.rig import RigError
from twin.rig.protocol import codec

AUTO = "auto"


def _fixed(args: argparse.Namespace) -> list[tuple[str, object, object]]:
    """(flag, value given, the value the image has) of every board setting."""
    d = codec.Caps()
    return [
        ("--chambers-fitted", args.chambers_fitted, 0x3F),
        ("--angle-limit-deg", args.angle_limit_deg, d.angle_limit_cdeg / 100),
        ("--max-pressure-kpa", args.max_pressure_kpa, d.max_pressure_dapa / 100),
        ("--pressure-band-kpa", args.pressure_band_kpa, d.pressure_band_dapa / 100),
        ("--watchdog-ms", args.watchdog_ms, d.watchdog_ms),
        ("--link-timeout-ms", args.link_timeout_ms, d.link_timeout_ms),
        ("--protocol-version", args.protocol_version, codec.PROTOCOL_VERSION),
        ("--regulator", args.regulator, "firmware"),
        ("--boot-delay-s", args.boot_delay_s, 0.0),
        ("--garbage", args.garbage, 0.0),
        ("--drop-frames", args.drop_frames, 0.0),
        ("--split-frames", args.split_frames, 0.0),
    ]


def firmware_image(args: argparse.Namespace) -> Path:
    """The .elf to run; raises :class:`RigError` (one line) for a flag the image fixes."""
    from twin.rig.board.firmware_sim import IMAGE, IMAGE_SENSORS

    for flag, value, image in _fixed(args):
        if value != image:
            raise RigError(f"{flag} = {value} with --firmware; allowed: {image} (set in the"
                           " firmware image; rebuild it to change)")  # fmt: skip
    if args.firmware != AUTO:
        if args.pressure_sensors != 0x3F:
            raise RigError(f"--pressure-sensors = {args.pressure_sensors:#x} with --firmware ELF;"
                           " allowed: all (the image decides which sensors it reads)")  # fmt: skip
        return Path(args.firmware)
    if args.pressure_sensors == 0x3F:
        return IMAGE_SENSORS
    if args.pressure_sensors == 0:
        return IMAGE
    raise RigError(f"--pressure-sensors = {args.pressure_sensors:#x} with --firmware; allowed:"
                   " all or none (the two images firmware/build.sh builds)")  # fmt: skip


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt  # the loop ends its step, reports, releases the board


def run_firmware_emulate(
    args: argparse.Namespace,
    config: Callable[[argparse.Namespace], object],
    plant_factory: Callable[[], Plant] | None = None,
) -> int:
    """Serve the firmware on a pty until the duration, a disconnect or SIGINT / SIGTERM (which
    raise KeyboardInterrupt); raises :class:`RigError` for a bad flag (``run_emulate`` says it)."""
    from twin.rig.board.emulator import resolve_plant_factory
    from twin.rig.board.firmware_emulator import emulate_firmware

    # SIGINT too: a shell's background job inherits it ignored, and Python then keeps it so
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)
    elf = firmware_image(args)
    cfg = config(args)
    factory = plant_factory or resolve_plant_factory(args.plant, args.plant_config, board_tick=True)
    return emulate_firmware(factory, cfg, elf)  # type: ignore[arg-type]
