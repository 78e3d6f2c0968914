"""Hover and straight-line motions between waypoints.

Each segment of :class:`Waypoints` follows the straight line between two waypoints with the quintic
smooth-step profile ``p(t) = p_i + (p_{i+1} - p_i) r((t - t_i) / T_i)``, so it starts and ends at rest with
zero acceleration; yaw is interpolated with the same profile. A segment's duration is the shortest that
keeps its peak speed ``1.875 d / T`` within ``max_speed_m_s`` and its peak yaw rate ``1.875 |dpsi| / T``
within ``max_yaw_rate_rad_s``; its peak acceleration is ``(10 / sqrt 3) d / T^2``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._base import TrajectorySample, as_times, check_finite, check_frame, check_vector
from ._timewarp import smooth_step

__all__ = ["Hover", "Waypoints", "line"]

_PEAK_RATE = 1.875  # max of r'(tau)
_PEAK_ACC = 10.0 / np.sqrt(3.0)  # max of |r''(tau)|


@dataclass(frozen=True, eq=False, kw_only=True)
class Hover:
    """Hold a position and heading.

    Parameters
    ----------
    position_m : (3,) float
        Position in ``frame``, m (NED default: ``(0, 0, -1)`` is 1 m above the origin).
    duration_s : float
        How long to hold, s (``>= 0``).
    yaw_rad : float
        Heading, rad.
    frame : {"ned", "enu"}

    Examples
    --------
    >>> Hover(position_m=(0.0, 0.0, -2.0), duration_s=5.0).sample(1.0).position_m.tolist()
    [0.0, 0.0, -2.0]
    """

    position_m: tuple[float, float, float] | np.ndarray = (0.0, 0.0, -1.0)
    duration_s: float = 10.0
    yaw_rad: float = 0.0
    frame: str = "ned"

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_m", check_vector("position_m", self.position_m, 3))
        object.__setattr__(self, "duration_s", check_finite("duration_s", self.duration_s, nonnegative=True))
        object.__setattr__(self, "yaw_rad", check_finite("yaw_rad", self.yaw_rad))
        check_frame(self.frame)

    @property
    def peak_speed_m_s(self) -> float:
        """0 m/s."""
        return 0.0

    @property
    def peak_acceleration_m_s2(self) -> float:
        """0 m/s^2."""
        return 0.0

    def sample(self, t: float | np.ndarray) -> TrajectorySample:
        """The held position at times ``t`` (s): arrays of shape ``(..., 3)`` and ``(...)``."""
        t = as_times(t)
        pos = np.broadcast_to(self.position_m, (*t.shape, 3)).copy()
        zero3 = np.zeros((*t.shape, 3))
        return TrajectorySample(t, pos, zero3, zero3.copy(), np.full(t.shape, self.yaw_rad),
                                np.zeros(t.shape), self.frame)


@dataclass(frozen=True, eq=False, kw_only=True)
class Waypoints:
    """Straight segments through waypoints, at rest at each one (optionally holding there).

    Parameters
    ----------
    points_m : (P, 3) array_like
        Waypoints in ``frame``, m, ``P >= 2``.
    max_speed_m_s : float
        Peak speed of every segment, m/s (``> 0``).
    yaw_rad : (P,) array_like or None
        Heading at each waypoint, rad (interpolated, not wrapped); ``None`` keeps 0.
    max_yaw_rate_rad_s : float
        Peak yaw rate of every segment, rad/s (``> 0``).
    hold_s : float
        Time spent at rest at each intermediate waypoint, s (``>= 0``).
    frame : {"ned", "enu"}

    Examples
    --------
    >>> w = Waypoints(points_m=[[0, 0, -1], [3, 0, -1]], max_speed_m_s=1.5)
    >>> round(w.duration_s, 3), round(w.peak_speed_m_s, 3)
    (3.75, 1.5)
    """

    points_m: np.ndarray
    max_speed_m_s: float = 1.0
    yaw_rad: np.ndarray | None = None
    max_yaw_rate_rad_s: float = 0.5
    hold_s: float = 0.0
    frame: str = "ned"
    _t0: np.ndarray = field(init=False, repr=False)
    _T: np.ndarray = field(init=False, repr=False)
    _p0: np.ndarray = field(init=False, repr=False)
    _dp: np.ndarray = field(init=False, repr=False)
    _y0: np.ndarray = field(init=False, repr=False)
    _dy: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        try:
            pts = np.array(self.points_m, dtype=float)
        except (TypeError, ValueError):
            raise ValueError("points_m must be a (P, 3) array of numbers") from None
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 2:
            raise ValueError(f"points_m must have shape (P, 3) with P >= 2, got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("points_m must be finite")
        P = pts.shape[0]
        yaw = np.zeros(P) if self.yaw_rad is None else check_vector("yaw_rad", self.yaw_rad, P)
        vmax = check_finite("max_speed_m_s", self.max_speed_m_s, positive=True)
        wmax = check_finite("max_yaw_rate_rad_s", self.max_yaw_rate_rad_s, positive=True)
        hold = check_finite("hold_s", self.hold_s, nonnegative=True)
        check_frame(self.frame)
        # Segments: moves, with holds (p0 = p1) between consecutive moves.
        p0, dp, y0, dy, T = [], [], [], [], []
        for i in range(P - 1):
            if i > 0 and hold > 0:
                p0.append(pts[i]), dp.append(np.zeros(3)), y0.append(yaw[i]), dy.append(0.0), T.append(hold)
            d = pts[i + 1] - pts[i]
            p0.append(pts[i]), dp.append(d), y0.append(yaw[i]), dy.append(yaw[i + 1] - yaw[i])
            T.append(_PEAK_RATE * max(float(np.linalg.norm(d)) / vmax, abs(yaw[i + 1] - yaw[i]) / wmax))
        Ta = np.array(T)
        for key, val in (("points_m", pts), ("yaw_rad", yaw), ("max_speed_m_s", vmax),
                         ("max_yaw_rate_rad_s", wmax), ("hold_s", hold), ("_T", Ta),
                         ("_t0", np.concatenate([[0.0], np.cumsum(Ta)[:-1]])), ("_p0", np.array(p0)),
                         ("_dp", np.array(dp)), ("_y0", np.array(y0)), ("_dy", np.array(dy))):
            if isinstance(val, np.ndarray):
                val.flags.writeable = False
            object.__setattr__(self, key, val)

    @property
    def duration_s(self) -> float:
        """Sum of the segment durations and holds, s."""
        return float(self._T.sum())

    @property
    def peak_speed_m_s(self) -> float:
        """Largest segment peak speed ``1.875 d / T``, m/s (at most ``max_speed_m_s``)."""
        moving = self._T > 0
        d = np.linalg.norm(self._dp[moving], axis=-1)
        return float((_PEAK_RATE * d / self._T[moving]).max(initial=0.0))

    @property
    def peak_acceleration_m_s2(self) -> float:
        """Largest segment peak acceleration ``(10 / sqrt 3) d / T^2``, m/s^2."""
        moving = self._T > 0
        d = np.linalg.norm(self._dp[moving], axis=-1)
        return float((_PEAK_ACC * d / self._T[moving] ** 2).max(initial=0.0))

    def sample(self, t: float | np.ndarray) -> TrajectorySample:
        """Position, velocity, acceleration and yaw at times ``t`` (s); see :class:`TrajectorySample`."""
        t = as_times(t)
        k = np.clip(np.searchsorted(self._t0, t, side="right") - 1, 0, self._T.size - 1)
        T = self._T[k]
        Ts = np.where(T > 0, T, 1.0)
        tau = np.where(T > 0, (t - self._t0[k]) / Ts, 1.0)
        tau = np.where(t < 0.0, 0.0, tau)
        r, dr, ddr = smooth_step(tau)
        inside = (tau > 0.0) & (tau < 1.0)
        dr, ddr = np.where(inside, dr, 0.0), np.where(inside, ddr, 0.0)
        dp = self._dp[k]
        pos = self._p0[k] + dp * r[..., None]
        vel = dp * (dr / Ts)[..., None]
        acc = dp * (ddr / Ts**2)[..., None]
        yaw = self._y0[k] + self._dy[k] * r
        return TrajectorySample(t, pos, vel, acc, yaw, self._dy[k] * dr / Ts, self.frame)


def line(*, start_m: tuple[float, float, float] | np.ndarray, end_m: tuple[float, float, float] | np.ndarray,
         max_speed_m_s: float = 1.0, yaw_rad: float = 0.0, frame: str = "ned") -> Waypoints:
    """A straight line from rest at ``start_m`` to rest at ``end_m`` (both ``(3,)`` in ``frame``, m).

    Parameters
    ----------
    start_m, end_m : (3,) float
        End points, m.
    max_speed_m_s : float
        Peak speed, m/s.
    yaw_rad : float
        Constant heading, rad.
    frame : {"ned", "enu"}

    Returns
    -------
    Waypoints
    """
    start = check_vector("start_m", start_m, 3)
    end = check_vector("end_m", end_m, 3)
    return Waypoints(points_m=np.stack([start, end]), max_speed_m_s=max_speed_m_s,
                     yaw_rad=np.array([yaw_rad, yaw_rad], dtype=float), frame=frame)
