"""The flight: the script from connect to disarm, and what it is made of.

Owns :class:`Flight` (connect, arm, take off, stream, OFFBOARD, track, hold, land, disarm, under one
TaskGroup; :mod:`offboard.flight._flight`), the pure controllers (measured state in, setpoint out;
:mod:`offboard.flight._controller`), the supervisor's checks (stale telemetry, geofence, tracking limits;
:mod:`offboard.flight._supervisor`), the setpoint echo check (:mod:`offboard.flight._echo`), the gain check
before arming (:mod:`offboard.flight._gaincheck`) and the flight log's report and picture
(:mod:`offboard.flight._report`). It talks to the vehicle only through a :class:`offboard.Transport`.
"""

from ._controller import (
    ControlOutput,
    PositionTrackingController,
    ReferenceVelocityController,
    SetpointLimits,
    TrackingController,
    describe_control,
)
from ._echo import EchoCheck, SetpointEchoMonitor
from ._flight import (
    ENTRY_RULE,
    LOG_COLUMNS,
    LOG_TEXT_COLUMNS,
    PILOT_MODES,
    EntrySplit,
    Flight,
    FlightAborted,
    FlightConfig,
    FlightSummary,
    Phase,
    PilotHandover,
    change_response,
    split_entry,
)
from ._gaincheck import GainCheck, check_gain, declares_uncertainty
from ._report import plot_flight
from ._supervisor import DIVERGENCE_DEFAULT, AbortLimits, Geofence, TrackingMonitor, divergence_limits

__all__ = ["DIVERGENCE_DEFAULT", "ENTRY_RULE", "LOG_COLUMNS", "LOG_TEXT_COLUMNS", "PILOT_MODES",
           "AbortLimits", "ControlOutput", "EchoCheck", "EntrySplit", "Flight", "FlightAborted",
           "FlightConfig", "FlightSummary", "GainCheck", "Geofence", "Phase", "PilotHandover",
           "PositionTrackingController", "ReferenceVelocityController", "SetpointEchoMonitor",
           "SetpointLimits", "TrackingController", "TrackingMonitor", "change_response", "check_gain",
           "declares_uncertainty", "describe_control", "divergence_limits", "plot_flight", "split_entry"]
