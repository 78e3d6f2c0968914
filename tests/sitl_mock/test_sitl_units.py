"""Pieces of the mock without a network: alpha sources, configuration, setpoint parsing, the codec wrapper."""

from __future__ import annotations

import asyncio
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from mavwire import mode_from_px4
from rrlqr.vehicles import get_vehicle
from sitl_mock import (
    FixedAlpha,
    FlightMode,
    LandedState,
    Limits,
    MockConfig,
    RandomAlpha,
    ScriptedAlpha,
    parse_alpha,
    parse_position_target,
    parse_url,
    resolve_vehicle,
)
from sitl_mock._protocol import MavlinkEndpoint

LIMITS = Limits()


# --- alpha ---------------------------------------------------------------------------------------------
def test_fixed_alpha_parses_and_checks_the_simplex() -> None:
    src = parse_alpha("fixed:0.25,0.75", 2)
    assert isinstance(src, FixedAlpha)
    np.testing.assert_array_equal(src(0, 0.0), [0.25, 0.75])
    np.testing.assert_array_equal(parse_alpha("fixed", 4)(3, 0.03), [0.25] * 4)
    with pytest.raises(ValueError, match="2 entries"):
        parse_alpha("fixed:0.2,0.3,0.5", 2)
    with pytest.raises(ValueError, match="simplex"):
        parse_alpha("fixed:0.5,0.6", 2)
    with pytest.raises(ValueError, match="simplex"):
        parse_alpha("fixed:-0.5,1.5", 2)
    with pytest.raises(ValueError, match="finite"):
        parse_alpha("fixed:nan,1", 2)
    with pytest.raises(ValueError, match="'fixed"):
        parse_alpha("fixed:a,b", 2)
    with pytest.raises(ValueError, match="alpha must be"):
        parse_alpha("uniform", 2)


def test_random_alpha_is_on_the_simplex_and_reproducible() -> None:
    a = RandomAlpha(4, seed=7)
    b = parse_alpha("random", 4, seed=7)
    draws = np.array([a(k, k * 0.01) for k in range(500)])
    np.testing.assert_array_equal(draws, [b(k, k * 0.01) for k in range(500)])
    assert np.all(draws >= 0)
    np.testing.assert_allclose(draws.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    assert draws.std(axis=0).min() > 0.1  # it does move


def test_scripted_alpha_is_piecewise_constant(tmp_path) -> None:
    path = tmp_path / "alpha.txt"
    path.write_text("# t a1 a2\n0.0, 1.0, 0.0\n1.0 0.5 0.5\n\n2.5, 0, 1  # last\n")
    src = parse_alpha(f"script:{path}", 2)
    assert isinstance(src, ScriptedAlpha)
    for t, want in ((0.0, [1, 0]), (0.99, [1, 0]), (1.0, [0.5, 0.5]), (2.49, [0.5, 0.5]), (10.0, [0, 1])):
        np.testing.assert_array_equal(src(0, t), want)
    with pytest.raises(ValueError, match="V=4"):
        parse_alpha(f"script:{path}", 4)
    bad = tmp_path / "bad.txt"
    bad.write_text("0 0.5 0.6\n")
    with pytest.raises(ValueError, match="simplex"):
        parse_alpha(f"script:{bad}", 2)
    bad.write_text("1 1 0\n0 0 1\n")
    with pytest.raises(ValueError, match="increasing"):
        parse_alpha(f"script:{bad}", 2)
    with pytest.raises(ValueError, match="cannot read"):
        parse_alpha(f"script:{tmp_path / 'missing.txt'}", 2)


# --- configuration -------------------------------------------------------------------------------------
def test_urls_and_loopback_rule() -> None:
    assert parse_url("udpout://127.0.0.1:14540").mode == "udpout"
    ep = parse_url("udpin://localhost:0")
    assert (ep.mode, ep.host, ep.port) == ("udpin", "127.0.0.1", 0)
    for bad in ("udp://:14540", "udpin:127.0.0.1:1", "tcp://127.0.0.1:5760", "udpin://127.0.0.1:70000",
                "udpout://127.0.0.1:0", "udpin://[::1]:1", "tcpout://127.0.0.1:0", "serial://dev/ttyS0:57600",
                "serial:///dev/ttyS0:fast", "serial:///dev/ttyS0:0", "serial:///:57600", "serial://"):
        with pytest.raises(ValueError):
            parse_url(bad)
    with pytest.raises(ValueError, match="loopback"):
        parse_url("udpin://0.0.0.0:14540")
    with pytest.raises(ValueError, match="loopback"):
        parse_url("udpout://192.168.1.10:14540")
    assert parse_url("udpin://0.0.0.0:14540", allow_remote=True).host == "0.0.0.0"
    # MAVSDK's TCP and serial forms (its CliArg grammar: a path from '/', an optional baud rate)
    for url, want in (("tcpin://127.0.0.1:0", ("tcpin", "127.0.0.1", 0)),
                      ("tcpout://localhost:5760", ("tcpout", "127.0.0.1", 5760))):
        ep = parse_url(url)
        assert (ep.mode, ep.host, ep.port) == want and ep.is_stream
    ep = parse_url("serial:///dev/ttyUSB0:921600")
    assert (ep.mode, ep.device, ep.baud, ep.flow_control) == ("serial", "/dev/ttyUSB0", 921600, False)
    assert ep.url == "serial:///dev/ttyUSB0:921600"
    assert parse_url("serial:///dev/ttyACM0").baud == 57600
    assert parse_url("serial_flowcontrol:///dev/ttyS1:115200").flow_control
    with pytest.raises(ValueError, match="destination host"):
        parse_url("tcpout://0.0.0.0:5760", allow_remote=True)
    with pytest.raises(ValueError, match="loopback"):
        parse_url("tcpout://10.0.0.2:5760")


@pytest.mark.parametrize("kwargs, match", [
    ({"rate_hz": 0}, "rate_hz"), ({"rate_hz": 251}, "rate_hz"), ({"failsafe": "rtl"}, "failsafe"),
    ({"speed": "slow"}, "speed"), ({"offboard_loss_timeout_s": -1}, "offboard_loss"),
    ({"process_noise_std": -0.1}, "process_noise"), ({"measurement_noise_std": [0.1] * 3}, "measurement"),
    ({"url": "udpin://10.0.0.1:5"}, "loopback"), ({"seed": -1}, "seed"), ({"history_len": -1}, "history"),
    ({"url": "udpin://127.0.0.1:0", "links": ("tcpin://127.0.0.1:0",)}, "not both"),
    ({"links": "udpin://127.0.0.1:0"}, "sequence"), ({"links": ("udpin://127.0.0.1:0", 5)}, "URL"),
    ({"links": ("udpin://127.0.0.1:0", "tcpout://10.0.0.1:5760")}, "loopback"),
    ({"datalink_loss_action": "rtl"}, "datalink_loss_action"), ({"datalink_loss_timeout_s": 0}, "datalink"),
])
def test_config_rejects_bad_values(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        MockConfig(**kwargs)


def test_limits_reject_bad_values() -> None:
    with pytest.raises(ValueError, match="horizontal"):
        Limits(horizontal_m_s=math.inf)


def test_models_resolve(tmp_path) -> None:
    assert resolve_vehicle("px4").name == "px4"
    assert resolve_vehicle("quadrotor").input_kind == "normalized"
    with pytest.raises(ValueError, match="unknown vehicle"):
        resolve_vehicle("hexacopter")
    m = get_vehicle("px4").model
    path = tmp_path / "mine.json"
    path.write_text(json.dumps({"F0": m.F0.tolist(), "G0": m.G0.tolist(), "F": [f.tolist() for f in m.F],
                                "G": [g.tolist() for g in m.G], "Q": np.eye(8).tolist(),
                                "R": np.eye(4).tolist(), "dt": m.dt}))
    from_file = resolve_vehicle(str(path))
    assert from_file.input_kind == "m/s" and from_file.model.V == 4
    np.testing.assert_array_equal(from_file.model.F0, m.F0)
    small = tmp_path / "small.json"
    small.write_text(json.dumps({"F0": [[1.0]], "G0": [[1.0]], "F": [[[0.0]]], "G": [[[0.0]]], "Q": [[1.0]],
                                 "R": [[1.0]]}))
    with pytest.raises(ValueError, match="must name its states and inputs"):
        resolve_vehicle(str(small))


def test_px4_modes_round_trip() -> None:
    for mode in FlightMode:
        main, sub = mode.px4_main_sub
        assert mode_from_px4(main, sub) is mode
        assert mode.custom_mode == (main << 16) | (sub << 24)
    assert FlightMode.OFFBOARD.custom_mode == 6 << 16
    assert mode_from_px4(4, 4) is None  # AUTO.MISSION is not flown
    assert FlightMode.AUTO_LOITER == "AUTO.LOITER" and LandedState.IN_AIR == "IN_AIR"
    assert LandedState.ON_GROUND.mavlink == mavlink.MAV_LANDED_STATE_ON_GROUND


# --- setpoints -----------------------------------------------------------------------------------------
NAN3 = (math.nan,) * 3


def test_velocity_setpoint_is_taken_as_is() -> None:
    v = parse_position_target(1, 0x05C7, NAN3, (1.0, -2.0, 0.5), NAN3, math.nan, 0.3, current_yaw_rad=0.0,
                              limits=LIMITS)
    assert v.setpoint is not None and not v.clamped
    np.testing.assert_array_equal(v.setpoint.velocity_ned_m_s, [1.0, -2.0, 0.5])
    assert v.setpoint.yaw_rate_rad_s == 0.3 and v.setpoint.yaw_rad is None
    assert not v.setpoint.use_position.any()


def test_body_frame_velocity_is_rotated_by_yaw() -> None:
    v = parse_position_target(8, 0x05C7, NAN3, (1.0, 0.0, 0.0), NAN3, math.nan, 0.0,
                              current_yaw_rad=math.pi / 2, limits=LIMITS)
    assert v.setpoint is not None
    np.testing.assert_allclose(v.setpoint.velocity_ned_m_s, [0.0, 1.0, 0.0], atol=1e-15)
    assert parse_position_target(8, 0x0DF8, (1.0, 2.0, 3.0), NAN3, NAN3, math.nan, math.nan,
                                 current_yaw_rad=0.0, limits=LIMITS).setpoint is None


def test_a_body_frame_field_not_given_is_not_rotated_into_one_given() -> None:
    """BODY_NED forward speed alone (vy and vz ignored, sent as NaN): the NaN of the ignored field stays out
    of the rotation, and north carries the rotated forward speed."""
    only_vx = 0x0DFF & ~0x0008 & ~0x0800  # vx and the yaw rate used (0x0DFF: every field ignored)
    v = parse_position_target(8, only_vx, NAN3, (2.0, math.nan, math.nan), NAN3, math.nan, 0.0,
                              current_yaw_rad=math.pi / 3, limits=LIMITS)
    assert v.setpoint is not None
    vel = v.setpoint.velocity_ned_m_s
    assert np.all(np.isfinite(vel)) and vel[0] == pytest.approx(2.0 * math.cos(math.pi / 3))


@pytest.mark.parametrize("frame, mask, pos, vel, acc, yaw, rate, reason", [
    (1, 0x05C7, NAN3, (math.nan, 0, 0), NAN3, 0, 0, "non-finite"),
    (1, 0x05C7, NAN3, (0, math.inf, 0), NAN3, 0, 0, "non-finite"),
    (1, 0x09C7, NAN3, (0, 0, 0), NAN3, math.inf, 0, "non-finite"),
    (1, 0x05C7, NAN3, (0, 0, 0), NAN3, 0, math.nan, "non-finite"),
    (1, 0x0DFF, NAN3, (0, 0, 0), NAN3, 0, 0, "ignores every field"),
    (1, 0x0C3F, NAN3, NAN3, (1, 1, 1), 0, 0, "acceleration"),
    (1, 0x05C7 | 512, NAN3, (0, 0, 0), NAN3, 0, 0, "force"),
    (1, 0x05C7 | 8192, NAN3, (0, 0, 0), NAN3, 0, 0, "unknown"),
    (7, 0x05C7, NAN3, (0, 0, 0), NAN3, 0, 0, "frame"),
    (6, 0x05C7, NAN3, (0, 0, 0), NAN3, 0, 0, "frame"),
])
def test_bad_setpoints_are_rejected(frame, mask, pos, vel, acc, yaw, rate, reason) -> None:
    v = parse_position_target(frame, mask, pos, vel, acc, yaw, rate, current_yaw_rad=0.0, limits=LIMITS)
    assert v.setpoint is None and reason in v.reason


def test_absurd_setpoints_are_clamped() -> None:
    v = parse_position_target(1, 0x05C7, NAN3, (3e38, 4e38, -1e30), NAN3, math.nan, 1e9, current_yaw_rad=0.0,
                              limits=LIMITS)
    assert v.setpoint is not None and v.clamped
    assert math.hypot(*v.setpoint.velocity_ned_m_s[:2]) == pytest.approx(12.0)
    np.testing.assert_allclose(v.setpoint.velocity_ned_m_s / 12.0, [0.6, 0.8, -5 / 12])
    assert v.setpoint.yaw_rate_rad_s == 3.0
    p = parse_position_target(1, 0x0DF8, (1e7, -3.0, -1e12), NAN3, NAN3, math.nan, math.nan,
                              current_yaw_rad=0.0, limits=LIMITS)
    assert p.setpoint is not None and p.clamped
    np.testing.assert_array_equal(p.setpoint.position_ned_m, [1e4, -3.0, -1e4])


floats = st.floats(allow_nan=True, allow_infinity=True, width=32)


@settings(max_examples=300, deadline=None)
@given(frame=st.integers(0, 30), mask=st.integers(0, 65535), vals=st.lists(floats, min_size=11, max_size=11),
       yaw=st.floats(-1e6, 1e6))
def test_any_setpoint_is_rejected_or_finite_and_within_limits(frame, mask, vals, yaw) -> None:
    v = parse_position_target(frame, mask, vals[0:3], vals[3:6], vals[6:9], vals[9], vals[10],
                              current_yaw_rad=yaw, limits=LIMITS)
    if v.setpoint is None:
        assert v.reason
        return
    sp = v.setpoint
    assert np.all(np.isfinite(sp.velocity_ned_m_s)) and np.all(np.isfinite(sp.position_ned_m))
    assert math.hypot(*sp.velocity_ned_m_s[:2]) <= LIMITS.horizontal_m_s * (1 + 1e-12)
    assert abs(sp.velocity_ned_m_s[2]) <= LIMITS.vertical_m_s
    assert np.all(np.abs(sp.position_ned_m) <= LIMITS.position_m)
    assert sp.yaw_rate_rad_s is None or abs(sp.yaw_rate_rad_s) <= LIMITS.yaw_rate_rad_s
    assert sp.yaw_rad is None or abs(sp.yaw_rad) <= math.pi


# --- the codec wrapper ---------------------------------------------------------------------------------
def _endpoint() -> tuple[MavlinkEndpoint, list, dict[str, int]]:
    got: list = []
    counters = dict.fromkeys(("rx_datagrams", "rx_ok", "rx_malformed", "rx_unknown_msg", "rx_handler_errors",
                              "tx_messages", "tx_dropped", "tx_errors"), 0)
    ep = MavlinkEndpoint(lambda m, a: got.append(m), counters, system_id=1)
    return ep, got, counters


def _packet(seq: int = 0) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    mav.seq = seq
    return mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)


@settings(max_examples=300, deadline=None)
@given(junk=st.binary(max_size=400))
def test_no_datagram_breaks_the_codec(junk: bytes) -> None:
    ep, got, counters = _endpoint()
    ep.packet_received(junk, ("127.0.0.1", 5))
    ep.packet_received(_packet(), ("127.0.0.1", 5))  # the next good datagram still decodes
    assert got and got[-1].get_type() == "COMMAND_LONG"
    assert counters["rx_datagrams"] == 2


def test_truncated_and_corrupt_packets_are_counted() -> None:
    ep, got, counters = _endpoint()
    good = _packet()
    ep.packet_received(good[:-5], ("127.0.0.1", 5))  # truncated
    corrupt = bytearray(good)
    corrupt[12] ^= 0xFF
    ep.packet_received(bytes(corrupt), ("127.0.0.1", 5))  # CRC error
    ep.packet_received(good + good, ("127.0.0.1", 5))  # two in one datagram
    assert counters["rx_malformed"] == 2 and counters["rx_ok"] == 2 and len(got) == 2


def test_handler_errors_are_contained() -> None:
    counters = dict.fromkeys(("rx_datagrams", "rx_ok", "rx_malformed", "rx_unknown_msg",
                              "rx_handler_errors"), 0)

    def boom(msg, addr):
        raise RuntimeError("handler bug")

    ep = MavlinkEndpoint(boom, counters, system_id=1)
    ep.packet_received(_packet(), ("127.0.0.1", 5))
    assert counters["rx_handler_errors"] == 1


async def test_lockstep_waits_for_a_late_controller_then_steps_by_itself() -> None:
    """A controller late by less than hold_s finds the vehicle where it left it; a silent one does not."""
    from sitl_mock import Lockstep

    ticks: list[int] = []
    waiting = Lockstep(0.01, idle_s=0.001, hold_s=30.0)
    waiting.start()
    task = asyncio.create_task(waiting.run(lambda: ticks.append(0)))
    waiting.external_step(lambda: ticks.append(1))
    await asyncio.sleep(0.1)  # 100 idle periods, far below the hold
    task.cancel()
    assert ticks == [1] and waiting.now_s() == 0.01

    ticks.clear()
    idle = Lockstep(0.01, idle_s=0.001, hold_s=0.001)
    idle.start()
    task = asyncio.create_task(idle.run(lambda: ticks.append(0)))
    idle.external_step(lambda: ticks.append(1))
    await asyncio.sleep(0.1)
    task.cancel()
    assert ticks[0] == 1 and ticks.count(0) >= 5  # it went on by itself once the stream stopped


def test_an_idle_lockstep_clock_catches_up_a_stall_by_at_most_its_timer_resolution() -> None:
    """Idle steps shorter than the loop's timers (0.5 ms against 2 ms) are kept on schedule by running the
    ones missed since the last wake-up, but a stall of 10 ms is caught up by 2 ms at most, never by a burst
    of all 20 steps it missed. On the simulated loop, whose clock moves only when the test moves it."""
    from offboard.campaign._simnet import run_simulated
    from sitl_mock import Lockstep

    idle_s = 0.0005
    stall_s = 0.010

    async def fly() -> list[float]:
        loop = asyncio.get_running_loop()
        clock = Lockstep(0.01, idle_s=idle_s, hold_s=idle_s)
        clock.start()
        times: list[float] = []

        def tick() -> None:
            times.append(loop.time())
            if len(times) == 10:
                loop._clock[0] += stall_s  # this step took 10 ms of wall time

        task = asyncio.create_task(clock.run(tick))
        while len(times) < 60:
            await asyncio.sleep(idle_s)
        task.cancel()
        return times

    times = run_simulated(fly())
    after = times[10:]
    burst = sum(1 for t in after if math.isclose(t, after[0], abs_tol=1e-12))  # run at once after the stall
    assert burst == round(Lockstep.TIMER_RESOLUTION_S / idle_s), (burst, after[:8])  # 4, not 20 (or 1)
    gaps = np.diff(after[burst:burst + 20])
    np.testing.assert_allclose(gaps, idle_s, rtol=1e-6)  # then on schedule again, one step per idle_s


async def test_lockstep_takes_its_pace_from_the_vehicle_and_notices_a_change_within_a_recheck() -> None:
    """A pace function sets the hold and the idle step; a change during a long hold takes effect within
    Lockstep.RECHECK_S, not when the old hold ends."""
    from sitl_mock import Lockstep

    pace = [(30.0, 0.001)]  # waiting 30 s for a late controller
    clock = Lockstep(0.01, pace=lambda: pace[0])
    clock.start()
    ticks: list[int] = []
    task = asyncio.create_task(clock.run(lambda: ticks.append(0)))
    clock.external_step(lambda: ticks.append(1))
    await asyncio.sleep(0.1)
    assert ticks == [1]
    pace[0] = (0.001, 0.0005)  # the vehicle flies itself now: 20 steps per 10 ms of wall time
    await asyncio.sleep(0.3)
    task.cancel()
    assert ticks.count(0) >= 40  # more idle steps than real time gives in 0.3 s (30), long before 30 s


async def test_lockstep_asks_its_pace_again_at_once_when_told_the_vehicle_changed() -> None:
    """repace() ends the current wait: a new pace takes effect at once, not at the next recheck."""
    from sitl_mock import Lockstep

    pace = [(30.0, 0.001)]
    clock = Lockstep(0.01, pace=lambda: pace[0])
    clock.RECHECK_S = 30.0  # this clock would otherwise look again only after 30 s
    clock.start()
    ticks: list[int] = []
    task = asyncio.create_task(clock.run(lambda: ticks.append(0)))
    clock.external_step(lambda: ticks.append(1))
    await asyncio.sleep(0.05)
    pace[0] = (0.001, 0.001)
    await asyncio.sleep(0.05)
    assert ticks == [1]  # the change alone is seen only at the next recheck
    clock.repace()
    await asyncio.sleep(0.2)
    task.cancel()
    assert ticks.count(0) >= 20  # stepping by itself right after repace()


async def test_a_lockstep_vehicle_that_flies_itself_runs_fast_only_while_its_link_is_alive() -> None:
    """Armed in Hold or Land after OFFBOARD, in the air or landed from it (the bring-down), the lockstep
    mock waits one model period for a setpoint and then steps 20 times faster than real time; on the ground
    before a take-off
    (armed too), before the first OFFBOARD, in OFFBOARD, disarmed, or once its clock is 1.5 s (or half of
    COM_DL_LOSS_T) past the last sign of a link, it waits for a late setpoint and steps at real time."""
    from mavwire import FlightMode, LandedState
    from sitl_mock import MockConfig, MockVehicle
    from sitl_mock._mock import SELF_FLYING_LEAD_S, SELF_FLYING_SPEEDUP
    from sitl_mock._vehicle import parse_position_target

    mock = MockVehicle(MockConfig(url="udpin://127.0.0.1:0", speed="fast"))
    sim, clock = mock._sim, mock._clock
    dt = mock.dt
    real, fast = (0.5, dt), (dt, dt / SELF_FLYING_SPEEDUP)
    assert mock._lockstep_pace() == real  # disarmed on the ground
    sim.link_heard()
    assert sim.arm() == 0 and sim.mode == FlightMode.AUTO_LOITER
    assert mock._lockstep_pace() == real  # armed on the ground: COM_DISARM_PRFLT counts real time
    assert sim.takeoff(2.0) == 0
    assert mock._lockstep_pace() == real  # taking off
    for _ in range(round(30.0 / dt)):
        if sim.mode == FlightMode.AUTO_LOITER:
            break
        clock.external_step(sim.step)
        sim.link_heard()
    assert sim.mode == FlightMode.AUTO_LOITER
    assert mock._lockstep_pace() == real  # holding before the controller's OFFBOARD: nothing changes
    hover = parse_position_target(1, 0b0101_1100_0111, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                  0.0, 0.0, current_yaw_rad=0.0, limits=mock.config.limits).setpoint
    assert hover is not None  # zero velocity and yaw rate
    for _ in range(110):  # a second of setpoints: the stream OFFBOARD needs
        sim.offboard_setpoint(hover)
        clock.external_step(sim.step)
    assert sim.set_mode(FlightMode.OFFBOARD) == 0
    assert mock._lockstep_pace() == real  # a controller flies it: wait for a late one
    assert sim.set_mode(FlightMode.AUTO_LOITER) == 0 and mock._lockstep_pace() == fast
    gap = clock.setpoint_gap_s
    clock.setpoint_gap_s = 0.2  # a stream of setpoints 0.2 s apart that goes on: waited for, twice its gap
    assert mock._lockstep_pace() == (0.4, fast[1])
    clock.setpoint_gap_s = gap
    lead = min(0.5 * mock.params["COM_DL_LOSS_T"], SELF_FLYING_LEAD_S)
    for _ in range(round(lead / dt) - 2):
        clock.external_step(sim.step)
    assert mock._lockstep_pace() == fast  # heard within the lead (and half the data-link-loss time)
    for _ in range(3):
        clock.external_step(sim.step)
    assert mock._lockstep_pace() == real  # silent for longer: real time, so the failsafe means real silence
    sim.link_heard()
    assert sim.land() == 0 and mock._lockstep_pace() == fast
    for _ in range(round(30.0 / dt)):
        if sim.landed_state == LandedState.ON_GROUND:
            break
        clock.external_step(sim.step)
        sim.link_heard()
    assert sim.landed_state == LandedState.ON_GROUND and sim.armed
    assert mock._lockstep_pace() == fast  # landed: COM_DISARM_LAND counts vehicle time
    for _ in range(round(30.0 / dt)):
        if not sim.armed:
            break
        clock.external_step(sim.step)
        sim.link_heard()
    assert not sim.armed and mock._lockstep_pace() == real  # disarmed itself: nothing left to run fast
