"""The multirotor plant against what its documentation promises: PX4's default parameters as its table lists
them (measured in flight, not read from the code), the velocity loops against the linear model of those
gains, the setpoint limits just inside and just outside, anti-windup, the rotor limits, the nominal airframe
in the controller, and the ground."""

from __future__ import annotations

import copy
import math
import re

import numpy as np
import pytest

pytest.importorskip("rotorpy", reason="the multirotor plant needs the 'sim' extra")

from scipy import signal

from sitl_mock import Limits, PlantSetpoint
from sitl_mock import _multirotor as multirotor
from sitl_mock._multirotor import MultirotorPlant, load_airframe

DT = 0.01
G = 9.80665
HOVER_NED = np.array([0.0, 0.0, -2.0])


def _documented() -> dict[str, float]:
    """PX4's parameters as the module documentation's table lists them (name -> value)."""
    rows = re.findall(r"^(M[A-Z_]+(?:, M[A-Z_]+)*)\s+([0-9.]+)\s", multirotor.__doc__, re.MULTILINE)
    table = {name: float(value) for names, value in rows for name in names.split(", ")}
    assert {"MPC_XY_P", "MPC_XY_VEL_P_ACC", "MPC_TILTMAX_AIR"} <= table.keys(), table
    return table


PX4 = _documented()


def _hovering(*, dt: float = DT, limits: Limits | None = None, **scales) -> MultirotorPlant:
    """A px4-sih plant flown at the plant interface from the ground to a hold at 2 m (8 s)."""
    plant = MultirotorPlant(load_airframe("px4-sih", **scales), dt=dt, limits=limits or Limits())
    hold = PlantSetpoint.hold(HOVER_NED, 0.0)
    for _ in range(round(8.0 / dt)):
        plant.step(hold, dt, armed=True)
    return plant


@pytest.fixture(scope="module")
def hovering() -> MultirotorPlant:
    """One hovering plant; each test flies a copy of it."""
    return _hovering()


def _setpoint(v_ned=(0.0, 0.0, 0.0), *, position=(math.nan,) * 3, yaw=math.nan, yaw_rate=0.0,
              max_up=math.inf) -> PlantSetpoint:
    return PlantSetpoint(np.asarray(position, dtype=float), np.asarray(v_ned, dtype=float), np.zeros(3), yaw,
                         yaw_rate, np.ones(4, dtype=bool), max_up)


def _fly(plant: MultirotorPlant, sp: PlantSetpoint, seconds: float) -> np.ndarray:
    """Hold ``sp`` for ``seconds``; the states visited (steps, 8)."""
    out = []
    for _ in range(round(seconds / plant.dt)):
        plant.step(sp, plant.dt, armed=True)
        out.append(plant.state.copy())
    return np.array(out)


def _step_figures(t: np.ndarray, x: np.ndarray) -> tuple[float, float, float]:
    """63 % and 90 % times (s) and overshoot (fraction) of a unit step response ``x`` at times ``t``."""
    return float(t[np.argmax(x >= 1.0 - math.exp(-1.0))]), float(t[np.argmax(x >= 0.9)]), float(x.max() - 1.0)


def _pid_model(kp: float, ki: float, kd: float, t: np.ndarray) -> np.ndarray:
    """Unit velocity step through an ideal PID velocity loop on a point mass, the D term acting on the
    measured acceleration: ``a = kp e + ki int(e) - kd a``, so
    ``V / V_sp = (kp s + ki) / ((1 + kd) s^2 + kp s + ki)``."""
    _, y = signal.step(signal.lti([kp, ki], [1.0 + kd, kp, ki]), T=t)
    return y


# --- PX4's parameters, measured -----------------------------------------------------------------------------
def test_the_position_loop_flies_the_documented_p_gains(hovering) -> None:
    """Velocity setpoint = P times the position error, on each axis with its documented gain."""
    plant = copy.deepcopy(hovering)
    offset = np.array([0.3, -0.2, -0.1])
    before = plant.state[4:7].copy()
    plant.step(_setpoint(position=HOVER_NED + offset), DT, armed=True)
    gains = plant.applied[0:3] / (HOVER_NED + offset - before)
    np.testing.assert_allclose(gains, [PX4["MPC_XY_P"], PX4["MPC_XY_P"], PX4["MPC_Z_P"]], rtol=1e-9)


def test_the_tilt_is_limited_at_the_documented_tilt_max(hovering) -> None:
    """A 12 m/s step asks for far more than the tilt limit: the thrust vector tilts to it, never beyond."""
    plant = copy.deepcopy(hovering)
    tilts = []
    for _ in range(100):
        plant.step(_setpoint((12.0, 0.0, 0.0)), DT, armed=True)
        tx, ty, tz = plant.thrust_sp
        tilts.append(math.degrees(math.atan2(math.hypot(tx, ty), -tz)))
    assert tilts[0] == pytest.approx(PX4["MPC_TILTMAX_AIR"], abs=1e-9)
    assert max(tilts) <= PX4["MPC_TILTMAX_AIR"] + 1e-9


@pytest.mark.parametrize("rate_hz", [100.0, 10.0])
def test_a_north_velocity_step_follows_the_linear_model_of_the_documented_gains(rate_hz, hovering) -> None:
    """1 m/s north from a hover: the rigid body behind the cascade responds as the ideal velocity loop of
    MPC_XY_VEL_{P,I,D}_ACC (attitude and motor lags make up the difference); at 10 Hz too, the attitude loop
    running at 100 Hz whatever the control period."""
    dt = 1.0 / rate_hz
    plant = copy.deepcopy(hovering) if rate_hz == 100.0 else _hovering(dt=dt)
    states = _fly(plant, _setpoint((1.0, 0.0, 0.0)), 12.0)
    t = np.arange(1, len(states) + 1) * dt
    got = _step_figures(t, states[:, 0])
    fine = np.arange(1, 1201) * 0.01
    want = _step_figures(fine, _pid_model(PX4["MPC_XY_VEL_P_ACC"], PX4["MPC_XY_VEL_I_ACC"],
                                          PX4["MPC_XY_VEL_D_ACC"], fine))
    print(f"\n{rate_hz:g} Hz north step: 63 % {got[0]:.2f} s, 90 % {got[1]:.2f} s, over "
          f"{100 * got[2]:.1f} %; model {want[0]:.2f} s, {want[1]:.2f} s, {100 * want[2]:.1f} %")
    assert got[0] == pytest.approx(want[0], rel=0.1, abs=dt)
    assert got[1] == pytest.approx(want[1], rel=0.2, abs=dt)
    assert got[2] == pytest.approx(want[2], abs=0.03)


def test_a_climb_step_follows_the_linear_model_of_the_documented_vertical_gains(hovering) -> None:
    plant = copy.deepcopy(hovering)
    states = _fly(plant, _setpoint((0.0, 0.0, -1.0)), 4.0)
    t = np.arange(1, len(states) + 1) * DT
    got = _step_figures(t, -states[:, 2])
    gains = PX4["MPC_Z_VEL_P_ACC"], PX4["MPC_Z_VEL_I_ACC"], PX4["MPC_Z_VEL_D_ACC"]
    want = _step_figures(t, _pid_model(*gains, t))
    assert got[0] == pytest.approx(want[0], rel=0.15, abs=DT)
    assert got[2] == pytest.approx(want[2], abs=0.03)


# --- the setpoint limits ------------------------------------------------------------------------------------
def test_the_velocity_setpoint_is_held_within_the_limits_just_inside_and_just_outside() -> None:
    lim = Limits(horizontal_m_s=2.0, vertical_m_s=1.5, yaw_rate_rad_s=1.0)
    plant = MultirotorPlant(load_airframe("px4-sih"), dt=DT, limits=lim)

    def applied(sp: PlantSetpoint) -> np.ndarray:
        plant.step(sp, DT, armed=True)
        return plant.applied.copy()

    np.testing.assert_allclose(applied(_setpoint((1.2, 1.5, 0.0))), [1.2, 1.5, 0.0, 0.0])  # |v| 1.92 m/s
    np.testing.assert_allclose(applied(_setpoint((3.0, 4.0, 0.0))), [1.2, 1.6, 0.0, 0.0])  # direction kept
    np.testing.assert_allclose(applied(_setpoint((0.0, 0.0, 1.4)))[2], 1.4)
    np.testing.assert_allclose(applied(_setpoint((0.0, 0.0, 2.0)))[2], 1.5)
    np.testing.assert_allclose(applied(_setpoint((0.0, 0.0, -2.0)))[2], -1.5)
    np.testing.assert_allclose(applied(_setpoint(yaw_rate=0.9))[3], 0.9)
    np.testing.assert_allclose(applied(_setpoint(yaw_rate=1.5))[3], 1.0)
    np.testing.assert_allclose(applied(_setpoint(yaw_rate=-1.5))[3], -1.0)
    # a far position target: the position loop's velocity is limited too
    far = applied(_setpoint(position=(100.0, 0.0, -100.0)))
    np.testing.assert_allclose(far[0:3], [2.0, 0.0, -1.5], atol=1e-6)


def test_a_climb_limit_caps_the_climb_and_leaves_a_descent_alone() -> None:
    plant = MultirotorPlant(load_airframe("px4-sih"), dt=DT, limits=Limits())
    for v_down, want in ((-3.0, -1.0), (-0.5, -0.5), (2.0, 2.0)):
        plant.step(_setpoint((0.0, 0.0, v_down), max_up=1.0), DT, armed=True)
        assert plant.applied[2] == pytest.approx(want)


# --- anti-windup, rotor limits ------------------------------------------------------------------------------
def test_a_tilt_limited_step_overshoots_far_less_than_an_unsaturated_one(hovering) -> None:
    """12 m/s north holds the tilt limit for about a second; the integrator tracks what the limited thrust
    gives, so the step ends with far less overshoot than the linear loop's (1 m/s)."""
    over = {}
    for v in (1.0, 12.0):
        states = _fly(copy.deepcopy(hovering), _setpoint((v, 0.0, 0.0)), 10.0)
        over[v] = states[:, 0].max() / v - 1.0
    assert 0.0 <= over[12.0] < 0.5 * over[1.0], over


def test_a_thrust_limited_climb_overshoots_far_less_than_an_unsaturated_one(hovering) -> None:
    over = {}
    for v in (1.0, 5.0):
        states = _fly(copy.deepcopy(hovering), _setpoint((0.0, 0.0, -v)), 4.0)
        over[v] = -states[:, 2].min() / v - 1.0
    assert 0.0 <= over[5.0] < 0.5 * over[1.0], over


def test_a_yaw_rate_commanded_on_the_ground_is_not_stored_up_for_the_take_off() -> None:
    """Armed on the ground, pressed down, asked to yaw at 1 rad/s for 3 s: the ground keeps it from turning.
    Lifted off with no yaw rate, it may not then make up the yaw it was asked for meanwhile."""
    plant = MultirotorPlant(load_airframe("px4-sih"), dt=DT, limits=Limits())
    rate, seconds = 1.0, 3.0
    yaw0 = plant.state[7]
    _fly(plant, _setpoint((0.0, 0.0, 0.5), yaw_rate=rate), seconds)
    assert plant.on_ground()
    stored = rate * seconds - (plant.state[7] - yaw0)  # asked for, not flown
    yaw1 = plant.state[7]
    states = _fly(plant, _setpoint((0.0, 0.0, -1.0)), 3.0)
    assert not plant.on_ground()
    turned = np.max(np.abs(np.angle(np.exp(1j * (states[:, 7] - yaw1)))))
    assert stored > 2.5 and turned < 0.25 * stored, (stored, turned)


def test_rotor_commands_stay_within_the_rotor_limits_and_clipping_is_reported(hovering) -> None:
    plant = copy.deepcopy(hovering)
    u_min = plant.body.w_min / plant.body.w_max
    clipped = 0
    for _ in range(300):
        result = plant.step(_setpoint((12.0, 0.0, -3.0)), DT, armed=True)
        u = plant.u
        assert u_min - 1e-12 <= u.min() and u.max() <= 1.0 + 1e-12
        at_limit = bool(np.any((np.abs(u - 1.0) < 1e-12) | (np.abs(u - u_min) < 1e-12)))
        assert result.saturated == at_limit
        clipped += at_limit
    assert clipped > 0 and plant.saturated_steps == hovering.saturated_steps + clipped


def test_the_controller_knows_the_nominal_airframe_only() -> None:
    af = load_airframe("px4-sih", mass_scale=1.3, thrust_scale=0.8)
    plant = MultirotorPlant(af, dt=DT, limits=Limits())
    p = af.nominal
    thrust_max = p["num_rotors"] * p["k_eta"] * p["rotor_speed_max"] ** 2
    assert plant.hover_thrust == pytest.approx(p["mass"] * G / thrust_max, rel=1e-12)


def test_an_absolute_yaw_setpoint_is_reached(hovering) -> None:
    for target in (1.0, -2.5):
        states = _fly(copy.deepcopy(hovering), _setpoint(yaw=target), 5.0)
        assert states[-1, 7] == pytest.approx(target, abs=0.01)


# --- the ground ---------------------------------------------------------------------------------------------
def test_a_vehicle_that_falls_while_moving_stops_on_the_ground_and_never_goes_below_it(hovering) -> None:
    plant = copy.deepcopy(hovering)
    _fly(plant, _setpoint((2.0, 0.0, 0.0)), 3.0)
    heights = []
    steps = 0
    while not plant.on_ground():
        plant.step(None, DT, armed=False)  # motors off
        heights.append(plant.state[6])
        steps += 1
        assert steps < 500, "the vehicle never touched the ground"
    touchdown = math.hypot(*plant.state[0:2])
    assert touchdown > 1.0  # it slid on
    for _ in range(100):  # a second on the ground
        plant.step(None, DT, armed=False)
        heights.append(plant.state[6])
    assert max(heights) <= 0.0  # NED down: never below the take-off plane
    assert math.hypot(*plant.state[0:2]) < 1e-3 * touchdown and plant.on_ground()
