"""How fast the setpoint echo check catches a stranger that sends setpoints with our MAVLink ids.

Real-time flights of the default figure-8 against the mock; 2 s into the trajectory a second client on another
UDP port starts streaming its own velocity setpoint with our system and component ids. Prints, per flight,
the time from its first setpoint to the abort, how far the vehicle got from the path, and the check's own
count. Run by hand (not a test):

    python benchmarks/spoofer_detection.py [--flights 4] [--transport pymavlink|mavsdk] [--rate 100]
        [--echo-rate 50]

``--echo-rate 10`` is PX4's default rate of POSITION_TARGET_LOCAL_NED on an onboard link (a vehicle that
refuses the flight's request for more). The figures depend on what else the machine runs.
"""

from __future__ import annotations

import argparse
import asyncio
import csv
import socket
import statistics
import tempfile
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from offboard import EchoCheck, Flight, FlightAborted, FlightConfig, PymavlinkTransport, TrackingController
from rrlqr import design
from rrlqr.vehicles import px4
from sitl_mock import MockConfig, MockVehicle
from trajectories import Figure8

VEHICLE = px4()
K = design(VEHICLE.model, VEHICLE.weights, form="closed", mu=VEHICLE.mu, method="doubling").K
F8 = Figure8(period_s=12.0, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0, laps=1)
IDS = {"pymavlink": (255, 190), "mavsdk": (245, 190)}  # the transports' own system and component ids


async def spoof(port: int, ids: tuple[int, int], rate_hz: float, started: list[float]) -> None:
    mav = mavlink2.MAVLink(None, srcSystem=ids[0], srcComponent=ids[1])
    loop = asyncio.get_running_loop()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        started.append(loop.time())
        while True:
            msg = mav.set_position_target_local_ned_encode(0, 1, 1, mavlink2.MAV_FRAME_LOCAL_NED, 0x05C7,
                                                           0, 0, 0, 0.6, -0.6, 0.1, 0, 0, 0, 0, 0)
            sock.sendto(msg.pack(mav), ("127.0.0.1", port))
            await asyncio.sleep(1.0 / rate_hz)


def farthest(flight: Flight, rows: list[dict[str, str]]) -> float:
    """Largest distance of the measured position from the 8, from tracking on, m."""
    ctl = flight.controller
    path = ctl.reference_state(ctl.start_time_s + np.linspace(0.0, ctl.trajectory.duration_s, 4001))[:, 4:7]
    worst = 0.0
    for r in rows:
        if r["phase"] != "track":
            continue
        p = np.array([float(r[f"meas_{a}_m"]) for a in ("north", "east", "down")])
        if np.all(np.isfinite(p)):
            worst = max(worst, float(np.linalg.norm(path - p, axis=1).min()))
    return worst


async def one(kind: str, rate_hz: float, echo_rate_hz: float, seed: int) -> tuple[float, float, str]:
    cfg = MockConfig(url="udpin://127.0.0.1:0", model=VEHICLE, rate_hz=100.0, alpha="random", seed=seed,
                     speed="realtime")
    log = Path(tempfile.mkdtemp()) / "f.csv"
    started: list[float] = []
    tasks: set[asyncio.Task[None]] = set()
    async with MockVehicle(cfg) as mock:
        url = f"udpout://127.0.0.1:{mock.address[1]}"
        if kind == "mavsdk":
            from offboard.transports._mavsdk import MavsdkTransport

            transport = MavsdkTransport(url)
        else:
            transport = PymavlinkTransport(url)

        def progress(t: float, duration: float, err: float) -> None:
            if t >= 2.0 and not tasks:
                tasks.add(asyncio.ensure_future(spoof(mock.address[1], IDS[kind], rate_hz, started)))

        flight = Flight(transport, TrackingController(VEHICLE, K, F8),
                        FlightConfig(echo=EchoCheck(rate_hz=echo_rate_hz)), log_path=log, progress=progress)
        try:
            await asyncio.wait_for(flight.run(), 120)
        except FlightAborted:
            pass
        finally:
            for t in tasks:
                t.cancel()
    with log.open(newline="") as f:
        rows = list(csv.DictReader(f))
    caught = next((float(r["time_s"]) for r in rows if r["event"].startswith("the vehicle follows")), None)
    latency = float("nan") if caught is None or not started else caught - (started[0] - flight._start_s)
    return latency, farthest(flight, rows), flight.summary.setpoint_echo


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flights", type=int, default=4)
    parser.add_argument("--transport", choices=("pymavlink", "mavsdk"), default="pymavlink")
    parser.add_argument("--rate", type=float, default=100.0, help="the stranger's setpoint rate, Hz")
    parser.add_argument("--echo-rate", type=float, default=50.0, help="POSITION_TARGET_LOCAL_NED rate, Hz")
    args = parser.parse_args()
    latencies = []
    for seed in range(args.flights):
        latency, off, echo = asyncio.run(one(args.transport, args.rate, args.echo_rate, seed))
        latencies.append(latency)
        print(f"flight {seed}: caught {latency:.3f} s after the stranger's first setpoint; "
              f"{off:.3f} m from the 8 at most; {echo}", flush=True)
    print(f"{args.transport}, stranger at {args.rate:g} Hz, echo at {args.echo_rate:g} Hz: median "
          f"{statistics.median(latencies):.3f} s, worst {max(latencies):.3f} s")


if __name__ == "__main__":
    main()
