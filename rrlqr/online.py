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
   covariance wind-up of RLS). An innovation beyond ``outlier_sd`` of its standard deviation is skipped as
   a glitch, unless ``outlier_run`` of them come in a row (then the loop has changed). A missed period or a
   non-finite value is a gap: the histories start again (:meth:`RecursiveEstimator.gap`).
   The covariance of an estimate is ``sigma^2 P (1 + lambda^k) / (1 + lambda)`` after ``k`` updates
   (``sigma^2`` the running variance of the one-step prediction error; the factor is that of exponentially
   weighted least squares over ``k`` samples with a stationary regressor: 1 for ``lambda = 1``), which is
   the prior's at the start. Least squares is consistent for disturbances that enter the loop; white noise
   on the measured velocity of a slow second-order loop biases it (the equation-error bias), and the
   covariance then understates the error.
2. :class:`OnlineDesigner`: from the current estimates and their covariances, the polytope of their
   ``confidence`` region (:func:`rrlqr.identify.confidence_polytope`: one estimate per axis, under the
   vertex cap), the model with the vehicle's own states and the coefficients written in
   (:func:`with_coefficients`), the infinite-horizon gain of the vehicle's design settings (its form,
   ``mu``, ``beta`` and weights: the knobs it was tuned with) by doubling, and the **safe switch**: the new
   gain's change from the applied one is bounded (``max_change``, relative, Frobenius norm; a larger change
   moves that far along the way), and the gain reached and the blend points between the applied gain and
   it (``blend_checks``) must all be Schur stable with the margins on the current polytope: the floor
   (``requirements``) always, and the target's (a tuned gain's) as far as the applied gain itself keeps
   them, never less robust than what flies (:meth:`OnlineDesigner.switch_requirements`). Otherwise the
   proposal is refused with the reason and the applied gain stays.
3. :class:`GainBlend`: the applied gain steps through the checked gains of an accepted proposal (and only
   those) over ``blend_s``.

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
    search_bounds,
    stability_margins,
    tuning_requirements,
)
from ._model import PolytopicModel
from ._riccati import ConvergenceError, design
from .identify._polytope import confidence_polytope
from .identify._realize import AxisStructure, coefficients_of, polytopic_model

__all__ = ["GainBlend", "OnlineDesigner", "OnlineSettings", "Proposal", "RecursiveEstimator",
           "axis_structures"]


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
        Innovations beyond this many of their standard deviations are not used ...
    outlier_run : int
        ... unless more than this many come in a row.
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
        Time over which the applied gain moves to an accepted one, s (in the steps ``blend_checks``).
    max_change : float
        Largest relative change ``||K_new - K|| / ||K||`` (Frobenius) of one switch.
    blend_checks : tuple of float
        The steps ``s`` of the blend ``K + s (K_new - K)`` before ``s = 1``: each is checked, and each is
        flown for ``blend_s / (len(blend_checks) + 1)``; no other gain is.
    margin_points : int
        Simplex sampling density of the margin check (:func:`rrlqr.stability_margins`).
    """

    forgetting: float = 0.997
    min_excitation: float = 0.05
    excitation_window_s: float = 1.0
    outlier_sd: float = 6.0
    outlier_run: int = 20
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
            # the prior: sigma0^2 P0 f(0) is the covariance given (f of `covariances`, f(0) = 2 / (1 + lam))
            self._P[a, :k, :k] = 0.5 * (C + C.T) * (1.0 + lam) / (2.0 * s.noise_sd ** 2)
            self._P[a, 4, 4] = s.offset_sd ** 2 * (1.0 + lam) / (2.0 * s.noise_sd ** 2)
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
        self._outlier_run = np.zeros(A, dtype=int)
        self.excited = np.zeros(A, dtype=bool)
        self.samples = 0
        self.gaps = 0

    def gap(self) -> None:
        """The samples stop being one period apart (a missed period, a non-finite value): the histories
        start again, so that no regressor mixes samples across the gap (the estimates are kept)."""
        self.samples = 0
        self._filled = 0
        self._pos = 0
        self._sum[:] = 0.0
        self._sumsq[:] = 0.0
        self.excited[:] = False
        self.gaps += 1

    def update(self, velocity: np.ndarray, previous_setpoint: np.ndarray) -> None:
        """One control period: ``velocity (A,)`` measured now, ``previous_setpoint (A,)`` the setpoints sent
        one period before (m/s, rad/s; axes in the estimator's order). A non-finite value is a gap
        (:meth:`gap`)."""
        v = np.asarray(velocity, dtype=float)
        u = np.asarray(previous_setpoint, dtype=float)
        if not math.isfinite(float(v @ v) + float(u @ u)):
            self.gap()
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
        s = self.settings
        lam = s.forgetting
        e = v - (phi * self._theta).sum(axis=1)
        Pphi = (self._P @ phi[:, :, None])[:, :, 0]
        q = (phi * Pphi).sum(axis=1)
        # the gate: an innovation beyond outlier_sd of its own standard deviation (noise and estimate) is a
        # glitch, unless it persists (outlier_run periods in a row: then the loop itself changed)
        inlier = e * e <= s.outlier_sd ** 2 * self._var * (1.0 + q)
        self._outlier_run = np.where(self.excited & ~inlier, self._outlier_run + 1, 0)
        use = self.excited & (inlier | (self._outlier_run > s.outlier_run))
        self.skipped += self.excited & ~use
        if not use.any():
            return
        g = Pphi / (lam + q)[:, None]
        w = use[:, None]
        self._theta += np.where(w, g * e[:, None], 0.0)
        self._P = np.where(w[:, :, None], (self._P - g[:, :, None] * Pphi[:, None, :]) / lam, self._P)
        # the running variance: exponential with the forgetting, a plain mean while it has fewer samples
        rate = np.maximum(1.0 - lam, 1.0 / (self.updates + 2.0))
        self._var = np.where(use, (1.0 - rate) * self._var + rate * e * e, self._var)
        self.updates += use
        if self.updates.sum() % 256 == 0:  # keep P symmetric against rounding
            self._P = 0.5 * (self._P + np.swapaxes(self._P, 1, 2))

    @property
    def thetas(self) -> list[np.ndarray]:
        """Per axis, the current coefficients."""
        return [self._theta[a, :st.n_coefficients].copy() for a, st in enumerate(self.structures)]

    @property
    def covariances(self) -> list[np.ndarray]:
        """Per axis, the covariance of the current coefficients, ``sigma^2 P (1 + lambda^k) / (1 + lambda)``
        after ``k`` updates (module documentation)."""
        lam = self.settings.forgetting
        f = (1.0 + lam ** self.updates) / (1.0 + lam)
        return [self._var[a] * f[a] * self._P[a, :st.n_coefficients, :st.n_coefficients]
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
        The target gain and every step of the blend to it passed the margin check on the polytope.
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
        Wall time the proposal took, s.
    stages : list of (m, n) ndarray
        The gains of the blend from the applied one to ``K``, in order, ``K`` last: each was checked.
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
    stages: list[np.ndarray] = field(default_factory=list)


class OnlineDesigner:
    """The gain on the current polytope and the safe switch to it (module documentation).

    Parameters
    ----------
    vehicle : rrlqr.vehicles.VehicleModel
        The model flown (setpoints in m/s): its states, its design settings (form, ``mu``, ``beta``,
        weights: the knobs the gain flown at the start was designed with) and, for the first estimates, its
        nominal coefficients.
    requirements : MarginRequirements, optional
        The floor every gain must keep on the current polytope (default :data:`rrlqr.DEFAULT_REQUIREMENTS`,
        what any gain must keep to fly).
    target : MarginRequirements, optional
        What a re-designed gain should keep (default :func:`rrlqr.tuning_requirements` at the vehicle's
        period: gain margin 2 and 0.15 s of extra delay, what a tuned gain keeps).

    The rule of the switch (**never less robust than what flies**): on the current polytope, each step of a
    switch must keep the floor and, for the gain margin and the delay margin each, the target or, when
    the gain applied now keeps less than the target there, at least what the applied gain keeps.
    settings : OnlineSettings, optional
    """

    def __init__(self, vehicle: Any, *, requirements: MarginRequirements = DEFAULT_REQUIREMENTS,
                 target: MarginRequirements | None = None, settings: OnlineSettings | None = None) -> None:
        if getattr(vehicle, "input_kind", "m/s") != "m/s":
            raise ValueError(f"online regulation needs a model whose inputs are setpoints in m/s; "
                             f"{vehicle.name!r} takes {vehicle.input_kind} commands")
        self.settings = settings or OnlineSettings()
        self.dt = float(vehicle.dt)
        self.requirements = requirements
        self.target = tuning_requirements(self.dt) if target is None else target
        self.layout = vehicle.layout
        self.structures = axis_structures(vehicle.layout)
        self.F0, self.G0 = np.array(vehicle.model.F0), np.array(vehicle.model.G0)
        self.weights = vehicle.weights
        self.form, self.mu, self.beta = vehicle.form, float(vehicle.mu), vehicle.beta
        self.theta0 = coefficients_of(self.F0, self.G0, self.structures, self.layout)
        self.covariance0 = _prior_covariance(vehicle.model, self.structures, self.layout, self.theta0)

    def estimator(self) -> RecursiveEstimator:
        """A :class:`RecursiveEstimator` started at the model's nominal with the prior covariance."""
        return RecursiveEstimator(self.structures, self.theta0, self.covariance0, dt=self.dt,
                                  settings=self.settings)

    def polytope(self, thetas: list[np.ndarray],
                 covariances: list[np.ndarray]) -> tuple[PolytopicModel, str]:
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
        model = polytopic_model(self.F0, self.G0, self.structures, self.layout, fit.nominal, fit.vertices,
                                dt=self.dt, name="online")
        return model, fit.description

    def switch_requirements(self, model: PolytopicModel, K_applied: np.ndarray) -> MarginRequirements:
        """What each step of a switch away from ``K_applied`` must keep on ``model`` (the rule above)."""
        floor, target = self.requirements, self.target
        now = stability_margins(model, K_applied, points=int(self.settings.margin_points),
                                **search_bounds(target, max_delay_steps=floor.delay_margin_steps,
                                                max_gain=floor.gain_margin))
        gm = now.gain_margin if now.stable else 0.0
        dm = now.delay_margin_steps if now.stable else 0
        return MarginRequirements(max(floor.gain_margin, min(target.gain_margin, gm)),
                                  max(floor.delay_margin_steps, min(target.delay_margin_steps, dm)),
                                  floor.sensitivity_peak)

    def propose(self, thetas: list[np.ndarray], covariances: list[np.ndarray],
                K_applied: np.ndarray) -> Proposal:
        """The design on the current polytope and whether the switch to it may be made (module docs).

        Never raises for what the estimates are: a polytope that cannot be built, a design that does not
        converge or a numerical failure is a refused proposal with its reason.
        """
        t0 = time.perf_counter()
        thetas = [np.asarray(t, dtype=float).copy() for t in thetas]

        def refused(why: str, **kw: Any) -> Proposal:
            return Proposal(False, why, None, None, None, kw.get("model"), thetas, kw.get("description", ""),
                            1.0, time.perf_counter() - t0)

        try:
            model, description = self.polytope(thetas, covariances)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            return refused(f"no polytope: {exc}")
        try:
            K_new = design(model, self.weights, form=self.form, mu=self.mu, beta=self.beta,
                           method="doubling").K
        except (ConvergenceError, np.linalg.LinAlgError, ValueError, ArithmeticError) as exc:
            return refused(f"no design: {exc}", model=model, description=description)
        K_old = np.asarray(K_applied, dtype=float)
        dK = K_new - K_old
        ratio = float(np.linalg.norm(dK) / max(np.linalg.norm(K_old), 1e-12))
        step = min(1.0, self.settings.max_change / ratio) if ratio > 0 else 1.0
        stages = [K_old + s * step * dK for s in (*self.settings.blend_checks, 1.0)]
        margins = None
        try:
            req = self.switch_requirements(model, K_old)
            for s, K in zip((*self.settings.blend_checks, 1.0), stages, strict=True):
                margins = require_margins(model, K, req, what=f"the gain {s:.0%} of the way",
                                          points=int(self.settings.margin_points))
        except UnsafeGainError as exc:
            return refused(str(exc), model=model, description=description)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            return refused(f"no margins: {exc}", model=model, description=description)
        return Proposal(True, "", stages[-1], K_new, margins, model, thetas, description, step,
                        time.perf_counter() - t0, stages)


class GainBlend:
    """The applied gain: from one accepted gain to the next through the checked steps of a proposal.

    Parameters
    ----------
    K : (m, n) array_like
        The gain applied at the start.
    blend_s : float
        Duration of a move, s; its steps share it equally.
    """

    def __init__(self, K: np.ndarray, blend_s: float) -> None:
        self._stages = [np.array(K, dtype=float)]
        self._start = -math.inf
        self.blend_s = float(blend_s)
        self.switches = 0

    def start(self, t_s: float, stages: list[np.ndarray]) -> None:
        """Fly ``stages`` (the checked gains of a proposal, its target last) one after the other from time
        ``t_s`` (s) on."""
        if not stages:
            raise ValueError("a move needs at least its target gain")
        self._stages = [np.array(K, dtype=float) for K in stages]
        self._start = float(t_s)
        self.switches += 1

    def fraction(self, t_s: float) -> float:
        """How far the current move has gone at ``t_s``, 0..1."""
        return float(min(1.0, max(0.0, (t_s - self._start) / self.blend_s)))

    def at(self, t_s: float) -> np.ndarray:
        """The gain applied at time ``t_s`` (s): the stage the move has reached."""
        n = len(self._stages)
        return self._stages[min(n - 1, int(self.fraction(t_s) * n))]

    @property
    def target(self) -> np.ndarray:
        """The gain the current move ends at."""
        return self._stages[-1]
