"""A plain pymavlink ground station against the mock: discovery, commands, offboard, failsafe, states."""

from __future__ import annotations

import asyncio
import math
import socket
import struct
import time

import numpy as np
import pytest
from conftest import PX4_HOLD, PX4_LAND, PX4_OFFBOARD, Gcs
from pymavlink.dialects.v20 import common as mavlink

from sitl_mock import FlightMode, Limits, MockConfig, MockVehicle

ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED = 0, 1, 2, 3
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
NAN6 = [math.nan] * 6  # NAV_TAKEOFF params 1-6 as MAVSDK sends them; param7 = altitude AMSL


def _fast(gcs: Gcs, **kw) -> MockConfig:
    kw.setdefault("alpha", "fixed")
    kw.setdefault("rate_hz", 100.0)
    return MockConfig(url=f"udpout://127.0.0.1:{gcs.address[1]}", speed="fast", **kw)


def _clock(gcs: Gcs, sp=(0.0, 0.0, 0.0, 0.0)) -> None:
    """Answer every LOCAL_POSITION_NED with a setpoint: in fast mode this runs the simulation flat out.

    ``gcs.last_answered_ms`` keeps the time_boot_ms of the last report answered (the vehicle's time when
    that setpoint arrived).
    """
    def answer(m) -> None:
        if m.get_type() == "LOCAL_POSITION_NED":
            gcs.last_answered_ms = m.time_boot_ms  # type: ignore[attr-defined]
            gcs.velocity(*sp)

    gcs.on_message = answer
    gcs.velocity(*sp)


async def _until(cond, timeout: float = 5.0) -> None:
    async with asyncio.timeout(timeout):
        while not cond():
            await asyncio.sleep(0.002)


async def _into_offboard(gcs: Gcs, vehicle: MockVehicle) -> None:
    await gcs.wait_for("HEARTBEAT")
    assert await gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    _clock(gcs)
    await _until(lambda: vehicle.truth().time_s > 1.1)
    assert await gcs.set_mode(PX4_OFFBOARD) == ACCEPTED


async def test_discovery_identity_and_requests(gcs: Gcs) -> None:
    async with MockVehicle(_fast(gcs)) as vehicle:
        hb = await gcs.wait_for("HEARTBEAT", timeout=2.0)
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
        assert (hb.type, hb.autopilot) == (mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & ARMED
        assert hb.custom_mode == FlightMode.AUTO_LOITER.custom_mode == (4 << 16) | (3 << 24)
        ess = await gcs.wait_for("EXTENDED_SYS_STATE", timeout=2.0)
        assert ess.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        lpn = await gcs.wait_for("LOCAL_POSITION_NED")
        assert (lpn.x, lpn.y, lpn.z) == (0.0, 0.0, 0.0)
        await gcs.wait_for("ATTITUDE")
        waiting = asyncio.create_task(gcs.wait_for("AUTOPILOT_VERSION"))
        await asyncio.sleep(0)
        assert await gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148) == ACCEPTED
        ver = await waiting
        assert ver.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert ver.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        waiting = asyncio.create_task(gcs.wait_for("HOME_POSITION"))
        await asyncio.sleep(0)
        assert await gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 242) == ACCEPTED
        home = await waiting
        assert (home.latitude, home.longitude, home.altitude) == (473977420, 85455940, 488000)
        for unknown in (31337, mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH):
            assert await gcs.command(unknown, 1, 2, 3) == UNSUPPORTED
        assert await gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 9999) == UNSUPPORTED
        assert vehicle.counters["unsupported_commands"] == 4


async def test_arm_offboard_stream_and_read_back_in_real_time(gcs: Gcs, plant: str) -> None:
    """The pymavlink client flies at 50 Hz on the wall clock and reads position and velocity back."""
    cfg = MockConfig(url=f"udpout://127.0.0.1:{gcs.address[1]}", speed="realtime", alpha="random", seed=1,
                     plant=plant)
    async with MockVehicle(cfg) as vehicle:
        await gcs.wait_for("HEARTBEAT", timeout=2.0)
        assert await gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
        await _until(lambda: gcs.latest["HEARTBEAT"].base_mode & ARMED, timeout=1.0)  # sent on the change
        assert gcs.latest["HEARTBEAT"].system_status == mavlink.MAV_STATE_ACTIVE
        lpns: list = []
        gcs.on_message = lambda m: m.get_type() == "LOCAL_POSITION_NED" and lpns.append((time.monotonic(), m))
        sp = [0.0, 0.0, 0.0]

        async def stream() -> None:
            while True:
                gcs.velocity(*sp)
                await asyncio.sleep(0.02)

        async with asyncio.TaskGroup() as tg:
            streamer = tg.create_task(stream())
            await asyncio.sleep(1.2)
            assert await gcs.set_mode(PX4_OFFBOARD) == ACCEPTED
            await _until(lambda: gcs.latest["HEARTBEAT"].custom_mode == FlightMode.OFFBOARD.custom_mode,
                         timeout=0.5)
            sp[:] = [1.0, 0.0, -0.5]
            t_start, n_start = time.monotonic(), len(lpns)
            await asyncio.sleep(2.0)
            t_end, n_end = time.monotonic(), len(lpns)
            streamer.cancel()
        gcs.on_message = None
        truth = vehicle.truth()
    last = lpns[-1][1]
    # 2 s after the step PX4's velocity PID still overshoots by about 10 % (its I term) and has lagged the
    # step by about half a metre (1.47 m flown at 2 s in the multirotor's step test)
    tol, lag = (0.05, 0.0) if plant == "linear" else (0.12, 0.5)
    assert last.vx == pytest.approx(1.0, abs=tol) and last.vz == pytest.approx(-0.5, abs=tol)
    assert last.x == pytest.approx(1.0 * (2.0 - lag), abs=0.6)
    assert last.z == pytest.approx(-0.5 * 2.0, abs=0.4)
    assert truth.mode == "OFFBOARD" and truth.landed_state == "IN_AIR" and truth.armed
    rate = (n_end - n_start) / (t_end - t_start)
    assert 40.0 < rate < 60.0, rate
    # time_boot_ms follows the wall clock at 50 Hz steps of 20 ms
    (w0, m0), (w1, m1) = lpns[n_start], lpns[n_end - 1]
    assert (m1.time_boot_ms - m0.time_boot_ms) / 1000.0 == pytest.approx(w1 - w0, abs=0.1)
    stamps = np.diff([m.time_boot_ms for _, m in lpns])
    assert np.all(stamps > 0) and np.median(stamps) == 20


async def test_offboard_is_denied_without_a_setpoint_stream(gcs: Gcs, plant: str) -> None:
    async with MockVehicle(_fast(gcs, plant=plant)) as vehicle:
        await gcs.wait_for("HEARTBEAT", timeout=2.0)
        assert await gcs.set_mode(PX4_OFFBOARD) == TEMPORARILY_REJECTED
        assert await gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
        assert await gcs.set_mode(PX4_OFFBOARD) == TEMPORARILY_REJECTED
        assert any("Offboard denied" in t for t in gcs.statustexts)
        _clock(gcs)  # setpoints at 100 Hz of simulated time ...
        await _until(lambda: vehicle.truth().time_s > 0.5)
        gcs.on_message = None
        await asyncio.sleep(0.02)
        t = vehicle.truth().time_s
        assert await gcs.set_mode(PX4_OFFBOARD) == TEMPORARILY_REJECTED, f"after {t:.2f} s of setpoints"
        _clock(gcs)  # ... for about a second
        await _until(lambda: vehicle.truth().time_s > 1.15)
        assert await gcs.set_mode(PX4_OFFBOARD) == ACCEPTED
        assert vehicle.truth().mode == "OFFBOARD"
        gcs.on_message = None


@pytest.mark.parametrize("failsafe", ["hold", "land"])
async def test_offboard_loss_triggers_the_failsafe(gcs: Gcs, failsafe: str, plant: str) -> None:
    cfg = _fast(gcs, failsafe=failsafe, offboard_loss_timeout_s=1.0, plant=plant)
    async with MockVehicle(cfg) as vehicle:
        await _into_offboard(gcs, vehicle)
        _clock(gcs, (0.0, 0.0, -2.0, 0.0))
        await _until(lambda: vehicle.truth().state[6] < -1.5)
        gcs.on_message = None  # the controller dies
        await asyncio.sleep(0.02)
        t_last = gcs.last_answered_ms / 1000.0  # type: ignore[attr-defined]
        expected = FlightMode.AUTO_LOITER if failsafe == "hold" else FlightMode.AUTO_LAND
        before_ms: list[int] = []

        def left_offboard(m) -> bool:
            if m.custom_mode == FlightMode.OFFBOARD.custom_mode:
                return False
            # the mode change's heartbeat goes out before that step's telemetry: the latest sample is the
            # step before (the vehicle flies on at its own pace once in Hold or Land, so its clock now says
            # nothing)
            before_ms.append(gcs.latest["LOCAL_POSITION_NED"].time_boot_ms)
            return True

        hb = await gcs.wait_for("HEARTBEAT", left_offboard, timeout=3.0)
        t_failsafe = before_ms[0] / 1000.0 + vehicle.dt
        assert hb.custom_mode == expected.custom_mode and hb.base_mode & ARMED
        # loss detected at the first step more than COM_OF_LOSS_T after the last setpoint (read a step late)
        assert 1.0 < t_failsafe - t_last <= 1.0 + 0.04, (t_last, t_failsafe)
        word = "Hold" if failsafe == "hold" else "Land"
        await _until(lambda: any("Failsafe" in t and word in t for t in gcs.statustexts), timeout=1.0)
        assert vehicle.counters["failsafes"] == 1 and vehicle.truth().mode == expected
        if failsafe == "hold":
            _clock(gcs)  # setpoints outside OFFBOARD only advance the clock
            await _until(lambda: vehicle.truth().time_s > t_failsafe + 5.0, timeout=5.0)
            truth = vehicle.truth()
            assert truth.mode == "AUTO.LOITER" and truth.landed_state == "IN_AIR"
            assert abs(truth.state[2]) < 0.05 and truth.state[6] < -1.5  # holding, not drifting
        else:
            ess = await gcs.wait_for("EXTENDED_SYS_STATE", timeout=2.0)
            assert ess.landed_state == mavlink.MAV_LANDED_STATE_LANDING
            _clock(gcs)
            hb = await gcs.wait_for("HEARTBEAT", lambda m: not m.base_mode & ARMED, timeout=5.0)
            truth = vehicle.truth()
            assert not truth.armed and truth.landed_state == "ON_GROUND" and truth.state[6] == 0.0
            await _until(lambda: any("Disarmed: landed" in t for t in gcs.statustexts), timeout=1.0)
        gcs.on_message = None


async def test_takeoff_hold_land_and_states_are_truthful(gcs: Gcs, plant: str) -> None:
    landed: list[int] = []
    modes: list[tuple[int, bool]] = []
    async with MockVehicle(_fast(gcs, plant=plant)) as vehicle:
        await gcs.wait_for("HEARTBEAT", timeout=2.0)

        def watch(m) -> None:
            if m.get_type() == "EXTENDED_SYS_STATE" and (not landed or landed[-1] != m.landed_state):
                landed.append(m.landed_state)
            if m.get_type() == "HEARTBEAT":
                now = (m.custom_mode, bool(m.base_mode & ARMED))
                if not modes or modes[-1] != now:
                    modes.append(now)
            if m.get_type() == "LOCAL_POSITION_NED":
                gcs.velocity(0.0, 0.0, 0.0)  # the clock

        gcs.on_message = watch
        assert await gcs.command(mavlink.MAV_CMD_NAV_TAKEOFF, *NAN6, 488.0 + 3.0) == DENIED  # disarmed
        assert await gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
        gcs.velocity(0.0, 0.0, 0.0)
        assert await gcs.command(mavlink.MAV_CMD_NAV_TAKEOFF, *NAN6, 488.0 + 3.0) == ACCEPTED
        await _until(lambda: vehicle.truth().mode == "AUTO.LOITER", timeout=5.0)
        t_hold = vehicle.truth().time_s
        await _until(lambda: vehicle.truth().time_s > t_hold + 3.0)
        truth = vehicle.truth()
        assert truth.state[6] == pytest.approx(-3.0, abs=0.05) and truth.landed_state == "IN_AIR"
        assert await gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == DENIED  # not in the air
        assert await gcs.command(mavlink.MAV_CMD_NAV_LAND) == ACCEPTED
        await _until(lambda: not vehicle.truth().armed, timeout=5.0)
        await gcs.wait_for("EXTENDED_SYS_STATE", timeout=3.0)
        gcs.on_message = None
        truth = vehicle.truth()
    assert truth.landed_state == "ON_GROUND" and truth.mode == "AUTO.LOITER" and truth.state[6] == 0.0
    L = mavlink
    assert landed == [L.MAV_LANDED_STATE_ON_GROUND, L.MAV_LANDED_STATE_TAKEOFF, L.MAV_LANDED_STATE_IN_AIR,
                      L.MAV_LANDED_STATE_LANDING, L.MAV_LANDED_STATE_ON_GROUND]
    hold, takeoff, land = (FlightMode.AUTO_LOITER.custom_mode, FlightMode.AUTO_TAKEOFF.custom_mode,
                           FlightMode.AUTO_LAND.custom_mode)
    # armed, TAKEOFF, Hold at altitude, LAND, then disarmed on the ground (and back to Hold to re-arm)
    assert modes == [(hold, True), (takeoff, True), (hold, True), (land, True), (hold, False)]


async def test_message_intervals_in_simulated_time(gcs: Gcs) -> None:
    async with MockVehicle(_fast(gcs)) as vehicle:
        await gcs.wait_for("HEARTBEAT", timeout=2.0)
        lpn_id = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED

        async def count_over_one_second() -> int:
            stamps: list[int] = []
            t0 = vehicle.truth().time_s

            def on(m) -> None:
                if m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms / 1000 > t0 + 1e-6:
                    stamps.append(m.time_boot_ms)
                # the clock: one setpoint per ATTITUDE (which stays at 100 Hz) for one simulated second
                if m.get_type() == "ATTITUDE" and m.time_boot_ms / 1000 < t0 + 1.0 - 1e-6:
                    gcs.velocity(0, 0, 0)

            gcs.on_message = on
            gcs.velocity(0, 0, 0)
            await _until(lambda: vehicle.truth().time_s >= t0 + 1.0 - 1e-9)
            await asyncio.sleep(0.05)
            gcs.on_message = None
            return sum(1 for s in stamps if s / 1000 <= t0 + 1.0 + 1e-6)

        assert await count_over_one_second() == 100
        assert await gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, lpn_id, 50_000) == ACCEPTED
        assert await count_over_one_second() == 20
        waiting = asyncio.create_task(gcs.wait_for("MESSAGE_INTERVAL"))
        await asyncio.sleep(0)
        assert await gcs.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, lpn_id) == ACCEPTED
        assert (await waiting).interval_us == 50_000
        assert await gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, lpn_id, -1) == ACCEPTED
        assert await count_over_one_second() == 0
        assert await gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, lpn_id, 0) == ACCEPTED  # default
        assert await count_over_one_second() == 100
        assert await gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 147, 100_000) == UNSUPPORTED
        assert await gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, -1) == DENIED  # heartbeat stays


async def test_parameters(gcs: Gcs) -> None:
    async with MockVehicle(_fast(gcs)) as vehicle:
        await gcs.wait_for("HEARTBEAT", timeout=2.0)
        waiting = asyncio.create_task(gcs.wait_for("PARAM_VALUE", lambda m: m.param_id == "MIS_TAKEOFF_ALT"))
        await asyncio.sleep(0)
        gcs.send(gcs.mav.param_request_read_encode(1, 1, b"MIS_TAKEOFF_ALT", -1))
        value = await waiting
        assert value.param_value == 2.5 and value.param_type == mavlink.MAV_PARAM_TYPE_REAL32
        names: set[str] = set()
        gcs.on_message = lambda m: m.get_type() == "PARAM_VALUE" and names.add(m.param_id)
        gcs.send(gcs.mav.param_request_list_encode(1, 1))
        await _until(lambda: len(names) == value.param_count, timeout=2.0)
        assert {"MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_LAND_SPEED"} <= names
        gcs.on_message = None
        waiting = asyncio.create_task(gcs.wait_for("PARAM_VALUE", lambda m: m.param_id == "COM_OBL_RC_ACT"))
        await asyncio.sleep(0)
        four = struct.unpack("<f", struct.pack("<i", 4))[0]  # INT32 bytewise, as PX4 encodes it
        gcs.send(gcs.mav.param_set_encode(1, 1, b"COM_OBL_RC_ACT", four, mavlink.MAV_PARAM_TYPE_INT32))
        echo = await waiting
        assert struct.unpack("<i", struct.pack("<f", echo.param_value))[0] == 4
        assert vehicle.params["COM_OBL_RC_ACT"] == 4.0
        for bad in (math.nan, -3.0):
            waiting = asyncio.create_task(gcs.wait_for("PARAM_VALUE",
                                                       lambda m: m.param_id == "COM_OF_LOSS_T"))
            await asyncio.sleep(0)
            gcs.send(gcs.mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", bad, mavlink.MAV_PARAM_TYPE_REAL32))
            assert (await waiting).param_value == 1.0
        assert vehicle.counters["param_rejected"] == 2
        gcs.send(gcs.mav.param_request_read_encode(1, 1, b"NO_SUCH_PARAM", -1))
        await _until(lambda: vehicle.counters["param_unknown"] == 1, timeout=2.0)


async def test_messages_for_other_systems_are_ignored(gcs: Gcs) -> None:
    async with MockVehicle(_fast(gcs)) as vehicle:
        await gcs.wait_for("HEARTBEAT", timeout=2.0)
        arm = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
        gcs.send(gcs.mav.command_long_encode(7, 1, arm, 0, 1, 0, 0, 0, 0, 0, 0))  # another system
        gcs.send(gcs.mav.command_long_encode(1, 100, arm, 0, 1, 0, 0, 0, 0, 0, 0))  # another component
        gcs.velocity(5.0, 0.0, 0.0, target_system=9)
        with pytest.raises(TimeoutError):
            await gcs.wait_for("COMMAND_ACK", timeout=0.3)
        assert vehicle.counters["rx_wrong_target"] == 3 and not vehicle.truth().armed
        assert vehicle.counters["setpoints"] == 0


async def test_udpin_vehicle_waits_for_the_client_to_speak() -> None:
    loop = asyncio.get_running_loop()
    async with MockVehicle(MockConfig(url="udpin://127.0.0.1:0", speed="fast")) as vehicle:
        host, port = vehicle.address
        assert host == "127.0.0.1" and port > 0 and vehicle.client_url == f"udpout://127.0.0.1:{port}"
        transport, gcs = await loop.create_datagram_endpoint(Gcs, remote_addr=(host, port))
        try:
            await asyncio.sleep(0.3)
            assert gcs.received == {}  # nothing before the first packet
            gcs.peer = (host, port)
            gcs.send(gcs.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
            await gcs.wait_for("LOCAL_POSITION_NED", timeout=2.0)
            await gcs.wait_for("HEARTBEAT", timeout=2.0)
        finally:
            transport.close()


async def test_log_file(gcs: Gcs, tmp_path) -> None:
    path = tmp_path / "flight.csv"
    async with MockVehicle(_fast(gcs, log_path=path)) as vehicle:
        await _into_offboard(gcs, vehicle)
        gcs.on_message = None
        steps = vehicle.truth().step
    lines = path.read_text().splitlines()
    header = "time_s,vn_m_s,ve_m_s,vd_m_s,yaw_rate_rad_s,north_m,east_m,down_m,yaw_rad,sp_vn_m_s"
    assert lines[0].startswith(header)
    assert len(lines) - 1 >= steps and lines[-1].split(",")[-3] in ("OFFBOARD", "AUTO.LOITER")
    assert PX4_HOLD and PX4_LAND  # the modes the other tests use


async def test_position_yaw_and_body_frame_setpoints(gcs: Gcs, plant: str) -> None:
    async with MockVehicle(_fast(gcs, plant=plant)) as vehicle:
        await _into_offboard(gcs, vehicle)
        nan = math.nan
        target = (2.0, -1.0, -3.0)

        def hold_there(m) -> None:  # position + absolute yaw, one per report (the clock)
            if m.get_type() == "LOCAL_POSITION_NED":
                gcs.send(gcs.mav.set_position_target_local_ned_encode(
                    0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x09F8, *target, *[nan] * 6, 1.0, nan))

        gcs.on_message = hold_there
        hold_there(gcs.latest["LOCAL_POSITION_NED"])
        t0 = vehicle.truth().time_s
        await _until(lambda: vehicle.truth().time_s > t0 + 12.0)
        s = vehicle.truth().state
        np.testing.assert_allclose(s[4:7], target, atol=0.05)
        assert s[7] == pytest.approx(1.0, abs=0.02)
        _clock(gcs, (1.0, 0.0, 0.0, 0.0))
        gcs.on_message = lambda m: m.get_type() == "LOCAL_POSITION_NED" and gcs.velocity(
            1.0, 0.0, 0.0, frame=mavlink.MAV_FRAME_BODY_NED)
        gcs.velocity(1.0, 0.0, 0.0, frame=mavlink.MAV_FRAME_BODY_NED)
        t0 = vehicle.truth().time_s
        await _until(lambda: vehicle.truth().time_s > t0 + 10.0)  # past a PX4 velocity loop's slow tail
        gcs.on_message = None
        s = vehicle.truth().state
        yaw = s[7]
        np.testing.assert_allclose(s[0:2], [math.cos(yaw), math.sin(yaw)], atol=0.02)  # forward, rotated


async def test_failed_preflight_check_denies_arming(gcs: Gcs) -> None:
    async with MockVehicle(_fast(gcs, preflight_failure="gyro not calibrated")) as vehicle:
        await gcs.wait_for("HEARTBEAT", timeout=2.0)
        assert await gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_DENIED
        assert any("Arming denied: gyro not calibrated" in t for t in gcs.statustexts)
        assert not vehicle.truth().armed and vehicle.truth().landed_state == "ON_GROUND"


async def test_the_setpoint_flown_is_streamed_in_offboard_whoever_sent_it(gcs: Gcs) -> None:
    """POSITION_TARGET_LOCAL_NED at 10 Hz of simulated time (PX4's rate on an onboard link) while in OFFBOARD:
    the setpoint as the vehicle flies it (after its limits), from any client, and nothing outside OFFBOARD."""
    limits = Limits(horizontal_m_s=2.0)
    async with MockVehicle(_fast(gcs, limits=limits)) as vehicle:
        echoes: list = []
        await gcs.wait_for("HEARTBEAT")
        assert await gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
        _clock(gcs, (0.3, -0.2, 0.1, 0.05))
        await _until(lambda: vehicle.truth().time_s > 1.1)
        assert "POSITION_TARGET_LOCAL_NED" not in gcs.received  # not before OFFBOARD
        assert await gcs.set_mode(PX4_OFFBOARD) == ACCEPTED

        def fly(sp) -> None:  # answer every sample with ``sp``, and keep the echoes
            _clock(gcs, sp)
            clock = gcs.on_message
            assert clock is not None

            def collect(m) -> None:
                if m.get_type() == "POSITION_TARGET_LOCAL_NED":
                    echoes.append(m)
                clock(m)

            gcs.on_message = collect

        fly((0.3, -0.2, 0.1, 0.05))
        await _until(lambda: len(echoes) >= 5)
        stamps = np.diff([m.time_boot_ms for m in echoes])
        assert np.all(stamps == 100), stamps
        e = echoes[-1]
        # the mask PX4 builds (a bit per field not given: position, acceleration, yaw) and those fields NaN
        assert (e.coordinate_frame, e.type_mask) == (mavlink.MAV_FRAME_LOCAL_NED, 0x05C7)
        assert all(math.isnan(v) for v in (e.x, e.y, e.z, e.afx, e.afy, e.afz, e.yaw))
        assert (e.vx, e.vy, e.vz, e.yaw_rate) == pytest.approx((0.3, -0.2, 0.1, 0.05), rel=1e-6)
        fly((30.0, 40.0, 0.0, 0.0))  # 50 m/s: flown at the 2 m/s limit, direction kept
        n = len(echoes)
        await _until(lambda: len(echoes) >= n + 2)
        assert (echoes[-1].vx, echoes[-1].vy) == pytest.approx((1.2, 1.6), rel=1e-6)
        # a stranger with our ids on another port: the vehicle flies its setpoint, and says so
        gcs.on_message = lambda m: m.get_type() == "POSITION_TARGET_LOCAL_NED" and echoes.append(m)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
            mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
            msg = mav.set_position_target_local_ned_encode(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x05C7,
                                                           0, 0, 0, -0.5, 0.5, 0.0, 0, 0, 0, 0, 0.0)
            n = len(echoes)
            stranger.sendto(msg.pack(mav), ("127.0.0.1", vehicle.address[1]))
            await _until(lambda: len(echoes) >= n + 2)
        assert (echoes[-1].vx, echoes[-1].vy, echoes[-1].vz) == pytest.approx((-0.5, 0.5, 0.0))
        # no setpoint any more: the offboard-loss failsafe leaves OFFBOARD, and the echo stops
        await _until(lambda: vehicle.truth().mode != "OFFBOARD")
        n = len(echoes)
        t = vehicle.truth().time_s
        await _until(lambda: vehicle.truth().time_s > t + 0.5)
        assert len(echoes) <= n + 1
