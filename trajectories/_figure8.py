"""The figure-8: Gerono's lemniscate ``x = a sin(theta)``, ``y = b sin(2 theta)`` at a constant altitude.

The phase is ``theta(t) = (2 pi / period_s) s(t)`` with the smooth time warp ``s(t)`` of
:mod:`trajectories._timewarp`: the vehicle starts at rest at the centre, accelerates over ``ramp_s``
seconds, flies ``laps`` full laps in total and decelerates to rest at the centre again, where the 8 closes on
itself (``theta`` ends at ``2 pi laps``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ._base import TrajectorySample, as_times, check_finite, check_frame, check_vector
from ._timewarp import warp

__all__ = ["Figure8", "gerono_arc_length"]


def gerono_arc_length(amplitude_x_m: float, amplitude_y_m: float, *, points: int = 4096) -> float:
    """Length of one lap of Gerono's lemniscate ``(a sin th, b sin 2th)``, m.

    Parameters
    ----------
    amplitude_x_m, amplitude_y_m : float
        ``a`` and ``b``, m.
    points : int
        Quadrature points (periodic trapezoid rule, spectrally accurate for this smooth integrand).

    Returns
    -------
    float
        ``int_0^{2 pi} sqrt(a^2 cos^2 th + 4 b^2 cos^2 2th) dth``; about ``6.097 a`` for ``b = a / 2``.
    """
    a = check_finite("amplitude_x_m", amplitude_x_m, nonnegative=True)
    b = check_finite("amplitude_y_m", amplitude_y_m, nonnegative=True)
    th = np.linspace(0.0, 2.0 * np.pi, int(points), endpoint=False)
    speed = np.hypot(a * np.cos(th), 2.0 * b * np.cos(2.0 * th))
    return float(speed.mean() * 2.0 * np.pi)


@dataclass(frozen=True, eq=False, kw_only=True)
class Figure8:
    """A figure-8 (Gerono's lemniscate) at constant altitude, with a smooth start from rest and a smooth stop.

    Parameters
    ----------
    period_s : float
        Duration of one lap at full speed, s (``> 0``).
    amplitude_x_m : float
        Half-length of the 8 along the frame's first horizontal axis (north in NED, east in ENU), m.
    amplitude_y_m : float
        Half-width along the second horizontal axis, m (Gerono's curve: ``amplitude_x_m / 2``).
    altitude_m : float
        Height above the origin, m (position ``down = -altitude_m`` in NED, ``up = altitude_m`` in ENU).
    centre_m : (2,) float
        Horizontal position of the crossing point of the 8 in the frame, m.
    laps : int
        Number of laps (``>= 1``); the ramps are included in them, so the 8 closes on itself.
    ramp_s : float or None
        Duration of the start and of the stop ramp, s; ``None`` means half a period. ``0`` gives the
        classical abrupt start (velocity jump at t = 0). Must not exceed ``laps * period_s``.
    yaw_rad : float
        Constant heading, rad (yaw rate 0).
    frame : {"ned", "enu"}

    Notes
    -----
    Duration ``laps * period_s + ramp_s``. At full speed the peak speed is
    ``(2 pi / period_s) sqrt(a^2 + 4 b^2)`` (at the crossing point).

    Examples
    --------
    >>> f = Figure8.from_mean_speed(mean_speed_m_s=0.5, amplitude_x_m=0.4, laps=2)
    >>> s = f.sample([0.0, 1.0])
    >>> s.position_m.shape, float(s.velocity_m_s[0, 0])
    ((2, 3), 0.0)
    """

    period_s: float
    amplitude_x_m: float = 0.4
    amplitude_y_m: float = 0.2
    altitude_m: float = 1.0
    centre_m: tuple[float, float] | np.ndarray = (0.0, 0.0)
    laps: int = 1
    ramp_s: float | None = None
    yaw_rad: float = 0.0
    frame: str = "ned"
    _ramp: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        period = check_finite("period_s", self.period_s, positive=True)
        a = check_finite("amplitude_x_m", self.amplitude_x_m, nonnegative=True)
        b = check_finite("amplitude_y_m", self.amplitude_y_m, nonnegative=True)
        alt = check_finite("altitude_m", self.altitude_m)
        centre = check_vector("centre_m", self.centre_m, 2)
        if isinstance(self.laps, bool) or not isinstance(self.laps, int | np.integer) or self.laps < 1:
            raise ValueError(f"laps must be an integer >= 1, got {self.laps!r}")
        ramp = 0.5 * period if self.ramp_s is None else check_finite("ramp_s", self.ramp_s, nonnegative=True)
        if ramp > self.laps * period:
            raise ValueError(f"ramp_s must be <= laps * period_s = {self.laps * period}, got {ramp}")
        yaw = check_finite("yaw_rad", self.yaw_rad)
        check_frame(self.frame)
        for key, val in (("period_s", period), ("amplitude_x_m", a), ("amplitude_y_m", b),
                         ("altitude_m", alt), ("centre_m", centre), ("laps", int(self.laps)),
                         ("yaw_rad", yaw), ("_ramp", ramp)):
            object.__setattr__(self, key, val)

    @classmethod
    def from_mean_speed(cls, *, mean_speed_m_s: float = 0.5, amplitude_x_m: float = 0.4,
                        amplitude_y_m: float | None = None, **kwargs: object) -> Figure8:
        """A figure-8 whose mean speed at full rate is ``mean_speed_m_s`` (m/s).

        ``period_s = L / mean_speed_m_s`` with ``L`` the lap length (:func:`gerono_arc_length`); for
        ``amplitude_y_m = amplitude_x_m / 2`` (the default) that is ``w = 2 pi v_mean / (6.097 a)``.
        Other keyword arguments are passed to :class:`Figure8`.
        """
        v = check_finite("mean_speed_m_s", mean_speed_m_s, positive=True)
        a = check_finite("amplitude_x_m", amplitude_x_m, positive=True)
        b = 0.5 * a if amplitude_y_m is None else check_finite("amplitude_y_m", amplitude_y_m,
                                                               nonnegative=True)
        return cls(period_s=gerono_arc_length(a, b) / v, amplitude_x_m=a, amplitude_y_m=b,
                   **kwargs)  # type: ignore[arg-type]

    # --- timing ------------------------------------------------------------------------------------
    @property
    def ramp_duration_s(self) -> float:
        """Duration of each of the start and stop ramps, s."""
        return self._ramp

    @property
    def omega_rad_s(self) -> float:
        """Phase rate at full speed, ``2 pi / period_s``, rad/s."""
        return 2.0 * math.pi / self.period_s

    @property
    def duration_s(self) -> float:
        """``laps * period_s + ramp_s``, s."""
        return self.laps * self.period_s + self._ramp

    # --- evaluation ----------------------------------------------------------------------------------
    def sample(self, t: float | np.ndarray) -> TrajectorySample:
        """Position, velocity, acceleration and yaw at times ``t``.

        Parameters
        ----------
        t : float or (...) array_like
            Times, s, from the start of the motion (held at the start before 0, at the end after
            :attr:`duration_s`).

        Returns
        -------
        TrajectorySample
            Arrays of shape ``(..., 3)`` and ``(...)`` (analytic derivatives).
        """
        t = as_times(t)
        s, sd, sdd = warp(t, ramp_s=self._ramp, cruise_s=self.laps * self.period_s - self._ramp)
        w = self.omega_rad_s
        th, thd, thdd = w * s, w * sd, w * sdd
        a, b = self.amplitude_x_m, self.amplitude_y_m
        s1, c1, s2, c2 = np.sin(th), np.cos(th), np.sin(2.0 * th), np.cos(2.0 * th)
        z_sign = -1.0 if self.frame == "ned" else 1.0
        pos = np.stack([self.centre_m[0] + a * s1, self.centre_m[1] + b * s2,
                        np.full_like(th, z_sign * self.altitude_m)], axis=-1)
        vel = np.stack([a * c1 * thd, 2.0 * b * c2 * thd, np.zeros_like(th)], axis=-1)
        acc = np.stack([-a * s1 * thd**2 + a * c1 * thdd,
                        -4.0 * b * s2 * thd**2 + 2.0 * b * c2 * thdd, np.zeros_like(th)], axis=-1)
        return TrajectorySample(t, pos, vel, acc, np.full_like(th, self.yaw_rad), np.zeros_like(th),
                                self.frame)

    # --- limits ---------------------------------------------------------------------------------------
    @cached_property
    def _peaks(self) -> tuple[float, float]:
        # Dense grid: at least 2000 points per lap and 400 per ramp, plus the analytic cruise speed.
        step = min(self.period_s / 2000.0, self._ramp / 400.0 if self._ramp > 0 else math.inf)
        t = np.linspace(0.0, self.duration_s, math.ceil(self.duration_s / step) + 1)
        smp = self.sample(t)
        cruise_speed = self.omega_rad_s * math.hypot(self.amplitude_x_m, 2.0 * self.amplitude_y_m)
        speed = max(float(np.linalg.norm(smp.velocity_m_s, axis=-1).max()), cruise_speed)
        return speed, float(np.linalg.norm(smp.acceleration_m_s2, axis=-1).max())

    @property
    def peak_speed_m_s(self) -> float:
        """Largest speed, m/s: ``(2 pi / period_s) sqrt(a^2 + 4 b^2)``, reached at the crossing point."""
        return self._peaks[0]

    @property
    def peak_acceleration_m_s2(self) -> float:
        """Largest acceleration magnitude, m/s^2 (dense grid over the whole motion, ramps included)."""
        return self._peaks[1]
