"""The plant interface: what the vehicle's state machine asks of the physics each step.

The state machine (:class:`sitl_mock._vehicle.SimVehicle`) decides, per mode, *what* the vehicle should do
and hands it to a plant as a :class:`PlantSetpoint`, PX4's ``trajectory_setpoint`` in spirit: per axis a
position target (NaN: the axis is not position controlled), a velocity (the setpoint itself, or the
feed-forward of a position-controlled axis), an acceleration feed-forward, and a yaw or a yaw rate. The
plant does the rest (its position and velocity loops, its physics, ground contact) and exposes the state in
the vehicle layout :data:`rrlqr.vehicles.STATE_LABELS`, the attitude and the acceleration. Mode logic,
offboard rules, failsafes, the landing detector and the MAVLink side are therefore one piece of code for
every plant: the built-in ones (:class:`sitl_mock.LinearPlant`, the multirotor of
:mod:`sitl_mock._multirotor`) and one written outside the package (a simulator of your own).

A plant of your own implements :class:`Plant` and is given to the mock as an object or as a factory
(:data:`PlantFactory`, called with a :class:`PlantContext`): ``MockVehicle(config, plant=...)``,
``MockConfig(plant="package.module:factory")``, ``sitl-mock --plant package.module:factory`` and
``offboard fly --plant package.module:factory`` (the embedded mock). The README's section "A plant of your
own" has a complete example.

Frames and units everywhere: local NED (x north, y east, z down) from the take-off point, the ground at
``down = 0`` for the built-in plants; m, m/s, m/s^2, rad (yaw clockwise from north), rad/s.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from rrlqr.vehicles import VehicleModel

from ._alpha import AlphaSource
from ._limits import Limits

__all__ = ["GROUND_TOLERANCE_M", "LIFT_OFF_M_S", "Plant", "PlantContext", "PlantFactory", "PlantSetpoint",
           "StepResult", "check_plant", "resting_on_ground", "wrap_angle"]

#: The landing detector's ground: a vehicle within this height of the ground (down within it of 0 for the
#: built-in plants) touches it, m.
GROUND_TOLERANCE_M = 0.02
#: ... and rests on it unless it climbs faster than this, m/s.
LIFT_OFF_M_S = 0.05


def wrap_angle(angle: float) -> float:
    """An angle wrapped to [-pi, pi].

    Parameters
    ----------
    angle : float
        rad.

    Returns
    -------
    float
        rad.
    """
    return math.remainder(angle, 2.0 * math.pi)


def resting_on_ground(state: np.ndarray) -> bool:
    """The built-in plants' :meth:`Plant.on_ground`: the ground at ``down = 0``.

    Down within :data:`GROUND_TOLERANCE_M` of the ground and not climbing faster than :data:`LIFT_OFF_M_S`.

    Parameters
    ----------
    state : (8,) array_like
        The vehicle layout :data:`rrlqr.vehicles.STATE_LABELS` (``state[6]`` down, m; ``state[2]`` the
        down velocity, m/s).
    """
    return bool(state[6] >= -GROUND_TOLERANCE_M and state[2] >= -LIFT_OFF_M_S)


@dataclass(frozen=True, eq=False)
class PlantSetpoint:
    """What the state machine asks of the plant for one step (local NED frame).

    Attributes
    ----------
    position_m : (3,) ndarray
        Position target per axis (north, east, down), m; NaN where the axis is not position controlled.
    velocity_m_s : (3,) ndarray
        Velocity per axis, m/s: the setpoint of a velocity-controlled axis, the feed-forward of a
        position-controlled one.
    acceleration_m_s2 : (3,) ndarray
        Acceleration feed-forward, m/s^2 (zeros for none). The linear plant, whose input is a velocity,
        ignores it.
    yaw_rad : float
        Absolute yaw to track, rad; NaN for none (then ``yaw_rate_rad_s`` is flown).
    yaw_rate_rad_s : float
        Yaw-rate setpoint, rad/s (feed-forward when ``yaw_rad`` is given).
    direct : (4,) bool ndarray
        Axes (north, east, down, yaw) whose velocity (yaw rate) was sent by the ground station as it is to be
        flown: the linear plant feeds these to the model unchanged (the model *is* the autopilot's velocity
        loop), and tracks the others through its own velocity loop. A PX4-style plant runs its velocity loop
        on every axis and ignores this.
    max_up_m_s : float
        Largest climb rate of the position loop, m/s (``inf``: the limits only); PX4's MPC_TKO_SPEED during
        takeoff.
    """

    position_m: np.ndarray
    velocity_m_s: np.ndarray
    acceleration_m_s2: np.ndarray
    yaw_rad: float
    yaw_rate_rad_s: float
    direct: np.ndarray
    max_up_m_s: float = math.inf

    @staticmethod
    def hold(position_m: np.ndarray, yaw_rad: float | None) -> PlantSetpoint:
        """Hold ``position_m`` (3,) m and ``yaw_rad`` (rad; None: no yaw target, zero yaw rate)."""
        return PlantSetpoint(np.array(position_m, dtype=float), np.zeros(3), np.zeros(3),
                             math.nan if yaw_rad is None else float(yaw_rad), 0.0, np.zeros(4, dtype=bool))

    @property
    def use_position(self) -> np.ndarray:
        """(3,) bool: axes with a position target."""
        return np.isfinite(self.position_m)

    def velocity_toward(self, here_m: list[float], gains_1_s: tuple[float, float, float]) -> list[float]:
        """The velocity a position loop asks for, 3 plain numbers (m/s, NED): the setpoint's velocity plus
        ``gains_1_s`` (1/s) times the way from ``here_m`` (3 numbers, m) to the position, on the axes with a
        position; the climb limited to :attr:`max_up_m_s`."""
        vel = [v + (g * (p - x) if math.isfinite(p) else 0.0)
               for v, p, x, g in zip(np.asarray(self.velocity_m_s, dtype=float).tolist(),
                                     np.asarray(self.position_m, dtype=float).tolist(), here_m, gains_1_s,
                                     strict=True)]
        if math.isfinite(self.max_up_m_s):
            vel[2] = max(vel[2], -self.max_up_m_s)
        return vel


class StepResult(NamedTuple):
    """What one plant step reports to the state machine.

    Attributes
    ----------
    diverged : bool
        The physics produced a non-finite or absurd state and was reset (velocities to zero).
    saturated : bool
        An actuator limit was hit in this step (rotor speed at its minimum or maximum, for the multirotor).
    """

    diverged: bool
    saturated: bool = False


@runtime_checkable
class Plant(Protocol):
    """The physics behind the state machine: the protocol a plant of your own implements.

    One instance per vehicle, stepped from one thread, once per control period: the mock calls
    :meth:`step`, then reads the attributes and :meth:`on_ground` (the landing detector), and, for the
    telemetry, :meth:`tilt_rad` and :meth:`body_rates_rad_s`. Every array is a NumPy array of floats that
    the plant may replace or update in place after each step (the mock copies what it keeps).

    Attributes
    ----------
    kind : str
        A short name of the plant, for messages and the mock's start line (``"linear"``, ``"multirotor"``,
        ``"point-mass"``).
    state : (8,) ndarray
        The absolute state after the last step, in the vehicle layout :data:`rrlqr.vehicles.STATE_LABELS`:
        velocity north, east, down (m/s), yaw rate (rad/s), position north, east, down (m, local NED from
        the take-off point), yaw (rad, clockwise from north). What LOCAL_POSITION_NED, ATTITUDE and
        GLOBAL_POSITION_INT report (with the measurement noise of the configuration added).
    accel_ned : (3,) ndarray
        Acceleration over the last step, north, east, down, m/s^2.
    alpha : (V,) ndarray
        Simplex point of the last step: the uncertain model's weights; empty (shape (0,)) for a plant
        without one.
    applied : (4,) ndarray
        The velocity setpoint the plant's velocity loop flew in the last step: vn, ve, vd (m/s) and yaw rate
        (rad/s); :attr:`sitl_mock.Truth.setpoint`.
    u : (k,) ndarray
        The plant's own input in the last step (the model input of the linear plant; the rotor commands as
        fractions of the largest rotor speed for the multirotor); :attr:`sitl_mock.Truth.u`.

    Optionally, ``applied_changes``: a list of ``(time_s, {key: value})``, the changes of the vehicle the
    plant made in flight (``time_s`` in s after arming); the mock announces each new entry in a STATUSTEXT
    after the step (the built-in plants' scheduled changes, :mod:`sitl_mock._changes`).
    """

    kind: str
    state: np.ndarray
    accel_ned: np.ndarray
    alpha: np.ndarray
    applied: np.ndarray
    u: np.ndarray

    def step(self, setpoint: PlantSetpoint | None, dt: float, *, armed: bool) -> StepResult:
        """Advance ``dt`` seconds (the control period, s) toward ``setpoint``.

        ``setpoint`` is None when the motors are off (disarmed): on the ground the vehicle stays there, in
        the air it falls. ``armed`` says whether the motors are armed (a disarmed vehicle also gets no
        setpoint). Returns whether the physics diverged (and was reset) and whether an actuator saturated.
        """

    def tilt_rad(self, yaw_rad: float) -> tuple[float, float]:
        """Roll and pitch to report with the heading ``yaw_rad`` (rad): (roll, pitch), rad, FRD body axes."""

    def body_rates_rad_s(self) -> tuple[float, float, float]:
        """Body angular rates (roll, pitch, yaw rate about the FRD body axes), rad/s."""

    def on_ground(self) -> bool:
        """Whether the vehicle rests on the ground, as PX4's land detector decides it (asked every step).

        The landing detector of the state machine takes this answer: ON_GROUND (and auto-disarm after
        COM_DISARM_LAND s) while it is true, IN_AIR once a flight starts and it is false. The built-in plants
        answer :func:`resting_on_ground` (down within 2 cm of 0, not climbing faster than 5 cm/s); a plant
        whose ground is elsewhere (terrain, a moving deck) answers for its own ground.
        """


@dataclass(frozen=True, eq=False)
class PlantContext:
    """What the mock tells a plant factory: its control period, its limits, its model, its randomness.

    Attributes
    ----------
    dt : float
        The control period, s: :meth:`Plant.step` is called once per period with this ``dt`` (the period of
        the mock's model, ``MockConfig.model``: 0.01 s for the built-in ``px4`` at 100 Hz).
    limits : Limits
        The setpoint limits of the vehicle (velocity, yaw rate, position).
    vehicle : rrlqr.vehicles.VehicleModel
        The mock's model (what the linear plant flies; a plant of your own may take its nominal loop or
        ignore it).
    alpha : AlphaSource
        The mock's simplex points, ``alpha(k, t_s)`` per step (``MockConfig.alpha``).
    rng : numpy.random.Generator
        A generator for the plant's own randomness (noise, wind), seeded from the mock's seed.
    process_noise : (8,) ndarray
        The process noise asked of the mock (``MockConfig.process_noise_std``), per state and step.
    """

    dt: float
    limits: Limits
    vehicle: VehicleModel
    alpha: AlphaSource
    rng: np.random.Generator
    process_noise: np.ndarray


#: A plant factory: called once per vehicle with the :class:`PlantContext`, returns the :class:`Plant`.
PlantFactory = Callable[[PlantContext], Plant]

_ARRAYS = {"state": (8,), "accel_ned": (3,), "applied": (4,)}


def check_plant(plant: Any, source: str = "the plant") -> Plant:
    """``plant`` if it has what :class:`Plant` asks for, with the shapes it documents.

    Raises
    ------
    ValueError
        Something missing (its name said) or an array of the wrong shape.
    """
    missing = [name for name in ("kind", "state", "accel_ned", "alpha", "applied", "u", "step", "tilt_rad",
                                 "body_rates_rad_s", "on_ground") if not hasattr(plant, name)]
    if missing:
        raise ValueError(f"{source} is not a sitl_mock.Plant: it has no {', '.join(missing)}")
    for name, shape in _ARRAYS.items():
        got = np.shape(getattr(plant, name))
        if got != shape:
            raise ValueError(f"{source}: {name} must have shape {shape}, got {got}")
    for name in ("step", "tilt_rad", "body_rates_rad_s", "on_ground"):
        if not callable(getattr(plant, name)):
            raise ValueError(f"{source}: {name} must be a method")
    return plant
