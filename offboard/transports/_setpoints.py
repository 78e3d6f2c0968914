"""What a transport carries to the vehicle: velocity setpoints and position targets, local NED.

The controllers make them (:mod:`offboard.flight`), the transports send them
(SET_POSITION_TARGET_LOCAL_NED), the flight log writes them. Headings are wrapped to [-pi, pi) with
:func:`wrap_angle`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["PositionTargetNed", "VelocitySetpointNed", "wrap_angle"]


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap an angle (rad) to [-pi, pi): an array for an array, a float for a Python float."""
    if type(a) is float:  # the same arithmetic on one number, without making an array of it
        return (a + math.pi) % (2.0 * math.pi) - math.pi
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class VelocitySetpointNed:
    """A velocity setpoint in the local NED frame, as SET_POSITION_TARGET_LOCAL_NED carries it."""

    north_m_s: float
    east_m_s: float
    down_m_s: float
    yaw_rate_rad_s: float

    @classmethod
    def zero(cls) -> VelocitySetpointNed:
        """Zero velocity and yaw rate (what a hover command sends)."""
        return cls(0.0, 0.0, 0.0, 0.0)

    def as_array(self) -> np.ndarray:
        """``(4,)`` array (north, east, down m/s, yaw rate rad/s)."""
        return np.array([self.north_m_s, self.east_m_s, self.down_m_s, self.yaw_rate_rad_s])

    def is_finite(self) -> bool:
        """True when every field is finite."""
        return all(math.isfinite(v) for v in (self.north_m_s, self.east_m_s, self.down_m_s,
                                               self.yaw_rate_rad_s))


@dataclass(frozen=True)
class PositionTargetNed:
    """A position setpoint with velocity and acceleration feed-forward and an absolute yaw, local NED.

    What SET_POSITION_TARGET_LOCAL_NED carries when the autopilot's own position controller is to track a
    trajectory (PX4: position, velocity and acceleration used, yaw absolute, yaw rate ignored). The velocity
    fields carry the same names as :class:`VelocitySetpointNed` (they are the feed-forward velocity), so a
    flight log writes either kind the same way.

    Attributes
    ----------
    north_m, east_m, down_m : float
        Position, m.
    north_m_s, east_m_s, down_m_s : float
        Velocity feed-forward, m/s.
    north_m_s2, east_m_s2, down_m_s2 : float
        Acceleration feed-forward, m/s^2.
    yaw_rad : float
        Heading, rad (clockwise from north).
    yaw_rate_rad_s : float
        The reference's yaw rate, rad/s (logged; not sent, the yaw is absolute).
    """

    north_m: float
    east_m: float
    down_m: float
    north_m_s: float
    east_m_s: float
    down_m_s: float
    north_m_s2: float
    east_m_s2: float
    down_m_s2: float
    yaw_rad: float
    yaw_rate_rad_s: float

    def is_finite(self) -> bool:
        """True when every field is finite."""
        return all(math.isfinite(v) for v in self.__dict__.values())

    def as_array(self) -> np.ndarray:
        """``(4,)`` array of the velocity feed-forward (north, east, down m/s) and the yaw rate (rad/s), the
        fields a flight log keeps of any setpoint."""
        return np.array([self.north_m_s, self.east_m_s, self.down_m_s, self.yaw_rate_rad_s])
