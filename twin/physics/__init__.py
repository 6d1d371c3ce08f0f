"""The physics of the twin: config, body model (MJCF builder), pneumatics, sensor link, the MuJoCo
plant, continuum beam references and the model report.

May import: numpy, scipy, mujoco, ``twin.plant`` (the plant interface) and itself. Never the
experiments, the command line, the figures, the Rerun layer or the rig.
"""
