"""MavsdkTransport against the mock vehicle on 127.0.0.1 (free ports, real time, every wait bounded)."""

from __future__ import annotations

import asyncio
import itertools
import logging
import math
import socket
import time
from collections.abc import AsyncIterator, Callable

import numpy as np
import pytest

from offboard.transports import CommandError, LinkError, Transport, VelocitySetpointNed
from offboard.transports._mavsdk import MavsdkTransport, body_from_ned, forward_native_log, px4_mode_name
from sitl_mock import MockConfig, MockVehicle, run_in_thread

OPEN_TIMEOUT_S = 5.0
TEST_TIMEOUT_S = 20.0


def _config(**kw: object) -> MockConfig:
    return MockConfig(url="udpin://127.0.0.1:0", model="px4", speed="realtime", **kw)


def _client_url(vehicle: MockVehicle) -> str:
    _host, port = vehicle.address
    return f"udpout://127.0.0.1:{port}"


@pytest.fixture
async def vehicle() -> AsyncIterator[MockVehicle]:
    async with MockVehicle(_config()) as v:
        yield v


@pytest.fixture
async def link(vehicle: MockVehicle) -> AsyncIterator[MavsdkTransport]:
    t = MavsdkTransport(_client_url(vehicle))
    await t.open(timeout_s=OPEN_TIMEOUT_S)
    try:
        yield t
    finally:
        await t.close()


async def _until(pred: Callable[[], bool], timeout_s: float, what: str) -> None:
    try:
        async with asyncio.timeout(timeout_s):
            while not pred():
                await asyncio.sleep(0.02)
    except TimeoutError:
        raise AssertionError(f"not within {timeout_s} s: {what}") from None


async def _stream(link: MavsdkTransport, sp: VelocitySetpointNed, duration_s: float,
                  period_s: float = 0.02) -> None:
    end = asyncio.get_running_loop().time() + duration_s
    while asyncio.get_running_loop().time() < end:
        await link.send_velocity(sp)
        await asyncio.sleep(period_s)


# --- no network -------------------------------------------------------------------------------------
@pytest.mark.parametrize("url", ["udp://:14540", "udpin://:14540", "udpin:127.0.0.1:14540", "tcp://1.2.3.4:5",
                                 "udpout://0.0.0.0:14540", "udpin://127.0.0.1", ""])
def test_rejects_bad_urls(url: str) -> None:
    with pytest.raises(ValueError):
        MavsdkTransport(url)


@pytest.mark.parametrize("timeout", [0.0, -1.0, math.nan, math.inf])
def test_rejects_bad_command_timeout(timeout: float) -> None:
    with pytest.raises(ValueError, match="command_timeout_s"):
        MavsdkTransport("udpin://0.0.0.0:14540", command_timeout_s=timeout)


def test_is_a_transport() -> None:
    t = MavsdkTransport("udpin://127.0.0.1:14540")
    assert isinstance(t, Transport)
    assert t.name == "mavsdk"
    assert t.latest is None


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.0, math.pi])
def test_body_from_ned_rotates_by_yaw(yaw: float) -> None:
    vn, ve = 1.5, -0.5
    fwd, right = body_from_ned(vn, ve, yaw)
    # Back into NED: nose direction (cos, sin) and right direction (-sin, cos).
    assert fwd * math.cos(yaw) - right * math.sin(yaw) == pytest.approx(vn)
    assert fwd * math.sin(yaw) + right * math.cos(yaw) == pytest.approx(ve)
    assert body_from_ned(0.0, 1.0, math.pi / 2) == pytest.approx((1.0, 0.0))


def test_px4_mode_names() -> None:
    from mavsdk.asyncio.plugins.telemetry import FlightMode

    assert px4_mode_name(FlightMode.HOLD) == "AUTO.LOITER"
    assert px4_mode_name(FlightMode.OFFBOARD) == "OFFBOARD"
    assert px4_mode_name(FlightMode.LAND) == "AUTO.LAND"
    assert px4_mode_name(FlightMode.TAKEOFF) == "AUTO.TAKEOFF"
    assert px4_mode_name(FlightMode.POSCTL) == "POSCTL"
    assert {px4_mode_name(m) for m in FlightMode} >= {"UNKNOWN", "MANUAL", "ALTCTL", "AUTO.RTL"}


async def test_calls_before_open_raise_link_error() -> None:
    t = MavsdkTransport("udpin://127.0.0.1:14540")
    with pytest.raises(LinkError):
        await t.arm()
    with pytest.raises(LinkError):
        await t.next_telemetry(timeout_s=0.1)
    await t.close()
    await t.close()


async def test_open_without_vehicle_raises_link_error() -> None:
    t = MavsdkTransport(f"udpout://127.0.0.1:{_free_udp_port()}")
    start = time.monotonic()
    with pytest.raises(LinkError, match="no autopilot"):
        await t.open(timeout_s=0.5)
    assert time.monotonic() - start < 2.0
    await t.close()  # closed by the failed open already; still fine
    with pytest.raises(RuntimeError):
        await t.open(timeout_s=0.5)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# --- against the mock -------------------------------------------------------------------------------
async def test_telemetry_is_fresh_and_matches_truth(vehicle: MockVehicle, link: MavsdkTransport) -> None:
    async with asyncio.timeout(TEST_TIMEOUT_S):
        loop = asyncio.get_running_loop()
        await _until(lambda: link.latest is not None and link.latest.is_finite(), 2.0, "a finite sample")
        samples = [await link.next_telemetry(timeout_s=1.0) for _ in range(10)]
        assert all(b.received_s > a.received_s for a, b in itertools.pairwise(samples))
        last = samples[-1]
        assert loop.time() - last.received_s < 0.1
        assert last.vehicle_time_s == last.received_s
        truth = vehicle.truth()
        np.testing.assert_allclose(last.state(), truth.state, atol=1e-3)
        status = link.status
        assert (status.armed, status.mode, status.landed_state) == (False, truth.mode, "ON_GROUND")
        assert loop.time() - status.heartbeat_s < 1.5
        # Rate requests reach the vehicle. Waiting for N samples, not counting them in a time window: a
        # sample cannot come sooner than the vehicle sends it (a lower bound on the time that no load can
        # break), and 20 samples at 100 Hz come far sooner than the 1.9 s they would take at 10 Hz.
        await link.set_telemetry_rate(10.0)
        await link.next_telemetry(timeout_s=1.0)
        start = loop.time()
        for _ in range(5):
            await link.next_telemetry(timeout_s=1.0)
        assert loop.time() - start >= 0.35, "5 samples at 10 Hz came faster than 10 Hz"
        await link.set_telemetry_rate(100.0)
        await link.next_telemetry(timeout_s=1.0)
        start = loop.time()
        for _ in range(20):
            await link.next_telemetry(timeout_s=1.0)
        assert loop.time() - start < 1.2, "20 samples at 100 Hz took as long as at 10 Hz"
        with pytest.raises(ValueError):
            await link.set_telemetry_rate(0.0)
        await link.set_telemetry_rate(1.0)
        await link.next_telemetry(timeout_s=1.0)
        await link.next_telemetry(timeout_s=1.5)  # in step with the new 1 Hz stream
        with pytest.raises(TimeoutError):
            await link.next_telemetry(timeout_s=0.05)  # the next one is 1 s away


async def test_a_busy_loop_never_reads_a_backlog() -> None:
    """Samples that piled up while the loop was blocked are skipped: only the newest is returned."""
    async with asyncio.timeout(TEST_TIMEOUT_S):
        with run_in_thread(_config(rate_hz=50.0)) as vehicle:
            t = MavsdkTransport(_client_url(vehicle))
            await t.open(timeout_s=OPEN_TIMEOUT_S)
            try:
                await t.next_telemetry(timeout_s=1.0)
                time.sleep(0.5)  # about 25 samples arrive meanwhile
                await t.next_telemetry(timeout_s=1.0)  # the newest of them, at once
                start = time.monotonic()
                await t.next_telemetry(timeout_s=1.0)
                await t.next_telemetry(timeout_s=1.0)
                # Two samples newer than the backlog take at least one period (20 ms); a queue would
                # have returned two old ones at once.
                assert time.monotonic() - start > 0.012
            finally:
                await t.close()


async def test_rejected_commands_raise_command_error(vehicle: MockVehicle, link: MavsdkTransport) -> None:
    async with asyncio.timeout(TEST_TIMEOUT_S):
        with pytest.raises(CommandError) as err:
            await link.start_offboard()  # no setpoint yet: MAVSDK refuses locally
        assert (err.value.command, err.value.result) == ("start_offboard", "NO_SETPOINT_SET")
        with pytest.raises(CommandError) as err:
            await link.takeoff(2.0)  # disarmed: the vehicle denies
        assert (err.value.command, err.value.result) == ("takeoff", "COMMAND_DENIED")
        assert vehicle.truth().mode != "OFFBOARD"
        with pytest.raises(ValueError):
            await link.takeoff(math.nan)
        before = vehicle.counters["setpoints"]
        for bad in (VelocitySetpointNed(math.nan, 0, 0, 0), VelocitySetpointNed(0, 0, 0, math.inf)):
            with pytest.raises(ValueError, match="finite"):
                await link.send_velocity(bad)
        await asyncio.sleep(0.2)
        assert vehicle.counters["setpoints"] == before == 0


async def test_arm_takeoff_offboard_hold_land_disarm(vehicle: MockVehicle, link: MavsdkTransport) -> None:
    async with asyncio.timeout(TEST_TIMEOUT_S):
        await _until(lambda: link.latest is not None and link.latest.is_finite(), 2.0, "a finite sample")
        await link.arm()
        assert vehicle.truth().armed
        await _until(lambda: link.status.armed, 1.5, "armed reported")

        await link.takeoff(1.0)
        await _until(lambda: vehicle.truth().mode == "AUTO.LOITER" and vehicle.truth().state[6] < -0.9, 4.0,
                     "climbed to 1 m")
        await _until(lambda: link.status.landed_state == "IN_AIR", 1.5, "in air reported")
        assert link.latest is not None and link.latest.position_ned_m[2] < -0.8

        # PX4 wants a setpoint stream for a while before it accepts OFFBOARD.
        await _stream(link, VelocitySetpointNed.zero(), 1.2)
        await link.start_offboard()
        assert vehicle.truth().mode == "OFFBOARD"
        await _until(lambda: link.status.mode == "OFFBOARD", 1.5, "OFFBOARD reported")
        # Turn the nose east-ish; the reported heading and rate follow the truth.
        await _stream(link, VelocitySetpointNed(0.0, 0.0, 0.0, 1.2), 1.2)
        tel, truth = link.latest, vehicle.truth()
        assert tel is not None
        assert 0.9 < truth.state[7] < 1.6
        assert tel.yaw_rad == pytest.approx(truth.state[7], abs=0.05)
        assert tel.yaw_rate_rad_s == pytest.approx(truth.state[3], abs=0.05)
        assert truth.state[3] == pytest.approx(1.2, abs=0.1)
        await _stream(link, VelocitySetpointNed.zero(), 0.3)

        # North in NED although the nose points east-ish: the body-frame rotation is right.
        start = vehicle.truth().state[4:7].copy()
        await _stream(link, VelocitySetpointNed(1.0, 0.0, 0.0, 0.0), 1.0)
        moved = vehicle.truth().state[4:7] - start
        assert moved[0] > 0.6, moved
        assert abs(moved[1]) < 0.1 * moved[0] and abs(moved[2]) < 0.1, moved
        np.testing.assert_allclose(vehicle.truth().setpoint[:2], [1.0, 0.0], atol=0.05)
        # the vehicle's echo of what it flies (MavlinkDirect), in NED although sent in the body frame
        echo = link.latest_target
        assert echo is not None and echo.received_s > link.latest.received_s - 0.5
        np.testing.assert_allclose(echo.velocity_ned_m_s, [1.0, 0.0, 0.0], atol=0.02)
        assert all(math.isnan(v) for v in echo.position_ned_m) and math.isnan(echo.yaw_rad)
        assert echo.yaw_rate_rad_s == pytest.approx(0.0, abs=1e-6)
        await link.set_target_rate(50.0)
        with pytest.raises(ValueError):
            await link.set_target_rate(0.0)
        t0 = asyncio.get_running_loop().time()
        seen: set[float] = set()
        while asyncio.get_running_loop().time() - t0 < 0.5:
            await link.send_velocity(VelocitySetpointNed(1.0, 0.0, 0.0, 0.0))
            if link.latest_target is not None:
                seen.add(link.latest_target.received_s)
            await asyncio.sleep(0.005)
        assert len(seen) > 15, len(seen)  # 50 Hz, not PX4's default 10 Hz

        await link.send_velocity(VelocitySetpointNed.zero())
        await link.hold()
        assert vehicle.truth().mode == "AUTO.LOITER"
        await _until(lambda: link.status.mode == "AUTO.LOITER", 1.5, "hold reported")

        await link.land()
        assert vehicle.truth().mode == "AUTO.LAND"
        await _until(lambda: vehicle.truth().landed_state == "ON_GROUND", 4.0, "landed")
        await link.disarm()
        assert not vehicle.truth().armed
        assert vehicle.counters["denied_commands"] == 0


async def test_close_zeroes_the_setpoint_and_stops_the_resend(vehicle: MockVehicle,
                                                             link: MavsdkTransport) -> None:
    async with asyncio.timeout(TEST_TIMEOUT_S):
        await _until(lambda: link.latest is not None and link.latest.is_finite(), 2.0, "a finite sample")
        await link.arm()  # on the ground, then OFFBOARD, as the flight loop does
        east = VelocitySetpointNed(0.0, 0.5, 0.0, 0.0)
        await _stream(link, east, 1.2)
        await link.start_offboard()
        await _stream(link, east, 0.3)
        assert vehicle.truth().mode == "OFFBOARD"
        np.testing.assert_allclose(vehicle.truth().setpoint[:2], [0.0, 0.5], atol=1e-6)
        # MAVSDK re-sends the last setpoint at 20 Hz by itself: wait for 5 re-sends (not a flood: >= 0.15 s).
        n0, t0 = vehicle.counters["setpoints"], time.monotonic()
        await _until(lambda: vehicle.counters["setpoints"] >= n0 + 5, 3.0, "MAVSDK re-sends the setpoint")
        assert time.monotonic() - t0 >= 0.15

        start = time.monotonic()
        await link.close()
        assert time.monotonic() - start < 1.0
        # the zero setpoint close() sends may still be on its way over loopback: let it land, then count
        await asyncio.sleep(0.05)
        n1 = vehicle.counters["setpoints"]
        await asyncio.sleep(0.3)
        assert vehicle.counters["setpoints"] == n1, "setpoints re-sent after close"
        truth = vehicle.truth()
        assert truth.mode == "OFFBOARD"  # until the vehicle's own offboard-loss timeout
        np.testing.assert_allclose(truth.setpoint[:2], [0.0, 0.0], atol=1e-6)  # zero was the last one
        with pytest.raises(LinkError):
            await link.send_velocity(VelocitySetpointNed.zero())
        with pytest.raises(LinkError):
            await link.next_telemetry(timeout_s=0.1)
        await link.close()
        await _until(lambda: vehicle.truth().mode == "AUTO.LOITER", 2.0, "offboard-loss failsafe")


async def test_close_wakes_a_waiter(link: MavsdkTransport) -> None:
    async with asyncio.timeout(TEST_TIMEOUT_S):
        await link.set_telemetry_rate(1.0)
        await link.next_telemetry(timeout_s=2.0)
        waiter = asyncio.create_task(link.next_telemetry(timeout_s=5.0))
        await asyncio.sleep(0)  # the waiter starts waiting (a close before that gives LinkError as well)
        await link.close()
        with pytest.raises(LinkError):
            await waiter


async def test_unanswered_command_times_out_and_close_still_returns() -> None:
    async with asyncio.timeout(TEST_TIMEOUT_S):
        async with MockVehicle(_config()) as vehicle:
            t = MavsdkTransport(_client_url(vehicle), command_timeout_s=0.3)
            await t.open(timeout_s=OPEN_TIMEOUT_S)
        # The vehicle is gone: MAVSDK keeps retrying the command for about 2 s.
        try:
            start = time.monotonic()
            with pytest.raises(CommandError) as err:
                await t.arm()
            assert (err.value.command, err.value.result) == ("arm", "TIMEOUT")
            assert time.monotonic() - start < 0.6
        finally:
            start = time.monotonic()
            await t.close()  # waits for MAVSDK to give up on the call, then destroys the instance
            assert time.monotonic() - start < 3.0


async def test_native_log_can_go_to_logging(vehicle: MockVehicle, caplog: pytest.LogCaptureFixture,
                                            capfd: pytest.CaptureFixture[str]) -> None:
    async with asyncio.timeout(TEST_TIMEOUT_S):
        capfd.readouterr()
        forward_native_log()
        try:
            with caplog.at_level(logging.DEBUG, logger="offboard._mavsdk.native"):
                t = MavsdkTransport(_client_url(vehicle))
                await t.open(timeout_s=OPEN_TIMEOUT_S)
                await t.close()
        finally:
            forward_native_log(False)
        assert any("MAVSDK version" in r.getMessage() for r in caplog.records)
        out, err = capfd.readouterr()
        assert "MAVSDK version" not in out + err
