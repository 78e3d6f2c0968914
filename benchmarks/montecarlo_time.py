"""Wall time of the Monte Carlo tracking study: 1000 flights x 3000 steps, one gain, one core.

Prints the median of a few repetitions (target: at most 3 s). Run from the repository root:
``python benchmarks/montecarlo_time.py [--runs 1000] [--steps 3000] [--repeat 5]``.
"""

from __future__ import annotations

import os

# One core: fix the BLAS/OpenMP thread pools before numpy is imported.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

from rrlqr import examples  # noqa: E402
from rrlqr.montecarlo import monte_carlo  # noqa: E402


def main() -> None:
    """Time :func:`rrlqr.montecarlo.monte_carlo` with the paper's K_ref[26] and print the median."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=1000)
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    ex = examples.quadrotor()
    gains = {"[26, Theorem 3]": examples.K_REF26_QUADROTOR}
    times = []
    for rep in range(args.repeat):
        t0 = time.perf_counter()
        monte_carlo(ex.model, gains, runs=args.runs, steps=args.steps, seed=rep)
        times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    print(f"monte_carlo {args.runs} x {args.steps}, 1 gain, 1 core: median {med:.3f} s "
          f"(min {min(times):.3f} s, max {max(times):.3f} s, {args.repeat} repeats; target <= 3 s)")


if __name__ == "__main__":
    main()
