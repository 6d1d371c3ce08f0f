"""softtwin controllers: numpy-only, so the same code runs on the twin, the rig and a microcontroller port.

Nothing in this package may import mujoco, serial or rerun (a test guards this).
"""
