"""Identification of the velocity loop and of its uncertainty polytope from flight data (pure numerics).

Arrays in, model out, no I/O: the log readers live at the vehicle edge (:mod:`offboard.logs`) and hand
over :class:`FlightSeries`.

Pipeline of :func:`identify`:

1. :func:`resample`: each series onto the model's grid ``dt``, airborne samples only, in contiguous segments.
   The setpoint is held (zero-order hold, what an autopilot does with it); measurements are interpolated
   linearly. A log slower than ``1 / dt`` carries nothing above its own Nyquist frequency: the result says so.
2. Per axis (setpoint -> velocity), :func:`rrlqr.identify.fit_axis`: first order with delay and second order,
   output-error fits; order and delay chosen by the simulation fit on held-out blocks (NRMSE %).
3. Per log (and window, ``windows`` per log), the chosen structure fitted again: one estimate per source.
4. :func:`coefficient_polytope`: vertices covering the estimates (hull or box), with a cap on V.
5. :func:`realize`: the polytopic model with named states (:mod:`rrlqr._layout`), its nominal at the
   estimates' centroid.

>>> import numpy as np
>>> from rrlqr.identify import FlightSeries, identify
>>> t = np.arange(0, 30, 0.01); u = np.sign(np.sin(0.7 * t)) * 0.5
>>> v = np.zeros_like(t)
>>> for k in range(len(t) - 1): v[k + 1] = 0.97 * v[k] + 0.03 * 0.9 * u[k]
>>> sp = np.zeros((len(t), 4)); sp[:, 0] = u; vel = np.zeros((len(t), 3)); vel[:, 0] = v
>>> s = FlightSeries(t, sp, vel, np.zeros((len(t), 3)), np.zeros(len(t)), np.ones(len(t), bool))
>>> r = identify([s], dt=0.01, axes=["vn"])
>>> round(r.axes["vn"].gain, 2), round(r.axes["vn"].time_constant_s, 3)
(0.9, 0.328)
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
    AxisFit,
    NotExcitedError,
    fit_axis,
    fit_structure,
    nrmse_fit_percent,
    simulate,
    static_gain,
    time_constant_s,
)
from ._polytope import PolytopeFit, coefficient_polytope, inside
from ._realize import AxisStructure, layout_of, realize

__all__ = [
    "AxisFit",
    "AxisReport",
    "AxisStructure",
    "FlightSeries",
    "Identification",
    "NotExcitedError",
    "PolytopeFit",
    "Segment",
    "coefficient_polytope",
    "fit_axis",
    "fit_structure",
    "identify",
    "inside",
    "layout_of",
    "nrmse_fit_percent",
    "realize",
    "resample",
    "simulate",
    "static_gain",
    "time_constant_s",
]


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
    """What :func:`identify` found for one axis (the ``identification`` section of a model file)."""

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

    def as_dict(self, dt: float) -> dict[str, Any]:
        """The per-axis entry of a model file's ``identification`` section."""
        return {"order": self.order, "delay_steps": self.delay_steps, "delay_s": self.delay_steps * dt,
                "nominal": {"gain": self.gain, "time_constant_s": self.time_constant_s},
                "range": {"gain": list(self.gain_range), "time_constant_s": list(self.time_constant_range_s)},
                "fit_percent": self.fit_percent, "samples": self.samples,
                "estimates": [{"gain": g, "time_constant_s": tc} for g, tc in self.estimates],
                "candidates": [{"order": o, "delay_steps": d, "fit_percent": f}
                               for o, d, f in self.candidates]}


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
        Resampling notes, one per source.
    refused : dict of str to str
        Axes left out, with the reason (not excited).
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
                             "coverage": self.polytope.coverage,
                             "covered": [bool(c) for c in self.polytope.covered],
                             "inflation": self.polytope.inflation, "reduction": self.polytope.reduction,
                             "range_over_estimates": {
                                 a: {"gain": _span_ratio(r.gain_range, [e[0] for e in r.estimates]),
                                     "time_constant_s": _span_ratio(r.time_constant_range_s,
                                                                    [e[1] for e in r.estimates])}
                                 for a, r in self.axes.items()}}}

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


def identify(series: Sequence[FlightSeries], *, dt: float, axes: Sequence[str] | None = None,
             max_order: int = 2, max_delay_steps: int = 5, windows: int = 1, kind: str = "hull",
             max_vertices: int = 16, block_s: float = 2.0, min_excitation: float = 0.05,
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
        an error (:class:`NotExcitedError`); by default every excited axis is identified and the others are
        listed in ``refused``.
    max_order : {1, 2}
    max_delay_steps : int
        Largest delay tried, samples of ``dt``.
    windows : int
        Estimates per log: each axis's excited stretch of each log is cut into this many windows of equal
        length (an axis excited after another, as ``offboard excite`` does, still gets them all); a window
        that does not excite an axis contributes the estimate from all the data for it.
    kind : {"hull", "box"}
        Polytope construction (:func:`coefficient_polytope`).
    max_vertices : int
        Cap on V.
    block_s : float
        Block length of the held-out split, s.
    min_excitation : float
        Smallest setpoint standard deviation that counts as excitation (m/s, rad/s).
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
    ValueError
        No airborne data, bad options.
    """
    if not series:
        raise ValueError("no flight data")
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt must be a positive number, got {dt}")
    if int(windows) < 1:
        raise ValueError(f"windows must be >= 1, got {windows}")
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
            fits[a] = fit_axis([s.setpoint[:, c] for s in all_segments],
                               [s.rates[:, c] for s in all_segments], dt=dt, max_order=max_order,
                               max_delay_steps=max_delay_steps, block_s=block_s,
                               min_excitation=min_excitation, name=a, groups=groups)
        except NotExcitedError as exc:
            if explicit:
                raise
            refused[a] = str(exc)
        if progress is not None:
            progress(f"axis {a}: " + (f"order {fits[a].order}, delay {fits[a].delay_steps}" if a in fits
                                      else "not excited"))
    if not fits:
        raise NotExcitedError("no axis is excited: " + "; ".join(refused.values()))
    structures = [AxisStructure(a, fits[a].order, fits[a].delay_steps) for a in fits]
    estimates = []
    tail = round(2.0 / dt)
    for g, segs in enumerate(per_source):
        rows: list[list[np.ndarray]] = [[] for _ in range(int(windows))]
        for st in structures:
            c = AXES.index(st.axis)
            if windows == 1:
                rows[0].append(fits[st.axis].group_thetas.get(g, fits[st.axis].theta))
                continue
            for w, (u, y) in enumerate(_windows(segs, c, int(windows), threshold=min_excitation,
                                                 tail_steps=tail)):
                if not u or np.std(np.concatenate(u)) < min_excitation:
                    rows[w].append(fits[st.axis].theta)  # this window says nothing about the axis
                else:
                    rows[w].append(fit_structure(u, y, order=st.order, delay_steps=st.delay_steps, dt=dt))
        estimates.extend(np.concatenate(r) for r in rows)
    E = np.array(estimates)
    bounds = np.cumsum([0] + [s.n_coefficients for s in structures])
    slices = [slice(bounds[i], bounds[i + 1]) for i in range(len(structures))]
    poly = coefficient_polytope(E, slices, kind=kind, max_vertices=max_vertices)  # type: ignore[arg-type]
    model, layout, weights = realize(structures, poly.nominal, poly.vertices, dt=dt, name=name)
    reports = {}
    for st, sl in zip(structures, slices, strict=True):
        o = st.order
        g = [static_gain(v[sl], o) for v in poly.vertices]
        tc = [time_constant_s(v[sl], o, dt) for v in poly.vertices]
        est = tuple((static_gain(e[sl], o), time_constant_s(e[sl], o, dt)) for e in E)
        f = fits[st.axis]
        reports[st.axis] = AxisReport(st.axis, o, st.delay_steps, static_gain(poly.nominal[sl], o),
                                      time_constant_s(poly.nominal[sl], o, dt), (min(g), max(g)),
                                      (min(tc), max(tc)), f.fit_percent, f.samples, est, f.candidates)
    return Identification(model, layout, weights, reports, poly, structures, [s.source for s in series],
                          notes, refused,
                          {s.source: segs for s, segs in zip(series, per_source, strict=True)})
