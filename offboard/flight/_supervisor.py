"""The tracking watch: pure checks, one measured sample in, the cause of an abort (or ``None``) out.

:class:`TrackingMonitor` is fed once per control period while the vehicle tracks the trajectory. It knows
nothing about links or tasks, so it is tested alone; the flight (:class:`offboard.Flight`) turns a cause into
"stop tracking, hold, then land".

Checks, in the order they are made:

* **altitude floor**: the height above the take-off point below ``min_altitude_m``;
* **error bound**: the position error beyond ``abort_error_m``;
* **divergence**: the position error growing without bound. Over the last ``divergence_window_s`` of
  vehicle time the error, sampled at ``divergence_points`` equally spaced instants, must rise at every
  instant, end at least ``divergence_growth`` times where it began, and above ``divergence_floor_m``
  (so that the small, noisy errors of good tracking never trigger it); and the growth must not slow down:
  the factor over the window's second half at least the ``divergence_sustain`` power of the factor over its
  first half. An unstable closed loop grows geometrically (both halves alike), and passes that test well
  before it reaches the error bound; a loop that lags in a turn builds its error up and levels it off (its
  second half grows far less), and is left to the error bound;
  The test can be switched off (``divergence=False``, ``--divergence off``): the error bound remains;
* **saturation**: setpoints changed by the limits for longer than ``saturation_timeout_s`` without a break.

Two more checks of the flight (:class:`offboard.Flight`) live here, pure as well:

* :class:`Geofence`: a cylinder around the take-off point (``--geofence RADIUS,HEIGHT``). A plan (the
  trajectory, the excitation's box) reaching out of it is refused before arming (:meth:`Geofence.check_plan`,
  one line, exit 2); a vehicle found outside it in flight ends the flight (:meth:`Geofence.breach`: hold,
  then land, reported as a geofence abort);
* :func:`stale_sample`: whether the latest telemetry sample is too old to fly on. On a real-time vehicle a
  sample is stale when older than ``stale_after_s`` on the wall clock (the vehicle flew on meanwhile) or on
  the vehicle's own clock. On a lockstep vehicle (a simulator that steps once per setpoint, whose clock
  pauses whenever the loop or the whole machine stalls) only the vehicle's clock judges the sample's age:
  a paused simulated clock is not a stale sample; the wall clock there bounds a dead link only (no sample
  for ``link_timeout_s``).
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from rrlqr.validation import as_positive_scalar

__all__ = ["DIVERGENCE_DEFAULT", "AbortLimits", "Geofence", "TrackingMonitor", "divergence_limits",
           "stale_sample"]


@dataclass(frozen=True)
class AbortLimits:
    """When tracking is given up.

    Attributes
    ----------
    min_altitude_m : float
        Lowest height above the take-off point while tracking, m (``--min-altitude``).
    abort_error_m : float
        Largest position error (3-D norm), m (``--abort-error``).
    saturation_timeout_s : float
        Longest uninterrupted run of limited setpoints, s of vehicle time (``--saturation-timeout``).
    divergence_window_s : float
        Length of the divergence test's window, s.
    divergence_points : int
        Samples of the error compared within the window (at least 3).
    divergence_growth : float
        Factor by which the error must grow over the window (> 1).
    divergence_floor_m : float
        Error below which no divergence is declared, m.
    divergence_sustain : float
        In (0, 1]: the error's growth factor over the second half of the window must be at least the
        first half's raised to this power (1: geometric growth exactly; 0.7 lets a noisy unstable loop
        through while a lag that levels off is not taken for divergence).
    divergence : bool
        Whether the divergence test runs at all (``--divergence off``: no; the error bound still applies).
    """

    min_altitude_m: float = 0.5
    abort_error_m: float = 1.0
    saturation_timeout_s: float = 1.0
    divergence_window_s: float = 0.4
    divergence_points: int = 5
    divergence_growth: float = 2.0
    divergence_floor_m: float = 0.25
    divergence_sustain: float = 0.7
    divergence: bool = True

    def __post_init__(self) -> None:
        for name in ("min_altitude_m", "abort_error_m", "saturation_timeout_s", "divergence_window_s",
                     "divergence_floor_m"):
            as_positive_scalar(name, getattr(self, name))
        if not isinstance(self.divergence_points, int) or self.divergence_points < 3:
            raise ValueError(f"divergence_points must be an integer >= 3, got {self.divergence_points!r}")
        if not (math.isfinite(self.divergence_growth) and self.divergence_growth > 1.0):
            raise ValueError(f"divergence_growth must be > 1, got {self.divergence_growth!r}")
        if not (math.isfinite(self.divergence_sustain) and 0.0 < self.divergence_sustain <= 1.0):
            raise ValueError(f"divergence_sustain must be in (0, 1], got {self.divergence_sustain!r}")
        if not isinstance(self.divergence, bool):
            raise ValueError(f"divergence must be True or False, got {self.divergence!r}")

    def describe(self) -> str:
        """The abort rules in words, e.g. ``"error > 1 m, height < 0.5 m, saturated > 1 s, diverging (error
        rising at every check over 0.4 s to 2 times its value)"``."""
        diverging = (f"diverging (error rising at every check over {self.divergence_window_s:g} s to "
                     f"{self.divergence_growth:g} times its value)" if self.divergence
                     else "divergence test off")
        return (f"error > {self.abort_error_m:g} m, height < {self.min_altitude_m:g} m, saturated > "
                f"{self.saturation_timeout_s:g} s, {diverging}")


#: What ``--divergence`` takes (and its default, the :class:`AbortLimits` defaults).
DIVERGENCE_DEFAULT = f"{AbortLimits.divergence_window_s:g},{AbortLimits.divergence_growth:g}"


def divergence_limits(text: str) -> dict[str, Any]:
    """The :class:`AbortLimits` fields that ``--divergence`` sets, from its text.

    Parameters
    ----------
    text : str
        ``"off"`` (no divergence test) or ``"WINDOW_S,GROWTH"``: the window in s (> 0) and the factor by
        which the error must grow over it (> 1), e.g. ``"0.4,2"`` (the default).

    Returns
    -------
    dict
        ``{"divergence": False}`` or ``{"divergence_window_s": ..., "divergence_growth": ...}``.

    Raises
    ------
    ValueError
        Anything else (the message names ``--divergence``).
    """
    word = str(text).strip().lower()
    if word == "off":
        return {"divergence": False}
    try:
        window, growth = (float(v) for v in word.split(","))
    except ValueError:
        window = growth = math.nan
    if not (math.isfinite(window) and window > 0 and math.isfinite(growth) and growth > 1):
        raise ValueError(f"--divergence must be off or WINDOW_S,GROWTH (a window > 0 s and a growth factor "
                         f"> 1, e.g. {DIVERGENCE_DEFAULT}), got {text!r}")
    return {"divergence_window_s": window, "divergence_growth": growth}


@dataclass(frozen=True)
class Geofence:
    """A vertical cylinder around the take-off point that the vehicle must stay in (``--geofence``).

    The default fits a small field: 20 m of radius and 10 m of height, ten times the default figure-8's
    reach (2 m) and five times its height (2 m), with room for the default excitation's box (2 m around a
    hover at 2 m). Size it below the clear space, by at least the stopping distance.

    Attributes
    ----------
    radius_m : float
        Largest horizontal distance from the take-off point, m.
    height_m : float
        Largest height above the take-off point, m.
    """

    radius_m: float = 20.0
    height_m: float = 10.0

    def __post_init__(self) -> None:
        as_positive_scalar("geofence radius_m", self.radius_m)
        as_positive_scalar("geofence height_m", self.height_m)

    @classmethod
    def parse(cls, text: str) -> Geofence:
        """``"RADIUS,HEIGHT"`` (m, both > 0) -> :class:`Geofence`; ``ValueError`` naming ``--geofence``."""
        try:
            radius, height = (float(v) for v in str(text).split(","))
            return cls(radius, height)
        except ValueError:
            raise ValueError(f"--geofence must be RADIUS,HEIGHT in m, both > 0 (e.g. "
                             f"{cls.radius_m:g},{cls.height_m:g}), got {text!r}") from None

    def describe(self) -> str:
        """``"geofence 20 m around and 10 m above the take-off point"``."""
        return f"geofence {self.radius_m:g} m around and {self.height_m:g} m above the take-off point"

    def check_plan(self, what: str, horizontal_m: float, height_m: float) -> None:
        """Refuse, before arming, a plan that reaches out of the fence.

        Parameters
        ----------
        what : str
            The plan in words, with the options that set it (the start of the message).
        horizontal_m : float
            Farthest horizontal distance of the plan from the take-off point, m.
        height_m : float
            Greatest height of the plan above the take-off point, m.

        Raises
        ------
        ValueError
            One line: how far the plan reaches, the fence, and that nothing was sent.
        """
        fence = f"the geofence (--geofence {self.radius_m:g},{self.height_m:g})"
        if not horizontal_m <= self.radius_m:
            raise ValueError(f"{what} reaches {horizontal_m:g} m from the take-off point, beyond the "
                             f"{self.radius_m:g} m radius of {fence}: refused before arming")
        if not height_m <= self.height_m:
            raise ValueError(f"{what} reaches {height_m:g} m above the take-off point, above the "
                             f"{self.height_m:g} m height of {fence}: refused before arming")

    def check_trajectory(self, trajectory: Any, what: str = "the trajectory", *, points: int = 2001) -> None:
        """:meth:`check_plan` for a trajectory, sampled at ``points`` instants over its duration.

        Parameters
        ----------
        trajectory : trajectories.Trajectory
            Positions (NED, m) relative to the position after take-off, which is above the take-off point.
        what : str
            The plan in words.
        points : int
            Samples of the trajectory.
        """
        t = np.linspace(0.0, float(trajectory.duration_s), int(points))
        p = np.asarray(trajectory.sample(t).position_m, dtype=float).reshape(-1, 3)
        self.check_plan(what, float(np.hypot(p[:, 0], p[:, 1]).max()), float((-p[:, 2]).max()))

    def breach(self, horizontal_m: float, height_m: float) -> str | None:
        """The cause of a geofence abort, or ``None`` while the vehicle is inside (or its place unknown).

        Parameters
        ----------
        horizontal_m : float
            Horizontal distance of the vehicle from the take-off point, m (NaN: unknown).
        height_m : float
            Height above the take-off point, m (NaN: unknown).
        """
        if horizontal_m > self.radius_m:
            return (f"left the geofence: {horizontal_m:.3f} m from the take-off point, beyond its radius "
                    f"{self.radius_m:g} m (--geofence)")
        if height_m > self.height_m:
            return (f"left the geofence: {height_m:.3f} m above the take-off point, above its height "
                    f"{self.height_m:g} m (--geofence)")
        return None


def stale_sample(*, wall_age_s: float, vehicle_age_s: float, stale_after_s: float, lockstep: bool,
                 dead_link_s: float) -> str | None:
    """The cause of a stale-telemetry abort, or ``None`` while the latest sample may be flown on.

    Parameters
    ----------
    wall_age_s : float
        Local (wall-clock, monotonic) time since the latest sample arrived, s; ``inf`` without a sample.
    vehicle_age_s : float
        The newest time on the vehicle's clock seen (its position samples and setpoint echoes) minus the
        latest sample's, s.
    stale_after_s : float
        ``--stale-after``, s.
    lockstep : bool
        The vehicle steps in lockstep with the setpoints: its clock pauses when the machine stalls.
    dead_link_s : float
        Lockstep only: wall time without a new sample after which the link counts as dead, s (at least
        ``stale_after_s`` is used).

    Returns
    -------
    str or None
        One line, ``"telemetry lost: ..."``, naming the clock that judged it.
    """
    if vehicle_age_s > stale_after_s:
        return (f"telemetry lost: latest sample {vehicle_age_s:.2f} s old on the vehicle's clock "
                f"(--stale-after {stale_after_s:g} s)")
    if not lockstep:
        if wall_age_s > stale_after_s:
            return f"telemetry lost: latest sample {wall_age_s:.2f} s old (--stale-after {stale_after_s:g} s)"
        return None
    bound = max(stale_after_s, dead_link_s)
    if wall_age_s > bound:
        return (f"telemetry lost: no sample from the lockstep vehicle for {wall_age_s:.2f} s of wall time "
                f"(a dead link after {bound:g} s)")
    return None


class TrackingMonitor:
    """Watch the tracking, one sample per control period.

    Parameters
    ----------
    limits : AbortLimits, optional
    """

    def __init__(self, limits: AbortLimits | None = None) -> None:
        self.limits = limits or AbortLimits()
        self._history: deque[tuple[float, float]] = deque()
        self._saturated_since: float | None = None
        self.max_error_m = 0.0

    def update(self, t_s: float, position_error_m: float, saturated: bool, height_m: float) -> str | None:
        """Check one sample; return the cause of an abort, or ``None`` to go on.

        Parameters
        ----------
        t_s : float
            Vehicle time of the sample, s (non-decreasing from call to call).
        position_error_m : float
            Norm of the position error, m.
        saturated : bool
            Whether the limits changed this period's setpoint.
        height_m : float
            Height above the take-off point, m (positive up).

        Returns
        -------
        str or None
            One line naming the cause and the figures, e.g. ``"position error 1.02 m beyond the bound
            1 m (--abort-error)"``.
        """
        lim = self.limits
        e = float(position_error_m)
        self.max_error_m = max(self.max_error_m, e) if math.isfinite(e) else self.max_error_m
        if not (math.isfinite(e) and math.isfinite(height_m)):
            return "non-finite position error or height"
        if height_m < lim.min_altitude_m:
            return (f"altitude {height_m:.2f} m above the take-off point, below the floor "
                    f"{lim.min_altitude_m:g} m (--min-altitude)")
        if e > lim.abort_error_m:
            return f"position error {e:.2f} m beyond the bound {lim.abort_error_m:g} m (--abort-error)"
        hist = self._history
        hist.append((t_s, e))
        while len(hist) > 2 and hist[1][0] <= t_s - lim.divergence_window_s:
            hist.popleft()
        if lim.divergence and self._diverging(t_s):
            t0, e0 = hist[0]
            return (f"position error diverging: {e0:.2f} m to {e:.2f} m in {t_s - t0:.2f} s, "
                    "growing at every check without slowing")
        if saturated:
            if self._saturated_since is None:
                self._saturated_since = t_s
            elif t_s - self._saturated_since > lim.saturation_timeout_s:
                return (f"setpoints saturated for {t_s - self._saturated_since:.2f} s, longer than "
                        f"{lim.saturation_timeout_s:g} s (--saturation-timeout)")
        else:
            self._saturated_since = None
        return None

    def _diverging(self, t_s: float) -> bool:
        lim, hist = self.limits, self._history
        t0, e0 = hist[0]
        e_now = hist[-1][1]
        if t_s - t0 < lim.divergence_window_s - 1e-9 or e_now < lim.divergence_floor_m:
            return False
        if e_now < lim.divergence_growth * e0:
            return False
        # the error at equally spaced instants over the window (the latest sample at or before each)
        n = lim.divergence_points
        marks = [t0 + (t_s - t0) * i / (n - 1) for i in range(n)]
        values, j = [], 0
        items = list(hist)
        for mark in marks:
            while j + 1 < len(items) and items[j + 1][0] <= mark + 1e-12:
                j += 1
            values.append(items[j][1])
        if not all(b > a for a, b in itertools.pairwise(values)):
            return False
        mid = values[(n - 1) // 2] if n % 2 else 0.5 * (values[n // 2 - 1] + values[n // 2])
        first, second = math.log(mid / values[0]), math.log(values[-1] / mid)
        return second >= lim.divergence_sustain * first
