"""The setpoint echo check: does the vehicle fly the setpoints this flight sends, and only those?

PX4 streams the setpoint its controllers follow (POSITION_TARGET_LOCAL_NED, 10 Hz on an onboard link).
Another sender that uses our system id (a spoofer, a second offboard computer, a script left running)
makes the vehicle follow setpoints that we did not send: the vehicle takes the latest setpoint from
anyone, so the two interleave, and the push stays too small and too slow for the error bound and the
divergence test. :class:`SetpointEchoMonitor` compares every echo with what was sent; it is pure (setpoints
and echoes in, the cause of an abort or ``None`` out), like :class:`~offboard.TrackingMonitor`.

An echo **matches** when one candidate matches it on every field both carry. The candidates are the
setpoints sent within ``window_s`` of vehicle time before the echo (or after it: a late or reordered echo),
and the last one sent before that window. The window is not a few hundred milliseconds but as long as a
vehicle keeps flying the last setpoint that reached it (PX4: COM_OF_LOSS_T, 1 s by default, then its
offboard-loss failsafe) and a little more: when the link up is lost for longer than a round trip while the
echoes still come down, the vehicle keeps following one of ours that is that old. Loss, duplicates and
reordering therefore never make a mismatch. Per field:

* an axis we gave a position: the echo's position within ``position_tol_m`` (the velocity there is the
  vehicle's own position loop's output on PX4, so it is not compared);
* an axis we gave a velocity only: no position in the echo (a position target on it is not ours), and the
  velocity within ``velocity_tol_m_s`` plus ``relative_tol`` of its size; the vehicle's own limits may
  have scaled it down: the horizontal velocity in its direction (a vector), the vertical one and the yaw
  rate in their sign, to a size of at least ``min_clip_m_s`` / ``min_clip_rad_s`` (a limit below that
  is no limit the vehicle flies with; a zero from a stranger is not taken for one);
* yaw rate and yaw, each when both carry it (yaw within ``yaw_tol_rad``, wrapped).

A field the echo does not carry is not compared; an echo with nothing to compare is skipped.

An abort needs a **sustained** mismatch: ``mismatches`` echoes that match no candidate within ``span_s`` of
vehicle time, the first and the last at least ``sustain_s`` apart. A count, not an unbroken run: while two
senders interleave, some echoes show ours.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

from rrlqr.validation import as_positive_scalar

from ..transports._setpoints import PositionTargetNed, VelocitySetpointNed, wrap_angle
from ..transports._transport import TargetEcho

__all__ = ["EchoCheck", "SetpointEchoMonitor"]

_NAN3 = (math.nan, math.nan, math.nan)


@dataclass(frozen=True)
class EchoCheck:
    """How the vehicle's echo of its setpoint is compared with what was sent.

    Attributes
    ----------
    rate_hz : float
        POSITION_TARGET_LOCAL_NED rate asked of the vehicle, Hz (PX4 streams 10 Hz on an onboard link by
        default; at 10 Hz a stranger who sends at half our rate shows in too few echoes to be caught
        within a second). A vehicle that refuses is checked at its own rate.
    window_s : float
        Setpoints sent this long (vehicle time) before an echo are its candidates, with the last one
        before, s: longer than the vehicle holds a setpoint after the link up is lost (PX4's COM_OF_LOSS_T,
        1 s by default).
    velocity_tol_m_s, relative_tol : float
        A velocity matches within ``velocity_tol_m_s + relative_tol * |v|`` (m/s; the relative part covers
        the heading used to send a velocity in the body frame).
    yaw_rate_tol_rad_s : float
        Yaw rate tolerance, rad/s (plus ``relative_tol`` of its size).
    position_tol_m : float
        Position tolerance, m.
    yaw_tol_rad : float
        Yaw tolerance, rad.
    min_clip_m_s, min_clip_rad_s : float
        Smallest speed (m/s) and yaw rate (rad/s) that a scaled-down echo may have to count as the vehicle's
        own limit.
    mismatches : int
        Echoes matching no candidate, within ``span_s``, that abort the flight (at least 2).
    span_s : float
        The span in which they are counted, s of vehicle time.
    sustain_s : float
        The first and the last of them at least this far apart, s (more than two echo periods at
        ``rate_hz``: not one burst).
    """

    rate_hz: float = 50.0
    window_s: float = 1.2
    velocity_tol_m_s: float = 0.05
    relative_tol: float = 0.05
    yaw_rate_tol_rad_s: float = 0.05
    position_tol_m: float = 0.05
    yaw_tol_rad: float = 0.05
    min_clip_m_s: float = 0.3
    min_clip_rad_s: float = 0.2
    mismatches: int = 3
    span_s: float = 1.0
    sustain_s: float = 0.05

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if name == "mismatches":
                if not isinstance(value, int) or value < 2:
                    raise ValueError(f"mismatches must be an integer >= 2, got {value!r}")
            else:
                as_positive_scalar(name, value)
        if self.sustain_s >= self.span_s:
            raise ValueError(f"sustain_s must be shorter than span_s, got {self.sustain_s!r}")


class _Sent(NamedTuple):
    vehicle_s: float
    position: tuple[float, float, float]  # NaN: not given
    velocity: tuple[float, float, float]
    yaw_rad: float
    yaw_rate_rad_s: float


def _sent_fields(vehicle_s: float, sp: VelocitySetpointNed | PositionTargetNed) -> _Sent:
    if isinstance(sp, PositionTargetNed):
        return _Sent(vehicle_s, (sp.north_m, sp.east_m, sp.down_m), (sp.north_m_s, sp.east_m_s, sp.down_m_s),
                     sp.yaw_rad, math.nan)
    return _Sent(vehicle_s, _NAN3, (sp.north_m_s, sp.east_m_s, sp.down_m_s), math.nan, sp.yaw_rate_rad_s)


def _near(echo: tuple[float, ...], sent: tuple[float, ...], tol: float, rel: float, min_clip: float) -> bool:
    """Equal within tolerance, or scaled down (direction kept) to a size of at least ``min_clip``."""
    size_e, size_s = math.hypot(*echo), math.hypot(*sent)
    if math.dist(echo, sent) <= tol + rel * size_s:
        return True
    if not min_clip <= size_e < size_s:
        return False
    k = size_e / size_s
    return math.dist(echo, tuple(k * v for v in sent)) <= tol + rel * size_e


def _text(v: tuple[float, ...]) -> str:
    return "(" + ", ".join(f"{x:.2f}" for x in v) + ")"


class SetpointEchoMonitor:
    """Compare the vehicle's echoes of its setpoint with the setpoints sent.

    Parameters
    ----------
    check : EchoCheck, optional
        Tolerances, window and the abort rule.

    Attributes
    ----------
    compared : int
        Echoes compared (newer than the last, with something to compare).
    mismatched : int
        Of them, those that matched no candidate.
    """

    def __init__(self, check: EchoCheck | None = None) -> None:
        self.check = check or EchoCheck()
        self.compared = 0
        self.mismatched = 0
        self._sent: deque[_Sent] = deque()
        self._misses: deque[float] = deque()
        self._last_echo_s = -math.inf

    @property
    def active(self) -> bool:
        """True once an echo was compared."""
        return self.compared > 0

    def sent(self, vehicle_s: float, setpoint: VelocitySetpointNed | PositionTargetNed) -> None:
        """Record a setpoint sent when the vehicle's clock read ``vehicle_s`` (s)."""
        self._sent.append(_sent_fields(float(vehicle_s), setpoint))

    def update(self, echo: TargetEcho) -> str | None:
        """Compare one echo; the cause of an abort once the mismatch is sustained, else ``None``.

        An echo not newer (by ``vehicle_time_s``) than the last one given is ignored.
        """
        te = echo.vehicle_time_s
        if te <= self._last_echo_s:
            return None
        self._last_echo_s = te
        cfg = self.check
        start = te - cfg.window_s
        while len(self._sent) >= 2 and self._sent[1].vehicle_s < start:
            self._sent.popleft()  # keep one before the window: the one held if every later one was lost
        differs = False
        for c in reversed(self._sent):  # newest first: the usual match
            verdict = self._matches(c, echo)
            if verdict:
                self.compared += 1
                return None
            differs = differs or verdict is False
        if not differs:
            return None  # nothing to compare
        self.compared += 1
        self.mismatched += 1
        self._misses.append(te)
        while self._misses[0] < te - cfg.span_s:
            self._misses.popleft()
        if len(self._misses) < cfg.mismatches or te - self._misses[0] < cfg.sustain_s:
            return None
        return (f"the vehicle follows setpoints this flight did not send ({len(self._misses)} of its "
                f"POSITION_TARGET_LOCAL_NED within {cfg.span_s:g} s match none sent in the last "
                f"{cfg.window_s:g} s; it follows {self._describe(echo)}, the last sent was "
                f"{self._describe(self._sent[-1])}): another sender is commanding it")

    def describe(self) -> str:
        """One line: whether the check was active, and what it compared."""
        if not self.active:
            return "inactive: the vehicle streamed no POSITION_TARGET_LOCAL_NED to compare while tracking"
        return f"active: {self.compared} echoes compared, {self.mismatched} matched no setpoint sent"

    @staticmethod
    def _describe(s: TargetEcho | _Sent) -> str:
        pos = s.position_ned_m if isinstance(s, TargetEcho) else s.position
        vel = s.velocity_ned_m_s if isinstance(s, TargetEcho) else s.velocity
        if all(math.isfinite(v) for v in pos):
            return f"position {_text(pos)} m"
        return f"velocity {_text(vel)} m/s"

    def _matches(self, c: _Sent, e: TargetEcho) -> bool | None:
        """Whether ``e`` shows ``c``; ``None`` when they carry no field in common."""
        cfg = self.check
        compared = False
        velocity_axes = []
        for i in range(3):
            cp, ep = c.position[i], e.position_ned_m[i]
            if math.isfinite(cp):
                if not math.isfinite(ep):
                    continue  # the vehicle does not report it
                if abs(ep - cp) > cfg.position_tol_m:
                    return False
                compared = True
            elif math.isfinite(ep):
                return False  # a position target where we gave none
            elif math.isfinite(e.velocity_ned_m_s[i]):
                velocity_axes.append(i)
        groups = [velocity_axes[:2]] if velocity_axes[:2] == [0, 1] else [[i] for i in velocity_axes if i < 2]
        groups += [[2]] if 2 in velocity_axes else []
        for axes in groups:
            if not _near(tuple(e.velocity_ned_m_s[i] for i in axes), tuple(c.velocity[i] for i in axes),
                         cfg.velocity_tol_m_s, cfg.relative_tol, cfg.min_clip_m_s):
                return False
            compared = True
        if math.isfinite(c.yaw_rate_rad_s) and math.isfinite(e.yaw_rate_rad_s):
            if not _near((e.yaw_rate_rad_s,), (c.yaw_rate_rad_s,), cfg.yaw_rate_tol_rad_s, cfg.relative_tol,
                         cfg.min_clip_rad_s):
                return False
            compared = True
        if math.isfinite(c.yaw_rad) and math.isfinite(e.yaw_rad):
            if abs(float(wrap_angle(e.yaw_rad - c.yaw_rad))) > cfg.yaw_tol_rad:
                return False
            compared = True
        return True if compared else None
