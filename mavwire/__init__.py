"""mavwire: what every MAVLink party of the project shares, the vehicle (mock or real) and the ground station.

Below both :mod:`offboard` (the ground station's side) and :mod:`sitl_mock` (the mock vehicle): each imports
these facts from here, never from the other, so that flying a real drone loads no mock code and the mock
holds no fact the ground station needs.

* Links (:mod:`mavwire._links`): MAVLink bytes over UDP, TCP, serial ports and in-process pairs
  (:func:`create_link`, :func:`link_pair`, :class:`Link`, :class:`Channel`), byte streams re-framed into
  whole frames (:class:`StreamFramer`).
* URLs (:mod:`mavwire._urls`): MAVSDK's forms ``udpin``, ``udpout``, ``tcpin``, ``tcpout``, ``serial`` and
  ``serial_flowcontrol`` (:func:`parse_url`, :class:`Endpoint`).
* PX4 modes (:mod:`mavwire._px4`): the custom-mode encoding of HEARTBEAT and DO_SET_MODE
  (:class:`FlightMode`, :func:`mode_from_px4`, :func:`mode_from_custom_mode`) and MAV_LANDED_STATE
  (:class:`LandedState`).
* Message intervals (:mod:`mavwire._intervals`): MAV_CMD_SET_MESSAGE_INTERVAL's microseconds, off and default.
* Constants (:mod:`mavwire._constants`): the lockstep mark of AUTOPILOT_VERSION, the force magic number,
  the POSITION_TARGET_TYPEMASK bits.
* The simulated vehicle's plant options (:mod:`mavwire._sim_args`): declared here so that a ground station's
  command line that embeds a mock vehicle offers them without loading the mock.

Nothing here imports :mod:`offboard` or :mod:`sitl_mock`.
"""

from ._constants import (
    FORCE_ARM_DISARM,
    IGNORE_ACCELERATION,
    IGNORE_POSITION,
    IGNORE_VELOCITY,
    IGNORE_YAW,
    IGNORE_YAW_RATE,
    LOCKSTEP_MARK,
    REALTIME_MARK,
    TYPEMASK_BITS,
    TYPEMASK_FORCE,
)
from ._intervals import interval_from_request, interval_us, reported_interval_us
from ._links import (
    Channel,
    InProcessLink,
    Link,
    StreamFramer,
    create_link,
    link_pair,
    parse_packet,
    reset_parser,
)
from ._px4 import FlightMode, LandedState, mode_from_custom_mode, mode_from_px4
from ._sim_args import (
    AIRFRAMES,
    AUTOPILOTS,
    CHANGE_ANNOUNCEMENT,
    CHANGE_KEYS,
    PLANTS,
    add_plant_arguments,
    plant_kind,
)
from ._urls import DEFAULT_BAUD, Endpoint, parse_url

__all__ = [
    "AIRFRAMES",
    "AUTOPILOTS",
    "CHANGE_ANNOUNCEMENT",
    "CHANGE_KEYS",
    "DEFAULT_BAUD",
    "FORCE_ARM_DISARM",
    "IGNORE_ACCELERATION",
    "IGNORE_POSITION",
    "IGNORE_VELOCITY",
    "IGNORE_YAW",
    "IGNORE_YAW_RATE",
    "LOCKSTEP_MARK",
    "PLANTS",
    "REALTIME_MARK",
    "TYPEMASK_BITS",
    "TYPEMASK_FORCE",
    "Channel",
    "Endpoint",
    "FlightMode",
    "InProcessLink",
    "LandedState",
    "Link",
    "StreamFramer",
    "add_plant_arguments",
    "create_link",
    "interval_from_request",
    "interval_us",
    "link_pair",
    "mode_from_custom_mode",
    "mode_from_px4",
    "parse_packet",
    "parse_url",
    "plant_kind",
    "reported_interval_us",
    "reset_parser",
]
