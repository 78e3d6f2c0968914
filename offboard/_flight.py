"""The flight: connect, arm, take off, stream, OFFBOARD, track, hold, land, disarm.

One :class:`asyncio.TaskGroup` owns the tasks of a flight:

* the **streamer** runs the controller once per telemetry sample (the vehicle streams position at the
  control rate, set with SET_MESSAGE_INTERVAL), so the receive-to-send path is one controller update; when a
  period passes with no new sample it re-sends from the latest one and counts a missed period, and when the
  latest sample is older than ``stale_after_s`` it stops tracking and commands hold;
* the **supervisor** watches the vehicle's mode while tracking (a failsafe that takes the vehicle out of
  OFFBOARD ends the flight);
* the **sequence** is the script itself.

Clocks: staleness and latency use the local monotonic clock (``loop.time()``); the reference trajectory runs
on the vehicle's clock (``time_boot_ms`` of the samples, extrapolated by the local clock between samples), so
the same code flies in real time and against a lockstep simulator.

Whatever ends the flight (the end of the trajectory, stale telemetry, a rejected command, Ctrl-C), the
``finally`` path sends zero velocity, requests hold, lands and disarms, each step bounded by its own timeout.
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from rrlqr import as_positive_scalar

from ._controller import PositionTargetNed, TrackingController, VelocitySetpointNed
from ._transport import Telemetry, Transport

__all__ = ["LOG_COLUMNS", "Flight", "FlightAborted", "FlightConfig", "FlightSummary", "Phase"]

log = logging.getLogger(__name__)

LOG_COLUMNS = (["wall_s", "vehicle_s", "t_ref_s", "phase", "mode"]
               + [f"ref_{n}" for n in ("vn", "ve", "vd", "yaw_rate", "north", "east", "down", "yaw")]
               + [f"meas_{n}" for n in ("vn", "ve", "vd", "yaw_rate", "north", "east", "down", "yaw")]
               + ["sp_vn", "sp_ve", "sp_vd", "sp_yaw_rate", "saturated", "latency_ms"])


def _first_leaf(group: BaseExceptionGroup) -> BaseException:
    """The first exception of a (nested) exception group: what a flight's task group failed with."""
    exc: BaseException = group
    while isinstance(exc, BaseExceptionGroup):
        exc = exc.exceptions[0]
    return exc


class Phase(Enum):
    """What the streamer sends."""

    PRE = "pre"  # track the trajectory's start point (streamed before OFFBOARD is requested)
    TRACK = "track"  # follow the trajectory
    HOLD = "hold"  # zero velocity


class FlightAborted(RuntimeError):
    """The flight ended early for a reason the user must see (stale telemetry, failsafe, ...)."""


@dataclass(frozen=True)
class FlightConfig:
    """Settings of one flight.

    Attributes
    ----------
    rate_hz : float
        Control and telemetry rate, Hz (the gain's model has ``dt = 1 / rate_hz``).
    stale_after_s : float
        Telemetry older than this stops tracking and commands hold, s.
    connect_timeout_s, command_timeout_s, takeoff_timeout_s, land_timeout_s : float
        Bounds on the waits, s (wall clock).
    offboard_warmup_s : float
        Vehicle time of setpoint streaming before OFFBOARD is requested (PX4 wants > 2 Hz for ~1 s), s.
    hold_after_s : float
        Time held at the end point before landing, s.
    takeoff_tolerance_m : float
        Altitude error accepted as "took off", m.
    heartbeat_timeout_s : float
        No vehicle heartbeat for this long while flying ends the flight (the mode seen would be stale), s.
    """

    rate_hz: float = 100.0
    stale_after_s: float = 0.2
    connect_timeout_s: float = 15.0
    command_timeout_s: float = 3.0
    takeoff_timeout_s: float = 30.0
    land_timeout_s: float = 30.0
    offboard_warmup_s: float = 1.2
    hold_after_s: float = 1.0
    takeoff_tolerance_m: float = 0.15
    heartbeat_timeout_s: float = 3.0

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            as_positive_scalar(name, value)


@dataclass
class FlightSummary:
    """Figures of a flight, computed from the tracking phase.

    Attributes
    ----------
    completed : bool
        True when the whole trajectory was flown and the vehicle landed.
    reason : str
        Why the flight ended.
    tracking_s : float
        Vehicle time spent tracking, s.
    rms_position_error_m, max_position_error_m : float
        Over the tracking phase (3-D position error), m.
    setpoint_rate_hz : float
        Setpoints sent per second of vehicle time while tracking.
    latency_ms : dict
        Receive-to-send latency percentiles (p50, p90, p99, max), ms.
    missed_periods : int
        Control periods that passed without a new telemetry sample.
    saturated : int
        Setpoints changed by the limits.
    final_mode, final_landed_state : str
    armed_at_end : bool
    """

    completed: bool = False
    reason: str = ""
    tracking_s: float = 0.0
    rms_position_error_m: float = float("nan")
    max_position_error_m: float = float("nan")
    setpoint_rate_hz: float = 0.0
    latency_ms: dict[str, float] = field(default_factory=dict)
    missed_periods: int = 0
    saturated: int = 0
    setpoints_sent: int = 0
    final_mode: str = ""
    final_landed_state: str = ""
    armed_at_end: bool = True

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (non-finite numbers as None)."""
        def clean(v: Any) -> Any:
            if isinstance(v, float) and not math.isfinite(v):
                return None
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            return v
        return {k: clean(v) for k, v in self.__dict__.items()}


class Flight:
    """Fly one trajectory with one controller over one transport.

    Parameters
    ----------
    transport : Transport
        An unopened link to the autopilot (the flight opens and closes it).
    controller : TrackingController
    config : FlightConfig
    log_path : path, optional
        CSV flight log, one row per setpoint (columns :data:`LOG_COLUMNS`).
    progress : callable, optional
        ``progress(t_ref_s, duration_s, position_error_m)`` called about 5 times per second while tracking.
    """

    def __init__(self, transport: Transport, controller: TrackingController,
                 config: FlightConfig | None = None, *, log_path: str | Path | None = None,
                 progress: Callable[[float, float, float], None] | None = None) -> None:
        self.transport = transport
        self.controller = controller
        self.config = config or FlightConfig()
        self.log_path = None if log_path is None else Path(log_path)
        self.progress = progress
        self.summary = FlightSummary()
        self._phase = Phase.PRE
        self._t0_vehicle: float | None = None
        self._stream_started_vehicle: float | None = None
        self._last_vehicle_s = 0.0
        self._errors: list[float] = []
        self._latencies: list[float] = []
        self._track_count = 0
        self._stale = asyncio.Event()
        self._stale_reason = ""
        self._writer: Any = None
        self._file: Any = None
        self._last_progress = -math.inf

    # -- helpers ----------------------------------------------------------------------------------------
    @property
    def duration_s(self) -> float:
        """Trajectory duration, s."""
        return float(self.controller.trajectory.duration_s)

    def _vehicle_now(self, tel: Telemetry, now: float, fresh: bool) -> float:
        # a fresh sample is answered at its own time (and exactly so in lockstep); an old one is re-sent
        # at its time plus the local time elapsed since it arrived
        return tel.vehicle_time_s if fresh else tel.vehicle_time_s + max(0.0, now - tel.received_s)

    def _t_ref(self, vehicle_s: float) -> float:
        return 0.0 if self._t0_vehicle is None else vehicle_s - self._t0_vehicle

    async def _wait_for(self, predicate: Callable[[], bool], *, timeout_s: float, what: str) -> None:
        try:
            async with asyncio.timeout(timeout_s):
                while not predicate():
                    await asyncio.sleep(0.01)
        except TimeoutError:
            raise FlightAborted(f"timed out after {timeout_s:g} s waiting for {what}") from None

    async def _wait_vehicle_time(self, seconds: float, *, what: str) -> None:
        start = self._last_vehicle_s
        await self._wait_for(lambda: self._last_vehicle_s - start >= seconds,
                             timeout_s=seconds * 5 + self.config.connect_timeout_s, what=what)

    # -- tasks ------------------------------------------------------------------------------------------
    async def _streamer(self) -> None:
        cfg, tr, loop = self.config, self.transport, asyncio.get_running_loop()
        period = 1.0 / cfg.rate_hz
        while True:
            try:
                tel = await tr.next_telemetry(timeout_s=1.5 * period)
                fresh = True
            except TimeoutError:
                tel, fresh = tr.latest, False
                if self._phase is Phase.TRACK:
                    self.summary.missed_periods += 1
            now = loop.time()
            old = tel is None or now - tel.received_s > cfg.stale_after_s
            if old or not tel.is_finite():
                if self._phase is not Phase.HOLD:
                    self._stale_reason = (f"telemetry older than {cfg.stale_after_s:g} s" if old
                                          else "telemetry with non-finite values")
                    log.warning("%s: stop tracking, hold", self._stale_reason)
                    self._phase = Phase.HOLD
                    self._stale.set()
                await tr.send_velocity(VelocitySetpointNed.zero())
                await asyncio.sleep(period)
                continue
            vehicle_s = self._vehicle_now(tel, now, fresh)
            self._last_vehicle_s = vehicle_s
            if self._stream_started_vehicle is None:
                self._stream_started_vehicle = vehicle_s
            phase = self._phase
            if phase is Phase.HOLD:
                await tr.send_velocity(VelocitySetpointNed.zero())
                if not fresh:
                    await asyncio.sleep(period)
                continue
            t_ref = self._t_ref(vehicle_s) if phase is Phase.TRACK else 0.0
            measured = tel.state()
            out = self.controller.update(self.controller.start_time_s + t_ref, measured)
            if isinstance(out.setpoint, PositionTargetNed):
                await tr.send_position_target(out.setpoint)
            else:
                await tr.send_velocity(out.setpoint)
            latency = (loop.time() - tel.received_s) * 1e3 if fresh else float("nan")
            self.summary.setpoints_sent += 1
            if phase is Phase.TRACK:
                self._track_count += 1
                self._errors.append(out.position_error_m)
                if fresh:
                    self._latencies.append(latency)
                self.summary.saturated += int(out.saturated)
                if self.progress is not None and now - self._last_progress > 0.2:
                    self._last_progress = now
                    self.progress(t_ref, self.duration_s, out.position_error_m)
            if self._writer is not None:
                sp = out.setpoint
                self._writer.writerow([f"{now:.6f}", f"{vehicle_s:.4f}", f"{t_ref:.4f}", phase.value,
                                       tr.status.mode, *(f"{v:.6g}" for v in out.reference),
                                       *(f"{v:.6g}" for v in measured),
                                       f"{sp.north_m_s:.6g}", f"{sp.east_m_s:.6g}", f"{sp.down_m_s:.6g}",
                                       f"{sp.yaw_rate_rad_s:.6g}", int(out.saturated), f"{latency:.4f}"])
            if not fresh:
                await asyncio.sleep(period / 2)

    async def _supervisor(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(0.02)
            if self._stale.is_set():
                raise FlightAborted(f"{self._stale_reason}: stopped tracking and commanded hold")
            silent = loop.time() - self.transport.status.heartbeat_s
            if silent > self.config.heartbeat_timeout_s:
                raise FlightAborted(f"no heartbeat from the vehicle for {silent:.1f} s")
            if self._phase is Phase.TRACK and self.transport.status.mode != "OFFBOARD":
                mode = self.transport.status.mode
                raise FlightAborted(f"vehicle left OFFBOARD during tracking (now {mode})")

    async def _sequence(self) -> None:
        cfg, tr = self.config, self.transport
        traj = self.controller.trajectory
        alt = -float(traj.sample(0.0).position_m[2])  # the trajectory's height above its origin, m
        start = tr.latest
        assert start is not None
        ground_down = 0.0  # already flying: heights are taken from the local origin (home, for PX4)
        if tr.status.landed_state != "IN_AIR" or not tr.status.armed:
            ground_down = start.position_ned_m[2]  # heights count from where the vehicle takes off
            await tr.arm()
            await tr.takeoff(alt)

            def took_off() -> bool:
                tel = tr.latest
                return (tel is not None and tr.status.mode == "AUTO.LOITER"
                        and abs(ground_down - tel.position_ned_m[2] - alt) < cfg.takeoff_tolerance_m)

            await self._wait_for(took_off, timeout_s=cfg.takeoff_timeout_s, what=f"takeoff to {alt:g} m")
        here = tr.latest
        assert here is not None
        self.controller.origin_ned_m = np.array([here.position_ned_m[0], here.position_ned_m[1], ground_down])
        # setpoints have been streaming since the link opened; make sure PX4's "> 2 Hz for ~1 s" holds
        if self._stream_started_vehicle is None or \
                self._last_vehicle_s - self._stream_started_vehicle < cfg.offboard_warmup_s:
            await self._wait_vehicle_time(cfg.offboard_warmup_s, what="setpoint stream warm-up")
        await tr.start_offboard()
        await self._wait_for(lambda: tr.status.mode == "OFFBOARD", timeout_s=cfg.command_timeout_s,
                             what="the vehicle to report OFFBOARD")
        self._t0_vehicle = self._last_vehicle_s
        self._phase = Phase.TRACK
        await self._wait_for(lambda: self._t_ref(self._last_vehicle_s) >= self.duration_s + cfg.hold_after_s,
                             timeout_s=(self.duration_s + cfg.hold_after_s) * 20 + 30, what="the trajectory")
        self._phase = Phase.HOLD
        self.summary.tracking_s = self._t_ref(self._last_vehicle_s)
        self.summary.reason = "trajectory flown"

    # -- the flight -------------------------------------------------------------------------------------
    async def _first_valid_sample(self) -> None:
        """Wait for a finite sample (position and attitude) before anything is commanded."""
        try:
            async with asyncio.timeout(self.config.connect_timeout_s):
                while not (await self.transport.next_telemetry(timeout_s=self.config.connect_timeout_s)
                           ).is_finite():
                    pass
        except TimeoutError:
            raise FlightAborted("no valid position and attitude telemetry from the vehicle") from None

    async def run(self) -> FlightSummary:
        """Fly the trajectory and land.

        Returns
        -------
        FlightSummary
            With ``completed`` True: the trajectory was flown and the vehicle landed and disarmed.

        Raises
        ------
        FlightAborted
            Stale or invalid telemetry, a lost heartbeat, a failsafe that left OFFBOARD, a wait that timed
            out, or a vehicle that did not land and disarm.
        CommandError
            A command was rejected or not acknowledged (arming or OFFBOARD denied, ...).
        LinkError
            No link to the vehicle.
        ValueError
            The flight log cannot be written.

        Whatever is raised (also ``CancelledError`` on Ctrl-C) is raised after zero velocity, hold, land
        and disarm were attempted, each bounded in time, and after the log was flushed.
        """
        cfg, tr = self.config, self.transport
        if self.log_path is not None:
            try:
                self._file = self.log_path.open("w", newline="")
            except OSError as exc:
                reason = exc.strerror or exc
                raise ValueError(f"cannot write the flight log {self.log_path}: {reason}") from None
            self._writer = csv.writer(self._file)
            self._writer.writerow(LOG_COLUMNS)
        landing: asyncio.Future[None] | None = None
        try:
            await tr.open(timeout_s=cfg.connect_timeout_s)
            await tr.set_telemetry_rate(cfg.rate_hz)
            await self._first_valid_sample()
            try:
                async with asyncio.TaskGroup() as tg:
                    streamer = tg.create_task(self._streamer(), name="streamer")
                    supervisor = tg.create_task(self._supervisor(), name="supervisor")
                    await self._sequence()
                    await self._land_safely(keep_streaming=True)
                    streamer.cancel()
                    supervisor.cancel()
            except* Exception as group:
                raise _first_leaf(group) from None
            st = tr.status
            if st.armed or st.landed_state != "ON_GROUND":
                raise FlightAborted(f"the vehicle did not land and disarm ({st.mode}, {st.landed_state}, "
                                    f"{'armed' if st.armed else 'disarmed'})")
            self.summary.completed = True
        except BaseException as exc:
            if not self.summary.reason or self.summary.reason == "trajectory flown":
                interrupted = isinstance(exc, asyncio.CancelledError | KeyboardInterrupt)
                self.summary.reason = "interrupted" if interrupted else str(exc)
            self.summary.completed = False
            landing = asyncio.ensure_future(self._land_safely(keep_streaming=False))
            with contextlib.suppress(BaseException):  # a second cancel must not cut the landing short
                await asyncio.shield(landing)
            raise
        finally:
            if landing is not None and not landing.done():
                bound = cfg.land_timeout_s + 4 * cfg.command_timeout_s + 1.0
                with contextlib.suppress(BaseException):
                    await asyncio.wait_for(asyncio.shield(landing), bound)
            self._finish()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(tr.close(), 5.0)
        return self.summary

    async def _land_safely(self, *, keep_streaming: bool) -> None:
        """Zero velocity, hold, land, disarm: each step bounded; failures are logged, not raised."""
        cfg, tr = self.config, self.transport
        self._phase = Phase.HOLD
        steps: list[tuple[str, Callable[[], Any], float]] = []
        if not keep_streaming:
            steps.append(("zero velocity", lambda: tr.send_velocity(VelocitySetpointNed.zero()), 1.0))
        if tr.status.armed and tr.status.landed_state != "ON_GROUND":
            steps.append(("hold", tr.hold, cfg.command_timeout_s))
            steps.append(("land", tr.land, cfg.command_timeout_s))
        for name, fn, timeout in steps:
            try:
                await asyncio.wait_for(fn(), timeout)
            except (Exception, TimeoutError) as exc:
                log.warning("%s failed during shutdown: %s", name, exc)
        with contextlib.suppress(FlightAborted):
            await self._wait_for(lambda: tr.status.landed_state == "ON_GROUND" or not tr.status.armed,
                                 timeout_s=cfg.land_timeout_s, what="landing")
        if tr.status.armed and tr.status.landed_state == "ON_GROUND":
            try:
                await asyncio.wait_for(tr.disarm(), cfg.command_timeout_s)
            except (Exception, TimeoutError) as exc:
                log.warning("disarm failed: %s", exc)
        with contextlib.suppress(FlightAborted):  # the heartbeat that shows it follows the ACK
            await self._wait_for(lambda: not tr.status.armed, timeout_s=cfg.command_timeout_s, what="disarm")
        await asyncio.sleep(0)

    def _finish(self) -> None:
        s = self.summary
        if self._errors:
            e = np.asarray(self._errors)
            s.rms_position_error_m = float(np.sqrt(np.mean(e * e)))
            s.max_position_error_m = float(e.max())
        if s.tracking_s == 0.0 and self._t0_vehicle is not None:
            s.tracking_s = self._t_ref(self._last_vehicle_s)
        if s.tracking_s > 0:
            s.setpoint_rate_hz = self._track_count / s.tracking_s
        if self._latencies:
            lat = np.asarray(self._latencies)
            s.latency_ms = {f"p{q}": float(np.percentile(lat, q)) for q in (50, 90, 99)}
            s.latency_ms["max"] = float(lat.max())
        st = self.transport.status
        s.final_mode, s.final_landed_state, s.armed_at_end = st.mode, st.landed_state, st.armed
        if self._file is not None:
            self._file.flush()
            self._file.close()
            self._file = None
            self._writer = None
