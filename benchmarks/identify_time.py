"""Wall time of :func:`rrlqr.identify.identify` per log: the shipped PX4 ULog, and a synthetic log.

Run by hand: ``python benchmarks/identify_time.py``. Pins BLAS to one thread (one core) and prints, per log,
the time to read it and the median time to identify it (order and delay selection, the estimates with their
covariances, the polytope), with what was found.

The synthetic log: 60 s at 100 Hz, north and east an underdamped second-order loop (damping 0.5, natural
frequency 2 rad/s, 3 samples of delay), down a first-order loop (time constant 0.1 s), PRBS setpoints of
0.5 m/s, white measurement noise of 0.01 m/s.
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from rrlqr.identify import FlightSeries, identify  # noqa: E402

ULOG = Path(__file__).resolve().parents[1] / "tests" / "data" / "sample_px4_events.ulg"
DT = 0.01


def _loop(u: np.ndarray, a: list[float], b: list[float], delay: int) -> np.ndarray:
    y = np.zeros(len(u))
    for k in range(len(u) - 1):
        acc = sum(ai * y[k - i] for i, ai in enumerate(a) if k - i >= 0)
        acc += sum(bj * u[max(k - delay - j, 0)] for j, bj in enumerate(b))
        y[k + 1] = acc
    return y


def synthetic_log(seed: int = 0, duration_s: float = 60.0) -> FlightSeries:
    """60 s, 100 Hz, three excited axes (module documentation)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, DT)
    s = complex(-0.5 * 2.0, 2.0 * math.sqrt(0.75))
    z = np.exp(s * DT)
    a2 = [2 * z.real, -abs(z) ** 2]
    a1 = [math.exp(-DT / 0.1)]
    loops = {0: (a2, [1 - sum(a2), 0.0], 3), 1: (a2, [1 - sum(a2), 0.0], 3), 2: (a1, [1 - a1[0]], 1)}
    sp, vel = np.zeros((len(t), 4)), np.zeros((len(t), 3))
    for c, (a, b, d) in loops.items():
        sp[:, c] = np.repeat(rng.choice([-0.5, 0.5], size=len(t) // 100 + 1), 100)[:len(t)]
        vel[:, c] = _loop(sp[:, c], a, b, d) + rng.normal(0, 0.01, len(t))
    return FlightSeries(t, sp, vel, np.zeros((len(t), 3)), np.zeros(len(t)), np.ones(len(t), bool),
                        np.zeros(len(t)), source="synthetic 60 s, 100 Hz, 3 axes")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="identifications per log (median)")
    parser.add_argument("--windows", type=int, default=1, help="estimates per log")
    args = parser.parse_args()
    logs = []
    try:
        from offboard.logs import read_log

        t0 = time.perf_counter()
        logs.append((read_log(ULOG), time.perf_counter() - t0))
    except ImportError as exc:  # the pyulog extra
        print(f"{ULOG.name}: skipped ({exc})")
    t0 = time.perf_counter()
    logs.append((synthetic_log(), time.perf_counter() - t0))
    for series, read_s in logs:
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            result = identify([series], dt=DT, windows=args.windows)
            times.append(time.perf_counter() - t0)
        found = "; ".join(f"{a} order {r.order} delay {r.delay_steps} gain {r.gain:.3f}"
                          + (f" damping {r.damping:.3f} wn {r.natural_frequency_rad_s:.3f} rad/s"
                             if r.complex_poles else f" tau {r.time_constant_s:.3f} s")
                          for a, r in result.axes.items())
        print(f"{series.source}: {len(series.time_s)} samples, read {read_s:.2f} s, identify median "
              f"{statistics.median(times):.2f} s (of {args.repeat}, windows {args.windows}); {found}; "
              f"V = {result.model.V}")


if __name__ == "__main__":
    main()
