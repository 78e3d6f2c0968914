"""Scheduled changes of the vehicle in flight (``--change T:KEY=VALUE``): parsing, the plants stepped
directly, the state machine's STATUSTEXT, and one flight of ``offboard fly`` through the command line."""

from __future__ import annotations

import csv
import json
import logging
import math

import numpy as np
import pytest

import sitl_mock
from rrlqr.vehicles import get_vehicle
from sitl_mock import (
    FixedAlpha,
    Limits,
    LinearPlant,
    MockConfig,
    MockVehicle,
    PlantOptions,
    PlantSetpoint,
    parse_change,
)
from sitl_mock._vehicle import SEV_NOTICE, Params, SimVehicle

DT = 0.01
G = 9.80665


# --- (a) parsing ----------------------------------------------------------------------------------------
@pytest.mark.parametrize(("spec", "plant", "time_s", "items"), [
    ("20:mass_scale=0.7", "multirotor", 20.0, (("mass_scale", 0.7),)),
    ("0:thrust_scale=0.8", "multirotor", 0.0, (("thrust_scale", 0.8),)),
    # a value with commas of its own: the next pair starts at a comma followed by KEY=
    ("12.5:wind=constant:3,0,0,mass_scale=0.7", "multirotor", 12.5,
     (("wind", "constant:3,0,0"), ("mass_scale", 0.7))),
    (" 3 : drag_scale = 2 , motor_tau_scale=1.5,wind=dryden:4", "multirotor", 3.0,
     (("drag_scale", 2.0), ("motor_tau_scale", 1.5), ("wind", "dryden:4"))),
    ("5:alpha=0.25,0.75", "linear", 5.0, (("alpha", (0.25, 0.75)),)),
    ("5:alpha=fixed:1,0", "linear", 5.0, (("alpha", (1.0, 0.0)),)),  # as --alpha fixed: writes it
])
def test_good_specs_are_read(spec, plant, time_s, items):
    change = parse_change(spec, plant)
    assert change.time_s == time_s and change.items == items and change.spec == spec


@pytest.mark.parametrize(("spec", "needle"), [
    ("20", "expected T:KEY=VALUE"),
    ("20:", "expected T:KEY=VALUE"),
    (":mass_scale=0.7", "T must be a number of seconds >= 0"),
    ("soon:mass_scale=0.7", "T must be a number of seconds >= 0"),
    ("-1:mass_scale=0.7", "T must be a number of seconds >= 0"),
    ("nan:mass_scale=0.7", "T must be a number of seconds >= 0"),
    ("inf:mass_scale=0.7", "T must be a number of seconds >= 0"),
    ("20:mass_scale", "expected KEY=VALUE, got 'mass_scale'"),
    ("20:mass_scale=", "expected KEY=VALUE"),
    ("20:mass_scale=0.7,", "mass_scale must be a finite number > 0 (a factor on the nominal), got '0.7,'"),
    ("20:mass_scale=0", "mass_scale must be a finite number > 0"),
    ("20:thrust_scale=-0.8", "thrust_scale must be a finite number > 0"),
    ("20:drag_scale=lots", "drag_scale must be a finite number > 0"),
    ("20:mass_scale=inf", "mass_scale must be a finite number > 0"),
    ("20:wind=gale", "wind must be 'none', 'constant:N,E,D'"),
    ("20:wind=constant:1,2", "wind must be 'none', 'constant:N,E,D'"),
    ("20:mass_scale=0.7,mass_scale=0.8", "mass_scale is given twice"),
    ("20:mass=0.7", "unknown key 'mass' (did you mean 'mass_scale'?); known keys: drag_scale, mass_scale, "
                    "motor_tau_scale, thrust_scale, wind"),
    ("20:alpha=0.5,0.5", "for the multirotor plant has unknown key 'alpha'"),
])
def test_bad_specs_are_one_line_naming_the_option(spec, needle):
    with pytest.raises(ValueError) as exc:
        parse_change(spec)
    text = str(exc.value)
    assert text.startswith(f"--change {spec!r}") and "\n" not in text and needle in text, text


def test_each_plant_says_which_keys_it_accepts():
    with pytest.raises(ValueError, match=r"^--change '5:mass_scale=0.7' for the linear plant has unknown key "
                                         r"'mass_scale'; known keys: alpha$"):
        PlantOptions(kind="linear", changes=("5:mass_scale=0.7",))
    for bad in ("5:alpha=0.5,0.6", "5:alpha=-0.5,1.5", "5:alpha=half"):
        with pytest.raises(ValueError, match=r"alpha must be the weights A1,\.\.\.,AV"):
            parse_change(bad, "linear")
    with pytest.raises(ValueError, match="a plant of your own takes no scheduled change"):
        PlantOptions(kind="my_sims.point_mass:factory", changes=("5:mass_scale=0.7",))
    # the size of the point is the model's: checked when the plant is made, before anything flies
    vm = get_vehicle("px4")
    with pytest.raises(ValueError, match=rf"^--change '5:alpha=0.5,0.5': .*{vm.model.V} entries"):
        MockVehicle(MockConfig(url="udpin://127.0.0.1:0", plant=PlantOptions(changes=("5:alpha=0.5,0.5",))))
    options = PlantOptions(kind="multirotor", changes="20:mass_scale=0.7")  # one spec, or several
    assert options.changes == (parse_change("20:mass_scale=0.7"),)


@pytest.mark.parametrize(("argv", "needle"), [
    (["--plant", "multirotor", "--change", "20:mass=0.7"], "did you mean 'mass_scale'?"),
    (["--plant", "multirotor", "--change", "20:wind=gale"], "wind must be"),
    (["--change", "20:mass_scale=0.7"],
     "for the linear plant has unknown key 'mass_scale'; known keys: alpha"),
    (["--change", "5:alpha=0.5,0.5"], "entries"),
])
def test_bad_changes_on_the_command_lines_are_one_line_and_exit_code_2(argv, needle, capsys):
    if "multirotor" in argv:
        pytest.importorskip("rotorpy", reason="the multirotor plant needs the 'sim' extra")
    from offboard.cli import main as offboard_main
    from sitl_mock.cli import main as sitl_main

    with pytest.raises(SystemExit) as exc:
        sitl_main(["--url", "udpin://127.0.0.1:0", *argv])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1 and "error: --change '" in err and needle in err, err
    assert offboard_main(["fly", "--fast", "--quiet", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("offboard: error: --change '") and needle in err, err


@pytest.mark.parametrize("command", [["fly"], ["excite"]])
def test_the_help_says_what_t_counts_from_and_which_keys_exist(command, capsys):
    from offboard.cli import main as offboard_main

    with pytest.raises(SystemExit):
        offboard_main([*command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--change T:KEY=VALUE[,KEY=VALUE...]" in text
    assert "from T s after the vehicle was first armed, on its own clock" in text
    for key in ("mass_scale", "thrust_scale", "drag_scale", "motor_tau_scale", "wind", "alpha"):
        assert key in text.split("--change T:KEY=VALUE[,KEY=VALUE...] change the vehicle")[1]


# --- (b) the plants stepped directly ---------------------------------------------------------------------
def _multirotor(changes, **options):
    pytest.importorskip("rotorpy", reason="the multirotor plant needs the 'sim' extra")
    from sitl_mock._multirotor import MultirotorPlant, load_airframe

    autopilot = options.pop("autopilot", "px4")
    return MultirotorPlant(load_airframe("px4-sih", **options), dt=DT, limits=Limits(), autopilot=autopilot,
                           changes=changes)


_CLIMB = PlantSetpoint.hold(np.array([0.0, 0.0, -2.0]), 0.0)
# hold the horizontal position; vertically a velocity setpoint of 0: the integrator carries the weight
_STEADY = PlantSetpoint(np.array([0.0, 0.0, math.nan]), np.zeros(3), np.zeros(3), 0.0, 0.0,
                        np.zeros(4, dtype=bool))


def _hover_through_a_change(plant, change_at_s: float, seconds: float):
    """Armed from the first step: climb to 2 m for 6 s, then a vertical velocity setpoint of 0 throughout;
    the down velocity, the down acceleration and the true mass after each step, and the index of the first
    step at or after ``change_at_s``."""
    vd, ad, mass = [], [], []
    for k in range(round(seconds / DT)):
        plant.step(_CLIMB if k * DT < 6.0 else _STEADY, DT, armed=True)
        vd.append(float(plant.state[2]))
        ad.append(float(plant.accel_ned[2]))
        mass.append(plant.body.mass)
    return np.array(vd), np.array(ad), np.array(mass), round(change_at_s / DT)


@pytest.mark.parametrize("autopilot", ["px4", "pid"])
@pytest.mark.parametrize(("key", "scale"), [("mass_scale", 0.7), ("thrust_scale", 0.8)])
def test_a_lighter_vehicle_climbs_and_a_weaker_one_sinks_until_the_integrator_recovers(autopilot, key, scale):
    plant = _multirotor([f"10:{key}={scale}"], autopilot=autopilot)
    nominal = plant.airframe.nominal
    hover = plant.hover_thrust
    vd, ad, mass, i = _hover_through_a_change(plant, 10.0, 20.0)
    assert np.max(np.abs(vd[i - 100:i])) < 0.005, "not hovering steadily before the change"
    true_mass = nominal["mass"] * (scale if key == "mass_scale" else 1.0)
    assert np.all(mass[:i] == nominal["mass"]) and np.all(mass[i:] == pytest.approx(true_mass))
    assert plant.body.k_eta == pytest.approx(nominal["k_eta"] * (scale if key == "thrust_scale" else 1.0))
    assert plant.hover_thrust == hover and plant.airframe.nominal is nominal  # the autopilot keeps nominal
    assert plant.applied_changes == [(pytest.approx(10.0), {key: scale})]
    # In the first step after the change the rotors still give the nominal hover thrust m g: the true
    # vehicle accelerates at m g / m' - g (mass m' = 0.7 m: up), or 0.8 m g / m - g (thrust 0.8: down).
    a0 = G * (1.0 / scale - 1.0) if key == "mass_scale" else G * (scale - 1.0)  # up, m/s^2
    assert ad[i] == pytest.approx(-a0, rel=0.02)  # NED: up is negative
    after = vd[i:]
    if key == "mass_scale":  # climbs transiently (down velocity negative), never sinks as much
        assert after.min() < -0.05 and after.max() < 0.1 * -after.min()
    else:  # sinks transiently
        assert after.max() > 0.05 and after.min() > -0.1 * after.max()
    assert np.max(np.abs(vd[-100:])) < 0.02, "the integrator did not take up the change"


def test_values_replace_the_scale_relative_to_the_nominal_and_the_clock_starts_at_arming():
    plant = _multirotor(["0.5:mass_scale=0.7", "0.5:drag_scale=2,wind=constant:3,0,0", "1:wind=dryden:4"],
                        mass_scale=1.2, thrust_scale=0.9)
    nominal = plant.airframe.nominal
    assert plant.body.mass == pytest.approx(1.2 * nominal["mass"])
    for _ in range(100):  # one second disarmed on the ground: the clock has not started
        plant.step(None, DT, armed=False)
    assert plant.applied_changes == [] and plant.body.mass == pytest.approx(1.2 * nominal["mass"])
    for _ in range(50):  # armed, clock 0 .. 0.49 s
        plant.step(None, DT, armed=True)
    assert plant.applied_changes == []
    plant.step(None, DT, armed=True)  # the step that starts at 0.50 s
    assert plant.applied_changes == [(pytest.approx(0.5), {"mass_scale": 0.7}),
                                     (pytest.approx(0.5), {"drag_scale": 2.0, "wind": "constant:3,0,0"})]
    assert plant.body.mass == pytest.approx(0.7 * nominal["mass"])  # 0.7 of the nominal, not of 1.2 times it
    assert plant.body.k_eta == pytest.approx(0.9 * nominal["k_eta"])  # a factor not changed is kept
    assert plant.body.cD == pytest.approx(tuple(2.0 * nominal[k] for k in ("c_Dx", "c_Dy", "c_Dz")))
    assert plant.airframe.scales == {"mass_scale": 0.7, "drag_scale": 2.0, "motor_tau_scale": 1.0,
                                     "thrust_scale": 0.9}
    assert plant.wind_kind == "constant" and plant.wind_ned == pytest.approx([3.0, 0.0, 0.0])
    plant.step(None, DT, armed=False)  # a disarm does not stop the clock
    for _ in range(48):
        plant.step(None, DT, armed=True)
    assert len(plant.applied_changes) == 2
    plant.step(None, DT, armed=True)  # starts at 1.00 s
    assert plant.applied_changes[-1] == (pytest.approx(1.0), {"wind": "dryden:4"})
    assert plant.wind_kind == "dryden" and plant.wind_ned[0] != pytest.approx(0.0, abs=1e-6)


def test_the_linear_plant_flies_the_point_a_change_sets():
    vm = get_vehicle("px4")
    V = vm.model.V
    target = (1.0,) + (0.0,) * (V - 1)
    spec = "1:alpha=" + ",".join(f"{a:g}" for a in target)
    plant = LinearPlant(vm, FixedAlpha(np.full(V, 1.0 / V)), limits=Limits(), process_noise=np.zeros(8),
                        rng=np.random.default_rng(0), changes=[spec])
    for _ in range(30):  # disarmed: the clock has not started
        plant.step(None, DT, armed=False)
    seen = []
    for _ in range(200):
        plant.step(PlantSetpoint.hold(np.zeros(3), 0.0), DT, armed=True)
        seen.append(plant.alpha.copy())
    assert np.allclose(seen[99], 1.0 / V) and np.allclose(seen[100], target) and np.allclose(seen[-1], target)
    assert plant.applied_changes == [(pytest.approx(1.0), {"alpha": target})]


def test_the_state_machine_announces_each_change_in_a_statustext():
    pytest.importorskip("rotorpy", reason="the multirotor plant needs the 'sim' extra")
    vm = get_vehicle("px4")
    limits = Limits()
    params = Params(offboard_loss_timeout_s=1.0, failsafe="hold", limits=limits)
    options = PlantOptions(kind="multirotor", changes=("3:mass_scale=0.7,wind=constant:0,2,0",))
    alpha = FixedAlpha(np.full(vm.model.V, 1.0 / vm.model.V))
    plant = sitl_mock.make_plant(options, vm, alpha, limits=limits, process_noise=np.zeros(8),
                                 rng=np.random.default_rng(0), wind_rng=np.random.default_rng(1))
    sim = SimVehicle(vm, alpha, limits=limits, params=params, now=lambda: sim.time_s,
                     process_noise=np.zeros(8), rng=np.random.default_rng(0), plant=plant)
    for _ in range(50):  # half a second on the ground before arming
        sim.step()
    assert sim.arm() == 0 and sim.takeoff(2.0) == 0
    sim.drain_events()
    texts = []
    for _ in range(400):
        sim.step()
        texts += [(sev, text) for sev, text in sim.drain_events()[1] if "vehicle change" in text]
        if texts:
            break
    assert texts == [(SEV_NOTICE, "vehicle change at 3.00 s: mass_scale 0.70"),
                     (SEV_NOTICE, "vehicle change at 3.00 s: wind constant:0,2,0")]
    assert sim.time_s == pytest.approx(0.5 + 3.0 + DT)  # the step that started 3 s after arming
    assert all(len(text) <= 50 for _, text in texts)  # a STATUSTEXT's room


# --- (c) one flight through the command line --------------------------------------------------------------
@pytest.mark.slow
def test_a_change_in_mid_flight_through_offboard_fly(monkeypatch, caplog, capsys, tmp_path):
    pytest.importorskip("rotorpy", reason="the multirotor plant needs the 'sim' extra")
    from offboard.cli import main

    vehicles: list[MockVehicle] = []

    class Recorded(MockVehicle):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            vehicles.append(self)

    monkeypatch.setattr(sitl_mock, "MockVehicle", Recorded)  # the embedded mock is made through sitl_mock
    caplog.set_level(logging.INFO, logger="offboard.transports._mavlink")  # "vehicle: <STATUSTEXT>"
    log = tmp_path / "flight.csv"
    code = main(["fly", "--fast", "--json", "--quiet", "--plant", "multirotor", "--trajectory", "hover",
                 "--period", "6", "--seed", "3", "--change", "6:mass_scale=0.7", "--log", str(log)])
    out, err = capsys.readouterr()
    assert code == 0, err
    s = json.loads(out)
    assert s["completed"] and s["final_landed_state"] == "ON_GROUND" and not s["armed_at_end"]
    assert "change at 6 s after arming" in s["vehicle"]
    (vehicle,) = vehicles
    assert vehicle.plant.applied_changes == [(pytest.approx(6.0), {"mass_scale": 0.7})]
    assert vehicle.plant.body.mass == pytest.approx(0.7 * vehicle.plant.airframe.nominal["mass"])
    heard = [r.getMessage() for r in caplog.records if "vehicle change" in r.getMessage()]
    assert heard == ["vehicle: vehicle change at 6.00 s: mass_scale 0.70"], heard  # over MAVLink
    # mid-flight: 6 s after arming (on the vehicle's clock) the trajectory was being tracked
    with log.open() as f:
        rows = [r for r in csv.DictReader(f) if r["vehicle_time_s"] != "nan"]
    armed_s = next(float(r["vehicle_time_s"]) for r in rows if r["armed"] == "1")
    assert {r["phase"] for r in rows if 5.9 <= float(r["vehicle_time_s"]) - armed_s <= 6.1} == {"track"}
