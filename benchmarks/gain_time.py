"""Wall time of one converged infinite-horizon gain (Example 1 and 2), and its growth with V.

Run by hand: ``python benchmarks/gain_time.py``. Pins BLAS to one thread (one core), prints medians.
Target (issue): Example 1 in at most 0.5 ms; cost growing at most linearly in V.
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from rrlqr import PolytopicModel, Weights, design, examples  # noqa: E402
from rrlqr._riccati import _closed_data  # noqa: E402


def median_time(fn, *, repeat: int, number: int) -> float:
    """Median over ``repeat`` runs of the mean time of ``number`` calls, in seconds."""
    fn()  # warm up
    samples = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        samples.append((time.perf_counter() - t0) / number)
    return statistics.median(samples)


def random_polytope(V: int, n: int = 8, m: int = 4, seed: int = 0) -> PolytopicModel:
    """A stabilizable random model: F0 with spectral radius 1.05, small vertex perturbations."""
    rng = np.random.default_rng(seed)
    F0 = rng.normal(size=(n, n))
    F0 *= 1.05 / np.abs(np.linalg.eigvals(F0)).max()
    G0 = rng.normal(size=(n, m))
    return PolytopicModel(F0, G0, 0.05 * rng.normal(size=(V, n, n)), 0.05 * rng.normal(size=(V, n, m)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=15)
    args = ap.parse_args()
    print("One converged gain, median wall time (one BLAS thread)")
    print(f"{'example':10s} {'form':7s} {'method':9s} {'iter':>5s} {'time_ms':>9s}")
    for ex in (examples.paper1(), examples.quadrotor()):
        for form in ("closed", "block"):
            mu = ex.mu if form == ex.form else (1.2e15 if ex.name == "paper1" else 1e10)
            for method in ("iterate", "dare", "doubling"):
                def run(ex=ex, form=form, mu=mu, method=method):
                    return design(ex.model, ex.weights, form=form, mu=mu, beta=1.2, method=method)
                r = run()
                number = 3 if r.iterations > 200 else 20
                t = median_time(run, repeat=args.repeat, number=number)
                print(f"{ex.name:10s} {form:7s} {method:9s} {r.iterations:5d} {t * 1e3:9.3f}")
    print("\nGrowth with the number of vertices V (random polytopes, n = 8, m = 4, closed form, "
          "mu_bar = 1e6)")
    print(f"{'V':>5s} {'iterate_ms':>11s} {'iters':>6s} {'dare_ms':>9s} {'doubling_ms':>12s} "
          f"{'setup_ms':>9s} {'vs V=2':>7s}")
    w = Weights(np.eye(8), np.eye(4), np.eye(8))
    base = None
    for V in (2, 4, 8, 16, 32, 64, 128, 256):
        model = random_polytope(V)
        times = {}
        for method in ("iterate", "dare", "doubling"):
            def run(m=method, model=model):
                return design(model, w, form="closed", mu=1e6, method=m)
            times[method] = median_time(run, repeat=7, number=5)
        iters = design(model, w, form="closed", mu=1e6, method="iterate").iterations
        setup = median_time(lambda model=model: _closed_data(model, w.Q, w.R, 1e6), repeat=7, number=20)
        base = base or times["doubling"]
        print(f"{V:5d} {times['iterate'] * 1e3:11.3f} {iters:6d} {times['dare'] * 1e3:9.3f} "
              f"{times['doubling'] * 1e3:12.3f} {setup * 1e3:9.3f} {times['doubling'] / base:6.2f}x")


if __name__ == "__main__":
    main()
