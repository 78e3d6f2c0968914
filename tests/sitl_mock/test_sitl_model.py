"""The mock's motion is the model's: reported positions equal an offline run of PolytopicModel.step."""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest
from conftest import PX4_OFFBOARD, Gcs

from rrlqr.vehicles import get_vehicle
from sitl_mock import MockConfig, MockVehicle

N_STEPS = 300


def _setpoint(j: int) -> tuple[float, float, float, float]:
    """A varied command that stays inside the default limits and keeps climbing (no ground contact)."""
    return (2.0 * math.sin(0.05 * j), 1.5 * math.cos(0.03 * j), -1.0 + 0.5 * math.sin(0.1 * j),
            0.5 * math.sin(0.02 * j))


async def _wait_until(cond, timeout: float = 5.0) -> None:
    async with asyncio.timeout(timeout):
        while not cond():
            await asyncio.sleep(0.005)


async def _fly_lockstep(gcs: Gcs, vehicle: MockVehicle) -> tuple[int, list[tuple[float, ...]],
                                                                 dict[int, tuple]]:
    """Arm, pre-stream, switch to OFFBOARD, then answer each LOCAL_POSITION_NED with the next setpoint.

    Returns the step at which OFFBOARD began, the setpoints sent after it, and the reported
    LOCAL_POSITION_NED by step number (time_boot_ms / 10).
    """
    await gcs.wait_for("HEARTBEAT", timeout=3.0)
    assert await gcs.command(400, 1.0) == 0
    gcs.on_message = lambda m: m.get_type() == "LOCAL_POSITION_NED" and gcs.velocity(0.0, 0.0, 0.0)
    gcs.velocity(0.0, 0.0, 0.0)
    await _wait_until(lambda: vehicle.truth().time_s >= 1.2)
    gcs.on_message = None
    await asyncio.sleep(0.05)  # the last answer lands; the vehicle idles (fast_idle_s is long)
    k0 = vehicle.truth().step
    assert await gcs.set_mode(PX4_OFFBOARD) == 0
    assert vehicle.truth().mode == "OFFBOARD" and vehicle.truth().step == k0
    sent: list[tuple[float, ...]] = []
    reports: dict[int, tuple] = {}
    done = asyncio.Event()

    def answer(m) -> None:
        if m.get_type() != "LOCAL_POSITION_NED":
            return
        reports[round(m.time_boot_ms / 10)] = (m.x, m.y, m.z, m.vx, m.vy, m.vz)
        if len(sent) < N_STEPS:
            sent.append(_setpoint(len(sent)))
            gcs.velocity(*sent[-1])
        else:
            done.set()

    gcs.on_message = answer
    sent.append(_setpoint(0))
    gcs.velocity(*sent[0])
    async with asyncio.timeout(10.0):
        await done.wait()
    gcs.on_message = None
    return k0, sent, reports


async def test_reported_positions_equal_an_offline_simulation(gcs: Gcs) -> None:
    alpha = (0.1, 0.2, 0.3, 0.4)
    cfg = MockConfig(url=f"udpout://127.0.0.1:{gcs.address[1]}", speed="fast", rate_hz=100.0,
                     alpha="fixed:" + ",".join(map(str, alpha)), fast_idle_s=1.0)
    async with MockVehicle(cfg) as vehicle:
        k0, sent, reports = await _fly_lockstep(gcs, vehicle)
        truth = vehicle.truth()
        history = vehicle.history
    assert truth.step == k0 + N_STEPS, "every step was driven by one setpoint"
    vm = get_vehicle("px4")
    s = np.zeros(8)  # on the ground, armed, holding: the state is exactly zero before OFFBOARD
    on_wire = np.asarray(sent, dtype=np.float32).astype(float)  # setpoint fields are float32 on the wire
    worst = 0.0
    for j, sp in enumerate(on_wire):
        s = vm.model.step(s, vm.input_from_setpoint(sp), np.asarray(alpha))
        got = np.asarray(reports[k0 + j + 1], dtype=np.float32)
        want = s[[4, 5, 6, 0, 1, 2]].astype(np.float32)
        np.testing.assert_array_equal(got, want, err_msg=f"step {j + 1} after OFFBOARD")
        worst = max(worst, float(np.max(np.abs(got.astype(float) - s[[4, 5, 6, 0, 1, 2]]))))
    np.testing.assert_array_equal(truth.state, s)  # bit for bit in float64
    np.testing.assert_array_equal([h.u for h in history[-N_STEPS:]], on_wire)
    assert worst < 1e-5  # only float32 rounding of the telemetry
    north = [reports[k0 + j + 1][0] for j in range(N_STEPS)]
    assert s[6] < -2.5 and max(north) > 0.5 and abs(s[7]) > 0.01  # it really flew


async def test_random_alpha_motion_replays_offline_from_the_history(gcs: Gcs) -> None:
    cfg = MockConfig(url=f"udpout://127.0.0.1:{gcs.address[1]}", speed="fast", rate_hz=100.0, alpha="random",
                     seed=3, fast_idle_s=1.0)
    async with MockVehicle(cfg) as vehicle:
        k0, _, reports = await _fly_lockstep(gcs, vehicle)
        history = vehicle.history
        truth = vehicle.truth()
    vm = get_vehicle("px4")
    steps = {round(h.time_s / vm.dt): h for h in history}
    s = steps[k0].state.copy()
    np.testing.assert_array_equal(s, np.zeros(8))
    alphas = []
    for k in range(k0 + 1, k0 + N_STEPS + 1):
        h = steps[k]
        s = vm.model.step(s, h.u, h.alpha)
        alphas.append(h.alpha)
        np.testing.assert_array_equal(h.state, s)
        np.testing.assert_array_equal(np.asarray(reports[k], dtype=np.float32),
                                      s[[4, 5, 6, 0, 1, 2]].astype(np.float32))
    np.testing.assert_array_equal(truth.state, s)
    a = np.array(alphas)
    assert np.all(a >= 0) and np.allclose(a.sum(axis=1), 1.0) and a.std(axis=0).min() > 0.1


async def test_quadrotor_model_takes_normalized_commands(gcs: Gcs) -> None:
    """The paper's model: the velocity setpoint (m/s) becomes u = input_gain * setpoint."""
    cfg = MockConfig(url=f"udpout://127.0.0.1:{gcs.address[1]}", model="quadrotor", speed="fast",
                     rate_hz=100.0, alpha="fixed:0.5,0.5", fast_idle_s=1.0)
    async with MockVehicle(cfg) as vehicle:
        _, sent, _ = await _fly_lockstep(gcs, vehicle)
        history = vehicle.history
    vm = get_vehicle("quadrotor")
    on_wire = np.asarray(sent, dtype=np.float32).astype(float)
    np.testing.assert_array_equal([h.setpoint for h in history[-N_STEPS:]], on_wire)
    np.testing.assert_array_equal([h.u for h in history[-N_STEPS:]], on_wire * vm.input_gain)


async def test_process_and_measurement_noise(gcs: Gcs) -> None:
    sigma_p, sigma_m = 0.002, 0.05
    cfg = MockConfig(url=f"udpout://127.0.0.1:{gcs.address[1]}", speed="fast", rate_hz=100.0, alpha="fixed",
                     seed=11, fast_idle_s=1.0, process_noise_std=sigma_p, measurement_noise_std=sigma_m)
    async with MockVehicle(cfg) as vehicle:
        k0, _, reports = await _fly_lockstep(gcs, vehicle)
        steps = {round(h.time_s / 0.01): h for h in vehicle.history}
    vm = get_vehicle("px4")
    kicks, errors = [], []
    # from 10 steps after OFFBOARD: clear of the ground, whose contact (with noise) clamps the first steps
    for k in range(k0 + 10, k0 + N_STEPS + 1):
        h, prev = steps[k], steps[k - 1]
        kicks.append(h.state - vm.model.step(prev.state, h.u, h.alpha))
        errors.append(np.asarray(reports[k]) - h.state[[4, 5, 6, 0, 1, 2]])
    kicks_a, errors_a = np.array(kicks), np.array(errors)
    np.testing.assert_allclose(kicks_a[:, 4:], 0.0, atol=1e-12)  # process noise enters the velocities only
    assert kicks_a[:, :4].std() == pytest.approx(sigma_p, rel=0.15)
    assert errors_a.std() == pytest.approx(sigma_m, rel=0.15) and abs(errors_a.mean()) < 0.01
