"""The board's side of the rig, for the virtual rig: the firmware's state machine mirrored, its
regulator and on-board controller, the emulator on a pty, the real firmware in simavr.

May import: ``twin.rig`` (``RigError``, ``realtime``), ``twin.rig.protocol``, ``twin.plant`` and
``twin.physics`` (the twin behind the emulator). Never ``twin.rig.host``.
"""
