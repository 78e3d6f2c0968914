"""Offboard loop timing against the embedded mock vehicle over loopback UDP.

Run by hand: ``python benchmarks/offboard_loop.py [--transport pymavlink|mavsdk] [--seconds 30]``.
Prints, for a real-time flight, the achieved setpoint rate, the receive-to-send latency (median, p99) and the
missed control periods (targets: 100 Hz, p99 under 1 ms, none missed), and for a fast (lockstep) flight the
simulated seconds per wall second (target at least 20).
"""

import argparse
import asyncio
import time

from offboard import Flight, FlightConfig, TrackingController
from offboard.transports import open_transport
from rrlqr import design
from rrlqr.vehicles import px4
from sitl_mock import MockConfig, MockVehicle
from trajectories import Figure8


async def fly(speed: str, seconds: float, transport: str, *, plant=None,
              seed: int = 0) -> tuple[dict, float, float]:
    """One lap of the 8 (``seconds`` long) with the built-in px4 gains: summary, wall s, simulated s."""
    vehicle = px4()
    K = design(vehicle.model, vehicle.weights, form=vehicle.form, mu=vehicle.mu, method="doubling").K
    traj = Figure8(period_s=seconds, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0, laps=1)
    cfg = MockConfig(url="udpin://127.0.0.1:0", model=vehicle, rate_hz=100.0, alpha="random", speed=speed,
                     seed=seed, plant="linear" if plant is None else plant)
    async with MockVehicle(cfg) as mock:
        flight = Flight(open_transport(transport, f"udpout://127.0.0.1:{mock.address[1]}"),
                        TrackingController(vehicle, K, traj),
                        FlightConfig(rate_hz=100.0, lockstep=speed == "fast"))
        t0, sim0 = time.perf_counter(), mock.truth().time_s
        summary = await flight.run()
        wall = time.perf_counter() - t0
        sim = mock.truth().time_s - sim0
    return summary.as_dict(), wall, sim


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--transport", choices=("pymavlink", "mavsdk"), default="pymavlink")
    ap.add_argument("--seconds", type=float, default=30.0, help="duration of the tracked 8 (one lap)")
    args = ap.parse_args()
    s, wall, sim = asyncio.run(fly("realtime", args.seconds, args.transport))
    lat = s["latency_ms"]
    print(f"real time, {args.transport}: {s['tracking_s']:.1f} s tracked, "
          f"setpoint rate {s['setpoint_rate_hz']:.2f} Hz, "
          f"latency median {lat['p50']:.3f} ms, p99 {lat['p99']:.3f} ms, max {lat['max']:.3f} ms, "
          f"missed periods {s['missed_periods']}, RMS error {s['rms_position_error_m']:.4f} m")
    if args.transport == "mavsdk":
        print("fast (lockstep): not with MAVSDK, whose own 20 Hz setpoint re-send would step the "
              "lockstep vehicle")
        return
    s, wall, sim = asyncio.run(fly("fast", args.seconds, args.transport))
    print(f"fast (lockstep), {args.transport}: {sim:.1f} simulated s in {wall:.2f} wall s = {sim / wall:.1f} "
          f"simulated s per wall s, RMS error {s['rms_position_error_m']:.4f} m")


if __name__ == "__main__":
    main()
