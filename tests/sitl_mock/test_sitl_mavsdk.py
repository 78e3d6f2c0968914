"""MAVSDK 4.1 (the ``mavsdk`` package) takes the mock for a PX4 autopilot and flies it in offboard."""

from __future__ import annotations

import asyncio
import socket
import time
from collections.abc import AsyncIterator

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode as MavsdkMode
from mavsdk.asyncio.plugins.telemetry import LandedState as MavsdkLanded
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from sitl_mock import MockConfig, MockVehicle


async def _first(stream: AsyncIterator, pred=lambda v: True, timeout: float = 5.0):
    """The first value of a MAVSDK stream satisfying ``pred`` (the stream is closed after)."""
    async with asyncio.timeout(timeout):
        async for value in stream:
            if pred(value):
                await stream.aclose()
                return value
    raise AssertionError("stream ended")


async def _autopilot(mavsdk: Mavsdk, url: str):
    await mavsdk.add_any_connection(url)
    system = await mavsdk.first_autopilot(timeout_s=5.0)
    assert system is not None, "MAVSDK did not discover the mock as an autopilot"
    return system


def _ground_station() -> Mavsdk:
    return Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))


async def test_mavsdk_discovers_arms_flies_offboard_and_reads_back(plant: str) -> None:
    # real time: MAVSDK re-sends the setpoint at 20 Hz on its own clock, and a lockstep vehicle steps once per
    # setpoint (the pairing offboard refuses), so its clock would run at a fifth of real time
    cfg = MockConfig(url="udpin://127.0.0.1:0", speed="realtime", alpha="random", seed=2, plant=plant)
    async with MockVehicle(cfg) as vehicle, _ground_station() as mavsdk:
        t0 = time.monotonic()
        system = await _autopilot(mavsdk, vehicle.client_url)
        t_found = time.monotonic() - t0
        telemetry, action, offboard = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
        assert await _first(telemetry.subscribe_armed()) is False
        assert await _first(telemetry.subscribe_landed_state()) == MavsdkLanded.ON_GROUND
        await action.arm()
        assert await _first(telemetry.subscribe_armed(), lambda a: a) is True
        assert vehicle.truth().armed
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await asyncio.sleep(1.2)  # MAVSDK re-sends the setpoint at 20 Hz: more than a second of stream
        await offboard.start()
        assert await _first(telemetry.subscribe_flight_mode(), lambda m: m == MavsdkMode.OFFBOARD)
        t_start = vehicle.truth().time_s
        pv = None
        async with asyncio.timeout(10.0):
            while vehicle.truth().time_s < t_start + 2.0:
                await offboard.set_velocity_ned(VelocityNedYaw(1.0, -0.5, -1.0, 0.0))
                pv = await telemetry.position_velocity_ned()
                await asyncio.sleep(0.02)
        assert pv is not None
        truth = vehicle.truth()
        assert pv.velocity.north_m_s == pytest.approx(1.0, abs=0.1)
        assert pv.velocity.east_m_s == pytest.approx(-0.5, abs=0.1)
        assert pv.velocity.down_m_s == pytest.approx(-1.0, abs=0.1)
        assert pv.position.north_m == pytest.approx(truth.state[4], abs=0.1)
        assert pv.position.down_m == pytest.approx(truth.state[6], abs=0.1)
        assert truth.state[4] > 1.2 and truth.state[6] < -1.2
        assert await _first(telemetry.subscribe_landed_state(), lambda s: s == MavsdkLanded.IN_AIR)
        await offboard.stop()  # PX4 goes to Hold
        assert await _first(telemetry.subscribe_flight_mode(), lambda m: m == MavsdkMode.HOLD)
        assert vehicle.truth().mode == "AUTO.LOITER"
        assert await action.get_takeoff_altitude() == pytest.approx(2.5)  # a PX4 parameter read
    assert t_found < 2.0
    assert vehicle.counters["rx_malformed"] == 0 and vehicle.counters["rx_handler_errors"] == 0


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def test_mavsdk_in_px4_sitl_layout_takes_off_and_lands(plant: str) -> None:
    """The vehicle sends to a listening MAVSDK (udpout, as PX4 SITL does); takeoff, hold, land, disarm."""
    port = _free_udp_port()
    cfg = MockConfig(url=f"udpout://127.0.0.1:{port}", speed="fast", alpha="fixed", plant=plant)
    async with MockVehicle(cfg) as vehicle, _ground_station() as mavsdk:
        system = await _autopilot(mavsdk, f"udpin://127.0.0.1:{port}")
        telemetry, action = TelemetryAsync(system), ActionAsync(system)
        await action.set_takeoff_altitude(1.5)
        assert vehicle.params["MIS_TAKEOFF_ALT"] == 1.5
        await action.arm()
        await action.takeoff()
        assert await _first(telemetry.subscribe_flight_mode(), lambda m: m == MavsdkMode.TAKEOFF)
        assert await _first(telemetry.subscribe_flight_mode(), lambda m: m == MavsdkMode.HOLD, timeout=6.0)
        assert vehicle.truth().state[6] == pytest.approx(-1.5, abs=0.12)
        await action.land()
        assert await _first(telemetry.subscribe_landed_state(), lambda s: s == MavsdkLanded.LANDING)
        assert await _first(telemetry.subscribe_armed(), lambda a: not a, timeout=8.0) is False
        truth = vehicle.truth()
        assert truth.landed_state == "ON_GROUND" and truth.state[6] == 0.0
