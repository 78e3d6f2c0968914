"""A vehicle that changes in flight: the fixed robust gain, the fixed nominal LQR, the PX4-style position
loop and the online regulator on the same change.

Run by hand: ``python benchmarks/online_change.py [--change 18:mass_scale=0.7] [--laps 2] [--autopilot px4]``.

Each controller flies the figure-8 (``--laps`` laps of 12 s) in lockstep against the embedded mock's
multirotor plant, which changes as ``--change`` says (seconds after arming; keys in
:mod:`sitl_mock._changes`). Printed per controller: the RMS position error before and after the change, the
largest error after it and the time from the change until the error stays within 5 cm
(:func:`offboard.flight.change_response`), and whether the flight completed. The gains are the built-in
``px4`` model's (its tuned knobs): the robust closed form, and the LQR on its nominal with the same weights;
the online regulator starts from the robust gain.
"""

import argparse
import asyncio
import contextlib

from offboard import Flight, FlightConfig, TrackingController
from offboard._cli_common import change_extra
from offboard.flight import FlightAborted, PositionTrackingController
from offboard.flight._online import OnlineTrackingController
from offboard.transports import open_transport
from rrlqr import design, nominal_lqr
from rrlqr.online import OnlineDesigner
from rrlqr.vehicles import px4
from sitl_mock import MockConfig, MockVehicle, PlantOptions
from trajectories import Figure8

CONTROLLERS = ("robust", "lqr", "px4", "online")


async def fly(name: str, change: str, laps: int, autopilot: str) -> dict:
    """One flight of controller ``name``: the change response and the outcome."""
    vehicle = px4()
    traj = Figure8(period_s=12.0, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0, laps=laps)
    K = design(vehicle.model, vehicle.weights, form=vehicle.form, mu=vehicle.mu, method="doubling").K
    if name == "robust":
        ctl = TrackingController(vehicle, K, traj)
    elif name == "lqr":
        ctl = TrackingController(vehicle, nominal_lqr(vehicle.model, vehicle.weights), traj)
    elif name == "px4":
        ctl = PositionTrackingController(vehicle, traj)
    else:
        ctl = OnlineTrackingController(vehicle, K, traj, designer=OnlineDesigner(vehicle), executor="inline")
    plant = PlantOptions(kind="multirotor", autopilot=autopilot, changes=(change,))
    cfg = MockConfig(url="udpin://127.0.0.1:0", model=vehicle, rate_hz=100.0, speed="fast", seed=0,
                     plant=plant)
    async with MockVehicle(cfg) as mock:
        flight = Flight(open_transport("pymavlink", f"udpout://127.0.0.1:{mock.address[1]}"), ctl,
                        FlightConfig(rate_hz=100.0, stale_after_s=1.0, lockstep=True))
        with contextlib.suppress(FlightAborted):  # an aborted flight is a result: its summary says why
            await flight.run()
        s = flight.summary
    r = change_extra(flight, text=False) or {}
    return {"completed": s.completed, "reason": s.reason, "rms_m": s.rms_position_error_m, **r}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--change", default="18:mass_scale=0.7", help="T:KEY=VALUE, as sitl-mock --change")
    ap.add_argument("--laps", type=int, default=2)
    ap.add_argument("--autopilot", choices=("px4", "pid"), default="px4")
    args = ap.parse_args()
    print(f"multirotor ({args.autopilot} autopilot), change {args.change}, {args.laps} lap(s) of the 12 s 8")
    for name in CONTROLLERS:
        r = asyncio.run(fly(name, args.change, args.laps, args.autopilot))
        if "rms_after_m" not in r:
            print(f"  {name:7s}: no change seen while tracking ({r['reason'] or 'completed'})")
            continue
        rec = r["recovery_s"]
        print(f"  {name:7s}: RMS before {r['rms_before_m']:.4f} m, after {r['rms_after_m']:.4f} m, max after "
              f"{r['max_after_m']:.4f} m, back within 5 cm {'never left' if rec == 0 else f'{rec:.2f} s'}; "
              f"{'completed' if r['completed'] else 'NOT completed: ' + r['reason']}")


if __name__ == "__main__":
    main()
