"""The recursive regulator online: identify the velocity loop while it flies, re-design the gain on the
current polytope, and switch to it only when it is safe.

The paper's case for the recursive form (Bueno, Rocha and Terra, IEEE Access 2021, Section V) is that one
step is cheap enough to run beside the loop. This module is the pure half of that (no clock, no I/O): the
flight half, which feeds it each control period and keeps the design off the control path, is
:mod:`offboard.flight._online`.

1. :class:`RecursiveEstimator`: per axis of a vehicle model, the coefficients of its velocity loop (the
   structure :func:`rrlqr.identify.identify` chose: order 1 or 2, delay ``d`` steps)::

       v_{k+1} = a1 v_k [+ a2 v_{k-1}] + b1 u_{k-d} [+ b2 u_{k-d-1}] + c

   by recursive least squares with exponential forgetting ``lambda`` (memory ``1 / (1 - lambda)``
   periods), started from the model's own coefficients. The offset ``c`` (m/s per period) takes up what the
   setpoint does not explain and changes slowly: the climb of a vehicle that lost weight while its
   autopilot's integrator catches up, a steady wind's drag; without it such a disturbance would be read as
   a change of the loop's gain. It is estimated with the coefficients and left out of the polytope (it is a
   disturbance, not a property of the loop). The **excitation guard**: an axis is updated only
   while its setpoint's standard deviation over the last ``excitation_window_s`` is at least
   ``min_excitation`` (m/s or rad/s). A setpoint that carries no information (hover, a constant speed)
   then neither moves the estimate nor inflates its covariance (no forgetting without data: the classic
   covariance wind-up of RLS). An innovation beyond ``outlier_sd`` standard deviations is skipped too.
   The covariance of an estimate is ``sigma^2 P / (1 + lambda)`` (``sigma^2`` the running variance of the
   one-step prediction error; the factor is that of exponentially weighted least squares with a stationary
   regressor), which is the prior's at the start.
2. :class:`OnlineDesigner`: from the current estimates and their covariances, the polytope of their
   ``confidence`` region (:func:`rrlqr.identify.confidence_polytope`: one estimate per axis, under the
   vertex cap), the model with the vehicle's own states and the coefficients written in
   (:func:`with_coefficients`), the infinite-horizon gain of the vehicle's design settings (its form,
   ``mu``, ``beta`` and weights: the knobs it was tuned with) by doubling, and the **safe switch**: the new
   gain's change from the applied one is bounded (``max_change``, relative, Frobenius norm; a larger change
   moves that far along the way), and the gain reached and the blend points between the applied gain and
   it (``blend_checks``) must all be Schur stable with the margins (:func:`rrlqr.require_margins`) on the
   current polytope. Otherwise the proposal is refused with the reason and the applied gain stays.
3. :class:`GainBlend`: the applied gain moves linearly to an accepted one over ``blend_s``.

Units: ``dt`` and times in s; velocities m/s, yaw rates rad/s; gains ``K (m, n)`` as
:class:`rrlqr.vehicles.VehicleModel` uses them (``u = u_ff + K x``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._margins import (
    DEFAULT_REQUIREMENTS,
    MarginRequirements,
    StabilityMargins,
    UnsafeGainError,
    require_margins,
)
from ._model import PolytopicModel
from ._riccati import ConvergenceError, design
from .identify._polytope import confidence_polytope
from .identify._realize import AxisStructure

__all__ = ["GainBlend", "OnlineDesigner", "OnlineSettings", "Proposal", "RecursiveEstimator",
           "axis_structures", "coefficients_of", "with_coefficients"]


@dataclass(frozen=True)
class OnlineSettings:
    """The knobs of online regulation (all have defaults a 100 Hz multirotor flies with).

    Attributes
    ----------
    forgetting : float
        RLS forgetting factor per control period, in (0, 1]; memory ``1 / (1 - forgetting)`` periods
        (default 0.997: 3.3 s at 100 Hz).
    min_excitation : float
        Least standard deviation of an axis's setpoint over ``excitation_window_s`` for that axis to be
        updated, m/s (rad/s for yaw).
    excitation_window_s : float
        Window of the excitation guard, s.
    outlier_sd : float
        Innovations beyond this many standard deviations are not used.
    noise_sd : float
        The prior's standard deviation of the one-step velocity prediction error, m/s.
    offset_sd : float
        The prior's standard deviation of each axis's offset (module documentation), m/s per period.
    confidence : float
        Per-axis probability that the polytope covers the current coefficients.
    max_vertices : int
        Vertex cap of the current polytope (outer approximation beyond it).
    redesign_every_s : float
        Time between proposals while tracking, s.
    blend_s : float
        Time over which the applied gain moves to an accepted one, s.
    max_change : float
        Largest relative change ``||K_new - K|| / ||K||`` (Frobenius) of one switch.
    blend_checks : tuple of float
        Points ``s`` of the blend ``K + s (K_new - K)`` checked besides ``s = 1``.
    margin_points : int
        Simplex sampling density of the margin check (:func:`rrlqr.stability_margins`).
    """

    forgetting: float = 0.997
    min_excitation: float = 0.05
    excitation_window_s: float = 1.0
    outlier_sd: float = 6.0
    noise_sd: float = 0.02
    offset_sd: float = 0.01
    confidence: float = 0.95
    max_vertices: int = 16
    redesign_every_s: float = 1.0
    blend_s: float = 0.5
    max_change: float = 0.5
    blend_checks: tuple[float, ...] = (0.5,)
    margin_points: int = 41

    def __post_init__(self) -> None:
        if not 0.0 < self.forgetting <= 1.0:
            raise ValueError(f"forgetting must be in (0, 1], got {self.forgetting!r}")
        if not 0.0 < self.confidence < 1.0:
            raise ValueError(f"confidence must be in (0, 1), got {self.confidence!r}")
        for name in ("min_excitation", "excitation_window_s", "outlier_sd", "noise_sd", "offset_sd",
                     "redesign_every_s",
                     "blend_s", "max_change"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not all(0.0 < s < 1.0 for s in self.blend_checks):
            raise ValueError("blend_checks must lie in (0, 1)")
        if int(self.max_vertices) < 2:
            raise ValueError("max_vertices must be at least 2")


# -- the model's coefficients -------------------------------------------------------------------------------
def axis_structures(layout: Any) -> list[AxisStructure]:
    """Order and delay of each input axis of a layout (:class:`rrlqr.vehicles.VehicleModel`'s), in input
    order: order 2 when the axis has ``AXIS[-1]``, the delay from its setpoint history
    (:meth:`rrlqr.identify.AxisStructure.history_states` is the inverse)."""
    out = []
    for a in layout.axes:
        order = 2 if f"{a}[-1]" in layout.states else 1
        lags = [p.lag for p in layout.parsed if p.kind == "setpoint" and p.axis == a]
        delay = (max(lags) + 1 - order) if lags else 0
        out.append(AxisStructure(a, order, max(delay, 0)))
    return out


def _entries(st: AxisStructure, j: int, layout: Any) -> list[tuple[str, int, int]]:
    """Where each coefficient of axis ``st`` (input ``j``) sits: ``("F" | "G", row, column)``."""
    v = layout.index(st.axis)
    where = [("F", v, v)]
    if st.order == 2:
        where.append(("F", v, layout.index(f"{st.axis}[-1]")))
    for jb in range(st.order):
        lag = st.delay_steps + jb
        where.append(("G", v, j) if lag == 0 else ("F", v, layout.index(f"sp_{st.axis}[-{lag}]")))
    return where


def coefficients_of(F: np.ndarray, G: np.ndarray, structures: list[AxisStructure],
                    layout: Any) -> list[np.ndarray]:
    """Per axis, ``theta = [a1, (a2), b1, (b2)]`` read from ``F (n, n)``, ``G (n, m)``."""
    mats = {"F": np.asarray(F, dtype=float), "G": np.asarray(G, dtype=float)}
    return [np.array([mats[k][r, c] for k, r, c in _entries(st, j, layout)])
            for j, st in enumerate(structures)]


def with_coefficients(F: np.ndarray, G: np.ndarray, structures: list[AxisStructure], layout: Any,
                      thetas: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Copies of ``F (n, n)``, ``G (n, m)`` with each axis's coefficients ``thetas[j]`` written in (every
    other entry, positions and shift registers, kept)."""
    mats = {"F": np.array(F, dtype=float), "G": np.array(G, dtype=float)}
    for j, (st, th) in enumerate(zip(structures, thetas, strict=True)):
        for (k, r, c), value in zip(_entries(st, j, layout), th, strict=True):
            mats[k][r, c] = value
    return mats["F"], mats["G"]


def _prior_covariance(model: PolytopicModel, structures: list[AxisStructure], layout: Any,
                      theta0: list[np.ndarray], share: float = 0.95) -> list[np.ndarray]:
    """Per axis, a covariance whose region at ``share`` roughly spans the model's own vertices: the
    vertices' second moment about the nominal, divided by the squared half-width factor of a Gaussian at
    ``share`` (about 2), plus a 1 % floor on each coefficient."""
    h2 = 4.0
    out = []
    for j, th0 in enumerate(theta0):
        dev = np.array([coefficients_of(model.F0 + Fi, model.G0 + Gi, structures, layout)[j] - th0
                        for Fi, Gi in zip(model.F, model.G, strict=True)])
        C = dev.T @ dev / max(len(dev), 1) / h2
        out.append(C + np.diag((0.01 * np.maximum(np.abs(th0), 1e-3)) ** 2))
    return out


# -- recursive identification -------------------------------------------------------------------------------
class RecursiveEstimator:
    """Recursive least squares with forgetting and an excitation guard, one velocity loop per axis.

    Parameters
    ----------
    structures : list of AxisStructure
        Per input axis, its order and delay (:func:`axis_structures`).
    theta0 : list of ndarray
        Per axis, the starting coefficients (``2 order``).
    covariance0 : list of ndarray
        Per axis, their covariance (the prior).
    dt : float
        Control period, s.
    settings : OnlineSettings, optional

    Use
    ---
    Call :meth:`update` once per control period with the measured velocities of the axes and the setpoints
    sent on them in the period before (what the vehicle flew since the last sample).
    """

    def __init__(self, structures: list[AxisStructure], theta0: list[np.ndarray],
                 covariance0: list[np.ndarray], *, dt: float, settings: OnlineSettings | None = None) -> None:
        self.settings = s = settings or OnlineSettings()
        self.structures = list(structures)
        A = len(structures)
        # per axis up to 4 coefficients (padded with zeros that stay zero) and, last, the offset
        self._P = np.zeros((A, 5, 5))
        self._theta = np.zeros((A, 5))
        lam = s.forgetting
        for a, (st, th, C) in enumerate(zip(structures, theta0, covariance0, strict=True)):
            k = st.n_coefficients
            th = np.asarray(th, dtype=float)
            C = np.asarray(C, dtype=float)
            if th.shape != (k,) or C.shape != (k, k) or not np.all(np.isfinite(np.r_[th, C.ravel()])):
                raise ValueError(f"axis {st.axis}: theta0 must be {k} and covariance0 ({k}, {k}) finite "
                                 "numbers")
            self._theta[a, :k] = th
            self._P[a, :k, :k] = 0.5 * (C + C.T) * (1.0 + lam) / s.noise_sd ** 2
            self._P[a, 4, 4] = s.offset_sd ** 2 * (1.0 + lam) / s.noise_sd ** 2
        self._var = np.full(A, s.noise_sd ** 2)
        self.dt = float(dt)
        # histories, newest last: velocities (3 samples) and setpoints (enough for the longest delay); the
        # regressor of each axis is one gather from them (padding entries read a zero)
        depth = max((st.delay_steps + st.order for st in structures), default=1) + 1
        self._vh = np.zeros((3, A))
        self._uh = np.zeros((depth, A))
        zero, one = 3 * A + depth * A, 3 * A + depth * A + 1
        idx = np.full((A, 5), zero, dtype=int)
        idx[:, 4] = one
        for a, st in enumerate(structures):
            idx[a, 0] = 1 * A + a                              # v_{k-1}: second newest velocity
            c = 1
            if st.order == 2:
                idx[a, 1] = 0 * A + a                          # v_{k-2}
                c = 2
            for jb in range(st.order):                         # u_{k-1-d-jb}: the setpoint jb + d before
                idx[a, c + jb] = 3 * A + (depth - 1 - st.delay_steps - jb) * A + a
        self._gather = idx
        self._needed = depth
        self._window = max(2, round(s.excitation_window_s / self.dt))
        self._ring = np.zeros((self._window, A))
        self._filled = 0
        self._pos = 0
        self._sum = np.zeros(A)
        self._sumsq = np.zeros(A)
        self.updates = np.zeros(A, dtype=int)
        self.skipped = np.zeros(A, dtype=int)
        self.excited = np.zeros(A, dtype=bool)
        self.samples = 0

    def update(self, velocity: np.ndarray, previous_setpoint: np.ndarray) -> None:
        """One control period: ``velocity (A,)`` measured now, ``previous_setpoint (A,)`` the setpoints sent
        one period before (m/s, rad/s; axes in the estimator's order). Non-finite values are ignored."""
        v = np.asarray(velocity, dtype=float)
        u = np.asarray(previous_setpoint, dtype=float)
        if not math.isfinite(float(v @ v) + float(u @ u)):
            return
        self.samples += 1
        self._vh[:-1] = self._vh[1:]
        self._vh[-1] = v
        self._uh[:-1] = self._uh[1:]
        self._uh[-1] = u
        # the excitation guard: the setpoint's standard deviation over the window, kept as running sums
        old = self._ring[self._pos].copy()
        self._ring[self._pos] = u
        self._pos = (self._pos + 1) % self._window
        if self._filled < self._window:
            self._filled += 1
        else:
            self._sum -= old
            self._sumsq -= old * old
        self._sum += u
        self._sumsq += u * u
        n = self._filled
        self.excited = (n >= self._window) & (self._sumsq / n - (self._sum / n) ** 2
                                              >= self.settings.min_excitation ** 2)
        if self.samples < self._needed or not self.excited.any():
            return
        phi = np.concatenate([self._vh.ravel(), self._uh.ravel(), [0.0, 1.0]])[self._gather]
        lam = self.settings.forgetting
        e = v - (phi * self._theta).sum(axis=1)
        use = self.excited & (e * e <= self.settings.outlier_sd ** 2 * self._var)
        self.skipped += self.excited & ~use
        if not use.any():
            return
        Pphi = (self._P @ phi[:, :, None])[:, :, 0]
        g = Pphi / (lam + (phi * Pphi).sum(axis=1))[:, None]
        w = use[:, None]
        self._theta += np.where(w, g * e[:, None], 0.0)
        self._P = np.where(w[:, :, None], (self._P - g[:, :, None] * Pphi[:, None, :]) / lam, self._P)
        self._var = np.where(use, lam * self._var + (1.0 - lam) * e * e, self._var)
        self.updates += use
        if self.updates.sum() % 256 == 0:  # keep P symmetric against rounding
            self._P = 0.5 * (self._P + np.swapaxes(self._P, 1, 2))

    @property
    def thetas(self) -> list[np.ndarray]:
        """Per axis, the current coefficients."""
        return [self._theta[a, :st.n_coefficients].copy() for a, st in enumerate(self.structures)]

    @property
    def covariances(self) -> list[np.ndarray]:
        """Per axis, the covariance of the current coefficients, ``sigma^2 P / (1 + lambda)``."""
        lam = self.settings.forgetting
        return [self._var[a] * self._P[a, :st.n_coefficients, :st.n_coefficients] / (1.0 + lam)
                for a, st in enumerate(self.structures)]

    @property
    def noise_sd(self) -> np.ndarray:
        """Per axis, the running standard deviation of the one-step prediction error, m/s."""
        return np.sqrt(self._var)


# -- re-design and the safe switch --------------------------------------------------------------------------
@dataclass(frozen=True)
class Proposal:
    """One online re-design.

    Attributes
    ----------
    accepted : bool
        The target gain and the blend points passed the margin check on the polytope.
    reason : str
        Why it was refused ("" when accepted).
    K : (m, n) ndarray or None
        The gain to blend to (the designed one, or the bounded step toward it).
    K_designed : (m, n) ndarray or None
        The design on the current polytope.
    margins : StabilityMargins or None
        Of ``K`` on the current polytope.
    model : PolytopicModel or None
        The current polytope's model.
    thetas : list of ndarray
        The estimates it was built from.
    description : str
        What the polytope covers.
    step : float
        Share of the way to ``K_designed`` that ``K`` goes (1 when the change was within ``max_change``).
    elapsed_s : float
        CPU-independent wall time the proposal took, s.
    """

    accepted: bool
    reason: str
    K: np.ndarray | None
    K_designed: np.ndarray | None
    margins: StabilityMargins | None
    model: PolytopicModel | None
    thetas: list[np.ndarray] = field(default_factory=list)
    description: str = ""
    step: float = 1.0
    elapsed_s: float = 0.0


class OnlineDesigner:
    """The gain on the current polytope and the safe switch to it (module documentation).

    Parameters
    ----------
    vehicle : rrlqr.vehicles.VehicleModel
        The model flown (setpoints in m/s): its states, design settings (form, ``mu``, ``beta``, weights:
        the knobs it was tuned with) and, for the first estimates, its nominal coefficients.
    requirements : MarginRequirements, optional
        What a gain must keep on the current polytope (default :data:`rrlqr.DEFAULT_REQUIREMENTS`).
    settings : OnlineSettings, optional
    """

    def __init__(self, vehicle: Any, *, requirements: MarginRequirements = DEFAULT_REQUIREMENTS,
                 settings: OnlineSettings | None = None) -> None:
        if getattr(vehicle, "input_kind", "m/s") != "m/s":
            raise ValueError(f"online regulation needs a model whose inputs are setpoints in m/s; "
                             f"{vehicle.name!r} takes {vehicle.input_kind} commands")
        self.settings = settings or OnlineSettings()
        self.requirements = requirements
        self.layout = vehicle.layout
        self.structures = axis_structures(vehicle.layout)
        self.dt = float(vehicle.dt)
        self.F0, self.G0 = np.array(vehicle.model.F0), np.array(vehicle.model.G0)
        self.weights = vehicle.weights
        self.form, self.mu, self.beta = vehicle.form, float(vehicle.mu), vehicle.beta
        self.theta0 = coefficients_of(self.F0, self.G0, self.structures, self.layout)
        self.covariance0 = _prior_covariance(vehicle.model, self.structures, self.layout, self.theta0)

    def estimator(self) -> RecursiveEstimator:
        """A :class:`RecursiveEstimator` started at the model's nominal with the prior covariance."""
        return RecursiveEstimator(self.structures, self.theta0, self.covariance0, dt=self.dt,
                                  settings=self.settings)

    def polytope(self, thetas: list[np.ndarray], covariances: list[np.ndarray]) -> tuple[PolytopicModel, str]:
        """The model of the confidence polytope of ``thetas`` (per axis) and what it covers.

        Raises ``ValueError`` when an estimate is not a plausible velocity loop (unstable, a time constant
        beyond the identification's bound or a non-positive gain).
        """
        s = self.settings
        fit = confidence_polytope([np.asarray(t)[None] for t in thetas],
                                  [np.asarray(c)[None] for c in covariances],
                                  [st.order for st in self.structures], dt=self.dt, confidence=s.confidence,
                                  max_vertices=int(s.max_vertices), method="recursive least squares",
                                  names=[st.axis for st in self.structures])
        bounds = np.cumsum([0] + [st.n_coefficients for st in self.structures])

        def split(vec: np.ndarray) -> list[np.ndarray]:
            return [vec[bounds[i]:bounds[i + 1]] for i in range(len(self.structures))]

        F0, G0 = with_coefficients(self.F0, self.G0, self.structures, self.layout, split(fit.nominal))
        Fv, Gv = [], []
        for vert in fit.vertices:
            F, G = with_coefficients(self.F0, self.G0, self.structures, self.layout, split(vert))
            Fv.append(F - F0)
            Gv.append(G - G0)
        return PolytopicModel(F0, G0, Fv, Gv, dt=self.dt, name="online"), fit.description

    def propose(self, thetas: list[np.ndarray], covariances: list[np.ndarray],
                K_applied: np.ndarray) -> Proposal:
        """The design on the current polytope and whether the switch to it may be made (module docs)."""
        t0 = time.perf_counter()
        thetas = [np.asarray(t, dtype=float).copy() for t in thetas]

        def refused(why: str, **kw: Any) -> Proposal:
            return Proposal(False, why, None, None, None, kw.get("model"), thetas, kw.get("description", ""),
                            1.0, time.perf_counter() - t0)

        try:
            model, description = self.polytope(thetas, covariances)
        except ValueError as exc:
            return refused(f"no polytope: {exc}")
        try:
            K_new = design(model, self.weights, form=self.form, mu=self.mu, beta=self.beta,
                           method="doubling").K
        except (ConvergenceError, np.linalg.LinAlgError, ValueError) as exc:
            return refused(f"no design: {exc}", model=model, description=description)
        K_old = np.asarray(K_applied, dtype=float)
        dK = K_new - K_old
        ratio = float(np.linalg.norm(dK) / max(np.linalg.norm(K_old), 1e-12))
        step = min(1.0, self.settings.max_change / ratio) if ratio > 0 else 1.0
        target = K_old + step * dK
        margins = None
        try:
            for s in (*self.settings.blend_checks, 1.0):
                m = require_margins(model, K_old + s * step * dK, self.requirements,
                                    what=f"the gain {s:.0%} of the way",
                                    points=int(self.settings.margin_points))
                if s == 1.0:
                    margins = m
        except UnsafeGainError as exc:
            return refused(str(exc), model=model, description=description)
        return Proposal(True, "", target, K_new, margins, model, thetas, description, step,
                        time.perf_counter() - t0)


class GainBlend:
    """The applied gain: linear moves from one accepted gain to the next over ``blend_s``.

    Parameters
    ----------
    K : (m, n) array_like
        The gain applied at the start.
    blend_s : float
        Duration of a move, s.
    """

    def __init__(self, K: np.ndarray, blend_s: float) -> None:
        self._from = np.array(K, dtype=float)
        self._to = self._from.copy()
        self._start = -math.inf
        self.blend_s = float(blend_s)
        self.switches = 0

    def start(self, t_s: float, K_target: np.ndarray, current: np.ndarray) -> None:
        """Move from ``current`` (the gain applied now) to ``K_target`` from time ``t_s`` on."""
        self._from = np.array(current, dtype=float)
        self._to = np.array(K_target, dtype=float)
        self._start = float(t_s)
        self.switches += 1

    def fraction(self, t_s: float) -> float:
        """How far the current move has gone at ``t_s``, 0..1."""
        return float(min(1.0, max(0.0, (t_s - self._start) / self.blend_s)))

    def at(self, t_s: float) -> np.ndarray:
        """The gain applied at time ``t_s`` (s)."""
        f = self.fraction(t_s)
        return self._to if f >= 1.0 else self._from + f * (self._to - self._from)

    @property
    def target(self) -> np.ndarray:
        """The gain the current move ends at."""
        return self._to
