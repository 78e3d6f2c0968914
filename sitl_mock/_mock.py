"""The mock vehicle on the network: MAVLink handlers, telemetry schedule, tasks, log.

Protocol (MAVLink 2, system id 1 by default, component id 1, PX4 conventions):

* HEARTBEAT at 1 Hz and right after every change of arming, mode or landed state: MAV_TYPE_QUADROTOR,
  MAV_AUTOPILOT_PX4, ``base_mode`` with CUSTOM_MODE_ENABLED (and SAFETY_ARMED when armed), PX4
  ``custom_mode``.
* Streams, by default: LOCAL_POSITION_NED and ATTITUDE at ``rate_hz``; GLOBAL_POSITION_INT at 5 Hz;
  SYS_STATUS and EXTENDED_SYS_STATE at 1 Hz; HOME_POSITION at 0.5 Hz; ATTITUDE_QUATERNION off;
  POSITION_TARGET_LOCAL_NED at 10 Hz (PX4's rate on an onboard link) while in OFFBOARD: the setpoint the
  vehicle flies, whichever client sent it, after its limits (LOCAL_NED; NaN and the "ignore" bit for every
  field not given, as PX4 sends it; recent PX4 also streams its own setpoints in the other modes). All but
  HEARTBEAT can be changed with MAV_CMD_SET_MESSAGE_INTERVAL (interval -1 off, 0 default, otherwise at least
  4 ms; a new stream starts at once) and sent
  once with MAV_CMD_REQUEST_MESSAGE (also AUTOPILOT_VERSION, whose ``uid`` starts with ``b"MOCK"``, or with
  :data:`mavwire.LOCKSTEP_MARK` in fast mode; and MESSAGE_INTERVAL). ``time_boot_ms`` is the
  simulated time of the reported state (above 1/dt the same state is reported more than once).
* Commands (COMMAND_LONG and COMMAND_INT), each answered with a COMMAND_ACK to its sender: ARM_DISARM (400;
  param2 = 21196 forces), NAV_TAKEOFF (22; param7 = altitude AMSL in m as PX4 reads it, i.e. home altitude +
  height, NaN for MIS_TAKEOFF_ALT; lat/lon ignored: it climbs where it is), NAV_LAND (21), DO_SET_MODE (176;
  PX4 main mode in param2, sub mode in param3), SET_MESSAGE_INTERVAL (511), GET_MESSAGE_INTERVAL (510),
  REQUEST_MESSAGE (512), REQUEST_AUTOPILOT_CAPABILITIES (520). Anything else: MAV_RESULT_UNSUPPORTED.
* PARAM_REQUEST_READ / PARAM_REQUEST_LIST / PARAM_SET for the PX4 parameters the mock uses
  (MIS_TAKEOFF_ALT, COM_OF_LOSS_T, COM_OBL_RC_ACT, COM_DL_LOSS_T, NAV_DLL_ACT, MPC_TKO_SPEED,
  MPC_LAND_SPEED, COM_DISARM_LAND, COM_DISARM_PRFLT); INT32 values are encoded bytewise, as PX4 does.
  TIMESYNC requests are answered.
* Data link: a HEARTBEAT from another system (a ground station, an offboard computer) or a setpoint, on any
  link, keeps the data link alive; in the air, COM_DL_LOSS_T of silence triggers NAV_DLL_ACT (see
  :meth:`sitl_mock._vehicle.SimVehicle._supervise_datalink`).
* SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED or MAV_FRAME_BODY_NED, see
  :func:`sitl_mock._vehicle.parse_position_target`.
* Messages for another system or component are counted (``rx_wrong_target``) and ignored. Rejected and
  clamped setpoints, malformed datagrams and refused commands are counted, logged and announced with a
  STATUSTEXT, all rate-limited so that a flood is not echoed back.

Links: see :mod:`mavwire._links` and :class:`MockVehicle`; one or several, each with its own
telemetry schedule, commands answered on the link they came on.

Time: see :mod:`sitl_mock._clock`. In fast mode every accepted setpoint advances the simulation by one
model step and the telemetry due at the new simulated time is sent at once; with no setpoint for one model
period of wall time the vehicle steps by itself (faster than real time once it flies itself in Hold or
Land: :meth:`MockVehicle._lockstep_pace`). In realtime mode the physics runs on the wall clock and
telemetry on its own schedule, reporting the latest state.
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import logging
import math
import struct
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from mavwire import (
    FORCE_ARM_DISARM,
    LOCKSTEP_MARK,
    REALTIME_MARK,
    Channel,
    FlightMode,
    LandedState,
    Link,
    create_link,
    interval_from_request,
    mode_from_px4,
    reported_interval_us,
)
from rrlqr.vehicles import STATE_LABELS, VehicleModel

from ._alpha import parse_alpha
from ._clock import Lockstep, RealTime
from ._config import MAX_RATE_HZ, MockConfig
from ._plant import Plant, PlantContext, PlantFactory
from ._plant_options import PlantOptions
from ._plants import describe_plant, make_plant, plant_from
from ._protocol import Address, MavlinkEndpoint, RateLimiter
from ._vehicle import (
    ACCEPTED,
    DENIED,
    SEV_NOTICE,
    UNSUPPORTED,
    HistoryEntry,
    Params,
    SimVehicle,
    Truth,
    parse_position_target,
    resolve_vehicle,
)

__all__ = ["MockVehicle", "run_in_thread"]

logger = logging.getLogger(__name__)

_EARTH_RADIUS_M = 6_378_137.0
_EPS_S = 1e-6

_COUNTER_KEYS = (
    "rx_datagrams", "rx_ok", "rx_malformed", "rx_unknown_msg", "rx_wrong_target", "rx_unhandled",
    "rx_handler_errors", "setpoints", "rejected_setpoints", "clamped_setpoints", "commands",
    "unsupported_commands", "denied_commands", "param_unknown", "param_rejected", "statustext_sent",
    "statustext_suppressed", "tx_messages", "tx_dropped", "tx_errors",
)

_ID = {
    "HEARTBEAT": mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    "SYS_STATUS": mavlink.MAVLINK_MSG_ID_SYS_STATUS,
    "ATTITUDE": mavlink.MAVLINK_MSG_ID_ATTITUDE,
    "ATTITUDE_QUATERNION": mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    "LOCAL_POSITION_NED": mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    "GLOBAL_POSITION_INT": mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    "HOME_POSITION": mavlink.MAVLINK_MSG_ID_HOME_POSITION,
    "EXTENDED_SYS_STATE": mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    "AUTOPILOT_VERSION": mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    "POSITION_TARGET_LOCAL_NED": mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
}

_SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY)

_CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                 | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                 | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                 | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
#: Reported flight software version: 1.15.0, FIRMWARE_VERSION_TYPE_DEV.
_FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 0

#: POSITION_TARGET_LOCAL_NED every 0.1 s: PX4's default on an onboard link (``mavlink_main.cpp``,
#: MAVLINK_MODE_ONBOARD: 10 Hz; the SITL offboard port 14540 is such a link).
_POSITION_TARGET_INTERVAL_S = 0.1
#: Lockstep: how much faster than real time a vehicle that flies itself (Hold, Land) steps, and the shortest
#: COM_DL_LOSS_T (s) it does so with (a 1 Hz heartbeat must keep the data link alive).
SELF_FLYING_SPEEDUP = 20.0
SELF_FLYING_MIN_DL_LOSS_S = 4.0
#: Lockstep: how far (s of its clock) past the last sign of life of a link a vehicle that flies itself runs
#: ahead of real time: a client that sends its heartbeat once a second of the vehicle's clock (ours does)
#: keeps it fast, and is never more than this behind the vehicle (its commands answered in time).
SELF_FLYING_LEAD_S = 1.5

_INT_PARAM_TYPES = (mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_UINT8,
                    mavlink.MAV_PARAM_TYPE_INT16, mavlink.MAV_PARAM_TYPE_UINT16,
                    mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_UINT32)


def _f32(x: float) -> float:
    """A value that packs as float32 (finite values beyond float32's range are saturated)."""
    return float(min(max(x, -3.0e38), 3.0e38)) if math.isfinite(x) else float(x)


def _i(x: float, lo: int, hi: int) -> int:
    return int(min(max(round(x), lo), hi)) if math.isfinite(x) else 0


class _Streams:
    """One telemetry channel's per-message intervals and next due times (simulated s), and its sequence."""

    def __init__(self, defaults: dict[int, float]) -> None:
        self.default = dict(defaults)
        self.interval = dict(defaults)
        self.next_due = dict.fromkeys(defaults, 0.0)
        self.seq = 0

    def set(self, msg_id: int, interval_s: float, now_s: float) -> None:
        """New interval (0: off); the caller sends one message now, the next is due one interval later."""
        self.interval[msg_id] = interval_s
        self.next_due[msg_id] = now_s + interval_s

    def due(self, now_s: float) -> list[int]:
        out = []
        for msg_id, iv in self.interval.items():
            if iv > 0 and now_s >= self.next_due[msg_id] - _EPS_S:
                out.append(msg_id)
                nxt = self.next_due[msg_id] + iv
                self.next_due[msg_id] = nxt if nxt > now_s - _EPS_S else now_s + iv
        return out

    def next_time(self) -> float:
        times = [self.next_due[m] for m, iv in self.interval.items() if iv > 0]
        return min(times) if times else math.inf


class MockVehicle:
    """A MAVLink vehicle that flies the uncertain model with PX4's offboard semantics.

    Use as an async context manager: entering opens the links and starts the physics and telemetry tasks,
    leaving cancels them and closes the links and the log.

    Parameters
    ----------
    config : MockConfig
        What to fly and where to talk (``config.links``: URLs or link objects, see
        :mod:`mavwire._links`). Each telemetry channel of each link (the ``udpout`` destination, the
        ``udpin`` peer that spoke first, every TCP client, the serial port, an in-process end) has its
        own stream schedule and sequence numbers; MAV_CMD_SET_MESSAGE_INTERVAL changes the schedule of the
        channel it came on, and a command, a parameter or a requested message is answered on that
        channel. Heartbeats and STATUSTEXT go to every channel.
    plant : Plant or PlantFactory, optional
        What flies, in place of ``config.plant`` (which must then be left at its default): an object that
        implements :class:`sitl_mock.Plant`, or a factory called once with a :class:`sitl_mock.PlantContext`
        (a class is a factory). It is stepped at the model's ``dt`` (``config.model``).

    Raises
    ------
    ValueError
        A bad configuration, or a plant that does not implement :class:`sitl_mock.Plant`.

    Examples
    --------
    >>> async def main():                                                  # doctest: +SKIP
    ...     cfg = MockConfig(url="udpin://127.0.0.1:0", speed="fast", alpha="fixed")
    ...     async with MockVehicle(cfg) as vehicle:
    ...         print(vehicle.address, vehicle.truth().mode)
    """

    def __init__(self, config: MockConfig | None = None, *,
                 plant: Plant | PlantFactory | None = None) -> None:
        cfg = config if config is not None else MockConfig()
        if not isinstance(cfg, MockConfig):
            raise ValueError(f"config must be a MockConfig, got {type(cfg).__name__}")
        self.config = cfg
        self.vehicle_model: VehicleModel = resolve_vehicle(cfg.model)
        model = self.vehicle_model.model
        seeds = np.random.SeedSequence(cfg.seed).spawn(4)  # alpha, process noise, measurement noise, wind
        self.alpha_source = parse_alpha(cfg.alpha, model.V, seed=seeds[0])
        self._meas_rng = np.random.default_rng(seeds[2])
        self._meas_noise = cfg.measurement_noise
        self._meas_noisy = bool(np.any(self._meas_noise > 0))
        self.dt = float(model.dt)
        pace = self._lockstep_pace if cfg.fast_idle_s is None else None
        self._clock: RealTime | Lockstep = (Lockstep(self.dt, idle_s=cfg.fast_idle_s, pace=pace)
                                            if cfg.speed == "fast" else RealTime(self.dt))
        self.params = Params(offboard_loss_timeout_s=cfg.offboard_loss_timeout_s, failsafe=cfg.failsafe,
                             limits=cfg.limits)
        if plant is None:
            physics = make_plant(cfg.plant, self.vehicle_model, self.alpha_source, limits=cfg.limits,
                                 process_noise=cfg.process_noise, rng=np.random.default_rng(seeds[1]),
                                 wind_rng=np.random.default_rng(seeds[3]))
            options = cfg.plant
        else:
            if cfg.plant != PlantOptions():
                raise ValueError("give the plant in the config or as plant=, not both")
            context = PlantContext(self.dt, cfg.limits, self.vehicle_model, self.alpha_source,
                                   np.random.default_rng(seeds[3]), cfg.process_noise)
            physics, options = plant_from(plant, context), None
        self._plant_description = describe_plant(physics, options, self.vehicle_model)  # type: ignore[arg-type]
        self._sim = SimVehicle(self.vehicle_model, self.alpha_source, limits=cfg.limits, params=self.params,
                               now=self._clock.now_s, process_noise=cfg.process_noise,
                               rng=np.random.default_rng(seeds[1]), history_len=cfg.history_len,
                               preflight_failure=cfg.preflight_failure, plant=physics)
        self._counters: dict[str, int] = dict.fromkeys(_COUNTER_KEYS, 0)
        self._endpoint = MavlinkEndpoint(self._on_message, self._counters, system_id=cfg.system_id,
                                         on_malformed=self._notice_malformed)
        per = 1.0 / cfg.rate_hz
        self._default_intervals = {
            _ID["HEARTBEAT"]: 1.0, _ID["SYS_STATUS"]: 1.0, _ID["EXTENDED_SYS_STATE"]: 1.0,
            # ATTITUDE first: a client that forms a sample on LOCAL_POSITION_NED then has the same step's yaw
            _ID["ATTITUDE"]: per, _ID["LOCAL_POSITION_NED"]: per, _ID["ATTITUDE_QUATERNION"]: 0.0,
            _ID["GLOBAL_POSITION_INT"]: 0.2, _ID["HOME_POSITION"]: 2.0,
            _ID["POSITION_TARGET_LOCAL_NED"]: _POSITION_TARGET_INTERVAL_S,
        }
        self.params.set("COM_DL_LOSS_T", cfg.datalink_loss_timeout_s)
        self.params.set("NAV_DLL_ACT", {"none": 0.0, "hold": 1.0, "land": 3.0}[cfg.datalink_loss_action])
        self._links: list[Link] = [create_link(spec, allow_remote=cfg.allow_remote) for spec in cfg.links]
        self._streams: dict[Channel, _Streams] = {}  # one schedule per telemetry channel
        self._current: Channel | None = None  # the channel of the message being handled
        self._opened = False
        self._event_limit = RateLimiter(10.0, 20)
        self._notice_limit = RateLimiter(2.0, 5)
        self._schedule_changed: asyncio.Event | None = None
        self._runner: asyncio.Task[None] | None = None
        self._log_file: IO[str] | None = None
        self._log: Any = None
        self._closed = False
        self._after_ack: list[int] = []  # messages to send right after the ACK being built
        self._after_ack_raw: Any = None

    # --- public surface -------------------------------------------------------------------------------
    @property
    def address(self) -> Address:
        """``(host, port)`` the first link is bound to (the real port when 0 was asked for)."""
        return self.addresses[0]

    @property
    def addresses(self) -> list[Address]:
        """Every link's local address, in the order of ``config.links`` (``(device, baud)`` for serial)."""
        if not self._opened:
            raise RuntimeError("the vehicle is not running (use 'async with MockVehicle(...)')")
        return [link.local_address for link in self._links]

    @property
    def links(self) -> list[Link]:
        """The vehicle's links (see :mod:`mavwire._links`), in the order of ``config.links``."""
        return list(self._links)

    @property
    def client_url(self) -> str | None:
        """The MAVSDK URL a ground station on this machine uses to reach the vehicle on its first link."""
        return self.client_urls[0]

    @property
    def client_urls(self) -> list[str | None]:
        """The client's URL for every link (None for serial and in-process links: no URL reaches them)."""
        out: list[str | None] = []
        for link, (host, port) in zip(self._links, self.addresses, strict=True):
            ep = link.endpoint
            here = "127.0.0.1" if host == "0.0.0.0" else host
            out.append({"udpout": f"udpin://{ep.host}:{ep.port}", "udpin": f"udpout://{here}:{port}",
                        "tcpout": f"tcpin://{ep.host}:{ep.port}", "tcpin": f"tcpout://{here}:{port}"}
                       .get(ep.mode))
        return out

    @property
    def plant(self) -> Plant:
        """The physics that flies (a :class:`sitl_mock.Plant`); read it, do not step it."""
        return self._sim.plant

    @property
    def plant_description(self) -> str:
        """What flies, in words, for a start line: ``"px4 model"`` (the linear plant), ``"multirotor
        px4-sih, wind none, px4 autopilot"``, ``"point-mass plant from my_sims:factory"``."""
        return self._plant_description

    def truth(self) -> Truth:
        """Snapshot of the true simulated state (thread-safe)."""
        return self._sim.truth()

    @property
    def counters(self) -> dict[str, int]:
        """What was received, rejected and sent (a copy).

        Also ``steps``, ``failsafes`` (offboard and data-link loss), ``datalink_failsafes``,
        ``physics_nonfinite`` and ``actuator_saturated`` (steps with a rotor at its speed limit; always 0 for
        the linear plant) from the simulation.
        """
        out = dict(self._counters)
        out["datalink_failsafes"] = len(self._sim.datalink_losses)  # of the failsafes, data-link losses
        out.update(steps=self._sim.k, failsafes=self._sim.failsafe_count,
                   physics_nonfinite=self._sim.nonfinite_steps, actuator_saturated=self._sim.saturated_steps)
        return out

    @property
    def history(self) -> list[HistoryEntry]:
        """The last ``config.history_len`` steps: ``(time_s, state, u, alpha, setpoint)`` (a copy)."""
        with self._sim._lock:
            return list(self._sim.history)

    @property
    def speed(self) -> str:
        """``"realtime"`` or ``"fast"``."""
        return self._clock.kind

    async def serve(self, stop: asyncio.Event | None = None) -> None:
        """Wait until the vehicle stops or ``stop`` is set; re-raise the error if one of its tasks failed."""
        if self._runner is None:
            raise RuntimeError("the vehicle is not running")
        waits: set[asyncio.Future[Any]] = {self._runner}
        stopping = None if stop is None else asyncio.ensure_future(stop.wait())
        if stopping is not None:
            waits.add(stopping)
        try:
            await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
        finally:
            if stopping is not None:
                stopping.cancel()
        if self._runner.done() and not self._runner.cancelled() and self._runner.exception() is not None:
            raise self._runner.exception()  # type: ignore[misc]

    # --- lifecycle ------------------------------------------------------------------------------------
    async def __aenter__(self) -> MockVehicle:
        if self._runner is not None or self._closed:
            raise RuntimeError("a MockVehicle can be started once")
        if self.config.log_path is not None:
            self._open_log(Path(self.config.log_path))
        self._schedule_changed = asyncio.Event()
        self._clock.start()
        opened: list[Link] = []
        try:
            for link in self._links:
                await link.open(self._endpoint.packet_received, on_channel=self._channel_changed)
                opened.append(link)
        except BaseException:
            for link in opened:
                await link.close()
            self._close_log()
            self._closed = True
            raise
        self._opened = True
        self._runner = asyncio.create_task(self._run(), name="sitl-mock")
        self._send_due(self._clock.now_s())  # links that talk first (udpout, tcpout, serial) start at once
        for link, (host, port) in zip(self._links, self.addresses, strict=True):
            logger.info("mock vehicle %s on %s:%s (%s)", self.vehicle_model.name, host, port, link.url)
        return self

    async def __aexit__(self, exc_type: object, exc: object, tb: object) -> None:
        error = await self.close()
        if error is not None and exc_type is None:
            raise error

    async def close(self) -> BaseException | None:
        """Stop the tasks (bounded by 2 s), close socket and log; return a task error if there was one."""
        if self._closed:
            return None
        self._closed = True
        error: BaseException | None = None
        if self._runner is not None:
            if not self._runner.done():
                self._runner.cancel()
            await asyncio.wait({self._runner}, timeout=2.0)
            if self._runner.done() and not self._runner.cancelled():
                error = self._runner.exception()
        for link in self._links:
            await link.close()
        self._streams.clear()
        self._close_log()
        return error

    async def _run(self) -> None:
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self._clock.run(self._tick), name="sitl-mock-physics")
            if isinstance(self._clock, RealTime):
                tg.create_task(self._telemetry_loop(), name="sitl-mock-telemetry")

    # --- physics and telemetry ------------------------------------------------------------------------
    def _tick(self) -> None:
        self._sim.step()
        if self._log is not None:
            self._log_step()
        self._flush_events()
        if isinstance(self._clock, Lockstep):
            self._send_due(self._sim.time_s)

    async def _telemetry_loop(self) -> None:
        assert isinstance(self._clock, RealTime) and self._schedule_changed is not None
        loop = asyncio.get_running_loop()
        while True:
            self._send_due(self._clock.now_s())
            next_s = min((st.next_time() for st in self._streams.values()), default=math.inf)
            delay = self._clock.wall_of(next_s) - loop.time() if math.isfinite(next_s) else 1.0
            if delay > 0:
                self._schedule_changed.clear()
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(min(delay, 1.0)):
                        await self._schedule_changed.wait()

    def _lockstep_pace(self) -> tuple[float, float]:
        """The lockstep clock's (hold_s, idle_s) now: wall time without a setpoint before it steps by
        itself, and wall time per step then.

        A vehicle that flies itself after a controller flew it (armed, in Hold or Land, since OFFBOARD, in
        the air or landed from it, where COM_DISARM_LAND counts: the bring-down) follows no setpoint: it
        waits for one twice the wall time between the last two setpoints (at least one model period, at most
        the usual 0.5 s: a stream that goes on keeps it in lockstep, one that stopped is not waited for),
        and then steps :data:`SELF_FLYING_SPEEDUP` times faster than real time, as long as its
        clock stays within :data:`SELF_FLYING_LEAD_S` (and half of COM_DL_LOSS_T) of the last sign of life of
        a link and COM_DL_LOSS_T is at least :data:`SELF_FLYING_MIN_DL_LOSS_S`. A ground station's
        heartbeat may come once a second of wall time and the data-link-loss failsafe counts vehicle time,
        so that a live link is never taken for a lost one (at most half of COM_DL_LOSS_T plus one second of
        silence) while a dead one still trips the failsafe; and a client that reads the telemetry slower
        than the vehicle sends it falls at most that far behind (its commands are answered in time).
        Otherwise (OFFBOARD, whose controller may be late; before the controller's first OFFBOARD; on the
        ground before a take-off, where COM_DISARM_PRFLT counts; disarmed; a silent link) it waits the
        clock's ``hold_s`` for a late setpoint and then steps at real time.
        """
        sim, clock = self._sim, self._clock
        assert isinstance(clock, Lockstep)
        loss_s = self.params["COM_DL_LOSS_T"]
        if (sim.armed and sim.flown_offboard and sim.mode in (FlightMode.AUTO_LOITER, FlightMode.AUTO_LAND)
                and (sim.landed_state != LandedState.ON_GROUND or sim.has_flown)
                and loss_s >= SELF_FLYING_MIN_DL_LOSS_S
                and sim.datalink_silence_s() < min(0.5 * loss_s, SELF_FLYING_LEAD_S)):
            # a stream that goes on keeps it in lockstep: twice its last gap, one period at least
            hold = min(clock.hold_s, max(clock.idle_s, 2.0 * clock.setpoint_gap_s))
            return hold, clock.idle_s / SELF_FLYING_SPEEDUP
        return clock.hold_s, clock.idle_s

    def _send_due(self, now_s: float) -> None:
        encoded: dict[int, Any] = {}  # one estimate per message and instant, whichever links it goes to
        for channel, streams in list(self._streams.items()):
            for msg_id in streams.due(now_s):
                if msg_id not in encoded:
                    encoded[msg_id] = self._encode(msg_id)
                if encoded[msg_id] is not None:
                    self._send(encoded[msg_id], channel)

    def _channel_changed(self, channel: Channel, opened: bool) -> None:
        """A link gained or lost a telemetry channel: start (at once) or drop its telemetry schedule."""
        if not opened:
            self._streams.pop(channel, None)
            return
        self._streams[channel] = _Streams(self._default_intervals)
        if self._schedule_changed is not None:
            self._schedule_changed.set()
        if self._runner is not None:  # not while the links are being opened: the runner sends then
            self._send_due_on(channel, self._clock.now_s())

    def _send_due_on(self, channel: Channel, now_s: float) -> None:
        streams = self._streams.get(channel)
        if streams is not None:
            for msg_id in streams.due(now_s):
                self._send_message(msg_id, to=channel)

    def _send(self, msg: Any, to: Channel | None) -> bool:
        """Send one message on ``to`` (None: on every telemetry channel); True if it went out anywhere."""
        targets = (to,) if to is not None else tuple(self._streams)
        sent = False
        for ch in targets:
            st = self._streams.get(ch)
            seq = 0 if st is None else st.seq
            buf = self._endpoint.pack(msg, seq)
            if buf is None:
                return False
            if st is not None:
                st.seq = (seq + 1) % 256
            if ch.send(buf):
                self._counters["tx_messages"] += 1
                sent = True
            else:
                self._counters["tx_dropped"] += 1
        return sent

    def _reply(self, msg: Any) -> bool:
        """Send on the channel of the message being handled (every channel when there is none)."""
        return self._send(msg, self._current)

    def _send_message(self, msg_id: int, *, to: Channel | None = None) -> bool:
        msg = self._encode(msg_id)
        if msg is None:
            return False
        self._send(msg, to)
        return True

    def _measured(self) -> np.ndarray:
        s = self._sim.state
        if self._meas_noisy:
            s = s + self._meas_rng.normal(0.0, 1.0, 8) * self._meas_noise
        return s

    def _encode(self, msg_id: int) -> Any:
        mav = self._endpoint.codec
        sim = self._sim
        t_ms = round(sim.time_s * 1000.0) & 0xFFFFFFFF
        if msg_id == _ID["HEARTBEAT"]:
            return self._heartbeat()
        if msg_id == _ID["LOCAL_POSITION_NED"]:
            s = self._measured()
            values = (s[4], s[5], s[6], s[0], s[1], s[2])
            return mav.local_position_ned_encode(t_ms, *(_f32(v) for v in values))
        if msg_id in (_ID["ATTITUDE"], _ID["ATTITUDE_QUATERNION"]):
            s = self._measured()
            yaw = math.remainder(float(s[7]), 2 * math.pi)
            roll, pitch = sim.plant.tilt_rad(yaw)
            p_rate, q_rate, _ = sim.plant.body_rates_rad_s()
            if msg_id == _ID["ATTITUDE"]:
                return mav.attitude_encode(t_ms, roll, pitch, _f32(yaw), _f32(p_rate), _f32(q_rate),
                                           _f32(s[3]))
            cr, sr, cp, sp, cy, sy = (math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2),
                                      math.sin(pitch / 2), math.cos(yaw / 2), math.sin(yaw / 2))
            q = (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                 cr * cp * sy - sr * sp * cy)
            return mav.attitude_quaternion_encode(t_ms, *q, _f32(p_rate), _f32(q_rate), _f32(s[3]))
        if msg_id == _ID["GLOBAL_POSITION_INT"]:
            s = self._measured()
            lat, lon = self._geodetic(s[4], s[5])
            alt0 = self.config.home[2]
            hdg = math.degrees(float(s[7])) % 360.0
            return mav.global_position_int_encode(
                t_ms, _i(lat * 1e7, -900_000_000, 900_000_000), _i(lon * 1e7, -1_800_000_000, 1_800_000_000),
                _i((alt0 - s[6]) * 1000, -2**31, 2**31 - 1), _i(-s[6] * 1000, -2**31, 2**31 - 1),
                _i(s[0] * 100, -32768, 32767), _i(s[1] * 100, -32768, 32767), _i(s[2] * 100, -32768, 32767),
                _i(hdg * 100, 0, 35999))
        if msg_id == _ID["SYS_STATUS"]:
            return mav.sys_status_encode(_SENSORS, _SENSORS, _SENSORS, 100, 16200, -1, 100, 0, 0, 0, 0, 0, 0)
        if msg_id == _ID["EXTENDED_SYS_STATE"]:
            return mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, sim.landed_state.mavlink)
        if msg_id == _ID["HOME_POSITION"]:
            lat0, lon0, alt0 = self.config.home
            return mav.home_position_encode(
                _i(lat0 * 1e7, -900_000_000, 900_000_000), _i(lon0 * 1e7, -1_800_000_000, 1_800_000_000),
                _i(alt0 * 1000, -2**31, 2**31 - 1), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                int(sim.time_s * 1e6))
        if msg_id == _ID["POSITION_TARGET_LOCAL_NED"]:
            followed = sim.followed_setpoint()
            if followed is None:  # not in OFFBOARD: nothing to report
                return None
            mask, pos, vel, acc, yaw, rate = followed.as_position_target()
            return mav.position_target_local_ned_encode(t_ms, mavlink.MAV_FRAME_LOCAL_NED, mask, *pos, *vel,
                                                        *acc, yaw, rate)
        if msg_id == _ID["AUTOPILOT_VERSION"]:
            mark = LOCKSTEP_MARK if isinstance(self._clock, Lockstep) else REALTIME_MARK
            uid = int.from_bytes(mark, "big") << 32 | self.config.system_id
            return mav.autopilot_version_encode(_CAPABILITIES, _FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8,
                                                [0] * 8, 0, 0, uid)
        return None

    def _geodetic(self, north_m: float, east_m: float) -> tuple[float, float]:
        lat0, lon0, _ = self.config.home
        lat = lat0 + math.degrees(north_m / _EARTH_RADIUS_M)
        lon = lon0 + math.degrees(east_m / (_EARTH_RADIUS_M * math.cos(math.radians(lat0))))
        return lat, lon

    def _heartbeat(self) -> Any:
        sim = self._sim
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if sim.mode in (FlightMode.MANUAL, FlightMode.ALTCTL, FlightMode.POSCTL):
            base |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        else:
            base |= (mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
                     | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED)
        if sim.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_ACTIVE if sim.armed else mavlink.MAV_STATE_STANDBY
        return self._endpoint.codec.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                                     base, sim.mode.custom_mode, status)

    def _flush_events(self) -> None:
        changed, events = self._sim.drain_events()
        if changed:
            self._send_message(_ID["HEARTBEAT"])
            self._send_message(_ID["EXTENDED_SYS_STATE"])
            if isinstance(self._clock, Lockstep):
                self._clock.repace()  # a new mode or landed state may change the pace
        for severity, text in events:
            logger.info("%s", text)
            self._statustext(severity, text, self._event_limit)

    def _statustext(self, severity: int, text: str, limiter: RateLimiter) -> bool:
        """Send a STATUSTEXT unless ``limiter`` says too many went out; return whether it was sent."""
        if not limiter.allow():
            self._counters["statustext_suppressed"] += 1
            return False
        raw = text.encode("ascii", errors="replace")[:50]
        if self._send(self._endpoint.codec.statustext_encode(severity, raw), None):
            self._counters["statustext_sent"] += 1
        return True

    def _notice(self, text: str) -> None:
        """Tell about ignored or clamped input: log and STATUSTEXT, rate-limited (the counters are not)."""
        if self._statustext(SEV_NOTICE, text, self._notice_limit):
            logger.warning("%s", text)
        else:
            logger.debug("%s", text)

    def _notice_malformed(self, why: str) -> None:
        self._notice("Ignored malformed MAVLink data")

    # --- log --------------------------------------------------------------------------------------------
    def _open_log(self, path: Path) -> None:
        try:
            self._log_file = path.open("w", newline="", encoding="utf-8")
        except OSError as exc:
            raise ValueError(f"cannot write log {path}: {exc.strerror or exc}") from None
        self._log = csv.writer(self._log_file)
        self._log.writerow(["time_s", *STATE_LABELS, "sp_vn_m_s", "sp_ve_m_s", "sp_vd_m_s",
                            "sp_yaw_rate_rad_s", "mode", "armed", "landed_state"])

    def _log_step(self) -> None:
        sim = self._sim
        self._log.writerow([f"{sim.time_s:.6f}", *(repr(float(v)) for v in sim.state),
                            *(repr(float(v)) for v in sim.setpoint), sim.mode.value, int(sim.armed),
                            sim.landed_state.value])

    def _close_log(self) -> None:
        if self._log_file is not None:
            self._log_file.close()
            self._log_file, self._log = None, None

    # --- receiving --------------------------------------------------------------------------------------
    def _for_us(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", None)
        tc = getattr(msg, "target_component", None)
        if (ts is not None and ts not in (0, self.config.system_id)) or (tc is not None and tc not in (0, 1)):
            self._counters["rx_wrong_target"] += 1
            return False
        return True

    def _on_message(self, msg: Any, source: Channel) -> None:
        kind = msg.get_type()
        handler = self._HANDLERS.get(kind)
        if handler is None:
            self._counters["rx_unhandled"] += 1
            logger.debug("unhandled %s from %s", kind, source)
            return
        if kind != "TIMESYNC" and not self._for_us(msg):
            return
        self._current = source
        try:
            handler(self, msg)
        finally:
            self._current = None
        self._flush_events()

    def _on_setpoint(self, msg: Any) -> None:
        sim = self._sim
        verdict = parse_position_target(
            msg.coordinate_frame, msg.type_mask, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz),
            (msg.afx, msg.afy, msg.afz), msg.yaw, msg.yaw_rate, current_yaw_rad=float(sim.state[7]),
            limits=self.config.limits)
        if verdict.setpoint is None:
            self._counters["rejected_setpoints"] += 1
            self._notice(f"Setpoint rejected: {verdict.reason}")
            return
        if verdict.clamped:
            self._counters["clamped_setpoints"] += 1
            self._notice(f"Setpoint clamped: {verdict.reason}")
        self._counters["setpoints"] += 1
        sim.offboard_setpoint(verdict.setpoint)
        if isinstance(self._clock, Lockstep):
            self._clock.external_step(self._tick)

    def _on_command_long(self, msg: Any) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg, msg.command, params)

    def _on_command_int(self, msg: Any) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command(msg, msg.command, params)

    def _command(self, msg: Any, command: int, p: tuple[float, ...]) -> None:
        self._counters["commands"] += 1
        result = self._execute(command, p)
        logger.debug("command %d %s -> result %d", command, p, result)
        if result == UNSUPPORTED:
            self._counters["unsupported_commands"] += 1
            self._notice(f"Command {command} unsupported")
        elif result != ACCEPTED:
            self._counters["denied_commands"] += 1
        src = msg.get_srcSystem(), msg.get_srcComponent()
        ack = self._endpoint.codec.command_ack_encode(command, result, 0, 0, src[0], src[1])
        self._reply(ack)
        for msg_id in self._after_ack:
            self._send_message(msg_id, to=self._current)
        self._after_ack = []
        if self._after_ack_raw is not None:
            self._reply(self._after_ack_raw)
            self._after_ack_raw = None

    def _execute(self, command: int, p: tuple[float, ...]) -> int:
        sim = self._sim
        self._after_ack = []
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            force = math.isfinite(p[1]) and round(p[1]) == FORCE_ARM_DISARM
            if p[0] == 1.0:
                return sim.arm(force=force)
            if p[0] == 0.0:
                return sim.disarm(force=force)
            return DENIED
        if command == mavlink.MAV_CMD_NAV_TAKEOFF:
            if math.isnan(p[6]):
                return sim.takeoff(None)
            return sim.takeoff(p[6] - self.config.home[2]) if math.isfinite(p[6]) else DENIED
        if command == mavlink.MAV_CMD_NAV_LAND:
            return sim.land()
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            custom = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if not all(math.isfinite(v) for v in p[:3]) or not int(p[0]) & custom:
                self._notice("Mode change denied: custom mode flag required")
                return DENIED
            mode = mode_from_px4(int(p[1]), int(p[2]))
            if mode is None:
                self._notice(f"Mode {int(p[1])}/{int(p[2])} not supported")
                return DENIED
            return sim.set_mode(mode)
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(p[0], p[1])
        if command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            if not math.isfinite(p[0]) or int(p[0]) not in self._default_intervals:
                return UNSUPPORTED
            msg_id = int(p[0])
            streams = self._streams.get(self._current) if self._current is not None else None
            iv = (self._default_intervals if streams is None else streams.interval)[msg_id]
            self._after_ack_raw = self._endpoint.codec.message_interval_encode(
                msg_id, reported_interval_us(iv))
            return ACCEPTED
        if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            if not math.isfinite(p[0]):
                return DENIED
            msg_id = int(p[0])
            if msg_id == mavlink.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
                return self._execute(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, (p[1], 0, 0, 0, 0, 0, 0))
            if msg_id not in _ID.values():
                return UNSUPPORTED
            self._after_ack = [msg_id]
            return ACCEPTED
        if command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._after_ack = [_ID["AUTOPILOT_VERSION"]]
            return ACCEPTED
        return UNSUPPORTED

    def _set_interval(self, msg_id_f: float, interval_us: float) -> int:
        if not (math.isfinite(msg_id_f) and math.isfinite(interval_us)):
            return DENIED
        msg_id = int(msg_id_f)
        if msg_id not in self._default_intervals:
            return UNSUPPORTED
        if msg_id == _ID["HEARTBEAT"]:
            self._notice("HEARTBEAT stays at 1 Hz")
            return DENIED
        streams = self._streams.get(self._current) if self._current is not None else None
        if streams is None:  # a udpin peer that does not hold the link: its streams are another's
            self._notice("Stream rates: this link streams to another client")
            return DENIED
        interval_s = interval_from_request(interval_us, default_s=self._default_intervals[msg_id],
                                           min_s=1.0 / MAX_RATE_HZ)
        streams.set(msg_id, interval_s, self._clock.now_s())
        if interval_s > 0:
            self._after_ack = [msg_id]  # the new stream starts right away
        if self._schedule_changed is not None:
            self._schedule_changed.set()
        return ACCEPTED

    # --- parameters -----------------------------------------------------------------------------------
    def _param_value(self, name: str) -> Any:
        names = self.params.names()
        value = self.params[name]
        if self.params.is_int(name):
            wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
            ptype = mavlink.MAV_PARAM_TYPE_INT32
        else:
            wire, ptype = value, mavlink.MAV_PARAM_TYPE_REAL32
        return self._endpoint.codec.param_value_encode(name.encode("ascii"), wire, ptype, len(names),
                                                       names.index(name))

    def _on_param_request_read(self, msg: Any) -> None:
        names = self.params.names()
        if 0 <= msg.param_index < len(names):
            name = names[msg.param_index]
        elif msg.param_index < 0 and msg.param_id in names:
            name = msg.param_id
        else:
            self._counters["param_unknown"] += 1
            return
        self._reply(self._param_value(name))

    def _on_param_request_list(self, msg: Any) -> None:
        for name in self.params.names():
            self._reply(self._param_value(name))

    def _on_param_set(self, msg: Any) -> None:
        name = msg.param_id
        if name not in self.params.names():
            self._counters["param_unknown"] += 1
            return
        value = float(msg.param_value)
        if self.params.is_int(name) and msg.param_type in _INT_PARAM_TYPES:
            value = float(struct.unpack("<i", struct.pack("<f", value))[0])
        if not self.params.set(name, value):
            self._counters["param_rejected"] += 1
            self._notice(f"Param {name}: value rejected")
        self._reply(self._param_value(name))

    def _on_timesync(self, msg: Any) -> None:
        if msg.tc1 == 0:
            now_ns = int(self._clock.now_s() * 1e9)
            self._reply(self._endpoint.codec.timesync_encode(now_ns, msg.ts1))

    def _on_heartbeat(self, msg: Any) -> None:
        if msg.get_srcSystem() != self.config.system_id:  # a ground station or a companion: the link lives
            self._sim.link_heard()

    def _on_ping(self, msg: Any) -> None:
        if msg.target_system == 0 and msg.target_component == 0:  # a request, not an answer
            self._reply(self._endpoint.codec.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                                         msg.get_srcComponent()))

    _HANDLERS: dict[str, Any] = {  # noqa: RUF012
        "SET_POSITION_TARGET_LOCAL_NED": _on_setpoint,
        "COMMAND_LONG": _on_command_long,
        "COMMAND_INT": _on_command_int,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_SET": _on_param_set,
        "TIMESYNC": _on_timesync,
        "HEARTBEAT": _on_heartbeat,
        "PING": _on_ping,
    }


@contextlib.contextmanager
def run_in_thread(config: MockConfig | None = None, *, start_timeout_s: float = 5.0,
                  stop_timeout_s: float = 5.0) -> Iterator[MockVehicle]:
    """Run a :class:`MockVehicle` on its own event loop in a daemon thread, for code without asyncio.

    Parameters
    ----------
    config : MockConfig
    start_timeout_s, stop_timeout_s : float
        Bounds on starting (binding the socket) and on stopping, s.

    Yields
    ------
    MockVehicle
        The running vehicle; use only its thread-safe readers (``address``, ``client_url``, ``truth()``,
        ``counters``, ``history``).

    Raises
    ------
    TimeoutError
        The vehicle did not start in time.
    """
    ready = threading.Event()
    box: dict[str, Any] = {}

    async def amain() -> None:
        stop = asyncio.Event()
        box["loop"], box["stop"] = asyncio.get_running_loop(), stop
        async with MockVehicle(config) as vehicle:
            box["vehicle"] = vehicle
            ready.set()
            await vehicle.serve(stop)

    def main() -> None:
        try:
            asyncio.run(amain())
        except BaseException as exc:  # reported to the caller's thread
            box["error"] = exc
        finally:
            ready.set()

    thread = threading.Thread(target=main, name="sitl-mock", daemon=True)
    thread.start()
    if not ready.wait(start_timeout_s):
        raise TimeoutError(f"the mock vehicle did not start within {start_timeout_s} s")
    if "vehicle" not in box:
        raise box.get("error") or RuntimeError("the mock vehicle did not start")
    try:
        yield box["vehicle"]
    finally:
        with contextlib.suppress(RuntimeError):  # loop already closed
            box["loop"].call_soon_threadsafe(box["stop"].set)
        thread.join(stop_timeout_s)
        if thread.is_alive():
            logger.warning("the mock vehicle thread did not stop within %s s", stop_timeout_s)
        err = box.get("error")
        if err is not None and not isinstance(err, asyncio.CancelledError):
            raise err
