"""PX4 flight modes and landed states: the vehicle encodes them, the ground station decodes them.

PX4 packs its mode into HEARTBEAT ``custom_mode`` as ``main_mode << 16 | sub_mode << 24`` and receives it in
MAV_CMD_DO_SET_MODE as ``param2 = main_mode``, ``param3 = sub_mode`` (PX4 ``px4_custom_mode.h``). Main modes:
MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7; AUTO sub modes: READY 1, TAKEOFF 2,
LOITER 3 (Hold), MISSION 4, RTL 5, LAND 6.
"""

from __future__ import annotations

from enum import StrEnum

__all__ = ["FlightMode", "LandedState", "mode_from_custom_mode", "mode_from_px4"]

_MAIN_MANUAL, _MAIN_ALTCTL, _MAIN_POSCTL, _MAIN_AUTO, _MAIN_OFFBOARD = 1, 2, 3, 4, 6
_SUB_TAKEOFF, _SUB_LOITER, _SUB_LAND = 2, 3, 6


class FlightMode(StrEnum):
    """The PX4 modes the mock flies and the pilot commands; the value is PX4's name (equal to that string)."""

    MANUAL = "MANUAL"
    ALTCTL = "ALTCTL"
    POSCTL = "POSCTL"
    AUTO_TAKEOFF = "AUTO.TAKEOFF"
    AUTO_LOITER = "AUTO.LOITER"
    AUTO_LAND = "AUTO.LAND"
    OFFBOARD = "OFFBOARD"

    @property
    def px4_main_sub(self) -> tuple[int, int]:
        """PX4 ``(main_mode, sub_mode)``."""
        return _PX4[self]

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT ``custom_mode``: ``main << 16 | sub << 24``."""
        main, sub = _PX4[self]
        return (main << 16) | (sub << 24)


_PX4: dict[FlightMode, tuple[int, int]] = {
    FlightMode.MANUAL: (_MAIN_MANUAL, 0),
    FlightMode.ALTCTL: (_MAIN_ALTCTL, 0),
    FlightMode.POSCTL: (_MAIN_POSCTL, 0),
    FlightMode.AUTO_TAKEOFF: (_MAIN_AUTO, _SUB_TAKEOFF),
    FlightMode.AUTO_LOITER: (_MAIN_AUTO, _SUB_LOITER),
    FlightMode.AUTO_LAND: (_MAIN_AUTO, _SUB_LAND),
    FlightMode.OFFBOARD: (_MAIN_OFFBOARD, 0),
}


def mode_from_px4(main_mode: int, sub_mode: int) -> FlightMode | None:
    """The mode named by PX4 ``(main_mode, sub_mode)``, or ``None`` if the mock does not fly it.

    The sub mode only matters for AUTO (main mode 4); for the other main modes it is ignored, as PX4 does.
    """
    for mode, (main, sub) in _PX4.items():
        if main == main_mode and (main != _MAIN_AUTO or sub == sub_mode):
            return mode
    return None


def mode_from_custom_mode(custom_mode: int) -> FlightMode | None:
    """The mode of a HEARTBEAT's PX4 ``custom_mode`` (``main << 16 | sub << 24``), or ``None`` (another mode).

    >>> mode_from_custom_mode(FlightMode.OFFBOARD.custom_mode)
    <FlightMode.OFFBOARD: 'OFFBOARD'>
    """
    custom = int(custom_mode)
    return mode_from_px4((custom >> 16) & 0xFF, (custom >> 24) & 0xFF)


class LandedState(StrEnum):
    """MAV_LANDED_STATE, by name (compares equal to the name)."""

    ON_GROUND = "ON_GROUND"
    IN_AIR = "IN_AIR"
    TAKEOFF = "TAKEOFF"
    LANDING = "LANDING"

    @property
    def mavlink(self) -> int:
        """The MAV_LANDED_STATE value (ON_GROUND 1, IN_AIR 2, TAKEOFF 3, LANDING 4)."""
        return {"ON_GROUND": 1, "IN_AIR": 2, "TAKEOFF": 3, "LANDING": 4}[self.value]
