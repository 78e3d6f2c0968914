"""Choosing a design's knobs: the penalty ``mu`` and the weights, scored by tracking on the polytope.

The knobs decide, silently, whether there is feedback at all: with an uncertain input gain a large penalty
against ``Q`` makes every vertex predict the same next state and removes the position feedback, and on the
other side every linear check here rewards more gain (a model knows its delay exactly, a vehicle does not).
:func:`tune` therefore scores each candidate by what it is for and refuses what must not fly:

* **Criterion**: the worst RMS position tracking error, m, over the polytope's vertices and ``samples``
  seeded simplex points (frozen ``alpha``), of the trajectory flown with the *nominal* feed-forward
  (:meth:`rrlqr.vehicles.VehicleModel.feedforward_table`, the one ``offboard``'s ``TrackingController``
  flies) on the linear model: ``u = u_ff + K (x - x_ref)``, the setpoint carrying ``u`` limited as the
  controller limits it (horizontal speed scaled down, vertical speed and yaw rate clipped), from the
  reference's start at rest. A candidate whose setpoints are limited longer than ``saturation_s`` at any
  point is infeasible.
* **Margins**: :class:`~rrlqr.MarginRequirements` (gain margin >= 2, delay margin >= 2 control periods by
  default). Every candidate is screened by a cheap batched check (vertices and the centroid, a few gain
  factors, delays up to the requirement); the best screened candidates get the full
  :func:`~rrlqr.stability_margins` in criterion order until one passes.

Knobs (:class:`Knobs`): ``Q`` is scaled by ``q_position_scale`` on the position states and by
``q_velocity_scale`` on every other state (``Q' = D Q D``, ``D`` diagonal), ``R`` by ``r_scale``, and the
penalty is searched *relative* to the candidate's ``Q``: ``mu = mu_relative * lambda_max(Q')`` (Lemma 3's
``mu`` or Theorem 1's ``mu_bar``; the paper's Example 2 uses ``Q`` of the order of ``mu``). Scaling ``Q``,
``R`` and ``mu`` together leaves every design here unchanged, so the default grid does not search ``r_scale``.

Search (:class:`TuneGrid`): a coarse grid over ``log mu_relative``, ``log q_position_scale``,
``log q_velocity_scale`` (and ``log r_scale`` when its grid has more than one value; ``beta`` over its grid
for the block form), then ``refine`` rounds of a local grid around the best feasible candidate, the step
halved each round. Designs, screens and simulations are batched over candidates and points in numpy; the
``"closed"``, ``"block"`` and ``"lqr"`` designs solve the Riccati equation of each candidate by the same
structure-preserving doubling as :func:`rrlqr.design` (``method="doubling"``), and the chosen one is designed
again by :func:`rrlqr.design` (or :func:`rrlqr.nominal_lqr`) itself. ``"lmi"`` is the extended
H-infinity design of :func:`rrlqr.baselines.hinf_extended` with the LQR cost's channel (``rrlqr compare``'s
``cost`` channel) on the candidate's weights: one SDP per candidate, so its grid is small (cvxpy needed).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from ._batch import _RESIDUAL_TOL, _design_arrays, _lqr_many
from ._margins import (
    MarginRequirements,
    StabilityMargins,
    UnsafeGainError,
    _delayed_loops,
    search_bounds,
    stability_margins,
    tuning_requirements,
)
from ._model import PolytopicModel, Weights
from ._riccati import design as _design
from ._riccati import nominal_lqr
from ._stability import radii
from ._validation import as_positive_scalar

__all__ = ["DESIGNS", "Candidate", "Knobs", "SetpointLimits", "TuneGrid", "TuneResult", "default_trajectory",
           "polytope_points", "tracking_criterion", "tune"]

DesignName = Literal["closed", "block", "lqr", "lmi"]
DESIGNS = ("closed", "block", "lqr", "lmi")
_CHUNK = 1024


@dataclass(frozen=True)
class SetpointLimits:
    """Limits on every setpoint sent: horizontal speed (m/s), vertical speed (m/s), yaw rate (rad/s).

    The one definition: ``offboard``'s controller applies it to every setpoint it sends (defaults: ``offboard
    fly``'s ``--max-speed``, ``--max-vertical-speed``, ``--max-yaw-rate``), and :func:`tune` to its simulated
    flights.
    """

    horizontal_speed_m_s: float = 5.0
    vertical_speed_m_s: float = 2.0
    yaw_rate_rad_s: float = 1.5

    def __post_init__(self) -> None:
        for name in ("horizontal_speed_m_s", "vertical_speed_m_s", "yaw_rate_rad_s"):
            as_positive_scalar(name, getattr(self, name))

    def apply(self, sp: np.ndarray) -> tuple[np.ndarray, bool]:
        """Limit a ``(4,)`` setpoint; returns the limited copy and whether anything was limited."""
        limited, saturated = self.limit(*np.asarray(sp, dtype=float).tolist())
        return np.array(limited), saturated

    def limit(self, north: float, east: float, down: float,
              yaw_rate: float) -> tuple[tuple[float, float, float, float], bool]:
        """:meth:`apply` on the four numbers (m/s, m/s, m/s, rad/s) of one setpoint: the limited ones and
        whether anything was limited."""
        saturated = False
        h = math.hypot(north, east)
        if h > self.horizontal_speed_m_s:
            scale = self.horizontal_speed_m_s / h
            north, east = north * scale, east * scale
            saturated = True
        if abs(down) > self.vertical_speed_m_s:
            down, saturated = math.copysign(self.vertical_speed_m_s, down), True
        if abs(yaw_rate) > self.yaw_rate_rad_s:
            yaw_rate, saturated = math.copysign(self.yaw_rate_rad_s, yaw_rate), True
        return (north, east, down, yaw_rate), saturated


@dataclass(frozen=True)
class Knobs:
    """One choice of the design's knobs.

    Attributes
    ----------
    mu : float or None
        Lemma 3's ``mu`` or Theorem 1's ``mu_bar`` (absolute); ``None`` for the LQR and the LMI design.
    q_position_scale, q_velocity_scale : float
        Factors on ``Q``'s position states and on its other states (``Q' = D Q D``).
    r_scale : float
        Factor on ``R``.
    beta : float or None
        Block form only, ``> 1``.
    mu_relative : float or None
        ``mu / lambda_max(Q')``, the coordinate the search uses.
    """

    mu: float | None
    q_position_scale: float = 1.0
    q_velocity_scale: float = 1.0
    r_scale: float = 1.0
    beta: float | None = None
    mu_relative: float | None = None

    def weights(self, base: Weights, position_rows: Sequence[int]) -> Weights:
        """The scaled weights: ``Q' = D Q D`` with ``D = diag(sqrt(scale))``, ``R' = r_scale R``, ``P0`` kept.

        Parameters
        ----------
        base : Weights
            The vehicle's weights, ``Q (n, n)``, ``R (m, m)``.
        position_rows : sequence of int
            The states scaled by ``q_position_scale`` (the others by ``q_velocity_scale``).
        """
        return _scaled_weights(base, position_rows, self.q_position_scale, self.q_velocity_scale,
                               self.r_scale)

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly record (the ``knobs`` section of a gain file written by ``rrlqr tune``)."""
        return {"mu": self.mu, "mu_relative": self.mu_relative, "q_position_scale": self.q_position_scale,
                "q_velocity_scale": self.q_velocity_scale, "r_scale": self.r_scale, "beta": self.beta}

    def describe(self) -> str:
        """One line: the knobs that apply."""
        parts = []
        if self.mu is not None:
            parts.append(f"mu {self.mu:.3g} ({self.mu_relative:.3g} x lambda_max(Q))")
        if self.beta is not None:
            parts.append(f"beta {self.beta:g}")
        parts.append(f"Q position x{self.q_position_scale:.3g}, velocity x{self.q_velocity_scale:.3g}")
        parts.append(f"R x{self.r_scale:.3g}")
        return ", ".join(parts)


def _scaled_weights(base: Weights, position_rows: Sequence[int], qp: float, qv: float, r: float) -> Weights:
    n = np.asarray(base.Q).shape[0]
    d = np.full(n, math.sqrt(qv))
    d[list(position_rows)] = math.sqrt(qp)
    Q = d[:, None] * np.asarray(base.Q) * d[None, :]
    return Weights(0.5 * (Q + Q.T), r * np.asarray(base.R), np.asarray(base.P0))


@dataclass(frozen=True)
class TuneGrid:
    """The search: coarse grid values per knob and the local refinement.

    Attributes
    ----------
    mu_relative : tuple of float
        ``mu / lambda_max(Q')`` values (closed and block forms).
    q_position_scale, q_velocity_scale, r_scale : tuple of float
        Factors on ``Q``'s position states, its other states, and ``R``.
    beta : tuple of float
        Block form only, each ``> 1``.
    refine : int
        Rounds of local refinement (a grid of +-1 step on each searched knob around each of the ``centres``
        best feasible candidates; the step in log space starts at half the coarse step and halves each
        round).
    centres : int
        Candidates refined around in each round.
    finalists : int
        Most full margin checks made before giving up.
    """

    mu_relative: tuple[float, ...] = (1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0)
    q_position_scale: tuple[float, ...] = (0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1e3, 3e3)
    q_velocity_scale: tuple[float, ...] = (0.1, 0.3, 1.0, 3.0, 10.0)
    r_scale: tuple[float, ...] = (1.0,)
    beta: tuple[float, ...] = (1.2, 2.0)
    refine: int = 3
    centres: int = 4
    finalists: int = 8

    def __post_init__(self) -> None:
        for name in ("mu_relative", "q_position_scale", "q_velocity_scale", "r_scale", "beta"):
            values = tuple(float(v) for v in getattr(self, name))
            if not values or not all(math.isfinite(v) and v > 0 for v in values):
                raise ValueError(f"grid {name} must be one or more positive numbers, got {values}")
            object.__setattr__(self, name, values)
        if any(b <= 1.0 for b in self.beta):
            raise ValueError(f"grid beta values must be > 1, got {self.beta}")
        for name in ("refine", "centres", "finalists"):
            v = getattr(self, name)
            low = 0 if name == "refine" else 1
            if isinstance(v, bool) or int(v) != v or v < low:
                raise ValueError(f"grid {name} must be a whole number >= {low}, got {v!r}")

    @classmethod
    def for_lmi(cls) -> TuneGrid:
        """The small default grid of the LMI design (one SDP per candidate, no refinement)."""
        return cls(mu_relative=(1.0,), q_position_scale=(1.0, 10.0, 100.0), q_velocity_scale=(1.0, 10.0),
                   refine=0, finalists=3)


@dataclass(frozen=True, eq=False)
class Candidate:
    """One evaluated choice of knobs (a row of the trade-off table).

    Attributes
    ----------
    knobs : Knobs
    criterion_m : float
        Worst RMS position error over the points flown, m (``inf`` when the design failed or the loop was
        not stable). Every stable candidate is flown on the vertices; the other points are flown only for
        the candidates whose vertex criterion could still beat the best one found, so for a candidate with
        ``points_flown`` below the result's ``points`` it is a lower bound (already worse than the chosen).
    worst_point : int
        Index of the point with that error (0..V-1 are the vertices; -1 when none was flown).
    points_flown : int
    saturated_s : float
        Longest total time the setpoints were limited at any point flown, s.
    position_gain_1_s : float
        Smallest position feedback over the north, east and down axes, 1/s (``nan`` when the design failed).
    screen_radius : float
        Closed-loop spectral radius over the vertices.
    screen_gain_ok : bool
        Stable at the vertices with the input gain scaled by ``1 / g`` and ``g`` (``g`` required).
    screen_delay_steps : int
        Extra control periods tolerated at the vertices, checked up to the requirement (-1: unstable).
    feasible : bool
    reason : str
        Why not (empty when feasible).
    margins : StabilityMargins or None
        The full margins, for the candidates that reached the full check.
    stage : str
        ``"default"`` (the vehicle's own knobs), ``"grid"`` or ``"refine N"``.
    """

    knobs: Knobs
    criterion_m: float
    worst_point: int
    points_flown: int
    saturated_s: float
    position_gain_1_s: float
    screen_radius: float
    screen_gain_ok: bool
    screen_delay_steps: int
    feasible: bool
    reason: str
    margins: StabilityMargins | None = None
    stage: str = "grid"

    def margins_summary(self) -> str:
        """The full margins in one line if checked, else the screen's."""
        if self.margins is not None:
            m = self.margins
            if not m.stable:
                return f"NOT stable (radius {m.spectral_radius:.4f})"
            return (f"gain margin {m.gain_margin:.2f}, delay margin {m.delay_margin_steps} period(s), "
                    f"radius {m.spectral_radius:.4f}")
        if not math.isfinite(self.screen_radius):
            return "no design"
        if self.screen_delay_steps < 0:
            return f"NOT stable (radius {self.screen_radius:.4f})"
        gain = "ok" if self.screen_gain_ok else "FAILS"
        return (f"screen: gain {gain}, delay {self.screen_delay_steps} period(s), "
                f"radius {self.screen_radius:.4f}")

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly record."""
        return {"knobs": self.knobs.as_dict(), "criterion_m": _finite(self.criterion_m),
                "worst_point": self.worst_point, "points_flown": self.points_flown,
                "saturated_s": self.saturated_s, "position_gain_1_s": _finite(self.position_gain_1_s),
                "screen_radius": _finite(self.screen_radius), "screen_gain_ok": self.screen_gain_ok,
                "screen_delay_steps": self.screen_delay_steps, "feasible": self.feasible,
                "reason": self.reason, "stage": self.stage,
                "margins": None if self.margins is None else _finite_tree(self.margins.as_dict())}


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _finite_tree(d: dict[str, Any]) -> dict[str, Any]:
    return {k: (_finite(v) if isinstance(v, float) else v) for k, v in d.items()}


@dataclass(frozen=True, eq=False)
class TuneResult:
    """The chosen knobs, their gain, criterion and margins, and the candidates table.

    Attributes
    ----------
    design : {"closed", "block", "lqr", "lmi"}
    knobs : Knobs
    weights : Weights
        The tuned weights.
    K : (m, n) ndarray
        The chosen gain, designed again by :func:`rrlqr.design` (``method="doubling"``),
        :func:`rrlqr.nominal_lqr` or the LMI design.
    criterion_m : float
        Its worst RMS position tracking error over the points, m.
    margins : StabilityMargins
        Its full margins.
    requirements : MarginRequirements
    candidates : tuple of Candidate
        Every candidate evaluated, in evaluation order.
    chosen : int
        Index of the chosen candidate in ``candidates``.
    evaluated : int
        Number of candidates evaluated.
    rate_per_s : float
        Candidates evaluated per second (designs, screens and simulations; the full margin checks of the
        finalists are not included).
    elapsed_s : float
        Wall-clock time of the whole tuning, s.
    points : int
        Polytope points each candidate is flown on.
    base : VehicleModel
        The vehicle tuned.
    """

    design: str
    knobs: Knobs
    weights: Weights
    K: np.ndarray
    criterion_m: float
    margins: StabilityMargins
    requirements: MarginRequirements
    candidates: tuple[Candidate, ...]
    chosen: int
    evaluated: int
    rate_per_s: float
    elapsed_s: float
    points: int
    base: Any = field(repr=False)

    def vehicle(self) -> Any:
        """The tuned vehicle: the base :class:`~rrlqr.vehicles.VehicleModel` with the tuned weights and
        penalty.

        For ``"closed"`` and ``"block"``, ``design(v.model, v.weights, form=v.form, mu=v.mu, beta=v.beta,
        method="doubling").K`` reproduces :attr:`K`; for ``"lqr"``, ``nominal_lqr(v.model, v.weights)`` does
        (form, mu and beta are then the base vehicle's).
        """
        v = self.base
        if self.design in ("closed", "block"):
            return replace(v, weights=self.weights, form=self.design, mu=float(self.knobs.mu),
                           beta=self.knobs.beta)
        return replace(v, weights=self.weights)

    def tradeoff(self, count: int = 5) -> list[Candidate]:
        """The chosen candidate, what more gain would buy, and its neighbours: a few rows of the table.

        The chosen one first; then the candidates that track better (all refused: the reason says which
        margin they lose), closest in criterion first, up to half the rows; then the nearest feasible
        neighbours in the knobs (log distance), one per distinct criterion and position gain.

        Parameters
        ----------
        count : int
            Number of rows (the chosen one included).
        """
        def key(c: Candidate) -> tuple[str, str]:
            return f"{c.criterion_m:.3g}", f"{c.position_gain_1_s:.3g}"

        c0 = self.candidates[self.chosen]
        seen = {key(c0)}
        better: list[Candidate] = []
        limit = max((count - 1) // 2, 1 if count > 1 else 0)
        for c in sorted((c for c in self.candidates if c.criterion_m < c0.criterion_m),
                        key=lambda c: -c.criterion_m):
            if len(better) >= limit:
                break
            if key(c) not in seen:
                seen.add(key(c))
                better.append(c)
        rows = [c0, *sorted(better, key=lambda c: c.criterion_m)]
        for c in sorted(self.candidates, key=lambda c: (_distance(c.knobs, c0.knobs), c.criterion_m)):
            if len(rows) >= count:
                break
            if c.feasible and math.isfinite(c.criterion_m) and key(c) not in seen:
                seen.add(key(c))
                rows.append(c)
        return rows

    def describe(self) -> str:
        """A few lines: knobs, criterion, margins, throughput."""
        return (f"{self.design}: {self.knobs.describe()}\n"
                f"worst RMS position error {self.criterion_m:.4f} m over {self.points} polytope points\n"
                f"margins: {self.margins.describe()}\n"
                f"{self.evaluated} candidates, {self.rate_per_s:.0f} per second ({self.elapsed_s:.1f} s)")


def _log_knobs(k: Knobs) -> np.ndarray:
    return np.log([k.mu_relative or 1.0, k.q_position_scale, k.q_velocity_scale, k.r_scale, k.beta or 2.0])


def _distance(a: Knobs, b: Knobs) -> float:
    return float(np.abs(_log_knobs(a) - _log_knobs(b)).sum())


def default_trajectory() -> Any:
    """The figure-8 ``offboard fly`` flies by default: one 12 s lap, 2 m by 1 m, 2 m up (``trajectories``)."""
    from trajectories import Figure8

    return Figure8(period_s=12.0, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0, laps=1)


# ---------------------------------------------------------------------------------------------------------
# The flights: reference, feed-forward, batched simulation.
# ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class _Flight:
    """Everything about the trajectory that does not depend on the gain, on the control grid."""

    x_ref: np.ndarray      # (N, n) reference model state, k = 0..N-1
    u_ff: np.ndarray       # (N, m) nominal feed-forward input
    x0: np.ndarray         # (n,) initial model state (at rest at the reference's start)
    held: np.ndarray       # (N, 4) reference velocities (the held axes' setpoints)
    pos_rows: np.ndarray   # model rows of the north/east/down positions
    Fa: np.ndarray         # (P, n, n)
    Ga: np.ndarray         # (P, n, m)
    axes: np.ndarray       # telemetry axis (0..3) of each input
    gain: np.ndarray       # (m,) input_gain
    limits: SetpointLimits
    dt: float


def _flight(vehicle: Any, trajectory: Any, alpha: np.ndarray, limits: SetpointLimits) -> _Flight:
    from .vehicles import trajectory_states

    lay = vehicle.layout
    dt = float(vehicle.dt)
    duration = float(getattr(trajectory, "duration_s", math.inf))
    if not math.isfinite(duration) or duration <= 0:
        raise ValueError("the trajectory must have a finite duration_s > 0")
    steps = math.ceil(duration / dt) + 2  # the controller's table
    run = min(round(duration / dt) + 1, steps)
    table = trajectory_states(trajectory, np.arange(steps) * dt)
    sp = vehicle.feedforward_table(table)
    x_ref = lay.form_series(table, sp)[:run]
    axes = lay.axis_indices
    if lay.history == 0:  # the controller inverts at the exact time: the same on the grid
        preview = vehicle.relative_degrees
        k = np.arange(run)[:, None] + preview[None, :]
        fut = trajectory_states(trajectory, k * dt)[..., np.arange(len(axes)), axes]
        u_ff = vehicle.inverse_input(x_ref, fut)
    else:
        u_ff = vehicle.input_from_setpoint(sp[:run])
    H = lay.history
    x0 = lay.form(np.repeat(table[:1], H + 1, axis=0), np.repeat(table[:1, :4], H, axis=0))
    pos_rows = np.array([i for i, p in enumerate(lay.parsed)
                         if p.kind == "position" and p.axis != "yaw_rate"], dtype=int)
    Fa, Ga = vehicle.model.matrices(alpha)
    full = table[:run, :4].copy()
    full[:, axes] = vehicle.setpoint_from_input(u_ff)
    lim = limits
    peaks = ((np.hypot(full[:, 0], full[:, 1]).max(), "horizontal speed", "m/s", lim.horizontal_speed_m_s),
             (np.abs(full[:, 2]).max(), "vertical speed", "m/s", lim.vertical_speed_m_s),
             (np.abs(full[:, 3]).max(), "yaw rate", "rad/s", lim.yaw_rate_rad_s))
    for peak, what, unit, limit in peaks:
        if peak > limit:
            raise ValueError(f"following this trajectory on model {vehicle.name!r} needs {what} setpoints up "
                             f"to {peak:.2f} {unit} before any feedback, more than the limit {limit:g}")
    return _Flight(x_ref, u_ff, x0, table[:run, :4], pos_rows, Fa, Ga, axes, vehicle.input_gain, limits, dt)


def _simulate(fl: _Flight, K: np.ndarray, points: Any = None, *, dtype: Any = np.float64
              ) -> tuple[np.ndarray, np.ndarray]:
    """RMS position error ``(C, P')`` (m) and limited steps ``(C, P')`` of the gains ``K (C, m, n)``.

    The loop ``x_{k+1} = F_p x_k + G_p lim(u_ff + K (x_k - x_ref))`` is run on the error ``e = x - x_ref``:
    ``e_{k+1} = F_p e_k + G_p (lim(u) - u_ff) + w_k`` with ``w_k = F_p x_ref_k + G_p u_ff_k - x_ref_{k+1}``
    (what the nominal feed-forward leaves at point ``p``). The limits apply to the setpoint ``u / input_gain``
    (horizontal norm scaled down, vertical and yaw rate clipped); the held axes' setpoints count in the
    horizontal norm with the reference's velocities. ``points`` selects the points (default all).
    """
    C, m, n = K.shape
    sel = np.arange(fl.Fa.shape[0]) if points is None else np.asarray(points)
    Fa, Ga = fl.Fa[sel], fl.Ga[sel]
    P = len(sel)
    N = len(fl.x_ref) - 1
    gain = fl.gain
    # in setpoint units: s = Ks e + sff_k, e' = e F^T + lim(s) Gs^T + w_k with Ks = K / gain, Gs = G gain
    FT = np.ascontiguousarray(np.swapaxes(Fa, 1, 2), dtype=dtype)                        # (P, n, n)
    GsT = np.ascontiguousarray(np.swapaxes(Ga * gain, 1, 2), dtype=dtype)               # (P, m, n)
    KsT = np.ascontiguousarray(np.swapaxes(K / gain[:, None], 1, 2), dtype=dtype)       # (C, n, m)
    xr, uff = fl.x_ref, fl.u_ff
    w = np.einsum("pij,kj->kpi", Fa, xr[:-1]) - xr[1:, None, :]                          # G uff cancels
    w = np.ascontiguousarray(w[:, :, None, :], dtype=dtype)                              # (N, P, 1, n)
    sff = (uff / gain).astype(dtype)
    lim = fl.limits
    axes = list(fl.axes)
    h = [axes.index(a) for a in (0, 1) if a in axes]
    held2 = np.zeros(N + 1)
    for a in (0, 1):
        if a not in axes:
            held2 += fl.held[:, a] ** 2
    has_held = bool(held2.any())
    held = np.sqrt(held2)
    # every |s_i| below this, with the held axes' speed, keeps every limit inactive (a cheap first test)
    safe = min(lim.horizontal_speed_m_s / math.sqrt(2.0), lim.vertical_speed_m_s, lim.yaw_rate_rad_s)
    bound = np.full(m, np.inf)
    for a, v in ((2, lim.vertical_speed_m_s), (3, lim.yaw_rate_rad_s)):
        if a in axes:
            bound[axes.index(a)] = v
    clip_any = bool(np.isfinite(bound).any())
    bound_t = bound.astype(dtype)
    pos = list(fl.pos_rows)
    contiguous = len(pos) > 0 and pos == list(range(pos[0], pos[0] + len(pos)))
    ps = slice(pos[0], pos[-1] + 1) if contiguous else pos
    e = np.broadcast_to((fl.x0 - xr[0]).astype(dtype), (P, C, n)).copy()
    sq = np.zeros((P, C), dtype=np.float64)
    sat = np.zeros((P, C), dtype=np.int64)
    hmax2 = lim.horizontal_speed_m_s ** 2
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(N + 1):
            ep = e[..., ps]
            sq += np.einsum("pci,pci->pc", ep, ep)
            if k == N:
                break
            s = np.matmul(e.transpose(1, 0, 2), KsT).transpose(1, 0, 2) + sff[k]           # (P, C, m)
            if not np.abs(s).max() + held[k] <= safe:  # some setpoint of the batch near a limit
                limited = None
                if h:
                    sh = s[..., h]
                    h2 = np.einsum("pci,pci->pc", sh, sh)
                    if has_held:
                        h2 += held2[k]
                    over = h2 > hmax2
                    if over.any():
                        scale = np.sqrt(hmax2 / np.where(over, h2, hmax2))
                        s[..., h] *= scale[..., None]
                        limited = over
                if clip_any:
                    over = (np.abs(s) > bound_t).any(axis=-1)
                    if over.any():
                        np.clip(s, -bound_t, bound_t, out=s)
                        limited = over if limited is None else limited | over
                if limited is not None:
                    sat += limited
            e = np.matmul(e, FT)
            e += np.matmul(s, GsT)
            e += w[k]
    rms = np.sqrt(sq / (N + 1)).T
    rms[~np.isfinite(rms)] = np.inf
    return rms, sat.T


def tracking_criterion(vehicle: Any, K: Any, *, trajectory: Any = None, alpha: Any = None, samples: int = 20,
                       seed: int = 0, limits: SetpointLimits | None = None) -> np.ndarray:
    """RMS position tracking error of one gain at each polytope point, m: the tuner's criterion.

    The trajectory is flown with the nominal feed-forward on the linear model frozen at each point
    (module notes), from the reference's start at rest.

    Parameters
    ----------
    vehicle : rrlqr.vehicles.VehicleModel
    K : (m, n) array_like
        Gain, ``u = u_ff + K (x - x_ref)``.
    trajectory : trajectories.Trajectory, optional
        NED reference with a finite ``duration_s``; default :func:`default_trajectory`.
    alpha : (P, V) array_like, optional
        Points; default the vertices and ``samples`` seeded Dirichlet(1) points (:func:`polytope_points`).
    samples, seed : int
        Random simplex points and their seed, when ``alpha`` is not given.
    limits : SetpointLimits, optional

    Returns
    -------
    (P,) ndarray
        RMS of ``||p - p_ref||`` over the control steps ``t = 0, dt, ..., duration``, m.
    """
    from ._validation import as_matrix

    lay = vehicle.layout
    K = as_matrix("K", K, shape=(lay.m, lay.n))
    a = polytope_points(vehicle.model.V, samples, seed=seed) if alpha is None else np.asarray(alpha, float)
    fl = _flight(vehicle, default_trajectory() if trajectory is None else trajectory, a,
                 limits or SetpointLimits())
    return _simulate(fl, K[None])[0][0]


def polytope_points(V: int, samples: int = 20, *, seed: int = 0) -> np.ndarray:
    """The vertices and ``samples`` seeded uniform (Dirichlet(1)) simplex points, ``(V + samples, V)``."""
    if isinstance(samples, bool) or int(samples) != samples or samples < 0:
        raise ValueError(f"samples must be a whole number >= 0, got {samples!r}")
    rng = np.random.default_rng(seed)
    return np.vstack([np.eye(V), rng.dirichlet(np.ones(V), size=int(samples))]) if V > 1 else np.ones((1, 1))


# ---------------------------------------------------------------------------------------------------------
# Batched designs: rrlqr.design_many's computation (rrlqr._batch), over candidates.
# ---------------------------------------------------------------------------------------------------------
def _batched_gains(model: PolytopicModel, Q: np.ndarray, R: np.ndarray, design: str, mu: np.ndarray,
                   beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gains ``(C, m, n)`` and a success mask ``(C,)`` for the weights ``Q (C, n, n)``, ``R (C, m, m)``.

    ``"closed"`` and ``"block"``: what :func:`rrlqr.design_many` computes with ``method="doubling"`` (each
    gain :func:`rrlqr.design`'s, checked by its Riccati residual), on the stacks the tuner builds from the
    vehicle's validated weights. ``"lqr"``: the nominal LQR by the same doubling. A failed candidate's gain
    is zero (and ``ok`` False).
    """
    if design == "lqr":
        K, ok = _lqr_many(model.F0, model.G0, Q, R)
    else:
        V, n, m = model.V, model.n, model.m
        Fv, Gv = V * model.F.reshape(1, V * n, n), V * model.G.reshape(1, V * n, m)
        K, _, _, _, _, ok, _ = _design_arrays(
            model.F0[None], model.G0[None], Fv, Gv, Q, R, None, design, np.asarray(mu, dtype=float),
            np.asarray(beta, dtype=float), "doubling", 1e-12, 1, _RESIDUAL_TOL)
    K = np.array(K)
    K[~ok] = 0.0
    return K, ok


def _lmi_gains(model: PolytopicModel, weights: list[Weights]) -> tuple[np.ndarray, np.ndarray, list[str]]:
    from ._baselines import hinf_extended
    from ._cli_compare import hinf_channel

    K = np.zeros((len(weights), model.m, model.n))
    ok = np.zeros(len(weights), dtype=bool)
    why = [""] * len(weights)
    for i, w in enumerate(weights):
        r = hinf_extended(model, **hinf_channel("cost", model, w))
        if r.status == "optimal" and r.K is not None:
            K[i], ok[i] = r.K, True
        else:
            why[i] = f"LMI design {r.status}: {r.detail}"
    return K, ok, why


# ---------------------------------------------------------------------------------------------------------
# Batched screen of the margins.
# ---------------------------------------------------------------------------------------------------------
def _stable(A: np.ndarray) -> np.ndarray:
    """Largest |eigenvalue| over the screen points: ``A (C, S, N, N)`` -> ``(C,)``."""
    with np.errstate(all="ignore"):
        A = np.where(np.isfinite(A), A, 1e6)
        return radii(A).max(axis=1)


def _screen(model: PolytopicModel, K: np.ndarray, req: MarginRequirements
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Spectral radius, gain check and delay margin (up to the requirement) at the vertices, batched.

    Returns ``radius (C,)``, ``gain_ok (C,)`` (stable for the input-gain factors ``1 / g`` and ``g`` of the
    requirement) and ``delay (C,)`` (extra periods tolerated, at most ``req.delay_margin_steps``; -1 when
    unstable). Each test runs only on the candidates that passed the previous one.
    """
    Fa, Ga = model.matrices(np.eye(model.V))
    C = len(K)
    GK = Ga[None] @ K[:, None]                                   # (C, V, n, n)
    radius = _stable(Fa[None] + GK)
    gain_ok = np.zeros(C, dtype=bool)
    delay = np.full(C, -1)
    idx = np.flatnonzero(radius < 1.0)
    delay[idx] = 0
    g = req.gain_margin
    if g > 1.0 and len(idx):
        keep = (_stable(Fa[None] + g * GK[idx]) < 1.0) & (_stable(Fa[None] + GK[idx] / g) < 1.0)
        gain_ok[idx] = keep
    else:
        gain_ok[idx] = True
    for d in range(1, int(req.delay_margin_steps) + 1):
        if not len(idx):
            break
        alive = _stable(_delayed_loops(Fa[None], Ga[None], K[idx, None], d)) < 1.0
        idx = idx[alive]
        delay[idx] = d
    return radius, gain_ok, delay


# ---------------------------------------------------------------------------------------------------------
# The search.
# ---------------------------------------------------------------------------------------------------------
@dataclass
class _Search:
    """The candidates evaluated so far, as arrays and lists in evaluation order."""

    vehicle: Any
    design: str
    flight: _Flight
    req: MarginRequirements
    saturation_s: float
    pos_rows: list[int]
    progress: Callable[[int, int], None] | None = None
    planned: int = 0
    knobs_: list[Knobs] = field(default_factory=list)
    stage: list[str] = field(default_factory=list)
    why: list[str] = field(default_factory=list)
    K: list[np.ndarray] = field(default_factory=list)
    ok: list[bool] = field(default_factory=list)
    radius: list[float] = field(default_factory=list)
    gain_ok: list[bool] = field(default_factory=list)
    delay: list[int] = field(default_factory=list)
    rms: list[np.ndarray] = field(default_factory=list)   # (P,) nan where not flown
    sat: list[np.ndarray] = field(default_factory=list)   # (P,) limited steps
    seen: set = field(default_factory=set)
    q_max: dict = field(default_factory=dict)
    batch_s: float = 0.0

    def knobs(self, mu_rel: float | None, qp: float, qv: float, r: float, beta: float | None) -> Knobs:
        mu = None
        if self.design in ("closed", "block"):
            key = (qp, qv)
            if key not in self.q_max:
                Q = _scaled_weights(self.vehicle.weights, self.pos_rows, qp, qv, r).Q
                self.q_max[key] = float(np.linalg.eigvalsh(Q).max())
            mu = float(mu_rel * self.q_max[key])
        return Knobs(mu, float(qp), float(qv), float(r), None if self.design != "block" else float(beta),
                     None if mu is None else float(mu_rel))

    @property
    def count(self) -> int:
        return len(self.knobs_)

    def screened(self, i: int) -> bool:
        """Passed the design, the screen and the vertex flights (saturation, divergence)."""
        return bool(self.ok[i] and self.radius[i] < 1.0 and self.gain_ok[i]
                    and self.delay[i] >= self.req.delay_margin_steps
                    and np.all(np.isfinite(self.rms[i][~np.isnan(self.rms[i])]))
                    and self.sat[i].max() * self.flight.dt <= self.saturation_s)

    def criterion(self, i: int) -> float:
        r = self.rms[i]
        return float(np.nanmax(r)) if np.any(~np.isnan(r)) else math.inf

    def full(self, i: int) -> bool:
        return not np.any(np.isnan(self.rms[i]))

    def best_full(self) -> int | None:
        feas = [i for i in range(self.count) if self.full(i) and self.screened(i)]
        return min(feas, key=self.criterion) if feas else None

    def evaluate(self, knobs: list[Knobs], stages: Sequence[str], *, final: bool = False) -> None:
        """Design, screen and fly ``knobs`` on the vertices; ``final``: then the contenders on every point."""
        t0 = time.perf_counter()
        fresh, labels = [], []
        for k, stage in zip(knobs, stages, strict=True):
            key = tuple(np.round(_log_knobs(k), 6))
            if key not in self.seen:
                self.seen.add(key)
                fresh.append(k)
                labels.append(stage)
        for i in range(0, len(fresh), _CHUNK):
            self._chunk(fresh[i:i + _CHUNK], labels[i:i + _CHUNK])
        if final:
            self._contenders()
        self.batch_s += time.perf_counter() - t0
        if self.progress is not None:
            self.planned = max(self.planned, self.count)
            self.progress(self.count, self.planned)

    def _chunk(self, knobs: list[Knobs], stages: Sequence[str]) -> None:
        v, model = self.vehicle, self.vehicle.model
        why = [""] * len(knobs)
        if self.design == "lmi":
            K, ok, why = _lmi_gains(model, [k.weights(v.weights, self.pos_rows) for k in knobs])
        else:
            d = np.sqrt(np.array([[k.q_velocity_scale] * model.n for k in knobs]))
            d[:, self.pos_rows] = np.sqrt([[k.q_position_scale] for k in knobs])
            Q = d[:, :, None] * np.asarray(v.weights.Q) * d[:, None, :]
            R = np.array([k.r_scale for k in knobs])[:, None, None] * np.asarray(v.weights.R)
            mu = np.array([k.mu or 1.0 for k in knobs])
            beta = np.array([k.beta or 2.0 for k in knobs])
            K, ok = _batched_gains(model, Q, R, self.design, mu, beta)
        radius, gain_ok, delay = _screen(model, K, self.req)
        radius = np.where(ok, radius, np.inf)
        P, V = self.flight.Fa.shape[0], model.V
        rms = np.full((len(knobs), P), np.nan)
        sat = np.zeros((len(knobs), P), dtype=np.int64)
        run = np.flatnonzero(ok & (radius < 1.0))
        if len(run):  # every stable candidate is flown on the vertices: a lower bound of its criterion
            rms[run, :V], sat[run, :V] = _simulate(self.flight, K[run], np.arange(V), dtype=np.float32)
        for i, k in enumerate(knobs):
            self.knobs_.append(k)
            self.stage.append(stages[i])
            self.why.append(why[i])
            self.K.append(K[i])
            self.ok.append(bool(ok[i]))
            self.radius.append(float(radius[i]))
            self.gain_ok.append(bool(gain_ok[i]))
            self.delay.append(int(delay[i]))
            self.rms.append(rms[i])
            self.sat.append(sat[i])

    def _contenders(self, batch: int = 32) -> None:
        """Fly the remaining points for the screened candidates whose vertex criterion could still win."""
        V, P = self.vehicle.model.V, self.flight.Fa.shape[0]
        if P == V:
            return
        while True:
            b = self.best_full()
            bound = math.inf if b is None else self.criterion(b)
            todo = sorted((i for i in range(self.count) if not self.full(i) and self.screened(i)
                           and self.criterion(i) < bound), key=self.criterion)[:batch]
            if not todo:
                return
            K = np.array([self.K[i] for i in todo])
            rms, sat = _simulate(self.flight, K, np.arange(V, P), dtype=np.float32)
            for j, i in enumerate(todo):
                self.rms[i][V:] = rms[j]
                self.sat[i][V:] = sat[j]

    def candidate(self, i: int, margins: StabilityMargins | None = None,
                  failed: Sequence[str] = ()) -> Candidate:
        from ._margins import position_gains

        lay = self.vehicle.layout
        r = self.rms[i]
        crit = self.criterion(i)
        worst = int(np.nanargmax(r)) if np.any(~np.isnan(r)) else -1
        sat_s = float(self.sat[i].max()) * self.flight.dt
        pgain = float("nan")
        if self.ok[i]:
            pg = position_gains(self.K[i], lay.states, lay.inputs)
            pgain = min((pg[a] for a in ("vn", "ve", "vd") if a in pg), default=float("nan"))
        req = self.req
        why: list[str] = []
        if not self.ok[i]:
            why.append(self.why[i] or "no stabilizing Riccati solution")
        elif not self.radius[i] < 1.0:
            why.append(f"not Schur stable at the vertices (radius {self.radius[i]:.4f})")
        elif not math.isfinite(crit):
            why.append("the simulated flight diverged")
        else:
            if sat_s > self.saturation_s:
                why.append(f"setpoints limited for {sat_s:.2f} s (more than {self.saturation_s:g} s)")
            if not self.gain_ok[i]:
                why.append(f"gain margin below {req.gain_margin:g} (screen)")
            if self.delay[i] < req.delay_margin_steps:
                why.append(f"delay margin {max(self.delay[i], 0)} control period(s) below "
                           f"{req.delay_margin_steps} (screen)")
            why.extend(failed)
        reason = "; ".join(why)
        return Candidate(self.knobs_[i], crit, worst, int(np.sum(~np.isnan(r))), sat_s, pgain,
                         self.radius[i], self.gain_ok[i], self.delay[i], not reason, reason, margins,
                         self.stage[i])


def _axis(values: Sequence[float]) -> tuple[np.ndarray, float]:
    """Log values and the coarse log step (0 when one value: the knob is not searched)."""
    lv = np.log(np.asarray(sorted(values), dtype=float))
    return lv, float(np.diff(lv).mean()) if len(lv) > 1 else 0.0


def tune(vehicle: Any, *, design: DesignName = "closed", trajectory: Any = None,
         requirements: MarginRequirements | None = None, limits: SetpointLimits | None = None,
         samples: int = 20, seed: int = 0, grid: TuneGrid | None = None, saturation_s: float = 0.1,
         progress: Callable[[int, int], None] | None = None) -> TuneResult:
    """Choose the knobs of a design: the best tracking over the polytope among the gains that may fly.

    Parameters
    ----------
    vehicle : rrlqr.vehicles.VehicleModel
        The model and its base weights (the knobs scale them).
    design : {"closed", "block", "lqr", "lmi"}
        Theorem 1, Lemma 3 (``beta`` searched over ``grid.beta``), the nominal LQR, or the extended
        H-infinity LMI design (needs cvxpy).
    trajectory : trajectories.Trajectory, optional
        NED reference with a finite ``duration_s``; default :func:`default_trajectory` (what ``offboard fly``
        flies by default).
    requirements : MarginRequirements, optional
        What the chosen gain must show (default :func:`rrlqr.tuning_requirements`: gain margin 2, delay
        margin 0.15 s in control periods, e.g. 15 at 100 Hz; the floor every tool applies before a gain
        flies, :data:`rrlqr.DEFAULT_REQUIREMENTS`, is 2 periods).
    limits : SetpointLimits, optional
        Setpoint limits of the simulated flights (default ``offboard fly``'s).
    samples, seed : int
        Random simplex points flown besides the vertices, and their seed.
    grid : TuneGrid, optional
        The search (default :class:`TuneGrid`, or :meth:`TuneGrid.for_lmi` for ``"lmi"``).
    saturation_s : float
        Longest total time, s, the setpoints may be limited at any point before a candidate is infeasible.
    progress : callable, optional
        ``progress(done, total)`` after each batch (``total`` grows with the refinement).

    Returns
    -------
    TuneResult

    Raises
    ------
    ValueError
        Bad arguments, or a trajectory whose feed-forward alone exceeds the limits.
    UnsafeGainError
        No candidate is feasible (the message names the best one and why it fails).
    rrlqr.validation.MissingExtraError
        ``design="lmi"`` without cvxpy.

    Examples
    --------
    >>> from rrlqr import vehicles
    >>> from rrlqr.tuning import TuneGrid, tune
    >>> small = TuneGrid(mu_relative=(0.1, 1.0), q_position_scale=(1.0, 10.0), q_velocity_scale=(1.0,),
    ...                  refine=0)
    >>> r = tune(vehicles.px4(), grid=small, samples=2)
    >>> r.margins.gain_margin >= 2 and r.margins.delay_margin_steps >= 2
    True
    """
    if design not in DESIGNS:
        raise ValueError(f"design must be one of {', '.join(DESIGNS)}, got {design!r}")
    if requirements is None:
        requirements = tuning_requirements(float(vehicle.model.dt))
    if not isinstance(requirements, MarginRequirements):
        raise ValueError("requirements must be a MarginRequirements")
    saturation_s = float(saturation_s)
    if not (math.isfinite(saturation_s) and saturation_s >= 0):
        raise ValueError(f"saturation_s must be a finite number >= 0, got {saturation_s}")
    if design == "lmi":
        from ._baselines import _cvxpy

        _cvxpy()  # MissingExtraError with the install hint, before any work
    grid = grid or (TuneGrid.for_lmi() if design == "lmi" else TuneGrid())
    t_start = time.perf_counter()
    lay = vehicle.layout
    pos_rows = [i for i, p in enumerate(lay.parsed) if p.kind == "position"]
    alpha = polytope_points(vehicle.model.V, samples, seed=seed)
    fl = _flight(vehicle, default_trajectory() if trajectory is None else trajectory, alpha,
                 limits or SetpointLimits())
    search = _Search(vehicle, design, fl, requirements, saturation_s, pos_rows, progress=progress)
    uses_mu = design in ("closed", "block")
    betas = grid.beta if design == "block" else (None,)
    mus = grid.mu_relative if uses_mu else (None,)
    coarse = [search.knobs(mu, qp, qv, r, b) for mu, qp, qv, r, b in itertools.product(
        mus, grid.q_position_scale, grid.q_velocity_scale, grid.r_scale, betas)]
    dims = [_axis(grid.mu_relative) if uses_mu else (np.zeros(1), 0.0), _axis(grid.q_position_scale),
            _axis(grid.q_velocity_scale), _axis(grid.r_scale)]
    searched = [i for i, (_, step) in enumerate(dims) if step > 0]
    per_round = 3 ** len(searched) - 1
    search.planned = len(coarse) + 1 + grid.refine * grid.centres * per_round
    if progress is not None:
        progress(0, search.planned)
    default_mu = vehicle.mu if design == vehicle.form else None
    if uses_mu and default_mu is not None:
        q_max = float(np.linalg.eigvalsh(np.asarray(vehicle.weights.Q)).max())
        base = Knobs(float(default_mu), 1.0, 1.0, 1.0, vehicle.beta if design == "block" else None,
                     float(default_mu) / q_max)
    else:
        base = search.knobs(1.0 if uses_mu else None, 1.0, 1.0, 1.0, betas[0])
    search.evaluate([base, *coarse], ["default"] + ["grid"] * len(coarse))
    for level in range(grid.refine):
        # centres by the vertex criterion (the other points are flown once, for the contenders, at the end)
        feasible = sorted((i for i in range(search.count) if search.screened(i)),
                          key=search.criterion)[:grid.centres]
        if not feasible:
            break
        local = []
        for i in feasible:
            lc = _log_knobs(search.knobs_[i])
            for off in itertools.product(*[(-1, 0, 1) if j in searched else (0,) for j in range(4)]):
                if any(off):
                    lv = [lc[j] + off[j] * dims[j][1] / 2 ** (level + 1) for j in range(4)]
                    local.append(search.knobs(math.exp(lv[0]) if uses_mu else None, math.exp(lv[1]),
                                              math.exp(lv[2]), math.exp(lv[3]), search.knobs_[i].beta))
        search.evaluate(local, [f"refine {level + 1}"] * len(local))
    search.evaluate([], [], final=True)
    rate = search.count / max(search.batch_s, 1e-9)
    # full margins on the best screened candidates, in criterion order, until one passes
    order = sorted((i for i in range(search.count) if search.full(i) and search.screened(i)),
                   key=search.criterion)
    rows = {}
    chosen: int | None = None
    for i in order[:grid.finalists]:
        K = _final_gain(vehicle, design, search.knobs_[i], pos_rows, search.K[i])
        m = stability_margins(vehicle.model, K, **search_bounds(requirements))
        failed = m.failures(requirements)
        rows[i] = search.candidate(i, m, failed)
        if not failed:
            chosen = i
            break
    candidates = tuple(rows.get(i) or search.candidate(i) for i in range(search.count))
    if progress is not None:
        progress(search.count, search.count)
    if chosen is None:
        ranked = sorted((c for c in candidates if not c.feasible and math.isfinite(c.criterion_m)),
                        key=lambda c: c.criterion_m)
        why = "none has a stable design" if not ranked else (
            f"the best ({ranked[0].knobs.describe()}, RMS {ranked[0].criterion_m:.3g} m): {ranked[0].reason}")
        raise UnsafeGainError(f"no {design} candidate of {search.count} meets the requirements; {why}")
    c = candidates[chosen]
    K = _final_gain(vehicle, design, c.knobs, pos_rows, search.K[chosen])
    crit = float(_simulate(fl, K[None])[0][0].max())
    return TuneResult(design, c.knobs, c.knobs.weights(vehicle.weights, pos_rows), K, crit, c.margins,
                      requirements, candidates, chosen, search.count, rate, time.perf_counter() - t_start,
                      len(alpha), vehicle)


def _final_gain(vehicle: Any, design: str, knobs: Knobs, pos_rows: list[int],
                batch_K: np.ndarray) -> np.ndarray:
    """The chosen gain as the library's own design computes it (the batched one for the LMI design)."""
    w = knobs.weights(vehicle.weights, pos_rows)
    if design == "lqr":
        return nominal_lqr(vehicle.model, w)
    if design in ("closed", "block"):
        return _design(vehicle.model, w, form=design, mu=float(knobs.mu), beta=knobs.beta,
                       method="doubling").K
    return np.asarray(batch_K)
