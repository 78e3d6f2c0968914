"""When the physics steps: on the wall clock (:class:`RealTime`) or in lockstep with the controller.

Both clocks call a ``tick()`` function once per model step and report "now" in simulated seconds since boot,
the time base of every timestamp and timeout of the vehicle (``time_boot_ms``, the heartbeat schedule, the
offboard loss timeout, the setpoint-before-offboard rule).

:class:`RealTime`
    Step ``k`` runs at wall time ``t0 + k dt`` (``loop.time()``, monotonic), computed from ``k`` so that the
    schedule never drifts. A late wake-up runs the missed steps at once (catch-up); after a stall longer than
    ``max_lag_s`` the schedule is shifted instead (simulated time pauses, as in a debugger), and the shift
    is logged. ``now_s()`` is the wall time since start minus those shifts.

:class:`Lockstep` ("fast" mode)
    The vehicle steps once for every setpoint it receives (it calls :meth:`Lockstep.external_step`), so
    simulated time runs as fast as the controller answers, and waits for it: a controller that is late (a
    loaded machine, a stalled process) finds the vehicle where it left it. Only when no setpoint has arrived
    for ``hold_s`` of wall time (0.5 s by default: the controller stopped, or there is none) does the clock
    step on its own, every ``idle_s`` of wall time (one model period by default), so that a vehicle without
    a controller (arming before the stream, landing, a client that stopped) never runs slower than real time
    and its failsafes still fire. A ``pace`` function may set both from the vehicle's state at every step
    (the mock: a vehicle that flies itself, in Hold or Land, steps faster than real time). ``now_s()`` is
    ``k dt``.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable

__all__ = ["Clock", "Lockstep", "RealTime"]

logger = logging.getLogger(__name__)

Tick = Callable[[], None]


class RealTime:
    """Wall-clock stepping at the model's sample time.

    Parameters
    ----------
    dt : float
        Model sample time, s.
    max_lag_s : float
        Largest lag, s, that is caught up by running steps back to back; beyond it the schedule shifts.
    """

    kind = "realtime"

    def __init__(self, dt: float, *, max_lag_s: float = 0.5) -> None:
        self.dt = float(dt)
        self.max_lag_s = float(max_lag_s)
        self._t0: float | None = None
        self._k = 0
        self._last_now = 0.0

    def start(self) -> None:
        """Fix the time origin (call from the event loop, before :meth:`run`)."""
        self._t0 = asyncio.get_running_loop().time()

    def now_s(self) -> float:
        """Simulated seconds since start (wall time minus the stalls skipped)."""
        if self._t0 is None:
            return 0.0
        # never backwards, even right after a stall was skipped by moving the origin
        self._last_now = max(self._last_now, asyncio.get_running_loop().time() - self._t0)
        return self._last_now

    def wall_of(self, t_s: float) -> float:
        """Loop time at which simulated time ``t_s`` occurs."""
        assert self._t0 is not None
        return self._t0 + t_s

    async def run(self, tick: Tick) -> None:
        """Call ``tick`` for steps 1, 2, ... at ``t0 + k dt`` until cancelled."""
        if self._t0 is None:
            self.start()
        assert self._t0 is not None
        loop = asyncio.get_running_loop()
        while True:
            due = self._t0 + (self._k + 1) * self.dt
            delay = due - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
                continue
            lag = -delay
            if lag > self.max_lag_s:
                logger.warning("physics fell %.3f s behind the wall clock; skipping ahead", lag)
                self._t0 += lag
            self._k += 1
            tick()
            if lag > self.dt:
                await asyncio.sleep(0)  # catching up: still let the receiver run


class Lockstep:
    """Lockstep stepping: one step per setpoint, and on its own when idle.

    Parameters
    ----------
    dt : float
        Model sample time, s (simulated time per step).
    idle_s : float or None
        Wall time per step while the clock steps by itself, s. Default: ``dt``.
    hold_s : float
        Wall time without a setpoint after which the clock starts stepping by itself, s (the vehicle waits
        that long for a late controller). At least ``idle_s``.
    pace : callable () -> (hold_s, idle_s), optional
        Both, for the vehicle's state now (asked before every wait, at least every :attr:`RECHECK_S` and
        at once on :meth:`repace`; the hold is taken as at least the idle step); None: the fixed ones
        above.
    """

    kind = "fast"
    #: Longest wait, s of wall time, before the pace is asked again.
    RECHECK_S = 0.05
    #: Wall time, s, the event loop's timers are good to (epoll waits in whole milliseconds): an idle step
    #: shorter than this is kept on schedule by running the steps missed since the last wake-up.
    TIMER_RESOLUTION_S = 0.002

    def __init__(self, dt: float, *, idle_s: float | None = None, hold_s: float = 0.5,
                 pace: Callable[[], tuple[float, float]] | None = None) -> None:
        self.dt = float(dt)
        self.idle_s = float(dt if idle_s is None else idle_s)
        if not self.idle_s > 0:
            raise ValueError(f"idle_s must be > 0, got {idle_s}")
        self.hold_s = max(float(hold_s), self.idle_s)
        self._pace = pace if pace is not None else lambda: (self.hold_s, self.idle_s)
        self._k = 0
        self._last_wall: float | None = None
        self._idle = True  # stepping on its own (no setpoint within hold_s)
        self._waiting: asyncio.Future[None] | None = None  # the run loop's wait, while it waits
        self._setpoint_wall: float | None = None
        #: Wall time between the last two setpoints, s (inf before the second): how the stream is paced.
        self.setpoint_gap_s = math.inf

    def start(self) -> None:
        """Start the idle timer (call from the event loop)."""
        self._last_wall = asyncio.get_running_loop().time()

    def now_s(self) -> float:
        """Simulated seconds since start, ``k dt``."""
        return self._k * self.dt

    def external_step(self, tick: Tick) -> None:
        """Run one step now (a setpoint arrived) and restart the idle timer."""
        self._k += 1
        tick()
        now = asyncio.get_running_loop().time()
        if self._setpoint_wall is not None:
            self.setpoint_gap_s = now - self._setpoint_wall
        self._setpoint_wall = self._last_wall = now
        self._idle = False

    def repace(self) -> None:
        """Ask the pace again now (the vehicle's state changed), not at the end of the current wait."""
        if self._waiting is not None and not self._waiting.done():
            self._waiting.set_result(None)

    async def run(self, tick: Tick) -> None:
        """Step every ``idle_s`` of wall time once no setpoint came for ``hold_s``, until cancelled."""
        loop = asyncio.get_running_loop()
        if self._last_wall is None:
            self._last_wall = loop.time()
        while True:
            hold_s, idle_s = self._pace()
            hold_s = max(hold_s, idle_s)
            due = self._last_wall + (idle_s if self._idle else hold_s)
            delay = due - loop.time()
            if delay > 0:
                # the pace is asked again after RECHECK_S at the latest, or at once on repace()
                waiting = self._waiting = loop.create_future()
                timer = loop.call_later(min(delay, self.RECHECK_S), _wake, waiting)
                try:
                    await waiting
                finally:
                    timer.cancel()
                    self._waiting = None
                continue
            self._idle = True
            self._k += 1
            tick()
            # Drift-free while idle, but never more backlog than one period or TIMER_RESOLUTION_S, whichever
            # is longer (no bursts after a stall; the loop's timers wake no finer than that)
            self._last_wall = max(due, loop.time() - max(idle_s, self.TIMER_RESOLUTION_S))


def _wake(waiting: asyncio.Future[None]) -> None:
    if not waiting.done():
        waiting.set_result(None)


Clock = RealTime | Lockstep
