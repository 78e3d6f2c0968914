"""What the vehicle accepts from a setpoint: the velocity, yaw-rate and position limits."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rrlqr.validation import as_positive_scalar

__all__ = ["Limits"]


@dataclass(frozen=True)
class Limits:
    """What the vehicle accepts from a setpoint; larger values are clamped to these and counted.

    Attributes
    ----------
    horizontal_m_s : float
        Largest horizontal speed (norm of north and east velocity), m/s.
    vertical_m_s : float
        Largest vertical speed, up or down, m/s.
    yaw_rate_rad_s : float
        Largest yaw rate, rad/s.
    position_m : float
        Largest distance of a position setpoint from the origin along each axis, m.
    """

    horizontal_m_s: float = 12.0
    vertical_m_s: float = 5.0
    yaw_rate_rad_s: float = 3.0
    position_m: float = 10_000.0

    def __post_init__(self) -> None:
        for name in ("horizontal_m_s", "vertical_m_s", "yaw_rate_rad_s", "position_m"):
            as_positive_scalar(f"limits.{name}", getattr(self, name))

    def clamp(self, sp: np.ndarray) -> np.ndarray:
        """A copy of the velocity setpoint ``sp`` (4,) (vn, ve, vd m/s, yaw rate rad/s) within the limits.

        The horizontal speed is scaled down to its limit (direction kept); the vertical speed and the yaw
        rate are clipped.
        """
        return np.array(self.clamp_values(np.asarray(sp, dtype=float).tolist()))

    def clamp_values(self, sp: list[float]) -> list[float]:
        """:meth:`clamp` on four plain numbers (the same arithmetic), as a new list."""
        vn, ve, vd, rate = sp
        h = math.hypot(vn, ve)
        if h > self.horizontal_m_s:
            scale = self.horizontal_m_s / h
            vn, ve = vn * scale, ve * scale
        return [vn, ve, min(max(vd, -self.vertical_m_s), self.vertical_m_s),
                min(max(rate, -self.yaw_rate_rad_s), self.yaw_rate_rad_s)]
