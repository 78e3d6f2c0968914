"""A :class:`~offboard.Transport` over MAVSDK 4.x (the native library through its asyncio wrapper).

What this module relies on in MAVSDK 4.1, and how it deals with it:

* Every MAVSDK call runs in the event loop's default executor (``run_in_executor``) and blocks a thread
  until the vehicle answers or MAVSDK's own timeout expires (about 2 s for commands and mode changes, about
  4 s for message-interval requests). Each call here is bounded by ``asyncio.timeout(command_timeout_s)``.
  A call cut short by that timeout keeps its thread until MAVSDK gives up; it is shielded and tracked, and
  :meth:`MavsdkTransport.close` waits (bounded) for such calls before destroying the native instance,
  because a call still blocked in the library when the instance is destroyed never returns (and then
  keeps the interpreter from exiting, as the executor's threads are joined at shutdown).
* Every ``subscribe_*`` stream feeds an unbounded ``asyncio.Queue``. The consumer tasks here only store
  the sample they get: ``asyncio.Queue.get`` does not suspend while the queue holds items, so a backlog
  built while the loop was busy is drained in one go and only the newest sample is kept.
* Subscriptions used: ``position_velocity_ned`` (LOCAL_POSITION_NED; m, m/s; no timestamp),
  ``attitude_euler`` (ATTITUDE; **degrees**, with ``timestamp_us`` from ``time_boot_ms``),
  ``attitude_angular_velocity_body`` (ATTITUDE; body rates in **rad/s**), ``armed`` and ``flight_mode``
  (one sample per HEARTBEAT), ``landed_state`` (EXTENDED_SYS_STATE); and, through the MavlinkDirect
  plugin (the telemetry plugin has no such stream), POSITION_TARGET_LOCAL_NED, whose fields come as JSON
  with ``null`` for the NaN of a field not given.
* MAVSDK's offboard plugin re-sends the last setpoint at 20 Hz on its own, for as long as the plugin lives
  and the vehicle reports OFFBOARD. Nothing here relies on it: the flight loop streams setpoints itself
  and sends zero velocity before it leaves; :meth:`MavsdkTransport.close` replaces a non-zero last
  setpoint by zero and then destroys the plugin, which ends the re-send (the vehicle's offboard-loss
  failsafe then takes over, as with any silent link).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import logging
import math
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any, TypeVar

from mavsdk import LogLevel, log_subscribe, log_unsubscribe
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkConnectionError, MavsdkError
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.info import InfoAsync
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
from mavsdk.asyncio.plugins.offboard import (
    AccelerationNed,
    OffboardAsync,
    PositionNedYaw,
    VelocityBodyYawspeed,
    VelocityNedYaw,
)
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync
from mavsdk.plugins.mavlink_direct import MavlinkMessage

from mavwire import LOCKSTEP_MARK, interval_us
from rrlqr.validation import as_positive_scalar

from ._setpoints import PositionTargetNed, VelocitySetpointNed, wrap_angle
from ._transport import (
    CommandError,
    LinkError,
    TargetEcho,
    Telemetry,
    Transport,
    VehicleStatus,
    check_setpoint_clock,
    parse_url,
)

__all__ = ["MavsdkTransport", "body_from_ned", "forward_native_log", "px4_mode_name"]

logger = logging.getLogger(__name__)

_T = TypeVar("_T")

#: MAVSDK flight mode -> PX4 mode name (``main`` or ``main.sub``, as PX4 and :mod:`mavwire` spell them).
_PX4_MODE_NAMES: dict[FlightMode, str] = {
    FlightMode.UNKNOWN: "UNKNOWN",
    FlightMode.READY: "AUTO.READY",
    FlightMode.TAKEOFF: "AUTO.TAKEOFF",
    FlightMode.HOLD: "AUTO.LOITER",
    FlightMode.MISSION: "AUTO.MISSION",
    FlightMode.RETURN_TO_LAUNCH: "AUTO.RTL",
    FlightMode.LAND: "AUTO.LAND",
    FlightMode.OFFBOARD: "OFFBOARD",
    FlightMode.FOLLOW_ME: "AUTO.FOLLOW_TARGET",
    FlightMode.MANUAL: "MANUAL",
    FlightMode.ALTCTL: "ALTCTL",
    FlightMode.POSCTL: "POSCTL",
    FlightMode.ACRO: "ACRO",
    FlightMode.STABILIZED: "STABILIZED",
    FlightMode.RATTITUDE: "RATTITUDE",
}

#: MAVSDK landed state -> MAV_LANDED_STATE name (as :class:`~offboard.VehicleStatus` holds it).
_LANDED_STATE_NAMES: dict[LandedState, str] = {
    LandedState.UNKNOWN: "UNDEFINED",
    LandedState.ON_GROUND: "ON_GROUND",
    LandedState.IN_AIR: "IN_AIR",
    LandedState.TAKING_OFF: "TAKEOFF",
    LandedState.LANDING: "LANDING",
}

#: MAV_RESULT names (common.xml) of the COMMAND_ACKs that MavlinkDirect hands over as numbers.
_MAV_RESULTS = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
                5: "IN_PROGRESS", 6: "CANCELLED"}

#: How long :meth:`MavsdkTransport.close` waits for MAVSDK calls still blocked in the library, s.
#: Longer than MAVSDK's own timeouts (about 2 s for commands, 4 s for message-interval requests).
_DRAIN_CALLS_S = 5.0
#: Bound of the zero-velocity setpoint sent by :meth:`MavsdkTransport.close`, s.
_CLOSE_ZERO_S = 0.5
#: Bound of the cancellation of the subscription tasks, s.
_CANCEL_TASKS_S = 1.0


_NATIVE_LEVELS = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.INFO, LogLevel.WARN: logging.WARNING,
                  LogLevel.ERROR: logging.ERROR}


#: The logger of the MAVSDK library's own lines (:func:`forward_native_log`): a name logging set-ups refer
#: to, kept as it was before the transports had a room of their own.
NATIVE_LOGGER = "offboard._mavsdk.native"


def forward_native_log(enabled: bool = True) -> None:
    """Send the MAVSDK library's own log lines to :mod:`logging` instead of the terminal (opt-in).

    The native library prints its messages (discovery, timeouts, ...) to the terminal by default. Once
    enabled, each line goes to the logger :data:`NATIVE_LOGGER` (``offboard._mavsdk.native``) at the
    matching level (DEBUG, INFO, WARNING, ERROR), from MAVSDK's own threads, so handlers must be quick. The
    hook is process-wide; ``enabled=False`` gives the terminal output back. Nothing calls this implicitly.

    Parameters
    ----------
    enabled : bool, optional
        Install (default) or remove the hook.
    """
    if not enabled:
        log_unsubscribe()
        return
    native = logging.getLogger(NATIVE_LOGGER)

    def on_line(level: LogLevel, message: str, file: str | None, line: int) -> bool:
        native.log(_NATIVE_LEVELS.get(level, logging.INFO), "%s", message)
        return True  # handled: suppress the default terminal output

    log_subscribe(on_line)


def px4_mode_name(mode: FlightMode) -> str:
    """PX4's name (``"OFFBOARD"``, ``"AUTO.LOITER"``, ...) of a MAVSDK :class:`FlightMode`."""
    return _PX4_MODE_NAMES.get(mode, "UNKNOWN")


def body_from_ned(north_m_s: float, east_m_s: float, yaw_rad: float) -> tuple[float, float]:
    """Rotate a horizontal NED velocity into the vehicle's heading frame.

    Parameters
    ----------
    north_m_s, east_m_s : float
        Horizontal velocity in the local NED frame, m/s.
    yaw_rad : float
        Heading, rad, clockwise from north.

    Returns
    -------
    forward_m_s, right_m_s : float
        ``forward = cos(yaw) vn + sin(yaw) ve`` and ``right = -sin(yaw) vn + cos(yaw) ve``, m/s: the
        velocity along the vehicle's nose and its right side (the frame PX4 reads MAV_FRAME_BODY_NED
        velocities in: rotated by yaw only, the down axis stays vertical).

    Examples
    --------
    >>> [round(v, 12) for v in body_from_ned(1.0, 0.0, math.pi / 2)]  # heading east, flying north
    [0.0, -1.0]
    """
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return c * north_m_s + s * east_m_s, -s * north_m_s + c * east_m_s


class MavsdkTransport(Transport):
    """A link to one PX4-style autopilot through MAVSDK 4.x.

    Parameters
    ----------
    url : str
        Where MAVSDK talks, in its own form: ``udpin://0.0.0.0:14540`` or ``udpin://127.0.0.1:PORT`` to
        listen (PX4 SITL's layout: the vehicle sends first), ``udpout://HOST:PORT`` to talk first (the
        vehicle listens), ``tcpout://HOST:PORT`` / ``tcpin://HOST:PORT`` (TCP client / server),
        ``serial:///dev/DEVICE:BAUD`` (a telemetry radio or a UART). ``udpout`` or ``tcpout`` to
        ``0.0.0.0`` is rejected (MAVSDK refuses it too).
    command_timeout_s : float, optional
        Bound of every command (arm, mode change, rate request, setpoint send), s. MAVSDK gives up by
        itself after about 2 s (4 s for rate requests) and then reports ``TIMEOUT``.

    Raises
    ------
    ValueError
        If ``url`` is not of the forms above or ``command_timeout_s`` is not a finite number > 0.

    Notes
    -----
    Telemetry: each position sample (LOCAL_POSITION_NED) becomes one :class:`~offboard.Telemetry`, combined
    with the latest attitude (ATTITUDE). Before the first attitude sample the yaw and yaw rate are NaN
    (:meth:`Telemetry.is_finite` is then false). ``yaw_rate_rad_s`` is the Euler yaw rate
    ``(q sin(roll) + r cos(roll)) / cos(pitch)`` from the body rates ``q, r``. MAVSDK gives the position
    sample no timestamp, so ``vehicle_time_s`` is the receive time (``received_s``).

    Setpoints: the controller produces a NED velocity and a yaw *rate*. MAVSDK's ``set_velocity_ned`` only
    takes an absolute yaw, so :meth:`send_velocity` uses ``set_velocity_body`` (MAV_FRAME_BODY_NED,
    velocity + yaw rate) with the NED velocity rotated into the heading frame by the latest measured yaw,
    see :func:`body_from_ned`. The heading error of that rotation is the yaw change since the last attitude
    sample (yaw rate times the sample's age).

    Examples
    --------
    >>> async def fly():                                                       # doctest: +SKIP
    ...     link = MavsdkTransport("udpin://0.0.0.0:14540")
    ...     await link.open(timeout_s=10.0)
    ...     try:
    ...         await link.arm()
    ...         await link.takeoff(2.5)
    ...     finally:
    ...         await link.close()
    """

    name = "mavsdk"

    def __init__(self, url: str, *, command_timeout_s: float = 3.0) -> None:
        parse_url(url)  # MAVSDK's grammar; udpout/tcpout to 0.0.0.0 is refused there, as MAVSDK does
        self.url = url
        self.command_timeout_s = as_positive_scalar("command_timeout_s", command_timeout_s)
        self._mavsdk: Mavsdk | None = None
        self._telemetry: TelemetryAsync | None = None
        self._action: ActionAsync | None = None
        self._offboard: OffboardAsync | None = None
        self._direct: MavlinkDirectAsync | None = None
        self._echo: TargetEcho | None = None
        self._system_id = 1  # the autopilot's MAVLink system id, once discovered
        self._tasks: set[asyncio.Task[None]] = set()
        self._calls: set[asyncio.Future[Any]] = set()
        self._opened = False
        self._closed = False
        self._status = VehicleStatus()
        self._latest: Telemetry | None = None
        self._seq = 0
        self._returned_seq = 0
        self._new_sample: asyncio.Event | None = None
        # Latest attitude (rad) and body rates (rad/s); NaN until the first ATTITUDE.
        self._roll_rad = self._pitch_rad = self._yaw_rad = math.nan
        self._yaw_rate_rad_s = math.nan
        self._last_sent: VelocitySetpointNed | None = None
        self._resend: Callable[[], Awaitable[object]] | None = None  # sets the last setpoint again
        self._offboard_stopped = False  # stop_setpoints() was called: no setpoint goes out any more
        self._offboard_destroyed = False

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open" if self._opened else "new"
        return f"MavsdkTransport({self.url!r}, {state})"

    # --- lifecycle ----------------------------------------------------------------------------------
    async def open(self, *, timeout_s: float) -> None:
        """Add the connection and wait for the autopilot (component 1) to be discovered.

        Parameters
        ----------
        timeout_s : float
            Bound of the whole opening, s (discovery takes up to one heartbeat period).

        Raises
        ------
        LinkError
            If MAVSDK refuses the connection or no autopilot is found in ``timeout_s``.
        RuntimeError
            If the transport was opened before.
        ValueError
            If ``timeout_s`` is not a finite number > 0, or the vehicle steps in lockstep with the setpoints
            (:func:`offboard.check_setpoint_clock`: MAVSDK's own re-send would step it).
        """
        as_positive_scalar("timeout_s", timeout_s)
        if self._opened or self._closed:
            raise RuntimeError("a MavsdkTransport can be opened once")
        self._opened = True
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        self._new_sample = asyncio.Event()
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        self._mavsdk = await Mavsdk(config).__aenter__()
        try:
            try:
                async with asyncio.timeout_at(deadline):
                    await self._mavsdk.add_any_connection(self.url)
                remaining = max(deadline - loop.time(), 0.0)
                # MAVSDK ends its own wait; the outer bound only guards against a lost callback.
                async with asyncio.timeout(remaining + 1.0):
                    system = await self._mavsdk.first_autopilot(timeout_s=remaining)
            except MavsdkConnectionError as exc:
                raise LinkError(f"MAVSDK refused the connection {self.url!r}: {exc}") from exc
            except TimeoutError:
                raise LinkError(f"no autopilot found on {self.url!r} within {timeout_s:g} s") from None
            if system is None:
                raise LinkError(f"no autopilot found on {self.url!r} within {timeout_s:g} s")
            self._telemetry = TelemetryAsync(system)
            self._action = ActionAsync(system)
            self._offboard = OffboardAsync(system)
            self._direct = MavlinkDirectAsync(system)
            with contextlib.suppress(TimeoutError, MavsdkError):  # known since discovery; PX4's default else
                async with asyncio.timeout_at(deadline + 1.0):
                    self._system_id = int(await self._tracked(system.get_system_id()))
            self._status.heartbeat_s = self._status.last_message_s = loop.time()
            tel = self._telemetry
            await self._seed_status(tel, deadline)
            check_setpoint_clock(self.name, lockstep=await self._lockstep(InfoAsync(system), deadline),
                                 source="the vehicle says so in its AUTOPILOT_VERSION, as sitl-mock --speed "
                                 "fast does")
            self._spawn("position", tel.subscribe_position_velocity_ned(), self._on_position_velocity)
            self._spawn("attitude", tel.subscribe_attitude_euler(), self._on_euler)
            self._spawn("rates", tel.subscribe_attitude_angular_velocity_body(), self._on_rates)
            self._spawn("armed", tel.subscribe_armed(), self._on_armed)
            self._spawn("mode", tel.subscribe_flight_mode(), self._on_flight_mode)
            self._spawn("landed", tel.subscribe_landed_state(), self._on_landed_state)
            self._spawn("target", self._direct.subscribe_message("POSITION_TARGET_LOCAL_NED"),
                        self._on_position_target)
        except BaseException:
            await self.close()
            raise
        logger.info("MAVSDK link %s open (autopilot found in %.2f s)", self.url,
                    timeout_s - (deadline - loop.time()))

    async def _seed_status(self, tel: TelemetryAsync, deadline: float) -> None:
        """Read the state MAVSDK cached from the discovery heartbeat (streams only report the next one)."""
        try:
            async with asyncio.timeout_at(deadline):
                armed = await self._tracked(tel.armed())
                mode = await self._tracked(tel.flight_mode())
                landed = await self._tracked(tel.landed_state())
        except (TimeoutError, MavsdkError) as exc:
            logger.debug("no cached vehicle state yet: %r", exc)
            return
        self._on_armed(armed)
        self._status.mode = px4_mode_name(mode)
        self._on_landed_state(landed)

    async def _lockstep(self, info: InfoAsync, deadline: float) -> bool:
        """Whether the vehicle says it steps in lockstep (its AUTOPILOT_VERSION uid, see LOCKSTEP_MARK).

        MAVSDK asks for AUTOPILOT_VERSION on discovery; a vehicle that has not sent it within 1 s (or by
        ``deadline``) is taken for one that does not step in lockstep (PX4 sends it at once).
        """
        loop = asyncio.get_running_loop()
        end = min(deadline, loop.time() + 1.0)
        while True:
            try:
                async with asyncio.timeout(max(0.05, end - loop.time())):
                    ident = await self._tracked(info.get_identification())
                return (int(ident.legacy_uid) >> 32).to_bytes(4, "big") == LOCKSTEP_MARK
            except (TimeoutError, MavsdkError) as exc:
                if loop.time() >= end:
                    logger.debug("no AUTOPILOT_VERSION from the vehicle: %r", exc)
                    return False
            await asyncio.sleep(0.05)

    async def close(self) -> None:
        """Close the link: idempotent and bounded (a few ms normally, at most about 7 s).

        A non-zero last setpoint is first replaced by zero velocity (bounded by 0.5 s), so that neither
        MAVSDK's re-send nor the vehicle keeps flying it; the mode is left to the vehicle. Then the
        subscription tasks are cancelled, MAVSDK calls still blocked in the library are waited for
        (their own timeout ends them), the plugins are destroyed (ending the 20 Hz re-send) and the MAVSDK
        instance is destroyed.
        """
        if self._closed:
            return
        self._closed = True
        if self._new_sample is not None:
            self._new_sample.set()  # wake waiters: they see the link closed
        try:
            await self._zero_before_close()
            await self._cancel_tasks()
            await self._drain_calls()
        finally:
            offboard = None if self._offboard_destroyed else self._offboard
            for plugin in (offboard, self._action, self._telemetry, self._direct):
                if plugin is not None:
                    try:
                        plugin.destroy()
                    except Exception:  # pragma: no cover - defensive: the instance is going anyway
                        logger.exception("destroying a MAVSDK plugin failed")
            self._offboard = self._action = self._telemetry = self._direct = None
            mavsdk, self._mavsdk = self._mavsdk, None
            if mavsdk is not None:
                await mavsdk.__aexit__(None, None, None)
            logger.info("MAVSDK link %s closed", self.url)

    async def _zero_before_close(self) -> None:
        last = self._last_sent
        if (self._offboard is None or self._offboard_stopped or last is None
                or last == VelocitySetpointNed.zero()):
            return
        try:
            zero = VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0)
            async with asyncio.timeout(_CLOSE_ZERO_S):
                await self._tracked(self._offboard.set_velocity_body(zero))
            self._last_sent = VelocitySetpointNed.zero()
        except (TimeoutError, MavsdkError) as exc:
            logger.warning("zero velocity before closing not sent: %r", exc)

    async def _cancel_tasks(self) -> None:
        tasks, self._tasks = set(self._tasks), set()
        for task in tasks:
            task.cancel()
        if tasks:
            _done, pending = await asyncio.wait(tasks, timeout=_CANCEL_TASKS_S)
            if pending:  # pragma: no cover - a cancelled consumer has nothing to wait for
                logger.warning("%d telemetry tasks did not stop in %g s", len(pending), _CANCEL_TASKS_S)

    async def _drain_calls(self) -> None:
        calls = set(self._calls)
        if not calls:
            return
        logger.debug("waiting for %d MAVSDK calls to return before closing", len(calls))
        _done, pending = await asyncio.wait(calls, timeout=_DRAIN_CALLS_S)
        if pending:
            logger.warning("%d MAVSDK calls still blocked after %g s; destroying the instance anyway",
                           len(pending), _DRAIN_CALLS_S)

    # --- telemetry ----------------------------------------------------------------------------------
    @property
    def status(self) -> VehicleStatus:
        """Latest armed state, PX4 mode name, landed state and heartbeat time (a copy)."""
        return dataclasses.replace(self._status)

    @property
    def latest(self) -> Telemetry | None:
        """Latest telemetry sample, or ``None`` before the first."""
        return self._latest

    @property
    def latest_target(self) -> TargetEcho | None:
        """The newest POSITION_TARGET_LOCAL_NED (MAVSDK's MavlinkDirect plugin; timed by its receipt)."""
        return self._echo

    @property
    def link_stats(self) -> dict[str, int]:
        """Always zero: MAVSDK gives position samples no vehicle timestamp, so order cannot be checked here.

        ``vehicle_time_s`` is the receive time, which never runs backwards.
        """
        return {"duplicates": 0, "reordered": 0}

    async def next_telemetry(self, *, timeout_s: float) -> Telemetry:
        """Wait for a sample newer than the one this method returned last.

        Returns at once if one arrived in the meantime (always the newest, never a queued older one).

        Raises
        ------
        TimeoutError
            If none arrives within ``timeout_s``.
        LinkError
            If the transport is not open, or is closed while waiting.
        """
        async with asyncio.timeout(timeout_s):
            while True:
                self._require_open()
                if self._seq > self._returned_seq and self._latest is not None:
                    self._returned_seq = self._seq
                    return self._latest
                assert self._new_sample is not None
                await self._new_sample.wait()

    async def set_telemetry_rate(self, rate_hz: float) -> None:
        """Ask for LOCAL_POSITION_NED and ATTITUDE at ``rate_hz`` (MAV_CMD_SET_MESSAGE_INTERVAL).

        ATTITUDE carries both the Euler angles and the body rates MAVSDK reports.

        Raises
        ------
        ValueError
            If ``rate_hz`` is not a finite number > 0.
        CommandError
            If the vehicle refuses or does not answer within ``command_timeout_s``.
        """
        as_positive_scalar("rate_hz", rate_hz)
        tel = self._plugin(self._telemetry)
        await self._command("set_telemetry_rate",
                            lambda: tel.set_rate_position_velocity_ned(float(rate_hz)),
                            lambda: tel.set_rate_attitude_euler(float(rate_hz)))

    async def set_target_rate(self, rate_hz: float) -> None:
        """Ask for POSITION_TARGET_LOCAL_NED at ``rate_hz`` (SET_MESSAGE_INTERVAL through MavlinkDirect).

        Raises
        ------
        ValueError
            If ``rate_hz`` is not a finite number > 0.
        CommandError
            If the vehicle refuses (the MAV_RESULT name) or does not answer within ``command_timeout_s``.
        """
        as_positive_scalar("rate_hz", rate_hz)
        direct = self._plugin(self._direct)
        fields = {"target_system": self._system_id, "target_component": 1, "command": 511, "confirmation": 0,
                  "param1": 85.0, "param2": interval_us(rate_hz), "param3": 0.0, "param4": 0.0, "param5": 0.0,
                  "param6": 0.0, "param7": 0.0}  # MAV_CMD_SET_MESSAGE_INTERVAL, POSITION_TARGET_LOCAL_NED
        command = MavlinkMessage(message_name="COMMAND_LONG", target_system_id=self._system_id,
                                 target_component_id=1, fields_json=json.dumps(fields))
        acks: list[Any] = []

        async def send() -> None:
            acks.append(await direct.send_command(command))

        await self._command("set_target_rate", send)
        result = json.loads(acks[0].fields_json or "{}").get("result") if acks else None
        if result != 0:
            raise CommandError("set_target_rate", _MAV_RESULTS.get(result, str(result)))

    # --- commands -----------------------------------------------------------------------------------
    async def arm(self) -> None:
        """Arm (MAV_CMD_COMPONENT_ARM_DISARM). Raises :class:`CommandError` if refused or unanswered."""
        action = self._plugin(self._action)
        await self._command("arm", action.arm)

    async def disarm(self) -> None:
        """Disarm. Raises :class:`CommandError` if refused (e.g. in the air) or unanswered."""
        action = self._plugin(self._action)
        await self._command("disarm", action.disarm)

    async def takeoff(self, altitude_m: float) -> None:
        """Set MIS_TAKEOFF_ALT to ``altitude_m`` (m above home), then command a takeoff (AUTO.TAKEOFF).

        Both steps share one ``command_timeout_s``; the takeoff is not sent if the first step fails.

        Raises
        ------
        ValueError
            If ``altitude_m`` is not a finite number > 0.
        CommandError
            If either step is refused or unanswered.
        """
        as_positive_scalar("altitude_m", altitude_m)
        action = self._plugin(self._action)
        await self._command("takeoff", lambda: action.set_takeoff_altitude(float(altitude_m)), action.takeoff)

    async def land(self) -> None:
        """Land where the vehicle is (AUTO.LAND). Raises :class:`CommandError` if refused or unanswered."""
        action = self._plugin(self._action)
        await self._command("land", action.land)

    async def hold(self) -> None:
        """Switch to Hold (AUTO.LOITER). Raises :class:`CommandError` if refused or unanswered."""
        action = self._plugin(self._action)
        await self._command("hold", action.hold)

    async def start_offboard(self) -> None:
        """Switch to OFFBOARD (MAVSDK ``offboard.start()``).

        A setpoint must have been sent first (:meth:`send_velocity`); otherwise MAVSDK refuses locally
        with ``NO_SETPOINT_SET``. PX4 itself wants setpoints streaming faster than 2 Hz before it accepts.
        MAVSDK also forgets the setpoint on every heartbeat that does not show OFFBOARD (while no start
        was asked for in the last 3 s), until the next setpoint is set: the last setpoint is therefore set
        again right before the start. A heartbeat between the two still gives ``NO_SETPOINT_SET``, a
        refusal that passes (the flight retries it).

        Raises
        ------
        CommandError
            If refused (``NO_SETPOINT_SET``, ``COMMAND_DENIED``, ...) or unanswered (``TIMEOUT``).
        """
        offboard = self._plugin(self._offboard)
        resend = () if self._resend is None or self._offboard_stopped else (self._resend,)
        await self._command("start_offboard", *resend, offboard.start)

    async def send_velocity(self, setpoint: VelocitySetpointNed) -> None:
        """Send one velocity setpoint: local NED velocity (m/s) and yaw rate (rad/s).

        Sent as MAVSDK ``set_velocity_body`` (MAV_FRAME_BODY_NED, velocity + yaw rate in deg/s): the
        horizontal NED velocity is rotated into the heading frame by the latest measured yaw
        (:func:`body_from_ned`); the down velocity and the yaw rate need no rotation.

        Raises
        ------
        ValueError
            If any field of ``setpoint`` is not finite (nothing is sent).
        LinkError
            If the setpoint has a horizontal velocity and no attitude has been received yet (the
            rotation needs the yaw; a zero horizontal velocity is always sent).
        CommandError
            If MAVSDK refuses the setpoint or does not take it within ``command_timeout_s``.
        """
        offboard = self._sendable("setpoint", setpoint, VelocitySetpointNed)
        if setpoint.north_m_s == 0.0 and setpoint.east_m_s == 0.0:
            forward, right = 0.0, 0.0
        elif math.isfinite(self._yaw_rad):
            forward, right = body_from_ned(setpoint.north_m_s, setpoint.east_m_s, self._yaw_rad)
        else:
            raise LinkError("no attitude received yet: cannot rotate the velocity into the heading frame")
        body = VelocityBodyYawspeed(forward, right, setpoint.down_m_s, math.degrees(setpoint.yaw_rate_rad_s))
        def send() -> Awaitable[object]:
            return offboard.set_velocity_body(body)

        await self._command("send_velocity", send)
        self._last_sent, self._resend = setpoint, send

    def _sendable(self, what: str, value: Any, kind: type) -> Any:
        """The offboard plugin, once ``value`` is a finite ``kind`` and setpoints were not stopped."""
        if not isinstance(value, kind):
            raise ValueError(f"{what} must be a {kind.__name__}, got {type(value).__name__}")
        if not value.is_finite():
            raise ValueError(f"{what} must be finite, got {value}")
        offboard = self._plugin(self._offboard)
        if self._offboard_stopped:
            raise LinkError("setpoints were stopped (stop_setpoints): none is sent any more")
        return offboard

    async def send_position_target(self, target: PositionTargetNed) -> None:
        """Send one position target with velocity and acceleration feed-forward and absolute yaw.

        Sent as MAVSDK ``set_position_velocity_acceleration_ned`` (MAV_FRAME_LOCAL_NED; yaw in degrees).

        Raises
        ------
        ValueError
            If any field of ``target`` is not finite (nothing is sent).
        LinkError
            After :meth:`stop_setpoints`.
        CommandError
            If MAVSDK refuses the setpoint or does not take it within ``command_timeout_s``.
        """
        offboard = self._sendable("target", target, PositionTargetNed)
        yaw_deg = math.degrees(target.yaw_rad)
        pos = PositionNedYaw(target.north_m, target.east_m, target.down_m, yaw_deg)
        vel = VelocityNedYaw(target.north_m_s, target.east_m_s, target.down_m_s, yaw_deg)
        acc = AccelerationNed(target.north_m_s2, target.east_m_s2, target.down_m_s2)
        def send() -> Awaitable[object]:
            return offboard.set_position_velocity_acceleration_ned(pos, vel, acc)

        await self._command("send_position_target", send)
        self._resend = send

    async def stop_setpoints(self) -> None:
        """End MAVSDK's 20 Hz re-send of the last setpoint, without a mode change.

        MAVSDK's ``offboard.stop()`` would also request Hold (and could cut a landing short), so the
        offboard plugin is destroyed instead, which ends the re-send at once; :meth:`send_velocity` then
        raises :class:`LinkError`. Idempotent.
        """
        offboard, self._offboard_stopped = self._offboard, True
        if offboard is None or self._offboard_destroyed:
            return
        self._offboard_destroyed = True
        try:
            offboard.destroy()
        except Exception:  # pragma: no cover - defensive
            logger.exception("destroying the MAVSDK offboard plugin failed")
        logger.info("MAVSDK setpoint re-send stopped")

    # --- internals ----------------------------------------------------------------------------------
    def _require_open(self) -> None:
        if self._closed:
            raise LinkError("the MAVSDK link is closed")
        if not self._opened or self._offboard is None:
            raise LinkError("the MAVSDK link is not open (call open() first)")

    def _plugin(self, plugin: _T | None) -> _T:
        self._require_open()
        assert plugin is not None
        return plugin

    def _tracked(self, call: Awaitable[_T]) -> Awaitable[_T]:
        """Run a MAVSDK call as a task that outlives a timeout, and keep it until it returns.

        The caller awaits it shielded: a timeout or a cancellation of the caller leaves the executor thread
        to MAVSDK's own timeout, and :meth:`close` waits for it before destroying the instance.
        """
        task = asyncio.ensure_future(call)
        self._calls.add(task)
        task.add_done_callback(self._call_done)
        return asyncio.shield(task)

    def _call_done(self, task: asyncio.Future[Any]) -> None:
        self._calls.discard(task)
        if not task.cancelled() and task.exception() is not None:  # retrieved: no "never retrieved" noise
            logger.debug("MAVSDK call ended with %r", task.exception())

    async def _command(self, name: str, *calls: Callable[[], Awaitable[object]]) -> None:
        """Run MAVSDK calls in sequence within one ``command_timeout_s``; map failures to CommandError."""
        try:
            async with asyncio.timeout(self.command_timeout_s):
                for call in calls:
                    await self._tracked(call())
        except TimeoutError:
            logger.warning("%s: no answer within %g s", name, self.command_timeout_s)
            raise CommandError(name, "TIMEOUT") from None
        except MavsdkError as exc:
            result = getattr(getattr(exc, "result", None), "name", None) or type(exc).__name__
            logger.warning("%s failed: %s", name, result)
            raise CommandError(name, result) from exc
        logger.debug("%s done", name)

    def _spawn(self, what: str, stream: AsyncIterator[_T], handle: Callable[[_T], None]) -> None:
        task = asyncio.create_task(self._consume(what, stream, handle), name=f"mavsdk-{what}")
        self._tasks.add(task)

    async def _consume(self, what: str, stream: AsyncIterator[_T], handle: Callable[[_T], None]) -> None:
        # ``handle`` never awaits, so a backlog in MAVSDK's queue is drained without yielding to the loop.
        try:
            async for sample in stream:
                try:
                    handle(sample)
                except Exception:
                    logger.exception("bad %s sample from MAVSDK: %r", what, sample)
        except Exception:
            logger.exception("MAVSDK %s subscription failed", what)
        finally:
            with contextlib.suppress(Exception):
                await stream.aclose()  # type: ignore[attr-defined]

    def _on_position_velocity(self, pv: Any) -> None:
        assert self._new_sample is not None
        now = asyncio.get_running_loop().time()
        self._status.last_message_s = now
        pos, vel = pv.position, pv.velocity
        self._latest = Telemetry(
            received_s=now,
            position_ned_m=(float(pos.north_m), float(pos.east_m), float(pos.down_m)),
            velocity_ned_m_s=(float(vel.north_m_s), float(vel.east_m_s), float(vel.down_m_s)),
            yaw_rad=self._yaw_rad,
            yaw_rate_rad_s=self._yaw_rate_rad_s,
            vehicle_time_s=now,  # PositionVelocityNed carries no timestamp
        )
        self._seq += 1
        event, self._new_sample = self._new_sample, asyncio.Event()
        event.set()

    def _on_position_target(self, message: Any) -> None:
        if (message.system_id, message.component_id) != (self._system_id, 1):  # the autopilot's only
            return
        f = json.loads(message.fields_json)  # fields not given (NaN on the wire) come as null
        if f.get("coordinate_frame") != 1:  # MAV_FRAME_LOCAL_NED
            return
        now = asyncio.get_running_loop().time()
        self._status.last_message_s = now
        self._echo = TargetEcho.from_message(now, now, int(f.get("type_mask", 0)),
                                             (f.get("x"), f.get("y"), f.get("z")),
                                             (f.get("vx"), f.get("vy"), f.get("vz")), f.get("yaw"),
                                             f.get("yaw_rate"))

    def _on_euler(self, euler: Any) -> None:
        self._status.last_message_s = asyncio.get_running_loop().time()
        self._roll_rad = math.radians(euler.roll_deg)
        self._pitch_rad = math.radians(euler.pitch_deg)
        self._yaw_rad = float(wrap_angle(math.radians(euler.yaw_deg)))

    def _on_rates(self, rates: Any) -> None:
        q, r = float(rates.pitch_rad_s), float(rates.yaw_rad_s)
        roll, pitch = self._roll_rad, self._pitch_rad
        if math.isfinite(roll) and math.isfinite(pitch) and math.cos(pitch) > 1e-3:
            self._yaw_rate_rad_s = (q * math.sin(roll) + r * math.cos(roll)) / math.cos(pitch)
        else:
            self._yaw_rate_rad_s = r

    def _on_armed(self, armed: bool) -> None:
        self._status.armed = bool(armed)
        self._status.last_message_s = asyncio.get_running_loop().time()

    def _on_flight_mode(self, mode: FlightMode) -> None:
        # MAVSDK reports the flight mode once per HEARTBEAT: this is the heartbeat clock.
        self._status.mode = px4_mode_name(mode)
        self._status.heartbeat_s = self._status.last_message_s = asyncio.get_running_loop().time()
        self._status.heartbeat_vehicle_s = math.nan if self._latest is None else self._latest.vehicle_time_s

    def _on_landed_state(self, state: LandedState) -> None:
        self._status.landed_state = _LANDED_STATE_NAMES.get(state, "UNDEFINED")
        self._status.last_message_s = asyncio.get_running_loop().time()
