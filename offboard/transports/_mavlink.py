"""The default transport: pymavlink's MAVLink 2 codec over the link layer of :mod:`mavwire`.

Only the generated codec (``pymavlink.dialects.v20.common``) is used; ``mavutil`` is not (it has module
globals, selects its dialect through environment variables and swallows send errors). A malformed packet
is counted and logged, never raised.

Links (MAVSDK's URL forms, the same grammar and code as the mock vehicle's): ``udpin://HOST:PORT`` binds
HOST:PORT and answers whoever speaks (PX4 SITL's layout, the vehicle sends first); ``udpout://HOST:PORT``
binds an ephemeral port and speaks first (our heartbeat), so that a vehicle listening on HOST:PORT learns
where to send; ``tcpout://HOST:PORT`` connects to a vehicle's TCP server (and reconnects while the link is
down), ``tcpin://HOST:PORT`` waits for the vehicle to connect; ``serial:///dev/DEVICE:BAUD`` a telemetry
radio or a companion computer's UART. A byte stream is re-framed into whole MAVLink frames by the link.
A :class:`mavwire.Link` object (one end of :func:`mavwire.link_pair`) may be given instead of a URL.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import Callable
from typing import Any, TypeVar

from pymavlink.dialects.v20 import common as mavlink2

from mavwire import FlightMode, Link, create_link, interval_us, mode_from_custom_mode, parse_packet
from mavwire import parse_url as parse_link_url

from ._setpoints import PositionTargetNed, VelocitySetpointNed
from ._transport import (
    CommandError,
    LinkError,
    TargetEcho,
    Telemetry,
    Transport,
    VehicleRestart,
    VehicleStatus,
    parse_url,
)

__all__ = ["PymavlinkTransport"]

log = logging.getLogger(__name__)

_LANDED = {k: e.name.removeprefix("MAV_LANDED_STATE_") for k, e in mavlink2.enums["MAV_LANDED_STATE"].items()}
_RESULTS = {k: e.name.removeprefix("MAV_RESULT_") for k, e in mavlink2.enums["MAV_RESULT"].items()}
#: SET_POSITION_TARGET_LOCAL_NED type_mask: use velocity and yaw rate, ignore position, acceleration, yaw.
VELOCITY_YAW_RATE_MASK = 0x05C7
#: SET_POSITION_TARGET_LOCAL_NED type_mask: use position, velocity, acceleration and yaw; ignore yaw rate.
POSITION_VELOCITY_ACCELERATION_YAW_MASK = 0x0800
#: A vehicle whose clock goes back by more than this (s) in this many consecutive, increasing position
#: samples has restarted; a datagram reordered on the way is late by far less, and comes alone.
RESTART_CLOCK_BACK_S = 1.0
RESTART_SAMPLES = 3
#: Our heartbeat's period, s, on the local clock and on the vehicle's (MAVLink's 1 Hz).
HEARTBEAT_PERIOD_S = 1.0
#: Sends of a command (or a parameter) within ``command_timeout_s`` before it counts as unanswered.
SEND_ATTEMPTS = 5

_T = TypeVar("_T")


class PymavlinkTransport(Transport):
    """A :class:`~offboard.Transport` with pymavlink's codec over UDP, TCP, a serial port or in process.

    Parameters
    ----------
    url : str or mavwire.Link
        ``udpin://HOST:PORT`` (listen), ``udpout://HOST:PORT`` (talk first), ``tcpout://HOST:PORT``
        (connect), ``tcpin://HOST:PORT`` (wait for the vehicle to connect), ``serial:///dev/DEVICE:BAUD``;
        or a link object, e.g. one end of :func:`mavwire.link_pair` (the other given to the mock
        vehicle) for a flight without a socket. Remote hosts are allowed (a real vehicle).
    system_id, component_id : int
        Our MAVLink identity (a ground station: 255 / MAV_COMP_ID_MISSIONPLANNER 190 by default).
    command_timeout_s : float
        Total time to wait for a COMMAND_ACK; the command is sent up to 5 times within it.
    """

    name = "pymavlink"

    def __init__(self, url: str | Link, *, system_id: int = 255, component_id: int = 190,
                 command_timeout_s: float = 2.0) -> None:
        if isinstance(url, Link):
            self._link = url
            self.url = url.url
            self._scheme, self._host, self._port = url.endpoint.mode, url.endpoint.host, url.endpoint.port
        else:
            self.url = url
            self._scheme, self._host, self._port = parse_url(url)
            self._link = create_link(parse_link_url(url, allow_remote=True))
        self._datagram = self._scheme in ("udpin", "udpout")
        self._mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._mav.robust_parsing = True
        self._command_timeout_s = float(command_timeout_s)
        self._link_open = False
        self._remote: tuple[str, int] | None = None
        self._target = (1, 1)
        self._status = VehicleStatus()
        self._latest: Telemetry | None = None
        self._returned: Telemetry | None = None
        self._echo: TargetEcho | None = None
        self._yaw = (math.nan, math.nan)  # no sample is valid before the first ATTITUDE
        self._new_sample = asyncio.Event()
        self._heartbeat_seen = asyncio.Event()
        self._acks: dict[int, asyncio.Future[int]] = {}
        self._param_waits: dict[str, asyncio.Future[float]] = {}
        self._tasks: list[asyncio.Task[Any]] = []
        self.counters = {"rx_messages": 0, "rx_malformed": 0, "tx_messages": 0, "statustext": 0,
                         "telemetry_duplicates": 0, "telemetry_reordered": 0, "restarts": 0}
        self._attitude_ms = -1  # time_boot_ms of the attitude in use
        self._after_restart: list[Telemetry] = []  # consecutive samples from a clock that went back
        self._state_at_latest = (False, "UNKNOWN", "UNDEFINED")  # armed, mode, landed at the latest sample
        #: Called with the bytes of every MAVLink packet sent and received (for a telemetry log).
        self.packet_sink: Any = None
        self._takeoff_alt_m: float | None = None  # MIS_TAKEOFF_ALT as the vehicle echoed it
        self.statustexts: list[str] = []
        self._handlers: dict[str, Any] = {}  # message type -> its _on_<type> method, or None
        self._heartbeat_sent = (-math.inf, math.nan)  # our last heartbeat: local time, the vehicle's, s

    # ------------------------------------------------------------------------------------------------
    @property
    def status(self) -> VehicleStatus:
        """Latest armed state, mode, landed state, and the times of the last heartbeat and message."""
        return self._status

    @property
    def latest(self) -> Telemetry | None:
        """Latest telemetry sample (newest by the vehicle's ``time_boot_ms``), ``None`` before the first."""
        return self._latest

    @property
    def latest_target(self) -> TargetEcho | None:
        """The newest POSITION_TARGET_LOCAL_NED (by ``time_boot_ms``; one arriving late is dropped)."""
        return self._echo

    @property
    def link_stats(self) -> dict[str, int]:
        """Samples dropped as ``duplicates`` (same ``time_boot_ms``) or ``reordered`` (older than newest)."""
        return {"duplicates": self.counters["telemetry_duplicates"],
                "reordered": self.counters["telemetry_reordered"]}

    async def open(self, *, timeout_s: float = 10.0) -> None:
        """Open the link and wait for the autopilot's heartbeat (:class:`LinkError` after ``timeout_s``)."""
        try:
            await self._link.open(lambda data, channel: self._on_datagram(data, channel.peer))
        except (OSError, RuntimeError) as exc:
            raise LinkError(f"cannot open {self.url}: {getattr(exc, 'strerror', None) or exc}") from None
        self._link_open = True
        if self._scheme == "udpout":
            self._remote = (self._host, self._port)
        elif not self._datagram:  # a stream or an in-process end has one destination: the link itself
            self._remote = self._link.local_address
        self._tasks.append(asyncio.create_task(self._heartbeat_loop(), name="gcs-heartbeat"))
        try:
            async with asyncio.timeout(timeout_s):
                await self._heartbeat_seen.wait()
        except TimeoutError:
            why = getattr(self._link, "last_error", None)
            await self.close()
            raise LinkError(f"no autopilot heartbeat on {self.url} within {timeout_s:g} s"
                            + (f" (cannot connect: {why})" if why else "")) from None

    async def close(self) -> None:
        """Stop the heartbeat and close the endpoint (idempotent)."""
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        self._tasks.clear()
        if self._link_open:
            self._link_open = False
            await self._link.close()

    async def __aenter__(self) -> PymavlinkTransport:
        """The transport itself (call :meth:`open` first or inside); closed on exit."""
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # ------------------------------------------------------------------------------------------------
    def _send(self, msg: Any) -> None:
        if not self._link_open or self._remote is None:
            return
        buf = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        if self._link.send(buf, self._remote if self._datagram else None):
            self.counters["tx_messages"] += 1
            if self.packet_sink is not None:
                self.packet_sink(buf)

    def _send_heartbeat(self) -> None:
        self._send(self._mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                                              mavlink2.MAV_STATE_ACTIVE))
        self._heartbeat_sent = (asyncio.get_running_loop().time(),
                                math.nan if self._latest is None else self._latest.vehicle_time_s)

    async def _heartbeat_loop(self) -> None:
        """Our heartbeat, once a second on the local clock or the vehicle's, whichever comes first.

        The vehicle's clock (the samples' ``time_boot_ms``, see :meth:`_on_local_position_ned`) keeps the
        data link of a lockstep vehicle that runs ahead of real time alive: its data-link-loss failsafe counts
        its own time. On a vehicle in real time the two clocks agree and the heartbeat stays at 1 Hz.
        """
        loop = asyncio.get_running_loop()
        while True:
            wait = self._heartbeat_sent[0] + HEARTBEAT_PERIOD_S - loop.time()
            if wait > 0:
                await asyncio.sleep(wait)
            else:
                self._send_heartbeat()

    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            msgs = parse_packet(self._mav, data)
        except Exception as exc:  # the codec raises on some corrupt input even when robust
            self.counters["rx_malformed"] += 1
            log.debug("malformed datagram from %s: %s", addr, exc)
            return
        handlers = self._handlers
        for m in msgs:
            kind = m.get_type()
            if kind == "BAD_DATA":
                self.counters["rx_malformed"] += 1
                continue
            self.counters["rx_messages"] += 1
            if self.packet_sink is not None:
                self.packet_sink(bytes(m.get_msgbuf()))
            if m.get_srcSystem() == self._target[0] and kind != "HEARTBEAT":
                self._status.last_message_s = asyncio.get_running_loop().time()
            handler = handlers.get(kind)
            if handler is None and kind not in handlers:  # looked up once per message type
                handler = handlers[kind] = getattr(self, f"_on_{kind.lower()}", None)
            if handler is not None:
                handler(m, addr)

    def _on_heartbeat(self, m: Any, addr: tuple[str, int]) -> None:
        if m.type == mavlink2.MAV_TYPE_GCS or m.autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
            return
        self._remote = addr
        self._target = (m.get_srcSystem(), m.get_srcComponent())
        st = self._status
        st.armed = bool(m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        mode = mode_from_custom_mode(m.custom_mode)
        st.mode = str(mode) if mode is not None else f"PX4({m.custom_mode:#x})"
        st.heartbeat_s = st.last_message_s = asyncio.get_running_loop().time()
        st.heartbeat_vehicle_s = math.nan if self._latest is None else self._latest.vehicle_time_s
        self._heartbeat_seen.set()

    def _on_attitude(self, m: Any, addr: tuple[str, int]) -> None:
        if m.time_boot_ms < self._attitude_ms:  # an older attitude than the one in use: a reordered datagram
            return
        self._attitude_ms = m.time_boot_ms
        self._yaw = (float(m.yaw), float(m.yawspeed))

    def _on_local_position_ned(self, m: Any, addr: tuple[str, int]) -> None:
        # The vehicle's own clock orders the samples: one no newer than the latest is a duplicate (same
        # time_boot_ms) or a reordered datagram (older), counted and dropped; unless the clock went back for
        # good (RESTART_SAMPLES increasing samples, each RESTART_CLOCK_BACK_S older than the latest): the
        # vehicle restarted, and its samples count from then on.
        t_s = m.time_boot_ms / 1000.0
        now = asyncio.get_running_loop().time()
        sample = Telemetry(now, (float(m.x), float(m.y), float(m.z)), (float(m.vx), float(m.vy), float(m.vz)),
                           self._yaw[0], self._yaw[1], t_s)
        latest = self._latest
        if latest is not None and t_s <= latest.vehicle_time_s:
            key = "telemetry_duplicates" if t_s == latest.vehicle_time_s else "telemetry_reordered"
            self.counters[key] += 1
            back = self._after_restart
            if latest.vehicle_time_s - t_s <= RESTART_CLOCK_BACK_S or (
                    back and t_s <= back[-1].vehicle_time_s):
                self._after_restart = []
                return
            back.append(sample)
            if len(back) < RESTART_SAMPLES:
                return
            self._restarted(latest, latest.vehicle_time_s - back[0].vehicle_time_s)
            sample = Telemetry(now, sample.position_ned_m, sample.velocity_ned_m_s, math.nan, math.nan, t_s)
        self._after_restart = []
        self._latest = sample
        st = self._status
        self._state_at_latest = (st.armed, st.mode, st.landed_state)
        self._new_sample.set()
        hb_wall, hb_vehicle = self._heartbeat_sent
        if math.isnan(hb_vehicle):  # no sample had come before our last heartbeat: count from this one
            self._heartbeat_sent = (hb_wall, t_s)
        elif t_s - hb_vehicle >= HEARTBEAT_PERIOD_S and self._link_open:
            # a second of the vehicle's clock: the heartbeat goes once the flight has answered this sample
            self._heartbeat_sent = (now, t_s)
            asyncio.get_running_loop().call_soon(self._send_heartbeat)

    def _restarted(self, last: Telemetry, clock_back_s: float) -> None:
        """The vehicle rebooted: keep what it said before, and take its new clock (attitude included)."""
        st = self._status
        armed, mode, landed = self._state_at_latest  # the heartbeat may already be the new boot's
        st.restarts += 1
        st.restart = VehicleRestart(asyncio.get_running_loop().time(), clock_back_s, last, armed, mode,
                                    landed)
        self._attitude_ms, self._yaw = -1, (math.nan, math.nan)
        self._echo = None  # the new boot's setpoint echoes start a new clock too
        self.counters["restarts"] = st.restarts
        log.warning("the vehicle restarted: its clock went back %.1f s (it was %s, %s, %s)", clock_back_s,
                    mode, landed, "armed" if armed else "disarmed")

    def _on_position_target_local_ned(self, m: Any, addr: tuple[str, int]) -> None:
        if m.get_srcSystem() != self._target[0] or m.coordinate_frame != mavlink2.MAV_FRAME_LOCAL_NED:
            return
        t_s = m.time_boot_ms / 1000.0
        if self._echo is not None and t_s <= self._echo.vehicle_time_s:
            return
        self._echo = TargetEcho.from_message(asyncio.get_running_loop().time(), t_s, m.type_mask,
                                             (m.x, m.y, m.z), (m.vx, m.vy, m.vz), m.yaw, m.yaw_rate)

    def _on_extended_sys_state(self, m: Any, addr: tuple[str, int]) -> None:
        self._status.landed_state = _LANDED.get(m.landed_state, "UNDEFINED")

    def _on_command_ack(self, m: Any, addr: tuple[str, int]) -> None:
        fut = self._acks.get(m.command)
        if fut is not None and not fut.done() and m.result != mavlink2.MAV_RESULT_IN_PROGRESS:
            fut.set_result(int(m.result))

    def _on_param_value(self, m: Any, addr: tuple[str, int]) -> None:
        pid = m.param_id.rstrip("\x00") if isinstance(m.param_id, str) else m.param_id
        fut = self._param_waits.get(pid)
        if fut is not None and not fut.done():
            fut.set_result(float(m.param_value))

    def _on_statustext(self, m: Any, addr: tuple[str, int]) -> None:
        text = m.text.rstrip("\x00") if isinstance(m.text, str) else str(m.text)
        self.counters["statustext"] += 1
        self.statustexts.append(text)
        del self.statustexts[:-50]
        log.info("vehicle: %s", text)

    # ------------------------------------------------------------------------------------------------
    async def next_telemetry(self, *, timeout_s: float) -> Telemetry:
        """Wait for a sample newer than the one last returned; ``TimeoutError`` after ``timeout_s`` (s)."""
        async with asyncio.timeout(timeout_s):
            while self._latest is None or self._latest is self._returned:
                self._new_sample.clear()
                await self._new_sample.wait()
        self._returned = self._latest
        return self._latest

    async def _answered(self, name: str, answer: asyncio.Future[_T],
                        send: Callable[[int], None]) -> tuple[_T, int]:
        """Send (``send(attempt)``, attempt 0, 1, ...) until ``answer`` is set: :data:`SEND_ATTEMPTS` sends
        within ``command_timeout_s``, so that a lossy link gets several chances; then CommandError TIMEOUT.
        Returns the answer and how many sends it took."""
        for attempt in range(SEND_ATTEMPTS):
            send(attempt)
            try:
                wait_s = self._command_timeout_s / SEND_ATTEMPTS
                return await asyncio.wait_for(asyncio.shield(answer), wait_s), attempt + 1
            except TimeoutError:
                continue
        raise CommandError(name, "TIMEOUT", sends=SEND_ATTEMPTS)

    async def _command(self, name: str, command: int, *params: float) -> None:
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[int] = loop.create_future()
        self._acks[command] = fut
        try:
            result, sends = await self._answered(name, fut, lambda confirmation: self._send(
                self._mav.command_long_encode(*self._target, command, confirmation, *p)))
        finally:
            self._acks.pop(command, None)
        if result != mavlink2.MAV_RESULT_ACCEPTED:
            raise CommandError(name, _RESULTS.get(result, str(result)), sends=sends)

    async def set_mode(self, mode: FlightMode) -> None:
        """Request a PX4 mode (DO_SET_MODE, custom main and sub mode); wait until the heartbeat shows it.

        Waiting for the heartbeat, not only the ACK, keeps a late ACK of an earlier (cancelled) mode request
        from passing for this one.
        """
        main, sub = mode.px4_main_sub
        name = f"set mode {mode}"
        await self._command(name, mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            main, sub)
        try:
            async with asyncio.timeout(self._command_timeout_s):
                while self._status.mode != mode:
                    await asyncio.sleep(0.005)
        except TimeoutError:
            raise CommandError(name, f"NOT_APPLIED (heartbeat still shows {self._status.mode})") from None

    async def set_telemetry_rate(self, rate_hz: float) -> None:
        """Ask for LOCAL_POSITION_NED and ATTITUDE at ``rate_hz`` (Hz) with SET_MESSAGE_INTERVAL."""
        for msg_id in (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink2.MAVLINK_MSG_ID_ATTITUDE):
            await self._command("set message interval", mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id,
                                interval_us(rate_hz))

    async def set_target_rate(self, rate_hz: float) -> None:
        """Ask for POSITION_TARGET_LOCAL_NED (the setpoint the vehicle follows) at ``rate_hz`` (Hz)."""
        await self._command("set message interval", mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                            mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, interval_us(rate_hz))

    async def set_param(self, name: str, value: float) -> None:
        """Set a float parameter and wait for the vehicle's PARAM_VALUE echo."""
        fut: asyncio.Future[float] = asyncio.get_running_loop().create_future()
        self._param_waits[name] = fut
        try:
            echoed, _ = await self._answered(f"set parameter {name}", fut, lambda _: self._send(
                self._mav.param_set_encode(*self._target, name.encode(), float(value),
                                           mavlink2.MAV_PARAM_TYPE_REAL32)))
        finally:
            self._param_waits.pop(name, None)
        if not math.isclose(echoed, float(value), rel_tol=1e-6, abs_tol=1e-6):
            raise CommandError(f"set parameter {name}", f"vehicle kept {echoed:g}")

    async def arm(self) -> None:
        """Arm the motors (COMPONENT_ARM_DISARM 1); :class:`CommandError` if refused or unanswered."""
        await self._command("arm", mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    async def disarm(self) -> None:
        """Disarm (COMPONENT_ARM_DISARM 0); :class:`CommandError` if refused or unanswered."""
        await self._command("disarm", mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0)

    async def takeoff(self, altitude_m: float) -> None:
        """Climb to ``altitude_m`` above home (PX4: MIS_TAKEOFF_ALT, then NAV_TAKEOFF with NaN altitude)."""
        if self._takeoff_alt_m != altitude_m:  # a retry under loss re-sends only what is not yet confirmed
            await self.set_param("MIS_TAKEOFF_ALT", altitude_m)
            self._takeoff_alt_m = altitude_m
        nan = float("nan")
        await self._command("takeoff", mavlink2.MAV_CMD_NAV_TAKEOFF, nan, 0, 0, nan, nan, nan, nan)

    async def land(self) -> None:
        """Land where the vehicle is (NAV_LAND, PX4 AUTO.LAND)."""
        nan = float("nan")
        await self._command("land", mavlink2.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan)

    async def hold(self) -> None:
        """Hold position (PX4 AUTO.LOITER), confirmed by the heartbeat."""
        await self.set_mode(FlightMode.AUTO_LOITER)

    async def start_offboard(self) -> None:
        """Switch to OFFBOARD, confirmed by the heartbeat; refused unless setpoints are streaming."""
        await self.set_mode(FlightMode.OFFBOARD)

    async def stop_setpoints(self) -> None:
        """Nothing to stop: this transport sends a setpoint only when asked to."""

    async def send_velocity(self, setpoint: VelocitySetpointNed) -> None:
        """Send one SET_POSITION_TARGET_LOCAL_NED (velocity and yaw rate, MAV_FRAME_LOCAL_NED)."""
        if not setpoint.is_finite():
            raise ValueError("refusing to send a non-finite setpoint")
        boot_ms = int(asyncio.get_running_loop().time() * 1000) & 0xFFFFFFFF
        self._send(self._mav.set_position_target_local_ned_encode(
            boot_ms, *self._target, mavlink2.MAV_FRAME_LOCAL_NED, VELOCITY_YAW_RATE_MASK,
            0.0, 0.0, 0.0, setpoint.north_m_s, setpoint.east_m_s, setpoint.down_m_s, 0.0, 0.0, 0.0,
            0.0, setpoint.yaw_rate_rad_s))

    async def send_position_target(self, target: PositionTargetNed) -> None:
        """Send one SET_POSITION_TARGET_LOCAL_NED (position, velocity, acceleration and yaw, LOCAL_NED)."""
        if not target.is_finite():
            raise ValueError("refusing to send a non-finite setpoint")
        boot_ms = int(asyncio.get_running_loop().time() * 1000) & 0xFFFFFFFF
        self._send(self._mav.set_position_target_local_ned_encode(
            boot_ms, *self._target, mavlink2.MAV_FRAME_LOCAL_NED, POSITION_VELOCITY_ACCELERATION_YAW_MASK,
            target.north_m, target.east_m, target.down_m, target.north_m_s, target.east_m_s, target.down_m_s,
            target.north_m_s2, target.east_m_s2, target.down_m_s2, target.yaw_rad, 0.0))
