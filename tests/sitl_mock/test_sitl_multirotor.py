"""The multirotor plant: rotorpy's rigid body, PX4's cascade or the pid style, the state machine on top; no
network here."""

from __future__ import annotations

import json
import math
import sys

import numpy as np
import pytest

pytest.importorskip("rotorpy", reason="the multirotor plant needs the 'sim' extra")

from rotorpy.vehicles.multirotor import Multirotor

from rrlqr.vehicles import get_vehicle
from sitl_mock import (
    AIRFRAMES,
    AUTOPILOTS,
    FixedAlpha,
    FlightMode,
    Limits,
    MockConfig,
    MockVehicle,
    PlantOptions,
    PlantSetpoint,
    make_plant,
)
from sitl_mock._multirotor import PID_GAINS, DrydenWind, MultirotorPlant, _RigidBody, load_airframe
from sitl_mock._vehicle import OffboardSetpoint, Params, SimVehicle

DT = 0.01


class _Sim:
    """The state machine around a multirotor plant, on a simulated clock."""

    def __init__(self, airframe: str = "px4-sih", **options) -> None:
        opts = PlantOptions(kind="multirotor", airframe=airframe, **options)
        vm = get_vehicle("px4")
        limits = Limits()
        self.params = Params(offboard_loss_timeout_s=1.0, failsafe="hold", limits=limits)
        self.params.set("NAV_DLL_ACT", 0.0)  # no ground station talks to it: no data-link-loss failsafe
        alpha = FixedAlpha(np.full(vm.model.V, 1.0 / vm.model.V))
        self.plant = make_plant(opts, vm, alpha, limits=limits, process_noise=np.zeros(8),
                                rng=np.random.default_rng(0), wind_rng=np.random.default_rng(7))
        self.stream: OffboardSetpoint | None = None
        self.sim = SimVehicle(vm, alpha, limits=limits, params=self.params, now=lambda: self.sim.time_s,
                              process_noise=np.zeros(8), rng=np.random.default_rng(0), plant=self.plant)

    def run(self, seconds: float) -> np.ndarray:
        """Step ``seconds`` of simulated time (re-sending the offboard setpoint, if any, before each step,
        as a client streaming at the step rate does); the states visited, (steps, 8)."""
        out = []
        for _ in range(round(seconds / DT)):
            if self.stream is not None:
                self.sim.offboard_setpoint(self.stream)
            self.sim.step()
            out.append(self.sim.state.copy())
        return np.array(out)

    def hover_at(self, altitude_m: float) -> None:
        assert self.sim.arm() == 0 and self.sim.takeoff(altitude_m) == 0
        self.run(8.0)
        assert self.sim.mode == "AUTO.LOITER" and self.sim.landed_state == "IN_AIR"

    def offboard_velocity(self, v_ned: tuple[float, float, float]) -> None:
        sp = OffboardSetpoint(np.ones(3, dtype=bool), np.asarray(v_ned, dtype=float), np.zeros(3, dtype=bool),
                              np.zeros(3), None, 0.0)
        self.sim.offboard_setpoint(sp)
        self.sim._stream_start_s = self.sim.time_s - 2.0  # a stream has been arriving for 2 s
        self.stream = sp
        assert self.sim.set_mode(FlightMode.OFFBOARD) == 0


# --- the physics is rotorpy's ---------------------------------------------------------------------------
@pytest.mark.parametrize("airframe", AIRFRAMES)
def test_rigid_body_derivative_is_rotorpys(airframe: str) -> None:
    """The fast derivative equals rotorpy's Multirotor._s_dot_fn (aero on) at random states."""
    params = load_airframe(airframe).true
    ours = _RigidBody(params, aero=True)
    theirs = Multirotor(params, aero=True, enable_ground=False)
    rng = np.random.default_rng(1)
    w_hover = math.sqrt(ours.mass * ours.g / (len(ours.rotors) * ours.k_eta))
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        s = np.r_[rng.normal(size=3) + 5.0, rng.normal(size=3) * 3, q, rng.normal(size=3) * 2]
        wind = rng.normal(size=3) * 2
        rotor = w_hover * (1 + 0.2 * rng.normal(size=4))
        full = np.r_[s, wind, rotor]
        want = theirs._s_dot_fn(0.0, full, rotor)
        got = ours.deriv(list(s), list(rotor), tuple(wind), False)
        np.testing.assert_allclose(got, want[:13], rtol=1e-9, atol=1e-9 * (1 + np.max(np.abs(want))))


def test_fixed_step_matches_rotorpys_adaptive_integration() -> None:
    """One 10 ms RK4 step (exact motor response) against rotorpy's step() with scipy at tight tolerances."""
    params = load_airframe("hummingbird").true
    ours = _RigidBody(params, aero=True)
    theirs = Multirotor(params, control_abstraction="cmd_motor_speeds", aero=True, enable_ground=False,
                        integrator_kwargs={"method": "RK45", "rtol": 1e-10, "atol": 1e-12})
    q = np.array([0.05, -0.03, 0.2, 1.0])
    q /= np.linalg.norm(q)
    state = {"x": np.array([0.0, 0.0, 2.0]), "v": np.array([1.0, -0.5, 0.2]), "q": q,
             "w": np.array([0.3, -0.2, 0.1]), "wind": np.array([2.0, 0.0, 0.0]),
             "rotor_speeds": np.array([450.0, 470.0, 480.0, 460.0])}
    cmd = np.array([520.0, 400.0, 500.0, 430.0])
    want = theirs.step(dict(state), {"cmd_motor_speeds": cmd}, DT)
    s0 = list(np.r_[state["x"], state["v"], state["q"], state["w"]])
    got, rotor = ours.rk4(s0, list(state["rotor_speeds"]), list(cmd), tuple(state["wind"]), DT, False)
    np.testing.assert_allclose(got[0:3], want["x"], atol=1e-7)
    np.testing.assert_allclose(got[3:6], want["v"], atol=1e-4)  # RK4's truncation error at 10 ms
    np.testing.assert_allclose(got[6:10], want["q"], atol=1e-5)
    np.testing.assert_allclose(got[10:13], want["w"], atol=1e-3)
    np.testing.assert_allclose(rotor, want["rotor_speeds"], rtol=1e-8)


# --- what it must show ------------------------------------------------------------------------------------
@pytest.mark.parametrize("airframe", AIRFRAMES)
def test_each_airframe_hovers_at_2_m_within_5_cm_without_saturation(airframe: str) -> None:
    sim = _Sim(airframe)
    sim.hover_at(2.0)
    sat0 = sim.sim.saturated_steps
    states = sim.run(10.0)
    err = np.max(np.linalg.norm(states[:, 4:7] - [0.0, 0.0, -2.0], axis=1))
    print(f"{airframe}: hover at 2 m for 10 s, max position error {100 * err:.2f} cm, "
          f"hover thrust {sim.plant.hover_thrust:.3f}")
    assert err < 0.05
    assert sim.sim.saturated_steps == sat0 == 0  # not in the climb either


@pytest.mark.parametrize("airframe", AIRFRAMES)
def test_a_yaw_rate_step_is_tracked_without_saturation_or_losing_the_position(airframe: str) -> None:
    sim = _Sim(airframe)
    sim.hover_at(2.0)
    sp = OffboardSetpoint(np.ones(3, dtype=bool), np.zeros(3), np.ones(3, dtype=bool),
                          np.array([0.0, 0.0, -2.0]), None, 0.5)
    sim.sim.offboard_setpoint(sp)
    sim.sim._stream_start_s = sim.sim.time_s - 2.0  # a stream has been arriving for 2 s
    sim.stream = sp
    assert sim.sim.set_mode(FlightMode.OFFBOARD) == 0
    states = sim.run(3.0)
    np.testing.assert_allclose(states[150:, 3], 0.5, atol=0.01)  # from 1.5 s on
    assert np.max(np.abs(states[:, 4:7] - [0.0, 0.0, -2.0])) < 0.05
    assert sim.sim.saturated_steps == 0  # yaw gives way first, as in PX4's allocation


def _step_metrics(t: np.ndarray, v: np.ndarray, final: float) -> tuple[float, float, float]:
    """90 % rise time (s), overshoot (fraction), 5 % settling time (s) of a step to ``final``."""
    rise = float(t[np.argmax(v >= 0.9 * final)])
    overshoot = max(0.0, float(v.max()) / final - 1.0)
    outside = np.nonzero(np.abs(v - final) > 0.05 * final)[0]
    settle = float(t[outside[-1]]) + t[0] if outside.size else 0.0
    return rise, overshoot, settle


def _velocity_step(airframe: str, **options) -> tuple[np.ndarray, np.ndarray, _Sim]:
    sim = _Sim(airframe, **options)
    sim.hover_at(2.0)
    sim.offboard_velocity((1.0, 0.0, 0.0))
    states = sim.run(12.0)
    return np.arange(1, len(states) + 1) * DT, states, sim


def test_a_1_m_s_north_step_responds_as_a_px4_multicopter() -> None:
    t, states, sim = _velocity_step("px4-sih")
    rise, overshoot, settle = _step_metrics(t, states[:, 0], 1.0)
    print(f"px4-sih 1 m/s north step: 90 % rise {rise:.2f} s, overshoot {100 * overshoot:.1f} %, "
          f"5 % settling {settle:.2f} s")
    assert 0.3 <= rise <= 1.5 and overshoot < 0.30 and settle < 10.0
    assert np.max(np.abs(states[:, 1])) < 0.02 and np.max(np.abs(states[:, 6] + 2.0)) < 0.05  # decoupled
    assert sim.sim.saturated_steps == 0


def test_a_crude_first_order_fit_of_the_step_against_the_px4_model() -> None:
    """Time constant and gain from the step, against the polytope of the built-in 'px4' model."""
    t, states, _ = _velocity_step("px4-sih")
    v = states[:, 0]
    gain = float(np.mean(v[t > 10.0]))
    tau = float(t[np.argmax(v >= (1.0 - math.exp(-1.0)) * gain)])  # 63 % time
    tau_nominal = 0.30  # rrlqr.vehicles.px4: north axis
    inside = 0.6 * tau_nominal <= tau <= 1.6 * tau_nominal and 0.8 <= gain <= 1.2
    print(f"first-order fit of the px4-sih step: tau {tau:.2f} s (px4 model {0.6 * tau_nominal:.2f}.."
          f"{1.6 * tau_nominal:.2f} s), gain {gain:.3f} (0.8..1.2): {'inside' if inside else 'OUTSIDE'}")
    assert tau > 0 and 0.9 < gain < 1.1  # PX4's integrator removes the steady-state error


def test_constant_wind_tilts_the_vehicle_by_the_drag_it_causes() -> None:
    """Hovering in a 5 m/s wind toward north, the thrust leans south by atan(D / m g), D = c_D |w| w."""
    sim = _Sim("px4-sih", wind="constant:5,0,0")
    sim.hover_at(2.0)
    states = sim.run(15.0)
    p = sim.plant.airframe.true
    drag = p["c_Dx"] * 5.0 * 5.0
    pitch_expected = math.atan2(drag, p["mass"] * 9.81)
    roll, pitch, _ = sim.plant.attitude_rad
    assert pitch == pytest.approx(pitch_expected, rel=0.05) and abs(roll) < 1e-3  # nose up, into the wind
    assert np.max(np.abs(states[-300:, 4:7] - [0, 0, -2.0])) < 0.05  # the integrator holds the position


def test_dryden_turbulence_has_the_spec_intensity_and_is_seeded() -> None:
    mean = 3.0
    step = 0.1  # the filters are discretized exactly: any step; a long one covers many correlation times
    w = DrydenWind((mean, 0.0, 0.0), step, np.random.default_rng(5))
    samples = np.array([w.update() for _ in range(40_000)])
    h_ft = 2.0 * 3.281
    sigma_w = 0.1 * mean
    sigma_u = sigma_w / (0.177 + 0.000823 * h_ft) ** 0.4  # MIL-F-8785C low altitude
    np.testing.assert_allclose(samples.mean(axis=0), [mean, 0, 0], atol=0.1)
    np.testing.assert_allclose(samples.std(axis=0), [sigma_u, sigma_u, sigma_w], rtol=0.1)
    again = DrydenWind((mean, 0.0, 0.0), step, np.random.default_rng(5))
    np.testing.assert_array_equal([again.update() for _ in range(100)], samples[:100])


def test_a_heavier_weaker_slower_vehicle_still_hovers_on_pxs_integrators() -> None:
    sim = _Sim("px4-sih", mass_scale=1.2, thrust_scale=0.9, motor_tau_scale=1.5, drag_scale=2.0)
    sim.hover_at(2.0)
    states = sim.run(5.0)
    assert np.max(np.abs(states[:, 4:7] - [0.0, 0.0, -2.0])) < 0.05
    assert sim.plant.airframe.true["mass"] == pytest.approx(1.2 * sim.plant.airframe.nominal["mass"])


def test_land_touches_down_and_disarms_with_the_rigid_body_on_the_ground() -> None:
    sim = _Sim("crazyflie")
    sim.hover_at(1.0)
    assert sim.sim.land() == 0
    sim.run(8.0)
    assert not sim.sim.armed and sim.sim.landed_state == "ON_GROUND" and sim.plant.on_ground()
    assert sim.sim.state[6] == 0.0 and np.all(np.abs(sim.sim.state[0:4]) < 1e-9)


def test_position_setpoint_with_feedforward_is_tracked_by_the_px4_position_loop() -> None:
    """Position + velocity + acceleration feed-forward of a 0.5 m/s^2 ramp: tracked closely (PX4's way)."""
    sim = _Sim("px4-sih")
    sim.hover_at(2.0)
    sim.offboard_velocity((0.0, 0.0, 0.0))
    err = []
    for k in range(400):
        tk = (k + 1) * DT
        a = 0.5
        p, v = 0.5 * a * tk * tk, a * tk
        sim.stream = None
        sim.sim.offboard_setpoint(OffboardSetpoint(np.ones(3, dtype=bool), np.array([v, 0.0, 0.0]),
                                                   np.ones(3, dtype=bool), np.array([p, 0.0, -2.0]), None,
                                                   0.0, np.array([a, 0.0, 0.0])))
        sim.sim.step()
        err.append(sim.sim.state[4] - p)
    assert np.max(np.abs(err)) < 0.1


def test_options_are_checked() -> None:
    for bad in ({"wind": "gale"}, {"wind": "constant:1,2"}, {"wind": "dryden:-1"}, {"mass_scale": 0.0},
                {"thrust_scale": math.nan}, {"kind": "rocket"}):
        with pytest.raises(ValueError):
            PlantOptions(**{"kind": "multirotor", **bad})
    with pytest.raises(ValueError, match="multirotor"):
        PlantOptions(kind="linear", wind="dryden:3")
    with pytest.raises(ValueError, match="airframe"):
        MockVehicle(MockConfig(url="udpin://127.0.0.1:0", plant=PlantOptions(kind="multirotor",
                                                                          airframe="zeppelin")))
    with pytest.raises(ValueError, match="process noise"):
        MockVehicle(MockConfig(url="udpin://127.0.0.1:0", plant="multirotor", process_noise_std=0.01))


def test_airframe_file_overrides_a_base(tmp_path) -> None:
    f = tmp_path / "heavy.toml"
    f.write_text('base = "px4-sih"\nmass = 1.5\n')
    af = load_airframe(str(f))
    assert af.nominal["mass"] == 1.5 and af.nominal["k_eta"] == load_airframe("px4-sih").nominal["k_eta"]
    plant = MultirotorPlant(af, dt=DT, limits=Limits())
    assert plant.hover_thrust == pytest.approx(1.5 * 9.80665 / (4 * af.nominal["k_eta"] * 1000.0**2))
    bad = tmp_path / "bad.json"
    bad.write_text('{"mass": 1.0}')
    with pytest.raises(ValueError, match="lacks"):
        load_airframe(str(bad))
    bad.write_text('{"base": "px4-sih", "Mass": 1.5}')  # a key rotorpy would ignore: the rule of every file
    with pytest.raises(ValueError, match=r"^the airframe file .*bad.json has unknown key 'Mass' \(did "
                       r"you mean 'mass'\?\); known keys: Ixx"):
        load_airframe(str(bad))
    hexa = tmp_path / "hexa.json"
    hexa.write_text(json.dumps({"base": "px4-sih", "num_rotors": 6, "rotor_directions": [1, -1] * 3,
                                "rotor_pos": {f"r{i}": [0.1, 0.0, 0.0] for i in range(6)}}))
    with pytest.raises(ValueError, match="4 rotors"):
        load_airframe(str(hexa))


def test_sitl_mock_without_the_sim_extra_says_so_and_exits_4(monkeypatch, capsys) -> None:
    from sitl_mock.cli import main

    for name in [m for m in sys.modules if m == "rotorpy" or m.startswith("rotorpy.")] + ["rotorpy"]:
        monkeypatch.setitem(sys.modules, name, None)  # as if it were not installed
    monkeypatch.delitem(sys.modules, "sitl_mock._multirotor", raising=False)
    assert main(["--url", "udpin://127.0.0.1:0", "--plant", "multirotor"]) == 4
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("sitl-mock: error:") and "rrlqr[sim]" in err


@pytest.mark.parametrize("argv", [["--plant", "multirotor", "--wind", "constant:1"],
                                  ["--plant", "multirotor", "--drag-scale", "-1"],
                                  ["--airframe", "crazyflie"], ["--plant", "blimp"]])
def test_sitl_mock_bad_plant_options_exit_2(argv, capsys) -> None:
    from sitl_mock.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["--url", "udpin://127.0.0.1:0", *argv])
    assert exc.value.code == 2 and capsys.readouterr().err.count("\n") == 1


async def test_telemetry_reports_the_rigid_bodys_attitude_and_rates(gcs) -> None:
    """Over MAVLink: ATTITUDE carries the quaternion's roll and pitch (leaning into a constant wind)."""
    import asyncio

    from sitl_mock import MockVehicle as Vehicle

    cfg = MockConfig(url=f"udpout://127.0.0.1:{gcs.address[1]}", speed="fast", rate_hz=100.0,
                     plant=PlantOptions(kind="multirotor", wind="constant:0,5,0"), fast_idle_s=0.001,
                     datalink_loss_action="none")  # this client sends commands only, no heartbeat
    async with Vehicle(cfg) as vehicle:
        await gcs.wait_for("HEARTBEAT", timeout=3.0)
        assert await gcs.command(400, 1.0) == 0
        assert await gcs.command(22, *[math.nan] * 6, 488.0 + 2.0) == 0
        async with asyncio.timeout(20.0):
            while vehicle.truth().time_s < 15.0:
                await asyncio.sleep(0.01)
        att = await gcs.wait_for("ATTITUDE", timeout=3.0)
        plant = vehicle._sim.plant  # the truth of the rigid body
        roll, _, yaw = plant.attitude_rad
    p = plant.airframe.true
    expected = math.atan2(p["c_Dy"] * 25.0, p["mass"] * 9.81)  # wind toward east: lean west, roll left
    assert att.roll == pytest.approx(-expected, rel=0.05) and abs(att.pitch) < 1e-3
    assert att.roll == pytest.approx(roll, abs=1e-4) and att.yaw == pytest.approx(yaw, abs=1e-4)
    assert abs(att.rollspeed) < 1e-2 and abs(att.pitchspeed) < 1e-2


# --- the pid autopilot style ------------------------------------------------------------------------------
def _hovering_plant(autopilot: str, **scales) -> MultirotorPlant:
    """A px4-sih plant flown at the plant interface from the ground to a hold at 2 m (8 s)."""
    plant = MultirotorPlant(load_airframe("px4-sih", **scales), dt=DT, limits=Limits(), autopilot=autopilot)
    hold = PlantSetpoint.hold(np.array([0.0, 0.0, -2.0]), 0.0)
    for _ in range(800):
        plant.step(hold, DT, armed=True)
    return plant


def _fly_velocity(plant: MultirotorPlant, v_ned: tuple[float, float, float],
                  seconds: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A velocity setpoint on every axis for ``seconds``: times (s), states (steps, 8), the commanded tilt
    (from the thrust vector) and the body's tilt, rad (steps,)."""
    sp = PlantSetpoint(np.full(3, math.nan), np.asarray(v_ned, dtype=float), np.zeros(3), math.nan, 0.0,
                       np.ones(4, dtype=bool))
    states, commanded, body = [], [], []
    for _ in range(round(seconds / DT)):
        plant.step(sp, DT, armed=True)
        states.append(plant.state.copy())
        tx, ty, tz = plant.thrust_sp
        commanded.append(math.atan2(math.hypot(tx, ty), -tz))
        roll, pitch, _ = plant.attitude_rad
        body.append(math.acos(math.cos(roll) * math.cos(pitch)))  # angle of the body z axis to the vertical
    t = np.arange(1, len(states) + 1) * DT
    return t, np.array(states), np.array(commanded), np.array(body)


def test_the_pid_style_overshoots_a_north_step_and_reaches_it() -> None:
    """Both styles' 1 m/s north step on px4-sih: the pid style overshoots (derivative kick, PI on the error),
    both end on the setpoint (static gain 1)."""
    figures = {}
    for style in AUTOPILOTS:
        t, states, commanded, body = _fly_velocity(_hovering_plant(style), (1.0, 0.0, 0.0), 15.0)
        v = states[:, 0]
        rise, overshoot, settle = _step_metrics(t, v, 1.0)
        gain = float(np.mean(v[t > 12.0]))
        tau = float(t[np.argmax(v >= 1.0 - math.exp(-1.0))])
        figures[style] = (rise, overshoot, gain)
        print(f"{style} style, px4-sih 1 m/s north step: 90 % rise {rise:.2f} s, peak "
              f"{100 * overshoot:.1f} % over at {t[np.argmax(v)]:.2f} s, 63 % at {tau:.2f} s, 5 % settling "
              f"{settle:.2f} s, static gain {gain:.4f}; tilt at most {commanded.max():.3f} rad commanded, "
              f"{body.max():.3f} rad flown")
        assert abs(gain - 1.0) < 0.03
        assert np.max(np.abs(states[:, 1])) < 0.01  # no cross-coupling into east
    rise, overshoot, _ = figures["pid"]
    assert overshoot >= 0.08 and 0.8 <= rise <= 1.5
    assert figures["px4"][1] < overshoot - 0.03  # PX4's derivative on the measurement kicks less


def test_the_pid_style_kicks_the_tilt_to_its_limit_on_every_setpoint_step_and_never_beyond() -> None:
    limit = PID_GAINS["TILT_MAX"]
    plant = _hovering_plant("pid")
    peak = {}
    for v_ned in ((1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, -1.0, 0.0), (5.0, 0.0, 0.0), (0.0, 0.0, 0.0)):
        _, states, commanded, body = _fly_velocity(plant, v_ned, 6.0)
        assert commanded[0] == pytest.approx(limit, abs=1e-12)  # the derivative kick, in the first period
        assert commanded.max() <= limit + 1e-12
        assert body.max() <= 1.02 * limit  # the attitude loop follows, overshooting a long saturation by <2 %
        assert np.max(np.abs(states[:, 6] + 2.0)) < 0.1  # the fast vertical loop holds the height meanwhile
        peak.setdefault(v_ned[0], states[:, 0].max() / v_ned[0] - 1.0 if v_ned[0] else 0.0)
    # 5 m/s: the tilt limit holds for over a second; the integrators, held meanwhile, do not overshoot more
    # than on the unsaturated 1 m/s step (with free integration the 5 m/s step overshoots 22 %)
    assert 0.0 < peak[5.0] < peak[1.0]
    _, _, commanded, _ = _fly_velocity(_hovering_plant("px4"), (1.0, 0.0, 0.0), 2.0)
    assert commanded.max() < 0.5 * limit  # PX4's style: no kick


def test_the_pid_styles_vertical_loop_is_much_faster_than_its_horizontal_one() -> None:
    tau = {}
    for style in AUTOPILOTS:
        for axis, v in ((0, 1.0), (2, -1.0)):  # 1 m/s north, 1 m/s up
            v_ned = [0.0, 0.0, 0.0]
            v_ned[axis] = v
            t, states, _, _ = _fly_velocity(_hovering_plant(style), tuple(v_ned), 3.0)
            x = states[:, axis] / v
            tau[style, axis] = float(t[np.argmax(x >= 1.0 - math.exp(-1.0))])
            print(f"{style} style, 1 m/s {'north' if axis == 0 else 'climb'} step: 63 % at "
                  f"{tau[style, axis]:.2f} s, 90 % at {t[np.argmax(x >= 0.9)]:.2f} s, peak "
                  f"{100 * (x.max() - 1.0):.1f} % over at {t[np.argmax(x)]:.2f} s")
    assert 4.0 * tau["pid", 2] < tau["pid", 0]
    assert tau["pid", 2] < tau["px4", 2]


@pytest.mark.parametrize("mass_scale", [1.0, 1.2])
def test_the_pid_style_hovers_at_2_m_on_its_vertical_integrator(mass_scale: float) -> None:
    """No hover feed-forward: in a steady hover the vertical integrator is the weight (m/s^2 of the nominal
    airframe's thrust), that of a 20 % heavier vehicle too."""
    sim = _Sim("px4-sih", autopilot="pid", mass_scale=mass_scale)
    sim.hover_at(2.0)
    states = sim.run(10.0)
    err = np.max(np.linalg.norm(states[:, 4:7] - [0.0, 0.0, -2.0], axis=1))
    print(f"pid style, mass x{mass_scale}: hover at 2 m for 10 s, max position error {100 * err:.2f} cm")
    assert err < 0.05 and sim.sim.saturated_steps == 0
    assert sim.plant._pid_int[2] == pytest.approx(9.80665 * mass_scale, rel=0.01)


@pytest.mark.parametrize("airframe", AIRFRAMES)
def test_the_pid_style_takes_off_lands_and_disarms(airframe: str) -> None:
    sim = _Sim(airframe, autopilot="pid")
    sim.hover_at(1.5)
    assert np.max(np.abs(sim.run(2.0)[:, 4:7] - [0.0, 0.0, -1.5])) < 0.05
    assert sim.sim.land() == 0
    sim.run(8.0)
    assert not sim.sim.armed and sim.sim.landed_state == "ON_GROUND" and sim.plant.on_ground()


def test_the_autopilot_option_is_checked_and_px4_by_default() -> None:
    assert PlantOptions().autopilot == "px4" and PlantOptions(kind="multirotor").autopilot == "px4"
    assert MultirotorPlant(load_airframe("px4-sih"), dt=DT, limits=Limits()).autopilot == "px4"
    with pytest.raises(ValueError, match="did you mean 'pid'"):
        PlantOptions(kind="multirotor", autopilot="pdi")
    with pytest.raises(ValueError, match="multirotor"):
        PlantOptions(kind="linear", autopilot="pid")
    with pytest.raises(ValueError, match="autopilot must be one of px4, pid"):
        PlantOptions(kind="multirotor", autopilot=None)
    with pytest.raises(ValueError, match="unknown autopilot"):
        MultirotorPlant(load_airframe("px4-sih"), dt=DT, limits=Limits(), autopilot="ardupilot")


def test_sitl_mock_autopilot_option_shows_its_default_and_suggests_on_a_typo(capsys) -> None:
    from sitl_mock.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert exc.value.code == 0 and "--autopilot {px4,pid}" in text and "weight) (default: px4)" in text
    for argv, needle in ((["--autopilot", "pdi"], "did you mean 'pid'?"),
                         (["--plant", "multirotr"], "did you mean 'multirotor'?"),
                         (["--autopilot", "pid"], "multirotor")):
        with pytest.raises(SystemExit) as exc:
            main(["--url", "udpin://127.0.0.1:0", *argv])
        err = capsys.readouterr().err
        assert exc.value.code == 2 and err.count("\n") == 1 and needle in err, err
