"""The transports: what the flight needs from a link to a PX4-style autopilot, and who carries it.

Owns the :class:`Transport` protocol with what crosses it (:class:`Telemetry`, :class:`VehicleStatus`,
:class:`TargetEcho`, the setpoints :class:`VelocitySetpointNed` and :class:`PositionTargetNed`, the errors;
:mod:`offboard.transports._transport`, :mod:`offboard.transports._setpoints`), its two implementations,
:class:`PymavlinkTransport` (pymavlink's codec on the link layer of :mod:`mavwire`, the default) and
``MavsdkTransport`` (MAVSDK 4.x, loaded only when asked for: it loads a native library), and the serial
line's load before a flight (:mod:`offboard.transports._linkload`).
"""

from typing import Any

from ._mavlink import PymavlinkTransport
from ._setpoints import PositionTargetNed, VelocitySetpointNed, wrap_angle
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

__all__ = ["CommandError", "LinkError", "MavsdkTransport", "PositionTargetNed", "PymavlinkTransport",
           "TargetEcho", "Telemetry", "Transport", "VehicleRestart", "VehicleStatus", "VelocitySetpointNed",
           "check_setpoint_clock", "open_transport", "parse_url", "wrap_angle"]


def open_transport(kind: str, url: str) -> Transport:
    """The transport ``kind`` (``"pymavlink"`` or ``"mavsdk"``) for the vehicle at ``url``, not yet open.

    For MAVSDK the native library's own lines go to :mod:`logging` (``--verbose`` shows them; stderr stays
    the command's).
    """
    if kind == "mavsdk":
        from ._mavsdk import MavsdkTransport, forward_native_log

        forward_native_log()
        return MavsdkTransport(url)
    return PymavlinkTransport(url)


def __getattr__(name: str) -> Any:  # MAVSDK loads a native library: only when asked for
    if name == "MavsdkTransport":
        from ._mavsdk import MavsdkTransport

        return MavsdkTransport
    raise AttributeError(f"module 'offboard.transports' has no attribute {name!r}")
