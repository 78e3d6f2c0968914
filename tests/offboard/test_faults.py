"""Faults during a flight: an unstable gain, a forced disarm, a false landed state, a mode change by another
client, a link black-out, a vehicle that vanishes. Each ends with the cause named and the vehicle down.

pymavlink flies against the lockstep mock; MAVSDK (real time only) flies the same cases where marked.
"""

import asyncio
import contextlib
import csv
import socket

import numpy as np
import pytest
from lossy_proxy import LossyProxy
from pymavlink.dialects.v20 import common as mavlink2

from offboard import (
    Flight,
    FlightAborted,
    FlightConfig,
    LinkError,
    PymavlinkTransport,
    TrackingController,
)
from rrlqr import design
from rrlqr.vehicles import px4
from sitl_mock import FlightMode, MockConfig, MockVehicle
from trajectories import Figure8

VEHICLE = px4()
K = design(VEHICLE.model, VEHICLE.weights, form="closed", mu=VEHICLE.mu, method="doubling").K
F8 = Figure8(period_s=12.0, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0, laps=1)
TRANSPORTS = ["pymavlink", pytest.param("mavsdk", marks=pytest.mark.slow)]


def mock_config(kind="pymavlink", **kw):
    base = dict(url="udpin://127.0.0.1:0", model=VEHICLE, rate_hz=100.0, alpha="random", seed=4,
                speed="fast" if kind == "pymavlink" else "realtime", fast_idle_s=0.004)
    base.update(kw)
    return MockConfig(**base)


def transport(kind, port):
    url = f"udpout://127.0.0.1:{port}"
    if kind == "mavsdk":
        from offboard.transports._mavsdk import MavsdkTransport

        return MavsdkTransport(url)
    return PymavlinkTransport(url)


def rows_of(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def farthest_from_path(flight, rows):
    """Largest distance of the measured position from the reference path, m, from tracking on.

    3-D while tracking and holding, horizontal while landing (a landing leaves the 8 straight down).
    """
    ctl = flight.controller
    t = np.linspace(0.0, ctl.trajectory.duration_s, 4001)
    path = ctl.reference_state(ctl.start_time_s + t)[:, 4:7]
    worst, started = 0.0, False
    for r in rows:
        started = started or r["phase"] == "track"
        p = np.array([float(r["meas_north_m"]), float(r["meas_east_m"]), float(r["meas_down_m"])])
        if not started or not np.all(np.isfinite(p)):
            continue
        d = path - p
        if r["phase"] in ("land", "disarm"):
            d = d[:, :2]
        worst = max(worst, float(np.sqrt((d * d).sum(axis=1)).min()))
    return worst


class SecondClient:
    """Another MAVLink client (a ground station) sending one command to the vehicle."""

    def __init__(self, mock):
        self.addr = ("127.0.0.1", mock.address[1])
        self.mav = mavlink2.MAVLink(None, srcSystem=254, srcComponent=191)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def command(self, command, *params):
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        for _ in range(3):  # as a ground station does (no loss here; the vehicle acts once)
            self.sock.sendto(self.mav.command_long_encode(1, 1, command, 0, *p).pack(self.mav), self.addr)

    def close(self):
        self.sock.close()


async def fly_with_trigger(kind, mock, controller, at_t_s, action, tmp_path, *, port=None, **config):
    """Fly until ``at_t_s`` on the trajectory, call ``action()``, and return (flight, exception).

    ``port``: where the client talks (a proxy), by default the mock itself.
    """
    fired = asyncio.Event()

    def progress(t, duration, err):
        if t >= at_t_s and not fired.is_set():
            fired.set()
            action()

    flight = Flight(transport(kind, port or mock.address[1]), controller, FlightConfig(**config),
                    log_path=tmp_path / "f.csv", progress=progress)
    try:
        await asyncio.wait_for(flight.run(), 90)
    except (FlightAborted, LinkError) as exc:
        return flight, exc
    return flight, None


async def wait_landed(mock, timeout_s=10.0):
    """The mock disarms by itself shortly after touching down; give it that moment."""
    with contextlib.suppress(TimeoutError):
        async with asyncio.timeout(timeout_s):
            while mock.truth().armed or mock.truth().landed_state.value != "ON_GROUND":
                await asyncio.sleep(0.05)
    return mock.truth()


# Largest position error of the stable gain on this 8 (measured over seeds 0..9: 0.08 to 0.10 m, the altitude
# left by the take-off). The unstable loop is said to diverge once the error exceeds its value at the start
# of tracking by 0.05 m, half of that: a growth the stable loop never shows.
ONSET_GROWTH_M = 0.05


@pytest.mark.parametrize(("kind", "lockstep"), [("pymavlink", False), ("pymavlink", True),
                                                pytest.param("mavsdk", False, marks=pytest.mark.slow)])
async def test_unstable_gain_is_caught_within_a_second_and_the_vehicle_lands(kind, lockstep, tmp_path):
    """Also with staleness on the vehicle's clock (``lockstep``, as ``offboard fly --fast`` flies)."""
    async with MockVehicle(mock_config(kind)) as mock:
        flight = Flight(transport(kind, mock.address[1]), TrackingController(VEHICLE, -K, F8),
                        FlightConfig(lockstep=lockstep), log_path=tmp_path / "f.csv")
        with pytest.raises(FlightAborted, match=r"position error (diverging|.* beyond the bound)") as info:
            await asyncio.wait_for(flight.run(), 90)
        truth = await wait_landed(mock)
    rows = rows_of(tmp_path / "f.csv")
    track = [r for r in rows if r["phase"] == "track" and not r["event"]]
    e0 = float(track[0]["position_error_m"])
    onset = next(float(r["vehicle_time_s"]) for r in track
                 if float(r["position_error_m"]) > e0 + ONSET_GROWTH_M)
    abort = next(float(r["vehicle_time_s"]) for r in reversed(track))
    caught_after_s = abort - onset
    print(f"\n-K ({kind}, lockstep {lockstep}): caught {caught_after_s:.2f} s after the onset, "
          f"farthest from the path {farthest_from_path(flight, rows):.2f} m: {info.value}")
    assert 0 <= caught_after_s <= 1.0, caught_after_s
    phases = {r["phase"] for r in rows}
    assert {"hold", "land"} <= phases
    events = [r["event"] for r in rows if r["event"]]
    assert "hold confirmed by the vehicle" in events and "land confirmed by the vehicle" in events
    assert farthest_from_path(flight, rows) < 2.0
    assert "vehicle confirmed landed and disarmed" in str(info.value)
    assert not flight.summary.completed and flight.summary.landed_confirmed
    assert truth.landed_state.value == "ON_GROUND" and not truth.armed


# The mock of this branch answers a command (and sends the heartbeat that follows a change) to the client
# that spoke last: a second client's command would hide the change from the flying client until the next
# 1 Hz heartbeat. The faults are therefore made through the mock's own state machine (its public commands,
# under its lock), which announces them on the flying client's link at once.
@pytest.mark.parametrize("kind", TRANSPORTS)
async def test_forced_disarm_in_flight_is_an_abort_never_a_success(kind, tmp_path):
    async with MockVehicle(mock_config(kind)) as mock:
        flight, exc = await fly_with_trigger(kind, mock, TrackingController(VEHICLE, K, F8), 1.0,
                                             lambda: mock._sim.disarm(force=True), tmp_path)
        truth = await wait_landed(mock)
        await asyncio.sleep(1.5 if kind == "pymavlink" else 0.0)  # past the offboard-loss timeout (1 s)
        history, failsafes = mock.history, mock.counters["failsafes"]
    assert isinstance(exc, FlightAborted), exc
    text = str(exc)
    assert text.startswith("vehicle disarmed during tracking")
    # a fall, said as such: the height it was disarmed at, and the speed it hit the ground with
    assert "landed" not in text
    assert "; disarmed in the air at 2.0 m; fell to the ground (impact about " in text
    impact = float(text.rsplit("impact about ", 1)[1].split(" m/s")[0])
    fastest_down = max(float(h.state[2]) for h in history)  # the mock's own record of the fall
    assert abs(impact - fastest_down) <= 0.5 + 0.1 * fastest_down, (impact, fastest_down)
    assert not flight.summary.completed and not flight.summary.landed_confirmed
    assert flight.summary.fall_height_m == pytest.approx(2.0, abs=0.05)
    assert f"{flight.summary.impact_speed_m_s:.0f}" == f"{impact:.0f}"
    assert truth.landed_state.value == "ON_GROUND" and not truth.armed
    # no failsafe acts on a disarmed vehicle, though the setpoints stopped while it was still in OFFBOARD
    assert failsafes == 0, failsafes


async def test_a_landed_state_during_tracking_is_an_abort(tmp_path):
    class FalseLanded(PymavlinkTransport):
        """Reports ON_GROUND once (a land detector's report), then the truth again."""

        lie = False

        def _on_extended_sys_state(self, m, addr):
            super()._on_extended_sys_state(m, addr)
            if self.lie:
                self._status.landed_state, self.lie = "ON_GROUND", False

    async with MockVehicle(mock_config()) as mock:
        tr = FalseLanded(f"udpout://127.0.0.1:{mock.address[1]}")

        def progress(t, duration, err):
            if t >= 1.0 and not hasattr(tr, "fired"):
                tr.fired = tr.lie = True

        flight = Flight(tr, TrackingController(VEHICLE, K, F8), FlightConfig(), progress=progress)
        with pytest.raises(FlightAborted, match=r"^vehicle reports landed state ON_GROUND during tracking"):
            await asyncio.wait_for(flight.run(), 90)
        truth = await wait_landed(mock)
    assert not flight.summary.completed and flight.summary.landed_confirmed
    assert truth.landed_state.value == "ON_GROUND" and not truth.armed


async def test_leaving_offboard_is_an_abort_and_the_vehicle_lands(tmp_path):
    async with MockVehicle(mock_config()) as mock:
        _, exc = await fly_with_trigger("pymavlink", mock, TrackingController(VEHICLE, K, F8), 1.0,
                                        lambda: mock._sim.set_mode(FlightMode.AUTO_LOITER), tmp_path)
        truth = await wait_landed(mock)
    assert isinstance(exc, FlightAborted), exc
    assert str(exc).startswith("vehicle left OFFBOARD during tracking (now AUTO.LOITER)")
    assert str(exc).endswith("vehicle confirmed landed and disarmed")
    assert truth.landed_state.value == "ON_GROUND" and not truth.armed


async def test_a_second_client_disarming_the_vehicle_is_never_a_success(tmp_path):
    """The fault as a ground station makes it (COMMAND_LONG ARM_DISARM, param2 21196): whichever check sees
    it first (the heartbeat, or the fall), the flight aborts and the vehicle ends on the ground."""
    async with MockVehicle(mock_config()) as mock:
        gcs = SecondClient(mock)
        try:
            flight, exc = await fly_with_trigger(
                "pymavlink", mock, TrackingController(VEHICLE, K, F8), 1.0,
                lambda: gcs.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196), tmp_path)
            truth = await wait_landed(mock)
        finally:
            gcs.close()
    assert isinstance(exc, FlightAborted), exc
    assert str(exc).startswith("vehicle disarmed during tracking"), exc
    assert not flight.summary.completed
    assert truth.landed_state.value == "ON_GROUND" and not truth.armed


@pytest.mark.parametrize("kind", TRANSPORTS)
async def test_a_ten_second_black_out_ends_landed_and_disarmed(kind, tmp_path):
    """The mock keeps its default offboard-loss failsafe (Hold) and its data-link-loss failsafe is off: the
    vehicle hovers in Hold through the outage and lands through offboard's recovery once the link is back."""
    cfg = mock_config(kind, datalink_loss_action="none")
    async with MockVehicle(cfg) as mock, LossyProxy(("127.0.0.1", mock.address[1])) as proxy:
        flight, exc = await fly_with_trigger(kind, mock, TrackingController(VEHICLE, K, F8), 1.0,
                                             lambda: proxy.blackout(10.0), tmp_path, port=proxy.port)
        truth = await wait_landed(mock)
    assert isinstance(exc, FlightAborted), exc
    assert str(exc).startswith("telemetry lost")
    assert str(exc).endswith("vehicle confirmed landed and disarmed")
    assert not flight.summary.completed and flight.summary.landed_confirmed
    assert truth.landed_state.value == "ON_GROUND" and not truth.armed
    assert mock.counters["failsafes"] >= 1  # the vehicle's own offboard-loss failsafe held it meanwhile
    events = [r["event"] for r in rows_of(tmp_path / "f.csv") if r["event"]]
    assert any(e.startswith("no message from the vehicle") for e in events)
    assert any(e.startswith("telemetry back: vehicle reports AUTO.LOITER") for e in events)


async def test_a_black_out_longer_than_the_data_link_timeout_lands_by_the_vehicles_failsafe(tmp_path):
    """PX4's data-link-loss failsafe (shortened to 3 s here) lands the vehicle during a 10 s outage; when the
    link returns, offboard acts on what the vehicle reports and confirms it landed and disarmed."""
    cfg = mock_config(datalink_loss_timeout_s=3.0, datalink_loss_action="land")
    async with MockVehicle(cfg) as mock, LossyProxy(("127.0.0.1", mock.address[1])) as proxy:
        flight, exc = await fly_with_trigger("pymavlink", mock, TrackingController(VEHICLE, K, F8), 1.0,
                                             lambda: proxy.blackout(10.0), tmp_path, port=proxy.port)
        truth = await wait_landed(mock)
        datalink_failsafes = mock.counters["datalink_failsafes"]
    assert isinstance(exc, FlightAborted), exc
    assert str(exc).startswith("telemetry lost")
    # it came down during the outage, by itself: said so
    assert str(exc).endswith("; the vehicle came down by its own failsafe while the link was down; "
                             "vehicle confirmed landed and disarmed"), exc
    assert datalink_failsafes == 1
    assert not flight.summary.completed and flight.summary.landed_confirmed
    assert truth.landed_state.value == "ON_GROUND" and not truth.armed


async def test_a_failsafe_landing_seen_when_the_link_returns_is_the_vehicles_not_ours(tmp_path):
    """The link returns while the vehicle's data-link-loss failsafe is landing it: the landing began while
    nothing of ours reached it, so the log and the outcome name the failsafe, not our command.

    In real time: the failsafe (7 s) comes while our Land is being sent into the silence (Hold twice first,
    3.2 s each), so that no late Hold of ours can reach it as the link returns.
    """
    cfg = mock_config("mavsdk", datalink_loss_timeout_s=7.0, datalink_loss_action="land")
    async with MockVehicle(cfg) as mock, LossyProxy(("127.0.0.1", mock.address[1])) as proxy:

        async def end_blackout_while_landing():
            while not (mock.truth().mode == FlightMode.AUTO_LAND and -mock.truth().state[6] < 1.2):
                await asyncio.sleep(0.01)
            proxy.blackout(0.0)

        watchers: list[asyncio.Task] = []

        def cut():
            proxy.blackout(1e6)
            watchers.append(asyncio.create_task(end_blackout_while_landing()))

        _, exc = await fly_with_trigger("pymavlink", mock, TrackingController(VEHICLE, K, F8), 1.0, cut,
                                        tmp_path, port=proxy.port)
        await watchers[0]
        truth = await wait_landed(mock)
        datalink_failsafes = mock.counters["datalink_failsafes"]
    assert isinstance(exc, FlightAborted), exc
    assert datalink_failsafes == 1
    assert str(exc).endswith("; landing by the vehicle's own failsafe (AUTO.LAND while the link was down); "
                             "vehicle confirmed landed and disarmed"), exc
    events = [r["event"] for r in rows_of(tmp_path / "f.csv") if r["event"]]
    back = next(e for e in events if e.startswith("telemetry back"))
    assert back.startswith("telemetry back: vehicle reports AUTO.LAND, LANDING, armed (it switched to "
                           "AUTO.LAND while the link was down: its own failsafe, not our command)"), back
    assert "land confirmed by the vehicle" not in events
    assert truth.landed_state.value == "ON_GROUND" and not truth.armed


async def test_a_vehicle_that_never_comes_back_is_exit_4_with_its_last_state(tmp_path):
    async with MockVehicle(mock_config()) as mock, LossyProxy(("127.0.0.1", mock.address[1])) as proxy:
        flight, exc = await fly_with_trigger("pymavlink", mock, TrackingController(VEHICLE, K, F8), 1.0,
                                             lambda: proxy.blackout(1e6), tmp_path, port=proxy.port,
                                             recovery_timeout_s=5.0)
    assert isinstance(exc, LinkError), exc  # the CLI's exit code 4
    text = str(exc)
    assert text.startswith("telemetry lost")
    # silent, the vehicle's mode and armed state are only as its last heartbeat said
    assert "never came back" in text and "last known state: IN_AIR (no heartbeat for" in text
    assert "the last said OFFBOARD, armed" in text
    assert "not confirmed" in text and "commanded hold" not in text
    assert not flight.summary.landed_confirmed
    rows = rows_of(tmp_path / "f.csv")
    assert rows[-1]["event"].startswith("end: telemetry lost")  # flushed to the last line
    # the stated bound is a bound: from the loss seen to the end, --recovery-timeout and not much more
    lost_s = next(float(r["time_s"]) for r in rows if r["event"].startswith("telemetry lost"))
    took_s = float(rows[-1]["time_s"]) - lost_s
    print(f"\nrecovery timeout 5 s: gave up {took_s:.2f} s after the loss was seen")
    assert 5.0 <= took_s <= 6.0, took_s


@pytest.mark.parametrize("kind", TRANSPORTS)
async def test_after_tracking_no_stale_setpoint_holds_the_vehicle_in_offboard(kind, tmp_path):
    """Hold and land are refused, so the vehicle is still in OFFBOARD when tracking ends: with no setpoint
    from us (and none re-sent by MAVSDK), its own offboard-loss failsafe must take it out while we still
    talk to it."""
    base = transport(kind, 1).__class__

    class NoHoldNoLand(base):
        async def hold(self):
            from offboard import CommandError

            raise CommandError("hold", "DENIED")

        async def land(self):
            from offboard import CommandError

            raise CommandError("land", "DENIED")

    async with MockVehicle(mock_config(kind)) as mock:
        tr = NoHoldNoLand(f"udpout://127.0.0.1:{mock.address[1]}")
        flight = Flight(tr, TrackingController(VEHICLE, -K, F8), FlightConfig(recovery_timeout_s=4.0),
                        log_path=tmp_path / "f.csv")
        with pytest.raises(FlightAborted, match="not confirmed landed and disarmed"):
            await asyncio.wait_for(flight.run(), 90)
        failsafes = mock.counters["failsafes"]
    assert failsafes == 1
    events = [r["event"] for r in rows_of(tmp_path / "f.csv") if r["event"]]
    stop = events.index("setpoints stopped")
    # in Hold by its failsafe, our hold refused: said so, never "hold confirmed"
    assert "hold confirmed by the vehicle" not in events[stop:]
    assert any(e.startswith("the vehicle reports AUTO.LOITER") and "but our hold was not acknowledged "
               "(refused: DENIED): its own failsafe or another client's command" in e for e in events[stop:])


async def test_a_vehicle_restarted_in_the_air_is_reported_as_restarted_never_as_landed(tmp_path):
    """The vehicle dies at 2 m and a new instance starts on the same TCP port, disarmed on the ground: its
    heartbeat and its state are not the vehicle we flew, and its clock (time_boot_ms) starting again shows
    it. The outcome says the vehicle restarted in the air and its state is unknown."""
    first = MockVehicle(mock_config(url="tcpin://127.0.0.1:0"))
    await first.__aenter__()
    port = first.address[1]
    second = MockVehicle(mock_config(url=f"tcpin://127.0.0.1:{port}"))
    restarting: list[asyncio.Task] = []

    async def restart():
        await first.close()  # the process dies: the TCP connection drops
        await second.__aenter__()  # a new one listens on the same port

    def progress(t, duration, err):
        if t >= 1.0 and not restarting:
            restarting.append(asyncio.create_task(restart()))

    tr = PymavlinkTransport(f"tcpout://127.0.0.1:{port}")
    flight = Flight(tr, TrackingController(VEHICLE, K, F8), FlightConfig(recovery_timeout_s=20.0),
                    log_path=tmp_path / "f.csv", progress=progress)
    try:
        with pytest.raises(FlightAborted) as info:
            await asyncio.wait_for(flight.run(), 90)
        await restarting[0]
        new_truth = second.truth()
    finally:
        await first.close()
        await second.close()
    text = str(info.value)
    print("\nrestart outcome:", text)
    assert "; the vehicle restarted while in the air at 2.0 m (moving at " in text, text
    assert "its state is unknown; after the restart it reports " in text and text.endswith("disarmed")
    assert "confirmed landed" not in text
    assert not flight.summary.completed and not flight.summary.landed_confirmed
    assert flight.summary.vehicle_restarted
    assert tr.status.restarts == 1 and tr.status.restart.armed and tr.status.restart.landed_state == "IN_AIR"
    assert not new_truth.armed and new_truth.landed_state.value == "ON_GROUND"  # what the new instance is
    events = [r["event"] for r in rows_of(tmp_path / "f.csv") if r["event"]]
    lost = next(i for i, e in enumerate(events) if e.startswith("telemetry lost"))
    assert not any("confirmed" in e and "not confirmed" not in e for e in events[lost:]), events[lost:]



#: Our MAVLink ids: the pymavlink transport's (a ground station, 255 / 190) and MAVSDK's default.
OUR_IDS = {"pymavlink": (255, 190), "mavsdk": (245, 190)}


class Spoofer:
    """A stranger with our system and component ids on another UDP port, streaming its own velocity setpoint
    to the vehicle at ``rate_hz``: the vehicle flies the latest setpoint from anyone."""

    def __init__(self, mock, ids, velocity=(0.6, -0.6, 0.1), rate_hz=100.0):
        self.addr = ("127.0.0.1", mock.address[1])
        self.mav = mavlink2.MAVLink(None, srcSystem=ids[0], srcComponent=ids[1])
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.velocity, self.period_s = velocity, 1.0 / rate_hz
        self.started_s: float | None = None  # loop time of the first setpoint
        self.sent = 0

    async def run(self):
        loop = asyncio.get_running_loop()
        self.started_s = loop.time()
        while True:
            boot_ms = int(loop.time() * 1000) & 0xFFFFFFFF
            msg = self.mav.set_position_target_local_ned_encode(
                boot_ms, 1, 1, mavlink2.MAV_FRAME_LOCAL_NED, 0x05C7, 0, 0, 0, *self.velocity, 0, 0, 0, 0, 0)
            self.sock.sendto(msg.pack(self.mav), self.addr)
            self.sent += 1
            await asyncio.sleep(self.period_s)

    def close(self):
        self.sock.close()


@pytest.mark.parametrize("kind", TRANSPORTS)
async def test_a_spoofer_with_our_ids_is_caught_within_a_second_by_the_setpoint_echo(kind, tmp_path):
    """Real time for both transports: the stranger's share of the setpoints needs the wall clock (in lockstep
    ours would advance the simulation between two of its). The vehicle interleaves both senders (a second
    offboard computer at the usual 100 Hz); its POSITION_TARGET_LOCAL_NED shows setpoints we never sent."""
    async with MockVehicle(mock_config("mavsdk")) as mock:
        spoofer = Spoofer(mock, OUR_IDS[kind])
        tasks = set()
        try:
            flight, exc = await fly_with_trigger(
                kind, mock, TrackingController(VEHICLE, K, F8), 2.0,
                lambda: tasks.add(asyncio.ensure_future(spoofer.run())), tmp_path)
        finally:
            for t in tasks:
                t.cancel()
            spoofer.close()
        truth = await wait_landed(mock)
        accepted = mock.counters["setpoints"]
    assert isinstance(exc, FlightAborted), exc
    assert str(exc).startswith("the vehicle follows setpoints this flight did not send"), exc
    assert str(exc).endswith("vehicle confirmed landed and disarmed")
    assert spoofer.sent > 0 and accepted > spoofer.sent  # the stranger's setpoints were taken
    rows = rows_of(tmp_path / "f.csv")
    caught = next(float(r["time_s"]) for r in rows if r["event"].startswith("the vehicle follows setpoints"))
    caught_after_s = caught - (spoofer.started_s - flight._start_s)
    assert 0 < caught_after_s <= 1.0, caught_after_s
    assert flight.summary.setpoint_echo.startswith("active: ")
    assert not flight.summary.completed and flight.summary.landed_confirmed
    assert truth.landed_state.value == "ON_GROUND" and not truth.armed


async def test_a_vehicle_without_the_setpoint_echo_is_flown_as_before_with_a_note(tmp_path):
    class NoEcho(PymavlinkTransport):
        """A vehicle (or a link) that does not stream POSITION_TARGET_LOCAL_NED."""

        def _on_position_target_local_ned(self, m, addr):
            pass

    async with MockVehicle(mock_config()) as mock:
        flight = Flight(NoEcho(f"udpout://127.0.0.1:{mock.address[1]}"), TrackingController(VEHICLE, K, F8),
                        FlightConfig(), log_path=tmp_path / "f.csv")
        summary = await asyncio.wait_for(flight.run(), 90)
    assert summary.completed, summary.reason
    assert summary.setpoint_echo.startswith("inactive: the vehicle streamed no POSITION_TARGET_LOCAL_NED")
    events = [r["event"] for r in rows_of(tmp_path / "f.csv") if r["event"]]
    assert any(e.startswith("no POSITION_TARGET_LOCAL_NED from the vehicle") for e in events)
