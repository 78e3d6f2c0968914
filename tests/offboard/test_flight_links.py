"""The 8 flown over every kind of link: TCP between real processes, a serial line, in process, shared UDP."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import selectors
import subprocess
import sys
import tty
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from offboard import Flight, FlightConfig, PymavlinkTransport, TrackingController
from rrlqr import design
from rrlqr.vehicles import px4
from sitl_mock import MockConfig, MockVehicle, link_pair
from trajectories import Figure8

ROOT = Path(__file__).resolve().parents[2]
VEHICLE = px4()
K = design(VEHICLE.model, VEHICLE.weights, form="closed", mu=VEHICLE.mu, method="doubling").K
F8 = Figure8(period_s=12.0, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0, laps=1)
RMS_BOUND_M = 0.03  # as in test_flight.py: 2.5 times the worst RMS measured over ten seeds


def _mock(links, **kw) -> MockConfig:
    return MockConfig(links=tuple(links), model=VEHICLE, rate_hz=100.0, alpha="random", seed=3, speed="fast",
                      **kw)


async def _fly(transport, mock: MockVehicle):
    flight = Flight(transport, TrackingController(VEHICLE, K, F8), FlightConfig())
    summary = await asyncio.wait_for(flight.run(), 120)
    truth = mock.truth()
    assert summary.completed, summary.reason
    assert summary.rms_position_error_m < RMS_BOUND_M
    assert truth.landed_state == "ON_GROUND" and not truth.armed
    assert mock.counters["failsafes"] == 0
    return summary


@pytest.mark.parametrize("url", ["udpin://0.0.0.0:14540", "udpout://192.168.1.20:14580", "tcpout://127.0.0.1:5760",
                                 "tcpin://0.0.0.0:5760", "serial:///dev/ttyUSB0:57600",
                                 "serial_flowcontrol:///dev/ttyACM0:921600", "serial:///dev/ttyAMA0"])
def test_both_transports_take_every_url_form(url: str) -> None:
    from offboard.transports import parse_url
    from offboard.transports._mavsdk import MavsdkTransport

    assert PymavlinkTransport(url).url == url and MavsdkTransport(url).url == url  # nothing opened yet
    scheme, where, number = parse_url(url)
    assert url.startswith(scheme) and where in url and number > 0  # port, or baud rate (57600 by default)


@pytest.mark.parametrize("url", ["tcpout://0.0.0.0:5760", "tcp://127.0.0.1:5760", "serial://ttyUSB0:57600",
                                 "serial:///dev/ttyUSB0:abc"])
def test_both_transports_refuse_other_forms(url: str) -> None:
    from offboard.transports._mavsdk import MavsdkTransport

    for kind in (PymavlinkTransport, MavsdkTransport):
        with pytest.raises(ValueError):
            kind(url)


async def test_in_process_link_pair_flies_the_8() -> None:
    """No socket: the pilot's transport and the vehicle exchange MAVLink bytes through a link pair."""
    vehicle_end, pilot_end = link_pair()
    async with MockVehicle(_mock([vehicle_end])) as mock:
        s = await _fly(PymavlinkTransport(pilot_end), mock)
    print(f"\nin-process pair: completed {s.completed}, RMS {s.rms_position_error_m:.4f} m, "
          f"{s.setpoint_rate_hz:.1f} Hz")
    assert s.setpoint_rate_hz == pytest.approx(100.0, rel=0.05)
    assert vehicle_end.counters["rx_bytes"] > 0 and pilot_end.counters["rx_bytes"] > 0


def _readline(proc: subprocess.Popen, timeout: float) -> str:
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    assert sel.select(timeout), "no output from sitl-mock"
    return proc.stdout.readline()


def test_offboard_over_tcp_flies_the_8_against_sitl_mock() -> None:
    """Two processes: ``sitl-mock --url tcpin://... --url udpin://...`` (lockstep) and ``offboard fly --url
    tcpout://...``."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    mock = subprocess.Popen([sys.executable, "-m", "sitl_mock", "--url", "tcpin://127.0.0.1:0", "--url",
                             "udpin://127.0.0.1:0", "--speed", "fast", "--rate", "100"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = _readline(mock, 15.0)  # one line, both links (a second one for a ground station, unused here)
        assert line.count("listening on 127.0.0.1:") == 2, line
        assert "ground station: tcpout://127.0.0.1:" in line and "ground station: udpout://127.0.0.1:" in line
        url = line.split("ground station: ")[1].split(";")[0]
        fly = subprocess.run([sys.executable, "-m", "offboard", "fly", "--url", url, "--quiet", "--json"],
                             capture_output=True, text=True, env=env, timeout=120)
        assert fly.returncode == 0, fly.stderr
        s = json.loads(fly.stdout)
    finally:
        mock.terminate()
        _, err = mock.communicate(timeout=10)
    print(f"\ntcp: completed {s['completed']}, RMS {s['rms_position_error_m']:.4f} m, "
          f"{s['setpoint_rate_hz']:.1f} Hz, end {s['final_landed_state']}")
    assert mock.returncode == 0 and "Traceback" not in err
    assert s["completed"] and s["rms_position_error_m"] < RMS_BOUND_M
    assert s["final_landed_state"] == "ON_GROUND" and not s["armed_at_end"]


@contextlib.asynccontextmanager
async def _null_modem():
    """Two pseudo-terminals wired back to back (what a pair of radios or a crossed UART is).

    Yields the two device paths; the relay copies between the master sides, in pieces of at most 17
    bytes so that MAVLink frames are split across reads.
    """
    loop = asyncio.get_running_loop()
    (m1, s1), (m2, s2) = os.openpty(), os.openpty()
    for fd in (s1, s2):
        tty.setraw(fd)
    for fd in (m1, m2):
        os.set_blocking(fd, False)

    def copy(src: int, dst: int) -> None:
        try:
            data = os.read(src, 4096)
        except (BlockingIOError, OSError):
            return
        for i in range(0, len(data), 17):
            with contextlib.suppress(BlockingIOError):
                os.write(dst, data[i:i + 17])

    loop.add_reader(m1, copy, m1, m2)
    loop.add_reader(m2, copy, m2, m1)
    try:
        yield os.ttyname(s1), os.ttyname(s2)
    finally:
        loop.remove_reader(m1)
        loop.remove_reader(m2)
        for fd in (m1, s1, m2, s2):
            os.close(fd)


async def test_serial_line_flies_the_8() -> None:
    async with _null_modem() as (vehicle_tty, pilot_tty), \
            MockVehicle(_mock([f"serial://{vehicle_tty}:921600"])) as mock:
        assert mock.client_url is None and mock.address == (vehicle_tty, 921600)
        s = await _fly(PymavlinkTransport(f"serial://{pilot_tty}:921600"), mock)
    print(f"\nserial: completed {s.completed}, RMS {s.rms_position_error_m:.4f} m, "
          f"{s.setpoint_rate_hz:.1f} Hz")
    assert s.setpoint_rate_hz == pytest.approx(100.0, rel=0.05)
    assert mock.counters["rx_malformed"] == 0  # every frame split by the relay came out whole


async def test_a_second_client_on_the_same_udp_port_does_not_disturb_the_flight() -> None:
    """A ground station talks to the mock's udpin port during the flight (as in the issue's attack)."""
    loop = asyncio.get_running_loop()
    async with MockVehicle(_mock(["udpin://127.0.0.1:0"])) as mock:
        port = mock.address[1]
        mav = mavlink.MAVLink(None, srcSystem=254, srcComponent=190)
        pilot = PymavlinkTransport(f"udpout://127.0.0.1:{port}")
        received = {"n": 0}

        class Other(asyncio.DatagramProtocol):
            def datagram_received(self, data: bytes, addr) -> None:
                received["n"] += 1

        tr, _ = await loop.create_datagram_endpoint(Other, remote_addr=("127.0.0.1", port))

        async def chatter() -> None:
            await asyncio.sleep(0.5)  # the pilot holds the link by then
            hb = mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            while True:
                for msg in (hb, mav.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1)):
                    tr.sendto(msg.pack(mav))
                    mav.seq = (mav.seq + 1) % 256
                await asyncio.sleep(0.02)

        talking = asyncio.create_task(chatter())
        try:
            s = await _fly(pilot, mock)
        finally:
            talking.cancel()
            tr.close()
    print(f"\nwith a second client: completed {s.completed}, RMS {s.rms_position_error_m:.4f} m, "
          f"setpoints {s.setpoint_rate_hz:.1f} Hz; the second client received {received['n']} packets")
    assert s.setpoint_rate_hz == pytest.approx(100.0, rel=0.05)
    assert received["n"] > 0  # it was answered, on its own address


async def test_our_heartbeat_keeps_pace_with_a_vehicle_clock_that_runs_ahead() -> None:
    """A lockstep vehicle flying itself runs ahead of real time and counts its data-link-loss timeout on its
    own clock: the transport's heartbeat comes once a second of that clock too (never once a sample)."""
    vehicle_end, pilot_end = link_pair()
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    gcs_heartbeats: list[int] = []  # the vehicle's clock (ms) when each of our heartbeats arrived
    clock_ms = [0]

    def on_packet(data: bytes, channel) -> None:
        for m in mav.parse_buffer(data) or []:
            if m.get_type() == "HEARTBEAT" and m.type == mavlink.MAV_TYPE_GCS:
                gcs_heartbeats.append(clock_ms[0])

    def send(msg) -> None:
        vehicle_end.send(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256

    await vehicle_end.open(on_packet)
    transport = PymavlinkTransport(pilot_end)
    opening = asyncio.create_task(transport.open(timeout_s=5.0))
    while not opening.done():  # the vehicle's heartbeat, until the transport has heard it
        send(mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0))
        await asyncio.sleep(0.01)
    await opening
    try:
        loop = asyncio.get_running_loop()
        t0, before = loop.time(), len(gcs_heartbeats)
        for clock_ms[0] in range(0, 5001, 50):  # 5 s of the vehicle's clock, sent as fast as it goes
            send(mav.local_position_ned_encode(clock_ms[0], 0.0, 0.0, -2.0, 0.0, 0.0, 0.0))
            await asyncio.sleep(0)
        await asyncio.sleep(0.01)
        wall_s = loop.time() - t0
        ours = gcs_heartbeats[before:]
    finally:
        await transport.close()
        await vehicle_end.close()
    print(f"\n{len(ours)} heartbeats in 5 s of the vehicle's clock and {wall_s:.3f} s of ours, at {ours} ms")
    assert 4 <= len(ours) <= 5 + wall_s  # one per second of its clock (and of ours), not one per sample
