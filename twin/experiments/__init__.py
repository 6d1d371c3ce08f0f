"""Experiments: plant + controller + schedule + recorder, plant-agnostic (the twin or the rig).

What it is: the episode loop and the runs built on it (``episode``: deactuation, the recorder and
the controller step; ``trajectory``: figure 9; ``identification``: schedule playback and the
default ARX model; ``tuning``: Ziegler-Nichols by experiment; ``jobs``: the compare and sweep
jobs), controller design as explicit objects (``design.ControllerDesign``), the metrics and the
run record (``metrics``, ``runlog``). No argparse, no printing, no matplotlib, no Rerun.

May import: numpy, ``controllers``, ``twin.plant``, ``twin.physics`` and ``twin.ident``.
Never ``twin.cli``, ``twin.figures``, ``twin.viz`` or ``twin.rig``.
"""
