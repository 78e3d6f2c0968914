"""Campaign throughput: flights per minute on both plants, and the speed-up from 1 to 2 local workers.

Each flight is the default figure-8 (12 s period, 2 m x 1 m, 2 m up: about 30 s of vehicle time with take-off
and landing) through the whole Flight code on the simulated link. Run by hand (not a test):

    python benchmarks/campaign_throughput.py [--flights 8] [--plants linear,multirotor]

The figures depend on what else the machine runs: the load average is printed beside them.
"""

from __future__ import annotations

import argparse
import os
import time

from offboard.campaign import (
    Family,
    FlightSpec,
    design_gains,
    family_vehicle,
    run_local,
    vehicle_seed,
)

CONTROLLER = "rrlqr-closed"


def specs_for(plant: str, n: int, family: Family, K: tuple) -> list[FlightSpec]:
    """``n`` flights of the robust regulator on vehicles ``0 .. n - 1`` of the plant's family."""
    return [FlightSpec(i, CONTROLLER, family_vehicle(family, plant, 0, i), vehicle_seed(0, i), family, K)
            for i in range(n)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flights", type=int, default=8, help="flights per measurement (default 8)")
    parser.add_argument("--plants", default="linear,multirotor")
    args = parser.parse_args()
    family = Family()
    K = design_gains(family, [CONTROLLER]).K[CONTROLLER]
    print(f"{args.flights} flights of {CONTROLLER} per measurement; {os.cpu_count()} cores")
    for plant in args.plants.split(","):
        specs = specs_for(plant, args.flights, family, K)
        rates = {}
        for workers in (1, 2):
            t0 = time.perf_counter()
            records = run_local(specs, workers=workers)
            wall = time.perf_counter() - t0
            rates[workers] = len(records) / wall * 60.0
            per = sum(r.wall_s for r in records) / len(records)
            label = f"{workers} worker{'s' if workers > 1 else ' '}"
            print(f"{plant:<10} {label}: {rates[workers]:6.1f} flights/min ({wall:6.1f} s wall, {per:5.2f} s "
                  f"per flight inside a worker, load average {os.getloadavg()[0]:.1f})")
        print(f"{plant:<10} speed-up 1 -> 2 workers: {rates[2] / rates[1]:.2f}x")


if __name__ == "__main__":
    main()
