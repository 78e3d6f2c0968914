"""The simulated vehicle: PX4-like state machine around the uncertain model, no I/O.

Physics: each step the mode's setpoint goes to the plant (:mod:`sitl_mock._plant`) as a
:class:`~sitl_mock.PlantSetpoint` (PX4's ``trajectory_setpoint``: per axis a position target or
none, a velocity, an acceleration feed-forward, a yaw or a yaw rate), and the plant does its loops, its
physics and the ground contact. The default plant is the uncertain model itself
(:class:`~sitl_mock.LinearPlant`); the state is the absolute state in the vehicle layout
``rrlqr.vehicles.STATE_LABELS``. Where the setpoint comes from depends on the mode:

* OFFBOARD: the last SET_POSITION_TARGET_LOCAL_NED (zero-order hold): velocity (and yaw rate) as given,
  axes given by position (with a velocity and acceleration feed-forward), an absolute yaw.
* AUTO.LOITER (Hold), and MANUAL/ALTCTL/POSCTL (no sticks here: centred sticks, i.e. hold): hold the position
  and yaw captured when the mode was entered.
* AUTO.TAKEOFF: hold the horizontal position, climb at most MPC_TKO_SPEED to MIS_TAKEOFF_ALT (or the
  commanded altitude), then switch to AUTO.LOITER there.
* AUTO.LAND: hold the horizontal position, descend at MPC_LAND_SPEED until ground contact.
* Disarmed: no thrust (the plant gets no setpoint); on the ground all velocities are zero, in the air it
  falls. No failsafe (offboard loss, data-link loss) acts on a disarmed vehicle: it keeps its mode.

The position loop that tracks position targets is the plant's (the linear plant's P loop, or PX4's
MPC_XY_P / MPC_Z_P for the multirotor).

Landing detection: armed and on the ground (as the plant says, :meth:`~sitl_mock.Plant.on_ground`: for the
built-in plants down within 2 cm of the ground, not climbing) for COM_DISARM_LAND seconds after a flight,
or COM_DISARM_PRFLT seconds after arming without a takeoff, disarms the vehicle (as PX4 does); after an
auto-disarm in AUTO.LAND or AUTO.TAKEOFF the mode becomes AUTO.LOITER, so that it can be armed again.

Scheduled changes of the vehicle (``--change``, :mod:`sitl_mock._changes`) are the plant's: after each step
every change the plant lists as applied (its ``applied_changes``) is announced in a STATUSTEXT (NOTICE),
``vehicle change at 20.00 s: mass_scale 0.70``, one per key.
"""

from __future__ import annotations

import functools
import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from mavwire import (
    IGNORE_ACCELERATION,
    IGNORE_POSITION,
    IGNORE_VELOCITY,
    IGNORE_YAW,
    IGNORE_YAW_RATE,
    TYPEMASK_BITS,
    TYPEMASK_FORCE,
    FlightMode,
    LandedState,
)
from rrlqr.vehicles import VehicleModel, get_vehicle, vehicle_from_file

from ._alpha import AlphaSource
from ._changes import change_lines
from ._limits import Limits
from ._linear import LinearPlant
from ._plant import Plant, PlantSetpoint, wrap_angle

__all__ = ["HistoryEntry", "OffboardSetpoint", "SetpointVerdict", "SimVehicle", "Truth",
           "parse_position_target", "resolve_vehicle"]

# MAV_RESULT and MAV_SEVERITY values (common.xml).
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
SEV_CRITICAL, SEV_ERROR, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 3, 4, 5, 6
# MAV_FRAME values accepted by PX4 for SET_POSITION_TARGET_LOCAL_NED.
FRAME_LOCAL_NED, FRAME_BODY_NED = 1, 8

_TAKEOFF_ACCEPT_M = 0.1
_STREAM_GAP_S = 0.5  # setpoints must arrive faster than 2 Hz
_STREAM_WARMUP_S = 1.0  # ... for about a second before OFFBOARD is allowed


def resolve_vehicle(model: str | VehicleModel) -> VehicleModel:
    """A :class:`~rrlqr.vehicles.VehicleModel` from a built-in name, a model file path, or itself.

    A model file is read by :func:`rrlqr.vehicles.vehicle_from_file`: the built-in 8-state layout, or the
    states and inputs it names (axes it leaves out fly as the built-in ``px4`` nominal loop, see
    :meth:`~rrlqr.vehicles.VehicleModel.completed`); its input is the velocity setpoint in m/s.

    Raises
    ------
    ValueError
        Unknown name, unreadable file, or a model whose layout does not fit it.
    """
    if isinstance(model, VehicleModel):
        return model
    if not isinstance(model, str | Path):
        raise ValueError(f"model must be a name, a model file or a VehicleModel, got {type(model).__name__}")
    name = str(model)
    if Path(name).suffix.lower() in (".json", ".toml") or Path(name).is_file():
        return vehicle_from_file(name)
    return get_vehicle(name)


@dataclass(frozen=True, eq=False)
class Truth:
    """A snapshot of the simulated vehicle (copies; safe to keep).

    Attributes
    ----------
    time_s : float
        Simulated time of ``state``, s (``step * dt``).
    step : int
        Number of physics steps taken.
    state : (8,) ndarray
        True absolute state, layout ``rrlqr.vehicles.STATE_LABELS`` (m/s, rad/s, m, rad).
    armed : bool
    mode : FlightMode
        PX4 mode name, e.g. ``"OFFBOARD"`` (a ``str``).
    landed_state : LandedState
        ``"ON_GROUND"``, ``"IN_AIR"``, ``"TAKEOFF"`` or ``"LANDING"`` (a ``str``).
    alpha : (V,) ndarray
        Simplex point used by the last step (empty for the multirotor plant).
    setpoint : (4,) ndarray
        Velocity setpoint flown by the last step (vn, ve, vd m/s, yaw rate rad/s): the model's for the
        linear plant, the PX4-style velocity loop's for the multirotor.
    u : (4,) ndarray
        The plant's input in the last step: the model input (linear), the rotor speed commands as
        fractions of the largest rotor speed (multirotor).
    """

    time_s: float
    step: int
    state: np.ndarray
    armed: bool
    mode: FlightMode
    landed_state: LandedState
    alpha: np.ndarray
    setpoint: np.ndarray
    u: np.ndarray


class HistoryEntry(NamedTuple):
    """One physics step: the state reached at ``time_s`` and what produced it."""

    time_s: float
    state: np.ndarray
    u: np.ndarray
    alpha: np.ndarray
    setpoint: np.ndarray


@dataclass(frozen=True, eq=False)
class OffboardSetpoint:
    """A validated SET_POSITION_TARGET_LOCAL_NED, in the local NED frame.

    Attributes
    ----------
    use_velocity, use_position : (3,) bool ndarray
        Which axes (north, east, down) carry a velocity / a position.
    velocity_ned_m_s : (3,) ndarray
    position_ned_m : (3,) ndarray
    yaw_rad : float or None
        Absolute yaw to track (when no yaw rate is given).
    yaw_rate_rad_s : float or None
    acceleration_ned_m_s2 : (3,) ndarray or None
        Acceleration feed-forward, m/s^2 (zeros on axes without one); None: none given.
    """

    use_velocity: np.ndarray
    velocity_ned_m_s: np.ndarray
    use_position: np.ndarray
    position_ned_m: np.ndarray
    yaw_rad: float | None
    yaw_rate_rad_s: float | None
    acceleration_ned_m_s2: np.ndarray | None = None

    def as_position_target(self) -> tuple[int, tuple[float, ...], tuple[float, ...], tuple[float, ...],
                                          float, float]:
        """The setpoint as POSITION_TARGET_LOCAL_NED reports it (PX4's form).

        Returns
        -------
        type_mask, position, velocity, acceleration, yaw, yaw_rate
            POSITION_TARGET_TYPEMASK with the "ignore" bit of every field not given, and the fields
            (m, m/s, m/s^2, rad, rad/s; NaN where not given, as PX4 sends them).
        """
        nan = math.nan
        mask = 0
        pos, vel = [], []
        for i in range(3):
            pos.append(float(self.position_ned_m[i]) if self.use_position[i] else nan)
            vel.append(float(self.velocity_ned_m_s[i]) if self.use_velocity[i] else nan)
            mask |= 0 if self.use_position[i] else IGNORE_POSITION[i]
            mask |= 0 if self.use_velocity[i] else IGNORE_VELOCITY[i]
        acc = self.acceleration_ned_m_s2
        if acc is None:
            mask |= sum(IGNORE_ACCELERATION)
        yaw = nan if self.yaw_rad is None else float(self.yaw_rad)
        rate = nan if self.yaw_rate_rad_s is None else float(self.yaw_rate_rad_s)
        mask |= IGNORE_YAW if self.yaw_rad is None else 0
        mask |= IGNORE_YAW_RATE if self.yaw_rate_rad_s is None else 0
        accel = (nan,) * 3 if acc is None else tuple(map(float, acc))
        return mask, tuple(pos), tuple(vel), accel, yaw, rate


class SetpointVerdict(NamedTuple):
    """Result of :func:`parse_position_target`: the setpoint (``None`` if rejected), whether it was clamped,
    and why it was rejected or clamped."""

    setpoint: OffboardSetpoint | None
    clamped: bool
    reason: str


_wrap = wrap_angle


class _MaskFields(NamedTuple):
    """The fields a valid type_mask uses: (3,) read-only bool arrays and two flags; ``used`` is the same
    for position (3), velocity (3), yaw and yaw rate, in that order, and ``used_acceleration`` for the
    acceleration (3), as plain bools."""

    use_position: np.ndarray
    use_velocity: np.ndarray
    use_acceleration: np.ndarray
    use_yaw: bool
    use_yaw_rate: bool
    used: tuple[bool, ...]
    used_acceleration: tuple[bool, bool, bool]


@functools.lru_cache(maxsize=64)
def _mask_fields(mask: int) -> _MaskFields | str:
    """The fields a type_mask of known bits and no force uses, or why it is refused (one line). A sender
    streams one mask: each is worked out once."""
    use_pos, use_vel, use_acc = (np.array([not mask & b for b in bits])
                                 for bits in (IGNORE_POSITION, IGNORE_VELOCITY, IGNORE_ACCELERATION))
    use_yaw_rate = not mask & IGNORE_YAW_RATE
    use_yaw = bool(not mask & IGNORE_YAW and not use_yaw_rate)
    if np.any(use_acc & ~use_pos & ~use_vel):
        return "acceleration-only setpoints unsupported"
    if not (use_pos.any() or use_vel.any() or use_yaw or use_yaw_rate):
        return "type_mask ignores every field"
    for a in (use_pos, use_vel, use_acc):
        a.flags.writeable = False
    used = (*map(bool, use_pos), *map(bool, use_vel), use_yaw, bool(use_yaw_rate))
    return _MaskFields(use_pos, use_vel, use_acc, use_yaw, bool(use_yaw_rate), used,
                       tuple(map(bool, use_acc)))  # type: ignore[arg-type]


def parse_position_target(frame: int, type_mask: int, position: tuple[float, float, float],
                          velocity: tuple[float, float, float], acceleration: tuple[float, float, float],
                          yaw: float, yaw_rate: float, *, current_yaw_rad: float,
                          limits: Limits) -> SetpointVerdict:
    """Validate and clamp a SET_POSITION_TARGET_LOCAL_NED the way the mock applies it.

    Parameters
    ----------
    frame : int
        MAV_FRAME: LOCAL_NED (1) or BODY_NED (8); others are rejected. BODY_NED velocities are rotated by
        ``current_yaw_rad``; positions and absolute yaw in BODY_NED are rejected.
    type_mask : int
        POSITION_TARGET_TYPEMASK: a set bit means "ignore". Force (512) and unknown bits (>= 4096) are
        rejected; an acceleration is taken only as the feed-forward of an axis that also has a velocity or a
        position (PX4 flies it; the linear plant, whose input is a velocity, ignores it) and rejected
        otherwise; a non-finite acceleration counts as none.
    position, velocity, acceleration : 3 floats
        m, m/s, m/s^2.
    yaw, yaw_rate : float
        rad, rad/s. The yaw rate wins when both are given.
    current_yaw_rad : float
        Yaw used for BODY_NED, rad.
    limits : Limits
        Velocity, yaw rate and position limits; values beyond them are clamped.

    Returns
    -------
    SetpointVerdict
        Rejected (NaN/inf in a used field, bad frame or mask, nothing to fly) or accepted, perhaps clamped.
    """
    mask = int(type_mask)
    if mask < 0 or mask & ~TYPEMASK_BITS:
        return SetpointVerdict(None, False, f"unknown type_mask bits 0x{mask:04x}")
    if mask & TYPEMASK_FORCE:
        return SetpointVerdict(None, False, "force setpoints unsupported")
    if frame not in (FRAME_LOCAL_NED, FRAME_BODY_NED):
        return SetpointVerdict(None, False, f"frame {frame} unsupported (LOCAL_NED or BODY_NED)")
    fields = _mask_fields(mask)
    if isinstance(fields, str):
        return SetpointVerdict(None, False, fields)
    use_pos, use_vel, use_acc = fields.use_position, fields.use_velocity, fields.use_acceleration
    use_yaw, use_yaw_rate = fields.use_yaw, fields.use_yaw_rate
    used = [float(v) for v, u in zip((*position, *velocity, yaw, yaw_rate), fields.used, strict=True) if u]
    if not all(math.isfinite(v) for v in used):
        return SetpointVerdict(None, False, "non-finite value in a used field")
    # plain numbers until the arrays are made: a fifth of the time of the same steps on (3,) arrays
    used_pos, used_vel = fields.used[0:3], fields.used[3:6]
    pos = [float(v) if u else 0.0 for v, u in zip(position, used_pos, strict=True)]
    vn, ve, vd = (float(v) if u else 0.0 for v, u in zip(velocity, used_vel, strict=True))
    if frame == FRAME_BODY_NED:
        if any(used_pos) or use_yaw:
            return SetpointVerdict(None, False, "BODY_NED accepts velocity and yaw rate only")
        c, s = math.cos(current_yaw_rad), math.sin(current_yaw_rad)
        vn, ve = c * vn - s * ve, s * vn + c * ve  # the fields given, rotated: NED axes not used stay 0
        vn, ve = (vn if used_vel[0] else 0.0), (ve if used_vel[1] else 0.0)
    reasons = []
    h = math.hypot(vn, ve)
    if h > limits.horizontal_m_s:
        scale = limits.horizontal_m_s / h
        vn, ve = vn * scale, ve * scale
        reasons.append("horizontal speed")
    if abs(vd) > limits.vertical_m_s:
        vd = math.copysign(limits.vertical_m_s, vd)
        reasons.append("vertical speed")
    bound = limits.position_m
    if any(abs(p) > bound for p in pos):
        pos = [min(max(p, -bound), bound) for p in pos]
        reasons.append("position")
    rate = None
    if use_yaw_rate:
        rate = float(yaw_rate)
        if abs(rate) > limits.yaw_rate_rad_s:
            rate = math.copysign(limits.yaw_rate_rad_s, rate)
            reasons.append("yaw rate")
    acc = None
    if any(fields.used_acceleration):
        acc = np.where(use_acc, np.nan_to_num(np.asarray(acceleration, dtype=float), nan=0.0, posinf=0.0,
                                              neginf=0.0), 0.0)
        if frame == FRAME_BODY_NED:
            acc = np.array([c * acc[0] - s * acc[1], s * acc[0] + c * acc[1], acc[2]])
        acc.flags.writeable = False
    vel_a, pos_a = np.array((vn, ve, vd)), np.array(pos)
    vel_a.flags.writeable = False
    pos_a.flags.writeable = False
    sp = OffboardSetpoint(use_vel, vel_a, use_pos, pos_a, _wrap(float(yaw)) if use_yaw else None, rate, acc)
    return SetpointVerdict(sp, bool(reasons), ", ".join(reasons))


@dataclass
class _Param:
    name: str
    is_int: bool
    value: float
    valid: Callable[[float], bool]


class Params:
    """The PX4 parameters the mock uses, by PX4 name (values as float; integers exactly)."""

    def __init__(self, *, offboard_loss_timeout_s: float, failsafe: str, limits: Limits) -> None:
        vmax = limits.vertical_m_s
        self._p: dict[str, _Param] = {}
        for p in (
            _Param("COM_DISARM_LAND", False, 2.0, lambda v: -1.0 <= v <= 600.0),
            _Param("COM_DISARM_PRFLT", False, 10.0, lambda v: -1.0 <= v <= 600.0),
            _Param("COM_OBL_RC_ACT", True, 5.0 if failsafe == "hold" else 4.0, lambda v: v in (4.0, 5.0)),
            _Param("COM_OF_LOSS_T", False, float(offboard_loss_timeout_s), lambda v: 0.0 < v <= 60.0),
            _Param("COM_DL_LOSS_T", False, 10.0, lambda v: 0.0 < v <= 300.0),
            _Param("MIS_TAKEOFF_ALT", False, 2.5, lambda v: 0.0 < v <= 1000.0),
            _Param("MPC_LAND_SPEED", False, 0.7, lambda v: 0.0 < v <= vmax),
            _Param("MPC_TKO_SPEED", False, 1.5, lambda v: 0.0 < v <= vmax),
            _Param("NAV_DLL_ACT", True, 3.0, lambda v: v in (0.0, 1.0, 3.0)),
        ):
            self._p[p.name] = p

    def __getitem__(self, name: str) -> float:
        return self._p[name].value

    def names(self) -> list[str]:
        """Parameter names, in index order."""
        return list(self._p)

    def is_int(self, name: str) -> bool:
        """True for INT32 parameters."""
        return self._p[name].is_int

    def set(self, name: str, value: float) -> bool:
        """Set ``name`` to ``value`` if it is known and valid; return whether it was set."""
        p = self._p.get(name)
        if p is None or not math.isfinite(value):
            return False
        if p.is_int:
            value = float(round(value))
        if not p.valid(value):
            return False
        p.value = float(value)
        return True


class SimVehicle:
    """State machine and physics of the mock (no I/O; called from one thread, :meth:`truth` from any).

    Parameters
    ----------
    vehicle : VehicleModel
        The model and the meaning of its input.
    alpha : AlphaSource
        Simplex points, one per step.
    limits : Limits
    params : Params
    now : callable returning float
        Simulated seconds since boot (the clock); used for setpoint ages and timers.
    process_noise : (8,) ndarray
        Per-state standard deviation of the noise added after each step.
    rng : numpy.random.Generator
        Generator of the process noise.
    history_len : int
        Number of steps kept in :attr:`history`.
    preflight_failure : str or None
        A failed preflight check: arming is denied with this reason.
    plant : Plant or None
        The physics (:class:`sitl_mock.Plant`); None (default): the :class:`~sitl_mock.LinearPlant`
        of ``vehicle``, ``alpha``, ``process_noise`` and ``rng``. It is stepped at ``vehicle.dt``.
    """

    def __init__(self, vehicle: VehicleModel, alpha: AlphaSource, *, limits: Limits, params: Params,
                 now: Callable[[], float], process_noise: np.ndarray, rng: np.random.Generator,
                 history_len: int = 10_000, preflight_failure: str | None = None,
                 plant: Plant | None = None) -> None:
        self.preflight_failure = preflight_failure
        self.vehicle = vehicle
        self.model = vehicle.model
        self.dt = float(vehicle.dt)
        self.alpha_source = alpha
        self.limits = limits
        self.params = params
        self._now = now
        self.plant: Plant = plant if plant is not None else LinearPlant(
            vehicle, alpha, limits=limits, process_noise=process_noise, rng=rng)
        self._lock = threading.Lock()
        self.k = 0
        self.armed = False
        self.mode = FlightMode.AUTO_LOITER
        self.landed_state = LandedState.ON_GROUND
        self.saturated_steps = 0
        self.history: deque[HistoryEntry] = deque(maxlen=max(int(history_len), 1))
        self._keep_history = history_len > 0
        self.events: list[tuple[int, str]] = []
        self.status_changed = False
        self.failsafe_count = 0
        self.nonfinite_steps = 0
        self._offboard: OffboardSetpoint | None = None
        self._last_sp_s: float | None = None
        # the data link's last sign of life (setpoint or heartbeat), sim s; None: no link was ever heard
        self._last_link_s: float | None = None
        self._datalink_lost = False
        self.datalink_losses: list[tuple[float, float, str]] = []  # (time, silence, action) per failsafe
        self._stream_start_s = 0.0
        self._target_pos = np.zeros(3)
        self._target_yaw = 0.0
        self._ground_since_s: float | None = None
        self._has_flown = False
        #: Whether the vehicle flew OFFBOARD since it was last armed (a controller flew it).
        self.flown_offboard = False
        self._changes_announced = 0

    @property
    def has_flown(self) -> bool:
        """Whether the vehicle left the ground since it was last armed (COM_DISARM_LAND then counts on the
        ground, not COM_DISARM_PRFLT)."""
        return self._has_flown

    # --- what the plant exposes -------------------------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """True absolute state (8,) in the vehicle layout (the plant's; do not modify)."""
        return self.plant.state

    @property
    def accel_ned(self) -> np.ndarray:
        """Acceleration over the last step (3,), m/s^2."""
        return self.plant.accel_ned

    @property
    def alpha(self) -> np.ndarray:
        """Simplex point of the last step (V,) (empty for a plant without one)."""
        return self.plant.alpha

    @property
    def setpoint(self) -> np.ndarray:
        """Velocity setpoint (4,) flown by the last step (vn, ve, vd m/s, yaw rate rad/s)."""
        return self.plant.applied

    @property
    def u(self) -> np.ndarray:
        """The plant's input in the last step (4,)."""
        return self.plant.u

    # --- snapshots --------------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulated time of the current state, s."""
        return self.k * self.dt

    def truth(self) -> Truth:
        """A consistent snapshot (copies)."""
        with self._lock:
            arrays = [a.copy() for a in (self.state, self.alpha, self.setpoint, self.u)]
            for a in arrays:
                a.flags.writeable = False
            return Truth(self.time_s, self.k, arrays[0], self.armed, self.mode, self.landed_state, arrays[1],
                         arrays[2], arrays[3])

    def _say(self, severity: int, text: str) -> None:
        self.events.append((severity, text))

    def _set_mode(self, mode: FlightMode) -> None:
        if mode in (FlightMode.AUTO_LOITER, FlightMode.POSCTL, FlightMode.ALTCTL, FlightMode.MANUAL) \
                and mode != self.mode:
            self._capture_hold()
        if mode != self.mode:
            self.mode = mode
            self.status_changed = True
        if mode == FlightMode.OFFBOARD and self.armed:
            self.flown_offboard = True

    def _capture_hold(self) -> None:
        self._target_pos = self.state[4:7].copy()
        self._target_yaw = float(self.state[7])

    # --- offboard setpoints ---------------------------------------------------------------------------
    def offboard_setpoint(self, sp: OffboardSetpoint) -> None:
        """Take a validated offboard setpoint (zero-order hold until the next one)."""
        now = self._now()
        with self._lock:
            if self._last_sp_s is None or now - self._last_sp_s > _STREAM_GAP_S:
                self._stream_start_s = now
            self._last_sp_s = now
            self._offboard = sp
            self._last_link_s, self._datalink_lost = now, False

    def datalink_silence_s(self) -> float:
        """Vehicle time since the last sign of life of any link (setpoint or heartbeat), s; 0 before the
        first (a vehicle that never heard a link has no data link to lose)."""
        with self._lock:
            return self._link_silence(self._now())

    def _link_silence(self, now: float) -> float:
        return 0.0 if self._last_link_s is None else now - self._last_link_s

    def link_heard(self) -> None:
        """A heartbeat from a ground station or companion arrived: the data link is alive."""
        now = self._now()
        with self._lock:
            self._last_link_s, self._datalink_lost = now, False

    def followed_setpoint(self) -> OffboardSetpoint | None:
        """The offboard setpoint flown now (armed, in OFFBOARD), whichever client sent it; else None."""
        with self._lock:
            if self.armed and self.mode == FlightMode.OFFBOARD:
                return self._offboard
            return None

    def offboard_stream_ok(self) -> bool:
        """Whether setpoints have been arriving faster than 2 Hz for at least a second."""
        now = self._now()
        return (self._last_sp_s is not None and now - self._last_sp_s <= _STREAM_GAP_S
                and now - self._stream_start_s >= _STREAM_WARMUP_S - 1e-9)

    # --- commands (each returns a MAV_RESULT) ------------------------------------------------------------
    def arm(self, *, force: bool = False) -> int:
        """Arm (MAV_CMD_COMPONENT_ARM_DISARM param1 = 1)."""
        with self._lock:
            if self.armed:
                return ACCEPTED
            if not force:
                if self.preflight_failure:
                    self._say(SEV_CRITICAL, f"Arming denied: {self.preflight_failure}"[:50])
                    return DENIED
                if self.landed_state != LandedState.ON_GROUND:
                    self._say(SEV_CRITICAL, "Arming denied: not landed")
                    return DENIED
                if self.mode == FlightMode.AUTO_LAND:
                    self._say(SEV_CRITICAL, "Arming denied: not in an armable mode")
                    return DENIED
                if self.mode == FlightMode.OFFBOARD and not self.offboard_stream_ok():
                    self._say(SEV_CRITICAL, "Arming denied: no offboard setpoint stream")
                    return TEMPORARILY_REJECTED
            self.armed = True
            self.flown_offboard = self.mode == FlightMode.OFFBOARD
            self._has_flown = False
            self._ground_since_s = None
            self._capture_hold()
            self.status_changed = True
            self._say(SEV_INFO, "Armed by external command")
            return ACCEPTED

    def disarm(self, *, force: bool = False) -> int:
        """Disarm (param1 = 0); in the air only with ``force`` (param2 = 21196)."""
        with self._lock:
            if not self.armed:
                return ACCEPTED
            if not force and self.landed_state != LandedState.ON_GROUND:
                self._say(SEV_CRITICAL, "Disarming denied: not landed")
                return DENIED
            self._disarm("Disarmed by external command")
            return ACCEPTED

    def _disarm(self, text: str) -> None:
        self.armed = False
        self._ground_since_s = None
        if self.mode in (FlightMode.AUTO_LAND, FlightMode.AUTO_TAKEOFF):
            self._set_mode(FlightMode.AUTO_LOITER)
        self.status_changed = True
        self._say(SEV_INFO, text)

    def takeoff(self, altitude_rel_m: float | None = None) -> int:
        """Take off to ``altitude_rel_m`` above home (m; None: MIS_TAKEOFF_ALT), then hold."""
        with self._lock:
            alt = self.params["MIS_TAKEOFF_ALT"] if altitude_rel_m is None else float(altitude_rel_m)
            if not self.armed:
                self._say(SEV_CRITICAL, "Takeoff denied: disarmed")
                return DENIED
            if not math.isfinite(alt) or not 0.0 < alt <= 1000.0:
                self._say(SEV_CRITICAL, "Takeoff denied: altitude out of range")
                return DENIED
            self._target_pos = np.array([self.state[4], self.state[5], -alt])
            self._target_yaw = float(self.state[7])
            if self.mode != FlightMode.AUTO_TAKEOFF:
                self.mode = FlightMode.AUTO_TAKEOFF
                self.status_changed = True
            self._say(SEV_INFO, f"Takeoff to {alt:.1f} m above home")
            return ACCEPTED

    def land(self) -> int:
        """Land at the current horizontal position."""
        with self._lock:
            if not self.armed:
                self._say(SEV_CRITICAL, "Land denied: disarmed")
                return DENIED
            if self.mode != FlightMode.AUTO_LAND:
                self._target_pos = self.state[4:7].copy()
                self._target_yaw = float(self.state[7])
                self.mode = FlightMode.AUTO_LAND
                self.status_changed = True
            return ACCEPTED

    def set_mode(self, mode: FlightMode) -> int:
        """Switch to ``mode`` as PX4 would (OFFBOARD only with a setpoint stream)."""
        if mode == FlightMode.AUTO_TAKEOFF:
            return self.takeoff(None)
        if mode == FlightMode.AUTO_LAND:
            return self.land()
        with self._lock:
            entering = mode == FlightMode.OFFBOARD and self.mode != FlightMode.OFFBOARD
            if entering and not self.offboard_stream_ok():
                self._say(SEV_CRITICAL, "Offboard denied: no setpoint stream")
                return TEMPORARILY_REJECTED
            self._set_mode(mode)
            return ACCEPTED

    # --- one physics step -------------------------------------------------------------------------------
    def step(self) -> None:
        """Advance one step of ``dt`` (supervision, setpoint, plant, landing detection)."""
        now = self._now()
        with self._lock:
            self._supervise(now)
            result = self.plant.step(self._mode_setpoint(), self.dt, armed=self.armed)
            if result.diverged:
                self.nonfinite_steps += 1
                self._say(SEV_CRITICAL, "Physics diverged: velocities reset")
            if result.saturated:
                self.saturated_steps += 1
            self._announce_changes()
            s = self.state
            self.k += 1
            self._update_landed(now)
            if self.mode == FlightMode.AUTO_TAKEOFF and -s[6] >= -self._target_pos[2] - _TAKEOFF_ACCEPT_M:
                self.mode = FlightMode.AUTO_LOITER  # keep the takeoff target as the hold target
                self.status_changed = True
                self._say(SEV_INFO, "Takeoff complete, holding")
            if self._keep_history:
                self.history.append(HistoryEntry(self.time_s, s.copy(), self.u.copy(), self.alpha.copy(),
                                                 self.setpoint.copy()))

    def _announce_changes(self) -> None:
        """A STATUSTEXT (NOTICE) per key of each scheduled change the plant applied in the last step (a
        plant's ``applied_changes``, :mod:`sitl_mock._changes`; a plant without one has none)."""
        applied = getattr(self.plant, "applied_changes", ())
        for time_s, values in applied[self._changes_announced:]:
            for line in change_lines(time_s, values):
                self._say(SEV_NOTICE, line)
        self._changes_announced = len(applied)

    def _supervise(self, now: float) -> None:
        # the offboard-loss failsafe protects a flying vehicle: a disarmed one (on the ground, or falling
        # after a forced disarm) keeps its mode and gets no failsafe, as with the data-link-loss one below
        if self.mode == FlightMode.OFFBOARD and self.armed:
            age = math.inf if self._last_sp_s is None else now - self._last_sp_s
            if age > self.params["COM_OF_LOSS_T"]:
                land = self.params["COM_OBL_RC_ACT"] == 4.0
                self._set_mode(FlightMode.AUTO_LAND if land else FlightMode.AUTO_LOITER)
                if land:
                    self._target_pos = self.state[4:7].copy()
                    self._target_yaw = float(self.state[7])
                self.failsafe_count += 1
                self._say(SEV_WARNING, f"Failsafe: offboard lost, switching to {'Land' if land else 'Hold'}")
        self._supervise_datalink(now)
        if self.armed and self.landed_state == LandedState.ON_GROUND:
            if self._ground_since_s is None:
                self._ground_since_s = now
            limit = self.params["COM_DISARM_LAND" if self._has_flown else "COM_DISARM_PRFLT"]
            if limit > 0 and now - self._ground_since_s >= limit:
                self._disarm("Disarmed: landed" if self._has_flown
                             else f"Disarmed: no takeoff within {limit:g} s")
        else:
            self._ground_since_s = None

    def _supervise_datalink(self, now: float) -> None:
        """PX4's data-link-loss failsafe: NAV_DLL_ACT after COM_DL_LOSS_T s without a setpoint or heartbeat.

        As PX4 (docs.px4.io, "Safety Configuration (Failsafes)", Data Link Loss Failsafe; parameters
        COM_DL_LOSS_T, default 10 s, and NAV_DLL_ACT, 0 Disabled, 1 Hold mode, 2 Return mode, 3 Land mode):
        it acts only in the air (PX4 does not enter it on the ground), once per loss, and is re-armed by
        the next sign of life from any link; a vehicle that never heard a link (driven through this class
        directly) has no data link to lose. Here 1 and 3 are supported, Land by default, so that a
        vehicle whose pilot died is brought down rather than left hovering. It comes after the offboard-loss
        failsafe (COM_OF_LOSS_T, 1 s), which has already left OFFBOARD by then.
        """
        action = self.params["NAV_DLL_ACT"]
        if (action == 0.0 or self._datalink_lost or not self.armed or self._last_link_s is None
                or self.landed_state == LandedState.ON_GROUND):
            return
        silence = self._link_silence(now)
        if silence < self.params["COM_DL_LOSS_T"]:
            return
        self._datalink_lost = True
        land = action == 3.0
        if land and self.mode != FlightMode.AUTO_LAND:
            self._target_pos = self.state[4:7].copy()
            self._target_yaw = float(self.state[7])
            self.mode = FlightMode.AUTO_LAND
            self.status_changed = True
        elif not land:
            self._set_mode(FlightMode.AUTO_LOITER)
        self.failsafe_count += 1
        self.datalink_losses.append((now, silence, "Land" if land else "Hold"))
        self._say(SEV_WARNING, f"Failsafe: data link lost {silence:.1f} s, {'Land' if land else 'Hold'}")

    def _update_landed(self, now: float) -> None:
        on_ground = self.plant.on_ground()
        if on_ground and not (self.armed and self.mode == FlightMode.AUTO_TAKEOFF):
            new = LandedState.ON_GROUND
        elif self.mode == FlightMode.AUTO_TAKEOFF:
            new = LandedState.TAKEOFF
        elif self.mode == FlightMode.AUTO_LAND:
            new = LandedState.LANDING
        else:
            new = LandedState.IN_AIR
        if new != LandedState.ON_GROUND and self.armed:
            self._has_flown = True
        if new != self.landed_state:
            self.landed_state = new
            self.status_changed = True

    def _mode_setpoint(self) -> PlantSetpoint | None:
        if not self.armed:
            return None
        if self.mode == FlightMode.OFFBOARD and self._offboard is not None:
            sp = self._offboard
            use_pos, use_vel = sp.use_position.tolist(), sp.use_velocity.tolist()
            if sp.yaw_rate_rad_s is not None:
                yaw, rate = math.nan, sp.yaw_rate_rad_s
            elif sp.yaw_rad is not None:
                yaw, rate = sp.yaw_rad, 0.0
            else:
                yaw, rate = math.nan, 0.0
            # an axis with a position and no velocity is flown by the position loop, the rest directly
            direct = np.array([not (p and not v) for p, v in zip(use_pos, use_vel, strict=True)]
                              + [math.isnan(yaw)])
            target = sp.position_ned_m.tolist()
            pos = np.array([x if p else math.nan for x, p in zip(target, use_pos, strict=True)])
            acc = np.zeros(3) if sp.acceleration_ned_m_s2 is None else sp.acceleration_ned_m_s2
            return PlantSetpoint(pos, sp.velocity_ned_m_s, acc, yaw, rate, direct)
        hold = PlantSetpoint.hold(self._target_pos, self._target_yaw)
        if self.mode == FlightMode.AUTO_TAKEOFF:
            return PlantSetpoint(hold.position_m, hold.velocity_m_s, hold.acceleration_m_s2, hold.yaw_rad,
                                 0.0, hold.direct, max_up_m_s=self.params["MPC_TKO_SPEED"])
        if self.mode == FlightMode.AUTO_LAND:
            pos = hold.position_m.copy()
            pos[2] = math.nan
            return PlantSetpoint(pos, np.array([0.0, 0.0, self.params["MPC_LAND_SPEED"]]),
                                 hold.acceleration_m_s2, hold.yaw_rad, 0.0, hold.direct)
        return hold  # Hold and the manual modes with centred sticks

    def drain_events(self) -> tuple[bool, list[tuple[int, str]]]:
        """Return and clear (status changed since last call, status texts queued)."""
        with self._lock:
            changed, events = self.status_changed, self.events
            self.status_changed, self.events = False, []
            return changed, events
