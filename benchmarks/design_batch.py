"""Gains per second of ``rrlqr.design_many`` against one-at-a-time ``rrlqr.design``, and one gain's time.

Run by hand: ``python benchmarks/design_batch.py [--sizes 1000 10000] [--repeat 5]``. Pins BLAS to one thread
(one core) and prints the load average, since the figures are wall times on whatever else the machine runs.

* The batch: a random stabilizable model with n = 8, m = 4, V = 4 (``gain_time.random_polytope``), one
  ``Weights`` and one ``mu`` per member (``mu`` log-uniform in [1e-2, 1e12], ``beta`` in [1.1, 4] for the
  block form), doubling. Printed: gains per second (best of ``--repeat``), the failed members, and the largest
  relative difference ``||K_batch - K_design||_F / ||K_design||_F`` over every member against
  ``design(..., method="doubling")`` called one member at a time (whose rate is printed too).
* One gain: the paper's Example 1 (n = 4, m = 1, V = 2, ``mu = 1.2e15``, ``beta = 1.2``) by doubling, both
  forms; the median over ``--number`` calls of each of ``--repeat`` runs, and the same design by SciPy's
  DARE (``method="dare"``) and ``scipy.linalg.solve_discrete_are`` alone on the same scaled data.

Targets (issue 20): at least 10,000 gains per second in the batch, each gain design()'s to 1e-10 relative;
Example 1 by doubling in at most 0.15 ms.
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import scipy.linalg as sla  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from gain_time import random_polytope  # noqa: E402

from rrlqr import Weights, design, design_many, examples  # noqa: E402
from rrlqr._riccati import _setup  # noqa: E402


def random_members(count: int, n: int = 8, m: int = 4, seed: int = 1):
    """``count`` Weights (random SPD Q and R, P0 = I) and log-uniform ``mu``, uniform ``beta``."""
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(count, n, n))
    Y = rng.normal(size=(count, m, m))
    Q = X @ np.swapaxes(X, 1, 2) + 0.1 * np.eye(n)
    R = Y @ np.swapaxes(Y, 1, 2) + 0.1 * np.eye(m)
    ws = [Weights(Q[i], R[i], np.eye(n)) for i in range(count)]
    return ws, 10.0 ** rng.uniform(-2.0, 12.0, count), rng.uniform(1.1, 4.0, count)


def batch_rows(sizes: list[int], repeat: int) -> None:
    model = random_polytope(4)
    print(f"design_many, n = {model.n}, m = {model.m}, V = {model.V}, doubling; own Weights, mu per member")
    print("gains per second: wall (best run) / CPU of this thread (best run); one-at-a-time: wall, one run")
    print(f"{'form':7s} {'B':>6s} {'batch_s':>8s} {'gains/s':>15s} {'failed':>7s} {'one-at-a-time/s':>16s} "
          f"{'max rel diff K':>15s}")
    for form in ("closed", "block"):
        for B in sizes:
            ws, mus, betas = random_members(B)
            design_many(model, ws[:8], mu=mus[:8], form=form, beta=betas[:8])  # warm up
            times, cpu = [], []
            for _ in range(repeat):
                t0, c0 = time.perf_counter(), time.thread_time()
                r = design_many(model, ws, mu=mus, form=form, beta=betas)
                times.append(time.perf_counter() - t0)
                cpu.append(time.thread_time() - c0)
            t0 = time.perf_counter()
            worst = 0.0
            for i in range(B):
                K = design(model, ws[i], form=form, mu=mus[i], beta=betas[i], method="doubling").K
                worst = max(worst, float(np.linalg.norm(r.K[i] - K) / np.linalg.norm(K)))
            single = B / (time.perf_counter() - t0)
            best = min(times)
            rate = f"{B / best:.0f} / {B / min(cpu):.0f}"
            print(f"{form:7s} {B:6d} {best:8.3f} {rate:>15s} {len(r.failed):7d} {single:16.0f} {worst:15.2e}")


def call_times(fn, *, repeat: int, number: int) -> tuple[float, float]:
    """Wall time (median over ``repeat`` runs) and CPU time of this thread (best run) per call, in seconds.

    On a shared machine the wall time includes the time the process waited for a core; the thread's CPU time
    does not, so the two bracket what the code costs.
    """
    fn()
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.thread_time()
        for _ in range(number):
            fn()
        wall.append((time.perf_counter() - t0) / number)
        cpu.append((time.thread_time() - c0) / number)
    return statistics.median(wall), min(cpu)


def one_gain_rows(repeat: int, number: int) -> None:
    ex = examples.paper1()
    print(f"\nOne gain, Example 1 (mu = {ex.mu:g}, beta = {ex.beta}), {repeat} runs of {number} calls: "
          "ms per call, wall (median run) / CPU (best run)")
    print(f"{'form':7s} {'doubling':>15s} {'dare':>15s} {'scipy DARE alone':>17s}")
    for form in ("closed", "block"):
        def run(method, form=form):
            return design(ex.model, ex.weights, form=form, mu=ex.mu, beta=ex.beta, method=method)

        d, _ = _setup(ex.model, ex.weights, form, ex.mu, ex.beta)
        rows = [call_times(lambda: run("doubling"), repeat=repeat, number=number),
                call_times(lambda: run("dare"), repeat=repeat, number=number),
                call_times(lambda d=d: sla.solve_discrete_are(d.A, d.B, d.Q, d.R), repeat=repeat,
                           number=number)]
        cells = [f"{w * 1e3:.3f} / {c * 1e3:.3f}" for w, c in rows]
        print(f"{form:7s} {cells[0]:>15s} {cells[1]:>15s} {cells[2]:>17s}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000], help="batch sizes B")
    ap.add_argument("--repeat", type=int, default=7,
                    help="runs per figure (batch: best run; one gain: median wall, best CPU)")
    ap.add_argument("--number", type=int, default=400, help="calls per run of the one-gain timing")
    args = ap.parse_args()
    print("load average (1, 5, 15 min): " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    batch_rows(args.sizes, args.repeat)
    one_gain_rows(args.repeat, args.number)


if __name__ == "__main__":
    main()
