"""The geofence in flight, and staleness on the vehicle's clock in lockstep.

* A vehicle that leaves the geofence while tracking ends the flight: hold, then land, a geofence abort.
* A lockstep vehicle whose process stalls (its simulated clock pauses) is not stale: the flight completes;
  the same stall on a real-time vehicle's terms is stale; a lockstep vehicle silent longer than the dead-link
  bound is still caught, and brought down once it answers again.

The stalled vehicle runs in a thread of its own (its own event loop): a blocking sleep in that loop is the
vehicle's process descheduled on a loaded machine, while the flight's loop runs on.
"""

import asyncio
import contextlib
import csv
import itertools
import math
import threading
import time

import numpy as np
import pytest

from offboard import Flight, FlightAborted, FlightConfig, Geofence, PymavlinkTransport, TrackingController
from rrlqr import design
from rrlqr.vehicles import px4
from sitl_mock import MockConfig, MockVehicle
from trajectories import Figure8, Hover

VEHICLE = px4()
K = design(VEHICLE.model, VEHICLE.weights, form="closed", mu=VEHICLE.mu, method="doubling").K
F8 = Figure8(period_s=12.0, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0, laps=1)


def mock_config(**kw):
    # the lockstep vehicle steps on its own after one period without a setpoint (its default): on a loaded
    # machine a shorter idle time lets it run ahead of the loop, which then answers several steps late
    base = dict(url="udpin://127.0.0.1:0", model=VEHICLE, rate_hz=100.0, alpha="random", seed=3, speed="fast")
    base.update(kw)
    return MockConfig(**base)


def rows_of(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


async def test_leaving_the_geofence_is_a_geofence_abort_then_hold_and_land(tmp_path):
    # the 8 reaches 2 m north of the take-off point; a fence of 1.5 m radius is left on the way
    fence = Geofence(radius_m=1.5, height_m=10.0)
    async with MockVehicle(mock_config()) as mock:
        flight = Flight(PymavlinkTransport(f"udpout://127.0.0.1:{mock.address[1]}"),
                        TrackingController(VEHICLE, K, F8), FlightConfig(geofence=fence, lockstep=True),
                        log_path=tmp_path / "f.csv")
        with pytest.raises(FlightAborted, match=r"^left the geofence: .* beyond its radius 1.5 m") as info:
            await asyncio.wait_for(flight.run(), 90)
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(20):
                while mock.truth().armed:
                    await asyncio.sleep(0.05)
        truth = mock.truth()
    assert str(info.value).endswith("vehicle confirmed landed and disarmed")
    assert flight.summary.landed_confirmed and not flight.summary.completed
    assert not truth.armed and truth.landed_state.value == "ON_GROUND"
    rows = rows_of(tmp_path / "f.csv")
    start = next(r for r in rows if r["event"] == "arming")
    north0, east0 = float(start["meas_north_m"]), float(start["meas_east_m"])

    def distance(r):
        return math.hypot(float(r["meas_north_m"]) - north0, float(r["meas_east_m"]) - east0)

    track = [r for r in rows if r["phase"] == "track" and not r["event"]]
    inside = [distance(r) for r in track]
    # every sample flown on was inside; the one that ended the flight (its event row) was outside
    assert max(inside) <= fence.radius_m
    cause = next(r for r in rows if r["event"].startswith("left the geofence"))
    assert distance(cause) > fence.radius_m and cause["phase"] == "hold"
    events = [r["event"] for r in rows if r["event"]]
    assert "hold confirmed by the vehicle" in events and "land confirmed by the vehicle" in events
    print(f"\ngeofence {fence.radius_m:g} m: abort at {distance(cause):.3f} m, last tracked sample at "
          f"{max(inside):.3f} m; {info.value}")


class ThreadedMock:
    """A mock vehicle in a thread with its own event loop; :meth:`stall` blocks that loop (the vehicle's
    process descheduled: in lockstep its simulated clock pauses)."""

    def __init__(self, config):
        self.config = config
        self.ready = threading.Event()
        self.thread = threading.Thread(target=asyncio.run, args=(self._serve(),), daemon=True)
        self.port = None
        self.truth = None
        self.stalls = 0
        self.wait_landed = False

    async def _serve(self):
        self.loop = asyncio.get_running_loop()
        self.stop = asyncio.Event()
        async with MockVehicle(self.config) as mock:
            self.port = mock.address[1]
            self.ready.set()
            await self.stop.wait()
            while mock.truth().armed and self.wait_landed:  # bounded by the caller's join
                await asyncio.sleep(0.02)
            self.truth = mock.truth()

    def __enter__(self):
        self.thread.start()
        assert self.ready.wait(30), "the mock vehicle did not start"
        return self

    def stall(self, seconds):
        """Block the vehicle's loop for ``seconds`` of wall time, once it runs the request."""
        self.stalls += 1
        self.loop.call_soon_threadsafe(time.sleep, seconds)

    def close(self, *, wait_landed=False):
        self.wait_landed = wait_landed
        self.loop.call_soon_threadsafe(self.stop.set)
        self.thread.join(60)
        assert not self.thread.is_alive()

    def __exit__(self, *exc):
        if self.thread.is_alive():
            self.close()


async def fly_with_stall(tmp_path, *, stall_s, lockstep, trajectory=None, **config):
    """A hover flown against a threaded lockstep mock, the vehicle stalled once ``stall_s`` at 1 s of
    tracking; returns (flight, exception or None, the mock's final truth)."""
    traj = trajectory or Hover(position_m=(0.0, 0.0, -2.0), duration_s=3.0)
    with ThreadedMock(mock_config()) as mock:
        def progress(t, duration, err):
            if t >= 1.0 and not mock.stalls:
                mock.stall(stall_s)

        flight = Flight(PymavlinkTransport(f"udpout://127.0.0.1:{mock.port}"),
                        TrackingController(VEHICLE, K, traj), FlightConfig(lockstep=lockstep, **config),
                        log_path=tmp_path / "f.csv", progress=progress)
        error = None
        try:
            await asyncio.wait_for(flight.run(), 90)
        except FlightAborted as exc:
            error = exc
        await asyncio.to_thread(mock.close, wait_landed=True)
    assert mock.stalls == 1  # the stall was planted
    return flight, error, mock.truth


def largest_silence_s(path):
    """The longest local time between two fresh samples answered (rows with a latency) while tracking, s."""
    t = np.array([float(r["time_s"]) for r in rows_of(path)
                  if r["phase"] == "track" and not r["event"] and r["latency_ms"] != "nan"])
    return float(np.diff(t).max())


async def test_a_stalled_lockstep_vehicle_is_not_stale_and_the_flight_completes(tmp_path):
    flight, error, truth = await fly_with_stall(tmp_path, stall_s=0.3, lockstep=True)
    silence = largest_silence_s(tmp_path / "f.csv")
    print(f"\nlockstep vehicle stalled 0.3 s: no sample for {silence:.3f} s of wall time; "
          f"{flight.summary.reason}; {flight.summary.missed_periods} missed periods")
    assert error is None, error
    assert silence > FlightConfig().stale_after_s  # the stall outlasted the wall-clock bound
    assert flight.summary.completed and flight.summary.landed_confirmed
    assert not truth.armed and truth.landed_state.value == "ON_GROUND"
    # a paused clock is not extrapolated: the setpoints re-sent while the vehicle was silent stay at the time
    # of the last sample it sent (on a real-time vehicle they run on with the local clock)
    track = [r for r in rows_of(tmp_path / "f.csv") if r["phase"] == "track" and not r["event"]]
    # (a setpoint echo may show the vehicle's clock one sample ahead of its last position: the reference may
    # follow it, but never the local clock through the 0.3 s stall)
    runs, run = [], None
    for prev, r in itertools.pairwise(track):
        if r["latency_ms"] == "nan":
            run = (run or 0.0) + float(r["t_ref_s"]) - float(prev["t_ref_s"])
        elif run is not None:
            runs.append(run)
            run = None
    assert runs and max(runs) < 0.1, sorted(runs)[-3:]


async def test_the_same_stall_is_stale_on_a_real_time_vehicle(tmp_path):
    """Without ``lockstep`` the wall clock judges: the vehicle flew on meanwhile, as a real one would."""
    _, error, truth = await fly_with_stall(tmp_path, stall_s=0.3, lockstep=False)
    assert error is not None and str(error).startswith("telemetry lost: latest sample")
    assert "(--stale-after 0.2 s)" in str(error)
    assert str(error).endswith("vehicle confirmed landed and disarmed")
    assert not truth.armed


async def test_a_lockstep_vehicle_that_goes_silent_is_caught_then_brought_down(tmp_path):
    cfg = FlightConfig()
    silent_s = cfg.link_timeout_s + 1.5
    flight, error, truth = await fly_with_stall(tmp_path, stall_s=silent_s, lockstep=True)
    print(f"\nlockstep vehicle silent {silent_s:g} s: {error}")
    assert error is not None
    assert str(error).startswith("telemetry lost: no sample from the lockstep vehicle for ")
    assert f"(a dead link after {cfg.link_timeout_s:g} s)" in str(error)
    assert str(error).endswith("vehicle confirmed landed and disarmed")
    assert flight.summary.landed_confirmed and not truth.armed
