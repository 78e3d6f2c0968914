"""Whole flights against the mock vehicle over loopback UDP (fast lockstep mode unless stated)."""

import asyncio
import csv
import json
import re
import signal
import sys

import numpy as np
import pytest

from offboard import (
    CommandError,
    Flight,
    FlightAborted,
    FlightConfig,
    PymavlinkTransport,
    TrackingController,
    VelocitySetpointNed,
)
from rrlqr import design
from rrlqr.vehicles import px4
from sitl_mock import MockConfig, MockVehicle
from trajectories import Figure8

VEHICLE = px4()
K = design(VEHICLE.model, VEHICLE.weights, form="closed", mu=VEHICLE.mu, method="doubling").K
F8 = Figure8(period_s=12.0, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0, laps=1)

# RMS position error bound for a full 8 with random time-varying alpha. Measured over seeds 0..9 in fast
# mode with pymavlink: 0.009 to 0.012 m (the largest single error, about 0.1 m, is the altitude offset left
# by the takeoff). The same 8 flown with the feedforward only (K = 0) gives 0.067 m and with K only (no
# feedforward) 0.23 m: 0.03 m is 2.5 times the worst measured value and well below what a broken gain or
# feedforward gives.
RMS_BOUND_M = 0.03


def mock_config(**kw):
    # fast_idle_s: after tracking no setpoints go out and the lockstep vehicle steps on its own; 4 ms of wall
    # time per 10 ms step keeps the landings short
    base = dict(url="udpin://127.0.0.1:0", model=VEHICLE, rate_hz=100.0, alpha="random", seed=1, speed="fast",
                fast_idle_s=0.004)
    base.update(kw)
    return MockConfig(**base)


def link(mock, kind="pymavlink"):
    url = f"udpout://127.0.0.1:{mock.address[1]}"
    if kind == "mavsdk":
        from offboard.transports._mavsdk import MavsdkTransport

        return MavsdkTransport(url)
    return PymavlinkTransport(url)


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "speed"), [("pymavlink", "fast"), ("mavsdk", "realtime")])
async def test_full_figure8_with_random_alpha(kind, speed, tmp_path):
    log_path = tmp_path / "flight.csv"
    # the mock's own idle step (one model period): lockstep stays exact while tracking
    async with MockVehicle(mock_config(speed=speed, seed=7, fast_idle_s=None)) as mock:
        flight = Flight(link(mock, kind), TrackingController(VEHICLE, K, F8), FlightConfig(),
                        log_path=log_path)
        summary = await asyncio.wait_for(flight.run(), 120)
        truth = mock.truth()
        counters = mock.counters
    assert summary.completed, summary.reason
    assert summary.rms_position_error_m < RMS_BOUND_M
    assert summary.max_position_error_m < 0.25
    assert counters["failsafes"] == 0  # the offboard-loss failsafe never fired
    assert truth.landed_state == "ON_GROUND" and not truth.armed
    assert summary.setpoint_rate_hz == pytest.approx(100.0, rel=0.05)
    rows = read_rows(log_path)
    track = [r for r in rows if r["phase"] == "track" and not r["event"]]
    assert len(track) >= 0.95 * 100 * F8.duration_s
    assert all(r["mode"] == "OFFBOARD" for r in track[5:])
    # the logged reference closes the 8: it starts and ends at the centre
    assert float(track[0]["ref_north_m"]) == pytest.approx(float(track[-1]["ref_north_m"]), abs=1e-6)


class DroppingTelemetry(PymavlinkTransport):
    """Loses LOCAL_POSITION_NED once told to (a link that goes silent one way)."""

    drop = False

    def _on_local_position_ned(self, m, addr):
        if not self.drop:
            super()._on_local_position_ned(m, addr)


async def test_stale_telemetry_stops_tracking_and_lands(tmp_path):
    async with MockVehicle(mock_config()) as mock:
        tr = DroppingTelemetry(f"udpout://127.0.0.1:{mock.address[1]}")

        def progress(t, duration, err):
            if t > 2.0:
                tr.drop = True

        flight = Flight(tr, TrackingController(VEHICLE, K, F8), FlightConfig(), log_path=tmp_path / "l.csv",
                        progress=progress)
        with pytest.raises(FlightAborted, match=r"telemetry lost.*vehicle confirmed landed and disarmed"):
            await asyncio.wait_for(flight.run(), 60)
        truth = mock.truth()
    assert truth.landed_state == "ON_GROUND" and not truth.armed
    assert not flight.summary.completed
    assert read_rows(tmp_path / "l.csv")  # the log was flushed


async def test_cancel_mid_flight_holds_lands_and_disarms(tmp_path):
    async with MockVehicle(mock_config()) as mock:
        tracking = asyncio.Event()

        def progress(t, duration, err):
            if t > 1.5:
                tracking.set()

        flight = Flight(link(mock), TrackingController(VEHICLE, K, F8), FlightConfig(),
                        log_path=tmp_path / "l.csv", progress=progress)
        task = asyncio.create_task(flight.run())
        await asyncio.wait_for(tracking.wait(), 30)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await asyncio.wait_for(task, 60)
        truth = mock.truth()
    assert truth.landed_state == "ON_GROUND" and not truth.armed
    assert flight.summary.reason == "interrupted; vehicle confirmed landed and disarmed"
    assert not flight.summary.completed and flight.summary.landed_confirmed
    assert read_rows(tmp_path / "l.csv")


class MuteSetpoints(PymavlinkTransport):
    """Never sends a setpoint: OFFBOARD must then be denied by the vehicle."""

    async def send_velocity(self, setpoint: VelocitySetpointNed) -> None:
        return None


async def test_offboard_denied_is_a_clean_error_and_the_vehicle_lands():
    async with MockVehicle(mock_config()) as mock:
        tr = MuteSetpoints(f"udpout://127.0.0.1:{mock.address[1]}")
        flight = Flight(tr, TrackingController(VEHICLE, K, F8), FlightConfig(command_budget_s=4.0))
        with pytest.raises(CommandError, match="OFFBOARD") as info:
            await asyncio.wait_for(flight.run(), 60)
        truth = mock.truth()
    # "not now" (no setpoint stream yet) can pass: retried until the budget is spent, then reported as such
    assert info.value.result == "TEMPORARILY_REJECTED"
    assert "not confirmed by the vehicle after" in str(info.value)
    assert truth.landed_state == "ON_GROUND" and not truth.armed
    assert truth.mode != "OFFBOARD"


async def test_the_library_refuses_mavsdk_on_a_lockstep_vehicle():
    """The CLI's rule (no --fast with --transport mavsdk) holds in the library too: MAVSDK's own 20 Hz re-send
    would step a lockstep vehicle behind the controller's back, so the transport refuses it when it opens,
    before anything is sent; pymavlink flies it."""
    pytest.importorskip("mavsdk")
    async with MockVehicle(mock_config()) as mock:
        flight = Flight(link(mock, "mavsdk"), TrackingController(VEHICLE, K, F8), FlightConfig())
        with pytest.raises(ValueError, match=r"^the mavsdk transport cannot fly a lockstep vehicle"):
            await asyncio.wait_for(flight.run(), 30)
        truth = mock.truth()
    assert not truth.armed and truth.mode != "OFFBOARD" and mock.counters["setpoints"] == 0
    assert not flight.summary.completed


class StartRefusedLocally(PymavlinkTransport):
    """Refuses the first two OFFBOARD requests as MAVSDK does when a heartbeat made it forget the setpoint."""

    refusals = 2

    async def start_offboard(self) -> None:
        if self.refusals:
            self.refusals -= 1
            raise CommandError("start_offboard", "NO_SETPOINT_SET")
        await super().start_offboard()


async def test_a_refusal_that_can_pass_is_retried_within_the_command_budget(tmp_path):
    async with MockVehicle(mock_config()) as mock:
        tr = StartRefusedLocally(f"udpout://127.0.0.1:{mock.address[1]}")
        flight = Flight(tr, TrackingController(VEHICLE, K, F8), FlightConfig(), log_path=tmp_path / "f.csv")
        summary = await asyncio.wait_for(flight.run(), 60)
    assert summary.completed, summary.reason
    assert tr.refusals == 0
    events = [r["event"] for r in read_rows(tmp_path / "f.csv") if r["event"]]
    assert "OFFBOARD confirmed by the vehicle (attempt 3)" in events


async def test_arming_denied_is_a_clean_error():
    async with MockVehicle(mock_config(preflight_failure="gyro not calibrated")) as mock:
        flight = Flight(link(mock), TrackingController(VEHICLE, K, F8), FlightConfig())
        with pytest.raises(CommandError, match="arm") as info:
            await asyncio.wait_for(flight.run(), 30)
        truth = mock.truth()
    assert info.value.result == "DENIED"
    assert not truth.armed and truth.landed_state == "ON_GROUND"


async def run_cli(*argv, interrupt_after_s=None, sig=signal.SIGINT):
    pipe = asyncio.subprocess.PIPE
    proc = await asyncio.create_subprocess_exec(sys.executable, "-m", "offboard", *argv, stdout=pipe,
                                                stderr=pipe)
    if interrupt_after_s is not None:
        await asyncio.sleep(interrupt_after_s)
        proc.send_signal(sig)
    out, err = await asyncio.wait_for(proc.communicate(), 120)
    return proc.returncode, out.decode(), err.decode()


def _errors(err):
    """The lines of stderr other than the warnings (about the gain) printed before the flight."""
    return [line for line in err.strip().splitlines() if not line.startswith("offboard: warning:")]


@pytest.mark.slow
async def test_cli_fly_against_the_embedded_mock(tmp_path):
    log, png = tmp_path / "f.csv", tmp_path / "f.png"
    code, out, err = await run_cli("fly", "--fast", "--period", "8", "--json", "--quiet", "--log", str(log),
                                   "--plot", str(png))
    assert code == 0, err
    summary = json.loads(out)
    assert summary["completed"] and summary["rms_position_error_m"] < RMS_BOUND_M
    assert log.stat().st_size > 0 and png.stat().st_size > 10_000


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
async def test_cli_a_signal_lands_and_exits_128_plus_its_number(sig):
    """Ctrl-C exits 130 and SIGTERM 143 (the shell's 128 + signal number), after the vehicle landed."""
    # 12 s: in the air on a loaded machine too (start-up, connection and take-off take about 5 s when idle)
    code, out, err = await run_cli("fly", "--period", "30", "--json", "--quiet", interrupt_after_s=12.0,
                                   sig=sig)
    assert code == {signal.SIGINT: 130, signal.SIGTERM: 143}[sig], err
    lines = _errors(err)
    assert lines == [f"offboard: interrupted by {sig.name}: vehicle confirmed landed and disarmed"], err
    summary = json.loads(out)
    assert summary["final_landed_state"] == "ON_GROUND" and not summary["armed_at_end"]


async def test_cli_arming_denied_one_line_exit_3():
    async with MockVehicle(mock_config(speed="realtime", preflight_failure="gyro not calibrated")) as mock:
        code, _, err = await run_cli("fly", "--url", f"udpout://127.0.0.1:{mock.address[1]}", "--quiet")
    errors = [line for line in _errors(err) if line.startswith("offboard:")]
    assert code == 3 and len(errors) == 1 and "arm rejected: DENIED" in errors[0]


@pytest.mark.parametrize(("argv", "needle"), [
    (["fly", "--laps", "0"], "--laps"),
    (["fly", "--url", "tcp://1.2.3.4:5"], "URL"),
    (["fly", "--model", "quadrotor", "--rate", "50"], "--rate 100"),
    (["fly", "--period", "1"], "more than 80% of the limit"),
    (["fly", "--model", "quadrotor"], "--max-speed"),
    (["fly", "--fast", "--transport", "mavsdk"], "cannot fly a lockstep vehicle (--fast)"),
])
async def test_cli_bad_input(argv, needle):
    code, _, err = await run_cli(*argv)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1


async def test_no_vehicle_is_a_link_error():
    async with MockVehicle(mock_config()) as mock:
        port = mock.address[1]
    code, _, err = await run_cli("fly", "--url", f"udpout://127.0.0.1:{port}", "--quiet",
                                   "--connect-timeout", "2")
    assert code == 4 and "no link" in err


def test_gain_file_round_trip(tmp_path):
    """A gain exported by rrlqr design is accepted for the model it was designed for, refused otherwise."""
    import subprocess

    from offboard.cli import load_vehicle
    from rrlqr._io import load_gain

    gain = tmp_path / "g.json"
    mfile = tmp_path / "px4.json"
    v = load_vehicle("px4", 100.0)
    m, w = v.model, v.weights
    data = {"F0": m.F0, "G0": m.G0, "F": m.F, "G": m.G, "Q": w.Q, "R": w.R}
    mfile.write_text(json.dumps({**{k: a.tolist() for k, a in data.items()}, "mu": v.mu, "dt": v.dt,
                                 "name": "px4"}))
    p = subprocess.run([sys.executable, "-m", "rrlqr.cli", "design", "--model", str(mfile), "--format",
                        "json", "--output", str(gain)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    np.testing.assert_allclose(load_gain(gain).K, K, rtol=1e-8, atol=1e-10)
    p = subprocess.run([sys.executable, "-m", "offboard", "fly", "--model", "quadrotor", "--gain", str(gain)],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "does not fit model 'quadrotor'" in p.stderr
    assert "different matrices" in p.stderr


class DeafToHeartbeats(PymavlinkTransport):
    """Stops hearing HEARTBEAT once told to (positions keep coming)."""

    deaf = False

    def _on_heartbeat(self, m, addr):
        if not self.deaf:
            super()._on_heartbeat(m, addr)


async def test_lost_heartbeat_aborts_and_lands():
    async with MockVehicle(mock_config()) as mock:
        tr = DeafToHeartbeats(f"udpout://127.0.0.1:{mock.address[1]}")

        def progress(t, duration, err):
            if t > 1.0:
                tr.deaf = True

        # Deaf to heartbeats, the flight cannot see the mode or the armed state: it lands on the ACKs and the
        # landed state, and cannot confirm the disarm (so the recovery ends at its timeout). The vehicle steps
        # in lockstep (its clock runs ahead of real time, or behind on a loaded machine), so the silence is
        # counted on its clock: 1.5 s of it pass well before the end of the 12 s trajectory, whatever the
        # machine.
        flight = Flight(tr, TrackingController(VEHICLE, K, F8),
                        FlightConfig(heartbeat_timeout_s=1.5, recovery_timeout_s=10.0, lockstep=True),
                        progress=progress)
        with pytest.raises(FlightAborted) as info:
            await asyncio.wait_for(flight.run(), 60)
        text = str(info.value)
        assert re.search(r"no heartbeat from the vehicle for 1\.[5-9] s of its clock.*"
                         r"not confirmed landed and disarmed", text), text
        # what it reports at the end is what it said: the mode and armed state only as the last heartbeat's
        said = r"it reports ON_GROUND \(no heartbeat for \d+ s; the last said OFFBOARD, armed\)"
        assert re.search(said, text), text
        assert not flight.summary.trajectory_flown
        await asyncio.sleep(0.5)
        truth = mock.truth()
    assert truth.landed_state == "ON_GROUND"


class LandRefused(PymavlinkTransport):
    """A vehicle link on which hold and land are refused."""

    async def land(self) -> None:
        raise CommandError("land", "DENIED")

    async def hold(self) -> None:
        raise CommandError("set mode AUTO.LOITER", "DENIED")


async def test_a_vehicle_that_does_not_land_is_not_a_completed_flight():
    short = Figure8(period_s=4.0, amplitude_x_m=0.5, amplitude_y_m=0.25, altitude_m=2.0, laps=1)
    async with MockVehicle(mock_config()) as mock:
        flight = Flight(LandRefused(f"udpout://127.0.0.1:{mock.address[1]}"),
                        TrackingController(VEHICLE, K, short), FlightConfig(recovery_timeout_s=3.0))
        with pytest.raises(FlightAborted, match=r"^trajectory flown; vehicle not confirmed landed"):
            await asyncio.wait_for(flight.run(), 60)
    assert not flight.summary.completed and flight.summary.armed_at_end


async def test_an_unexpected_error_in_a_flight_task_is_raised_plainly_and_the_vehicle_lands():
    async with MockVehicle(mock_config()) as mock:
        def progress(t, duration, err):
            if t > 1.0:
                raise RuntimeError("display broke")

        flight = Flight(link(mock), TrackingController(VEHICLE, K, F8), FlightConfig(), progress=progress)
        with pytest.raises(RuntimeError, match="display broke"):  # not an ExceptionGroup
            await asyncio.wait_for(flight.run(), 60)
        truth = mock.truth()
    assert truth.landed_state == "ON_GROUND" and not truth.armed


async def test_no_sample_is_used_before_the_first_attitude():
    async with MockVehicle(mock_config()) as mock:
        tr = PymavlinkTransport(f"udpout://127.0.0.1:{mock.address[1]}")
        await tr.open(timeout_s=10)
        try:
            await tr.set_telemetry_rate(100.0)
            tr._yaw = (float("nan"), float("nan"))  # as right after opening, before any ATTITUDE
            tr._latest = None  # ... and before any position
            tr._on_local_position_ned(type("M", (), dict(x=0.0, y=0.0, z=0.0, vx=0.0, vy=0.0, vz=0.0,
                                                          time_boot_ms=0))(), ("127.0.0.1", 0))
            assert not tr.latest.is_finite()
            tel = await tr.next_telemetry(timeout_s=2)
            while not tel.is_finite():
                tel = await tr.next_telemetry(timeout_s=2)
            assert tel.yaw_rad == pytest.approx(mock.truth().state[7], abs=1e-3)
        finally:
            await tr.close()


async def test_cli_bad_log_path_is_one_line():
    code, _, err = await run_cli("fly", "--fast", "--quiet", "--log", "/nonexistent-dir/x.csv")
    assert code == 2 and "cannot write the flight log" in err and len(_errors(err)) == 1


class LandAnswerLost(PymavlinkTransport):
    """A land whose answer is lost. ``late``: the first land goes unanswered and does nothing yet; the
    vehicle carries it out while refusing the repeat (as a vehicle refuses a land it already does).
    Otherwise the first land is carried out at once, its answer lost."""

    late = False
    lands = 0

    async def land(self) -> None:
        self.lands += 1
        if not self.late and self.lands == 1:
            await super().land()
        elif self.late and self.lands == 2:
            self.carried_out = asyncio.ensure_future(super().land())
            raise CommandError("land", "DENIED")
        elif self.lands > 1:
            raise CommandError("land", "DENIED")
        raise CommandError("land", "TIMEOUT", sends=3)


@pytest.mark.parametrize("late", [False, True], ids=["answer-lost", "repeat-refused"])
async def test_a_land_whose_answer_was_lost_is_not_called_another_clients(late, tmp_path):
    """The vehicle lands on our land, whose answer is lost: the flight says the answer may have been lost,
    or that a refused repeat may be the vehicle refusing what it already does; never plainly someone
    else's command, and never "confirmed"."""
    short = Figure8(period_s=4.0, amplitude_x_m=0.5, amplitude_y_m=0.25, altitude_m=2.0, laps=1)
    async with MockVehicle(mock_config()) as mock:
        tr = LandAnswerLost(f"udpout://127.0.0.1:{mock.address[1]}")
        tr.late = late
        flight = Flight(tr, TrackingController(VEHICLE, K, short), FlightConfig(recovery_timeout_s=10.0),
                        log_path=tmp_path / "f.csv")
        await asyncio.wait_for(flight.run(), 60)
        truth = mock.truth()
    assert truth.landed_state == "ON_GROUND" and not truth.armed
    events = [r["event"] for r in read_rows(tmp_path / "f.csv") if r["event"]]
    said = [e for e in events if "but our land was not acknowledged" in e]
    assert len(said) == 1, events
    why = ("(refused: DENIED): it may have done our land sent before, whose answer was lost, and refused the "
           "repeat" if late else "(no answer): its answer to our land may have been lost")
    assert why in said[0] and said[0].endswith("or its own failsafe or another client's command did it"), said
    assert "land confirmed by the vehicle" not in events
