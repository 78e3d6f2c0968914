"""What online regulation costs: the flight loop with and without ``--online``, and one online update.

Run by hand: ``python benchmarks/online_loop.py [--seconds 20] [--plant linear|multirotor]``.

Prints, for two real-time flights of the 8 against the embedded mock over loopback UDP (pymavlink, 100 Hz,
the built-in ``px4`` model and gain), the receive-to-send latency (median, p99, max) and the missed periods
of the fixed gain and of the online controller (its re-designs in a separate process); then the cost of the
pieces of an online update on this machine: the recursive least-squares step of one period (on the loop,
after the setpoint went out) and one proposal (polytope, design, margin checks of the gain and the blend:
in the design process).
"""

import argparse
import asyncio
import statistics
import time

import numpy as np

from offboard import Flight, FlightConfig, TrackingController
from offboard.flight._online import OnlineTrackingController
from offboard.transports import open_transport
from rrlqr import design
from rrlqr.online import OnlineDesigner
from rrlqr.vehicles import px4
from sitl_mock import MockConfig, MockVehicle
from trajectories import Figure8


async def fly(online: bool, seconds: float, plant: str) -> dict:
    """One real-time lap of the 8: the flight summary (and the online record)."""
    vehicle = px4()
    K = design(vehicle.model, vehicle.weights, form=vehicle.form, mu=vehicle.mu, method="doubling").K
    traj = Figure8(period_s=seconds, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0, laps=1)
    if online:
        ctl = OnlineTrackingController(vehicle, K, traj, designer=OnlineDesigner(vehicle), executor="process")
        ctl.start()
    else:
        ctl = TrackingController(vehicle, K, traj)
    cfg = MockConfig(url="udpin://127.0.0.1:0", model=vehicle, rate_hz=100.0, alpha="random",
                     speed="realtime", seed=0, plant=plant)
    try:
        async with MockVehicle(cfg) as mock:
            flight = Flight(open_transport("pymavlink", f"udpout://127.0.0.1:{mock.address[1]}"), ctl,
                            FlightConfig(rate_hz=100.0))
            s = (await flight.run()).as_dict()
    finally:
        if online:
            s["online"] = ctl.record()
            ctl.close()
    return s


def update_costs(repeats: int = 20) -> tuple[float, float]:
    """Median CPU-wall time of one estimator step (us) and of one proposal (ms) on the built-in model."""
    vehicle = px4()
    d = OnlineDesigner(vehicle)
    est = d.estimator()
    rng = np.random.default_rng(0)
    V, U = rng.normal(size=(5000, 4)), rng.normal(size=(5000, 4))
    t0 = time.perf_counter()
    for k in range(5000):
        est.update(V[k], U[k])
    step_us = (time.perf_counter() - t0) / 5000 * 1e6
    est = d.estimator()
    K = design(vehicle.model, vehicle.weights, form=vehicle.form, mu=vehicle.mu, method="doubling").K
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        p = d.propose(est.thetas, est.covariances, K)
        times.append(time.perf_counter() - t0)
        assert p.accepted, p.reason
    return step_us, 1e3 * statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=20.0, help="duration of the tracked 8 (one lap), s")
    ap.add_argument("--plant", choices=("linear", "multirotor"), default="linear")
    args = ap.parse_args()
    for online in (False, True):
        s = asyncio.run(fly(online, args.seconds, args.plant))
        lat = s["latency_ms"]
        name = "online" if online else "fixed "
        line = (f"{name}: latency median {lat['p50']:.3f} ms, p99 {lat['p99']:.3f} ms, max "
                f"{lat['max']:.3f} ms, missed periods {s['missed_periods']}, RMS "
                f"{s['rms_position_error_m']:.4f} m")
        if online:
            r = s["online"]
            median_ms = 1e3 * (r["proposal_time_s"]["median"] or float("nan"))
            line += (f"; {r['proposals']} proposals, {r['accepted']} accepted (refused: "
                     f"{r['refused'] or 'none'}), proposal time median {median_ms:.0f} ms")
        print(line)
    step_us, propose_ms = update_costs()
    print(f"one estimator step {step_us:.1f} us (on the loop, after the send); one proposal "
          f"{propose_ms:.0f} ms (in the design process)")


if __name__ == "__main__":
    main()
