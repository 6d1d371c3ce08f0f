"""Rig mode: the serial protocol, the host driver and plant, the virtual rig (emulator).

Layers, bottom up: ``transport`` (port), ``framing`` (COBS, 0x00 delimited), ``codec`` (messages,
CRC-16, sequence numbers), ``driver`` (engineering units), ``plant`` (``RigPlant``). ``safety``
mirrors the firmware's state machine (``firmware/softtwin_rig/rig_core.cpp``) for the emulator.

May import: numpy, pyserial, ``twin.plant``, ``twin.physics`` (the twin behind the emulator) and
``twin.experiments.runlog`` (the CSV columns of the streamed log). Never ``twin.cli``.
"""

from twin.plant import PlantError


class RigError(PlantError):
    """A rig that cannot be reached or used; the message names the port."""


__all__ = ["RigError"]
