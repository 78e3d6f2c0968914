"""The flight: connect, arm, take off, stream, OFFBOARD, track, hold, land, disarm.

One :class:`asyncio.TaskGroup` owns the tasks of a flight:

* the **streamer** runs the controller once per telemetry sample (the vehicle streams position at the
  control rate, set with SET_MESSAGE_INTERVAL), so the receive-to-send path is one controller update; when a
  period passes with no new sample it re-sends from the latest one and counts a missed period. While
  tracking it also watches every sample (:class:`~offboard.TrackingMonitor`: altitude floor, error bound,
  divergence, saturation; the vehicle's armed state, landed state and mode; and the vehicle's echo of the
  setpoint it follows against the setpoints sent, :class:`~offboard.SetpointEchoMonitor`, which catches
  another sender): any of them, or a stale sample (:func:`~offboard.flight._supervisor.stale_sample`), ends
  the tracking; in every phase before the end of tracking it also keeps the vehicle inside the
  geofence (:class:`~offboard.Geofence`, around the take-off point): leaving it ends the flight;
* the **supervisor** watches the heartbeat (its silence makes the mode seen stale);
* the **sequence** is the script itself.

Commands are confirmed by the vehicle's state, not by their ACK alone (:meth:`Flight._confirmed`): a command
whose ACK was lost counts as done when the state shows it, it is retried with backoff within
``command_budget_s``, and it is reported failed only when the vehicle refused it and its state agrees.

Clocks: latency uses the local monotonic clock (``loop.time()``); the reference trajectory runs on the
vehicle's clock (``time_boot_ms`` of the samples, extrapolated by the local clock between samples, and never
backwards), so the same code flies in real time and against a lockstep simulator. A sample is stale when it
is older than ``stale_after_s`` on the vehicle's clock, or, on a real-time vehicle, on the local clock; a
lockstep vehicle (``FlightConfig.lockstep``) pauses its clock when the machine stalls, so there the local
clock bounds only a dead link, and the reference is not extrapolated past the vehicle's clock.

After tracking, whatever ended it, setpoints stop (after a short brake at zero velocity; MAVSDK's own re-send
is stopped too), so that a vehicle still in OFFBOARD falls to its own offboard-loss failsafe, and
:meth:`Flight._bring_down` takes over: hold, then land, then disarm, each confirmed by the vehicle, retried
with backoff until ``recovery_timeout_s`` (every wait is cut at it), acting on the vehicle's actual state
whenever telemetry returns. What the vehicle did on its own is said so and never passes for a landing: a
disarm in the air is a fall (its height and impact speed), a state the vehicle came back with after a
silence, or that no acknowledged command of ours explains, is its failsafe's, and after a restart of the
vehicle (its ``time_boot_ms`` went back) its state confirms nothing. The flight log is flushed on every exit
path.

A pilot is never fought: a switch to a pilot's mode (:data:`PILOT_MODES`, e.g. POSCTL or ALTCTL from the
transmitter) once the vehicle flew in a mode of ours, during tracking or before it, or a pilot's mode met in
the bring-down, hands the vehicle over at once: setpoints stop, no command follows, and the flight ends with
:class:`PilotHandover`, whose message says the vehicle's reported mode, landed state, armed state and
height (``offboard``: exit code 5).
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import logging
import math
import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from rrlqr.validation import as_positive_scalar
from rrlqr.vehicles import STATE_LABELS

from ..transports._setpoints import PositionTargetNed, VelocitySetpointNed
from ..transports._transport import CommandError, LinkError, TargetEcho, Telemetry, Transport
from ._controller import ControlOutput, TrackingController
from ._echo import EchoCheck, SetpointEchoMonitor
from ._supervisor import AbortLimits, Geofence, TrackingMonitor, stale_sample

__all__ = ["ENTRY_FRACTION", "ENTRY_MAX_S", "ENTRY_RULE", "LOG_COLUMNS", "LOG_TEXT_COLUMNS",
           "PASSING_REFUSALS", "PILOT_MODES", "EntrySplit", "Flight", "FlightAborted", "FlightConfig",
           "FlightSummary", "Phase", "PilotHandover", "split_entry"]

log = logging.getLogger(__name__)

#: Columns of the flight log CSV, in order: the one place that names them. Every phase of the flight has rows
#: (one per control period once telemetry flows, one per event before and after). Times: ``time_s`` from the
#: start of the flight (local monotonic clock), ``utc_time_s`` the absolute time (Unix epoch, UTC),
#: ``vehicle_time_s`` the vehicle's own clock (time since boot), ``t_ref_s`` the time on the trajectory.
#: ``event`` says what happened on that row (a command confirmed or failed, a cause of abort), else empty;
#: ``armed`` and ``saturated`` are 0 or 1; values not known on a row (no telemetry yet) are ``nan``.
LOG_COLUMNS: tuple[str, ...] = (
    "time_s", "utc_time_s", "vehicle_time_s", "t_ref_s", "phase", "event", "mode", "armed", "landed_state",
    *(f"ref_{n}" for n in STATE_LABELS),
    *(f"meas_{n}" for n in STATE_LABELS),
    "sp_vn_m_s", "sp_ve_m_s", "sp_vd_m_s", "sp_yaw_rate_rad_s", "saturated", "position_error_m", "latency_ms")
#: The columns of :data:`LOG_COLUMNS` that hold text; all others are numbers.
LOG_TEXT_COLUMNS: tuple[str, ...] = ("phase", "event", "mode", "landed_state")


def _first_leaf(group: BaseExceptionGroup) -> BaseException:
    """The first exception of a (nested) exception group: what a flight's task group failed with."""
    exc: BaseException = group
    while isinstance(exc, BaseExceptionGroup):
        exc = exc.exceptions[0]
    return exc


class Phase(Enum):
    """The phase of a flight (the log's ``phase`` column), and what the streamer sends in it.

    Before tracking (connect, arm, takeoff, offboard entry) the setpoint holds the trajectory's start point;
    while tracking it follows the trajectory; from hold on it is zero velocity.
    """

    CONNECT = "connect"
    ARM = "arm"
    TAKEOFF = "takeoff"
    OFFBOARD = "offboard"  # setpoints stream, OFFBOARD is requested
    TRACK = "track"  # follow the trajectory
    HOLD = "hold"
    LAND = "land"
    DISARM = "disarm"

    @property
    def before_tracking(self) -> bool:
        """True for the phases that stream the start point."""
        return self in (Phase.CONNECT, Phase.ARM, Phase.TAKEOFF, Phase.OFFBOARD)

    @property
    def after_tracking(self) -> bool:
        """True for the phases that stream zero velocity."""
        return self in (Phase.HOLD, Phase.LAND, Phase.DISARM)


#: With no position sample since the last heartbeat, how long the heartbeat's state waits for one (or for
#: a dropped one) before it counts on its own (a restarted vehicle's samples arrive within it, even at a
#: few Hz), s.
_HEARTBEAT_SETTLE_S = 0.5

#: Longest wait between two looks of the bring-down at the vehicle's state, s; with a lockstep vehicle,
#: whose clock may run many times faster than ours once it flies itself (in Hold or Land), shorter.
BRING_DOWN_TURN_S = 0.05
BRING_DOWN_TURN_LOCKSTEP_S = 0.002

#: Refusals whose cause can pass, retried within ``command_budget_s``: MAV_RESULT_TEMPORARILY_REJECTED (PX4:
#: "not now", e.g. OFFBOARD before the setpoint stream has lasted long enough), and MAVSDK's local
#: ``NO_SETPOINT_SET`` (its offboard plugin forgets the setpoint on every heartbeat not in OFFBOARD until
#: the next one is set, so a start can fall between the two although setpoints stream) and ``BUSY``.
PASSING_REFUSALS = frozenset({"TEMPORARILY_REJECTED", "NO_SETPOINT_SET", "BUSY"})

#: PX4 modes in which a pilot flies: the flight never commands against them.
PILOT_MODES = frozenset({"MANUAL", "ALTCTL", "POSCTL", "STABILIZED", "ACRO", "RATTITUDE"})


class FlightAborted(RuntimeError):
    """The flight ended early for a reason the user must see (a failed check, stale telemetry, ...)."""


class PilotHandover(FlightAborted):
    """A pilot took the vehicle (a mode of :data:`PILOT_MODES`): the flight handed it over at once.

    Setpoints are stopped and no command follows; the message says, as the vehicle reported it, who holds
    the vehicle, in which mode, at what height, and whether it is armed. ``offboard`` exits with code 5.
    """


#: Entry transient, the rule: from the start of tracking until the position error first falls to
#: ``ENTRY_FRACTION`` of its value at the start (the take-off hand-over), and at most ``ENTRY_MAX_S`` s of
#: vehicle time; an error that grows above its value at the start ends it at once (a diverging flight has
#: no hand-over to set apart). The largest error after it is the flight's maximum error; the largest in it
#: is reported apart (summary, ``--json``, campaign statistics and flight picture alike, all by
#: :func:`split_entry`).
ENTRY_FRACTION = 0.05
#: Longest entry transient, s of vehicle time on the trajectory (see :data:`ENTRY_FRACTION`).
ENTRY_MAX_S = 2.0
#: The rule of :data:`ENTRY_FRACTION` in words (the summaries print it).
ENTRY_RULE = (f"from the start of tracking until the error first falls to {ENTRY_FRACTION:.0%} of its value "
              f"there, at most {ENTRY_MAX_S:g} s; over before it starts if the error grows above that value")


@dataclass(frozen=True)
class EntrySplit:
    """A tracking phase split at the end of its entry transient (:func:`split_entry`).

    Attributes
    ----------
    index : int
        First sample after the entry transient (``0``: none; the number of samples: no sample after it).
    entry_s : float
        Length of the entry transient, s (trajectory time of sample ``index``, or of the last sample).
    entry_max_m : float
        Largest position error in the entry transient, m: the first sample's when the entry is empty
        (``nan`` without samples).
    after_max_m : float
        Largest position error after it, m (``nan`` when no sample follows it).
    """

    index: int
    entry_s: float
    entry_max_m: float
    after_max_m: float


def split_entry(t_s: Any, error_m: Any) -> EntrySplit:
    """Split the tracking phase's position errors at the end of the entry transient (:data:`ENTRY_RULE`).

    Parameters
    ----------
    t_s : (k,) array_like
        Time of each sample on the trajectory, s from the start of tracking, non-decreasing.
    error_m : (k,) array_like
        Position error (3-D norm) of each sample, m, finite.

    Returns
    -------
    EntrySplit
    """
    t = np.asarray(t_s, dtype=float).reshape(-1)
    e = np.asarray(error_m, dtype=float).reshape(-1)
    if t.shape != e.shape:
        raise ValueError(f"t_s and error_m must have the same length, got {t.size} and {e.size}")
    nan = float("nan")
    if e.size == 0:
        return EntrySplit(0, 0.0, nan, nan)
    ends = (e <= ENTRY_FRACTION * e[0]) | (t - t[0] >= ENTRY_MAX_S)
    k = int(np.argmax(ends)) if ends.any() else e.size
    grew = e > e[0]
    if grew.any() and int(np.argmax(grew)) < k:  # it grew before it settled: no hand-over to set apart
        return EntrySplit(0, 0.0, float(e[0]), float(e.max()))
    entry_s = float((t[k] if k < e.size else t[-1]) - t[0])
    return EntrySplit(k, entry_s, float(e[:max(k, 1)].max()), float(e[k:].max()) if k < e.size else nan)


#: The error band of :func:`change_response`'s recovery time, m.
RECOVERY_BAND_M = 0.05


def change_response(t_s: Any, error_m: Any, t_change_s: float, *,
                    band_m: float = RECOVERY_BAND_M) -> dict[str, float]:
    """How the tracking error answered a change of the vehicle at trajectory time ``t_change_s`` (s).

    Parameters
    ----------
    t_s, error_m : (k,) array_like
        Trajectory time (s, non-decreasing) and 3-D position error (m) of each tracking sample.
    t_change_s : float
        When the vehicle changed, s on the same clock.
    band_m : float
        Error band of the recovery, m.

    Returns
    -------
    dict
        ``rms_before_m``, ``rms_after_m``, ``max_after_m`` (m; ``nan`` without samples on that side) and
        ``recovery_s``: from the change until the error is within ``band_m`` for good (0 when it never left
        the band, ``inf`` when it was outside at the last sample).
    """
    t = np.asarray(t_s, dtype=float).reshape(-1)
    e = np.asarray(error_m, dtype=float).reshape(-1)
    if t.shape != e.shape:
        raise ValueError(f"t_s and error_m must have the same length, got {t.size} and {e.size}")
    before, after = e[t < t_change_s], e[t >= t_change_s]
    nan = float("nan")
    out = {"rms_before_m": float(np.sqrt(np.mean(before ** 2))) if before.size else nan,
           "rms_after_m": float(np.sqrt(np.mean(after ** 2))) if after.size else nan,
           "max_after_m": float(after.max()) if after.size else nan, "recovery_s": nan}
    if after.size:
        ta = t[t >= t_change_s]
        outside = np.flatnonzero(after > band_m)
        out["recovery_s"] = (0.0 if outside.size == 0 else math.inf if outside[-1] == after.size - 1
                             else float(ta[outside[-1] + 1] - t_change_s))
    return out


@dataclass(frozen=True)
class FlightConfig:
    """Settings of one flight.

    Attributes
    ----------
    rate_hz : float
        Control and telemetry rate, Hz (the gain's model has ``dt = 1 / rate_hz``).
    stale_after_s : float
        Telemetry older than this ends the tracking, s: on the vehicle's clock, and on a real-time vehicle
        also on the local clock (:func:`offboard.flight._supervisor.stale_sample`).
    connect_timeout_s, takeoff_timeout_s : float
        Bounds on the waits for the vehicle and for the climb, s (wall clock).
    command_timeout_s : float
        Bound of one attempt of a command (the transport's own retries included), s.
    command_budget_s : float
        Time within which a command is retried (with backoff) until the vehicle's state confirms it, s.
    confirm_wait_s : float
        After each attempt, how long the state is watched for the command's effect, s.
    offboard_warmup_s : float
        Vehicle time of setpoint streaming before OFFBOARD is requested (PX4 wants > 2 Hz for ~1 s), s.
    hold_after_s : float
        Time held at the end point before landing, s.
    takeoff_tolerance_m : float
        Altitude error accepted as "took off", m.
    heartbeat_timeout_s : float
        No heartbeat for this long before the end of tracking ends the flight (the mode seen is stale), s.
    link_timeout_s : float
        No message of any kind for this long: the link counts as down, s.
    recovery_timeout_s : float
        How long hold, land and disarm are retried until the vehicle confirms it landed and disarmed, s:
        counted from the failure (or the end of the trajectory), a bound on the whole recovery.
    hold_before_land_s : float
        Time in a confirmed Hold before landing is requested, s; with ``lockstep``, on the vehicle's clock
        or ours, whichever reaches it first (a lockstep vehicle that flies itself may run ahead of real
        time; one whose samples stopped is still told to land).
    brake_s : float
        Zero-velocity setpoints are sent for this long after tracking ends, then setpoints stop, s.
    abort : AbortLimits
        The tracking checks (altitude floor, error bound, divergence, saturation).
    echo : EchoCheck
        The setpoint echo check (:mod:`offboard.flight._echo`): the vehicle's POSITION_TARGET_LOCAL_NED
        against the setpoints sent; a sustained mismatch ends the tracking. A vehicle that does not stream it
        is flown without the check (``FlightSummary.setpoint_echo`` says which).
    geofence : Geofence
        The cylinder around the take-off point (for a vehicle already in the air: around where the flight
        started, heights from the local origin) that the vehicle must not leave before tracking ends;
        leaving it ends the flight (hold, then land).
    lockstep : bool
        The vehicle steps in lockstep with the setpoints (``sitl-mock --speed fast``, ``offboard fly
        --fast``): its clock pauses when the loop or the machine stalls. A sample's age is then judged on the
        vehicle's clock only, and no new sample for ``link_timeout_s`` of local time is a dead link.
    """

    rate_hz: float = 100.0
    stale_after_s: float = 0.2
    connect_timeout_s: float = 15.0
    command_timeout_s: float = 3.0
    command_budget_s: float = 20.0
    confirm_wait_s: float = 1.2
    takeoff_timeout_s: float = 30.0
    offboard_warmup_s: float = 1.2
    hold_after_s: float = 1.0
    takeoff_tolerance_m: float = 0.15
    heartbeat_timeout_s: float = 10.0
    link_timeout_s: float = 1.0
    recovery_timeout_s: float = 60.0
    hold_before_land_s: float = 1.0
    brake_s: float = 0.3
    abort: AbortLimits = field(default_factory=AbortLimits)
    echo: EchoCheck = field(default_factory=EchoCheck)
    geofence: Geofence = field(default_factory=Geofence)
    lockstep: bool = False

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if name not in ("abort", "echo", "geofence", "lockstep"):
                as_positive_scalar(name, value)
        if not isinstance(self.abort, AbortLimits):
            raise ValueError("abort must be an offboard.AbortLimits")
        if not isinstance(self.echo, EchoCheck):
            raise ValueError("echo must be an offboard.EchoCheck")
        if not isinstance(self.geofence, Geofence):
            raise ValueError("geofence must be an offboard.Geofence")
        if not isinstance(self.lockstep, bool):
            raise ValueError(f"lockstep must be True or False, got {self.lockstep!r}")


@dataclass
class FlightSummary:
    """Figures of a flight, computed from the tracking phase.

    Attributes
    ----------
    completed : bool
        True when the whole trajectory was flown within the error bound and the vehicle confirmed that it
        landed and disarmed.
    reason : str
        Why the flight ended (the cause of an abort, with what the vehicle confirmed afterwards).
    trajectory_flown : bool
        The whole trajectory was tracked.
    landed_confirmed : bool
        The vehicle's state showed it landed and disarmed at the end (never after a fall or a restart).
    fall_height_m, impact_speed_m_s : float
        A disarm in the air: the height it was seen at (m) and the largest downward speed before the vehicle
        reported ON_GROUND (m/s); ``nan`` without a fall.
    vehicle_restarted : bool
        The vehicle rebooted during the flight (its clock went back): its state after it confirms nothing.
    handed_over : bool
        A pilot took the vehicle and the flight handed it over (:class:`PilotHandover`).
    tracking_s : float
        Vehicle time spent tracking, s.
    rms_position_error_m : float
        Over the tracking phase (3-D position error), m.
    max_position_error_m : float
        Largest 3-D position error after the entry transient (:func:`split_entry`, :data:`ENTRY_RULE`), m;
        ``nan`` when tracking ended within it.
    entry_position_error_m, entry_transient_s : float
        Largest 3-D position error in the entry transient (the take-off hand-over), m, and its length, s.
    setpoint_rate_hz : float
        Setpoints sent per second of vehicle time while tracking.
    latency_ms : dict
        Receive-to-send latency percentiles (p50, p90, p99, max), ms.
    missed_periods : int
        Control periods that passed without a new telemetry sample.
    saturated : int
        Setpoints changed by the limits.
    setpoints_sent : int
    telemetry_duplicates, telemetry_reordered : int
        Samples dropped because their vehicle timestamp was equal to / older than the newest.
    final_mode, final_landed_state : str
    armed_at_end : bool
        As last reported by the vehicle.
    setpoint_echo : str
        Whether the setpoint echo check was active (``"active: ..."``, with the echoes compared and how
        many matched no setpoint sent) or not (``"inactive: ..."``: no POSITION_TARGET_LOCAL_NED came;
        ``"not run: ..."``: tracking never started).
    vehicle_messages : list of (float, float, str)
        What the vehicle said (STATUSTEXT, over a transport that keeps them) while setpoints streamed: the
        trajectory time when it came (s; ``nan`` outside tracking), the vehicle's clock (s) and the text.
        Each is also an event row of the log, ``vehicle: TEXT``.
    """

    completed: bool = False
    reason: str = ""
    trajectory_flown: bool = False
    landed_confirmed: bool = False
    fall_height_m: float = float("nan")
    impact_speed_m_s: float = float("nan")
    vehicle_restarted: bool = False
    handed_over: bool = False
    tracking_s: float = 0.0
    rms_position_error_m: float = float("nan")
    max_position_error_m: float = float("nan")
    entry_position_error_m: float = float("nan")
    entry_transient_s: float = float("nan")
    setpoint_rate_hz: float = 0.0
    latency_ms: dict[str, float] = field(default_factory=dict)
    missed_periods: int = 0
    saturated: int = 0
    setpoints_sent: int = 0
    telemetry_duplicates: int = 0
    telemetry_reordered: int = 0
    final_mode: str = ""
    final_landed_state: str = ""
    armed_at_end: bool = True
    setpoint_echo: str = ""
    vehicle_messages: list[tuple[float, float, str]] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (non-finite numbers as None)."""
        def clean(v: Any) -> Any:
            if isinstance(v, float) and not math.isfinite(v):
                return None
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            return v
        return {k: clean(v) for k, v in self.__dict__.items()}


#: A heartbeat older than this (s, local clock) no longer speaks for the vehicle's mode and armed state: PX4
#: beats at 1 Hz, so this is several beats missed.
HEARTBEAT_STALE_S = 3.0


def _state_text(tr: Transport, height_m: float = math.nan) -> str:
    """What the vehicle reports: mode, landed state, armed or not, height; a mode and armed state from a
    heartbeat older than :data:`HEARTBEAT_STALE_S` are given as that heartbeat's, with its age."""
    st = tr.status
    armed = "armed" if st.armed else "disarmed"
    text = f"{st.mode}, {st.landed_state}, {armed}"
    if math.isfinite(st.heartbeat_s):
        age = asyncio.get_running_loop().time() - st.heartbeat_s
        if age > HEARTBEAT_STALE_S:
            text = f"{st.landed_state} (no heartbeat for {age:.0f} s; the last said {st.mode}, {armed})"
    return text if not math.isfinite(height_m) else f"{text}, {height_m:.1f} m above the take-off point"


async def retry_with_backoff(attempt: Callable[[], Awaitable[bool]], *, pause_s: float = 0.1,
                             max_pause_s: float = 1.0) -> None:
    """Call ``attempt`` until it returns True, with a pause between tries that doubles up to ``max_pause_s``.

    The one retry rule of the flight's commands (:meth:`Flight._confirmed`, the telemetry rate): ``attempt``
    decides when to give up (it raises) and what to log; this waits ``pause_s``, ``2 pause_s``, ... (s).
    """
    pause = pause_s
    while not await attempt():
        await asyncio.sleep(pause)
        pause = min(pause * 2, max_pause_s)


@dataclass
class _BringDown:
    """Where a bring-down stands: its deadline (local monotonic time, s), what the outcome's reason starts
    with, the backoff while the link is silent, the Hold tried, and what was said already."""

    prefix: str
    deadline: float
    pause_s: float = 0.25
    hold_since: float | None = None
    hold_since_vehicle_s: float = math.nan  # the vehicle's clock in the first sample after it began, s
    hold_tries: int = 0
    silent_logged: bool = False
    pilot_logged: bool = False

    def may_hold(self) -> bool:
        """Hold not reached yet and tried less than twice (then it lands)."""
        return self.hold_since is None and self.hold_tries < 2


class Flight:
    """Fly one trajectory with one controller over one transport.

    Parameters
    ----------
    transport : Transport
        An unopened link to the autopilot (the flight opens and closes it).
    controller : TrackingController
    config : FlightConfig
    log_path : path, optional
        CSV flight log (columns :data:`LOG_COLUMNS`): one row per control period and one per event.
    progress : callable, optional
        ``progress(t_ref_s, duration_s, position_error_m)`` called about 5 times per second while tracking.

    Attributes
    ----------
    summary : FlightSummary
        Filled in as the flight goes, final once :meth:`run` returns or raises.
    log_rows : int
        Rows written to the flight log so far (its header aside; 0 without ``log_path``).
    """

    def __init__(self, transport: Transport, controller: TrackingController,
                 config: FlightConfig | None = None, *, log_path: str | Path | None = None,
                 progress: Callable[[float, float, float], None] | None = None) -> None:
        self.transport = transport
        self.controller = controller
        # what a controller may add (TrackingController's hooks; any other controller object has none)
        self._controller_log: Callable[[], Sequence[float]] = getattr(controller, "log_values", tuple)
        self._after_send: Callable[[bool], None] | None = getattr(controller, "after_send", None)
        self.config = config or FlightConfig()
        self.log_path = None if log_path is None else Path(log_path)
        self.progress = progress
        self.summary = FlightSummary()
        self.monitor = TrackingMonitor(self.config.abort)
        self.echo = SetpointEchoMonitor(self.config.echo)
        self._echo_noted = False
        self._phase = Phase.CONNECT
        self._start_s = 0.0
        self._t0_vehicle: float | None = None
        self._stream_started_vehicle: float | None = None
        self._last_vehicle_s = -math.inf
        self._ground_down: float | None = None  # down coordinate of the take-off point, m
        self._fence_center: tuple[float, float] | None = None  # north, east of the geofence's axis, m
        self._errors: list[tuple[float, float]] = []  # (t_ref s, position error m) of each tracking period
        self._latencies: list[float] = []
        self._track_count = 0
        self._tracking_ended_s: float | None = None  # local time when tracking stopped
        self._setpoints_stopped = False
        self._commanded = False  # something that moves the vehicle was sent
        self._unanswered: set[str] = set()  # commands of the bring-down whose last try went unanswered
        self._bring_down_failed = False
        self._stats0 = {"duplicates": 0, "reordered": 0}
        self._writer: Any = None
        self._file: Any = None
        self.log_rows = 0  # rows written to the flight log (header aside)
        self._last_progress = -math.inf
        self._last_state_row = -math.inf
        self._streaming = False
        # what the vehicle did on its own (see _observe, _restart_text, _changed_while_silent)
        self._restarts0 = 0  # restarts the transport had seen before this flight
        self._texts_seen = 0  # STATUSTEXTs the transport had counted when last looked at
        self._was_armed = False
        self._was_on_ground = True
        self._fall_from_m: float | None = None  # height at which a disarm in the air was seen, m
        self._impact_m_s = 0.0  # largest downward speed while falling, m/s
        self._failsafe_note: str | None = None
        self._ours_seen = False  # the vehicle was seen armed in a mode of ours (see _pilot_before_tracking)
        self._sampleless: tuple[float, int] | None = None  # see _state_current
        self._silent_state: tuple[str, bool, str] | None = None  # mode, armed, landed as it went silent

    # -- helpers ----------------------------------------------------------------------------------------
    @property
    def tracking_errors(self) -> tuple[np.ndarray, np.ndarray]:
        """Trajectory time (s) and 3-D position error (m) of every tracking period so far."""
        if not self._errors:
            return np.zeros(0), np.zeros(0)
        t, e = np.asarray(self._errors).T
        return t, e

    @property
    def duration_s(self) -> float:
        """Trajectory duration, s."""
        return float(self.controller.trajectory.duration_s)

    @property
    def phase(self) -> Phase:
        """The current phase."""
        return self._phase

    def _vehicle_now(self, tel: Telemetry, now: float, fresh: bool) -> float:
        # a fresh sample is answered at its own time (and exactly so in lockstep); an old one is re-sent
        # at its time plus the local time elapsed since it arrived (in lockstep: the newest time the vehicle
        # showed, its clock may be paused); the clock never runs backwards
        if fresh:
            t = tel.vehicle_time_s
        elif self.config.lockstep:
            t = self._vehicle_clock(tel)
        else:
            t = tel.vehicle_time_s + max(0.0, now - tel.received_s)
        return max(t, self._last_vehicle_s)

    def _vehicle_clock(self, tel: Telemetry) -> float:
        """The newest time the vehicle's clock showed: the sample's, or a later setpoint echo's, s."""
        echo = getattr(self.transport, "latest_target", None)
        t = tel.vehicle_time_s
        if echo is not None and echo.vehicle_time_s > t:
            t = echo.vehicle_time_s
        return t

    def _stale(self, tel: Telemetry | None, now: float) -> str | None:
        """The cause of a stale-telemetry abort at local time ``now``, or ``None`` (:func:`stale_sample`)."""
        cfg = self.config
        if tel is None:
            return "telemetry lost: no sample from the vehicle"
        return stale_sample(wall_age_s=now - tel.received_s, vehicle_age_s=self._vehicle_clock(tel) -
                            tel.vehicle_time_s, stale_after_s=cfg.stale_after_s, lockstep=cfg.lockstep,
                            dead_link_s=cfg.link_timeout_s)

    def _check_fence(self, tel: Telemetry) -> str | None:
        """The geofence abort this sample calls for, or ``None`` (also before the take-off point is known)."""
        if self._fence_center is None:
            return None
        north, east = (tel.position_ned_m[i] - self._fence_center[i] for i in (0, 1))
        return self.config.geofence.breach(math.hypot(north, east), self._height_m(tel))

    def _t_ref(self, vehicle_s: float) -> float:
        return 0.0 if self._t0_vehicle is None else vehicle_s - self._t0_vehicle

    def _height_m(self, tel: Telemetry | None) -> float:
        if tel is None or self._ground_down is None:
            return math.nan
        return self._ground_down - tel.position_ned_m[2]

    def _live(self) -> bool:
        """A message of any kind came from the vehicle within ``link_timeout_s``."""
        loop = asyncio.get_running_loop()
        return loop.time() - self.transport.status.last_message_s <= self.config.link_timeout_s

    async def _wait_for(self, predicate: Callable[[], bool], *, timeout_s: float, what: str) -> None:
        try:
            async with asyncio.timeout(timeout_s):
                while not predicate():
                    await asyncio.sleep(0.01)
        except TimeoutError:
            raise FlightAborted(f"timed out after {timeout_s:g} s waiting for {what}") from None

    async def _until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for ``predicate``; return whether it became true."""
        with contextlib.suppress(FlightAborted):
            await self._wait_for(predicate, timeout_s=timeout_s, what="")
        return predicate()

    async def _wait_vehicle_time(self, seconds: float, *, what: str) -> None:
        start = self._last_vehicle_s
        await self._wait_for(lambda: self._last_vehicle_s - start >= seconds,
                             timeout_s=seconds * 5 + self.config.connect_timeout_s, what=what)

    def _row(self, *, event: str = "", vehicle_s: float = math.nan, t_ref: float = math.nan,
             ref: np.ndarray | None = None, meas: np.ndarray | None = None,
             setpoint: VelocitySetpointNed | PositionTargetNed | None = None, saturated: bool = False,
             error_m: float = math.nan,
             latency_ms: float = math.nan) -> None:
        """Write one log row (:data:`LOG_COLUMNS`); missing values are ``nan``."""
        if self._writer is None:
            return
        loop_now = asyncio.get_running_loop().time()
        st = self.transport.status
        nan8 = (math.nan,) * 8
        # the fields a log keeps of any setpoint (as_array's), and plain numbers: formatting numpy's scalars
        # one by one takes twice as long
        sp = ((math.nan,) * 4 if setpoint is None else
              (setpoint.north_m_s, setpoint.east_m_s, setpoint.down_m_s, setpoint.yaw_rate_rad_s))
        self.log_rows += 1
        self._writer.writerow([
            f"{loop_now - self._start_s:.6f}", f"{time.time():.6f}", f"{vehicle_s:.4f}", f"{t_ref:.4f}",
            self._phase.value, event, st.mode, int(st.armed), st.landed_state,
            *(f"{v:.6g}" for v in (nan8 if ref is None else np.asarray(ref).tolist())),
            *(f"{v:.6g}" for v in (nan8 if meas is None else np.asarray(meas).tolist())),
            *(f"{v:.6g}" for v in sp), int(saturated), f"{error_m:.6g}", f"{latency_ms:.4f}",
            *(f"{v:.6g}" for v in self._controller_log())])

    def _state_row(self, event: str = "") -> None:
        """A row with the latest measured state (no setpoint): events, and periods without setpoints."""
        tel = self.transport.latest
        self._row(event=event, vehicle_s=math.nan if tel is None else tel.vehicle_time_s,
                  meas=None if tel is None else tel.state())

    def _event(self, text: str, *, phase: Phase | None = None) -> None:
        """Enter ``phase`` (if given) and log ``text`` on a row of its own, with the latest measured state."""
        if phase is not None:
            self._phase = phase
        self._state_row(text)
        log.info("%s: %s", self._phase.value, text)

    async def _confirmed(self, name: str, send: Callable[[], Awaitable[None]], done: Callable[[], bool],
                         *, budget_s: float | None = None) -> None:
        """Send a command until the vehicle's state shows it (``done()``), with backoff within a budget.

        A lost ACK does not fail the command when the state shows it done; a refusal fails it only when the
        state, watched a little longer, agrees it was not done, except a refusal whose cause can pass
        (:data:`PASSING_REFUSALS`), which is retried like a lost ACK (the streamer keeps streaming
        setpoints meanwhile) and fails with its own result only when the budget is spent.

        Raises
        ------
        CommandError
            Refused (and not done), or not confirmed within ``budget_s`` (result ``TIMEOUT``, or the
            passing refusal that the last attempt got).
        """
        cfg, loop = self.config, asyncio.get_running_loop()
        deadline = loop.time() + (cfg.command_budget_s if budget_s is None else budget_s)
        attempts = 0
        last: CommandError | None = None

        def confirmed() -> bool:
            if done():
                self._event(f"{name} confirmed by the vehicle" + (f" (attempt {attempts})" if attempts > 1
                                                                     else ""))
                return True
            return False

        async def attempt() -> bool:
            nonlocal attempts, last
            if confirmed():
                return True
            attempts += 1
            refused: CommandError | None = None
            try:
                async with asyncio.timeout(max(0.1, min(cfg.command_timeout_s, deadline - loop.time()))):
                    await send()
            except CommandError as exc:
                last = exc
                if exc.result != "TIMEOUT" and not exc.result.startswith("NOT_APPLIED") \
                        and exc.result not in PASSING_REFUSALS:
                    refused = exc
            except TimeoutError:
                last = CommandError(name, "TIMEOUT")
            wait_s = cfg.confirm_wait_s if refused is None else min(cfg.confirm_wait_s, 0.5)
            if await self._until(done, wait_s):
                return confirmed()
            if refused is not None:
                self._event(f"{name} refused ({refused.result}); the vehicle's state agrees: "
                            f"{_state_text(self.transport)}")
                raise refused
            if loop.time() >= deadline:
                detail = (f"not confirmed by the vehicle after {attempts} attempts; it reports "
                          f"{_state_text(self.transport)}")
                self._event(f"{name} {detail}")
                if last is not None and last.result in PASSING_REFUSALS:  # the refusal's cause did not pass
                    raise CommandError(name, last.result, detail) from last
                raise CommandError(name, "TIMEOUT", detail) from last
            log.info("%s not confirmed yet (attempt %d: %s); retrying", name, attempts, last)
            return False

        await retry_with_backoff(attempt)

    async def _set_rate(self) -> None:
        """Ask for telemetry at ``rate_hz``; an unanswered request passes if the samples already come."""
        cfg, tr, loop = self.config, self.transport, asyncio.get_running_loop()
        deadline = loop.time() + cfg.command_budget_s

        async def attempt() -> bool:
            try:
                async with asyncio.timeout(cfg.command_timeout_s):
                    await tr.set_telemetry_rate(cfg.rate_hz)
                self._event(f"telemetry rate {cfg.rate_hz:g} Hz accepted")
                return True
            except (CommandError, TimeoutError) as exc:
                result = exc.result if isinstance(exc, CommandError) else "TIMEOUT"
                if result != "TIMEOUT" or loop.time() >= deadline:
                    rate = await self._measured_rate(1.0)
                    if rate >= 0.5 * cfg.rate_hz:
                        self._event(f"telemetry rate request not acknowledged ({result}); samples arrive at "
                                    f"{rate:.0f} Hz")
                        return True
                    raise
            return False

        await retry_with_backoff(attempt)

    async def _set_target_rate(self) -> None:
        """Ask for the setpoint echo at ``echo.rate_hz``, once: a refusal leaves it at the vehicle's rate."""
        rate, set_rate = self.config.echo.rate_hz, getattr(self.transport, "set_target_rate", None)
        if set_rate is None:
            return
        try:
            async with asyncio.timeout(self.config.command_timeout_s):
                await set_rate(rate)
            self._event(f"setpoint echo (POSITION_TARGET_LOCAL_NED) at {rate:g} Hz accepted")
        except (CommandError, TimeoutError) as exc:
            self._event(f"setpoint echo rate request not accepted ({exc or 'timed out'}): the echo, if any, "
                        "comes at the vehicle's own rate")

    async def _measured_rate(self, seconds: float) -> float:
        """New telemetry samples per second over ``seconds`` of local time."""
        loop = asyncio.get_running_loop()
        end, n = loop.time() + seconds, 0
        while (left := end - loop.time()) > 0:
            try:
                await self.transport.next_telemetry(timeout_s=left)
                n += 1
            except TimeoutError:
                break
        return n / seconds

    # -- tasks ------------------------------------------------------------------------------------------
    def _end_tracking(self, cause: str) -> None:
        """Stop tracking now (log the cause); the streamer brakes, then setpoints stop."""
        if self._tracking_ended_s is None:
            self._tracking_ended_s = asyncio.get_running_loop().time()
        if not self._phase.after_tracking:
            self._event(cause, phase=Phase.HOLD)

    def _check_tracking(self, tel: Telemetry, out: ControlOutput, vehicle_s: float) -> str | None:
        """The cause of an abort seen in this sample (the vehicle's state, the tracking monitor), or ``None``.

        The setpoint echo check is not here: it judges setpoints already sent (:meth:`_check_echo`).
        """
        st = self.transport.status
        if not st.armed:
            return "vehicle disarmed during tracking (armed state lost)"
        if st.landed_state == "ON_GROUND":
            return "vehicle reports landed state ON_GROUND during tracking"
        if st.mode != "OFFBOARD":
            pilot = ", a pilot's mode" if st.mode in PILOT_MODES else ""
            return f"vehicle left OFFBOARD during tracking (now {st.mode}{pilot})"
        return self.monitor.update(vehicle_s, out.position_error_m, out.saturated, self._height_m(tel))

    def _check_echo(self, vehicle_s: float, echo: TargetEcho | None) -> str | None:
        """The setpoint echo check on ``echo`` (the newest before this period's send), against the setpoints
        sent before this period's; notes once whether the vehicle streams one."""
        cause = None if echo is None else self.echo.update(echo)
        if not self._echo_noted:
            if self.echo.active:
                self._echo_noted = True
                self._event("setpoint echo check active (the vehicle streams POSITION_TARGET_LOCAL_NED)")
            elif self._t_ref(vehicle_s) > 2.0:
                self._echo_noted = True
                self._event("no POSITION_TARGET_LOCAL_NED from the vehicle: flying without the setpoint "
                            "echo check")
        return cause

    async def _streamer(self) -> None:
        self._streaming = True
        try:
            await self._stream()
        finally:
            self._streaming = False

    async def _stream(self) -> None:
        cfg, tr, loop = self.config, self.transport, asyncio.get_running_loop()
        period = 1.0 / cfg.rate_hz
        while True:
            try:
                tel: Telemetry | None = await tr.next_telemetry(timeout_s=1.5 * period)
                fresh = True
            except TimeoutError:
                tel, fresh = tr.latest, False
                if self._phase is Phase.TRACK:
                    self.summary.missed_periods += 1
            now = loop.time()
            if fresh:
                self._observe(tel)
            if self._phase.after_tracking:
                if tel is not None and self._texts_counted() > self._texts_seen:
                    self._vehicle_texts(tel.vehicle_time_s, math.nan)
                await self._after_tracking(tel, fresh, now)
                if not fresh:
                    await asyncio.sleep(period / 2)
                continue
            restart = self._restart_text()
            if restart is not None:  # its position and clock are a new boot's: nothing to track against
                self._end_tracking(restart)
                raise FlightAborted(restart)
            stale = self._stale(tel, now)
            if stale is not None and await self._fresh_after_io():
                continue  # the samples were waiting in the socket: the loop itself was late, not the link
            if stale is not None or not tel.is_finite():
                cause = stale or "telemetry with non-finite values"
                self._end_tracking(cause)
                raise FlightAborted(cause)
            assert tel is not None
            vehicle_s = self._vehicle_now(tel, now, fresh)
            self._last_vehicle_s = vehicle_s
            if self._stream_started_vehicle is None:
                self._stream_started_vehicle = vehicle_s
            phase = self._phase
            t_ref = self._t_ref(vehicle_s) if phase is Phase.TRACK else 0.0
            measured = tel.state()
            out = self.controller.update(self.controller.start_time_s + t_ref, measured)
            cause = self._check_fence(tel)
            if cause is None and phase is Phase.TRACK:
                cause = self._check_tracking(tel, out, vehicle_s)
            if cause is not None:
                if phase is Phase.TRACK:
                    self._errors.append((t_ref, out.position_error_m))
                await self._abort_tracking(cause)
            # The echo check compares what the vehicle followed, as the newest echo before this send shows,
            # with the setpoints sent before this one: it runs once this one went out (off the receive-to-send
            # path), in this period. A transport whose send waits (MAVSDK) may meanwhile receive an echo of
            # this very setpoint, which is left to the next period's check.
            echo = getattr(tr, "latest_target", None)
            if isinstance(out.setpoint, PositionTargetNed):
                await tr.send_position_target(out.setpoint)
            else:
                await tr.send_velocity(out.setpoint)
            latency = (loop.time() - tel.received_s) * 1e3 if fresh else float("nan")
            echo_cause = self._check_echo(vehicle_s, echo) if phase is Phase.TRACK else None
            self.echo.sent(vehicle_s, out.setpoint)
            self.summary.setpoints_sent += 1
            if phase is Phase.TRACK:
                self._track_count += 1
                self._errors.append((t_ref, out.position_error_m))
                if fresh:
                    self._latencies.append(latency)
                self.summary.saturated += int(out.saturated)
                if self.progress is not None and now - self._last_progress > 0.2:
                    self._last_progress = now
                    self.progress(t_ref, self.duration_s, out.position_error_m)
            self._row(vehicle_s=vehicle_s, t_ref=t_ref, ref=out.reference, meas=measured,
                      setpoint=out.setpoint, saturated=out.saturated, error_m=out.position_error_m,
                      latency_ms=latency)
            if echo_cause is not None:
                await self._abort_tracking(echo_cause)
            if self._after_send is not None:  # after the latency was taken: off the receive-to-send path
                self._after_send(fresh)
            if self._texts_counted() > self._texts_seen:
                self._vehicle_texts(vehicle_s, t_ref if phase is Phase.TRACK else math.nan)
            if not fresh:
                await asyncio.sleep(period / 2)

    async def _abort_tracking(self, cause: str) -> NoReturn:
        """End tracking for ``cause``: brake at once, then raise :class:`FlightAborted` (the bring-down)."""
        self._end_tracking(cause)
        with contextlib.suppress(Exception):  # the recovery brakes again; the cause must stay
            await self.transport.send_velocity(VelocitySetpointNed.zero())
        raise FlightAborted(cause)

    def _texts_counted(self) -> int:
        """STATUSTEXTs the transport has received so far (0 for one that does not keep them)."""
        return int(getattr(self.transport, "counters", {}).get("statustext", 0))

    def _vehicle_texts(self, vehicle_s: float, t_ref: float) -> None:
        """Record and log what the vehicle said since the last look
        (:attr:`FlightSummary.vehicle_messages`)."""
        count = self._texts_counted()
        kept = list(getattr(self.transport, "statustexts", ()))
        new = kept[max(0, len(kept) - (count - self._texts_seen)):]
        self._texts_seen = count
        for text in new:
            self.summary.vehicle_messages.append((t_ref, vehicle_s, text))
            self._event(f"vehicle: {text}")

    async def _fresh_after_io(self) -> bool:
        """Whether a fresh sample arrives once the datagrams already received are read.

        After the process itself stalled (a loaded machine), a timer can fire before the datagrams that
        arrived meanwhile are handled; staleness is judged after reading them, within the same instant.
        """
        for _ in range(3):
            await asyncio.sleep(0)
        return self._stale(self.transport.latest, asyncio.get_running_loop().time()) is None

    async def _after_tracking(self, tel: Telemetry | None, fresh: bool, now: float) -> None:
        """One period after tracking: brake at zero velocity, then stop setpoints; log the state."""
        tr = self.transport
        if self._tracking_ended_s is None:
            self._tracking_ended_s = now
        if not self._setpoints_stopped:
            braking = now - self._tracking_ended_s < self.config.brake_s and tr.status.mode == "OFFBOARD"
            if braking:
                await tr.send_velocity(VelocitySetpointNed.zero())
                self._row(vehicle_s=math.nan if tel is None else tel.vehicle_time_s,
                          meas=None if tel is None else tel.state(), setpoint=VelocitySetpointNed.zero())
                return
            await self._stop_setpoints()
        self._state_row()

    async def _stop_setpoints(self, *, deadline: float | None = None) -> None:
        if self._setpoints_stopped:
            return
        self._setpoints_stopped = True
        bound = self.config.command_timeout_s
        if deadline is not None:
            bound = max(0.0, min(bound, deadline - asyncio.get_running_loop().time()))
        try:
            async with asyncio.timeout(bound):
                await self.transport.stop_setpoints()
        except (Exception, TimeoutError) as exc:  # the flight goes on to hold and land regardless
            log.warning("stopping the setpoints failed: %s", exc)
        self._event("setpoints stopped")

    async def _supervisor(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(0.02)
            if self._phase.after_tracking:
                continue
            silent, clock = self._heartbeat_silence(loop.time())
            if silent > self.config.heartbeat_timeout_s:
                cause = f"no heartbeat from the vehicle for {silent:.1f} s{clock}"
                self._end_tracking(cause)
                raise FlightAborted(cause)
            cause = self._pilot_before_tracking()
            if cause is not None:
                self._end_tracking(cause)
                raise FlightAborted(cause)

    def _heartbeat_silence(self, now: float) -> tuple[float, str]:
        """How long the vehicle has sent no heartbeat, s, and the clock it is counted on (``""`` for local).

        A lockstep vehicle's clock pauses while this machine stalls (and runs ahead of real time when it
        does not), so there, while samples still come, the silence is counted on the vehicle's clock; a
        vehicle silent altogether is the dead-link check's (``link_timeout_s``, local clock).
        """
        st, tel = self.transport.status, self.transport.latest
        if (self.config.lockstep and tel is not None and tel.received_s >= st.heartbeat_s
                and math.isfinite(st.heartbeat_vehicle_s)):
            return max(0.0, self._vehicle_clock(tel) - st.heartbeat_vehicle_s), " of its clock"
        return now - st.heartbeat_s, ""

    def _pilot_before_tracking(self) -> str | None:
        """A switch to a pilot's mode before tracking (arming, take-off, OFFBOARD entry), or ``None``.

        Only a switch counts: the vehicle must have been seen armed in a mode of ours first (a vehicle on
        the ground in POSCTL is armed in it, and the take-off leaves it); tracking has its own check.
        """
        st = self.transport.status
        if not self._commanded or self._phase is Phase.TRACK or st.restarts != self._restarts0:
            return None
        if st.mode not in PILOT_MODES:
            self._ours_seen = self._ours_seen or (st.armed and st.mode not in ("", "UNKNOWN"))
            return None
        if not self._ours_seen:
            return None
        return (f"a pilot took the vehicle before tracking (it switched to {st.mode} during "
                f"{self._phase.value})")

    async def _sequence(self) -> None:
        cfg, tr = self.config, self.transport
        traj = self.controller.trajectory
        alt = -float(traj.sample(0.0).position_m[2])  # the trajectory's height above its origin, m
        start = tr.latest
        assert start is not None
        self._fence_center = (start.position_ned_m[0], start.position_ned_m[1])
        self._ground_down = 0.0  # already flying: heights are taken from the local origin (home, for PX4)
        if tr.status.landed_state != "IN_AIR" or not tr.status.armed:
            self._ground_down = start.position_ned_m[2]  # heights count from where the vehicle takes off
            self._commanded = True

            def climbing() -> bool:
                st = tr.status
                return (st.mode == "AUTO.TAKEOFF" or st.landed_state in ("TAKEOFF", "IN_AIR")
                        or self._height_m(tr.latest) > cfg.takeoff_tolerance_m)

            for attempt in (1, 2):
                self._event("arming", phase=Phase.ARM)
                await self._confirmed("arm", tr.arm, lambda: tr.status.armed)
                self._event(f"taking off to {alt:g} m", phase=Phase.TAKEOFF)
                try:
                    await self._confirmed("takeoff", lambda: tr.takeoff(alt), climbing)
                    break
                except CommandError:
                    st = tr.status
                    # a vehicle that disarmed itself before the take-off got through (PX4's
                    # COM_DISARM_PRFLT, on a lossy link) is armed again, once
                    if attempt == 2 or st.armed or st.landed_state != "ON_GROUND" or not self._live():
                        raise
                    self._event("the vehicle disarmed itself before the take-off got through: arming again")

            def took_off() -> bool:
                return (tr.status.mode == "AUTO.LOITER"
                        and abs(self._height_m(tr.latest) - alt) < cfg.takeoff_tolerance_m)

            await self._wait_for(took_off, timeout_s=cfg.takeoff_timeout_s, what=f"takeoff to {alt:g} m")
            self._event(f"takeoff to {self._height_m(tr.latest):.2f} m confirmed")
        here = tr.latest
        assert here is not None
        self.controller.origin_ned_m = np.array([here.position_ned_m[0], here.position_ned_m[1],
                                                 self._ground_down])
        # setpoints have been streaming since the link opened; make sure PX4's "> 2 Hz for ~1 s" holds
        self._phase = Phase.OFFBOARD
        if self._stream_started_vehicle is None or \
                self._last_vehicle_s - self._stream_started_vehicle < cfg.offboard_warmup_s:
            await self._wait_vehicle_time(cfg.offboard_warmup_s, what="setpoint stream warm-up")
        self._commanded = True
        self._event("requesting OFFBOARD")
        await self._confirmed("OFFBOARD", tr.start_offboard, lambda: tr.status.mode == "OFFBOARD")
        self._t0_vehicle = self._last_vehicle_s
        self._event("tracking", phase=Phase.TRACK)
        await self._wait_for(lambda: self._t_ref(self._last_vehicle_s) >= self.duration_s + cfg.hold_after_s,
                             timeout_s=(self.duration_s + cfg.hold_after_s) * 20 + 30, what="the trajectory")
        self.summary.tracking_s = self._t_ref(self._last_vehicle_s)
        self.summary.trajectory_flown = True
        self._end_tracking("trajectory flown")
        await self._bring_down(cause=None)

    # -- the flight -------------------------------------------------------------------------------------
    async def _first_valid_sample(self) -> None:
        """Wait for a finite sample (position and attitude) before anything is commanded."""
        try:
            async with asyncio.timeout(self.config.connect_timeout_s):
                while not (await self.transport.next_telemetry(timeout_s=self.config.connect_timeout_s)
                           ).is_finite():
                    pass
        except TimeoutError:
            raise FlightAborted("no valid position and attitude telemetry from the vehicle") from None

    async def run(self) -> FlightSummary:
        """Fly the trajectory and land.

        Returns
        -------
        FlightSummary
            With ``completed`` True: the whole trajectory was flown and the vehicle confirmed that it landed
            and disarmed.

        Raises
        ------
        FlightAborted
            A tracking check failed (its cause first in the message, then what the vehicle confirmed), stale
            or invalid telemetry, a lost heartbeat, a wait that timed out, or a vehicle that did not confirm
            it landed and disarmed.
        CommandError
            A command was refused, or not confirmed by the vehicle's state within the command budget.
        PilotHandover
            A pilot took the vehicle (a switch to a mode of :data:`PILOT_MODES`): handed over at once, the
            message gives the vehicle's state as it reports it.
        LinkError
            No link to the vehicle; or the link went silent and never came back within
            ``recovery_timeout_s`` (the message gives the last known state).
        ValueError
            The flight log cannot be written.

        Whatever is raised (also ``CancelledError`` on Ctrl-C) is raised after hold, land and disarm were
        tried until confirmed or ``recovery_timeout_s``, and after the log was flushed.
        """
        cfg, tr = self.config, self.transport
        if self.log_path is not None:
            try:
                self._file = self.log_path.open("w", newline="")
            except OSError as exc:
                reason = exc.strerror or exc
                raise ValueError(f"cannot write the flight log {self.log_path}: {reason}") from None
            self._writer = csv.writer(self._file)
            self._writer.writerow((*LOG_COLUMNS, *getattr(self.controller, "log_columns", ())))
        self._start_s = asyncio.get_running_loop().time()
        try:
            self._event("connecting", phase=Phase.CONNECT)
            await tr.open(timeout_s=cfg.connect_timeout_s)
            self._event("heartbeat received")
            await self._set_rate()
            await self._set_target_rate()
            await self._first_valid_sample()
            self._stats0 = dict(tr.link_stats)
            self._restarts0 = tr.status.restarts
            self._texts_seen = self._texts_counted()
            try:
                async with asyncio.TaskGroup() as tg:
                    streamer = tg.create_task(self._streamer(), name="streamer")
                    supervisor = tg.create_task(self._supervisor(), name="supervisor")
                    await self._sequence()
                    streamer.cancel()
                    supervisor.cancel()
            except* Exception as group:
                raise _first_leaf(group) from None
            self.summary.completed = self.summary.trajectory_flown and self.summary.landed_confirmed
        except BaseException as exc:
            self.summary.completed = False
            interrupted = isinstance(exc, asyncio.CancelledError | KeyboardInterrupt)
            cause = "interrupted" if interrupted else str(exc)
            if not self.summary.reason:
                self.summary.reason = cause
            final: BaseException | None = None
            if self._commanded and not self._bring_down_failed:
                recovery = asyncio.ensure_future(self._recover(cause))
                try:  # a second cancel must not cut the recovery short
                    await asyncio.shield(recovery)
                except BaseException:
                    with contextlib.suppress(BaseException):
                        await asyncio.wait_for(asyncio.shield(recovery), cfg.recovery_timeout_s + 10)
                if recovery.done() and not recovery.cancelled():
                    final = recovery.exception()
            # the outcome: the link never came back (exit 4), or a pilot holds the vehicle (exit 5)
            if isinstance(final, LinkError | PilotHandover):
                raise final from exc
            if isinstance(exc, PilotHandover):
                raise
            if isinstance(exc, FlightAborted):
                raise FlightAborted(self.summary.reason) from None
            raise
        finally:
            self._finish()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(tr.close(), 10.0)
        return self.summary

    async def _recover(self, cause: str) -> None:
        """After a failure: brake, stop setpoints, bring the vehicle down; the reason gets the outcome.

        ``recovery_timeout_s`` counts from here: the brake and the stop are bounded within it.
        """
        tr, loop = self.transport, asyncio.get_running_loop()
        deadline = loop.time() + self.config.recovery_timeout_s
        self._end_tracking(cause)
        if not self._setpoints_stopped:
            with contextlib.suppress(Exception):
                if tr.status.mode == "OFFBOARD":
                    async with asyncio.timeout(min(1.0, max(0.0, deadline - loop.time()))):
                        await tr.send_velocity(VelocitySetpointNed.zero())
            await self._stop_setpoints(deadline=deadline)
        try:
            await self._bring_down(cause=cause, deadline=deadline)
        except (FlightAborted, LinkError) as exc:
            self.summary.reason = str(exc)
            raise

    # -- what the vehicle did on its own: a fall, a restart, a failsafe ---------------------------------
    def _observe(self, tel: Telemetry | None) -> None:
        """Watch one sample for a disarm in the air and the fall that follows (its height, impact speed).

        A disarm seen while the vehicle is off the ground (its landed state not ON_GROUND and its height
        above ``takeoff_tolerance_m``) starts a fall; until the vehicle reports ON_GROUND the largest
        downward speed of the samples is the impact speed.
        """
        st = self.transport.status
        if tel is None or self._ground_down is None or st.restarts > self._restarts0:
            return
        if st.armed:
            self._was_armed, self._was_on_ground = True, st.landed_state == "ON_GROUND"
            return
        height = self._height_m(tel)
        if self._was_armed and self._fall_from_m is None and not self._was_on_ground \
                and height > self.config.takeoff_tolerance_m:
            self._fall_from_m = height
            self._event(f"disarmed in the air at {height:.1f} m: the vehicle falls")
        self._was_armed = False
        if self._fall_from_m is not None and st.landed_state != "ON_GROUND":
            self._impact_m_s = max(self._impact_m_s, tel.velocity_ned_m_s[2])

    def _fall_text(self) -> str | None:
        """``"disarmed in the air at H m; fell to the ground (impact about V m/s)"``, or ``None``."""
        if self._fall_from_m is None:
            return None
        impact = f" (impact about {self._impact_m_s:.0f} m/s)" if self._impact_m_s > 0 else ""
        return f"disarmed in the air at {self._fall_from_m:.1f} m; fell to the ground{impact}"

    def _restart_text(self) -> str | None:
        """What a restart of the vehicle during this flight left us knowing, or ``None`` (no restart)."""
        st = self.transport.status
        r = st.restart
        if st.restarts <= self._restarts0 or r is None:
            return None
        tel = r.last_sample
        height = self._height_m(tel)
        if r.landed_state == "ON_GROUND" and not height > self.config.takeoff_tolerance_m:
            return (f"the vehicle restarted on the ground (it was {r.mode}, "
                    f"{'armed' if r.armed else 'disarmed'}): not confirmed landed and disarmed")
        where = f" at {height:.1f} m" if math.isfinite(height) else ""
        speed = math.nan if tel is None else math.hypot(*tel.velocity_ned_m_s)
        moving = f" (moving at {speed:.2f} m/s)" if math.isfinite(speed) else ""
        return f"the vehicle restarted while in the air{where}{moving}: its state is unknown"

    def _state_current(self) -> bool:
        """The state seen is of the vehicle we fly: no restart, and a position sample since the heartbeat.

        A restarted vehicle's first heartbeat comes before its samples show the restart (they are dropped as
        older than the latest until then); until then its state confirms nothing, and after it, nothing
        either. A vehicle whose position samples stopped altogether (none arrives, not even a dropped one)
        is taken at its heartbeat once that has lasted ``_HEARTBEAT_SETTLE_S``.
        """
        tel, st = self.transport.latest, self.transport.status
        if tel is None or st.restarts != self._restarts0:
            return False
        if tel.received_s >= st.heartbeat_s:
            self._sampleless = None
            return True
        stats = self.transport.link_stats
        dropped = stats["reordered"] + stats["duplicates"]
        now = asyncio.get_running_loop().time()
        if self._sampleless is None or self._sampleless[1] != dropped:
            self._sampleless = (now, dropped)  # since when no sample came, dropped ones counted then
        return now - self._sampleless[0] >= _HEARTBEAT_SETTLE_S

    async def _next_sample(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for a new sample and watch it (when the streamer is not running)."""
        try:
            tel = await self.transport.next_telemetry(timeout_s=max(timeout_s, 1e-3))
        except TimeoutError:
            return
        self._observe(tel)

    def _give_up(self, exc: FlightAborted | LinkError) -> FlightAborted | LinkError:
        """The bring-down ends without a confirmation: no second recovery is started."""
        self._bring_down_failed = True
        return exc

    async def _bring_down(self, *, cause: str | None, deadline: float | None = None) -> None:
        """Hold, then land, then disarm, each confirmed by the vehicle, tried until ``deadline``.

        ``deadline`` (local monotonic time) defaults to ``recovery_timeout_s`` from now; every wait within is
        bounded by it. Acts on the vehicle's actual state at every turn: a vehicle already landing is left to
        land, one on the ground is disarmed, one flown by a pilot (a mode of :data:`PILOT_MODES`, in the
        vehicle's current state) is handed over at once (:class:`PilotHandover`: setpoints stopped, no
        command). While
        the link is silent the next command is still sent, with backoff. What the vehicle did on its own is
        said so: a disarm in the air is a fall (never a landing), a change of mode while the link was down
        or that no command of ours explains is its failsafe's, and a restarted vehicle confirms nothing.

        Raises
        ------
        LinkError
            The link went silent and never came back (the message gives the last known state).
        PilotHandover
            A pilot holds the vehicle (the message gives its state as it reports it).
        FlightAborted
            The vehicle did not confirm landed and disarmed in time (the message gives its state), or it
            restarted (the message gives where the vehicle we flew was last seen).
        """
        cfg, loop = self.config, asyncio.get_running_loop()
        down = _BringDown("trajectory flown" if cause is None else cause,
                          loop.time() + cfg.recovery_timeout_s if deadline is None else deadline)
        while True:
            now = loop.time()
            if not self._streaming and now - self._last_state_row >= 1.0 / cfg.rate_hz:
                self._last_state_row = now  # the streamer is gone (a failure ended it): log the state here
                self._state_row()
            if self._live():
                if await self._bring_down_step(down, now):
                    return
            else:
                await self._command_into_silence(down, now)
            if loop.time() >= down.deadline:
                raise self._give_up(self._not_brought_down(down.prefix))

    async def _bring_down_step(self, down: _BringDown, now: float) -> bool:
        """One turn of the bring-down while the vehicle is heard: True once it is down and disarmed.

        Raises as :meth:`_bring_down` does (a restart, a pilot who holds the vehicle).
        """
        if down.silent_logged:
            self._telemetry_back(down)
        self._check_restart(down.prefix)
        if self._down_and_disarmed(down.prefix):
            return True
        await self._next_command(down, now)
        loop = asyncio.get_running_loop()
        turn = BRING_DOWN_TURN_LOCKSTEP_S if self.config.lockstep else BRING_DOWN_TURN_S
        if self._streaming:
            await asyncio.sleep(max(0.0, min(turn, down.deadline - loop.time())))
        else:
            await self._next_sample(min(turn, down.deadline - loop.time()))
        return False

    def _telemetry_back(self, down: _BringDown) -> None:
        """The link speaks again: say what the vehicle did meanwhile, and retry at once from now on."""
        note = self._changed_while_silent()
        self._silent_state = None
        self._event(f"telemetry back: vehicle reports {_state_text(self.transport)}"
                    + (f" ({note})" if note else ""))
        down.silent_logged, down.pause_s = False, 0.25

    def _check_restart(self, prefix: str) -> None:
        """A vehicle that restarted and is disarmed confirms nothing: the bring-down ends (FlightAborted)."""
        restart = self._restart_text()
        if restart is None or self.transport.status.armed:
            return
        text = restart if restart == prefix else f"{prefix}; {restart}"
        text += f"; after the restart it reports {_state_text(self.transport)}"
        self._event(text, phase=Phase.DISARM)
        raise self._give_up(FlightAborted(text))

    def _down_and_disarmed(self, prefix: str) -> bool:
        """Whether the vehicle we flew is on the ground and disarmed (the outcome then said: landed, or a
        fall)."""
        st = self.transport.status
        if st.armed or st.landed_state != "ON_GROUND" or not self._state_current():
            return False
        fall = self._fall_text()
        if fall is not None:
            self._event(f"vehicle on the ground and disarmed after a fall: {fall}", phase=Phase.DISARM)
            self.summary.reason = f"{prefix}; {fall}"
            return True
        self.summary.landed_confirmed = True
        self._event("vehicle confirmed landed and disarmed", phase=Phase.DISARM)
        own = f"; {self._failsafe_note}" if self._failsafe_note else ""
        self.summary.reason = f"{prefix}{own}; vehicle confirmed landed and disarmed"
        return True

    async def _next_command(self, down: _BringDown, now: float) -> None:
        """What the vehicle's state calls for: leave a pilot alone, disarm on the ground, wait while it lands
        (or falls), else Hold (at most twice), then Land after ``hold_before_land_s``."""
        tr = self.transport
        st = tr.status
        if st.mode in PILOT_MODES:
            await self._leave_to_pilot(down)
        elif st.armed and st.landed_state == "ON_GROUND":
            self._phase = Phase.DISARM
            await self._attempt("disarm", tr.disarm, lambda: not tr.status.armed, deadline=down.deadline)
        elif st.mode == "AUTO.LAND" or not st.armed:
            self._phase = Phase.LAND if st.armed else Phase.DISARM  # wait for the ground
        elif st.mode != "AUTO.LOITER" and down.may_hold():
            self._phase = Phase.HOLD
            down.hold_tries += 1
            if await self._attempt("hold", tr.hold, lambda: tr.status.mode == "AUTO.LOITER",
                                   deadline=down.deadline):
                down.hold_since = asyncio.get_running_loop().time()
        else:  # in Hold (or Hold could not be confirmed twice): land
            await self._land_after_hold(down, now)

    async def _leave_to_pilot(self, down: _BringDown) -> None:
        """A pilot's mode: handed over once the state is current (PilotHandover); no command meanwhile."""
        if self._state_current():
            await self._hand_over(down.prefix, down.deadline)
        if not down.pilot_logged:
            self._event(f"a pilot flies the vehicle ({self.transport.status.mode}): no command sent")
            down.pilot_logged = True

    async def _land_after_hold(self, down: _BringDown, now: float) -> None:
        """Land once the vehicle held for ``hold_before_land_s``, or at once when Hold was not confirmed."""
        tr = self.transport
        mode = tr.status.mode
        if down.hold_since is None:
            down.hold_since = now
            self._event("vehicle in Hold" if mode == "AUTO.LOITER"
                        else f"Hold not confirmed (vehicle reports {mode}): landing")
        held = now - down.hold_since
        latest = tr.latest
        if self.config.lockstep and latest is not None and latest.received_s >= down.hold_since:
            # its clock may run ahead of ours: as long on it, from the first sample of the Hold on
            if math.isnan(down.hold_since_vehicle_s):
                down.hold_since_vehicle_s = latest.vehicle_time_s
            held = max(held, latest.vehicle_time_s - down.hold_since_vehicle_s)
        if held >= self.config.hold_before_land_s or mode != "AUTO.LOITER":
            self._phase = Phase.LAND
            await self._attempt("land", tr.land, lambda: tr.status.mode == "AUTO.LAND"
                                or tr.status.landed_state in ("LANDING", "ON_GROUND"), deadline=down.deadline)

    async def _command_into_silence(self, down: _BringDown, now: float) -> None:
        """The link is silent: keep sending what the last known state calls for, with a growing pause."""
        tr, loop = self.transport, asyncio.get_running_loop()
        st = tr.status
        if not down.silent_logged:
            silent = now - st.last_message_s
            self._event(f"no message from the vehicle for {silent:.1f} s; still trying hold, then land")
            down.silent_logged = True
            self._silent_state = (st.mode, st.armed, st.landed_state)
        if st.armed and st.mode not in ("AUTO.LAND", *PILOT_MODES):
            # as when live: Hold at most twice (it cannot be confirmed while silent), then Land, so that a
            # vehicle that still hears us comes down instead of hovering
            if st.mode != "AUTO.LOITER" and down.may_hold():
                down.hold_tries += 1
                await self._attempt("hold", tr.hold, lambda: tr.status.mode == "AUTO.LOITER",
                                    deadline=down.deadline)
            else:
                await self._attempt("land", tr.land, lambda: tr.status.mode == "AUTO.LAND",
                                    deadline=down.deadline)
        await asyncio.sleep(max(0.0, min(down.pause_s, down.deadline - loop.time())))
        down.pause_s = min(down.pause_s * 2, 4.0)

    def _not_brought_down(self, prefix: str) -> FlightAborted | LinkError:
        """The bring-down's deadline passed: the link never came back, or the vehicle did not confirm."""
        cfg, tr = self.config, self.transport
        st = tr.status
        height = self._height_m(tr.latest)
        if not self._live():  # silent now (also when the recovery's first try outlasted the link)
            silent = asyncio.get_running_loop().time() - st.last_message_s
            return LinkError(
                f"{prefix}; no message from the vehicle for {silent:.0f} s, the link never came back "
                f"within --recovery-timeout {cfg.recovery_timeout_s:g} s; last known state: "
                f"{_state_text(tr, height)}; hold and land sent, not confirmed")
        restart = self._restart_text()
        fall = self._fall_text()
        known = f"; {restart}" if restart else f"; {fall}" if fall else ""
        return FlightAborted(
            f"{prefix}{known}; vehicle not confirmed landed and disarmed within --recovery-timeout "
            f"{cfg.recovery_timeout_s:g} s: it reports {_state_text(tr, height)}")

    async def _hand_over(self, prefix: str, deadline: float) -> None:
        """A pilot holds the vehicle (a mode of :data:`PILOT_MODES`, reported by its current state): stop the
        setpoints, command nothing, and end the flight with :class:`PilotHandover`, saying what the vehicle
        reports (mode, landed state, armed or not, height)."""
        await self._stop_setpoints(deadline=deadline)
        tr = self.transport
        held = (f"a pilot holds the vehicle (it reports {_state_text(tr, self._height_m(tr.latest))}); "
                "setpoints stopped, no command sent")
        text = f"{prefix}; {held}"
        self.summary.handed_over = True
        self.summary.reason = text
        self._event(f"handed over to the pilot: {held}")
        raise self._give_up(PilotHandover(text))

    def _changed_while_silent(self) -> str:
        """What the vehicle did on its own while the link was silent, as seen when it returns.

        A change already there when the vehicle is heard again is its own: a command of ours that reached it
        would have been answered, and the answer would have ended the silence. A landing is remembered for
        the outcome. Returns ``""`` when nothing changed.
        """
        st, before = self.transport.status, self._silent_state
        if before is None or before == (st.mode, st.armed, st.landed_state):
            return ""
        mode, armed, landed = before
        if st.mode == "AUTO.LAND" and mode != "AUTO.LAND":
            note = "it switched to AUTO.LAND while the link was down: its own failsafe, not our command"
            self._failsafe_note = "landing by the vehicle's own failsafe (AUTO.LAND while the link was down)"
        elif armed and landed != "ON_GROUND" and st.landed_state == "ON_GROUND":
            note = "it came down while the link was down: its own failsafe, not our command"
            self._failsafe_note = "the vehicle came down by its own failsafe while the link was down"
        elif st.mode != mode:
            note = f"it switched from {mode} to {st.mode} while the link was down"
        else:
            note = ""
        return note

    async def _attempt(self, name: str, send: Callable[[], Awaitable[None]],
                       done: Callable[[], bool], *, deadline: float | None = None) -> bool:
        """One bounded try of a command; True when the vehicle's state then shows it.

        Bounded by ``command_timeout_s`` plus ``confirm_wait_s``, and by ``deadline`` (local monotonic
        time). The log says "confirmed by the vehicle" only when the vehicle acknowledged the command and
        its state shows it; a state that shows it without an acknowledgement is said to be the vehicle's own
        doing.
        """
        cfg, loop = self.config, asyncio.get_running_loop()
        end = math.inf if deadline is None else deadline
        self._commanded = True
        heard = self._live()
        acked, why, repeat = False, "", name in self._unanswered
        try:
            async with asyncio.timeout(max(0.0, min(cfg.command_timeout_s, end - loop.time()))):
                await send()
            acked = True
        except CommandError as exc:
            why = "no answer" if exc.result == "TIMEOUT" else f"refused: {exc.result}"
            repeat = repeat or exc.sends > 1
            log.info("%s: %s", name, exc)
        except LinkError as exc:  # not sent (the link is closed or not open): nothing of ours to answer
            why = "not sent"
            log.info("%s: %s", name, exc)
        except TimeoutError:
            why = "no answer"
            log.info("%s: timed out", name)
        if why == "no answer":
            self._unanswered.add(name)
        else:
            self._unanswered.discard(name)
        ok = await self._until(lambda: done() and self._state_current(),
                               max(0.0, min(cfg.confirm_wait_s, end - loop.time())))
        state = _state_text(self.transport)
        own = self._changed_while_silent() if ok and not heard and self._silent_state is not None else ""
        if own:  # sent into the silence; the state the vehicle came back with is its own doing
            self._event(f"the vehicle reports {state} as the link returns: {own}")
        elif ok and acked:
            self._event(f"{name} confirmed by the vehicle")
        elif ok:
            if not heard:
                whose = "it changed while the link was down: its own failsafe"
            elif why == "no answer":
                whose = (f"its answer to our {name} may have been lost, or its own failsafe or another "
                         "client's command did it")
            elif repeat:  # the refusal answered a repeat of a command whose first answer never came
                whose = (f"it may have done our {name} sent before, whose answer was lost, and refused the "
                         "repeat; or its own failsafe or another client's command did it")
            else:
                whose = "its own failsafe or another client's command"
            self._event(f"the vehicle reports {state}, but our {name} was not acknowledged ({why}): {whose}")
        else:
            self._event(f"{name} not confirmed (vehicle reports {state})")
        return ok

    def _finish(self) -> None:
        s = self.summary
        if self._errors:
            t, e = np.asarray(self._errors).T
            s.rms_position_error_m = float(np.sqrt(np.mean(e * e)))
            split = split_entry(t, e)
            s.max_position_error_m, s.entry_position_error_m = split.after_max_m, split.entry_max_m
            s.entry_transient_s = split.entry_s
        if s.tracking_s == 0.0 and self._t0_vehicle is not None:
            s.tracking_s = max(0.0, self._t_ref(self._last_vehicle_s))
        if s.tracking_s > 0:
            s.setpoint_rate_hz = self._track_count / s.tracking_s
        if self._latencies:
            lat = np.asarray(self._latencies)
            s.latency_ms = {f"p{q}": float(np.percentile(lat, q)) for q in (50, 90, 99)}
            s.latency_ms["max"] = float(lat.max())
        with contextlib.suppress(Exception):
            stats = self.transport.link_stats
            s.telemetry_duplicates = int(stats["duplicates"] - self._stats0["duplicates"])
            s.telemetry_reordered = int(stats["reordered"] - self._stats0["reordered"])
        st = self.transport.status
        s.final_mode, s.final_landed_state, s.armed_at_end = st.mode, st.landed_state, st.armed
        s.vehicle_restarted = st.restarts > self._restarts0
        if self._fall_from_m is not None:
            s.fall_height_m = self._fall_from_m
            s.impact_speed_m_s = self._impact_m_s if self._impact_m_s > 0 else math.nan
        s.setpoint_echo = self.echo.describe() if self._t0_vehicle is not None \
            else "not run: the trajectory was not started"
        if self._file is not None:
            self._event(f"end: {s.reason or 'completed'}")
            self._file.flush()
            self._file.close()
            self._file = None
            self._writer = None
