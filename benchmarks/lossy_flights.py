"""Flights through a lossy link: how many complete, and their RMS error (prints figures; run by hand).

    python benchmarks/lossy_flights.py [--loss 0.3] [--flights 10] [--transport pymavlink|mavsdk]

Each flight: the embedded-style mock (lockstep for pymavlink, real time for MAVSDK) behind the seeded lossy
UDP proxy of ``tests/offboard/lossy_proxy.py``, the same loss both ways, the 12 s figure-8 of the README.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests" / "offboard"))

from lossy_proxy import Impairment, LossyProxy

from offboard import CommandError, Flight, FlightAborted, FlightConfig, LinkError, TrackingController
from rrlqr import design
from rrlqr.vehicles import px4
from sitl_mock import MockConfig, MockVehicle
from trajectories import Figure8


async def one(seed: int, loss: float, kind: str) -> tuple[str, float, float, bool]:
    vehicle = px4()
    K = design(vehicle.model, vehicle.weights, form="closed", mu=vehicle.mu, method="doubling").K
    f8 = Figure8(period_s=12.0, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0, laps=1)
    cfg = MockConfig(url="udpin://127.0.0.1:0", model=vehicle, rate_hz=100.0, seed=seed,
                     speed="fast" if kind == "pymavlink" else "realtime", fast_idle_s=0.004)
    imp = Impairment(drop=loss)
    t0 = time.monotonic()
    async with MockVehicle(cfg) as mock, LossyProxy(("127.0.0.1", mock.address[1]), up=imp, down=imp,
                                                    seed=seed) as proxy:
        url = f"udpout://127.0.0.1:{proxy.port}"
        if kind == "mavsdk":
            from offboard.transports._mavsdk import MavsdkTransport

            tr = MavsdkTransport(url)
        else:
            from offboard import PymavlinkTransport

            tr = PymavlinkTransport(url)
        flight = Flight(tr, TrackingController(vehicle, K, f8), FlightConfig())
        try:
            await flight.run()
            outcome = "completed"
        except (FlightAborted, CommandError, LinkError) as exc:
            outcome = f"{type(exc).__name__}: {exc}"
        await asyncio.sleep(3.0)  # the mock disarms a moment after touching down
        truth = mock.truth()
    down = truth.landed_state.value == "ON_GROUND" and not truth.armed
    return outcome, flight.summary.rms_position_error_m, time.monotonic() - t0, down


async def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loss", type=float, default=0.3)
    ap.add_argument("--flights", type=int, default=10)
    ap.add_argument("--transport", choices=("pymavlink", "mavsdk"), default="pymavlink")
    args = ap.parse_args()
    done, rms = 0, []
    for seed in range(args.flights):
        outcome, e, wall, down = await one(seed, args.loss, args.transport)
        done += outcome == "completed"
        if outcome == "completed":
            rms.append(e)
        state = "on the ground, disarmed" if down else "NOT down"
        print(f"seed {seed}: {outcome}; RMS {e:.4f} m; vehicle {state}; {wall:.1f} s", flush=True)
    if rms:
        print(f"{done} of {args.flights} flights complete at {args.loss:.0%} loss both ways "
              f"({args.transport}); RMS {min(rms):.4f} to {max(rms):.4f} m")
    else:
        print(f"0 of {args.flights} flights complete")


if __name__ == "__main__":
    asyncio.run(main())
