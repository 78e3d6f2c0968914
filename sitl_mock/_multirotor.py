"""The multirotor plant: rotorpy's rigid-body quadrotor behind a PX4-style or a plain PID controller.

Physics (extra ``sim``): the equations of :class:`rotorpy.vehicles.multirotor.Multirotor` with its
parameter sets (rotor thrust ``k_eta w^2``, yaw moments ``k_m w^2``, first-order motors ``tau_m``, parasitic
drag, rotor drag, translational lift and flapping when the airframe has them, wind as the air's velocity),
integrated by a fixed-step RK4 over each control period with the motor speeds solved exactly (the motor
command is constant over a period, so ``w(t) = w_c + (w_0 - w_c) exp(-t / tau_m)``). That is the same ODE
rotorpy's ``Multirotor.step`` hands to scipy's adaptive solver, at a fraction of the cost; a test checks the
derivative against rotorpy's own. rotorpy's world frame is taken as x north, y west, z up (body: forward,
left, up); everything here is reported in NED / FRD.

Controller, once per period ``dt``, PX4's multicopter position controller structure (``mc_pos_control``,
PX4 user guide, "Controller Diagrams") with PX4's default parameters (PX4 parameter reference, v1.14):

=====================  =====  =========================================================================
parameter              value  use
=====================  =====  =========================================================================
MPC_XY_P               0.95   horizontal position P gain, 1/s
MPC_Z_P                1.0    vertical position P gain, 1/s
MPC_XY_VEL_P_ACC       1.8    horizontal velocity P gain, (m/s^2)/(m/s)
MPC_XY_VEL_I_ACC       0.4    horizontal velocity I gain, 1/s^2
MPC_XY_VEL_D_ACC       0.2    horizontal velocity D gain, s^0
MPC_Z_VEL_P_ACC        4.0    vertical velocity P gain
MPC_Z_VEL_I_ACC        2.0    vertical velocity I gain
MPC_Z_VEL_D_ACC        0.0    vertical velocity D gain
MPC_VELD_LP            5.0    low-pass cut-off of the velocity derivative (D term), Hz
MPC_TILTMAX_AIR        45     tilt limit, degrees
MPC_THR_MIN            0.12   least collective thrust (normalized), lowered to half the hover thrust on
                              airframes that hover below it
MPC_THR_MAX            1.0    largest collective thrust
MPC_THR_XY_MARG        0.3    thrust kept for horizontal control when the vertical axis saturates
MC_ROLL_P, MC_PITCH_P  6.5    attitude P gain, 1/s (roll and pitch)
MC_YAW_P               2.8    yaw P gain toward an absolute yaw target, 1/s
=====================  =====  =========================================================================

The cascade: position P (axes with a target) plus velocity feed-forward -> velocity setpoint (mock limits,
climb limit) -> velocity PID with acceleration feed-forward -> acceleration setpoint -> thrust vector from
the hover thrust (``thr = hover (a / g - e_z)`` along NED) -> tilt limit -> vertical-priority thrust
saturation with MPC_THR_XY_MARG -> anti-windup (tracking, ``2 / P``, horizontally; integration stops when
the vertical thrust saturates) -> attitude setpoint from the thrust direction and the yaw setpoint
(integrated yaw rate, or MC_YAW_P toward an absolute yaw) -> attitude tracking with yaw-rate feed-forward,
``w_dot = -kp e_R - kd (w - w_d)`` (rotorpy's geometric law at the attitude level, PX4's MC_ROLL_P as the
ratio ``kp / kd``; on yaw a quarter of that ``kd`` and MC_YAW_P), moments -> rotorpy's allocation, the
yaw moment reduced first when a rotor would leave its range (as PX4's control allocation gives up yaw
first) -> rotor speed commands, clipped at the rotor limits (counted as saturation). The controller knows
the *nominal* airframe (hover thrust, allocation); the ``*_scale`` options change the true one only, so a
heavier or weaker vehicle is what PX4's integrators, not the model, must absorb.

Autopilot style ``pid`` (``--autopilot pid``; the default ``px4`` is the cascade above): an autopilot of
another make, as independently written quadrotor simulators have it. The same position P loop, velocity
setpoint limits, yaw, attitude loop, allocation and rigid body, but in front of the attitude loop

* per horizontal axis (north, east) a velocity PID on the error with the derivative acting on the *error*
  (low-passed at ``D_LP``), so that every setpoint step kicks the commanded tilt to its limit; its output,
  an acceleration ``a`` plus the acceleration feed-forward, gives the thrust direction along
  ``(a_n, a_e, -g)`` (tilt ``atan(|a| / g)``), limited to 0.4 rad as a whole (the direction kept);
* vertically a PID on the climb-rate error, derivative on the error too, whose output is the specific
  thrust (m/s^2, up) and whose integrator carries the weight: no hover thrust feed-forward and no
  ``1 / cos(tilt)`` compensation (the fast vertical loop makes up for the tilt). The gains are in
  acceleration units and the nominal thrust-to-weight ratio turns the output into collective thrust (a
  gain schedule, not a feed-forward: at zero error and an empty integrator the thrust is the least one);
* anti-windup by conditional integration: horizontally no integration further into the tilt limit,
  vertically none further into either thrust limit, and the vertical integrator kept between the specific
  thrusts of those limits. Disarmed (no setpoint) the controller is reset, the vertical integrator to the
  least thrust (motors idling on the ground): on take-off the P term lifts the vehicle off at once and the
  integrator fills up to the weight during the climb.

=====================  ==============  ================================================================
gain (``PID_GAINS``)   value           use
=====================  ==============  ================================================================
XY_P, XY_I, XY_D       1.4, 0.65, 0.2  horizontal velocity PID: (m/s^2)/(m/s), 1/s^2, dimensionless
Z_P, Z_I, Z_D          25, 25, 0.1     vertical velocity PID, the same units, on the specific thrust
D_LP                   5.0             low-pass cut-off of the error derivative, Hz
TILT_MAX               0.4             tilt limit, rad
=====================  ==============  ================================================================

The horizontal gains were chosen so that on ``px4-sih`` a 1 m/s north step (from a hover at 2 m, at the
plant interface) shows what such a simulator showed (90 % rise 1.12 s, 16.5 % over at 2.7 s, gain 1):
measured 90 % rise 1.11 s, peak 17.0 % over at 2.69 s, 63 % at 0.65 s, static gain 1.000, the commanded tilt
at 0.4 rad in the first period (the attitude loop smooths the kick: the body tilts 0.20 rad at most; the
rotors saturate for the first 0.1 s). The ``px4`` style on the same step: 90 % rise 1.07 s, peak 10.0 % over
at 2.73 s (PX4's velocity integrator), tilt command 0.18 rad at most. A 1 m/s climb step: 63 % at 0.11 s,
90 % at 0.15 s, 13 % over at 0.21 s for ``pid``, against 0.25 s, 0.41 s and 9 % at 1.03 s for ``px4``;
px4-sih's 50 ms motor time constant keeps the vertical loop from being much faster.
``tests/sitl_mock/test_sitl_multirotor.py`` prints these figures (``pytest -s``).

Wind (``--wind``): ``none``; ``constant:N,E,D`` (m/s, rotorpy's ``ConstantWind``); ``dryden:MEAN`` a mean
wind of MEAN m/s toward north with Dryden turbulence (MIL-F-8785C low-altitude forms at 2 m: length scales
``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2`` with h in feet, intensities ``sigma_w = 0.1 W``,
``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4``), from shaping filters discretized exactly and
driven by a seeded generator. (rotorpy's own ``DrydenGust`` imports torch and draws from numpy's global
generator, so it is not used.)

Changes in flight (``--change T:KEY=VALUE``, :mod:`sitl_mock._changes`): from ``T`` s after the first
arming the true airframe's ``mass_scale``, ``thrust_scale``, ``drag_scale`` or ``motor_tau_scale``
(relative to the nominal airframe) or the ``wind`` become the values given, at the start of the first step
at or after ``T``; the controller keeps the nominal airframe, as a real autopilot would.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rotorpy.vehicles.multirotor import Multirotor  # the 'sim' extra (imported only for this plant)
from rotorpy.wind.default_winds import ConstantWind

from rrlqr import read_mapping

from ._changes import ChangeSchedule, VehicleChange, check_changes
from ._plant import PlantSetpoint, StepResult, resting_on_ground, wrap_angle
from ._plant_options import AIRFRAMES, AUTOPILOTS, check_airframe, check_autopilot, parse_wind

__all__ = ["AIRFRAMES", "AUTOPILOTS", "Airframe", "DrydenWind", "MultirotorPlant", "load_airframe"]

#: PX4 defaults (PX4 parameter reference, v1.14; see the module documentation).
PX4_DEFAULTS: dict[str, float] = {
    "MPC_XY_P": 0.95, "MPC_Z_P": 1.0,
    "MPC_XY_VEL_P_ACC": 1.8, "MPC_XY_VEL_I_ACC": 0.4, "MPC_XY_VEL_D_ACC": 0.2,
    "MPC_Z_VEL_P_ACC": 4.0, "MPC_Z_VEL_I_ACC": 2.0, "MPC_Z_VEL_D_ACC": 0.0,
    "MPC_VELD_LP": 5.0, "MPC_TILTMAX_AIR": 45.0, "MPC_THR_MIN": 0.12, "MPC_THR_MAX": 1.0,
    "MPC_THR_XY_MARG": 0.3, "MC_ROLL_P": 6.5, "MC_YAW_P": 2.8,
}
_ONE_G = 9.80665  # PX4's CONSTANTS_ONE_G, m/s^2
_FT_PER_M = 3.281
_DRYDEN_ALTITUDE_M = 2.0
_GROUND_FRICTION = 0.3  # share of the horizontal velocity lost per 10 ms on the ground (rotorpy's default)
_YAW_SP_LEAD_RAD = 0.5  # how far the yaw setpoint may run ahead of the yaw
_STATE_BOUND = 1e6
_ATTITUDE_PERIOD_S = 0.01  # longest attitude-loop period
_ACC_FF_MAX = 2.0 * 9.80665  # acceleration feed-forward beyond 2 g per axis is clipped, m/s^2

#: Gains of the ``pid`` autopilot style (see the module documentation). Accelerations in m/s^2, velocities
#: in m/s: P in 1/s, I in 1/s^2, D dimensionless; the vertical ones act on the specific thrust.
PID_GAINS: dict[str, float] = {
    "XY_P": 1.4, "XY_I": 0.65, "XY_D": 0.2, "Z_P": 25.0, "Z_I": 25.0, "Z_D": 0.1,
    "D_LP": 5.0,  # low-pass cut-off of the error derivative, Hz
    "TILT_MAX": 0.4,  # tilt limit, rad
}

_REQUIRED = ("mass", "Ixx", "Iyy", "Izz", "num_rotors", "rotor_pos", "rotor_directions", "k_eta", "k_m",
             "tau_m", "rotor_speed_min", "rotor_speed_max")


def _presets() -> dict[str, dict[str, Any]]:
    from rotorpy.vehicles.crazyflie_params import quad_params as crazyflie
    from rotorpy.vehicles.hummingbird_params import quad_params as hummingbird
    from rotorpy.vehicles.px4_sihsim_quadx_params import quad_params as px4_sih

    # px4-sih sets no attitude gains; rotorpy's defaults saturate its rotors. Rate-loop gain 40 1/s with
    # PX4's MC_ROLL_P as the angle gain: kp = 6.5 * 40.
    sih = dict(px4_sih, kd_att=40.0, kp_att=PX4_DEFAULTS["MC_ROLL_P"] * 40.0)
    return {"px4-sih": sih, "hummingbird": dict(hummingbird), "crazyflie": dict(crazyflie)}


#: The factors of :func:`load_airframe` on the nominal parameters, all 1 (the true airframe is the nominal).
NOMINAL_SCALES: dict[str, float] = {"mass_scale": 1.0, "drag_scale": 1.0, "motor_tau_scale": 1.0,
                                    "thrust_scale": 1.0}


@dataclass(frozen=True, eq=False)
class Airframe:
    """A multirotor's parameters in rotorpy's form, nominal (what the controller knows) and true (flown).

    Attributes
    ----------
    name : str
    nominal, true : dict
        rotorpy ``quad_params`` dictionaries (SI units; rotorpy's body frame).
    scales : dict of str to float
        The factors that make ``true`` of ``nominal`` (the keywords of :func:`load_airframe`, dimensionless).
    """

    name: str
    nominal: dict[str, Any]
    true: dict[str, Any]
    scales: dict[str, float] = field(default_factory=lambda: dict(NOMINAL_SCALES))

    def rescaled(self, **scales: float) -> Airframe:
        """The same nominal airframe with other factors for the true one (those not given are kept).

        The factors replace the current ones, relative to the nominal parameters: ``mass_scale=0.7`` is a
        true mass of 0.7 times the nominal, whatever it was.

        Parameters
        ----------
        **scales : float
            ``mass_scale``, ``drag_scale``, ``motor_tau_scale``, ``thrust_scale`` (> 0), as for
            :func:`load_airframe`.
        """
        unknown = set(scales) - set(NOMINAL_SCALES)
        if unknown:
            raise ValueError(f"unknown airframe scale {', '.join(sorted(unknown))} (choose among "
                             f"{', '.join(NOMINAL_SCALES)})")
        new = {**self.scales, **scales}
        return Airframe(self.name, self.nominal, _scaled(self.nominal, **new), new)


def _read_airframe_file(path: Path) -> dict[str, Any]:
    presets = _presets()
    data = read_mapping(path, what="airframe file", known=sorted({"base"}.union(*presets.values())))
    base = data.pop("base", None)
    if base is not None and base not in presets:
        raise ValueError(f"airframe file {path}: base must be one of {', '.join(AIRFRAMES)}, got {base!r}")
    params = dict(presets[base]) if base is not None else {}
    params.update(data)
    missing = [k for k in _REQUIRED if k not in params]
    if missing:
        raise ValueError(f"airframe file {path} lacks {', '.join(missing)} (or a 'base' airframe)")
    try:
        params["rotor_pos"] = {k: np.asarray(v, dtype=float).reshape(3)
                               for k, v in params["rotor_pos"].items()}
        params["rotor_directions"] = np.asarray(params["rotor_directions"], dtype=float).reshape(-1)
    except (AttributeError, TypeError, ValueError):
        raise ValueError(f"airframe file {path}: rotor_pos must map names to [x, y, z] (m) and "
                         "rotor_directions be a list of +1/-1") from None
    return params


def load_airframe(spec: str, *, mass_scale: float = 1.0, drag_scale: float = 1.0,
                  motor_tau_scale: float = 1.0, thrust_scale: float = 1.0) -> Airframe:
    """A built-in airframe or a parameter file, and its scaled true twin.

    Parameters
    ----------
    spec : str
        ``"px4-sih"``, ``"hummingbird"``, ``"crazyflie"`` or a JSON/TOML file of rotorpy parameters (keys as
        in rotorpy's ``quad_params``; ``base`` names a built-in whose values the file overrides).
    mass_scale : float
        True mass = nominal mass times this (the payload; inertia unchanged).
    drag_scale : float
        Multiplies the parasitic drag ``c_D*`` and the rotor drag ``k_d``, ``k_z``.
    motor_tau_scale : float
        Multiplies the motor time constant ``tau_m``.
    thrust_scale : float
        Multiplies the thrust coefficient ``k_eta`` (weaker or stronger propellers).

    Returns
    -------
    Airframe

    Raises
    ------
    ValueError
        Unknown name, unreadable or incomplete file, or bad values.
    """
    check_airframe(spec)  # a built-in name or a file, else the closest name
    presets = _presets()
    params = dict(presets[spec]) if spec in presets else _read_airframe_file(Path(spec))
    for key in ("mass", "Ixx", "Iyy", "Izz", "k_eta", "k_m", "tau_m", "rotor_speed_max"):
        v = params[key]
        if not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
            raise ValueError(f"airframe {spec}: {key} must be a number > 0, got {v!r}")
    if int(params["num_rotors"]) != len(params["rotor_pos"]) or \
            len(params["rotor_directions"]) != len(params["rotor_pos"]):
        raise ValueError(f"airframe {spec}: num_rotors, rotor_pos and rotor_directions disagree")
    if int(params["num_rotors"]) != 4:
        raise ValueError(f"airframe {spec}: rotorpy's allocation needs 4 rotors, got {params['num_rotors']}")
    scales = {"mass_scale": mass_scale, "drag_scale": drag_scale, "motor_tau_scale": motor_tau_scale,
              "thrust_scale": thrust_scale}
    name = spec if spec in presets else Path(spec).stem
    return Airframe(name, params, _scaled(params, **scales), scales)


def _scaled(params: dict[str, Any], *, mass_scale: float, drag_scale: float, motor_tau_scale: float,
            thrust_scale: float) -> dict[str, Any]:
    """The true parameters: ``params`` (nominal) with the factors of :func:`load_airframe` applied."""
    true = dict(params)
    true["mass"] = params["mass"] * mass_scale
    for key in ("c_Dx", "c_Dy", "c_Dz", "k_d", "k_z"):
        true[key] = params.get(key, 0.0) * drag_scale
    true["tau_m"] = params["tau_m"] * motor_tau_scale
    true["k_eta"] = params["k_eta"] * thrust_scale
    return true


def _dot(a: list[float], b: list[float]) -> float:
    """``sum_i a_i b_i`` of two short lists of numbers, in order."""
    return sum(x * y for x, y in zip(a, b, strict=True))


class DrydenWind:
    """Dryden turbulence about a mean wind, MIL-F-8785C low-altitude forms (see the module documentation).

    Each axis is a shaping filter driven by white noise, discretized exactly at ``dt`` (zero-order hold of
    the noise over a step) and scaled so that its stationary standard deviation is the spec's intensity.

    Parameters
    ----------
    mean_ned_m_s : (3,) array_like
        Mean wind (the air's velocity), NED, m/s.
    dt : float
        Step, s.
    rng : numpy.random.Generator
    altitude_m : float
        Height the length scales and intensities are computed for, m.
    """

    def __init__(self, mean_ned_m_s: Any, dt: float, rng: np.random.Generator, *,
                 altitude_m: float = _DRYDEN_ALTITUDE_M) -> None:
        from scipy.linalg import expm, solve_discrete_lyapunov

        self.mean = np.asarray(mean_ned_m_s, dtype=float).reshape(3)
        self._rng = rng
        w20 = float(np.linalg.norm(self.mean))
        h_ft = altitude_m * _FT_PER_M
        f = 0.177 + 0.000823 * h_ft
        L_w = altitude_m
        L_uv = (h_ft / f**1.2) / _FT_PER_M
        sigma_w = 0.1 * w20
        sigma_uv = sigma_w / f**0.4
        self.sigma = np.array([sigma_uv, sigma_uv, sigma_w])
        V = max(w20, 1.0)  # airspeed through the turbulence, m/s
        self._filters = []
        for axis, (L, sigma) in enumerate(((L_uv, sigma_uv), (L_uv, sigma_uv), (L_w, sigma_w))):
            tau = L / V
            if axis == 0:  # longitudinal: first order
                A, B, C = np.array([[-1.0 / tau]]), np.array([[1.0]]), np.array([[1.0]])
            else:  # lateral and vertical: (1 + sqrt(3) tau s) / (1 + tau s)^2
                A = np.array([[0.0, 1.0], [-1.0 / tau**2, -2.0 / tau]])
                B = np.array([[0.0], [1.0]])
                C = np.array([[1.0 / tau**2, math.sqrt(3.0) / tau]])
            n = A.shape[0]
            M = expm(np.block([[-A, B @ B.T], [np.zeros((n, n)), A.T]]) * dt)  # Van Loan
            Ad = M[n:, n:].T
            Qd = Ad @ M[:n, n:]
            Qd = 0.5 * (Qd + Qd.T)
            P = solve_discrete_lyapunov(Ad, Qd)
            var = float((C @ P @ C.T)[0, 0])
            scale = sigma / math.sqrt(var) if var > 0 and sigma > 0 else 0.0
            Lq = np.linalg.cholesky(Qd + 1e-300 * np.eye(n))
            x0 = np.linalg.cholesky(P + 1e-300 * np.eye(n)) @ rng.standard_normal(n)  # stationary start
            self._filters.append([Ad.tolist(), Lq.tolist(), (C[0] * scale).tolist(), x0.tolist()])
        self._size = sum(len(f[3]) for f in self._filters)
        self._mean = self.mean.tolist()

    def update(self) -> np.ndarray:
        """The wind for the next step, NED, m/s (3,)."""
        # one draw for the three filters (the generator's stream is the same as one draw per filter), and
        # their one- and two-state products as plain numbers
        z = self._rng.standard_normal(self._size).tolist()
        j, wind = 0, []
        for mean, filt in zip(self._mean, self._filters, strict=True):
            Ad, Lq, c, x = filt
            w = z[j:j + len(x)]
            j += len(x)
            x = [_dot(row, x) + _dot(lrow, w) for row, lrow in zip(Ad, Lq, strict=True)]
            filt[3] = x
            wind.append(mean + _dot(c, x))
        return np.array(wind)


def _ned(v: np.ndarray) -> np.ndarray:
    """rotorpy's world (x north, y west, z up) <-> NED, and body FLU <-> FRD (the same flip)."""
    return np.array([v[0], -v[1], -v[2]])


def _R_from_q(x: float, y: float, z: float, w: float) -> tuple[float, ...]:
    """Rotation matrix (row-major 9-tuple) of the unit quaternion [x, y, z, w], body to world."""
    return (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w),
            2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w),
            2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y))


class _RigidBody:
    """rotorpy's multirotor equations in plain floats (the hot path), state ``[x, v, q, w]`` (13,)."""

    def __init__(self, params: dict[str, Any], *, aero: bool = True) -> None:
        vehicle = Multirotor(params, aero=aero, enable_ground=False)
        self.vehicle = vehicle
        self.mass = float(vehicle.mass)
        self.g = float(vehicle.g)
        self.I = vehicle.inertia.astype(float)
        self.I_inv = vehicle.inv_inertia.astype(float)
        self._I = tuple(float(v) for v in self.I.ravel())
        self._Ii = tuple(float(v) for v in self.I_inv.ravel())
        self.rotors = [tuple(float(c) for c in r) for r in vehicle.rotor_geometry]
        self.dirs = [float(d) for d in vehicle.rotor_dir]
        self.k_eta, self.k_m = float(vehicle.k_eta), float(vehicle.k_m)
        self.k_d, self.k_z, self.k_h = float(vehicle.k_d), float(vehicle.k_z), float(vehicle.k_h)
        self.k_flap = float(vehicle.k_flap)
        self.cD = (float(vehicle.c_Dx), float(vehicle.c_Dy), float(vehicle.c_Dz))
        self.aero = bool(aero)
        self.tau_m = float(vehicle.tau_m)
        self.w_min, self.w_max = float(vehicle.rotor_speed_min), float(vehicle.rotor_speed_max)

    def deriv(self, s: list[float], rotor: list[float], wind: tuple[float, float, float],
              ground: bool) -> list[float]:
        """Time derivative of ``s`` (13,) at rotor speeds ``rotor`` (rad/s) and ``wind`` (rotorpy world)."""
        _, _, _, vx, vy, vz, qx, qy, qz, qw, wx, wy, wz = s
        R = _R_from_q(qx, qy, qz, qw)
        ax, ay, az = vx - wind[0], vy - wind[1], vz - wind[2]
        bx = R[0] * ax + R[3] * ay + R[6] * az  # body airspeed R^T (v - wind)
        by = R[1] * ax + R[4] * ay + R[7] * az
        bz = R[2] * ax + R[5] * ay + R[8] * az
        fx = fy = fz = mx = my = mz = 0.0
        aero, k_eta, k_m, k_d, k_z, k_h, k_flap = (self.aero, self.k_eta, self.k_m, self.k_d, self.k_z,
                                                   self.k_h, self.k_flap)
        for (rx, ry, rz), d, om in zip(self.rotors, self.dirs, rotor, strict=True):
            om2 = om * om
            t = k_eta * om2
            hx = hy = hz = 0.0
            if aero:
                lx = bx + wy * rz - wz * ry
                ly = by + wz * rx - wx * rz
                lz = bz + wx * ry - wy * rx
                hx, hy, hz = -om * k_d * lx, -om * k_d * ly, -om * k_z * lz
                t += k_h * (lx * lx + ly * ly)
                mx += -k_flap * om * ly
                my += k_flap * om * lx
            Fx, Fy, Fz = hx, hy, t + hz
            fx += Fx
            fy += Fy
            fz += Fz
            mx += ry * Fz - rz * Fy
            my += rz * Fx - rx * Fz
            mz += rx * Fy - ry * Fx + d * k_m * om2
        if aero:
            sp = math.sqrt(bx * bx + by * by + bz * bz)
            fx -= sp * self.cD[0] * bx
            fy -= sp * self.cD[1] * by
            fz -= sp * self.cD[2] * bz
        Fwx = R[0] * fx + R[1] * fy + R[2] * fz
        Fwy = R[3] * fx + R[4] * fy + R[5] * fz
        Fwz = R[6] * fx + R[7] * fy + R[8] * fz - self.mass * self.g
        if ground and Fwz < 0.0:
            Fwz = 0.0  # the ground's normal force
        m = self.mass
        Iv = self._I
        hx_ = Iv[0] * wx + Iv[1] * wy + Iv[2] * wz
        hy_ = Iv[3] * wx + Iv[4] * wy + Iv[5] * wz
        hz_ = Iv[6] * wx + Iv[7] * wy + Iv[8] * wz
        tx = mx - (wy * hz_ - wz * hy_)
        ty = my - (wz * hx_ - wx * hz_)
        tz = mz - (wx * hy_ - wy * hx_)
        Ii = self._Ii
        return [vx, vy, vz, Fwx / m, Fwy / m, Fwz / m,
                0.5 * (qw * wx - qz * wy + qy * wz), 0.5 * (qz * wx + qw * wy - qx * wz),
                0.5 * (-qy * wx + qx * wy + qw * wz), 0.5 * (-qx * wx - qy * wy - qz * wz),
                Ii[0] * tx + Ii[1] * ty + Ii[2] * tz, Ii[3] * tx + Ii[4] * ty + Ii[5] * tz,
                Ii[6] * tx + Ii[7] * ty + Ii[8] * tz]

    def rk4(self, s: list[float], rotor0: list[float], rotor_cmd: list[float],
            wind: tuple[float, float, float], h: float, ground: bool) -> tuple[list[float], list[float]]:
        """One RK4 step of ``h`` s with the motors' exact first-order response; (state, rotor speeds)."""
        tau = self.tau_m
        e_half, e_full = math.exp(-0.5 * h / tau), math.exp(-h / tau)
        r_half = [c + (r - c) * e_half for r, c in zip(rotor0, rotor_cmd, strict=True)]
        r_full = [c + (r - c) * e_full for r, c in zip(rotor0, rotor_cmd, strict=True)]
        k1 = self.deriv(s, rotor0, wind, ground)
        k2 = self.deriv([a + 0.5 * h * b for a, b in zip(s, k1, strict=True)], r_half, wind, ground)
        k3 = self.deriv([a + 0.5 * h * b for a, b in zip(s, k2, strict=True)], r_half, wind, ground)
        k4 = self.deriv([a + h * b for a, b in zip(s, k3, strict=True)], r_full, wind, ground)
        h6 = h / 6.0
        out = [a + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4,
                                                                                   strict=True)]
        n = math.sqrt(out[6] ** 2 + out[7] ** 2 + out[8] ** 2 + out[9] ** 2)
        out[6:10] = [c / n for c in out[6:10]]
        return out, r_full


class MultirotorPlant:
    """rotorpy's rigid-body multirotor behind PX4's cascade or the ``pid`` style (see the module docs).

    Parameters
    ----------
    airframe : Airframe
        Nominal (controller) and true (physics) parameters.
    dt : float
        Control period, s (the state machine's step).
    limits : Limits
        Velocity and yaw-rate limits of the velocity setpoint.
    wind : str
        ``none``, ``constant:N,E,D`` or ``dryden:MEAN_M_S`` (see :func:`parse_wind`).
    rng : numpy.random.Generator
        Generator of the turbulence.
    aero : bool
        Aerodynamic terms of the rigid body (drag, rotor drag, lift, flapping).
    attitude_substeps : int
        Attitude-loop evaluations per period (each with its own RK4 step); at least enough for a 100 Hz
        attitude loop.
    autopilot : {"px4", "pid"}
        The velocity loops in front of the attitude loop: PX4's (default) or the ``pid`` style (see the
        module documentation).
    changes : sequence of VehicleChange or str
        Changes of the true vehicle in flight (``--change``; :mod:`sitl_mock._changes`): from ``T`` s after
        the first arming (the plant's steps times ``dt``) the true airframe gets the ``*_scale`` factors
        given (relative to the nominal airframe, :meth:`Airframe.rescaled`) and the wind the ``wind`` spec
        given; the controller keeps the nominal airframe.

    Attributes
    ----------
    saturated_steps : int
        Steps in which a rotor command was clipped at the rotor speed limits.
    airframe : Airframe
        The nominal airframe and the true one flown now (after the changes applied so far).
    """

    kind = "multirotor"

    def __init__(self, airframe: Airframe, *, dt: float, limits: Any, wind: str = "none",
                 rng: np.random.Generator | None = None, aero: bool = True,
                 attitude_substeps: int = 1, autopilot: str = "px4",
                 changes: Sequence[VehicleChange | str] = ()) -> None:
        self.autopilot = check_autopilot(autopilot)
        self.airframe = airframe
        self.dt = float(dt)
        self.limits = limits
        self._schedule = ChangeSchedule(check_changes(changes, self.kind))
        self.body = _RigidBody(airframe.true, aero=aero)
        nominal = Multirotor(airframe.nominal, aero=aero, enable_ground=False)
        self._k_eta_nom = float(nominal.k_eta)
        self._I_nom_t = tuple(float(v) for v in nominal.inertia.ravel())
        self._alloc = [tuple(float(v) for v in row) for row in nominal.TM_to_f]
        n_rot = int(nominal.num_rotors)
        self._thrust_max_n = n_rot * self._k_eta_nom * float(nominal.rotor_speed_max) ** 2
        self.hover_thrust = float(nominal.mass) * _ONE_G / self._thrust_max_n
        if self.hover_thrust >= PX4_DEFAULTS["MPC_THR_MAX"]:
            raise ValueError(f"airframe {airframe.name} cannot hover (hover thrust {self.hover_thrust:.2f})")
        p = PX4_DEFAULTS
        self.thr_min = min(p["MPC_THR_MIN"], 0.5 * self.hover_thrust)
        self.thr_max = p["MPC_THR_MAX"]
        self.kp_att = float(airframe.nominal.get("kp_att", 3000.0))
        self.kd_att = float(airframe.nominal.get("kd_att", 360.0))
        # Yaw: a rate loop a quarter as fast as roll and pitch (a quadrotor's yaw authority, from rotor drag
        # torque, is a small fraction of its roll authority), PX4's MC_YAW_P as the angle gain.
        self.kd_yaw = 0.25 * self.kd_att
        self.kp_yaw = p["MC_YAW_P"] * self.kd_yaw
        self._gain_pos = (float(p["MPC_XY_P"]), float(p["MPC_XY_P"]), float(p["MPC_Z_P"]))
        self._gain_vel_p = (p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_P_ACC"], p["MPC_Z_VEL_P_ACC"])
        self._gain_vel_i = (p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_Z_VEL_I_ACC"])
        self._gain_vel_d = (p["MPC_XY_VEL_D_ACC"], p["MPC_XY_VEL_D_ACC"], p["MPC_Z_VEL_D_ACC"])
        self._tilt_max = math.radians(p["MPC_TILTMAX_AIR"])
        self._veld_alpha = 1.0 - math.exp(-2.0 * math.pi * p["MPC_VELD_LP"] * self.dt)
        g = PID_GAINS
        self._pid_alpha = 1.0 - math.exp(-2.0 * math.pi * g["D_LP"] * self.dt)
        # the vertical loop's output, the specific thrust (m/s^2, up), between what the thrust limits give
        self._pid_acc_min = self.thr_min * _ONE_G / self.hover_thrust
        self._pid_acc_max = self.thr_max * _ONE_G / self.hover_thrust
        if not isinstance(attitude_substeps, int) or attitude_substeps < 1:
            raise ValueError(f"attitude_substeps must be an integer >= 1, got {attitude_substeps!r}")
        # the attitude loop runs at 100 Hz or faster whatever the control period
        self.substeps = max(attitude_substeps, math.ceil(self.dt / _ATTITUDE_PERIOD_S - 1e-9))
        self._wind_rng = rng if rng is not None else np.random.default_rng(0)
        self._set_wind(wind)
        # rigid body: on the ground, level, yaw 0, motors at rest
        self._s = [0.0] * 9 + [1.0] + [0.0] * 3
        self._rotor = [0.0] * n_rot
        self._contact = True
        self.saturated_steps = 0
        self.state = np.zeros(8)
        self.accel_ned = np.zeros(3)
        self.alpha = np.zeros(0)
        self.applied = np.zeros(4)
        self.u = np.zeros(n_rot)
        self.thrust_sp = np.zeros(3)
        self._reset_controller()
        self._publish(np.zeros(3))

    def _set_wind(self, spec: str) -> None:
        """Blow ``spec`` (``none``, ``constant:N,E,D``, ``dryden:MEAN_M_S``) from now on."""
        kind, nums = parse_wind(spec)
        self.wind_kind = kind
        self._wind_const = np.zeros(3)
        self._dryden: DrydenWind | None = None
        if kind == "constant":
            w = ConstantWind(*_ned(np.asarray(nums)))  # rotorpy's world frame
            self._wind_const = _ned(np.asarray(w.update(0.0, np.zeros(3)), dtype=float))
        elif kind == "dryden":
            self._dryden = DrydenWind((nums[0], 0.0, 0.0), self.dt, self._wind_rng)
        self.wind_ned = self._wind_const.copy()

    # --- changes in flight ------------------------------------------------------------------------------
    @property
    def applied_changes(self) -> list[tuple[float, dict[str, Any]]]:
        """The changes applied so far: (s after the first arming, at the start of the step it took effect
        in; its values) per change, in order."""
        return self._schedule.applied

    def _apply(self, change: VehicleChange) -> None:
        values = change.values
        scales = {k: float(v) for k, v in values.items() if k in NOMINAL_SCALES}  # the rest: wind
        if scales:  # the true rigid body changes; the controller's nominal one does not
            self.airframe = self.airframe.rescaled(**scales)
            self.body = _RigidBody(self.airframe.true, aero=self.body.aero)
        if "wind" in values:
            self._set_wind(str(values["wind"]))

    # --- controller -----------------------------------------------------------------------------------
    def _reset_controller(self) -> None:
        self._vel_int = [0.0, 0.0, 0.0]
        self._vel_dot = [0.0, 0.0, 0.0]
        # pid style: the vertical integrator starts at the least thrust (idle on the ground); no error yet
        self._pid_int = [0.0, 0.0, self._pid_acc_min]
        self._pid_err: list[float] | None = None
        self._pid_der = [0.0, 0.0, 0.0]
        self._yaw_sp = float(self.state[7])

    def _velocity_setpoint(self, sp: PlantSetpoint) -> tuple[list[float], float]:
        # plain numbers, element by element: the vector form's arithmetic in a fraction of its time
        vel = sp.velocity_toward(self.state[4:7].tolist(), self._gain_pos)
        if math.isnan(sp.yaw_rad):
            rate = sp.yaw_rate_rad_s
        else:
            rate = sp.yaw_rate_rad_s + PX4_DEFAULTS["MC_YAW_P"] * wrap_angle(sp.yaw_rad - self._yaw_sp)
        *vel, rate = self.limits.clamp_values([*vel, rate])
        return vel, rate

    def _thrust_vector(self, vel_sp: np.ndarray, acc_ff: np.ndarray) -> tuple[float, float, float]:
        """PX4's velocity PID -> acceleration -> thrust vector (normalized, NED), with anti-windup."""
        st, vi, vd = self.state, self._vel_int, self._vel_dot
        kp, ki, kd = self._gain_vel_p, self._gain_vel_i, self._gain_vel_d
        err = [float(vel_sp[i]) - float(st[i]) for i in range(3)]
        acc = [float(acc_ff[i]) + kp[i] * err[i] + vi[i] - kd[i] * vd[i] for i in range(3)]
        # acceleration -> thrust (PX4 PositionControl::_accelerationControl)
        bx, by, bz = -acc[0], -acc[1], _ONE_G
        n = math.sqrt(bx * bx + by * by + bz * bz)
        bx, by, bz = bx / n, by / n, bz / n
        if math.acos(max(-1.0, min(1.0, bz))) > self._tilt_max:
            hz = math.hypot(bx, by)
            st_, ct_ = math.sin(self._tilt_max), math.cos(self._tilt_max)
            bx, by, bz = bx / hz * st_, by / hz * st_, ct_
        hover = self.hover_thrust
        collective = (acc[2] * (hover / _ONE_G) - hover) / bz
        collective = min(collective, -self.thr_min)
        tx, ty, tz = bx * collective, by * collective, bz * collective  # up (negative down) for thrust
        # vertical priority with a horizontal margin (PX4 PositionControl::_velocityControl)
        thr_xy = math.hypot(tx, ty)
        margin = min(thr_xy, PX4_DEFAULTS["MPC_THR_XY_MARG"])
        thr_z_max = math.sqrt(max(self.thr_max**2 - margin**2, 0.0))
        tz = max(tz, -thr_z_max)
        thr_xy_max = math.sqrt(max(self.thr_max**2 - tz * tz, 0.0))
        if thr_xy > thr_xy_max:
            tx, ty = tx * thr_xy_max / thr_xy, ty * thr_xy_max / thr_xy
        # anti-windup: tracking horizontally (Rundqwist), conditional integration vertically
        px, py = tx * (_ONE_G / hover), ty * (_ONE_G / hover)  # acceleration the thrust produces
        if acc[0] * acc[0] + acc[1] * acc[1] > px * px + py * py:
            arw = 2.0 / kp[0]
            err[0] -= arw * (acc[0] - px)
            err[1] -= arw * (acc[1] - py)
        if (tz >= -self.thr_min and err[2] >= 0.0) or (tz <= -thr_z_max and err[2] <= 0.0):
            err[2] = 0.0
        for i in range(3):
            vi[i] += ki[i] * err[i] * self.dt
        vi[2] = max(min(vi[2], _ONE_G), -_ONE_G)
        return tx, ty, tz

    def _thrust_vector_pid(self, vel_sp: np.ndarray, acc_ff: np.ndarray) -> tuple[float, float, float]:
        """The ``pid`` style: velocity PIDs with the derivative on the error -> tilt (limited) and collective
        thrust from the vertical PID alone, no hover feed-forward; conditional integration."""
        g, st = PID_GAINS, self.state
        err = [float(vel_sp[i]) - float(st[i]) for i in range(3)]
        prev = self._pid_err if self._pid_err is not None else err
        der, integ, a = self._pid_der, self._pid_int, self._pid_alpha
        for i in range(3):
            der[i] += a * ((err[i] - prev[i]) / self.dt - der[i])
        self._pid_err = err
        acc = [float(acc_ff[i]) + g["XY_P"] * err[i] + integ[i] + g["XY_D"] * der[i] for i in range(2)]
        # specific thrust, up: the integrator carries the weight
        spec = -float(acc_ff[2]) - g["Z_P"] * err[2] + integ[2] - g["Z_D"] * der[2]
        bx, by, bz = -acc[0], -acc[1], _ONE_G
        n = math.sqrt(bx * bx + by * by + bz * bz)
        bx, by, bz = bx / n, by / n, bz / n
        limited = math.acos(max(-1.0, min(1.0, bz))) > g["TILT_MAX"]
        if limited:
            hz = math.hypot(bx, by)
            s_, c_ = math.sin(g["TILT_MAX"]), math.cos(g["TILT_MAX"])
            bx, by, bz = bx / hz * s_, by / hz * s_, c_
        collective = min(max(spec * (self.hover_thrust / _ONE_G), self.thr_min), self.thr_max)
        for i in range(2):  # no integration further into the tilt limit
            if not (limited and err[i] * acc[i] > 0.0):
                integ[i] += g["XY_I"] * err[i] * self.dt
        up = -err[2]
        if not ((collective >= self.thr_max and up > 0.0) or (collective <= self.thr_min and up < 0.0)):
            integ[2] = min(max(integ[2] + g["Z_I"] * up * self.dt, self._pid_acc_min), self._pid_acc_max)
        return -bx * collective, -by * collective, -bz * collective  # along -b (NED, up is negative)

    def _attitude_setpoint(self, thr: tuple[float, float, float]) -> tuple[float, ...]:
        """Desired attitude in rotorpy's frames (row-major 3x3) from the thrust vector ``thr`` (NED) and the
        yaw setpoint: body z along ``-thr``, heading from the yaw (PX4's bodyzToAttitude)."""
        tx, ty, tz = float(thr[0]), float(thr[1]), float(thr[2])
        n = math.sqrt(tx * tx + ty * ty + tz * tz)
        zx, zy, zz = (-tx / n, -ty / n, -tz / n) if n > 1e-9 else (0.0, 0.0, 1.0)
        yx, yy = -math.sin(self._yaw_sp), math.cos(self._yaw_sp)  # y_C, its z component 0
        xx, xy, xz = yy * zz, -yx * zz, yx * zy - yy * zx  # y_C x z
        if zz < 0.0:
            xx, xy, xz = -xx, -xy, -xz
        n = math.sqrt(xx * xx + xy * xy + xz * xz)
        xx, xy, xz = xx / n, xy / n, xz / n
        bx, by, bz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx  # z x x
        # NED/FRD columns (x, b, z) -> rotorpy: D R D, D = diag(1, -1, -1)
        return (xx, -bx, -zx, -xy, by, zy, -xz, bz, zz)

    def _rotor_commands(self, R_d: tuple[float, ...], thrust_n: float,
                        yaw_rate_ned: float) -> tuple[list[float], bool]:
        """Attitude tracking -> moments -> allocation -> rotor speeds (rad/s), and whether any was clipped.

        ``w_dot = -kp e_R - kd (w - w_d)``, ``e_R = vee(R_d^T R - R^T R_d) / 2`` (rotorpy's attitude law),
        ``M = I w_dot + w x I w``, with the yaw-rate feed-forward ``w_d = R^T (0, 0, -r)``.
        """
        s = self._s
        R = _R_from_q(s[6], s[7], s[8], s[9])
        wx, wy, wz = s[10], s[11], s[12]
        # E = R_d^T R (only the entries the vee map needs): E_ij = sum_k R_d[k, i] R[k, j]
        def e(i: int, j: int) -> float:
            return R_d[i] * R[j] + R_d[3 + i] * R[3 + j] + R_d[6 + i] * R[6 + j]
        ex = -0.5 * (e(1, 2) - e(2, 1))
        ey = 0.5 * (e(0, 2) - e(2, 0))
        ez = -0.5 * (e(0, 1) - e(1, 0))
        r = -yaw_rate_ned
        wdx, wdy, wdz = R[6] * r, R[7] * r, R[8] * r  # R^T (0, 0, r)
        kp, kd = self.kp_att, self.kd_att
        ax = -kp * ex - kd * (wx - wdx)
        ay = -kp * ey - kd * (wy - wdy)
        az = -self.kp_yaw * ez - self.kd_yaw * (wz - wdz)
        J = self._I_nom_t
        hx = J[0] * wx + J[1] * wy + J[2] * wz
        hy = J[3] * wx + J[4] * wy + J[5] * wz
        hz = J[6] * wx + J[7] * wy + J[8] * wz
        tm = (thrust_n,
              J[0] * ax + J[1] * ay + J[2] * az + wy * hz - wz * hy,
              J[3] * ax + J[4] * ay + J[5] * az + wz * hx - wx * hz,
              J[6] * ax + J[7] * ay + J[8] * az + wx * hy - wy * hx)
        lo, hi, k = self.body.w_min, self.body.w_max, self._k_eta_nom
        f_lo, f_hi = k * lo * lo, k * hi * hi
        base = [row[0] * tm[0] + row[1] * tm[1] + row[2] * tm[2] for row in self._alloc]
        yaw = [row[3] * tm[3] for row in self._alloc]
        # Yaw gives way first when a rotor would leave its range (as PX4's sequential desaturation does):
        # the largest share of the yaw moment that keeps every rotor inside, if any does.
        share = 1.0
        for f0, fy in zip(base, yaw, strict=True):
            if fy > 0.0 and f0 + fy > f_hi:
                share = min(share, max(0.0, (f_hi - f0) / fy))
            elif fy < 0.0 and f0 + fy < f_lo:
                share = min(share, max(0.0, (f_lo - f0) / fy))
        out, sat = [], False
        for f0, fy in zip(base, yaw, strict=True):
            f = f0 + share * fy
            c = math.copysign(math.sqrt(abs(f) / k), f)
            if c < lo or c > hi:
                sat = True
                c = min(max(c, lo), hi)
            out.append(c)
        return out, sat

    # --- one step ---------------------------------------------------------------------------------------
    def step(self, setpoint: PlantSetpoint | None, dt: float, *, armed: bool) -> StepResult:
        """One control period toward ``setpoint`` (None: motors off).

        Parameters
        ----------
        setpoint : PlantSetpoint or None
        dt : float
            Period, s; must be the plant's ``dt`` (the controller's filters are set for it).
        armed : bool
            Starts the clock of the scheduled changes (the first armed step is at 0 s); beyond that a
            disarmed vehicle is ``setpoint is None``. The changes due (at or before the clock at the start
            of this step) are applied before it.

        Returns
        -------
        StepResult
            ``saturated`` when a rotor command was clipped at the rotor speed limits.
        """
        if not math.isclose(dt, self.dt, rel_tol=1e-9, abs_tol=0.0):
            raise ValueError(f"the multirotor plant was set up for dt = {self.dt:g} s, not {dt:g} s")
        for change in self._schedule.due(armed, self.dt):
            self._apply(change)
        old_v = self.state[0:3].copy()
        if self._dryden is not None:
            self.wind_ned = self._dryden.update()
        wn = self.wind_ned
        wind_rp = (float(wn[0]), -float(wn[1]), -float(wn[2]))
        saturated = False
        if setpoint is None:
            self._reset_controller()
            rotor_cmd = [self.body.w_min] * len(self._rotor)
            self.applied = np.zeros(4)
            self.thrust_sp = np.zeros(3)
            R_d, thrust_n, rate = None, 0.0, 0.0
        else:
            vel_sp, rate = self._velocity_setpoint(setpoint)
            acc_ff = [min(max(a, -_ACC_FF_MAX), _ACC_FF_MAX)
                      for a in np.asarray(setpoint.acceleration_m_s2, dtype=float).tolist()]
            thr = (self._thrust_vector(vel_sp, acc_ff) if self.autopilot == "px4"
                   else self._thrust_vector_pid(vel_sp, acc_ff))
            self._yaw_sp = wrap_angle(self._yaw_sp + rate * self.dt)
            lead = wrap_angle(self._yaw_sp - float(self.state[7]))
            if abs(lead) > _YAW_SP_LEAD_RAD:
                self._yaw_sp = wrap_angle(float(self.state[7]) + math.copysign(_YAW_SP_LEAD_RAD, lead))
            R_d = self._attitude_setpoint(thr)
            thrust_n = math.sqrt(thr[0] ** 2 + thr[1] ** 2 + thr[2] ** 2) * self._thrust_max_n
            self.applied = np.array([vel_sp[0], vel_sp[1], vel_sp[2], rate])
            self.thrust_sp = np.array(thr)
        h = self.dt / self.substeps
        s, rotor = self._s, self._rotor
        for _ in range(self.substeps):
            if R_d is not None:
                rotor_cmd, sat = self._rotor_commands(R_d, thrust_n, rate)
                saturated |= sat
            s, rotor = self.body.rk4(s, rotor, rotor_cmd, wind_rp, h, self._contact)
            self._s = s
            self._contact = s[2] <= 0.0
            if self._contact:
                self._ground(h)
                s = self._s
        self._rotor = rotor
        self.u = np.asarray(rotor_cmd) / self.body.w_max
        diverged = not all(map(math.isfinite, self._s)) or max(map(abs, self._s)) > _STATE_BOUND
        if diverged:
            self._s = [self._s[0], self._s[1], 0.0, 0.0, 0.0, 0.0] + [0.0] * 3 + [1.0] + [0.0] * 3
            if not all(math.isfinite(c) for c in self._s):
                self._s = [0.0] * 9 + [1.0] + [0.0] * 3
            self._rotor = [0.0] * len(self._rotor)
            self._reset_controller()
        self._publish(old_v)
        if saturated:
            self.saturated_steps += 1
        return StepResult(bool(diverged), saturated)

    def _ground(self, h: float) -> None:
        """Ground contact (rotorpy's rule): on the plane, no downward speed, friction, level, no rotation."""
        s = self._s
        s[2] = 0.0
        s[5] = max(s[5], 0.0)
        keep = (1.0 - _GROUND_FRICTION) ** (h / 0.01)
        s[3] *= keep
        s[4] *= keep
        qx, qy, qz, qw = s[6:10]
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        s[6:10] = [0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)]
        s[10:13] = [0.0, 0.0, 0.0]

    def _publish(self, old_v: np.ndarray) -> None:
        s = self._s
        R = _R_from_q(s[6], s[7], s[8], s[9])
        # NED/FRD attitude is D R D (D = diag(1, -1, -1)); ZYX Euler angles of it
        roll = math.atan2(R[7], R[8])
        pitch = math.asin(max(-1.0, min(1.0, R[6])))
        yaw = math.atan2(-R[3], R[0])
        p_rate, q_rate, r_rate = s[10], -s[11], -s[12]  # FLU -> FRD
        cr, sr, cp = math.cos(roll), math.sin(roll), math.cos(pitch)
        yaw_rate = (sr * q_rate + cr * r_rate) / cp if abs(cp) > 1e-6 else r_rate  # ZYX kinematics
        self.state = np.array([s[3], -s[4], -s[5], yaw_rate, s[0], -s[1], -s[2], yaw])
        self.accel_ned = (self.state[0:3] - old_v) / self.dt
        a, vd = self._veld_alpha, self._vel_dot
        for i in range(3):
            vd[i] += a * (float(self.accel_ned[i]) - vd[i])
        self.attitude_rad = (roll, pitch, yaw)
        self.body_rates = (p_rate, q_rate, r_rate)

    # --- what the state machine and the telemetry read --------------------------------------------------
    def tilt_rad(self, yaw_rad: float) -> tuple[float, float]:
        """Roll and pitch of the rigid body (from its quaternion), rad; ``yaw_rad`` is not needed."""
        return self.attitude_rad[0], self.attitude_rad[1]

    def body_rates_rad_s(self) -> tuple[float, float, float]:
        """Body rates (roll, pitch, yaw; FRD), rad/s."""
        return self.body_rates

    def on_ground(self) -> bool:
        """Down within 2 cm of the ground (``down = 0``), not climbing faster than 5 cm/s."""
        return resting_on_ground(self.state)
