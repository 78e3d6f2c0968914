"""The design share of a multirotor campaign alone: its excitation flights, their identification, and each
estimate's figures (gain and time constant with their standard deviations, the standard deviations of its
confidence box in the physical coordinates, what was held for want of resolution), without the scored
flights. Run by hand (not a test):

    python benchmarks/design_share.py --flights 200 --seed 11 [--tune] [--vertex-cap V]

``--flights`` and ``--seed`` are the campaign's (the design share is ``--design-fraction`` of the vehicles,
the same vehicles the campaign flies); ``--tune`` designs the gains on the polytope too, as the campaign
does before its flights.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from offboard.campaign import design_gains, run_local
from offboard.campaign._family import load_family
from offboard.campaign._flights import identify_family, run_excite
from offboard.campaign._specs import make_excite_specs
from rrlqr.identify import _polytope as polytope
from rrlqr.identify import static_gain, time_constant_s


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--flights", type=int, default=200)
    p.add_argument("--seed", type=int, default=11)
    p.add_argument("--design-fraction", type=float, default=0.1)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--tune", action="store_true")
    p.add_argument("--vertex-cap", type=int, default=None, help="the family's identify_max_vertices")
    args = p.parse_args()
    family = load_family(None)
    if args.vertex_cap is not None:
        family = dataclasses.replace(family, identify_max_vertices=args.vertex_cap)
    specs = make_excite_specs(family, flights=args.flights, design_fraction=args.design_fraction,
                              seed=args.seed, plant="multirotor")
    records = run_local(specs, workers=args.workers, task=run_excite)
    print(f"{len(records)} excitation flights, {sum(r.outcome == 'completed' for r in records)} completed")
    seen: dict = {}
    original = polytope.confidence_polytope

    def watched(E, C, orders, **kw):  # the estimates and covariances the polytope is built from
        seen.update(E=E, C=C, orders=orders, kw=kw)
        return original(E, C, orders, **kw)

    import rrlqr.identify as identify_module

    identify_module.confidence_polytope = watched
    try:
        vehicle, section = identify_family(records, family)
    finally:
        identify_module.confidence_polytope = original
    dt = seen["kw"]["dt"]
    for name, E, C, order, labels in zip(seen["kw"]["names"], seen["E"], seen["C"], seen["orders"],
                                         seen["kw"]["labels"], strict=True):
        a = section["axes"][name]
        print(f"{name}: order {order}, delay {a['delay_steps']} steps, gain {a['nominal']['gain']:.3f} "
              f"[{a['range']['gain'][0]:.3f}, {a['range']['gain'][1]:.3f}], time constant "
              f"{a['nominal']['time_constant_s']:.3f} s [{a['range']['time_constant_s'][0]:.3f}, "
              f"{a['range']['time_constant_s'][1]:.3f}]")
        k = 2 if order == 1 else 3
        for th, cov, label, est in zip(E, C, labels, a["estimates"], strict=True):
            phi = polytope.physical(th, order, dt)
            J = np.empty((len(th), len(th)))
            for i in range(len(th)):
                e = np.zeros(len(th))
                e[i] = 1e-7 * max(1.0, abs(th[i]))
                J[:, i] = (polytope.physical(th + e, order, dt)
                           - polytope.physical(th - e, order, dt)) / (2 * e[i])
            sd = np.sqrt(np.clip(np.linalg.eigvalsh((J @ cov @ J.T)[:k, :k]), 0, None))[::-1]
            corners, held = polytope._region_corners(th, cov, order, dt, seen["kw"].get("confidence", 0.95))
            g = [static_gain(c, order) for c in corners]
            t = [time_constant_s(c, order, dt) for c in corners]
            sg, st = (float("nan") if v is None else v
                      for v in (est["gain_sigma"], est["time_constant_sigma_s"]))
            print(f"  {label:<18} gain {est['gain']:.3f} +- {sg:.3f}, time constant "
                  f"{est['time_constant_s']:.3f} +- {st:.3f} s; region gain "
                  f"[{min(g):.3f}, {max(g):.3f}] time constant [{min(t):.3f}, {max(t):.3f}] s; box sd "
                  f"{np.round(sd, 3).tolist()} (phi {np.round(phi[:k], 3).tolist()})"
                  + (f"; {held}" if held else ""))
    poly = section["polytope"]
    print(f"polytope: {poly['kind']}, V = {poly['vertices']}, coverage {poly['coverage']}; {poly['covers']}")
    if args.tune:
        t0 = time.perf_counter()
        gains = design_gains(family, ["rrlqr-closed", "rrlqr-block", "lqr"], vehicle)
        for c, d in gains.detail.items():
            print(f"gain {c}: {d}")
        print(f"tuned in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
