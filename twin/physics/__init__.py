"""The physics of the twin: config (fields, sections), body model (MJCF builder), pneumatics
(Python reference and the compiled gas loop), sensor link, the MuJoCo plant, continuum beam and
elastica references and the model report.

May import: numpy, scipy, mujoco, ``twin.plant`` (the plant interface) and itself. Never the
experiments, the command line, the figures, the Rerun layer or the rig.
"""
