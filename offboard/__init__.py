"""offboard: fly a trajectory with robust gains on a PX4-style autopilot over MAVLink.

The controller (:class:`TrackingController`) is pure: measured state in, velocity setpoint out. The flight
(:class:`Flight`) moves data between a :class:`Transport` (pymavlink's codec by default, or MAVSDK 4.x), the
controller and the CSV log, under one asyncio TaskGroup with a supervisor and bounded shutdown. Before a
gain flies, :func:`check_gain` (:class:`GainCheck`) refuses one that is not Schur stable over the polytope
or is below the required margins, the rule of ``offboard fly`` and ``offboard excite``.
"""

from ._controller import (
    ControlOutput,
    PositionTargetNed,
    PositionTrackingController,
    ReferenceVelocityController,
    SetpointLimits,
    TrackingController,
    VelocitySetpointNed,
    wrap_angle,
)
from ._echo import EchoCheck, SetpointEchoMonitor
from ._flight import LOG_COLUMNS, LOG_TEXT_COLUMNS, Flight, FlightAborted, FlightConfig, FlightSummary, Phase
from ._gaincheck import GainCheck, check_gain, declares_uncertainty
from ._mavlink import PymavlinkTransport
from ._supervisor import AbortLimits, Geofence, TrackingMonitor
from ._transport import (
    CommandError,
    LinkError,
    TargetEcho,
    Telemetry,
    Transport,
    VehicleRestart,
    VehicleStatus,
    check_setpoint_clock,
    parse_url,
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
        from ._mavsdk import MavsdkTransport

        return MavsdkTransport
    raise AttributeError(f"module 'offboard' has no attribute {name!r}")
