"""softtwin: a MuJoCo digital twin of a pneumatic six-chamber soft parallel robot.

Packages, bottom up (docs/architecture.md): ``twin.plant`` (the plant interface), ``twin.physics``
(the MuJoCo twin), ``twin.ident`` (ARX identification), ``twin.rig`` (serial rig, virtual rig),
``twin.experiments`` (episodes, design, metrics, run records), ``twin.figures`` (matplotlib),
``twin.viz`` (Rerun) and ``twin.cli`` (the ``twin`` command, the only one that parses arguments or
prints). Controllers live in the numpy-only ``controllers`` package at the top level.
"""

__version__ = "0.1.0"
