"""softtwin: a MuJoCo digital twin of a pneumatic six-chamber soft parallel robot.

Subpackages: ``twin.ident`` (ARX identification), ``twin.rig`` (serial rig and virtual rig).
``twin.viz`` (with ``viz_blueprint``, ``viz_viewer``, ``viz_bench``) is the only layer that talks
to Rerun. Controllers live in the numpy-only ``controllers`` package.
"""

__version__ = "0.1.0"
