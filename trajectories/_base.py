"""What every trajectory returns: :class:`TrajectorySample`, and the :class:`Trajectory` protocol.

Coordinates are those of the trajectory's ``frame``: ``"ned"`` (north, east, down; yaw clockwise from north,
as MAVLink's LOCAL_NED) or ``"enu"`` (east, north, up; yaw counter-clockwise from east).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol, runtime_checkable

import numpy as np

__all__ = ["FRAMES", "Frame", "Trajectory", "TrajectorySample"]

Frame = Literal["ned", "enu"]
FRAMES: tuple[str, ...] = ("ned", "enu")


@dataclass(frozen=True, eq=False)
class TrajectorySample:
    """A trajectory evaluated at times ``t`` of shape ``(...)`` (a scalar time gives shape ``()``).

    Attributes
    ----------
    time_s : (...) ndarray
        Evaluation times, s.
    position_m : (..., 3) ndarray
        Position in ``frame``, m.
    velocity_m_s : (..., 3) ndarray
        Time derivative of ``position_m``, m/s.
    acceleration_m_s2 : (..., 3) ndarray
        Second time derivative of ``position_m``, m/s^2.
    yaw_rad : (...) ndarray
        Heading in ``frame``'s convention, rad (continuous, not wrapped).
    yaw_rate_rad_s : (...) ndarray
        Time derivative of ``yaw_rad``, rad/s.
    frame : {"ned", "enu"}
    """

    time_s: np.ndarray
    position_m: np.ndarray
    velocity_m_s: np.ndarray
    acceleration_m_s2: np.ndarray
    yaw_rad: np.ndarray
    yaw_rate_rad_s: np.ndarray
    frame: str


@runtime_checkable
class Trajectory(Protocol):
    """The interface shared by :class:`~trajectories.Figure8`, :class:`~trajectories.Hover` and
    :class:`~trajectories.Waypoints`.

    ``sample(t)`` accepts any time, also before 0 (the start is held) and after ``duration_s`` (the end is
    held).
    """

    frame: str

    @property
    def duration_s(self) -> float:
        """Time from the start to the end of the motion, s."""
        ...

    @property
    def peak_speed_m_s(self) -> float:
        """Largest speed ``|velocity_m_s|`` over the trajectory, m/s."""
        ...

    @property
    def peak_acceleration_m_s2(self) -> float:
        """Largest ``|acceleration_m_s2|`` over the trajectory, m/s^2."""
        ...

    def sample(self, t: float | np.ndarray) -> TrajectorySample:
        """Evaluate at times ``t`` (s), scalar or array of shape ``(...)``."""
        ...


def check_frame(frame: str) -> str:
    """Return ``frame`` if it is one of :data:`FRAMES`, else raise ``ValueError``."""
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {', '.join(FRAMES)}, got {frame!r}")
    return frame


def check_finite(name: str, value: float, *, positive: bool = False, nonnegative: bool = False) -> float:
    """``float(value)``, finite (and ``> 0`` or ``>= 0`` if asked), else ``ValueError`` naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    if positive and v <= 0:
        raise ValueError(f"{name} must be > 0, got {v}")
    if nonnegative and v < 0:
        raise ValueError(f"{name} must be >= 0, got {v}")
    return v


def check_vector(name: str, value: object, size: int) -> np.ndarray:
    """A finite float vector of length ``size`` (read-only copy), else ``ValueError`` naming ``name``."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {size} numbers, got {value!r}") from None
    if a.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    a.flags.writeable = False
    return a


def as_times(t: float | np.ndarray) -> np.ndarray:
    """Times as a float array of any shape; ``ValueError`` if not finite."""
    a = np.asarray(t, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError("t must be finite")
    return a
