"""Design time of the robust regulator against the LMI baselines, measured in one run.

Part 1: Examples 1 and 2 (the paper: 1.7 ms for Theorem 1 against 149.7 ms for [26, Theorem 3] in YALMIP).
Part 2: growth with the number of vertices V = 2, 4, ..., 64 on seeded random polytopes (n = 8, m = 4).

Times are medians of wall-clock time for one complete design of one gain: for the LMI designs that is the
cvxpy problem set-up, the Clarabel solve and the gain recovery ("cold"); "warm" re-solves a problem already
compiled with rho as a parameter (what a margin search pays per point). Ratios are against the closed-form
regulator solved by the DARE of Theorem 2.

Usage: ``python benchmarks/lmi_time.py [--repeat N] [--max-vertices V] [--seed S]``
"""

from __future__ import annotations

import argparse
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from rrlqr import PolytopicModel, Weights, design, examples
from rrlqr import baselines as bl
from rrlqr._cli_compare import hinf_channel, median_ms


def methods(model: PolytopicModel, weights: Weights, form: str, mu: float, beta: float | None
            ) -> dict[str, Callable[[], Any]]:
    """The timed designs for one model (name -> zero-argument callable)."""
    chan = hinf_channel("cost", model, weights)
    b = beta if form == "block" else None
    warm = {k: bl.designer(k, model, **(chan if k == "hinf" else {}))
            for k in ("quadratic", "extended", "hinf")}
    return {
        f"regulator {form} (dare)": lambda: design(model, weights, form=form, mu=mu, beta=b, method="dare"),
        f"regulator {form} (iterate)": lambda: design(model, weights, form=form, mu=mu, beta=b,
                                                      method="iterate"),
        "nominal LQR": lambda: bl.lqr_nominal(model, weights),
        "quadratic stabilization": lambda: bl.quadratic_stabilization(model),
        "extended LMI": lambda: bl.extended_lmi(model),
        "H-inf extended [cost, min]": lambda: bl.hinf_extended(model, **chan),
        "quadratic (warm re-solve)": lambda: warm["quadratic"](1.0),
        "extended (warm re-solve)": lambda: warm["extended"](1.0),
        "H-inf (warm re-solve)": lambda: warm["hinf"](1.0),
    }


def random_polytope(V: int, *, n: int = 8, m: int = 4, seed: int = 0) -> PolytopicModel:
    """Seeded random polytope: F0 with spectral radius 1.05, small vertex perturbations (feasible LMIs)."""
    rng = np.random.default_rng(seed)
    F0 = rng.normal(size=(n, n))
    F0 *= 1.05 / max(abs(np.linalg.eigvals(F0)))
    G0 = rng.normal(size=(n, m))
    F = 0.02 * rng.normal(size=(V, n, n))
    G = 0.02 * rng.normal(size=(V, n, m))
    return PolytopicModel(F0, G0, F, G, name=f"random-V{V}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="timed designs per method (median)")
    parser.add_argument("--max-vertices", type=int, default=64, help="largest V of the growth study")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    warnings.simplefilter("ignore", UserWarning)

    print("Part 1: the paper's examples (median ms; ratio = time / regulator closed (dare))")
    for ex in (examples.paper1(), examples.quadrotor()):
        res = {}
        for form in ("closed",) if ex.form == "closed" else ("closed", "block"):
            beta = ex.beta if form == "block" else None
            for name, fn in methods(ex.model, ex.weights, form, ex.mu, beta).items():
                if name not in res:
                    res[name] = median_ms(fn, args.repeat)
        ref = res["regulator closed (dare)"]
        print(f"\n{ex.name} (n={ex.model.n}, m={ex.model.m}, V={ex.model.V}, mu={ex.mu:g})")
        print(f"  {'method':<30} {'ms':>10} {'ratio':>9}")
        for name, ms in res.items():
            print(f"  {name:<30} {ms:>10.3f} {ms / ref:>9.1f}")

    print("\nPart 2: growth with V (random polytopes, n = 8, m = 4, closed form mu = 1e6; median ms)")
    Vs = [V for V in (2, 4, 8, 16, 32, 64) if args.max_vertices >= V]
    cols = ["regulator closed (dare)", "regulator closed (iterate)", "quadratic stabilization",
            "extended LMI", "H-inf extended [cost, min]"]
    short = ["reg dare", "reg iter", "quadratic", "extended", "H-inf", "quad/reg", "ext/reg", "hinf/reg"]
    print("  " + f"{'V':>3} " + " ".join(f"{c:>10}" for c in short) + "   status (quad, ext, hinf)")
    weights = Weights.identity(8, 4)
    for V in Vs:
        model = random_polytope(V, seed=args.seed)
        fns = methods(model, weights, "closed", 1e6, None)
        rep = args.repeat if V <= 16 else max(1, args.repeat // 2)
        t = {c: median_ms(fns[c], rep) for c in cols}
        st = [fns[c]().status for c in cols[2:]]
        ref = t["regulator closed (dare)"]
        vals = [t[c] for c in cols] + [t[c] / ref for c in cols[2:]]
        print("  " + f"{V:>3} " + " ".join(f"{v:>10.2f}" for v in vals) + "   " + ", ".join(st))


if __name__ == "__main__":
    main()
