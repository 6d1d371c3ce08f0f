"""softtwin: a MuJoCo digital twin of a pneumatic six-chamber soft parallel robot.

Subpackages: ``twin.ident`` (ARX identification), ``twin.rig`` (serial rig and virtual rig).
``twin.viz`` is the only module that imports Rerun (``viz_geometry``, ``viz_viewer`` and
``viz_bench`` around it do not). Controllers live in the numpy-only ``controllers`` package.
"""

__version__ = "0.1.0"
