"""Identification of the velocity loop and of its uncertainty polytope from flight data (pure numerics).

Arrays in, model out, no I/O: the log readers live at the vehicle edge (:mod:`offboard.logs`) and hand
over :class:`FlightSeries`.

Pipeline of :func:`identify`:

1. :func:`resample`: each series onto the model's grid ``dt``, airborne samples only, in contiguous segments.
   The setpoint is held (zero-order hold, what an autopilot does with it); measurements are interpolated
   linearly. A log slower than ``1 / dt`` carries nothing above its own Nyquist frequency: the result says so.
2. Per axis (setpoint -> velocity), :func:`rrlqr.identify.fit_axis`: first order with delay and second order
   (real and complex poles), output-error fits; order and delay chosen by the simulation fit on held-out
   blocks (NRMSE %).
3. Plausibility (:func:`implausibility`): an axis whose fit has a non-positive static gain, a time constant
   or damping at the bound of the search, or a held-out fit below ``min_fit_percent`` is refused, with the
   reason; asked for explicitly (``axes``), that is an error (:class:`ImplausibleFitError`), as an axis
   without excitation is.
4. Per log (and window, ``windows`` per log), the chosen structure fitted again with its covariance
   (:func:`estimate_structure`): one estimate per source; an implausible one is left out with a note.
5. :func:`confidence_polytope`: vertices covering every estimate's ``confidence`` region plus the declared
   ``gain_range`` / ``tau_range``, under the cap ``max_vertices`` (an outer approximation when needed, never
   an error), clipped to stable models with positive gains. One estimate gives a polytope too. A direction
   of an estimate's region that its covariance does not resolve (a relative standard deviation beyond
   :data:`rrlqr.identify.UNRESOLVED_SD`) is held at the estimate; the polytope's description and a note name
   the estimate.
6. :func:`realize`: the polytopic model with named states (:mod:`rrlqr._layout`), its nominal at the mean of
   the logs' whole-data estimates.

>>> import numpy as np
>>> from rrlqr.identify import FlightSeries, identify
>>> t = np.arange(0, 30, 0.01); u = np.sign(np.sin(0.7 * t)) * 0.5
>>> v = np.zeros_like(t)
>>> for k in range(len(t) - 1): v[k + 1] = 0.97 * v[k] + 0.03 * 0.9 * u[k]
>>> v += np.random.default_rng(0).normal(0, 0.01, len(t))  # measurement noise
>>> sp = np.zeros((len(t), 4)); sp[:, 0] = u; vel = np.zeros((len(t), 3)); vel[:, 0] = v
>>> s = FlightSeries(t, sp, vel, np.zeros((len(t), 3)), np.zeros(len(t)), np.ones(len(t), bool))
>>> r = identify([s], dt=0.01, axes=["vn"])
>>> round(r.axes["vn"].gain, 2), round(r.axes["vn"].time_constant_s, 3), r.model.V
(0.9, 0.329, 4)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._layout import AXES, Layout
from .._model import PolytopicModel, Weights
from ._fit import (
    DAMPING_MIN,
    MAX_DELAY_STEPS,
    TAU_MAX_S,
    AxisFit,
    NotExcitedError,
    StructureEstimate,
    damping_natural_frequency,
    estimate_structure,
    fit_axis,
    fit_structure,
    implausibility,
    nrmse_fit_percent,
    simulate,
    static_gain,
    step_overshoot_percent,
    time_constant_s,
)
from ._polytope import UNRESOLVED_SD, PolytopeFit, coefficient_polytope, confidence_polytope, inside
from ._realize import AxisStructure, coefficients_of, layout_of, polytopic_model, realize, with_coefficients

__all__ = [
    "DAMPING_MIN",
    "MAX_DELAY_STEPS",
    "TAU_MAX_S",
    "UNRESOLVED_SD",
    "AxisFit",
    "AxisReport",
    "AxisStructure",
    "FlightSeries",
    "Identification",
    "ImplausibleFitError",
    "NotExcitedError",
    "PolytopeFit",
    "Segment",
    "StructureEstimate",
    "coefficient_polytope",
    "coefficients_of",
    "confidence_polytope",
    "damping_natural_frequency",
    "estimate_structure",
    "fit_axis",
    "fit_structure",
    "identify",
    "implausibility",
    "inside",
    "layout_of",
    "nrmse_fit_percent",
    "polytopic_model",
    "realize",
    "resample",
    "simulate",
    "static_gain",
    "step_overshoot_percent",
    "time_constant_s",
    "with_coefficients",
]


class ImplausibleFitError(ValueError):
    """An axis asked for whose fit cannot be its velocity loop (the message gives the reason)."""


@dataclass(frozen=True, eq=False)
class FlightSeries:
    """One flight log, whatever it was read from: samples at the log's own times.

    Attributes
    ----------
    time_s : (N,) ndarray
        Increasing sample times, s.
    setpoint : (N, 4) ndarray
        Velocity setpoint north, east, down (m/s) and yaw rate (rad/s) in force at each time (NaN: none).
    velocity_ned_m_s : (N, 3) ndarray
        Measured velocity, m/s.
    position_ned_m : (N, 3) ndarray
        Measured position, m.
    yaw_rad : (N,) ndarray
        Measured heading, rad.
    airborne : (N,) bool ndarray
        The vehicle is in the air (and under the setpoint's control, where the log says so).
    yaw_rate_rad_s : (N,) ndarray or None
        Measured yaw rate, rad/s; None: derived from ``yaw_rad`` by finite differences.
    source : str
        Where the data came from (file name).
    note : str
        What the reader did (rates, topics, resampling).
    """

    time_s: np.ndarray
    setpoint: np.ndarray
    velocity_ned_m_s: np.ndarray
    position_ned_m: np.ndarray
    yaw_rad: np.ndarray
    airborne: np.ndarray
    yaw_rate_rad_s: np.ndarray | None = None
    source: str = "data"
    note: str = ""

    def __post_init__(self) -> None:
        t = np.asarray(self.time_s, dtype=float).reshape(-1)
        n = len(t)
        shapes = {"setpoint": (n, 4), "velocity_ned_m_s": (n, 3), "position_ned_m": (n, 3), "yaw_rad": (n,),
                  "airborne": (n,)}
        object.__setattr__(self, "time_s", t)
        for key, shape in shapes.items():
            a = np.asarray(getattr(self, key), dtype=bool if key == "airborne" else float)
            if a.shape != shape:
                raise ValueError(f"{key} must have shape {shape}, got {a.shape}")
            object.__setattr__(self, key, a)
        if self.yaw_rate_rad_s is not None:
            r = np.asarray(self.yaw_rate_rad_s, dtype=float)
            if r.shape != (n,):
                raise ValueError(f"yaw_rate_rad_s must have shape {(n,)}, got {r.shape}")
            object.__setattr__(self, "yaw_rate_rad_s", r)
        if n and not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)):
            raise ValueError(f"{self.source}: sample times must be finite and increasing")

    @property
    def rate_hz(self) -> float:
        """Median sample rate of the measurements, Hz."""
        return 1.0 / float(np.median(np.diff(self.time_s))) if len(self.time_s) > 1 else float("nan")

    def measured_rates(self) -> np.ndarray:
        """``(N, 4)``: velocity north, east, down and yaw rate."""
        if self.yaw_rate_rad_s is not None:
            r = self.yaw_rate_rad_s
        elif len(self.time_s) > 1:
            r = np.gradient(np.unwrap(self.yaw_rad), self.time_s)
        else:
            r = np.zeros(len(self.time_s))
        return np.column_stack([self.velocity_ned_m_s, r])


@dataclass(frozen=True)
class Segment:
    """A contiguous airborne stretch on the model grid: ``setpoint (K, 4)``, ``rates (K, 4)`` (m/s, rad/s)."""

    start_s: float
    setpoint: np.ndarray
    rates: np.ndarray


def resample(series: FlightSeries, dt: float, *, min_segment_s: float = 1.0) -> tuple[list[Segment], str]:
    """Airborne segments of ``series`` on a uniform grid of step ``dt``.

    The setpoint is held from its last sample (zero-order hold), measurements are interpolated linearly;
    a gap longer than 5 log periods (or 0.5 s) or a change of the airborne flag ends a segment. Segments
    shorter than ``min_segment_s`` are dropped.

    Returns
    -------
    segments : list of Segment
    note : str
        How the data were resampled (honest about a log slower than the grid).
    """
    t = series.time_s
    if len(t) < 2:
        return [], "fewer than two samples"
    log_dt = float(np.median(np.diff(t)))
    gap = max(5 * log_dt, 0.5)
    rates = series.measured_rates()
    ok = series.airborne & np.all(np.isfinite(rates), axis=1)
    segs: list[Segment] = []
    # runs of consecutive usable samples without long gaps
    breaks = np.flatnonzero(~ok | np.r_[True, np.diff(t) > gap])
    starts = []
    i = 0
    while i < len(t):
        if not ok[i]:
            i += 1
            continue
        j = i + 1
        while j < len(t) and ok[j] and t[j] - t[j - 1] <= gap:
            j += 1
        starts.append((i, j))
        i = j
    del breaks
    for i, j in starts:
        t0, t1 = t[i], t[j - 1]
        if t1 - t0 < min_segment_s:
            continue
        grid = t0 + dt * np.arange(math.floor((t1 - t0) / dt + 1e-9) + 1)
        sp = series.setpoint[i:j]
        held = np.searchsorted(t[i:j], grid + 1e-9, side="right") - 1
        sp_grid = np.where(np.isfinite(sp[held]), sp[held], 0.0)
        r_grid = np.column_stack([np.interp(grid, t[i:j], rates[i:j, c]) for c in range(4)])
        segs.append(Segment(float(t0), sp_grid, r_grid))
    rate = 1.0 / log_dt
    if rate < 0.95 / dt:
        note = (f"{series.source}: logged at {rate:.3g} Hz, resampled to {1 / dt:.3g} Hz (setpoint held, "
                f"measurements interpolated linearly): the fit sees nothing above {rate / 2:.3g} Hz")
    else:
        note = f"{series.source}: {rate:.3g} Hz, on the {1 / dt:.3g} Hz grid"
    return segs, note


@dataclass(frozen=True)
class AxisReport:
    """What :func:`identify` found for one axis (the ``identification`` section of a model file).

    ``gain``, ``time_constant_s``, ``damping``, ``natural_frequency_rad_s`` (rad/s) and
    ``overshoot_percent`` (of a step) are the nominal's; ``damping`` and ``natural_frequency_rad_s`` are
    nan when its poles are real. ``gain_range`` and ``time_constant_range_s`` span the polytope's vertices;
    ``estimates`` holds ``(gain, time constant s)`` per estimate kept, ``estimate_sigmas`` their standard
    deviations (first-order propagation of the covariance), ``gain_sigma`` and ``time_constant_sigma_s``
    those of the nominal; ``left_out`` says which estimates were dropped and why.
    """

    axis: str
    order: int
    delay_steps: int
    gain: float
    time_constant_s: float
    gain_range: tuple[float, float]
    time_constant_range_s: tuple[float, float]
    fit_percent: float
    samples: int
    estimates: tuple[tuple[float, float], ...]
    candidates: tuple[tuple[int, int, float], ...]
    damping: float = float("nan")
    natural_frequency_rad_s: float = float("nan")
    overshoot_percent: float = float("nan")
    gain_sigma: float = float("nan")
    time_constant_sigma_s: float = float("nan")
    estimate_sigmas: tuple[tuple[float, float], ...] = ()
    left_out: tuple[str, ...] = ()

    @property
    def complex_poles(self) -> bool:
        """The nominal has a complex pole pair (damping and natural frequency defined)."""
        return math.isfinite(self.damping)

    def as_dict(self, dt: float) -> dict[str, Any]:
        """The per-axis entry of a model file's ``identification`` section."""
        def num(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        sig = self.estimate_sigmas or ((float("nan"), float("nan")),) * len(self.estimates)
        return {"order": self.order, "delay_steps": self.delay_steps, "delay_s": self.delay_steps * dt,
                "nominal": {"gain": self.gain, "time_constant_s": self.time_constant_s,
                            "damping": num(self.damping),
                            "natural_frequency_rad_s": num(self.natural_frequency_rad_s),
                            "overshoot_percent": num(self.overshoot_percent),
                            "gain_sigma": num(self.gain_sigma),
                            "time_constant_sigma_s": num(self.time_constant_sigma_s)},
                "range": {"gain": list(self.gain_range), "time_constant_s": list(self.time_constant_range_s)},
                "fit_percent": self.fit_percent, "samples": self.samples,
                "estimates": [{"gain": g, "time_constant_s": tc, "gain_sigma": num(sg),
                               "time_constant_sigma_s": num(st)}
                              for (g, tc), (sg, st) in zip(self.estimates, sig, strict=True)],
                "left_out": list(self.left_out),
                "candidates": [{"order": o, "delay_steps": d, "fit_percent": f}
                               for o, d, f in self.candidates]}

    def describe(self) -> str:
        """One line: structure, nominal with its standard deviations and range, poles, fit."""
        poles = (f"damping {self.damping:.3f}, natural frequency {self.natural_frequency_rad_s:.3f} rad/s"
                 if self.complex_poles else "real poles")
        return (f"{self.axis}: order {self.order}, delay {self.delay_steps} step(s); gain {self.gain:.3f} "
                f"+- {self.gain_sigma:.2g} [{self.gain_range[0]:.3f}, {self.gain_range[1]:.3f}], "
                f"time constant {self.time_constant_s:.3f} s +- {self.time_constant_sigma_s:.2g} "
                f"[{self.time_constant_range_s[0]:.3f}, {self.time_constant_range_s[1]:.3f}]; {poles}, "
                f"step overshoot {self.overshoot_percent:.1f} %; held-out simulation fit "
                f"{self.fit_percent:.1f} %, {self.samples} samples")


@dataclass(frozen=True, eq=False)
class Identification:
    """Result of :func:`identify`.

    Attributes
    ----------
    model : PolytopicModel
    layout : Layout
    weights : Weights
    axes : dict of str to AxisReport
    polytope : PolytopeFit
    structures : list of AxisStructure
    sources : list of str
    notes : list of str
        Resampling notes, one per source; estimates left out; the comparison of ``vn`` and ``ve``.
    refused : dict of str to str
        Axes left out, with the reason (not excited, or a fit that cannot be the loop).
    segments : dict of str to list of Segment
        The data used, per source (for plots).
    """

    model: PolytopicModel
    layout: Layout
    weights: Weights
    axes: dict[str, AxisReport]
    polytope: PolytopeFit
    structures: list[AxisStructure]
    sources: list[str]
    notes: list[str]
    refused: dict[str, str]
    segments: dict[str, list[Segment]] = field(repr=False, default_factory=dict)

    def section(self) -> dict[str, Any]:
        """The ``identification`` section of the model file."""
        dt = self.model.dt
        return {"axes": {a: r.as_dict(dt) for a, r in self.axes.items()},
                "sources": list(self.sources), "notes": list(self.notes), "refused": dict(self.refused),
                "polytope": {"kind": self.polytope.kind, "vertices": int(self.model.V),
                             "covers": self.polytope.description,
                             "confidence": self.polytope.confidence,
                             "construction": {a: self.polytope.construction.get(i, "")
                                              for i, a in enumerate(self.axes)},
                             "clipped": self.polytope.clipped,
                             "coverage": self.polytope.coverage,
                             "covered": [bool(c) for c in self.polytope.covered],
                             "inflation": self.polytope.inflation, "reduction": self.polytope.reduction,
                             "range_over_estimates": {
                                 a: {"gain": _span_ratio(r.gain_range, [e[0] for e in r.estimates]),
                                     "time_constant_s": _span_ratio(r.time_constant_range_s,
                                                                    [e[1] for e in r.estimates])}
                                 for a, r in self.axes.items()}}}

    def check_design(self, requirements: Any = None) -> Any:
        """Design the gain the model file asks for (closed form, ``mu = 1``) and require its margins.

        Parameters
        ----------
        requirements : rrlqr.MarginRequirements, optional
            Default: :data:`rrlqr.DEFAULT_REQUIREMENTS`.

        Returns
        -------
        rrlqr.StabilityMargins

        Raises
        ------
        rrlqr.UnsafeGainError
            The gain misses a requirement (one line), or the design does not converge.
        """
        from .._margins import DEFAULT_REQUIREMENTS, UnsafeGainError, require_margins
        from .._riccati import design

        try:
            K = design(self.model, self.weights, form="closed", mu=1.0).K
        except np.linalg.LinAlgError as exc:
            raise UnsafeGainError(f"no gain for the identified model: {str(exc).splitlines()[0]}") from None
        try:
            return require_margins(self.model, K,
                                   DEFAULT_REQUIREMENTS if requirements is None else requirements,
                                   what="the gain designed on the identified model (closed form, mu 1)")
        except UnsafeGainError as exc:
            spans = ", ".join(f"{a} gain [{r.gain_range[0]:.3g}, {r.gain_range[1]:.3g}] time constant "
                              f"[{r.time_constant_range_s[0]:.3g}, {r.time_constant_range_s[1]:.3g}] s"
                              for a, r in self.axes.items())
            raise UnsafeGainError(f"{exc} (designed for a polytope that spans {spans}; a longer "
                                  "excitation narrows it)") from None

    def vehicle(self, *, name: str | None = None) -> Any:
        """The identified model as a :class:`rrlqr.vehicles.VehicleModel` (setpoints in m/s, closed form,
        ``mu = 1``), what ``offboard fly --model`` builds from the model file."""
        from ..vehicles import VehicleModel

        return VehicleModel(name or self.model.name, self.model, self.weights, "closed", 1.0, None, "m/s",
                            np.ones(self.layout.m), "identified from " + ", ".join(self.sources), self.layout)

    def model_file(self, *, name: str | None = None) -> dict[str, Any]:
        """A model file (JSON-ready mapping) that ``rrlqr design`` and ``offboard fly --model`` read."""
        m = self.model
        return {"name": name or m.name, "dt": m.dt, "states": list(self.layout.states),
                "inputs": list(self.layout.inputs), "F0": m.F0.tolist(), "G0": m.G0.tolist(),
                "F": m.F.tolist(), "G": m.G.tolist(), "Q": self.weights.Q.tolist(),
                "R": self.weights.R.tolist(), "P0": self.weights.P0.tolist(), "form": "closed", "mu": 1.0,
                "identification": self.section()}


def _span_ratio(rng: tuple[float, float], values: list[float]) -> float | None:
    span = max(values) - min(values)
    return None if span <= 0 else float((rng[1] - rng[0]) / span)


def _windows(segments: list[Segment], column: int, windows: int, *, threshold: float,
             tail_steps: int) -> list[tuple[list[np.ndarray], list[np.ndarray]]]:
    """One source's data for one axis in ``windows`` windows of its excited stretch.

    The excited stretch runs from the first to the last sample whose setpoint departs from its median by
    more than ``threshold`` (plus ``tail_steps`` for the response to settle); it is cut into windows of equal
    length, each a list of segment pieces. One window: all the data.
    """
    u_all = [s.setpoint[:, column] for s in segments]
    y_all = [s.rates[:, column] for s in segments]
    if windows == 1:
        return [(u_all, y_all)]
    u_cat = np.concatenate(u_all)
    active = np.flatnonzero(np.abs(u_cat - np.median(u_cat)) > threshold)
    lo, hi = ((int(active[0]), min(int(active[-1]) + tail_steps, len(u_cat))) if len(active)
              else (0, len(u_cat)))
    edges = np.linspace(lo, hi, windows + 1).round().astype(int)
    starts = np.cumsum([0] + [len(u) for u in u_all])
    out = []
    for w in range(windows):
        us, ys = [], []
        for k, (u, y) in enumerate(zip(u_all, y_all, strict=True)):
            a, b = max(edges[w] - starts[k], 0), min(edges[w + 1] - starts[k], len(u))
            if b - a >= 2:
                us.append(u[a:b])
                ys.append(y[a:b])
        out.append((us, ys))
    return out


def _sigma(f: Callable[[np.ndarray], float], theta: np.ndarray, cov: np.ndarray) -> float:
    """Standard deviation of ``f(theta)`` by first-order propagation of ``cov`` (central differences)."""
    g = np.zeros(len(theta))
    for i in range(len(theta)):
        h = 1e-6 * max(1.0, abs(theta[i]))
        e = np.zeros(len(theta))
        e[i] = h
        g[i] = (f(theta + e) - f(theta - e)) / (2 * h)
    v = float(g @ cov @ g)
    return math.sqrt(v) if v >= 0 and math.isfinite(v) else float("nan")


def _compare(a: AxisReport, b: AxisReport) -> str:
    """One line comparing two axes that should agree (gain, time constant or natural frequency, %)."""
    def pct(x: float, y: float) -> float:
        return 100.0 * abs(x - y) / max(abs(x), abs(y), 1e-12)

    parts = [f"gain {a.gain:.3f} vs {b.gain:.3f} ({pct(a.gain, b.gain):.1f} %)"]
    if a.complex_poles and b.complex_poles:
        parts.append(f"natural frequency {a.natural_frequency_rad_s:.3f} vs {b.natural_frequency_rad_s:.3f} "
                     f"rad/s ({pct(a.natural_frequency_rad_s, b.natural_frequency_rad_s):.1f} %)")
    parts.append(f"time constant {a.time_constant_s:.3f} vs {b.time_constant_s:.3f} s "
                 f"({pct(a.time_constant_s, b.time_constant_s):.1f} %)")
    if (a.order, a.delay_steps) != (b.order, b.delay_steps):
        parts.append(f"structure order {a.order} delay {a.delay_steps} vs order {b.order} delay "
                     f"{b.delay_steps}")
    return f"{a.axis} vs {b.axis} (loops that usually agree): " + ", ".join(parts)


def identify(series: Sequence[FlightSeries], *, dt: float, axes: Sequence[str] | None = None,
             max_order: int = 2, max_delay_steps: int = 5, windows: int = 1, kind: str = "hull",
             max_vertices: int = 16, block_s: float = 2.0, min_excitation: float = 0.05,
             confidence: float = 0.95, gain_range: tuple[float, float] = (1.0, 1.0),
             tau_range: tuple[float, float] = (1.0, 1.0), min_fit_percent: float = 50.0,
             name: str = "identified", progress: Callable[[str], None] | None = None) -> Identification:
    """Identify the velocity loop per axis and its polytope from flight data.

    Parameters
    ----------
    series : sequence of FlightSeries
        One per log; each log (or window of one, see ``windows``) gives one parameter estimate.
    dt : float
        Sample time of the model (the control period), s.
    axes : sequence of str, optional
        Axes to identify among ``vn, ve, vd, yaw_rate``. Given explicitly, an axis without excitation is
        an error (:class:`NotExcitedError`), and so is one whose fit is implausible
        (:class:`ImplausibleFitError`); by default every excited, plausible axis is identified and the
        others are listed in ``refused`` with the reason.
    max_order : {1, 2}
    max_delay_steps : int
        Largest delay tried, samples of ``dt``.
    windows : int
        Estimates per log: each axis's excited stretch of each log is cut into this many windows of equal
        length (an axis excited after another, as ``offboard excite`` does, still gets them all); a window
        that does not excite an axis, or whose estimate is implausible, gives no estimate of it (a log
        none of whose windows does: the whole log's estimate).
    kind : {"hull", "box"}
        Polytope construction (:func:`confidence_polytope`).
    max_vertices : int
        Cap on V: the polytope is reduced to an outer approximation under it (at least 5 for a
        second-order axis, 3 for a first-order one).
    block_s : float
        Block length of the held-out split, s.
    min_excitation : float
        Smallest setpoint standard deviation that counts as excitation (m/s, rad/s).
    confidence : float
        Per-axis confidence level of the estimates' regions the polytope covers, in (0, 1).
    gain_range, tau_range : (low, high)
        Declared variation on top of the estimates: multipliers of the static gain and of the time
        constants, ``0 < low <= 1 <= high`` (as :func:`rrlqr.vehicles.px4` takes them).
    min_fit_percent : float
        Floor on the held-out simulation fit of an axis, %.
    name : str
        Model name.
    progress : callable, optional
        Called with a short message after each stage.

    Returns
    -------
    Identification

    Raises
    ------
    NotExcitedError
        An axis asked for is not excited, or none is.
    ImplausibleFitError
        An axis asked for has an implausible fit, or every excited axis has.
    ValueError
        No airborne data, bad options.
    """
    if not series:
        raise ValueError("no flight data")
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt must be a positive number, got {dt}")
    if int(windows) < 1:
        raise ValueError(f"windows must be >= 1, got {windows}")
    if not math.isfinite(min_fit_percent) or min_fit_percent >= 100:
        raise ValueError(f"min_fit_percent must be a number below 100, got {min_fit_percent}")
    if not 0.0 < float(confidence) < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if kind not in ("hull", "box"):
        raise ValueError(f"kind must be 'hull' or 'box', got {kind!r}")
    if int(max_vertices) < 2 * max_order + 1:
        raise ValueError(f"max_vertices must be at least {2 * max_order + 1} for order {max_order} "
                         f"(a region of {2 * max_order} coefficients), got {max_vertices}")
    explicit = axes is not None
    wanted = list(AXES if axes is None else axes)
    for a in wanted:
        if a not in AXES:
            raise ValueError(f"unknown axis {a!r}: choose from {', '.join(AXES)}")
    per_source: list[list[Segment]] = []
    notes = []
    for s in series:
        segs, note = resample(s, dt)
        if not segs:
            raise ValueError(f"{s.source}: no airborne data (at least 1 s in the air is needed)")
        per_source.append(segs)
        notes.append(note)
    all_segments = [seg for segs in per_source for seg in segs]
    groups = [g for g, segs in enumerate(per_source) for _ in segs]
    fits: dict[str, AxisFit] = {}
    refused: dict[str, str] = {}
    for a in wanted:
        c = AXES.index(a)
        try:
            fit = fit_axis([s.setpoint[:, c] for s in all_segments], [s.rates[:, c] for s in all_segments],
                           dt=dt, max_order=max_order, max_delay_steps=max_delay_steps, block_s=block_s,
                           min_excitation=min_excitation, name=a, groups=groups)
        except NotExcitedError as exc:
            if explicit:
                raise
            refused[a] = str(exc)
        else:
            why = implausibility(fit.theta, fit.order, dt)
            if why is None and fit.fit_percent < min_fit_percent:
                why = f"held-out simulation fit {fit.fit_percent:.1f} % below the floor {min_fit_percent:g} %"
            if why is None:
                fits[a] = fit
            else:
                msg = (f"axis {a} (order {fit.order}, delay {fit.delay_steps}): {why}: the fit is not its "
                       "velocity loop")
                if explicit:
                    raise ImplausibleFitError(msg)
                refused[a] = msg
        if progress is not None:
            progress(f"axis {a}: " + (f"order {fits[a].order}, delay {fits[a].delay_steps}" if a in fits
                                      else "refused"))
    if not fits:
        cls = NotExcitedError if all("not excited" in r or "does not vary" in r for r in refused.values()) \
            else ImplausibleFitError
        raise cls("no axis could be identified: " + "; ".join(refused.values()))
    structures = [AxisStructure(a, fits[a].order, fits[a].delay_steps) for a in fits]
    tail_steps = round(2.0 / dt)
    E_axes, C_axes, L_axes, nominals, left_out = [], [], [], [], {}
    for st in structures:
        c = AXES.index(st.axis)
        f = fits[st.axis]
        E, C, L, dropped = [], [], [], []
        whole = [g for g in f.group_thetas]
        for g, segs in enumerate(per_source):
            if g not in f.group_thetas:
                continue  # this log does not excite the axis
            src = series[g].source
            cands: list[tuple[str, StructureEstimate]] = []
            if windows == 1:
                cands.append((src, StructureEstimate(f.group_thetas[g], f.group_covariances[g],
                                                     f.train_fit_percent, f.samples)))
            else:
                for w, (u, y) in enumerate(_windows(segs, c, int(windows), threshold=min_excitation,
                                                     tail_steps=tail_steps)):
                    if u and np.std(np.concatenate(u)) >= min_excitation:
                        cands.append((f"{src} window {w + 1}/{windows}",
                                      estimate_structure(u, y, order=st.order, delay_steps=st.delay_steps,
                                                         dt=dt)))
            kept = 0
            for label, est in cands:
                why = implausibility(est.theta, st.order, dt)
                if why is None:
                    E.append(est.theta)
                    C.append(est.covariance)
                    L.append(label)
                    kept += 1
                else:
                    dropped.append(f"{label}: {why}")
            if not kept and windows > 1:  # no window says anything plausible: the whole log speaks for it
                why = implausibility(f.group_thetas[g], st.order, dt)
                if why is None:
                    E.append(f.group_thetas[g])
                    C.append(f.group_covariances[g])
                    L.append(src)
                    dropped.append(f"{src}: no window gave a plausible estimate, the whole log's stands")
        if not E:
            msg = f"axis {st.axis}: no plausible estimate ({'; '.join(dropped)})"
            if explicit:
                raise ImplausibleFitError(msg)
            refused[st.axis] = msg
            continue
        plausible = [f.group_thetas[g] for g in whole
                     if implausibility(f.group_thetas[g], st.order, dt) is None]
        nominals.append(np.mean(plausible, axis=0) if plausible else np.mean(E, axis=0))
        E_axes.append(np.array(E))
        C_axes.append(np.array(C))
        L_axes.append(L)
        left_out[st.axis] = tuple(dropped)
        notes.extend(f"{st.axis}: estimate left out: {d}" for d in dropped)
    structures = [st for st in structures if st.axis in left_out]
    if not structures:
        raise ImplausibleFitError("no axis could be identified: " + "; ".join(refused.values()))
    poly = confidence_polytope(E_axes, C_axes, [st.order for st in structures], dt=dt, confidence=confidence,
                               kind=kind, max_vertices=max_vertices,  # type: ignore[arg-type]
                               gain_range=gain_range, tau_range=tau_range, nominal=nominals,
                               names=[st.axis for st in structures], labels=L_axes)
    notes.extend(f"region not resolved: {u}" for u in poly.unresolved)
    model, layout, weights = realize(structures, poly.nominal, poly.vertices, dt=dt, name=name)
    bounds = np.cumsum([0] + [s.n_coefficients for s in structures])
    reports = {}
    for i, st in enumerate(structures):
        o = st.order
        sl = slice(bounds[i], bounds[i + 1])
        f = fits[st.axis]
        g = [static_gain(v[sl], o) for v in poly.vertices]
        tc = [time_constant_s(v[sl], o, dt) for v in poly.vertices]
        nom = poly.nominal[sl]
        cov = sum(f.group_covariances[k] for k in f.group_thetas) / len(f.group_thetas) ** 2

        def gain_of(th: np.ndarray, o: int = o) -> float:
            return static_gain(th, o)

        def tau_of(th: np.ndarray, o: int = o) -> float:
            return time_constant_s(th, o, dt)

        est = tuple((gain_of(e), tau_of(e)) for e in E_axes[i])
        sig = tuple((_sigma(gain_of, e, cv), _sigma(tau_of, e, cv)) for e, cv in zip(E_axes[i], C_axes[i],
                                                                                  strict=True))
        zeta, wn = damping_natural_frequency(nom, o, dt)
        reports[st.axis] = AxisReport(st.axis, o, st.delay_steps, gain_of(nom), tau_of(nom), (min(g), max(g)),
                                      (min(tc), max(tc)), f.fit_percent, f.samples, est, f.candidates, zeta,
                                      wn, step_overshoot_percent(nom, o, dt), _sigma(gain_of, nom, cov),
                                      _sigma(tau_of, nom, cov), sig, left_out[st.axis])
    if "vn" in reports and "ve" in reports:
        notes.append(_compare(reports["vn"], reports["ve"]))
    return Identification(model, layout, weights, reports, poly, structures, [s.source for s in series],
                          notes, refused,
                          {s.source: segs for s, segs in zip(series, per_source, strict=True)})
