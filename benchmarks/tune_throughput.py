"""Candidates per second of the tuner (``rrlqr tune``) on the built-in ``px4`` model, and one design's time.

Run by hand: ``python benchmarks/tune_throughput.py [--repeat N]``. Pins BLAS to one thread (one core).
A candidate is one choice of knobs: its batched design, its batched margin screen and its flights on the
vertices (plus the other polytope points for the candidates that could still win); the full margin check
of the finalists is timed apart. Goal (issue 16): at least 1000 candidates per second for px4.
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from rrlqr import design, nominal_lqr, stability_margins, vehicles  # noqa: E402
from rrlqr.tuning import TuneGrid, default_trajectory, tracking_criterion, tune  # noqa: E402


def main() -> None:
    """Print the throughput per design and the time of one design, one flight set and one full check."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="tuning runs per design (median printed)")
    args = ap.parse_args()
    v = vehicles.px4()
    tune(v, grid=TuneGrid(refine=0))  # warm up
    steps = round(default_trajectory().duration_s / v.dt) + 1
    print(f"px4: n = {v.model.n}, m = {v.model.m}, V = {v.model.V}; 24 polytope points, 12 s figure-8 "
          f"({steps} control steps)")
    big = TuneGrid(mu_relative=tuple(np.geomspace(1e-3, 1e2, 11)),
                   q_position_scale=tuple(np.geomspace(0.3, 300, 13)),
                   q_velocity_scale=tuple(np.geomspace(0.1, 10, 7)), refine=0)
    for label, d, grid in (("closed", "closed", None), ("closed, 1001-point grid", "closed", big),
                           ("lqr", "lqr", None), ("block", "block", None)):
        rates, totals, counts = [], [], []
        for _ in range(args.repeat):
            r = tune(v, design=d, grid=grid)
            rates.append(r.rate_per_s)
            totals.append(r.elapsed_s)
            counts.append(r.evaluated)
        print(f"{label:>24}: {statistics.median(counts):5.0f} candidates, {statistics.median(rates):6.0f} "
              f"per second (batched stages); whole tuning {statistics.median(totals):5.2f} s")
    for name, fn in (("one design (rrlqr.design, doubling)",
                      lambda: design(v.model, v.weights, form="closed", mu=v.mu, method="doubling")),
                     ("one nominal LQR", lambda: nominal_lqr(v.model, v.weights))):
        t = []
        for _ in range(20):
            t0 = time.perf_counter()
            fn()
            t.append(time.perf_counter() - t0)
        print(f"{name:>36}: {1e3 * statistics.median(t):.2f} ms")
    K = design(v.model, v.weights, form="closed", mu=v.mu, method="doubling").K
    t0 = time.perf_counter()
    tracking_criterion(v, K)
    print(f"{'one gain flown on the 24 points':>36}: {1e3 * (time.perf_counter() - t0):.0f} ms (unbatched)")
    t0 = time.perf_counter()
    stability_margins(v.model, K)
    print(f"{'one full margin check':>36}: {1e3 * (time.perf_counter() - t0):.0f} ms")


if __name__ == "__main__":
    main()
