"""The host's side of the rig: the serial port, the driver, ``RigPlant`` and crash-safe sessions.

May import: ``twin.rig`` (``RigError``, ``realtime``), ``twin.rig.protocol``, ``twin.plant`` and
``twin.experiments.runlog`` (the CSV columns of the streamed log). Never ``twin.rig.board``.
"""
