"""offboard: fly a trajectory with robust gains on a PX4-style autopilot over MAVLink.

The controller (:class:`TrackingController`) is pure: measured state in, velocity setpoint out. The flight
(:class:`Flight`) moves data between a :class:`Transport` (pymavlink's codec by default, or MAVSDK 4.x), the
controller and the CSV log, under one asyncio TaskGroup with a supervisor and bounded shutdown. Before a
gain flies, :func:`check_gain` (:class:`GainCheck`) refuses one that is not Schur stable over the polytope
or is below the required margins, the rule of ``offboard fly`` and ``offboard excite``.

Rooms: :mod:`offboard.flight` (the flight, its controllers, supervisor, echo check, gain check and report),
:mod:`offboard.transports` (the Transport protocol, pymavlink, MAVSDK, a serial line's load),
:mod:`offboard.logs` (CSV, tlog and ULog readers), :mod:`offboard.identify` (the excitation and
identification commands), :mod:`offboard.campaign` (fly a family of vehicles with several controllers);
the command line is :mod:`offboard.cli`. Nothing here imports :mod:`sitl_mock` but the embedded mock of the
command line, when it is used.
"""

from .flight import (
    LOG_COLUMNS,
    LOG_TEXT_COLUMNS,
    AbortLimits,
    ControlOutput,
    EchoCheck,
    Flight,
    FlightAborted,
    FlightConfig,
    FlightSummary,
    GainCheck,
    Geofence,
    Phase,
    PositionTrackingController,
    ReferenceVelocityController,
    SetpointEchoMonitor,
    SetpointLimits,
    TrackingController,
    TrackingMonitor,
    check_gain,
    declares_uncertainty,
)
from .transports import (
    CommandError,
    LinkError,
    PositionTargetNed,
    PymavlinkTransport,
    TargetEcho,
    Telemetry,
    Transport,
    VehicleRestart,
    VehicleStatus,
    VelocitySetpointNed,
    check_setpoint_clock,
    parse_url,
    wrap_angle,
)

__all__ = [
    "LOG_COLUMNS",
    "LOG_TEXT_COLUMNS",
    "AbortLimits",
    "CommandError",
    "ControlOutput",
    "EchoCheck",
    "Flight",
    "FlightAborted",
    "FlightConfig",
    "FlightSummary",
    "GainCheck",
    "Geofence",
    "LinkError",
    "MavsdkTransport",
    "Phase",
    "PositionTargetNed",
    "PositionTrackingController",
    "PymavlinkTransport",
    "ReferenceVelocityController",
    "SetpointEchoMonitor",
    "SetpointLimits",
    "TargetEcho",
    "Telemetry",
    "TrackingController",
    "TrackingMonitor",
    "Transport",
    "VehicleRestart",
    "VehicleStatus",
    "VelocitySetpointNed",
    "check_gain",
    "check_setpoint_clock",
    "declares_uncertainty",
    "parse_url",
    "wrap_angle",
]


def __getattr__(name: str):  # MAVSDK loads a native library: only when asked for
    if name == "MavsdkTransport":
        from .transports._mavsdk import MavsdkTransport

        return MavsdkTransport
    raise AttributeError(f"module 'offboard' has no attribute {name!r}")
