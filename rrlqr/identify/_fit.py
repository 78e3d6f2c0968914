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
into blocks of ``block_s`` seconds, the blocks are dealt into ``folds`` (up to 5), and each fold is simulated
(each block from its own measured initial velocity) by the candidate fitted on the other folds; the fit
percent is over all blocks, every sample predicted by a model that did not see it. A more complex candidate
wins only if it improves that fit by more than ``parsimony_percent``. The model returned is then fitted
on all the data. Segments from different vehicles (``groups``) are fitted separately, each with its own
coefficients, and scored together: pooling different vehicles into one fit would favour structures that
average them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import optimize, signal

__all__ = ["AxisFit", "NotExcitedError", "fit_axis", "fit_structure", "nrmse_fit_percent", "simulate",
           "static_gain", "time_constant_s"]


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


def _stable(theta: np.ndarray, order: int) -> bool:
    """Poles inside the unit circle and, for order 2, the zero too (the feedforward inverts the model)."""
    a, b = _split(theta, order)
    if not np.all(np.abs(np.roots(np.concatenate([[1.0], -a]))) < 1.0 - 1e-9):
        return False
    return order == 1 or abs(b[1]) < abs(b[0])


_PAST = 24  # samples of history kept before a block: bounds delay + order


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
        for i, pp in enumerate(past or ()):
            if pp is not None:
                up, yp = pp
                self.U_past[i, P - len(up):], self.Y_past[i, P - len(yp):] = up, yp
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
        a, b = _split(np.asarray(theta, dtype=float), order)
        num = np.concatenate([np.zeros(delay), b])
        den = np.concatenate([[1.0], -a])
        k = max(len(num), len(den)) - 1
        nx = max(len(num) - 1, 1)
        if nx > _PAST or order > _PAST:  # pragma: no cover - delays are bounded by the caller
            raise ValueError(f"delay {delay} is longer than the {_PAST} samples of history kept")
        # lfiltic is linear in the past outputs and inputs: one basis vector per past sample
        y0 = self.Y[:, 0]
        past_y = np.column_stack([y0, self.Y_past[:, ::-1]])[:, :order]  # w_{-1} = y_0, w_{-2} = y_{-1}, ...
        past_x = self.U_past[:, ::-1][:, :nx]  # u_{-1}, u_{-2}, ...
        zi = np.zeros((len(y0), k))
        for i in range(order):
            e = np.zeros(order)
            e[i] = 1.0
            zi += past_y[:, i:i + 1] * signal.lfiltic(num, den, y=e, x=np.zeros(nx))[:k]
        for j in range(nx):
            e = np.zeros(nx)
            e[j] = 1.0
            zi += past_x[:, j:j + 1] * signal.lfiltic(num, den, y=np.zeros(order), x=e)[:k]
        w = signal.lfilter(num, den, self.U[:, :-1], axis=1, zi=zi)[0]
        return np.concatenate([y0[:, None], w], axis=1)

    def residual(self, theta: np.ndarray, order: int, delay: int) -> np.ndarray:
        return self.simulate(theta, order, delay)[self.mask] - self.y_flat

    def fit_percent(self, theta: np.ndarray, order: int, delay: int) -> float:
        return nrmse_fit_percent(self.y_flat, self.y_flat + self.residual(theta, order, delay))

    @property
    def samples(self) -> int:
        return int(self.mask.sum())


def _first_order(seg: _Segments, delay: int, dt: float) -> np.ndarray:
    """Grid over the pole (gain in closed form for each), then a nonlinear refinement of (a1, b1)."""
    best, best_cost = None, math.inf
    for tau in np.geomspace(dt / 2, 20.0, 40):
        a = math.exp(-dt / tau)
        unit = seg.residual(np.array([a, 1.0 - a]), 1, delay) + seg.y_flat  # unit-gain response
        free = seg.residual(np.array([a, 0.0]), 1, delay) + seg.y_flat  # zero-input response
        y = seg.y_flat
        g = unit - free
        k = float(g @ (y - free) / (g @ g)) if g @ g > 0 else 0.0
        cost = float(np.sum((free + k * g - y) ** 2))
        if cost < best_cost:
            best, best_cost = np.array([a, k * (1.0 - a)]), cost
    assert best is not None
    return _refine(seg, best, 1, delay)


def _refine(seg: _Segments, theta0: np.ndarray, order: int, delay: int) -> np.ndarray:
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
    """Start from the first-order fit with a second, faster pole; refine all four coefficients."""
    a = float(first[0])
    best, best_cost = None, math.inf
    for ratio in (0.3, 0.7):
        p2 = a * ratio
        den_a = np.array([a + p2, -a * p2])
        # numerator split so that the static gain matches the first-order fit
        k = static_gain(first, 1) * (1.0 - den_a.sum())
        for split in (1.0,):
            theta0 = np.concatenate([den_a, [k * split, k * (1.0 - split)]])
            theta = _refine(seg, theta0, 2, delay)
            if not _stable(theta, 2):
                continue
            cost = float(np.sum(seg.residual(theta, 2, delay) ** 2))
            if cost < best_cost:
                best, best_cost = theta, cost
    return best if best is not None else np.concatenate([[a, 0.0], [first[1], 0.0]])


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

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {"order": self.order, "delay_steps": self.delay_steps, "theta": [float(v) for v in self.theta],
                "gain": self.gain, "time_constant_s": self.time_constant_s, "fit_percent": self.fit_percent,
                "train_fit_percent": self.train_fit_percent, "samples": self.samples}


def split_blocks(u_segments: list[np.ndarray], y_segments: list[np.ndarray], *,
                 block_steps: int) -> list[Any]:
    """Cut segments into blocks of ``block_steps`` samples (a short tail joins the last block).

    Each block carries the samples before it (up to the history the simulation needs), so that a block
    in the middle of a motion is simulated from the state it really starts in.
    """
    blocks = []
    for u, y in zip(u_segments, y_segments, strict=True):
        for start in range(0, len(u), block_steps):
            stop = start + block_steps
            if len(u) - stop < block_steps // 2:
                stop = len(u)
            if stop - start >= 2:
                lo = max(0, start - _PAST)
                past = (np.asarray(u[lo:start], float), np.asarray(y[lo:start], float)) if start else None
                blocks.append((np.asarray(u[start:stop], float), np.asarray(y[start:stop], float), past))
            if stop == len(u):
                break
    return blocks


def _cross_validated(blocks: list[Any], folds: int, order: int, delay: int,
                     start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every block (measured, simulated) by the model fitted (from ``start``) on the other folds' blocks."""
    y_all, y_hat = [], []
    for f in range(folds):
        train = [b for i, b in enumerate(blocks) if i % folds != f]
        test = [b for i, b in enumerate(blocks) if i % folds == f]
        seg = _Segments(tuple(b[0] for b in train), tuple(b[1] for b in train), tuple(b[2] for b in train))
        theta = _refine(seg, start, order, delay)
        held = _Segments(tuple(b[0] for b in test), tuple(b[1] for b in test), tuple(b[2] for b in test))
        y_all.append(held.y_flat)
        y_hat.append(held.simulate(theta, order, delay)[held.mask])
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
    if not 0 <= int(max_delay_steps) <= _PAST - 3:
        raise ValueError(f"max_delay_steps must be in [0, {_PAST - 3}], got {max_delay_steps}")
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
                y, yh = _cross_validated(blocks, folds, order, delay, theta)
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
    theta = np.mean(list(group_thetas.values()), axis=0)
    in_sample = [whole.fit_percent(group_thetas[g], order, delay) for g, whole, *_ in parts]
    return AxisFit(order, delay, theta, static_gain(theta, order), time_constant_s(theta, order, dt),
                   float(fit), float(np.mean(in_sample)), sum(w.samples for _, w, *_ in parts),
                   tuple((o, d, float(f)) for o, d, f in results), group_thetas)
