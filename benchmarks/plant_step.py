"""Physics cost per 10 ms step of the mock's plants, lockstep speed, and the figures of the multirotor plant.

Run by hand: ``python benchmarks/plant_step.py [--steps N] [--no-flights]`` (needs the ``sim`` extra).

Prints

* the cost of one 10 ms step of the state machine and its plant, for the linear plant and the multirotor
  (each airframe, still air and ``dryden:3``), beside rotorpy's own ``Multirotor.step`` (scipy's adaptive
  RK45) for the same rigid body (target: multirotor physics at most 0.3 ms per step);
* per airframe and autopilot style (``px4``, ``pid``): hover error at 2 m over 10 s, and the 1 m/s north
  velocity step (90 % rise, overshoot and when, 5 % settling, and a crude first-order fit: the time constant
  to 63 % and the gain, against the built-in ``px4`` model's polytope, tau 0.30 s x 0.6..1.6 and gain
  0.8..1.2 on the north axis);
* the figure-8 with the built-in ``px4`` gains in lockstep on both plants, with and without ``dryden:3``, and
  on px4-sih behind the ``pid`` style: RMS and largest position error, and simulated seconds per wall
  second.
"""

import argparse
import asyncio
import math
import time

import numpy as np
from offboard_loop import fly  # the flight of benchmarks/offboard_loop.py (run from this folder)

from rrlqr.vehicles import get_vehicle
from sitl_mock import (
    AIRFRAMES,
    AUTOPILOTS,
    FixedAlpha,
    FlightMode,
    Limits,
    PlantOptions,
    make_plant,
)
from sitl_mock._vehicle import OffboardSetpoint, Params, SimVehicle

DT = 0.01


def sim_vehicle(options: PlantOptions) -> SimVehicle:
    vm = get_vehicle("px4")
    limits = Limits()
    alpha = FixedAlpha(np.full(vm.model.V, 1.0 / vm.model.V))
    plant = make_plant(options, vm, alpha, limits=limits, process_noise=np.zeros(8),
                       rng=np.random.default_rng(0), wind_rng=np.random.default_rng(1))
    box: dict = {}
    sim = SimVehicle(vm, alpha, limits=limits, params=Params(offboard_loss_timeout_s=1.0, failsafe="hold",
                                                            limits=limits),
                     now=lambda: box["sim"].time_s, process_noise=np.zeros(8), rng=np.random.default_rng(0),
                     plant=plant)
    box["sim"] = sim
    return sim


def hover(sim: SimVehicle, altitude: float = 2.0) -> None:
    sim.arm()
    sim.takeoff(altitude)
    for _ in range(800):
        sim.step()


def cost_ms(options: PlantOptions, steps: int) -> float:
    sim = sim_vehicle(options)
    hover(sim)
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step()
    return (time.perf_counter() - t0) / steps * 1e3


def rotorpy_step_ms(airframe: str, steps: int) -> float:
    from rotorpy.vehicles.multirotor import Multirotor

    from sitl_mock._multirotor import load_airframe

    params = load_airframe(airframe).true
    vehicle = Multirotor(params, control_abstraction="cmd_motor_speeds", aero=True)
    w = math.sqrt(params["mass"] * 9.81 / (4 * params["k_eta"]))
    state = {"x": np.array([0.0, 0.0, 2.0]), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]),
             "w": np.zeros(3), "wind": np.zeros(3), "rotor_speeds": np.full(4, w)}
    ctrl = {"cmd_motor_speeds": np.full(4, w)}
    t0 = time.perf_counter()
    for _ in range(steps):
        state = vehicle.step(state, ctrl, DT)
    return (time.perf_counter() - t0) / steps * 1e3


def step_figures(airframe: str, autopilot: str) -> str:
    sim = sim_vehicle(PlantOptions(kind="multirotor", airframe=airframe, autopilot=autopilot))
    hover(sim)
    err = []
    for _ in range(1000):
        sim.step()
        err.append(np.linalg.norm(sim.state[4:7] - [0.0, 0.0, -2.0]))
    sp = OffboardSetpoint(np.ones(3, dtype=bool), np.array([1.0, 0.0, 0.0]), np.zeros(3, dtype=bool),
                          np.zeros(3), None, 0.0)
    sim.offboard_setpoint(sp)
    sim._stream_start_s = sim.time_s - 2.0  # a stream has been arriving
    sim.set_mode(FlightMode.OFFBOARD)
    v = []
    for _ in range(1200):
        sim.offboard_setpoint(sp)
        sim.step()
        v.append(sim.state[0])
    v_a, t = np.array(v), np.arange(1, 1201) * DT
    rise = t[np.argmax(v_a >= 0.9)]
    overshoot = max(0.0, v_a.max() - 1.0)
    outside = np.nonzero(np.abs(v_a - 1.0) > 0.05)[0]
    settle = t[outside[-1]] + DT if outside.size else 0.0
    gain = float(np.mean(v_a[t > 10.0]))
    tau = t[np.argmax(v_a >= (1 - math.exp(-1)) * gain)]
    inside = 0.18 <= tau <= 0.48 and 0.8 <= gain <= 1.2
    return (f"{airframe:12s} {autopilot:4s} hover max error {100 * max(err):.2f} cm, saturated steps "
            f"{sim.saturated_steps}; 1 m/s step: 90 % rise {rise:.2f} s, overshoot {100 * overshoot:.1f} % "
            f"at {t[np.argmax(v_a)]:.2f} s, "
            f"5 % settling {settle:.2f} s; fit tau {tau:.2f} s, gain {gain:.3f}: "
            f"{'inside' if inside else 'outside'} the px4 polytope")


async def fly_8(plant: PlantOptions) -> tuple[dict, float, float]:
    """The 8 in lockstep on ``plant`` (the offboard-loop benchmark's flight): summary, wall s, simulated s."""
    return await fly("fast", 12.0, "pymavlink", plant=plant, seed=3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=3000, help="steps per timing (default 3000)")
    ap.add_argument("--no-flights", action="store_true", help="skip the figure-8 flights")
    args = ap.parse_args()
    print("cost of one 10 ms step (state machine + plant), ms:")
    print(f"  linear (px4 model)                 {cost_ms(PlantOptions(), args.steps):.4f}")
    for af in AIRFRAMES:
        still = cost_ms(PlantOptions(kind="multirotor", airframe=af), args.steps)
        gusty = cost_ms(PlantOptions(kind="multirotor", airframe=af, wind="dryden:3"), args.steps)
        ref = rotorpy_step_ms(af, max(args.steps // 10, 50))
        print(f"  multirotor {af:12s}            {still:.4f} (dryden:3 {gusty:.4f}); rotorpy's "
              f"Multirotor.step alone {ref:.3f}")
    print("multirotor figures (px4: PX4 default gains; pid: the pid style's):")
    for af in AIRFRAMES:
        for style in AUTOPILOTS:
            print("  " + step_figures(af, style))
    if args.no_flights:
        return
    print("figure-8 (12 s lap, built-in px4 gains), lockstep, pymavlink:")
    cases = [("linear", PlantOptions())]
    for af in ("px4-sih", "hummingbird"):
        for wind in ("none", "dryden:3"):
            cases.append((f"multirotor {af}, wind {wind}", PlantOptions(kind="multirotor", airframe=af,
                                                                       wind=wind)))
    cases.append(("multirotor px4-sih, pid autopilot", PlantOptions(kind="multirotor", autopilot="pid")))
    for name, plant in cases:
        s, wall, sim = asyncio.run(fly_8(plant))
        print(f"  {name:36s} RMS {s['rms_position_error_m']:.4f} m, max {s['max_position_error_m']:.4f} m, "
              f"{'landed' if s['final_landed_state'] == 'ON_GROUND' else s['final_landed_state']}; "
              f"{sim:.1f} s simulated in {wall:.1f} s: {sim / wall:.1f}x real time")


if __name__ == "__main__":
    main()
