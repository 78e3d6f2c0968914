"""Margins of a gain over the polytope: what the model leaves out, measured on the model.

A gain that is Schur stable on every vertex can still be useless on a vehicle: the model knows its delay
and its bandwidth exactly, the vehicle does not have them. Three classical margins, each evaluated on every
vertex and a sampling of the simplex (the worst case is reported):

* **Gain margin** ``[k_low, k_high]``: the closed loop ``F(alpha) + k G(alpha) K`` stays Schur stable for
  every factor ``k`` in that interval (the input gain scaled on all inputs at once). ``gain_margin`` is the
  symmetric factor ``min(k_high, 1 / k_low)``: the vehicle may respond that many times stronger or weaker.
* **Delay margin** ``d``: with ``d'`` extra control periods between the setpoint and the model's input
  (``x_{k+1} = F x_k + G u_{k-d'}``, ``u = K x``) the loop stays stable for every ``d' <= d``. Derivative-like
  use of the velocity history (large opposite gains on consecutive samples) shows up here as a small ``d``.
* **Sensitivity peaks** at the input, over the frequency grid up to Nyquist: ``S(z) = I + K (zI - A_cl)^-1
  G`` (the loop broken at the input, ``L = -K (zI - F)^-1 G``, ``S = (I + L)^-1``) and the complementary
  ``T = I - S``. ``1 / ||T||_inf`` is the size of the multiplicative input uncertainty (an unmodelled mode,
  a lag, a resonance) the loop is guaranteed to survive at a vertex; ``||S||_inf = Ms`` gives the disk
  bounds ``gain in [Ms / (Ms + 1), Ms / (Ms - 1)]`` and ``phase >= 2 asin(1 / (2 Ms))``.

:func:`stability_margins` computes them; :class:`MarginRequirements` holds the defaults every tool applies
before a gain may fly (gain margin >= 2, delay margin >= 2 control periods); :func:`require_margins`
raises :class:`UnsafeGainError` with one line naming what fails.

>>> from rrlqr import design, vehicles
>>> v = vehicles.px4()
>>> K = design(v.model, v.weights, form=v.form, mu=v.mu, method="doubling").K
>>> m = stability_margins(v.model, K)
>>> m.stable, m.gain_margin >= 2, m.delay_margin_steps >= 2
(True, True, True)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._model import PolytopicModel
from ._stability import radii, simplex_samples
from ._validation import as_matrix

__all__ = ["DEFAULT_REQUIREMENTS", "TUNING_DELAY_S", "MarginRequirements", "StabilityMargins",
           "UnsafeGainError", "feedback_warnings", "position_gains", "require_margins", "stability_margins",
           "tuning_requirements"]


class UnsafeGainError(ValueError):
    """A gain that is not Schur stable over the polytope, or is below the required margins."""


@dataclass(frozen=True)
class MarginRequirements:
    """What a gain must show before it may fly.

    Attributes
    ----------
    gain_margin : float
        Smallest symmetric gain margin (factor, >= 1): stable for input gains in ``[1/g, g]``.
    delay_margin_steps : int
        Smallest delay margin, extra control periods.
    sensitivity_peak : float or None
        Largest input sensitivity peak ``||S||_inf`` allowed (``None``: not required, only reported).
    """

    gain_margin: float = 2.0
    delay_margin_steps: int = 2
    sensitivity_peak: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gain_margin) and self.gain_margin >= 1.0):
            raise ValueError(f"gain_margin must be a factor >= 1, got {self.gain_margin}")
        if int(self.delay_margin_steps) != self.delay_margin_steps or self.delay_margin_steps < 0:
            raise ValueError(f"delay_margin_steps must be a whole number >= 0, got {self.delay_margin_steps}")
        if self.sensitivity_peak is not None and not self.sensitivity_peak >= 1.0:
            raise ValueError(f"sensitivity_peak must be >= 1, got {self.sensitivity_peak}")


#: The margins ``offboard fly``, ``offboard excite`` and ``rrlqr design`` require by default: the floor below
#: which a gain may not fly.
DEFAULT_REQUIREMENTS = MarginRequirements()

#: The delay margin the tuner aims for by default, s. The floor (two control periods) refuses what must not
#: fly; a tuner held only to it reaches the gains the model survives and a vehicle may not (a linear model
#: knows its delay exactly): on the mock's multirotor, the ``px4`` model tuned to a 2-period margin chose a
#: position gain of 116 1/s and aborted saturated, 5 periods (33 1/s) diverged, 10 periods (14 1/s) flew
#: the 8 but diverged on a loaded machine whose lockstep vehicle stepped on while the controller was
#: descheduled; 15 periods (8 1/s) flies both. 0.15 s is of the order of an autopilot's attitude and motor
#: lag plus a link's latency and a companion computer's scheduling, which a velocity-loop model leaves out.
TUNING_DELAY_S = 0.15


def tuning_requirements(dt: float, *, gain_margin: float = 2.0,
                        delay_s: float = TUNING_DELAY_S) -> MarginRequirements:
    """The requirements the tuner applies by default at control period ``dt`` (s).

    Gain margin ``gain_margin`` and a delay margin of ``delay_s`` seconds, in whole periods
    (``ceil(delay_s / dt)``, at least :data:`DEFAULT_REQUIREMENTS`'s).
    """
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt must be a positive number, got {dt}")
    steps = max(DEFAULT_REQUIREMENTS.delay_margin_steps, math.ceil(delay_s / dt - 1e-9))
    return MarginRequirements(gain_margin=gain_margin, delay_margin_steps=steps)


@dataclass(frozen=True, eq=False)
class StabilityMargins:
    """Margins of one gain over one polytope (worst case over vertices and simplex samples).

    Attributes
    ----------
    spectral_radius : float
        Largest closed-loop ``|eigenvalue|`` (``< 1`` is Schur stable).
    worst_alpha : (V,) ndarray
        The simplex point with that radius.
    gain_margin_low, gain_margin_high : float
        Stable for every input-gain factor in ``[low, high]`` (``low = 0`` when the loop is stable down to
        no feedback at all, ``low = 1 / max_gain`` and ``high = max_gain`` when no instability was found
        down or up to the search bounds: the margin is then at least that). Both ``nan`` when the loop is
        not stable at factor 1.
    delay_margin_steps : int
        Extra control periods of delay tolerated (``-1``: not stable without extra delay; ``max_delay_steps``
        when none up to it destabilizes: a lower bound).
    max_delay_steps : int
        Largest extra delay checked.
    sensitivity_peak : float
        ``||S||_inf`` at the input, largest singular value over the frequency grid, worst point.
    complementary_peak : float
        ``||T||_inf``; the loop survives any multiplicative input perturbation smaller than its inverse.
    dt : float
        Control period, s (the delay margin in seconds is ``delay_margin_steps * dt``).
    max_gain : float
        Largest gain factor checked.
    """

    spectral_radius: float
    worst_alpha: np.ndarray
    gain_margin_low: float
    gain_margin_high: float
    delay_margin_steps: int
    max_delay_steps: int
    sensitivity_peak: float
    complementary_peak: float
    dt: float
    max_gain: float
    labels: Sequence[str] = field(default=(), repr=False)

    @property
    def stable(self) -> bool:
        """Schur stable at every point checked."""
        return self.spectral_radius < 1.0

    @property
    def gain_margin(self) -> float:
        """Symmetric factor ``min(high, 1 / low)`` (0 when unstable)."""
        if not self.stable:
            return 0.0
        inv_low = math.inf if self.gain_margin_low <= 0 else 1.0 / self.gain_margin_low
        return float(min(self.gain_margin_high, inv_low))

    @property
    def worst_point(self) -> str:
        """The worst simplex point in words: ``vertex i`` (1-based, as the model file's ``F`` list) or the
        weights."""
        a = np.asarray(self.worst_alpha)
        i = int(np.argmax(a))
        if a.size == 1:
            return "the nominal model (V = 1)"
        if a[i] > 1.0 - 1e-12:
            return f"vertex {i + 1} of {a.size}"
        return "alpha = (" + ", ".join(f"{v:.2f}" for v in a) + ")"

    def failures(self, requirements: MarginRequirements = DEFAULT_REQUIREMENTS) -> list[str]:
        """What fails against ``requirements``, one phrase each (empty when the gain may fly)."""
        if not self.stable:
            return [f"closed loop not Schur stable: spectral radius {self.spectral_radius:.4f} at "
                    f"{self.worst_point}"]
        out = []
        if self.gain_margin < requirements.gain_margin:
            out.append(f"gain margin {self.gain_margin:.2f} below {requirements.gain_margin:g} (stable for "
                       f"input gains {self.gain_margin_low:.2f} to {self.gain_margin_high:.2f} only)")
        if self.delay_margin_steps < requirements.delay_margin_steps:
            need = requirements.delay_margin_steps
            out.append(f"delay margin {max(self.delay_margin_steps, 0)} control period(s) below {need} "
                       f"({need * self.dt * 1e3:g} ms): the gain leans on the model's timing "
                       "(derivative-like use of the history)")
        peak = requirements.sensitivity_peak
        if peak is not None and self.sensitivity_peak > peak:
            out.append(f"sensitivity peak {self.sensitivity_peak:.2f} above {peak:g}")
        return out

    def describe(self) -> str:
        """One line: radius, gain margin, delay margin, sensitivity peaks."""
        if not self.stable:
            return (f"spectral radius {self.spectral_radius:.4f} at {self.worst_point}: NOT stable "
                    "over the polytope")
        hi = f"{self.gain_margin_high:.2f}" + ("+" if self.gain_margin_high >= self.max_gain else "")
        at_bound = 0 < self.gain_margin_low <= 1.0 / self.max_gain + 1e-12
        lo = ("<=" if at_bound else "") + f"{self.gain_margin_low:.2f}"
        gm = f"{self.gain_margin:.2f}" + ("+" if self.gain_margin >= self.max_gain else "")
        dm = self.delay_margin_steps
        dms = f"{dm}{'+' if dm >= self.max_delay_steps else ''}"
        ms = max(dm, 0) * self.dt * 1e3
        return (f"spectral radius {self.spectral_radius:.4f} (worst at {self.worst_point}); gain margin "
                f"{gm} (input gain {lo} to {hi}); delay margin {dms} period(s) ({ms:.0f} ms); sensitivity "
                f"peak {self.sensitivity_peak:.2f}, complementary {self.complementary_peak:.2f}")

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly record (the ``margins`` section of a gain file)."""
        return {"spectral_radius": self.spectral_radius, "worst_alpha": [float(v) for v in self.worst_alpha],
                "stable": self.stable, "gain_margin": self.gain_margin,
                "gain_margin_low": self.gain_margin_low, "gain_margin_high": self.gain_margin_high,
                "delay_margin_steps": self.delay_margin_steps,
                "delay_margin_s": max(self.delay_margin_steps, 0) * self.dt,
                "max_delay_steps": self.max_delay_steps, "sensitivity_peak": self.sensitivity_peak,
                "complementary_peak": self.complementary_peak, "max_gain": self.max_gain}


def _radius(A: np.ndarray) -> float:
    return float(radii(A).max()) if A.size else 0.0


def _delayed_loops(Fa: np.ndarray, Ga: np.ndarray, K: np.ndarray, d: int) -> np.ndarray:
    """Closed loops with ``d`` extra periods of input delay, shape ``(..., n + d m, n + d m)``.

    State ``z = [x_k; u_{k-1}; ...; u_{k-d}]``, ``u_k = K x_k``, ``x_{k+1} = F x_k + G u_{k-d}``.
    ``Fa (..., n, n)``, ``Ga (..., n, m)`` and ``K (..., m, n)`` broadcast over their leading dimensions.
    """
    n, m = Fa.shape[-1], K.shape[-2]
    lead = np.broadcast_shapes(Fa.shape[:-2], Ga.shape[:-2], K.shape[:-2])
    N = n + d * m
    A = np.zeros((*lead, N, N))
    A[..., :n, :n] = Fa
    A[..., :n, n + (d - 1) * m:] = Ga
    A[..., n:n + m, :n] = K
    for j in range(1, d):
        A[..., n + j * m:n + (j + 1) * m, n + (j - 1) * m:n + j * m] = np.eye(m)
    return A


def stability_margins(model: PolytopicModel, K: Any, *, points: int = 201, alpha: np.ndarray | None = None,
                      max_gain: float = 10.0, max_delay_steps: int = 5, frequencies: int = 128,
                      tol: float = 1e-3) -> StabilityMargins:
    """Spectral radius, gain margin, delay margin and sensitivity peaks of ``u = K x`` over the polytope.

    Parameters
    ----------
    model : PolytopicModel
    K : (m, n) array_like
        State feedback, ``u = K x``.
    points : int
        Simplex sampling density (:func:`rrlqr.simplex_samples`) when ``alpha`` is not given.
    alpha : (P, V) array_like, optional
        Explicit simplex points (e.g. only the vertices, for a fast screen).
    max_gain : float
        Largest input-gain factor searched (the reported high margin saturates there).
    max_delay_steps : int
        Largest extra delay checked, control periods.
    frequencies : int
        Points of the frequency grid in ``(0, pi / dt]`` (log-spaced, plus 0 and Nyquist).
    tol : float
        Relative tolerance of the gain-margin bisection.

    Returns
    -------
    StabilityMargins
    """
    K = as_matrix("K", K, shape=(model.m, model.n))
    a = simplex_samples(model.V, points) if alpha is None else np.asarray(alpha, dtype=float)
    Fa, Ga = model.matrices(a)
    GK = Ga @ K
    rad = radii(Fa + GK)
    worst = int(np.argmax(rad))
    radius = float(rad[worst])
    dt = float(model.dt)
    nan = float("nan")
    if not radius < 1.0:
        return StabilityMargins(radius, a[worst].copy(), nan, nan, -1, int(max_delay_steps), math.inf,
                                math.inf, dt, float(max_gain))

    def stable_at(k: float) -> bool:
        return bool(radii(Fa + k * GK).max() < 1.0)

    def edge(inside: float, outside: float) -> float:
        # bisection (geometric when both are positive) between a stable and an unstable factor
        while abs(outside - inside) > tol * max(abs(inside), 1e-3):
            mid = math.sqrt(inside * outside) if inside > 0 and outside > 0 else 0.5 * (inside + outside)
            if stable_at(mid):
                inside = mid
            else:
                outside = mid
        return inside

    # upper: scan geometric factors above 1, bisect inside the first unstable one
    high = float(max_gain)
    prev = 1.0
    for k in np.geomspace(1.0, max_gain, 13)[1:]:
        if not stable_at(float(k)):
            high = edge(prev, float(k))
            break
        prev = float(k)
    low = 0.0
    prev = 1.0
    for k in np.geomspace(1.0, 1.0 / max_gain, 13)[1:]:
        if not stable_at(float(k)):
            low = edge(prev, float(k))
            break
        prev = float(k)
    else:
        low = 0.0 if stable_at(0.0) else 1.0 / max_gain
    # delay margin
    delay = int(max_delay_steps)
    for d in range(1, int(max_delay_steps) + 1):
        A = _delayed_loops(Fa, Ga, K, d)
        if not radii(A).max() < 1.0:
            delay = d - 1
            break
    # sensitivity at the input: S = I + K (zI - Acl)^-1 G, T = I - S
    Acl = Fa + GK
    n, m = model.n, model.m
    w = np.concatenate([[0.0], np.geomspace(1e-3, math.pi, max(int(frequencies), 2))])
    z = np.exp(1j * w)
    M = z[None, :, None, None] * np.eye(n) - Acl[:, None, :, :]  # (P, W, n, n)
    X = np.linalg.solve(M, np.broadcast_to(Ga[:, None, :, :], (len(a), len(w), n, m)).astype(complex))
    T = -(K @ X)  # (P, W, m, m)
    S = np.eye(m) - T

    def peak(M: np.ndarray) -> float:  # largest singular value: sqrt of the top eigenvalue of M^H M
        return float(np.sqrt(max(np.linalg.eigvalsh(np.conj(np.swapaxes(M, -1, -2)) @ M)[..., -1].max(),
                                 0.0)))

    s_peak, t_peak = peak(S), peak(T)
    return StabilityMargins(radius, a[worst].copy(), float(low), float(high), delay, int(max_delay_steps),
                            s_peak, t_peak, dt, float(max_gain))


def search_bounds(requirements: MarginRequirements, *, max_delay_steps: int = 5,
                  max_gain: float = 10.0) -> dict[str, Any]:
    """``max_delay_steps`` and ``max_gain`` for :func:`stability_margins` that reach at least
    ``requirements`` (a margin is never refused because its search stopped short)."""
    return {"max_delay_steps": max(int(max_delay_steps), int(requirements.delay_margin_steps)),
            "max_gain": max(float(max_gain), float(requirements.gain_margin))}


def require_margins(model: PolytopicModel, K: Any, requirements: MarginRequirements = DEFAULT_REQUIREMENTS,
                    *, what: str = "the gain", **kwargs: Any) -> StabilityMargins:
    """:func:`stability_margins`, raising :class:`UnsafeGainError` (one line) when a requirement fails.

    Parameters
    ----------
    model, K
        As for :func:`stability_margins`.
    requirements : MarginRequirements
    what : str
        How the message names the gain.
    **kwargs
        Passed to :func:`stability_margins` (its delay and gain searches reach at least the requirement).
    """
    kwargs.update(search_bounds(requirements, **{k: kwargs[k] for k in ("max_delay_steps", "max_gain")
                                                 if k in kwargs}))
    margins = stability_margins(model, K, **kwargs)
    failed = margins.failures(requirements)
    if failed:
        raise UnsafeGainError(f"{what} may not fly: " + "; ".join(failed))
    return margins


def position_gains(K: Any, states: Sequence[str], inputs: Sequence[str]) -> dict[str, float]:
    """Position feedback per axis, 1/s: ``-dK`` of each axis's setpoint on its own position error.

    Parameters
    ----------
    K : (m, n) array_like
        Gain ``u = K x`` with ``x = s - s_ref``.
    states, inputs : sequences of str
        The layout's names (:mod:`rrlqr._layout`): inputs ``sp_AXIS``, positions ``north``, ``east``,
        ``down``, ``yaw``.

    Returns
    -------
    dict of str to float
        ``{axis: gain}`` for every input whose axis has its position among the states.
    """
    from ._layout import POSITION_OF

    K = np.asarray(K, dtype=float)
    out = {}
    for i, name in enumerate(inputs):
        axis = name[3:] if name.startswith("sp_") else name
        pos = POSITION_OF.get(axis)
        if pos in states:
            out[axis] = float(-K[i, list(states).index(pos)])
    return out


def feedback_warnings(model: PolytopicModel, weights: Any, K: Any, states: Sequence[str],
                      inputs: Sequence[str], *, mu: float | None = None, ratio: float = 0.5) -> list[str]:
    """Warnings about a gain whose position feedback is much weaker than the nominal LQR's.

    With an uncertain input gain, a large penalty ``mu`` against ``Q`` makes every vertex predict the same
    next state, which ties ``u`` to the present velocity and removes the position feedback; nothing else
    would say so (the closed loop stays Schur stable, the feed-forward carries the flight).

    Parameters
    ----------
    model : PolytopicModel
    weights : Weights
        The weights the gain was designed with (the LQR is designed on the nominal model with them).
    K : (m, n) array_like
    states, inputs : sequences of str
        Layout names (:func:`position_gains`).
    mu : float, optional
        The design's penalty, named in the message.
    ratio : float
        Warn when an axis's position gain is below ``ratio`` times the LQR's.

    Returns
    -------
    list of str
        One line per weak axis (empty when none).
    """
    from ._riccati import ConvergenceError, nominal_lqr

    try:
        K_lqr = nominal_lqr(model, weights)
    except ConvergenceError:
        return []
    mine = position_gains(K, states, inputs)
    ref = position_gains(K_lqr, states, inputs)
    out = []
    for axis, g in mine.items():
        r = ref.get(axis, 0.0)
        if r > 0 and g < ratio * r:
            why = (f"the penalty mu = {mu:g} is large against Q" if mu is not None and mu > 1.0
                   else "the design trades the position feedback for robustness")
            out.append(f"position feedback on {axis} is {g:.2f} 1/s against the nominal LQR's {r:.2f} 1/s "
                       f"with the same weights: {why} (with an uncertain input gain a large mu ties u to the "
                       "present velocity); lower mu or choose the knobs with rrlqr tune")
    return out
