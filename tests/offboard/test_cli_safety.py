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
