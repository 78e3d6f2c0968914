"""What the flight loop needs from a link to a PX4-style autopilot, whatever carries it.

Two implementations: :class:`offboard.PymavlinkTransport` (pymavlink's codec on the link layer of
:mod:`mavwire`: UDP, TCP, serial or in process; the default) and
:class:`offboard.MavsdkTransport` (MAVSDK 4.x). Both keep only the latest telemetry sample (never a queue
that can grow stale), bound every wait by a timeout, and raise :class:`CommandError` when the vehicle
rejects or does not answer a command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from mavwire import IGNORE_POSITION, IGNORE_VELOCITY, IGNORE_YAW, IGNORE_YAW_RATE
from mavwire import parse_url as parse_endpoint

from ._setpoints import PositionTargetNed, VelocitySetpointNed

__all__ = ["CommandError", "LinkError", "TargetEcho", "Telemetry", "Transport",
           "VehicleRestart", "VehicleStatus", "check_setpoint_clock", "parse_url"]


class LinkError(RuntimeError):
    """The link could not be opened, or the autopilot was not found in time."""


class CommandError(RuntimeError):
    """A command was rejected (``result`` names the MAV_RESULT) or was not acknowledged in time.

    ``sends`` is how many times the command went out before the answer (1 when not known): a refusal of a
    repeat may be the vehicle refusing what it already did on an earlier send whose answer was lost.
    """

    def __init__(self, command: str, result: str, detail: str = "", *, sends: int = 1) -> None:
        text = f"{command} {'timed out' if result == 'TIMEOUT' else 'rejected: ' + result}"
        super().__init__(f"{text} ({detail})" if detail else text)
        self.command = command
        self.result = result
        self.sends = sends


@dataclass(frozen=True)
class Telemetry:
    """One position/velocity/heading sample.

    Attributes
    ----------
    received_s : float
        Monotonic receive time (the event loop's clock), s.
    position_ned_m, velocity_ned_m_s : tuple of 3 floats
        Local NED position (m) and velocity (m/s).
    yaw_rad, yaw_rate_rad_s : float
        Heading (rad, clockwise from north) and its rate (rad/s).
    vehicle_time_s : float
        The vehicle's own timestamp (time since boot), s.
    """

    received_s: float
    position_ned_m: tuple[float, float, float]
    velocity_ned_m_s: tuple[float, float, float]
    yaw_rad: float
    yaw_rate_rad_s: float
    vehicle_time_s: float

    def state(self) -> np.ndarray:
        """The 8-vector of :data:`rrlqr.vehicles.STATE_LABELS`."""
        return np.array([*self.velocity_ned_m_s, self.yaw_rate_rad_s, *self.position_ned_m, self.yaw_rad])

    def is_finite(self) -> bool:
        """True when every field is finite."""
        return all(math.isfinite(v) for v in (*self.position_ned_m, *self.velocity_ned_m_s, self.yaw_rad,
                                               self.yaw_rate_rad_s))


@dataclass(frozen=True)
class VehicleRestart:
    """A reboot of the vehicle seen on the link: its clock (``time_boot_ms``) went back.

    What the vehicle last said before it, so that a flight can say where the vehicle it flew was.

    Attributes
    ----------
    detected_s : float
        Local monotonic time the restart was recognised, s.
    clock_back_s : float
        How far the vehicle's clock went back, s.
    last_sample : Telemetry or None
        The last position sample before the restart.
    armed : bool
    mode, landed_state : str
        As last reported before the restart.
    """

    detected_s: float
    clock_back_s: float
    last_sample: Telemetry | None
    armed: bool
    mode: str
    landed_state: str

#: POSITION_TARGET_TYPEMASK "ignore" bits: position x, y, z; velocity x, y, z; yaw; yaw rate.
_IGNORE_POSITION, _IGNORE_VELOCITY, _IGNORE_YAW, _IGNORE_YAW_RATE = (IGNORE_POSITION, IGNORE_VELOCITY,
                                                                    IGNORE_YAW, IGNORE_YAW_RATE)


@dataclass(frozen=True)
class TargetEcho:
    """The setpoint the vehicle reports it follows (POSITION_TARGET_LOCAL_NED, local NED).

    Attributes
    ----------
    received_s : float
        Monotonic receive time (the event loop's clock), s.
    vehicle_time_s : float
        On the clock of the transport's :attr:`Telemetry.vehicle_time_s` (the vehicle's ``time_boot_ms``,
        or the receive time where the telemetry has no vehicle timestamp), s.
    position_ned_m, velocity_ned_m_s : tuple of 3 floats
        Position (m) and velocity (m/s) targets; NaN on an axis the vehicle does not report.
    yaw_rad, yaw_rate_rad_s : float
        Yaw (rad) and yaw rate (rad/s) targets; NaN when not reported.
    """

    received_s: float
    vehicle_time_s: float
    position_ned_m: tuple[float, float, float]
    velocity_ned_m_s: tuple[float, float, float]
    yaw_rad: float
    yaw_rate_rad_s: float

    @classmethod
    def from_message(cls, received_s: float, vehicle_time_s: float, type_mask: int, position: Any,
                     velocity: Any, yaw: Any, yaw_rate: Any) -> TargetEcho:
        """Build from the message's fields; a field with its "ignore" bit set, ``None`` or NaN is NaN.

        Parameters
        ----------
        received_s, vehicle_time_s : float
            See the attributes, s.
        type_mask : int
            POSITION_TARGET_TYPEMASK of the message.
        position, velocity : 3 floats or None each
            ``x, y, z`` (m) and ``vx, vy, vz`` (m/s).
        yaw, yaw_rate : float or None
            rad, rad/s.
        """
        def value(v: Any, ignored: int) -> float:
            if v is None or int(type_mask) & ignored:
                return math.nan
            v = float(v)
            return v if math.isfinite(v) else math.nan

        pos = tuple(value(v, b) for v, b in zip(position, _IGNORE_POSITION, strict=True))
        vel = tuple(value(v, b) for v, b in zip(velocity, _IGNORE_VELOCITY, strict=True))
        return cls(float(received_s), float(vehicle_time_s), pos, vel,  # type: ignore[arg-type]
                   value(yaw, _IGNORE_YAW), value(yaw_rate, _IGNORE_YAW_RATE))


@dataclass
class VehicleStatus:
    """What the vehicle last said about itself.

    Attributes
    ----------
    armed : bool
        From the heartbeat's SAFETY_ARMED flag.
    mode : str
        PX4 mode name (``"OFFBOARD"``, ``"AUTO.LOITER"``, ...), from the heartbeat.
    landed_state : str
        MAV_LANDED_STATE name without prefix (``"ON_GROUND"``, ``"IN_AIR"``, ...), from EXTENDED_SYS_STATE.
    heartbeat_s : float
        Local monotonic time of the last heartbeat, s.
    heartbeat_vehicle_s : float
        The vehicle's clock (``Telemetry.vehicle_time_s`` of the newest sample) when the last heartbeat came,
        s; NaN before a sample. A lockstep vehicle's heartbeat silence is measured on this clock.
    last_message_s : float
        Local monotonic time of the last message of any kind from the vehicle (the link's liveness), s.
    restarts : int
        Reboots of the vehicle seen since the link opened (0 where the transport cannot see them).
    restart : VehicleRestart or None
        The latest of them.
    """

    armed: bool = False
    mode: str = "UNKNOWN"
    landed_state: str = "UNDEFINED"
    heartbeat_s: float = float("-inf")
    heartbeat_vehicle_s: float = float("nan")
    last_message_s: float = float("-inf")
    restarts: int = 0
    restart: VehicleRestart | None = None


@runtime_checkable
class Transport(Protocol):
    """A link to one autopilot. Every coroutine is bounded in time by the implementation."""

    name: str

    async def open(self, *, timeout_s: float) -> None:
        """Open the link and wait until the autopilot's heartbeat is seen."""
        ...

    async def close(self) -> None:
        """Close the link (idempotent)."""
        ...

    @property
    def status(self) -> VehicleStatus:
        """Latest armed state, mode and landed state."""
        ...

    @property
    def latest(self) -> Telemetry | None:
        """Latest telemetry sample, or ``None`` before the first."""
        ...

    async def next_telemetry(self, *, timeout_s: float) -> Telemetry:
        """Wait for a sample newer than the one last returned (``TimeoutError`` after ``timeout_s``)."""
        ...

    @property
    def latest_target(self) -> TargetEcho | None:
        """The newest POSITION_TARGET_LOCAL_NED from the vehicle (what it follows), ``None`` before one."""
        ...

    async def set_telemetry_rate(self, rate_hz: float) -> None:
        """Ask for position and attitude telemetry at ``rate_hz``."""
        ...

    async def set_target_rate(self, rate_hz: float) -> None:
        """Ask for POSITION_TARGET_LOCAL_NED at ``rate_hz`` (:class:`CommandError` if refused)."""
        ...

    async def arm(self) -> None:
        """Arm the motors (COMPONENT_ARM_DISARM); :class:`CommandError` if refused."""
        ...

    async def disarm(self) -> None:
        """Disarm (on the ground); :class:`CommandError` if refused."""
        ...

    async def takeoff(self, altitude_m: float) -> None:
        """Climb to ``altitude_m`` (m) above the take-off point, then hold (PX4 AUTO.TAKEOFF)."""
        ...

    async def land(self) -> None:
        """Land where the vehicle is (PX4 AUTO.LAND)."""
        ...

    async def hold(self) -> None:
        """Hold position (PX4 AUTO.LOITER)."""
        ...

    async def start_offboard(self) -> None:
        """Switch to OFFBOARD; the vehicle refuses unless setpoints are already streaming."""
        ...

    async def send_velocity(self, setpoint: VelocitySetpointNed) -> None:
        """Send one velocity setpoint (local NED, m/s, and yaw rate, rad/s). Never sends NaN."""
        ...

    async def send_position_target(self, target: PositionTargetNed) -> None:
        """Send one position setpoint with velocity and acceleration feed-forward and absolute yaw.

        Local NED (m, m/s, m/s^2, rad); the autopilot's position controller tracks it (PX4 in OFFBOARD).
        Never sends NaN (``ValueError``).
        """
        ...

    async def stop_setpoints(self) -> None:
        """Stop every setpoint the link sends on its own (MAVSDK's 20 Hz re-send); no mode change.

        After this call the flight sends no more setpoints, so that a vehicle still in OFFBOARD falls to its
        own offboard-loss failsafe (COM_OF_LOSS_T) instead of being held there by a stale setpoint.
        """
        ...

    @property
    def link_stats(self) -> dict[str, int]:
        """Ordering counts: ``duplicates`` and ``reordered`` samples dropped (by ``time_boot_ms``)."""
        ...


#: Transports whose library re-sends the last setpoint on its own clock (MAVSDK's offboard plugin, 20 Hz).
RESENDS_SETPOINTS = frozenset({"mavsdk"})


def check_setpoint_clock(transport: str, *, lockstep: bool, source: str = "--fast") -> None:
    """The one rule on clocks: a transport that re-sends setpoints by itself must not fly a lockstep vehicle.

    A lockstep vehicle (``sitl-mock --speed fast``, which says so in its AUTOPILOT_VERSION ``uid``, see
    :data:`mavwire.LOCKSTEP_MARK`) takes one physics step per setpoint received; re-sent setpoints step
    it behind the controller's back, and the flight's figures mean nothing. ``offboard fly`` checks it
    before starting (``--fast``), :class:`offboard.MavsdkTransport` when it opens (the vehicle's word).

    Parameters
    ----------
    transport : str
        The transport's name (``"pymavlink"``, ``"mavsdk"``).
    lockstep : bool
        Whether the vehicle steps in lockstep with the setpoints.
    source : str, optional
        How that is known, for the message (``"--fast"``: the command line says so).

    Raises
    ------
    ValueError
        The transport re-sends setpoints and the vehicle is in lockstep.
    """
    if lockstep and transport in RESENDS_SETPOINTS:
        raise ValueError(f"the {transport} transport cannot fly a lockstep vehicle ({source}): it re-sends "
                         "setpoints on its own clock, which would step the vehicle behind the controller's "
                         "back; use the pymavlink transport")


def parse_url(url: str) -> tuple[str, str, int]:
    """Split a link URL in MAVSDK's grammar into ``(scheme, host, port)``.

    Parameters
    ----------
    url : str
        ``udpin://HOST:PORT``, ``udpout://HOST:PORT``, ``tcpin://HOST:PORT``, ``tcpout://HOST:PORT``,
        ``serial:///dev/DEVICE[:BAUD]`` or ``serial_flowcontrol:///dev/DEVICE[:BAUD]``. The grammar is the
        link layer's (:func:`mavwire.parse_url`); a real vehicle may be remote.

    Returns
    -------
    (str, str, int)
        The scheme and, for a serial port, ``("serial", device, baud)`` (flow control is in
        :func:`mavwire.parse_url`'s :class:`~mavwire.Endpoint`).

    Raises
    ------
    ValueError
        A URL of another form.
    """
    ep = parse_endpoint(url, allow_remote=True)
    if ep.mode == "serial":
        return "serial", ep.device, ep.baud
    return ep.mode, ep.host, ep.port
