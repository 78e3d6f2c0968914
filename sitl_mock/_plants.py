"""The plant interface: what the vehicle's state machine asks of the physics each step, and the linear plant.

The state machine (:class:`sitl_mock._vehicle.SimVehicle`) decides, per mode, *what* the vehicle should do
and hands it to a plant as a :class:`PlantSetpoint`, PX4's ``trajectory_setpoint`` in spirit: per axis a
position target (NaN: the axis is not position controlled), a velocity (the setpoint itself, or the
feed-forward of a position-controlled axis), an acceleration feed-forward, and a yaw or a yaw rate. The
plant does the rest (its position and velocity loops, its physics, ground contact) and exposes the state in
the vehicle layout :data:`rrlqr.vehicles.STATE_LABELS`, the attitude and the acceleration. Mode logic,
offboard rules and failsafes are therefore one piece of code for every plant.

Plants:

* :class:`LinearPlant` (``"linear"``, the default): the uncertain polytopic model itself,
  ``s_{k+1} = F(alpha_k) s_k + G(alpha_k) u_k`` stepped by :meth:`rrlqr.PolytopicModel.step`. The model's
  state need not be the 8-state vehicle layout: an ``output`` matrix maps it to the reported state.
* :class:`sitl_mock._multirotor.MultirotorPlant` (``"multirotor"``, extra ``sim``): a rigid-body quadrotor
  behind a PX4-style cascade (``autopilot="px4"``) or a plainer PID style with derivative kick and no hover
  thrust feed-forward (``autopilot="pid"``); see that module.

Both are built by :func:`make_plant` from :class:`PlantOptions`; :func:`add_plant_arguments` and
:func:`plant_options_from_args` give the command lines (``sitl-mock``, ``offboard fly``) the same options.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, NamedTuple, Protocol

import numpy as np

from rrlqr import PolytopicModel
from rrlqr.validation import MissingExtraError, as_positive_scalar, unknown_choice
from rrlqr.vehicles import Layout, VehicleModel

from ._alpha import AlphaSource

if TYPE_CHECKING:
    from ._config import Limits

__all__ = [
    "AIRFRAMES", "AUTOPILOTS", "PLANTS", "LinearPlant", "MissingExtraError", "Plant", "PlantOptions",
    "PlantSetpoint", "StepResult", "add_plant_arguments", "check_autopilot", "make_plant", "parse_wind",
    "plant_options_from_args", "wrap_angle",
]

# Position P loop of the linear plant's internal modes, and its velocity loop's slowest time constant.
_KP_POS = np.array([1.0, 1.0, 1.0])  # 1/s
_KP_YAW = 1.0  # 1/s
_TAU_LOOP_S = 0.3
_GROUND_TOL_M = 0.02
_STATE_BOUND = 1e9
_GRAVITY_M_S2 = 9.80665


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


class Plant(Protocol):
    """The physics behind the state machine (one instance per vehicle, stepped from one thread).

    Attributes
    ----------
    kind : str
        ``"linear"`` or ``"multirotor"``.
    state : (8,) ndarray
        Absolute state in the vehicle layout :data:`rrlqr.vehicles.STATE_LABELS` (m/s, rad/s, m, rad).
    accel_ned : (3,) ndarray
        Acceleration over the last step, m/s^2.
    alpha : (V,) ndarray
        Simplex point of the last step (empty for a plant without one).
    applied : (4,) ndarray
        Velocity setpoint the plant's velocity loop flew in the last step (vn, ve, vd m/s, yaw rate rad/s).
    u : (4,) ndarray
        The plant's own input in the last step (the model input; normalized rotor commands).
    """

    kind: str
    state: np.ndarray
    accel_ned: np.ndarray
    alpha: np.ndarray
    applied: np.ndarray
    u: np.ndarray

    def step(self, setpoint: PlantSetpoint | None, dt: float, *, armed: bool) -> StepResult:
        """Advance ``dt`` seconds toward ``setpoint`` (None: motors off, as when disarmed)."""

    def tilt_rad(self, yaw_rad: float) -> tuple[float, float]:
        """Roll and pitch to report with the heading ``yaw_rad``, rad."""

    def body_rates_rad_s(self) -> tuple[float, float, float]:
        """Body angular rates (roll, pitch, yaw; FRD), rad/s."""

    def on_ground(self) -> bool:
        """Whether the vehicle rests on (or touches) the ground."""


class LinearPlant:
    """The uncertain polytopic model as the plant: today's physics of the mock, exactly.

    One step of the model's ``dt``::

        v_cmd = velocity + Kp (position - p)   on position axes; yaw: rate, or Kp_yaw wrap(yaw - psi)
        v_cmd = clamp(v_cmd), climb limited to max_up_m_s
        sp    = v_cmd on direct axes, ff v_cmd - Kv v on the others (the internal velocity loop)
        u     = vehicle.input_from_setpoint(clamp(sp)); alpha = alpha_source(k, k dt)
        x     = model.step(x, u, alpha) (+ process noise)
        ground contact: down >= 0 clamps down to 0 and downward velocity to <= 0 (all velocities to 0
        when disarmed)

    Disarmed (``setpoint`` None): zero setpoint on the ground, a fall at the vertical limit in the air. The
    internal velocity loop's gains come from the nominal model, so that every axis responds at least as
    fast as a 0.3 s first-order lag with unit gain; for the ``"px4"`` model the loop is the identity.

    Parameters
    ----------
    vehicle : VehicleModel
        The model and the meaning of its input.
    alpha : AlphaSource
        Simplex points, one per step.
    limits : Limits
        Setpoint limits (velocity, yaw rate).
    rng : numpy.random.Generator
        Generator of the process noise.
    model : PolytopicModel or None
        The model stepped, with m = 4 inputs in the vehicle's input convention (default
        ``vehicle.model``). Its state may hold more than the vehicle layout (history states of an
        identified model): then ``output`` says what is reported.
    output : (8, n) array_like or None
        Maps the model state to the vehicle layout, ``s = output @ x``; None (default) for a model whose
        state is the vehicle layout (n = 8, identity), or for a model that names another layout
        (``vehicle.layout``), which is completed first: the axes it leaves out are added as the built-in
        ``px4`` nominal loop (:meth:`rrlqr.vehicles.VehicleModel.completed`) and ``output`` is the layout's.
        With an ``output`` the reported state is ``output @ x``, ground contact clamps the reported state
        only, the internal velocity loop is the identity (the model's input is taken as the velocity
        setpoint), and a diverged step keeps the last state.
    process_noise : (8,) or (n,) ndarray
        Per-state standard deviation of the noise added to the model state after each step; an (8,) one
        for a model with another layout applies to the states it reports (``output.T @ noise``).
    """

    kind = "linear"

    def __init__(self, vehicle: VehicleModel, alpha: AlphaSource, *, limits: Limits,
                 process_noise: np.ndarray, rng: np.random.Generator, model: PolytopicModel | None = None,
                 output: Any = None) -> None:
        if model is None and output is None and vehicle.layout != Layout.default():
            vehicle, output = vehicle.completed()
            noise = np.asarray(process_noise, dtype=float)
            if noise.shape == (8,):
                process_noise = output.T @ noise
        self.vehicle = vehicle
        self.model = vehicle.model if model is None else model
        if self.model.m != 4 or not math.isclose(self.model.dt, vehicle.dt, rel_tol=1e-9):
            raise ValueError(f"the model must have m = 4 inputs and dt = {vehicle.dt:g} s, got "
                             f"m = {self.model.m}, dt = {self.model.dt:g} s")
        self.dt = float(vehicle.dt)
        self.alpha_source = alpha
        self.limits = limits
        self._noise = np.asarray(process_noise, dtype=float)
        self._rng = rng
        n = self.model.n
        if output is None:
            if n != 8:
                raise ValueError(f"a model with n = {n} states needs an output map (8, {n}) to the vehicle "
                                 "layout")
            self._output = None
        else:
            out = np.asarray(output, dtype=float)
            if out.shape != (8, n) or not np.all(np.isfinite(out)):
                raise ValueError(f"output must be a finite (8, {n}) matrix, got shape {out.shape}")
            self._output = out
        if self._noise.shape != (n,):
            raise ValueError(f"process_noise must have shape ({n},), got {self._noise.shape}")
        self.k = 0
        self.x = np.zeros(n)
        self.state = np.zeros(8)
        self.accel_ned = np.zeros(3)
        self.alpha = np.full(self.model.V, 1.0 / self.model.V)
        self.applied = np.zeros(4)
        self.u = np.zeros(4)
        self._ff, self._kv = self._velocity_loop_gains()

    def _velocity_loop_gains(self) -> tuple[np.ndarray, np.ndarray]:
        ff, kv = np.ones(4), np.zeros(4)
        if self._output is not None:
            return ff, kv  # a model with history states: its input is taken as the velocity setpoint
        c_min = min(1.0, self.dt / _TAU_LOOP_S)
        for i in range(4):
            a = float(self.model.F0[i, i])
            b = float(self.model.G0[i, i]) * float(self.vehicle.input_gain[i])
            if b <= 1e-12 or not math.isfinite(a):
                continue
            c = max(c_min, 1.0 - a)
            ff[i], kv[i] = c / b, max(0.0, (a - 1.0 + c) / b)
        return ff, kv

    def command(self, setpoint: PlantSetpoint | None) -> np.ndarray:
        """The velocity setpoint (4,) (vn, ve, vd m/s, yaw rate rad/s) the model gets for ``setpoint``."""
        s = self.state
        if setpoint is None:
            on_ground = s[6] >= -_GROUND_TOL_M
            return np.zeros(4) if on_ground else np.array([0.0, 0.0, self.limits.vertical_m_s, 0.0])
        sp = setpoint
        v_cmd = np.r_[sp.velocity_m_s, 0.0]
        use_pos = sp.use_position
        v_cmd[:3] += np.where(use_pos, _KP_POS * (np.where(use_pos, sp.position_m, 0.0) - s[4:7]), 0.0)
        if math.isnan(sp.yaw_rad):
            v_cmd[3] = sp.yaw_rate_rad_s
        else:
            v_cmd[3] = _KP_YAW * wrap_angle(sp.yaw_rad - float(s[7]))
        if math.isfinite(sp.max_up_m_s):
            v_cmd[2] = max(v_cmd[2], -sp.max_up_m_s)
        v_cmd = self.limits.clamp(v_cmd)
        return np.where(sp.direct, v_cmd, self._ff * v_cmd - self._kv * s[0:4])

    def step(self, setpoint: PlantSetpoint | None, dt: float, *, armed: bool) -> StepResult:
        """One model step toward ``setpoint`` (None: disarmed).

        Parameters
        ----------
        setpoint : PlantSetpoint or None
        dt : float
            Must be the model's sample time, s.
        armed : bool
            Disarmed on the ground: all velocities are held at zero.

        Returns
        -------
        StepResult
        """
        if not math.isclose(dt, self.dt, rel_tol=1e-9, abs_tol=0.0):
            raise ValueError(f"the linear plant steps at its model's dt = {self.dt:g} s, not {dt:g} s")
        sp = self.limits.clamp(self.command(setpoint))
        u = np.asarray(self.vehicle.input_from_setpoint(sp), dtype=float)
        alpha = np.asarray(self.alpha_source(self.k, self.k * self.dt), dtype=float)
        if alpha.shape != (self.model.V,) or not np.all(np.isfinite(alpha)):
            raise ValueError(f"alpha source returned {alpha!r}, expected {self.model.V} finite weights")
        old_x, old = self.x, self.state
        x = self.model.step(old_x, u, alpha)
        if np.any(self._noise > 0):
            x = x + self._rng.normal(0.0, 1.0, self.model.n) * self._noise
        s = x if self._output is None else self._output @ x  # the same array for the vehicle layout
        if s[6] >= 0.0:
            s[6] = 0.0
            s[2] = min(s[2], 0.0)
            if not armed:
                s[0:4] = 0.0
        diverged = bool(not np.all(np.isfinite(x)) or np.max(np.abs(x)) > _STATE_BOUND)
        if diverged:
            if self._output is None:
                x = s = old.copy()
                s[0:4] = 0.0
            else:  # a model with history states: keep the last good one
                x, s = old_x.copy(), old.copy()
        self.x, self.state = x, s
        self.accel_ned = (s[0:3] - old[0:3]) / self.dt
        self.alpha, self.applied, self.u = alpha, sp, u
        self.k += 1
        return StepResult(diverged)

    def tilt_rad(self, yaw_rad: float) -> tuple[float, float]:
        """Roll and pitch a multicopter needs for the last step's horizontal acceleration at ``yaw_rad``."""
        a = self.accel_ned
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        fwd, right = c * a[0] + s * a[1], -s * a[0] + c * a[1]
        if not (math.isfinite(fwd) and math.isfinite(right)):
            return 0.0, 0.0
        return math.atan2(right, _GRAVITY_M_S2), -math.atan2(fwd, _GRAVITY_M_S2)

    def body_rates_rad_s(self) -> tuple[float, float, float]:
        """(0, 0, yaw rate): the linear model has no roll or pitch dynamics, rad/s."""
        return 0.0, 0.0, float(self.state[3])

    def on_ground(self) -> bool:
        """Down within 2 cm of the ground."""
        return bool(self.state[6] >= -_GROUND_TOL_M)


# --- choosing and configuring a plant ----------------------------------------------------------------------
PlantKind = Literal["linear", "multirotor"]
PLANTS = ("linear", "multirotor")
#: Built-in airframes of the multirotor plant (rotorpy's parameter sets).
AIRFRAMES = ("px4-sih", "hummingbird", "crazyflie")
#: Autopilot styles of the multirotor plant (:mod:`sitl_mock._multirotor`).
AUTOPILOTS = ("px4", "pid")
_SIM_HINT = "install the 'sim' extra (pip install 'rrlqr[sim]')"


@dataclass(frozen=True)
class PlantOptions:
    """Which plant the mock flies, and the multirotor's airframe, scalings, wind and autopilot style.

    Attributes
    ----------
    kind : {"linear", "multirotor"}
        ``linear`` (default): the uncertain model itself. ``multirotor``: rotorpy's rigid body behind a
        PX4-style controller (extra ``sim``).
    airframe : str
        ``px4-sih`` (default), ``hummingbird``, ``crazyflie`` or a JSON/TOML file of rotorpy parameters.
    mass_scale, drag_scale, motor_tau_scale, thrust_scale : float
        Factors (> 0) on the true mass, drag coefficients, motor time constant and thrust coefficient; the
        controller keeps the nominal airframe.
    wind : str
        ``none``, ``constant:N,E,D`` (m/s, NED: the air's velocity) or ``dryden:MEAN_M_S`` (mean wind toward
        north with Dryden turbulence), seeded by the mock's seed.
    attitude_substeps : int
        Attitude-loop evaluations (and RK4 steps) per control period.
    autopilot : {"px4", "pid"}
        The multirotor's velocity loops: ``px4`` (default), PX4's cascade with hover thrust feed-forward, or
        ``pid``, PID loops with the derivative on the error and the weight carried by the vertical integrator.
    """

    kind: PlantKind = "linear"
    airframe: str = "px4-sih"
    mass_scale: float = 1.0
    drag_scale: float = 1.0
    motor_tau_scale: float = 1.0
    thrust_scale: float = 1.0
    wind: str = "none"
    attitude_substeps: int = 1
    autopilot: str = "px4"

    def __post_init__(self) -> None:
        if self.kind not in PLANTS:
            raise ValueError(f"plant must be one of {', '.join(PLANTS)}, got {self.kind!r}")
        check_autopilot(self.autopilot)
        for name in ("mass_scale", "drag_scale", "motor_tau_scale", "thrust_scale"):
            object.__setattr__(self, name, as_positive_scalar(name.replace("_", "-"), getattr(self, name)))
        if not isinstance(self.airframe, str | Path) or not str(self.airframe):
            raise ValueError(f"airframe must be a name or a file, got {self.airframe!r}")
        object.__setattr__(self, "airframe", check_airframe(str(self.airframe)))
        parse_wind(self.wind)
        if not isinstance(self.attitude_substeps, int) or not 1 <= self.attitude_substeps <= 20:
            raise ValueError(f"attitude_substeps must be an integer in 1..20, got {self.attitude_substeps!r}")
        defaults = {f.name: f.default for f in fields(self)}
        if self.kind == "linear" and any(getattr(self, k) != v for k, v in defaults.items() if k != "kind"):
            raise ValueError("airframe, scalings, wind and autopilot apply to the multirotor plant "
                             "(plant 'multirotor')")


def check_airframe(spec: str) -> str:
    """``spec`` if it is one of :data:`AIRFRAMES` or names a JSON/TOML file (its contents are read later).

    Raises
    ------
    ValueError
        Anything else, with the closest airframe suggested.
    """
    if spec in AIRFRAMES or Path(spec).suffix.lower() in (".json", ".toml") or Path(spec).is_file():
        return spec
    raise unknown_choice("airframe", spec, AIRFRAMES, also="or a JSON/TOML file")


def check_autopilot(name: str) -> str:
    """``name`` if it is one of :data:`AUTOPILOTS`.

    Raises
    ------
    ValueError
        Anything else, with the closest style suggested.
    """
    if not isinstance(name, str):
        raise ValueError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got {name!r}")
    if name not in AUTOPILOTS:
        raise unknown_choice("autopilot", name, AUTOPILOTS)
    return name


def parse_wind(spec: str) -> tuple[str, tuple[float, ...]]:
    """``none``, ``constant:N,E,D`` (m/s) or ``dryden:MEAN_M_S`` -> (kind, numbers).

    Raises
    ------
    ValueError
        Another form, non-finite numbers or a negative mean speed.
    """
    text = spec.strip() if isinstance(spec, str) else ""
    kind, _, rest = text.partition(":")
    try:
        nums = tuple(float(v) for v in rest.split(",")) if rest else ()
    except ValueError:
        nums = (math.nan,)
    ok = ((kind == "none" and not rest) or (kind == "constant" and len(nums) == 3)
          or (kind == "dryden" and len(nums) == 1 and nums[0] >= 0))
    if not ok or not all(math.isfinite(v) for v in nums):
        raise ValueError(f"wind must be 'none', 'constant:N,E,D' (m/s) or 'dryden:MEAN_M_S', got {spec!r}")
    return kind, nums


def make_plant(options: PlantOptions, vehicle: VehicleModel, alpha: AlphaSource, *, limits: Limits,
               process_noise: np.ndarray, rng: np.random.Generator, wind_rng: np.random.Generator) -> Plant:
    """The plant ``options`` ask for, stepped at ``vehicle.dt``.

    Parameters
    ----------
    options : PlantOptions
    vehicle : VehicleModel
        The linear plant's model; for the multirotor its ``dt`` is the control period.
    alpha : AlphaSource
    limits : Limits
    process_noise : (8,) ndarray
        Linear plant only (the multirotor has wind instead): per-state standard deviation per step.
    rng, wind_rng : numpy.random.Generator
        Generators of the process noise and of the turbulence.

    Raises
    ------
    MissingExtraError
        ``multirotor`` without rotorpy installed.
    ValueError
        A bad airframe, or process noise asked of the multirotor.
    """
    if options.kind == "linear":
        return LinearPlant(vehicle, alpha, limits=limits, process_noise=process_noise, rng=rng)
    if np.any(np.asarray(process_noise) > 0):
        raise ValueError("process noise applies to the linear plant; the multirotor has wind (--wind)")
    try:
        from ._multirotor import MultirotorPlant, load_airframe
    except ImportError:
        raise MissingExtraError(f"the multirotor plant needs rotorpy: {_SIM_HINT}") from None
    airframe = load_airframe(options.airframe, mass_scale=options.mass_scale, drag_scale=options.drag_scale,
                             motor_tau_scale=options.motor_tau_scale, thrust_scale=options.thrust_scale)
    return MultirotorPlant(airframe, dt=vehicle.dt, limits=limits, wind=options.wind, rng=wind_rng,
                           attitude_substeps=options.attitude_substeps, autopilot=options.autopilot)


def add_plant_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the plant options to a command line, in a group of their own.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        Gets ``--plant``, ``--airframe``, ``--mass-scale``, ``--drag-scale``, ``--motor-tau-scale``,
        ``--thrust-scale``, ``--wind`` and ``--autopilot``; read them back with
        :func:`plant_options_from_args`. A :class:`rrlqr.cli.OneLineParser` suggests the closest choice on
        a misspelt ``--plant`` or ``--autopilot``; :func:`check_airframe` does for ``--airframe``.
    """
    g = parser.add_argument_group("plant (what the mock vehicle flies)")
    g.add_argument("--plant", choices=PLANTS, default="linear",
                   help="linear: the uncertain model itself (default); multirotor: a rigid-body quadrotor "
                        "behind a PX4-style controller (extra 'sim')")
    g.add_argument("--airframe", default="px4-sih", metavar="NAME|FILE",
                   help=f"multirotor airframe: {', '.join(AIRFRAMES)} (default px4-sih) or a JSON/TOML "
                        "file of rotorpy parameters")
    for name, what in (("mass", "mass"), ("drag", "drag coefficients"), ("motor-tau", "motor time constant"),
                       ("thrust", "thrust coefficient")):
        g.add_argument(f"--{name}-scale", type=float, default=1.0, metavar="X",
                       help=f"multirotor: true {what} = nominal times X (dimensionless, default 1)")
    g.add_argument("--wind", default="none", metavar="SPEC",
                   help="multirotor: none | constant:N,E,D (m/s) | dryden:MEAN_M_S (seeded by --seed)")
    g.add_argument("--autopilot", choices=AUTOPILOTS, default="px4",
                   help="multirotor velocity loops: px4 (PX4's cascade, hover thrust feed-forward) or pid "
                        "(derivative on the error, the vertical integrator carries the weight)")


def plant_options_from_args(args: argparse.Namespace) -> PlantOptions:
    """The :class:`PlantOptions` of parsed arguments.

    Parameters
    ----------
    args : argparse.Namespace
        From a parser set up by :func:`add_plant_arguments`.

    Returns
    -------
    PlantOptions

    Raises
    ------
    ValueError
        A bad value (scale <= 0, wind form), or multirotor options with ``--plant linear``.
    """
    return PlantOptions(kind=args.plant, airframe=args.airframe, mass_scale=args.mass_scale,
                        drag_scale=args.drag_scale, motor_tau_scale=args.motor_tau_scale,
                        thrust_scale=args.thrust_scale, wind=args.wind, autopilot=args.autopilot)
