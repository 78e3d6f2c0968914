"""The flight log: every phase has rows, every column has its unit, the file is whole on every exit path."""

import asyncio
import csv
import itertools
import math

import pytest

from offboard import (
    LOG_COLUMNS,
    LOG_TEXT_COLUMNS,
    Flight,
    FlightConfig,
    PymavlinkTransport,
    TrackingController,
)
from offboard.flight._report import read_log
from rrlqr import design
from rrlqr.vehicles import px4
from sitl_mock import MockConfig, MockVehicle
from trajectories import Figure8

VEHICLE = px4()
K = design(VEHICLE.model, VEHICLE.weights, form="closed", mu=VEHICLE.mu, method="doubling").K
SHORT = Figure8(period_s=4.0, amplitude_x_m=0.5, amplitude_y_m=0.25, altitude_m=2.0, laps=1)
UNITS = ("_s", "_m", "_m_s", "_rad", "_rad_s", "_ms")


def test_every_numeric_column_names_its_unit():
    flags = {"armed", "saturated"}  # 0 or 1
    for name in LOG_COLUMNS:
        if name in LOG_TEXT_COLUMNS or name in flags:
            continue
        assert name.endswith(UNITS), name
    assert len(set(LOG_COLUMNS)) == len(LOG_COLUMNS)


async def test_a_completed_flight_logs_every_phase_in_order(tmp_path):
    path = tmp_path / "f.csv"
    cfg = MockConfig(url="udpin://127.0.0.1:0", model=VEHICLE, rate_hz=100.0, seed=3, speed="fast")
    async with MockVehicle(cfg) as mock:
        flight = Flight(PymavlinkTransport(f"udpout://127.0.0.1:{mock.address[1]}"),
                        TrackingController(VEHICLE, K, SHORT), FlightConfig(), log_path=path)
        summary = await asyncio.wait_for(flight.run(), 60)
    assert summary.completed, summary.reason
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0].keys()) == LOG_COLUMNS
    phases = [r["phase"] for r in rows]
    order = ["connect", "arm", "takeoff", "offboard", "track", "hold", "land", "disarm"]
    firsts = [phases.index(p) for p in order]
    assert firsts == sorted(firsts)  # every phase is there, in the order they are flown
    t = [float(r["time_s"]) for r in rows]
    assert all(b >= a for a, b in itertools.pairwise(t)) and t[0] >= 0
    utc = [float(r["utc_time_s"]) for r in rows]
    assert utc[-1] - utc[0] == pytest.approx(t[-1] - t[0], abs=0.5)
    assert rows[-1]["armed"] == "0" and rows[-1]["landed_state"] == "ON_GROUND"
    d = read_log(path)
    periods = (d["phase"] == "track") & (d["event"] == "")  # one row per control period
    assert periods.sum() >= 0.95 * 100 * SHORT.duration_s
    assert all(math.isfinite(v) for v in d["position_error_m"][periods])
