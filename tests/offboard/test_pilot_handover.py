"""A pilot who takes the vehicle (a switch to POSCTL or ALTCTL, as from a transmitter) is handed it at once.

The switch is made through the mock's own state machine, as a stranger's mode change (see test_faults.py
for why not through a second client's command): setpoints stop, no command follows, and the flight ends
with :class:`offboard._flight.PilotHandover` (``offboard``: exit code 5) naming the vehicle's reported state.
``--recovery-timeout`` is set far beyond the test's own bound, so that a flight that waited instead of handing
over would fail the test rather than pass it.
"""

import asyncio
import contextlib
import csv
import json
import sys

import pytest

from offboard import Flight, FlightConfig, PymavlinkTransport, TrackingController
from offboard.flight import FlightAborted, PilotHandover
from rrlqr import design
from rrlqr.vehicles import px4
from sitl_mock import FlightMode, MockConfig, MockVehicle
from trajectories import Figure8

VEHICLE = px4()
K = design(VEHICLE.model, VEHICLE.weights, form="closed", mu=VEHICLE.mu, method="doubling").K
F8 = Figure8(period_s=12.0, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0, laps=1)
NEVER_S = 600.0  # the recovery timeout: far beyond every bound of these tests
#: Commands the bring-down would send (their log events); none may follow the handover decision.
COMMAND_EVENTS = ("hold", "land", "disarm", "requesting OFFBOARD")


def mock_config(**kw):
    base = dict(url="udpin://127.0.0.1:0", model=VEHICLE, rate_hz=100.0, alpha="random", seed=4, speed="fast",
                fast_idle_s=0.004)
    base.update(kw)
    return MockConfig(**base)


def event_rows(path):
    with open(path, newline="") as f:
        return [r for r in csv.DictReader(f) if r["event"]]


def events(path):
    return [r["event"] for r in event_rows(path)]


async def fly_until(mock, trigger, tmp_path):
    """Fly the 8 on ``mock``; ``trigger(flight)`` is polled every 10 ms and switches the mode once it says so.
    Returns (flight, exception, the mock's command and setpoint counts when the flight ended)."""
    flight = Flight(PymavlinkTransport(f"udpout://127.0.0.1:{mock.address[1]}"),
                    TrackingController(VEHICLE, K, F8), FlightConfig(recovery_timeout_s=NEVER_S),
                    log_path=tmp_path / "f.csv")

    async def pilot():
        while not trigger(flight):
            await asyncio.sleep(0.01)
        mock._sim.set_mode(FlightMode.POSCTL)

    switch = asyncio.ensure_future(pilot())
    exc = None
    try:
        await asyncio.wait_for(flight.run(), 90)
    except FlightAborted as e:
        exc = e
    finally:
        switch.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await switch
    counts = {k: mock.counters[k] for k in ("commands", "setpoints")}
    return flight, exc, counts


async def test_a_pilot_switching_to_posctl_while_tracking_is_handed_the_vehicle_at_once(tmp_path):
    async with MockVehicle(mock_config()) as mock:
        flight, exc, counts = await fly_until(
            mock, lambda f: f.phase.value == "track" and f.summary.setpoints_sent > 0
            and mock.truth().mode == FlightMode.OFFBOARD and f._t_ref(f._last_vehicle_s) >= 1.0, tmp_path)
        await asyncio.sleep(0.3)  # the mock idles on: nothing more may reach it
        after = {k: mock.counters[k] for k in ("commands", "setpoints")}
        truth = mock.truth()
    assert isinstance(exc, PilotHandover), exc
    text = str(exc)
    print(f"\npilot takeover while tracking: {text}")
    assert text.startswith("vehicle left OFFBOARD during tracking (now POSCTL, a pilot's mode); a pilot "
                           "holds the vehicle (it reports POSCTL, IN_AIR, armed, ")
    assert text.endswith(" m above the take-off point); setpoints stopped, no command sent")
    height = float(text.split("armed, ")[1].split(" m above the take-off point")[0])
    assert height == pytest.approx(-truth.state[6], abs=0.15)  # what the vehicle reported: its own height
    s = flight.summary
    assert s.handed_over and not s.completed and not s.landed_confirmed and s.reason == text
    assert (s.final_mode, s.final_landed_state, s.armed_at_end) == ("POSCTL", "IN_AIR", True)
    # the pilot was not fought: the vehicle is where the pilot has it, and we sent nothing after the decision
    assert truth.mode == FlightMode.POSCTL and truth.armed and truth.landed_state == "IN_AIR"
    assert after == counts
    ev = events(tmp_path / "f.csv")
    decision = next(i for i, e in enumerate(ev) if e.startswith("vehicle left OFFBOARD during tracking"))
    handover = next(i for i, e in enumerate(ev) if e.startswith("handed over to the pilot: "))
    # decided, setpoints stopped, handed over: no wait, no retry, no command between
    assert ev[decision + 1:handover] == ["setpoints stopped"], ev[decision:]
    rows = event_rows(tmp_path / "f.csv")
    print(f"decision to handover: {float(rows[handover]['time_s']) - float(rows[decision]['time_s']):.3f} s "
          "(local clock, from the log)")
    assert not any(e.startswith(COMMAND_EVENTS) for e in ev[decision:]), ev[decision:]


async def test_a_pilot_switching_to_altctl_during_the_take_off_is_handed_the_vehicle_too(tmp_path):
    """Before tracking: the take-off is not waited out (its own timeout is 30 s)."""
    async with MockVehicle(mock_config()) as mock:
        flight, exc, _ = await fly_until(
            mock, lambda f: mock.truth().mode == FlightMode.AUTO_TAKEOFF and -mock.truth().state[6] > 0.5,
            tmp_path)
    assert isinstance(exc, PilotHandover), exc
    assert str(exc).startswith("a pilot took the vehicle before tracking (it switched to POSCTL during "
                               "takeoff); a pilot holds the vehicle (it reports POSCTL, "), exc
    assert flight.summary.handed_over and flight.summary.armed_at_end
    ev = events(tmp_path / "f.csv")
    decision = next(i for i, e in enumerate(ev) if e.startswith("a pilot took the vehicle"))
    assert not any(e.startswith(COMMAND_EVENTS) for e in ev[decision:]), ev[decision:]
    assert "tracking" not in ev


async def test_offboard_fly_exits_5_with_one_line_saying_who_holds_the_vehicle(tmp_path):
    async with MockVehicle(mock_config()) as mock:
        async def pilot():
            while mock.truth().mode != FlightMode.OFFBOARD:
                await asyncio.sleep(0.01)
            start = mock.truth().time_s
            while mock.truth().time_s < start + 1.0:
                await asyncio.sleep(0.01)
            mock._sim.set_mode(FlightMode.ALTCTL)

        switch = asyncio.ensure_future(pilot())
        pipe = asyncio.subprocess.PIPE
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "offboard", "fly", "--url", f"udpout://127.0.0.1:{mock.address[1]}",
            "--quiet", "--json", "--recovery-timeout", str(NEVER_S), stdout=pipe, stderr=pipe)
        out, err = await asyncio.wait_for(proc.communicate(), 120)
        await switch
        truth = mock.truth()
    lines = err.decode().strip().splitlines()
    print(f"\noffboard fly, pilot takeover: exit {proc.returncode}: {lines[-1] if lines else ''}")
    assert proc.returncode == 5, err.decode()
    assert len(lines) == 1 and lines[0].startswith(
        "offboard: handed over to the pilot: vehicle left OFFBOARD during tracking (now ALTCTL, a pilot's "
        "mode); a pilot holds the vehicle (it reports ALTCTL, IN_AIR, armed, "), lines
    summary = json.loads(out)
    assert summary["handed_over"] and summary["final_mode"] == "ALTCTL" and summary["armed_at_end"]
    assert summary["reason"] == lines[0].removeprefix("offboard: handed over to the pilot: ")
    assert truth.mode == FlightMode.ALTCTL and truth.armed


def test_the_exit_code_is_in_the_help():
    from offboard.cli import build_parser

    for command in ("fly", "excite"):
        sub = build_parser()._subparsers._group_actions[0].choices[command]
        assert "5 handed over to a pilot" in " ".join(sub.format_help().split())
