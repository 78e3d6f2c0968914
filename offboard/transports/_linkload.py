"""How much of a serial line a flight's MAVLink streams take, before anything is opened.

A flight asks the vehicle for LOCAL_POSITION_NED and ATTITUDE at the control rate and for the setpoint echo
(POSITION_TARGET_LOCAL_NED) at :attr:`offboard.EchoCheck.rate_hz`, and sends one
SET_POSITION_TARGET_LOCAL_NED per control period; both sides send a HEARTBEAT a second. Frame sizes are
MAVLink 2's, unsigned, with the whole payload (a frame may be shorter when its last fields are zero). A serial
line with 8N1 framing carries ``baud / 10`` bytes per second each way, and PX4 gives a MAVLink instance half
of it by default (``MAV_n_RATE`` 0: ``baud / 20`` bytes/s); beyond that it lowers its stream rates, and the
flight sees missed periods and stale telemetry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from mavwire import parse_url as parse_endpoint

__all__ = ["SerialLoad", "frame_bytes", "serial_load", "serial_load_warning"]

#: MAVLink 2 framing around a payload: the 10-byte header and the 2-byte checksum (no signature).
FRAME_OVERHEAD_BYTES = 12
#: Bits on the line per byte with 8N1 framing: a start bit, 8 data bits, a stop bit.
BITS_PER_BYTE = 10
#: The share of a serial line that PX4 gives a MAVLink instance by default (``MAV_n_RATE`` 0).
PX4_SHARE = 0.5


def frame_bytes(name: str) -> int:
    """The size of a MAVLink 2 frame of message ``name`` (``"ATTITUDE"``, ...), bytes.

    The whole payload (extensions included) in an unsigned frame.

    Raises
    ------
    ValueError
        No such message in the common dialect.
    """
    msg_id = getattr(mavlink2, f"MAVLINK_MSG_ID_{name}", None)
    if msg_id is None:
        raise ValueError(f"no MAVLink message {name!r} in the common dialect")
    return int(mavlink2.mavlink_map[msg_id].unpacker.size) + FRAME_OVERHEAD_BYTES


@dataclass(frozen=True)
class SerialLoad:
    """The load a flight puts on a serial line, each way.

    Attributes
    ----------
    baud : int
        Line rate, bit/s.
    capacity_b_s : float
        What the line carries each way with 8N1 framing, bytes/s.
    down_b_s : float
        What the vehicle is asked to send (telemetry, setpoint echo, heartbeat), bytes/s.
    up_b_s : float
        What the flight sends (setpoints, heartbeat), bytes/s.
    max_rate_hz : float
        The largest control rate at which both directions stay within :data:`PX4_SHARE` of the line, Hz
        (0 when the fixed-rate streams alone exceed it).
    """

    baud: int
    capacity_b_s: float
    down_b_s: float
    up_b_s: float
    max_rate_hz: float

    @property
    def share(self) -> float:
        """The larger direction's share of the line (1 is all of it)."""
        return max(self.down_b_s, self.up_b_s) / self.capacity_b_s


def serial_load(baud: int, rate_hz: float, echo_rate_hz: float) -> SerialLoad:
    """The load of a flight at ``rate_hz`` (telemetry and setpoints) and ``echo_rate_hz`` on a ``baud`` line.

    Parameters
    ----------
    baud : int
        Line rate, bit/s (> 0).
    rate_hz : float
        Control rate: LOCAL_POSITION_NED and ATTITUDE down, SET_POSITION_TARGET_LOCAL_NED up, Hz.
    echo_rate_hz : float
        POSITION_TARGET_LOCAL_NED down, Hz.
    """
    if not baud > 0:
        raise ValueError(f"baud must be > 0, got {baud}")
    capacity = baud / BITS_PER_BYTE
    heartbeat = frame_bytes("HEARTBEAT")  # one a second each way
    down_per_hz = frame_bytes("LOCAL_POSITION_NED") + frame_bytes("ATTITUDE")
    down_fixed = echo_rate_hz * frame_bytes("POSITION_TARGET_LOCAL_NED") + heartbeat
    up_per_hz = frame_bytes("SET_POSITION_TARGET_LOCAL_NED")
    room = PX4_SHARE * capacity
    max_rate = min((room - down_fixed) / down_per_hz, (room - heartbeat) / up_per_hz)
    return SerialLoad(int(baud), capacity, rate_hz * down_per_hz + down_fixed,
                      rate_hz * up_per_hz + heartbeat, max(0.0, max_rate))


def serial_load_warning(url: str, rate_hz: float, echo_rate_hz: float) -> str | None:
    """The warning for a serial ``url`` too slow for a flight's streams (:func:`serial_load`), or ``None``.

    ``None`` for a link that is not serial, or a line on which both directions stay within
    :data:`PX4_SHARE`. Call it before the link is opened.

    Parameters
    ----------
    url : str
        The link, in MAVSDK's form (``serial:///dev/ttyUSB0:57600``).
    rate_hz, echo_rate_hz : float
        As for :func:`serial_load`, Hz.
    """
    ep = parse_endpoint(url, allow_remote=True)
    if ep.mode != "serial":
        return None
    load = serial_load(ep.baud, rate_hz, echo_rate_hz)
    if load.share <= PX4_SHARE:
        return None
    cap = load.capacity_b_s
    fix = "a faster line (921600 baud on a UART)"
    if load.max_rate_hz >= 1:
        fix += f" or --rate {math.floor(load.max_rate_hz)} or less"
    return (f"serial link at {load.baud} baud (about {cap:.0f} bytes/s each way, 8N1) too slow for --rate "
            f"{rate_hz:g}: the vehicle's streams need about {load.down_b_s:.0f} bytes/s "
            f"({100 * load.down_b_s / cap:.0f} %: LOCAL_POSITION_NED and ATTITUDE at {rate_hz:g} Hz, "
            f"POSITION_TARGET_LOCAL_NED at {echo_rate_hz:g} Hz, HEARTBEAT; MAVLink 2), the setpoints "
            f"{load.up_b_s:.0f} bytes/s ({100 * load.up_b_s / cap:.0f} %), and PX4 gives a link half the "
            f"line (MAV_n_RATE 0): streams slow down and periods are missed; use {fix}")
