"""The MAVLink facts both sides rely on beyond the generated codec: marks, magic numbers, type-mask bits.

The codec (``pymavlink.dialects.v20.common``) names messages, commands and enums; what it does not name,
and both the vehicle and the ground station must agree on, is here.
"""

from __future__ import annotations

__all__ = [
    "FORCE_ARM_DISARM", "IGNORE_ACCELERATION", "IGNORE_POSITION", "IGNORE_VELOCITY", "IGNORE_YAW",
    "IGNORE_YAW_RATE", "LOCKSTEP_MARK", "REALTIME_MARK", "TYPEMASK_BITS", "TYPEMASK_FORCE",
]

#: The high 4 bytes (big-endian) of a lockstep vehicle's AUTOPILOT_VERSION ``uid`` (a real-time mock has
#: :data:`REALTIME_MARK`; the low bytes hold the system id), so that a client can tell: one whose library
#: re-sends setpoints on its own clock (MAVSDK) would step it behind the controller's back.
LOCKSTEP_MARK = b"LOCK"
#: The high 4 bytes of a real-time mock vehicle's AUTOPILOT_VERSION ``uid``.
REALTIME_MARK = b"MOCK"

#: MAV_CMD_COMPONENT_ARM_DISARM ``param2`` that forces the (dis)arm, PX4's magic number.
FORCE_ARM_DISARM = 21196

#: POSITION_TARGET_TYPEMASK "ignore" bits of SET_POSITION_TARGET_LOCAL_NED and POSITION_TARGET_LOCAL_NED:
#: position x, y, z; velocity x, y, z; acceleration x, y, z; yaw; yaw rate.
IGNORE_POSITION = (1, 2, 4)
IGNORE_VELOCITY = (8, 16, 32)
IGNORE_ACCELERATION = (64, 128, 256)
IGNORE_YAW = 1024
IGNORE_YAW_RATE = 2048
#: The type-mask bit that makes the acceleration a force (PX4 refuses it).
TYPEMASK_FORCE = 512
#: Every bit POSITION_TARGET_TYPEMASK defines.
TYPEMASK_BITS = 4095
