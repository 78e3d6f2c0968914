"""Reference trajectories for multirotor flights: figure-8, hover, straight lines through waypoints.

Pure numpy (no I/O, no asyncio, no MAVLink). Every trajectory has ``sample(t) -> TrajectorySample`` (position,
velocity and acceleration with analytic derivatives, yaw and yaw rate, at any time or array of times),
``duration_s``, ``peak_speed_m_s`` and ``peak_acceleration_m_s2``. Coordinates are in the trajectory's
``frame``, NED by default (as MAVLink's LOCAL_NED).

Examples
--------
>>> from trajectories import Figure8
>>> f8 = Figure8.from_mean_speed(mean_speed_m_s=0.5, amplitude_x_m=0.4, laps=3)
>>> f8.peak_speed_m_s < 1.0
True
"""

from ._base import FRAMES, Frame, Trajectory, TrajectorySample
from ._figure8 import Figure8, gerono_arc_length
from ._segments import Hover, Waypoints, line
from ._timewarp import smooth_step, warp

__all__ = [
    "FRAMES",
    "Figure8",
    "Frame",
    "Hover",
    "Trajectory",
    "TrajectorySample",
    "Waypoints",
    "gerono_arc_length",
    "line",
    "smooth_step",
    "warp",
]
