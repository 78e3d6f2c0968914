"""Flights through a lossy link (the seeded UDP proxy of ``lossy_proxy.py``, 127.0.0.1 only)."""

import asyncio
import csv
import itertools

import pytest
from lossy_proxy import Impairment, LossyProxy

from offboard import CommandError, Flight, FlightAborted, FlightConfig, PymavlinkTransport, TrackingController
from rrlqr import design
from rrlqr.vehicles import px4
from sitl_mock import MockConfig, MockVehicle
from trajectories import Figure8

VEHICLE = px4()
K = design(VEHICLE.model, VEHICLE.weights, form="closed", mu=VEHICLE.mu, method="doubling").K
SHORT = Figure8(period_s=6.0, amplitude_x_m=1.0, amplitude_y_m=0.5, altitude_m=2.0, laps=1)


def transport(kind, url):
    if kind == "mavsdk":
        from offboard.transports._mavsdk import MavsdkTransport

        return MavsdkTransport(url)
    return PymavlinkTransport(url)


async def lossy_flight(up, down, *, seed, speed="fast", trajectory=SHORT, log_path=None, kind="pymavlink"):
    """One flight through the proxy; returns (summary, exception or None, mock truth, proxy counts)."""
    cfg = MockConfig(url="udpin://127.0.0.1:0", model=VEHICLE, rate_hz=100.0, seed=seed, speed=speed,
                     fast_idle_s=0.004)
    async with MockVehicle(cfg) as mock, \
            LossyProxy(("127.0.0.1", mock.address[1]), up=up, down=down, seed=seed) as proxy:
        flight = Flight(transport(kind, f"udpout://127.0.0.1:{proxy.port}"),
                        TrackingController(VEHICLE, K, trajectory),
                        FlightConfig(lockstep=speed == "fast"),  # as offboard fly --fast: the vehicle's clock
                        log_path=log_path)
        exc = None
        try:
            await asyncio.wait_for(flight.run(), 120)
        except (FlightAborted, CommandError) as e:
            exc = e
        # the mock disarms by itself a moment after touching down
        async with asyncio.timeout(10):
            while mock.truth().armed and mock.truth().landed_state.value == "ON_GROUND":
                await asyncio.sleep(0.05)
        return flight.summary, exc, mock.truth(), proxy.counts


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
async def test_thirty_percent_loss_both_ways_completes(seed):
    loss = Impairment(drop=0.3)
    summary, exc, truth, counts = await lossy_flight(loss, loss, seed=seed)
    assert exc is None and summary.completed, summary.reason
    assert counts["up"]["dropped"] > 0.25 * counts["up"]["in"]  # the loss was real
    assert counts["down"]["dropped"] > 0.25 * counts["down"]["in"]
    # setpoints go out once per received sample (about 70 % of periods) or on a missed period
    assert summary.rms_position_error_m < 0.05
    assert truth.landed_state.value == "ON_GROUND" and not truth.armed
    # the loss never made the vehicle's echo of its setpoint look like someone else's
    assert summary.setpoint_echo.startswith("active: ") and ", 0 matched" in summary.setpoint_echo


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5, 6])
async def test_mavsdk_with_thirty_percent_loss_from_the_start_flies_or_ends_landed_with_the_cause(seed):
    """MAVSDK forgets the setpoint on every heartbeat that does not show OFFBOARD, so a start can be refused
    locally (NO_SETPOINT_SET) although setpoints stream: a refusal that passes, retried within the command
    budget, as PX4's TEMPORARILY_REJECTED is. Both transports then reach the same outcome on this link."""
    loss = Impairment(drop=0.3)
    summary, exc, truth, counts = await lossy_flight(loss, loss, seed=seed, speed="realtime", kind="mavsdk")
    assert counts["up"]["dropped"] > 0.25 * counts["up"]["in"]
    assert summary.completed or (exc is not None and summary.landed_confirmed and summary.reason), \
        summary.reason
    assert truth.landed_state.value == "ON_GROUND" and not truth.armed
    if summary.trajectory_flown:
        assert summary.setpoint_echo.startswith("active: ") and ", 0 matched" in summary.setpoint_echo


@pytest.mark.slow
async def test_fifty_percent_loss_completes_or_ends_landed():
    loss = Impairment(drop=0.5)
    summary, exc, truth, _ = await lossy_flight(loss, loss, seed=3)
    # an honest end either way: completed, or an error with the vehicle confirmed landed and disarmed
    assert summary.completed or (exc is not None and summary.landed_confirmed), summary.reason
    assert truth.landed_state.value == "ON_GROUND" and not truth.armed


async def test_reordered_and_duplicated_telemetry_never_runs_the_reference_clock_backwards(tmp_path):
    """Real time, 20 +- 15 ms of latency each way (datagrams 10 ms apart overtake each other) and 20 %
    duplicates from the vehicle."""
    up = Impairment(delay_s=0.02, jitter_s=0.015)
    down = Impairment(delay_s=0.02, jitter_s=0.015, duplicate=0.2)
    hover_8 = Figure8(period_s=4.0, amplitude_x_m=0.5, amplitude_y_m=0.25, altitude_m=2.0, laps=1)
    path = tmp_path / "f.csv"
    summary, exc, _, counts = await lossy_flight(up, down, seed=5, speed="realtime", trajectory=hover_8,
                                                     log_path=path)
    assert exc is None and summary.completed, summary.reason
    assert counts["down"]["duplicated"] > 0
    assert summary.telemetry_duplicates > 0 and summary.telemetry_reordered > 0
    assert summary.setpoint_echo.startswith("active: ") and ", 0 matched" in summary.setpoint_echo
    with path.open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["phase"] == "track" and not r["event"]]
    t_ref = [float(r["t_ref_s"]) for r in rows]
    vehicle = [float(r["vehicle_time_s"]) for r in rows]
    assert all(b >= a for a, b in itertools.pairwise(t_ref))
    assert all(b >= a for a, b in itertools.pairwise(vehicle))
    # duplicates are not taken as new samples: no more setpoints than control periods
    assert summary.setpoint_rate_hz < 102.0


class FirstCommandLost(PymavlinkTransport):
    """Drops the first transmission of every COMMAND_LONG (confirmation 0), as a lossy uplink might."""

    def _send(self, msg):
        if msg.get_type() == "COMMAND_LONG" and msg.confirmation == 0 and self.drop_first:
            return
        super()._send(msg)


@pytest.mark.parametrize("drop_first", [False, True])
async def test_a_refusal_says_how_many_sends_it_answered(drop_first):
    """A land on the ground is refused (DENIED, disarmed): the error says it answered the first send, or the
    repeat when the first was lost; a repeat's refusal may be the vehicle refusing what it already did."""
    cfg = MockConfig(url="udpin://127.0.0.1:0", model=VEHICLE, rate_hz=50.0, speed="fast")
    async with MockVehicle(cfg) as mock:
        tr = FirstCommandLost(f"udpout://127.0.0.1:{mock.address[1]}", command_timeout_s=1.5)
        tr.drop_first = drop_first
        await tr.open(timeout_s=10)
        try:
            with pytest.raises(CommandError) as info:
                await tr.land()
        finally:
            await tr.close()
    assert info.value.result == "DENIED" and info.value.sends == (2 if drop_first else 1)
