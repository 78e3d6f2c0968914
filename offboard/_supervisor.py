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
* **saturation**: setpoints changed by the limits for longer than ``saturation_timeout_s`` without a break.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass

from rrlqr.validation import as_positive_scalar

__all__ = ["AbortLimits", "TrackingMonitor"]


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
    """

    min_altitude_m: float = 0.5
    abort_error_m: float = 1.0
    saturation_timeout_s: float = 1.0
    divergence_window_s: float = 0.4
    divergence_points: int = 5
    divergence_growth: float = 2.0
    divergence_floor_m: float = 0.25
    divergence_sustain: float = 0.7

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
        if self._diverging(t_s):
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
