"""Flight logs built row by row for the tests: our CSV log (:data:`offboard.LOG_COLUMNS`) and MAVLink tlogs.

Known inputs for the readers and the campaign's metrics: every value of a row is chosen by the test, the
rest take the values of a vehicle tracking in OFFBOARD, in the air, one metre up, at rest on the reference.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from offboard import LOG_COLUMNS, LOG_TEXT_COLUMNS

#: A row of a vehicle tracking in OFFBOARD, in the air, one metre up on the reference, setpoint zero.
DEFAULT_ROW: dict[str, Any] = dict.fromkeys(LOG_COLUMNS, 0.0) | {
    "phase": "track", "event": "", "mode": "OFFBOARD", "armed": 1.0, "landed_state": "IN_AIR",
    "ref_down_m": -1.0, "meas_down_m": -1.0, "latency_ms": 4.0}


def write_csv_log(path: Path, rows: list[dict[str, Any]]) -> Path:
    """Write ``rows`` (each a dict of the columns it sets; the others from :data:`DEFAULT_ROW`) as a flight
    log CSV: a float NaN as ``nan`` (as the flight writes an unknown value), None as an empty cell."""
    lines = [",".join(LOG_COLUMNS)]
    for r in rows:
        full = DEFAULT_ROW | r
        cells = []
        for c in LOG_COLUMNS:
            v = full[c]
            if v is None:
                cells.append("")
            elif c in LOG_TEXT_COLUMNS:
                cells.append(str(v))
            else:
                cells.append("nan" if isinstance(v, float) and math.isnan(v) else repr(float(v)))
        lines.append(",".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


# --- tlog ---------------------------------------------------------------------------------------------------
#: SET_POSITION_TARGET_LOCAL_NED type mask: velocity and yaw rate used (position, acceleration, yaw ignored).
VELOCITY_YAW_RATE_MASK = 0x05C7
#: PX4's OFFBOARD as HEARTBEAT.custom_mode (main mode 6 in bits 16-23).
PX4_OFFBOARD_CUSTOM_MODE = 6 << 16
#: PX4's POSCTL (main mode 3).
PX4_POSCTL_CUSTOM_MODE = 3 << 16


class Tlog:
    """A MAVLink telemetry log built message by message, each with its own time stamp (us since the epoch)."""

    def __init__(self, start_us: int = 1_700_000_000_000_000) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.start_us = start_us
        self.data = bytearray()

    def add(self, at_us: int, msg: Any, *, gcs: bool = False) -> None:
        """Append ``msg`` stamped ``start_us + at_us``, from the vehicle or (``gcs``) the ground station."""
        packet = msg.pack(self.gcs if gcs else self.mav)
        self.data += struct.pack(">Q", self.start_us + at_us) + packet

    def heartbeat(self, at_us: int, custom_mode: int, *, gcs: bool = False) -> None:
        """A vehicle's (quadrotor, PX4) or a ground station's heartbeat."""
        mav_type = mavlink.MAV_TYPE_GCS if gcs else mavlink.MAV_TYPE_QUADROTOR
        autopilot = mavlink.MAV_AUTOPILOT_INVALID if gcs else mavlink.MAV_AUTOPILOT_PX4
        base = 0 if gcs else mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        self.add(at_us, mavlink.MAVLink_heartbeat_message(mav_type, autopilot, base, custom_mode, 4, 3),
                 gcs=gcs)

    def landed_state(self, at_us: int, state: int) -> None:
        """EXTENDED_SYS_STATE with ``state`` (MAV_LANDED_STATE_*)."""
        self.add(at_us, mavlink.MAVLink_extended_sys_state_message(0, state))

    def position(self, at_us: int, time_boot_ms: int, pos: tuple[float, float, float],
                 vel: tuple[float, float, float]) -> None:
        """LOCAL_POSITION_NED."""
        self.add(at_us, mavlink.MAVLink_local_position_ned_message(time_boot_ms, *pos, *vel))

    def attitude(self, at_us: int, time_boot_ms: int, yaw: float, yaw_rate: float) -> None:
        """ATTITUDE (roll and pitch zero)."""
        self.add(at_us, mavlink.MAVLink_attitude_message(time_boot_ms, 0.0, 0.0, yaw, 0.0, 0.0, yaw_rate))

    def setpoint(self, at_us: int, time_boot_ms: int, vel: tuple[float, float, float], yaw_rate: float, *,
                 mask: int = VELOCITY_YAW_RATE_MASK, echo: bool = False) -> None:
        """SET_POSITION_TARGET_LOCAL_NED from the ground station or (``echo``) POSITION_TARGET_LOCAL_NED."""
        args = (mavlink.MAV_FRAME_LOCAL_NED, mask, 0.0, 0.0, 0.0, *vel, 0.0, 0.0, 0.0, 0.0, yaw_rate)
        if echo:
            self.add(at_us, mavlink.MAVLink_position_target_local_ned_message(time_boot_ms, *args))
        else:
            self.add(at_us, mavlink.MAVLink_set_position_target_local_ned_message(time_boot_ms, 1, 1, *args),
                     gcs=True)

    def write(self, path: Path) -> Path:
        """The log as a file."""
        path.write_bytes(bytes(self.data))
        return path
