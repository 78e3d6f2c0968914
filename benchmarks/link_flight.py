"""The 8 in lockstep over each kind of link: simulated seconds per wall second and the RMS error.

Run by hand: ``python benchmarks/link_flight.py [--seconds 12]``. Flies the same 8 (pymavlink transport,
mock vehicle in fast mode, 100 Hz) over an in-process link pair, loopback UDP, loopback TCP and a serial line
(two pseudo-terminals wired back to back), and prints, per link, the wall time, the simulated seconds per
wall second and the RMS position error. Measured on a loaded 2-core machine (load 9): 4.1 to 5.5 simulated s
per wall s for all four, RMS 0.011 to 0.012 m; the flight's own pacing (take-off, mode waits) and the load
dominate, not the link. The in-process pair needs no free port and no socket, which is what it is for.
"""

import argparse
import asyncio
import contextlib
import os
import time
import tty

from offboard import Flight, FlightConfig, PymavlinkTransport, TrackingController
from rrlqr import design
from rrlqr.vehicles import px4
from sitl_mock import MockConfig, MockVehicle, link_pair
from trajectories import Figure8


@contextlib.asynccontextmanager
async def null_modem():
    """Two pseudo-terminals whose master sides are copied into each other; yields the two device paths."""
    loop = asyncio.get_running_loop()
    (m1, s1), (m2, s2) = os.openpty(), os.openpty()
    for fd in (s1, s2):
        tty.setraw(fd)
    for fd in (m1, m2):
        os.set_blocking(fd, False)

    def copy(src: int, dst: int) -> None:
        with contextlib.suppress(OSError):
            os.write(dst, os.read(src, 65536))

    loop.add_reader(m1, copy, m1, m2)
    loop.add_reader(m2, copy, m2, m1)
    try:
        yield os.ttyname(s1), os.ttyname(s2)
    finally:
        loop.remove_reader(m1)
        loop.remove_reader(m2)
        for fd in (m1, s1, m2, s2):
            os.close(fd)


async def fly(kind: str, seconds: float) -> tuple[float, float, float]:
    vehicle = px4()
    K = design(vehicle.model, vehicle.weights, form=vehicle.form, mu=vehicle.mu, method="doubling").K
    traj = Figure8(period_s=seconds, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0, laps=1)
    async with contextlib.AsyncExitStack() as stack:
        if kind == "in-process":
            vehicle_end, pilot = link_pair()
            links: tuple = (vehicle_end,)
        elif kind == "serial":
            a, b = await stack.enter_async_context(null_modem())
            links, pilot = (f"serial://{a}:921600",), f"serial://{b}:921600"
        else:
            links = (f"{kind}in://127.0.0.1:0",)
        mock = await stack.enter_async_context(MockVehicle(MockConfig(
            links=links, model=vehicle, rate_hz=100.0, alpha="random", speed="fast")))
        if kind in ("udp", "tcp"):
            pilot = mock.client_url
        flight = Flight(PymavlinkTransport(pilot), TrackingController(vehicle, K, traj), FlightConfig())
        t0, sim0 = time.perf_counter(), mock.truth().time_s
        summary = await flight.run()
        wall = time.perf_counter() - t0
        sim = mock.truth().time_s - sim0
    if not summary.completed:
        raise SystemExit(f"{kind}: flight not completed: {summary.reason}")
    return wall, sim, summary.rms_position_error_m


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=12.0, help="period of the 8 (one lap), s")
    args = ap.parse_args()
    for kind in ("in-process", "udp", "tcp", "serial"):
        wall, sim, rms = asyncio.run(fly(kind, args.seconds))
        print(f"{kind:>10}: {sim:.1f} simulated s in {wall:.2f} wall s = {sim / wall:.1f} simulated s per "
              f"wall s, RMS error {rms:.4f} m")


if __name__ == "__main__":
    main()
