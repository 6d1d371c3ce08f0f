"""Rig mode in three rooms: what goes over the wire, the host's side of it, the board's side.

- ``twin.rig.protocol``: the bytes both sides agree on: ``framing`` (COBS, 0x00 delimited),
  ``codec`` (messages, CRC-16, sequence numbers), ``image`` (the controller parameter image of
  protocol v2).
- ``twin.rig.host``: the computer's side: ``transport`` (port), ``driver`` (engineering units),
  ``plant`` (``RigPlant``), ``session`` (crash-safe runs, the streamed log), ``onboard`` (the
  controller on the board as a capability of the rig plant).
- ``twin.rig.board``: the board's side, mirrored for the virtual rig: ``core`` (the firmware's
  state machine, ``firmware/softtwin_rig/rig_core.cpp``), ``onboard`` (its protocol-v2 part),
  ``regulator``, ``c_controller`` (the firmware's ``controller.c`` via ctypes), ``emulator`` and
  ``firmware_emulator`` / ``firmware_sim`` (the real firmware in simavr).
- here: ``RigError`` and ``realtime`` (what a 50 Hz loop asks of the OS), shared by host and
  board.

May import: numpy, pyserial, ``twin.plant``. The rooms' own rules are in
``tests/test_architecture.py``: protocol imports neither host nor board, host and board import
protocol and never each other. Never ``twin.cli``.
"""

from twin.plant import PlantError


class RigError(PlantError):
    """A rig that cannot be reached or used; the message names the port."""


__all__ = ["RigError"]
