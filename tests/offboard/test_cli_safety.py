"""The ``offboard fly`` command on faults: exit codes, one line naming the cause, the pre-flight summary."""

import asyncio
import json
import sys

from rrlqr import design, model_digest, spectral_radius
from rrlqr.vehicles import px4
from sitl_mock import MockConfig, MockVehicle

VEHICLE = px4()
K = design(VEHICLE.model, VEHICLE.weights, form="closed", mu=VEHICLE.mu, method="doubling").K


async def run_cli(*argv, timeout_s=120):
    pipe = asyncio.subprocess.PIPE
    proc = await asyncio.create_subprocess_exec(sys.executable, "-m", "offboard", *argv, stdout=pipe,
                                                stderr=pipe)
    out, err = await asyncio.wait_for(proc.communicate(), timeout_s)
    return proc.returncode, out.decode(), err.decode()


async def test_an_unstable_gain_exits_1_naming_the_cause_and_what_was_confirmed(tmp_path):
    """Flown on purpose (fault test): refused before arming unless --allow-unsafe-gain, which says so."""
    gain = tmp_path / "minus_k.json"
    gain.write_text(json.dumps({"K": (-K).tolist(), "dt": VEHICLE.dt, "model": "px4",
                                "model_sha256": model_digest(VEHICLE.model)}))
    code, out, err = await run_cli("fly", "--fast", "--quiet", "--json", "--gain", str(gain),
                                   "--allow-unsafe-gain")
    assert code == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 2
    radius = spectral_radius(VEHICLE.model, -K)
    assert lines[0].startswith("offboard: warning: SAFETY CHECK OVERRIDDEN (--allow-unsafe-gain): the "
                               f"gain from {gain} fails: closed loop not Schur stable: spectral radius "
                               f"{radius:.4f}")
    assert lines[1].startswith("offboard: flight aborted: position error")
    assert lines[1].endswith("vehicle confirmed landed and disarmed")
    summary = json.loads(out)
    assert not summary["completed"] and summary["landed_confirmed"] and not summary["armed_at_end"]
    assert summary["safety_check"].startswith("OVERRIDDEN (an unsafe gain allowed): closed loop not Schur "
                                              "stable")
    assert summary["margins"]["overridden"] and not summary["margins"]["stable"]
    assert summary["margins"]["spectral_radius"] == radius


async def test_a_flight_over_a_url_prints_the_preflight_summary_first():
    cfg = MockConfig(url="udpin://127.0.0.1:0", model=VEHICLE, rate_hz=100.0, speed="realtime")
    async with MockVehicle(cfg) as mock:
        code, out, err = await run_cli("fly", "--url", f"udpout://127.0.0.1:{mock.address[1]}", "--quiet",
                                       "--trajectory", "hover", "--period", "1")
    assert code == 0, err
    assert out.startswith("pre-flight summary (nothing sent yet):")
    radius = spectral_radius(VEHICLE.model, K)
    assert f"  margins: spectral radius {radius:.4f} (worst at vertex" in out
    assert "  safety check: passed" in out
    assert "setpoint limits: horizontal 5 m/s" in out and "trajectory: hover, 1.00 s" in out
    assert out.index("pre-flight summary") < out.index("flight completed")


async def test_bad_safety_options_are_one_line_exit_2():
    for argv, needle in ((["--abort-error", "0"], "--abort-error"),
                         (["--min-altitude", "3"], "--min-altitude"),
                         (["--recovery-timeout", "-1"], "--recovery-timeout"),
                         (["--saturation-timeout", "nan"], "--saturation-timeout")):
        code, _, err = await run_cli("fly", *argv)
        assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, (argv, err)


async def test_a_vehicle_killed_in_flight_is_exit_4_within_a_second_of_the_recovery_timeout():
    """--recovery-timeout is a bound: the vehicle dies while tracking, the link never comes back, and the
    command ends with exit 4 once the timeout has passed from the loss (seen --stale-after later), not
    seconds after it."""
    timeout_s, stale_s = 3.0, 0.2
    cfg = MockConfig(url="udpin://127.0.0.1:0", model=VEHICLE, rate_hz=100.0, speed="realtime")
    mock = MockVehicle(cfg)
    await mock.__aenter__()
    pipe = asyncio.subprocess.PIPE
    loop = asyncio.get_running_loop()
    try:
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "offboard", "fly", "--url", f"udpout://127.0.0.1:{mock.address[1]}",
            "--quiet", "--trajectory", "hover", "--period", "30", "--recovery-timeout", str(timeout_s),
            "--stale-after", str(stale_s), stdout=pipe, stderr=pipe)
        async with asyncio.timeout(60):
            while mock.truth().mode != "OFFBOARD":
                await asyncio.sleep(0.02)
        await asyncio.sleep(0.5)
    finally:
        await mock.close()  # the vehicle dies
    killed = loop.time()
    _, err = await asyncio.wait_for(proc.communicate(), 60)
    took_s = loop.time() - killed
    print(f"\nkilled in flight, --recovery-timeout {timeout_s:g} s: exit {proc.returncode} after "
          f"{took_s:.2f} s")
    assert proc.returncode == 4, err
    lines = err.decode().strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("offboard: no link: telemetry lost"), lines
    assert "never came back" in lines[0], lines
    assert timeout_s <= took_s <= timeout_s + stale_s + 1.0, took_s


async def test_mavsdk_is_refused_before_arming_by_an_external_lockstep_mock_in_one_line():
    """sitl-mock --speed fast at --url with --transport mavsdk (MAVSDK's own re-send would step it): refused
    when the link opens, exit 2, one line on stderr (MAVSDK's own lines go to logging, not to stderr) and no
    flight summary; the vehicle never armed and got no setpoint."""
    cfg = MockConfig(url="tcpin://127.0.0.1:0", model=VEHICLE, rate_hz=100.0, speed="fast")
    async with MockVehicle(cfg) as mock:
        url = f"tcpout://127.0.0.1:{mock.address[1]}"
        code, out, err = await run_cli("fly", "--url", url, "--transport", "mavsdk", "--quiet")
        truth, counters = mock.truth(), mock.counters
    assert code == 2, err
    assert err.splitlines() == [err.strip()] and err.startswith(
        "offboard: error: the mavsdk transport cannot fly a lockstep vehicle (the vehicle says so in its "
        "AUTOPILOT_VERSION"), err
    assert out.startswith("pre-flight summary (nothing sent yet):") and "\nflight " not in out
    assert not truth.armed and truth.mode != "OFFBOARD" and counters["setpoints"] == 0


async def test_fast_with_a_url_says_the_vehicle_there_steps_in_lockstep():
    """--fast is no longer refused with --url: pymavlink flies an external lockstep mock, and says so."""
    cfg = MockConfig(url="udpin://127.0.0.1:0", model=VEHICLE, rate_hz=100.0, speed="fast", fast_idle_s=0.002)
    async with MockVehicle(cfg) as mock:  # fast_idle_s: after the setpoints stop, a short landing
        code, out, err = await run_cli("fly", "--url", f"udpout://127.0.0.1:{mock.address[1]}", "--fast",
                                       "--quiet", "--json", "--trajectory", "hover", "--period", "1",
                                       "--altitude", "1")
        truth = mock.truth()
    assert code == 0, err
    s = json.loads(out)
    assert s["completed"] and s["vehicle"].endswith("in lockstep as --fast says") and "warning" not in s
    assert truth.landed_state == "ON_GROUND" and not truth.armed


def test_setpoints_well_above_the_telemetry_rate_are_warned():
    """One setpoint goes out per sample: more per second of the vehicle's clock than the rate asked means the
    clocks disagree (the issue's 486 Hz against 100 Hz); up to SETPOINT_RATE_LIMIT times the rate, nothing."""
    from offboard import FlightSummary
    from offboard._cli_common import SETPOINT_RATE_LIMIT, setpoint_rate_warning

    rate = 100.0
    text = setpoint_rate_warning(FlightSummary(tracking_s=20.9, setpoint_rate_hz=486.3), rate)
    assert text is not None and text.startswith("setpoints went out at 486.3 Hz, well above the 100 Hz ")
    assert setpoint_rate_warning(FlightSummary(tracking_s=20.9, setpoint_rate_hz=SETPOINT_RATE_LIMIT * rate),
                                 rate) is None
    assert setpoint_rate_warning(FlightSummary(tracking_s=20.9, setpoint_rate_hz=100.2), rate) is None
    assert setpoint_rate_warning(FlightSummary(tracking_s=0.0, setpoint_rate_hz=0.0), rate) is None



# --- the geofence before arming, and the divergence switch -------------------------------------------------
class Listener:
    """A UDP socket on 127.0.0.1 (free port) standing for a vehicle: what, if anything, was sent to it."""

    def __enter__(self):
        import socket

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.url = f"udpout://127.0.0.1:{self.sock.getsockname()[1]}"
        return self

    def received(self):
        n = 0
        while True:
            try:
                self.sock.recv(65536)
            except BlockingIOError:
                return n
            n += 1

    def __exit__(self, *exc):
        self.sock.close()


def test_plans_outside_the_geofence_are_refused_before_anything_is_sent(capsys):
    from offboard.cli import main

    box = "the excitation (--box 1000 m around the hover point at --altitude 2 m)"
    cases = [
        (["excite", "--box", "1000"],
         f"{box} reaches 1000 m from the take-off point, beyond the 20 m radius of the geofence (--geofence "
         "20,10): refused before arming"),
        (["excite", "--altitude", "5000"], "reaches 5002 m above the take-off point, above the 10 m height"),
        (["excite", "--box", "4", "--geofence", "3,10"], "reaches 4 m from the take-off point, beyond the 3"),
        (["fly", "--size-x", "30"], "the figure8 trajectory (--size-x 30, --size-y 1, --altitude 2) reaches "
         "30 m from the take-off point, beyond the 20 m radius"),
        (["fly", "--trajectory", "hover", "--altitude", "12"], "reaches 12 m above the take-off point"),
        (["fly", "--geofence", "1.5,10"], "reaches 2 m from the take-off point, beyond the 1.5 m radius"),
        (["fly", "--geofence", "0,10"], "--geofence must be RADIUS,HEIGHT"),
        (["fly", "--divergence", "0.4"], "--divergence must be off or WINDOW_S,GROWTH"),
    ]
    for argv, needle in cases:
        with Listener() as vehicle:
            code = main([*argv, "--url", vehicle.url, "--quiet"])
            sent = vehicle.received()
        out, err = capsys.readouterr()
        assert code == 2 and sent == 0 and out == "", (argv, code, sent, out)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("offboard: error: "), (argv, err)
        assert needle in lines[0], (argv, err)
        assert ("reaches" in needle) == lines[0].endswith(": refused before arming"), err
    # the same listener hears a command that is not refused (its heartbeat, before the wait for the vehicle)
    with Listener() as vehicle:
        code = main(["fly", "--url", vehicle.url, "--quiet", "--connect-timeout", "0.3"])
        sent = vehicle.received()
    assert code == 4 and sent > 0, (code, sent)


def test_with_the_divergence_test_off_an_unstable_gain_is_caught_by_the_error_bound(tmp_path, capsys):
    """Fault test: -K flown with --divergence off; the error bound (--abort-error) ends the flight."""
    from offboard.cli import main

    gain = tmp_path / "minus_k.json"
    gain.write_text(json.dumps({"K": (-K).tolist(), "dt": VEHICLE.dt, "model": "px4",
                                "model_sha256": model_digest(VEHICLE.model)}))
    code = main(["fly", "--fast", "--quiet", "--json", "--gain", str(gain), "--allow-unsafe-gain",
                 "--divergence", "off", "--log", str(tmp_path / "f.csv")])
    out, err = capsys.readouterr()
    assert code == 1, err
    cause = err.strip().splitlines()[-1]
    assert cause.startswith("offboard: flight aborted: position error ") and "beyond the bound 1 m" in cause
    assert "diverging" not in cause and cause.endswith("vehicle confirmed landed and disarmed")
    summary = json.loads(out)
    assert summary["landed_confirmed"] and summary["max_position_error_m"] > 1.0
