"""Output-error fits of one velocity axis: setpoint ``u`` in, measured velocity ``y`` out, uniform grid.

Model structures (``d`` = delay in samples, ``k`` = sample index)::

    order 1:  y_{k+1} = a1 y_k + b1 u_{k-d}
    order 2:  y_{k+1} = a1 y_k + a2 y_{k-1} + b1 u_{k-d} + b2 u_{k-d-1}

The coefficient vector is ``theta = (a1, [a2,] b1, [b2])``; the realization (:mod:`rrlqr.identify._realize`)
is affine in it, so a polytope in ``theta`` is a polytope of models.

Output error, not equation error: the residual is measured minus *simulated* velocity, the simulation fed
only with the setpoints (and started from the measured velocity at the start of each segment). A one-step
(equation-error, ARX) fit scores well one step ahead and can be useless in simulation; the controller
needs the simulation to be right.

Order and delay are chosen by the simulation fit on held-out data (cross-validation): every segment is cut
into blocks of ``block_s`` seconds, the blocks are dealt into ``folds`` (up to 5), and each fold is
simulated by the candidate fitted on the other folds (the whole segment from its start, the fold's blocks
scored); the fit percent is over all blocks, every sample predicted by a model that did not see it. A
more complex candidate wins only if it improves that fit by more than ``parsimony_percent``. The model
returned is then fitted on all the data. Segments from different vehicles (``groups``) are fitted
separately, each with its own coefficients, and scored together: pooling different vehicles into one fit
would favour structures that average them.

Starting points. The output-error cost is not convex in ``theta``: the first order starts from a grid of
time constants (``dt / 2`` to :data:`TAU_MAX_S`, gain in closed form for each), the second order from real
pole pairs (the first-order pole with a faster one) *and* from a grid of complex pairs (damping
:data:`DAMPING_GRID`, natural frequency around the first-order bandwidth, gain in closed form): a velocity
loop that overshoots has complex poles, and a refinement started from real poles stays in the real-pole
valley. The refined start of least in-sample cost wins.

Confidence of an estimate (:func:`estimate_structure`). The covariance of the output-error estimate is the
least-squares one, ``Cov = H^-1 S H^-1`` with ``H = J^T J`` (``J`` the Jacobian of the simulated output,
central differences at the estimate) and ``S`` the covariance of the score ``J^T r``. With white residuals
``S = sigma^2 J^T J`` and this is ``sigma^2 (J^T J)^-1``; the residual of a real velocity loop is coloured
(unmodelled dynamics, wind, a log slower than the grid), and treating ``N`` correlated samples as
independent would make the region far too small. ``S`` therefore sums the lagged products of the score
with Bartlett weights (Newey and West, Econometrica 1987) up to twice the lag at which the residual's
autocorrelation falls below 0.05 (within segments); for white residuals that is a lag or two and the
result is ``sigma^2 (J^T J)^-1``. A bootstrap over blocks was not chosen: it refits the model some hundred
times per estimate, and a window of a few seconds holds too few blocks to resample. The delay is not a
continuous parameter and carries no variance: it is the one chosen by the held-out fit.

Plausibility (:func:`implausibility`): a velocity loop has a positive static gain, a dominant time constant
strictly inside the search range ``(dt / 2, TAU_MAX_S)``, damping above :data:`DAMPING_MIN` and no
discrete pole on the negative real axis (no continuous-time counterpart); a fit that violates one of these
fitted noise, not the loop.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# scipy.signal and scipy.optimize are imported where they are used: together they take about half a second to
# import, and every command line imports this module (through the online regulator).

__all__ = ["DAMPING_GRID", "DAMPING_MIN", "TAU_MAX_S", "AxisFit", "NotExcitedError", "StructureEstimate",
           "damping_natural_frequency", "estimate_structure", "fit_axis", "fit_structure", "implausibility",
           "nrmse_fit_percent", "simulate", "static_gain", "step_overshoot_percent", "time_constant_s"]

#: Largest time constant searched (and plausible), s.
TAU_MAX_S = 20.0
#: Damping ratios of the complex-pole starts of the second-order fit.
DAMPING_GRID = (0.15, 0.3, 0.45, 0.6, 0.75, 0.9)
#: Smallest plausible damping ratio of a velocity loop (below: an oscillator, not a loop).
DAMPING_MIN = 0.05


class NotExcitedError(ValueError):
    """An axis whose setpoints do not excite the loop (too little variation to identify anything)."""


def nrmse_fit_percent(y: np.ndarray, y_hat: np.ndarray) -> float:
    """Normalized root-mean-square fit, ``100 (1 - ||y - y_hat|| / ||y - mean(y)||)``, percent.

    100 is a perfect fit, 0 is no better than the mean, negative is worse. ``y, y_hat : (N,)``, same units.
    """
    y = np.asarray(y, dtype=float)
    y_hat = np.asarray(y_hat, dtype=float)
    den = float(np.linalg.norm(y - y.mean()))
    if den == 0.0:
        return float("nan")
    return 100.0 * (1.0 - float(np.linalg.norm(y - y_hat)) / den)


def _split(theta: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(theta[:order], dtype=float), np.asarray(theta[order:], dtype=float)


def simulate(theta: np.ndarray, order: int, delay_steps: int, u: np.ndarray, y0: float) -> np.ndarray:
    """Simulate one segment from rest at velocity ``y0`` with the setpoint held at ``u[0]`` before it.

    Parameters
    ----------
    theta : (2 order,) array_like
        ``(a1, [a2,] b1, [b2])``.
    order : {1, 2}
    delay_steps : int
        Delay ``d`` in samples (>= 0).
    u : (N,) array_like
        Setpoints, one per sample.
    y0 : float
        Velocity at sample 0 (the system is at rest there: ``y_{-1} = y0``, ``u_{<0} = u[0]``).

    Returns
    -------
    (N,) ndarray
        Simulated velocity, ``y_hat[0] = y0``.
    """
    a, b = _split(np.asarray(theta, dtype=float), order)
    u = np.asarray(u, dtype=float)
    if len(u) == 0:
        return np.zeros(0)
    # w_n = y_{n+1} = sum_i a_i w_{n-i} + sum_j b_j u_{n-d-j+1}: a filter of u whose initial conditions
    # are the past outputs (y0) and the past inputs (u[0]).
    from scipy import signal

    num = np.concatenate([np.zeros(delay_steps), b])
    den = np.concatenate([[1.0], -a])
    zi = signal.lfiltic(num, den, y=np.full(order, float(y0)), x=np.full(max(len(num) - 1, 1), u[0]))
    w = signal.lfilter(num, den, u[:-1], zi=zi[: max(len(num), len(den)) - 1])[0]
    return np.concatenate([[float(y0)], w])


def static_gain(theta: np.ndarray, order: int) -> float:
    """Steady-state gain ``sum(b) / (1 - sum(a))`` (velocity per unit setpoint)."""
    a, b = _split(np.asarray(theta, dtype=float), order)
    den = 1.0 - float(a.sum())
    return float(b.sum()) / den if den != 0 else float("inf")


def time_constant_s(theta: np.ndarray, order: int, dt: float) -> float:
    """Time constant of the (dominant) pole ``p``, ``-dt / ln |p|``, s (inf for ``|p| >= 1``)."""
    a, _ = _split(np.asarray(theta, dtype=float), order)
    poles = np.roots(np.concatenate([[1.0], -a]))
    r = float(np.max(np.abs(poles)))
    return -dt / math.log(r) if 0 < r < 1 else float("inf")


def damping_natural_frequency(theta: np.ndarray, order: int, dt: float) -> tuple[float, float]:
    """Damping ratio and natural frequency (rad/s) of a complex pole pair; ``(nan, nan)`` for real poles.

    The discrete pole ``z`` maps to ``s = ln(z) / dt``; ``wn = |s|``, ``zeta = -Re(s) / |s|``.
    """
    a, _ = _split(np.asarray(theta, dtype=float), order)
    if order != 2:
        return float("nan"), float("nan")
    z = np.roots(np.concatenate([[1.0], -a]))
    if abs(z[0].imag) <= 1e-12 * max(1.0, abs(z[0])) or abs(z[0]) == 0:
        return float("nan"), float("nan")
    s = np.log(complex(z[0])) / dt
    wn = abs(s)
    return float(-s.real / wn), float(wn)


def step_overshoot_percent(theta: np.ndarray, order: int, dt: float) -> float:
    """Overshoot of the model's unit-step response over its static gain, percent (0 for none).

    The response is simulated from rest for ten dominant time constants (at least 50 samples).
    """
    gain = static_gain(theta, order)
    tau = time_constant_s(theta, order, dt)
    if not (math.isfinite(gain) and gain > 0 and math.isfinite(tau)):
        return float("nan")
    n = int(min(max(50, 10 * tau / dt), 200_000))
    y = simulate(theta, order, 0, np.r_[0.0, np.ones(n)], 0.0)
    return float(max(0.0, 100.0 * (float(y.max()) - gain) / gain))


def implausibility(theta: np.ndarray, order: int, dt: float) -> str | None:
    """Why ``theta`` cannot be a velocity loop (one phrase), or None when it can (module documentation)."""
    theta = np.asarray(theta, dtype=float)
    gain = static_gain(theta, order)
    tau = time_constant_s(theta, order, dt)
    if not np.all(np.isfinite(theta)) or not _stable(theta, order):
        return "unstable model (a pole or, for order 2, the zero outside the unit circle)"
    if not gain > 0:
        return f"static gain {gain:.3g} is not positive: the fit explains no response to the setpoint"
    lo, hi = dt / 2, TAU_MAX_S
    if not (lo * 1.02 < tau < hi / 1.02):
        return f"time constant {tau:.3g} s at the bound of the search [{lo:.3g}, {hi:g}] s"
    a, _ = _split(theta, order)
    poles = np.roots(np.concatenate([[1.0], -a]))
    neg = [p for p in poles if abs(p.imag) <= 1e-12 and p.real < -0.05]
    if neg:
        return f"pole at z = {neg[0].real:.3g} on the negative real axis (no continuous-time counterpart)"
    zeta, _ = damping_natural_frequency(theta, order, dt)
    if math.isfinite(zeta) and zeta <= DAMPING_MIN:
        return f"damping {zeta:.3g} at the bound {DAMPING_MIN:g} of the search"
    return None


def _stable(theta: np.ndarray, order: int) -> bool:
    """Poles inside the unit circle and, for order 2, the zero too (the feedforward inverts the model)."""
    a, b = _split(theta, order)
    if not np.all(np.abs(np.roots(np.concatenate([[1.0], -a]))) < 1.0 - 1e-9):
        return False
    return order == 1 or abs(b[1]) < abs(b[0])


_PAST = 24  # samples of history kept before a block: bounds delay + order
#: Largest delay :func:`fit_axis` can try, samples (the history a block keeps, less the order's needs).
MAX_DELAY_STEPS = _PAST - 3


@functools.lru_cache(maxsize=256)
def _zi_pattern(k: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``m`` and columns ``j`` (``j < width``, ``m + j + 1 <= k``) of the initial-state matrices."""
    pairs = [(m, j) for m in range(k) for j in range(min(width, k - m))]
    m_idx = np.array([p[0] for p in pairs], dtype=int)
    j_idx = np.array([p[1] for p in pairs], dtype=int)
    return m_idx, j_idx


class _Segments:
    """Setpoint and velocity segments on one grid, each simulated from its own first sample.

    Held as padded ``(B, L)`` matrices so that one ``lfilter`` call simulates every segment.
    """

    def __init__(self, u: tuple[np.ndarray, ...], y: tuple[np.ndarray, ...],
                 past: tuple[tuple[np.ndarray, np.ndarray], ...] | None = None) -> None:
        self.u, self.y = u, y
        # what came before each segment (setpoints and velocities, oldest first); none: at rest
        P = _PAST
        self.U_past = np.array([np.full(P, uu[0]) for uu in u])
        self.Y_past = np.array([np.full(P, yy[0]) for yy in y])
        self.Y0 = np.array([yy[0] for yy in y], dtype=float)
        pasts = list(past or ()) + [None] * (len(u) - len(past or ()))
        for i, pp in enumerate(pasts):
            if pp is None and len(y[i]) >= P:
                # at rest before the segment, at a level from a quadratic through its first samples: the
                # first sample alone carries its measurement noise into the whole initial transient
                q = np.polyfit(np.arange(P, dtype=float), y[i][:P], 2)
                self.Y0[i] = np.polyval(q, 0.0)
                self.Y_past[i] = self.Y0[i]
            if pp is not None:
                up, yp = pp
                self.U_past[i, P - len(up):], self.Y_past[i, P - len(yp):] = up, yp
                if len(yp) >= 3:
                    # the initial state from a quadratic through the measured past and y_0: raw samples
                    # would put the measurement noise into the initial slope, which a second-order model
                    # turns into a transient as large as the response
                    w = np.r_[yp, y[i][0]]
                    k = np.arange(-len(yp), 1, dtype=float)
                    q = np.polyfit(k, w, 2)
                    self.Y0[i], self.Y_past[i, -1] = np.polyval(q, 0.0), np.polyval(q, -1.0)
        L = max(len(v) for v in u)
        B = len(u)
        self.U = np.empty((B, L))
        self.Y = np.zeros((B, L))
        self.mask = np.zeros((B, L), dtype=bool)
        for i, (uu, yy) in enumerate(zip(u, y, strict=True)):
            n = len(uu)
            self.U[i, :n], self.U[i, n:] = uu, uu[-1]
            self.Y[i, :n], self.mask[i, :n] = yy, True
        self.y_flat = self.Y[self.mask]

    def simulate(self, theta: np.ndarray, order: int, delay: int) -> np.ndarray:
        from scipy import signal

        a, b = _split(np.asarray(theta, dtype=float), order)
        num = np.concatenate([np.zeros(delay), b])
        den = np.concatenate([[1.0], -a])
        k = max(len(num), len(den)) - 1
        nx = max(len(num) - 1, 1)
        if nx > _PAST or order > _PAST:  # pragma: no cover - delays are bounded by the caller
            raise ValueError(f"delay {delay} is longer than the {_PAST} samples of history kept")
        # the initial state of the transposed direct form is linear in the past outputs and inputs (what
        # signal.lfiltic computes): zi_m = sum_{i > m} num_i x_{-(i-m)} - den_i y_{-(i-m)}
        y0 = self.Y0
        past_y = np.column_stack([y0, self.Y_past[:, ::-1]])[:, :order]  # w_{-1} = y_0, w_{-2} = y_{-1}, ...
        past_x = self.U_past[:, ::-1][:, :nx]  # u_{-1}, u_{-2}, ...
        nb, na = np.zeros(k + 1), np.zeros(k + 1)
        nb[:len(num)], na[:len(den)] = num, den
        (mx, jx), (my, jy) = _zi_pattern(k, nx), _zi_pattern(k, order)
        Mx, My = np.zeros((k, nx)), np.zeros((k, order))
        Mx[mx, jx] = nb[mx + 1 + jx]
        My[my, jy] = -na[my + 1 + jy]
        zi = past_x @ Mx.T + past_y @ My.T
        w = signal.lfilter(num, den, self.U[:, :-1], axis=1, zi=zi)[0]
        return np.concatenate([y0[:, None], w], axis=1)

    def residual(self, theta: np.ndarray, order: int, delay: int) -> np.ndarray:
        return self.simulate(theta, order, delay)[self.mask] - self.y_flat

    def fit_percent(self, theta: np.ndarray, order: int, delay: int) -> float:
        return nrmse_fit_percent(self.y_flat, self.y_flat + self.residual(theta, order, delay))

    @property
    def samples(self) -> int:
        return int(self.mask.sum())


def _with_best_gain(seg: _Segments, a: np.ndarray, delay: int) -> tuple[np.ndarray, float]:
    """Denominator ``a`` fixed, the numerator ``(k (1 - sum a), 0...)`` of least cost: ``theta`` and cost.

    The simulated output is affine in the numerator: zero-input response plus ``k`` times the unit-gain one.
    """
    order = len(a)
    pad = np.zeros(order - 1)
    unit = seg.residual(np.r_[a, 1.0 - a.sum(), pad], order, delay) + seg.y_flat
    free = seg.residual(np.r_[a, 0.0, pad], order, delay) + seg.y_flat
    y = seg.y_flat
    g = unit - free
    k = float(g @ (y - free) / (g @ g)) if g @ g > 0 else 0.0
    return np.r_[a, k * (1.0 - a.sum()), pad], float(np.sum((free + k * g - y) ** 2))


def _first_order(seg: _Segments, delay: int, dt: float) -> np.ndarray:
    """Grid over the pole (gain in closed form for each), then a nonlinear refinement of (a1, b1)."""
    best, best_cost = None, math.inf
    for tau in np.geomspace(dt / 2, TAU_MAX_S, 40):
        theta, cost = _with_best_gain(seg, np.array([math.exp(-dt / tau)]), delay)
        if cost < best_cost:
            best, best_cost = theta, cost
    assert best is not None
    return _refine(seg, best, 1, delay)


def _refine(seg: _Segments, theta0: np.ndarray, order: int, delay: int) -> np.ndarray:
    from scipy import optimize

    try:
        sol = optimize.least_squares(seg.residual, theta0, args=(order, delay), method="lm", max_nfev=200,
                                     x_scale="jac")
    except (ValueError, np.linalg.LinAlgError):  # pragma: no cover - degenerate data
        return theta0
    theta = sol.x
    if not (np.all(np.isfinite(theta)) and _stable(theta, order)):
        return theta0
    cost = float(np.sum(seg.residual(theta, order, delay) ** 2))
    cost0 = float(np.sum(seg.residual(theta0, order, delay) ** 2))
    return theta if cost <= cost0 else theta0


def _second_order(seg: _Segments, delay: int, dt: float, first: np.ndarray) -> np.ndarray:
    """Refine all four coefficients from real and complex pole starts; the least in-sample cost wins.

    Real start: the first-order pole with a second one 0.3 or 0.7 times it (static gain of the first-order
    fit), the better of the two. Complex starts: the best two of a grid of damping :data:`DAMPING_GRID`
    times natural frequencies from a quarter to four times the first-order bandwidth ``1 / tau`` (gain in
    closed form for each).
    """
    a = float(first[0])
    real = []
    for ratio in (0.3, 0.7):
        p2 = a * ratio
        den_a = np.array([a + p2, -a * p2])
        # numerator so that the static gain matches the first-order fit
        theta0 = np.r_[den_a, static_gain(first, 1) * (1.0 - den_a.sum()), 0.0]
        real.append((theta0, float(np.sum(seg.residual(theta0, 2, delay) ** 2))))
    starts = [min(real, key=lambda tc: tc[1])[0]]
    tau = time_constant_s(first, 1, dt)
    w0 = 1.0 / tau if math.isfinite(tau) and tau > 0 else 1.0
    grid = []
    for zeta in DAMPING_GRID:
        for wn in w0 * np.geomspace(0.25, 4.0, 9):
            if wn * dt > 1.5:  # beyond what the grid resolves
                continue
            s = complex(-zeta * wn, wn * math.sqrt(1.0 - zeta * zeta))
            z = np.exp(s * dt)
            grid.append(_with_best_gain(seg, np.array([2.0 * z.real, -abs(z) ** 2]), delay))
    grid.sort(key=lambda tc: tc[1])
    starts += [theta for theta, _ in grid[:2]]
    best, best_cost = None, math.inf
    for theta0 in starts:
        theta = _refine(seg, theta0, 2, delay)
        if not _stable(theta, 2):
            continue
        cost = float(np.sum(seg.residual(theta, 2, delay) ** 2))
        if cost < best_cost:
            best, best_cost = theta, cost
    return best if best is not None else np.concatenate([[a, 0.0], [first[1], 0.0]])


def _covariance(seg: _Segments, theta: np.ndarray, order: int, delay: int) -> np.ndarray:
    """Covariance of the output-error estimate ``theta`` (module documentation): ``(P, P)``."""
    theta = np.asarray(theta, dtype=float)
    r = seg.residual(theta, order, delay)
    P, N = len(theta), len(r)
    J = np.empty((N, P))
    for i in range(P):
        h = 1e-6 * max(1.0, abs(theta[i]))
        e = np.zeros(P)
        e[i] = h
        J[:, i] = (seg.residual(theta + e, order, delay) - seg.residual(theta - e, order, delay)) / (2 * h)
    seg_id = np.repeat(np.arange(seg.mask.shape[0]), seg.mask.sum(axis=1))
    lag_max = max(1, min(N // 4, 2000))
    var = float(r @ r)
    lag = 1
    if var > 0:
        while lag < lag_max:
            same = seg_id[:-lag] == seg_id[lag:]
            if float(r[:-lag][same] @ r[lag:][same]) / var <= 0.05:
                break
            lag += 1
    bandwidth = min(2 * lag, lag_max)
    g = J * r[:, None]
    S = g.T @ g
    for k in range(1, bandwidth + 1):
        same = seg_id[:-k] == seg_id[k:]
        C = g[:-k][same].T @ g[k:][same]
        S += (1.0 - k / (bandwidth + 1)) * (C + C.T)
    H = np.linalg.pinv(J.T @ J)
    cov = H @ S @ H * (N / max(N - P, 1))
    return 0.5 * (cov + cov.T)


@dataclass(frozen=True)
class StructureEstimate:
    """One output-error estimate of a given structure and its confidence.

    Attributes
    ----------
    theta : (2 order,) ndarray
        ``(a1, [a2,] b1, [b2])``.
    covariance : (2 order, 2 order) ndarray
        Covariance of ``theta`` (module documentation).
    fit_percent : float
        In-sample simulation fit, %.
    samples : int
    """

    theta: np.ndarray
    covariance: np.ndarray
    fit_percent: float
    samples: int


def estimate_structure(u_segments: list[np.ndarray], y_segments: list[np.ndarray], *, order: int,
                       delay_steps: int, dt: float, theta: np.ndarray | None = None) -> StructureEstimate:
    """:func:`fit_structure` with the covariance of the estimate.

    Parameters
    ----------
    u_segments, y_segments, order, delay_steps, dt
        As for :func:`fit_structure`.
    theta : (2 order,) array_like, optional
        An estimate already fitted to these segments (only its covariance is computed).

    Returns
    -------
    StructureEstimate
    """
    seg = _Segments(tuple(np.asarray(u, float) for u in u_segments),
                    tuple(np.asarray(y, float) for y in y_segments))
    if theta is None:
        first = _first_order(seg, delay_steps, dt)
        theta = first if order == 1 else _second_order(seg, delay_steps, dt, first)
    theta = np.asarray(theta, dtype=float)
    return StructureEstimate(theta, _covariance(seg, theta, order, delay_steps),
                             seg.fit_percent(theta, order, delay_steps), seg.samples)


def fit_structure(u_segments: list[np.ndarray], y_segments: list[np.ndarray], *, order: int,
                  delay_steps: int, dt: float) -> np.ndarray:
    """Output-error fit of one structure (order, delay) to the given segments.

    Parameters
    ----------
    u_segments, y_segments : lists of (N_j,) array_like
        Setpoints and measured velocities (same units), one pair per contiguous segment, sample time ``dt``.
    order : {1, 2}
    delay_steps : int
        Delay in samples (>= 0).
    dt : float
        Sample time, s.

    Returns
    -------
    (2 order,) ndarray
        ``theta = (a1, [a2,] b1, [b2])``, stable.
    """
    seg = _Segments(tuple(np.asarray(u, float) for u in u_segments),
                    tuple(np.asarray(y, float) for y in y_segments))
    first = _first_order(seg, delay_steps, dt)
    return first if order == 1 else _second_order(seg, delay_steps, dt, first)


@dataclass(frozen=True)
class AxisFit:
    """The model chosen for one axis.

    Attributes
    ----------
    order : int
        1 or 2.
    delay_steps : int
        Delay in samples.
    theta : (2 order,) ndarray
        ``(a1, [a2,] b1, [b2])`` fitted on the training blocks.
    gain : float
        Steady-state gain (velocity per unit setpoint).
    time_constant_s : float
        Time constant of the (dominant) pole, s.
    fit_percent : float
        Simulation fit (NRMSE, %) on held-out data (cross-validated over blocks).
    train_fit_percent : float
        Simulation fit of each group's coefficients on all its data (segments simulated whole), mean, %.
    samples : int
        Samples used (training and held out).
    candidates : tuple of (order, delay_steps, held-out fit %)
        Every structure tried.
    group_thetas : dict of int to ndarray
        The chosen structure's coefficients per group (``theta`` is their mean).
    group_covariances : dict of int to ndarray
        Covariance of each group's coefficients (:func:`estimate_structure`), ``(2 order, 2 order)``.
    covariance : (2 order, 2 order) ndarray or None
        Covariance of ``theta`` (the groups' estimates independent).
    damping : float
        Damping ratio of ``theta``'s complex poles (nan: real poles).
    natural_frequency_rad_s : float
        Their natural frequency, rad/s (nan: real poles).
    overshoot_percent : float
        Overshoot of ``theta``'s step response, %.
    """

    order: int
    delay_steps: int
    theta: np.ndarray
    gain: float
    time_constant_s: float
    fit_percent: float
    train_fit_percent: float
    samples: int
    candidates: tuple[tuple[int, int, float], ...]
    group_thetas: dict[int, np.ndarray] = field(default_factory=dict)
    group_covariances: dict[int, np.ndarray] = field(default_factory=dict)
    covariance: np.ndarray | None = None
    damping: float = float("nan")
    natural_frequency_rad_s: float = float("nan")
    overshoot_percent: float = float("nan")

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {"order": self.order, "delay_steps": self.delay_steps, "theta": [float(v) for v in self.theta],
                "gain": self.gain, "time_constant_s": self.time_constant_s, "fit_percent": self.fit_percent,
                "train_fit_percent": self.train_fit_percent, "samples": self.samples,
                "damping": _finite_or_none(self.damping),
                "natural_frequency_rad_s": _finite_or_none(self.natural_frequency_rad_s),
                "overshoot_percent": _finite_or_none(self.overshoot_percent)}


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def split_blocks(u_segments: list[np.ndarray], y_segments: list[np.ndarray], *,
                 block_steps: int) -> list[Any]:
    """Cut segments into blocks of ``block_steps`` samples (a short tail joins the last block).

    Each block carries the samples before it (up to the history the simulation needs), so that a block
    in the middle of a motion is fitted from the state it really starts in, and where it sits: a block is
    ``(u, y, past, segment index, start, stop)``.
    """
    blocks = []
    for i_seg, (u, y) in enumerate(zip(u_segments, y_segments, strict=True)):
        for start in range(0, len(u), block_steps):
            stop = start + block_steps
            if len(u) - stop < block_steps // 2:
                stop = len(u)
            if stop - start >= 2:
                lo = max(0, start - _PAST)
                past = (np.asarray(u[lo:start], float), np.asarray(y[lo:start], float)) if start else None
                blocks.append((np.asarray(u[start:stop], float), np.asarray(y[start:stop], float), past,
                               i_seg, start, stop))
            if stop == len(u):
                break
    return blocks


def _cross_validated(blocks: list[Any], folds: int, order: int, delay: int, start: np.ndarray,
                     whole: _Segments) -> tuple[np.ndarray, np.ndarray]:
    """Every block (measured, simulated) by the model fitted (from ``start``) on the other folds' blocks.

    A held-out block is not simulated from its own measured initial state (noise in the measured slope
    would start a second-order model on a transient as large as the response): the model fitted without
    it simulates the whole segment from its start, and the block's samples of that simulation are scored.
    """
    y_all, y_hat = [], []
    for f in range(folds):
        train = [b for i, b in enumerate(blocks) if i % folds != f]
        test = [b for i, b in enumerate(blocks) if i % folds == f]
        seg = _Segments(tuple(b[0] for b in train), tuple(b[1] for b in train), tuple(b[2] for b in train))
        theta = _refine(seg, start, order, delay)
        sim = whole.simulate(theta, order, delay)
        for b in test:
            y_all.append(b[1])
            y_hat.append(sim[b[3], b[4]:b[5]])
    return np.concatenate(y_all), np.concatenate(y_hat)


def fit_axis(u_segments: list[np.ndarray], y_segments: list[np.ndarray], *, dt: float, max_order: int = 2,
             max_delay_steps: int = 5, block_s: float = 2.0, parsimony_percent: float = 1.0,
             min_excitation: float = 0.05, name: str = "axis",
             groups: list[int] | None = None) -> AxisFit:
    """Choose order and delay for one axis by held-out simulation fit and return the chosen model.

    Parameters
    ----------
    u_segments, y_segments : lists of (N_j,) array_like
        Setpoints and measured velocities (m/s, or rad/s for yaw), one pair per contiguous segment, on a
        uniform grid of sample time ``dt``.
    dt : float
        Sample time, s.
    max_order : {1, 2}
        Largest order tried.
    max_delay_steps : int
        Largest delay tried, samples.
    block_s : float
        Length of the blocks of the train/held-out split, s.
    parsimony_percent : float
        A structure with more parameters (or delay) must beat a simpler one by this much held-out fit, %.
    min_excitation : float
        Smallest standard deviation of the setpoint that counts as excitation (units of the axis).
    name : str
        Axis name for messages.
    groups : list of int, optional
        A label per segment: segments of one label come from one vehicle (log) and share parameters; each
        group is fitted on its own and the held-out fit is over all groups (default: one group). A group
        that does not excite the axis is left out.

    Returns
    -------
    AxisFit

    Raises
    ------
    NotExcitedError
        The setpoint's standard deviation is below ``min_excitation``.
    ValueError
        Bad options, or too little data for a held-out split.
    """
    if max_order not in (1, 2):
        raise ValueError(f"max_order must be 1 or 2, got {max_order}")
    if not 0 <= int(max_delay_steps) <= MAX_DELAY_STEPS:
        raise ValueError(f"max_delay_steps must be in [0, {MAX_DELAY_STEPS}], got {max_delay_steps}")
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt must be a positive number, got {dt}")
    if len(u_segments) != len(y_segments) or not u_segments:
        raise ValueError("need one velocity segment per setpoint segment, and at least one")
    u_all = np.concatenate([np.asarray(u, float) for u in u_segments])
    y_all = np.concatenate([np.asarray(y, float) for y in y_segments])
    if u_all.shape != y_all.shape or not (np.all(np.isfinite(u_all)) and np.all(np.isfinite(y_all))):
        raise ValueError(f"{name}: setpoints and velocities must be finite and of equal lengths")
    spread = float(np.std(u_all))
    if spread < min_excitation:
        raise NotExcitedError(f"axis {name} is not excited (setpoint standard deviation {spread:.3g} < "
                              f"{min_excitation:g}): nothing to identify")
    labels = [0] * len(u_segments) if groups is None else [int(g) for g in groups]
    if len(labels) != len(u_segments):
        raise ValueError("groups must give one label per segment")
    block = max(4, round(block_s / dt))
    members: dict[int, list[int]] = {}
    for i, g in enumerate(labels):
        members.setdefault(g, []).append(i)
    parts = []  # per group (one vehicle / log): its segments, its blocks, its folds
    for g, idx in members.items():
        us = [np.asarray(u_segments[i], float) for i in idx]
        ys = [np.asarray(y_segments[i], float) for i in idx]
        if np.std(np.concatenate(us)) < min_excitation:
            continue  # this log does not excite the axis: it says nothing about it
        blocks = split_blocks(us, ys, block_steps=block)
        if len(blocks) < 2:
            continue
        parts.append((g, _Segments(tuple(us), tuple(ys)), blocks, min(5, len(blocks))))
    if not parts:
        raise ValueError(f"{name}: too little data to hold any out (blocks of {block_s:g} s): fly longer")
    results, thetas = [], {}
    for order in range(1, max_order + 1):
        for delay in range(int(max_delay_steps) + 1):
            y_all, y_hat = [], []
            for g, whole, blocks, folds in parts:
                first = thetas.get((g, 1, delay))
                if first is None:
                    first = _first_order(whole, delay, dt)
                theta = first if order == 1 else _second_order(whole, delay, dt, first)
                thetas[(g, order, delay)] = theta
                y, yh = _cross_validated(blocks, folds, order, delay, theta, whole)
                y_all.append(y)
                y_hat.append(yh)
            results.append((order, delay, nrmse_fit_percent(np.concatenate(y_all), np.concatenate(y_hat))))
    # the simplest structure within the parsimony margin of the best held-out fit
    finite = [r for r in results if math.isfinite(r[2])]
    if not finite:
        raise NotExcitedError(f"axis {name}: the measured velocity does not vary: nothing to identify")
    best_fit = max(r[2] for r in finite)
    order, delay, fit = next(r for r in sorted(finite, key=lambda r: (r[0], r[1]))
                             if r[2] >= best_fit - parsimony_percent)
    group_thetas = {g: thetas[(g, order, delay)] for g, *_ in parts}
    group_covs = {g: _covariance(whole, group_thetas[g], order, delay) for g, whole, *_ in parts}
    theta = np.mean(list(group_thetas.values()), axis=0)
    in_sample = [whole.fit_percent(group_thetas[g], order, delay) for g, whole, *_ in parts]
    zeta, wn = damping_natural_frequency(theta, order, dt)
    return AxisFit(order, delay, theta, static_gain(theta, order), time_constant_s(theta, order, dt),
                   float(fit), float(np.mean(in_sample)), sum(w.samples for _, w, *_ in parts),
                   tuple((o, d, float(f)) for o, d, f in results), group_thetas, group_covs,
                   sum(group_covs.values()) / len(group_covs) ** 2, zeta, wn,
                   step_overshoot_percent(theta, order, dt))
