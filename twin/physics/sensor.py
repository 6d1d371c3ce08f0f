"""The orientation sensor on the top plate and the Bluetooth link that carries its samples.

The bending angle is the tilt of the plate's normal from vertical (equal to the top surface's angle
to horizontal) and the bending direction is the azimuth that normal leans toward. The link adds
a bias, white noise, a latency (samples are ``latency_s`` old when read) and dropped samples
(the last good sample is held and flagged stale).
"""

from __future__ import annotations

import math

import numpy as np

from twin.physics.config import SensorConfig


def tilt_from_quat(q_wxyz: np.ndarray) -> tuple[float, float]:
    """(bending angle [rad] in [0, pi], direction [rad] in [-pi, pi)) of a frame's z axis."""
    w, x, y, z = (float(v) for v in q_wxyz)
    # third column of the rotation matrix: the plate normal in world coordinates
    nx = 2.0 * (x * z + w * y)
    ny = 2.0 * (y * z - w * x)
    nz = 1.0 - 2.0 * (x * x + y * y)
    angle = math.atan2(math.hypot(nx, ny), nz)
    direction = math.atan2(ny, nx) if angle > 0.0 else 0.0
    if direction >= math.pi:
        direction -= 2.0 * math.pi
    return angle, direction


class SensorLink:
    """Turns true plate orientations into the samples a controller sees."""

    def __init__(self, cfg: SensorConfig) -> None:
        self.cfg = cfg
        self.rng = np.random.default_rng(cfg.seed)
        self._last: tuple[float, float] | None = None
        self._last_t = 0.0

    def reset(self) -> None:
        self.rng = np.random.default_rng(self.cfg.seed)
        self._last = None
        self._last_t = 0.0

    def sample(
        self, t_taken: float, t_read: float, q_wxyz: np.ndarray
    ) -> tuple[float, float, bool, float]:
        """(angle, direction, fresh, age [s]) of a sample taken at t_taken, read at t_read."""
        angle, direction = tilt_from_quat(q_wxyz)
        return self.sample_tilt(t_taken, t_read, angle, direction)

    def sample_tilt(
        self, t_taken: float, t_read: float, angle: float, direction: float
    ) -> tuple[float, float, bool, float]:
        """``sample`` from the true tilt (angle, direction) [rad] of the plate."""
        cfg = self.cfg
        if cfg.noise_std_rad > 0 or cfg.bias_rad != 0:
            angle = abs(
                angle + cfg.bias_rad + cfg.noise_std_rad * float(self.rng.standard_normal())
            )
        dropped = cfg.drop_probability > 0 and float(self.rng.random()) < cfg.drop_probability
        if dropped and self._last is not None:
            return self._last[0], self._last[1], False, t_read - self._last_t
        self._last = (angle, direction)
        self._last_t = t_taken
        return angle, direction, True, t_read - t_taken
