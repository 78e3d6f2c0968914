"""A flight campaign: one trajectory, a family of vehicles, several controllers, statistics.

The question it answers: over all the vehicles I will fly, does the robust gain track better and more safely
than what I would use otherwise? The pieces:

* **The family** (:class:`Family`): how the vehicles differ. On the ``linear`` plant (the mock flying the
  uncertain model itself, where the true polytope is known: the control experiment) a vehicle is an alpha
  sequence: frozen at a point of the simplex, or switching between points at random times, plus velocity
  process noise. Vehicle ``i`` of a campaign with seed ``s`` is drawn from ``SeedSequence([s, i])`` alone, so
  a larger campaign contains the smaller one.
* **The controllers** (:data:`CONTROLLERS`): ``rrlqr-closed`` and ``rrlqr-block`` (the robust regulator's two
  forms), ``lqr`` (the nominal model's LQR), ``lmi`` (the extended LMI of de Oliveira, Bernussou and Geromel
  on the same polytope), all four as velocity setpoints ``u = u_ff + K x``; ``px4`` (position, velocity and
  acceleration setpoints: the autopilot's position loop tracks; on the linear plant that loop is the mock's
  position P loop, ``v = v_ff + 1.0 (p_ref - p)``, documented in :mod:`sitl_mock._vehicle`); ``feedforward``
  (the reference velocity, no feedback). Gains are designed once, before the flights, and travel inside the
  flight specs.
* **A flight** (:func:`run_flight`) is a pure task: a :class:`FlightSpec` in (vehicle, controller, gain,
  trajectory, seeds), a :class:`FlightRecord` out. It runs the same :class:`~offboard.Flight`,
  :class:`~offboard.PymavlinkTransport` and :class:`sitl_mock.MockVehicle` code as ``offboard fly --fast``,
  on a :class:`~offboard.campaign._simnet.SimulatedLoop` (simulated clock, in-memory loopback UDP carrying
  the real MAVLink bytes), so the same spec gives the same record, bit for bit, in any process: which
  executor runs it does not matter. ``link="udp"`` flies the same spec over real loopback UDP in lockstep
  instead (the check that the simulated link changes nothing that matters).
* **Executors**: a local process pool (:func:`run_local`) or a Dask cluster (:func:`run_dask`).
* **Statistics** (:func:`summarize`): per controller, the median, 95th percentile and worst case of each
  metric over the scored flights, the outcomes, and the checks the campaign is meant to answer.

Per flight, over the tracking phase (from OFFBOARD to the end of the trajectory and its hold): RMS 3-D
position error (m), its maximum after the entry transient and its maximum in it apart (m; the rule of
:data:`offboard.flight.ENTRY_RULE`, :func:`offboard.flight.split_entry`, as in ``offboard fly``'s
summary and picture), RMS 3-D velocity error (m/s), setpoint effort (RMS of the norm of the
velocity setpoint sent, m/s; for ``px4`` the velocity feed-forward, the position loop's correction being
inside the vehicle), fraction of setpoints changed by the limits, the outcome (``completed``; ``aborted`` with
its cause, by the flight's supervisor or a refused command; ``crashed``: the vehicle touched the ground while
tracking or holding, or its physics diverged), and the wall time of the flight (s; the only field that
differs between two runs of one spec).
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import dataclasses
import math
import os
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Literal

import numpy as np

from rrlqr import design, nominal_lqr, read_mapping
from rrlqr.validation import check_keys
from rrlqr.vehicles import VehicleModel, px4
from trajectories import Figure8

from ..flight._controller import (
    PositionTrackingController,
    ReferenceVelocityController,
    SetpointLimits,
    TrackingController,
)
from ..flight._flight import ENTRY_RULE, Flight, FlightAborted, FlightConfig, split_entry
from ..flight._supervisor import AbortLimits
from ..transports._transport import CommandError, LinkError
from ._simnet import run_simulated

__all__ = [
    "CONTROLLERS", "METRICS", "CampaignResult", "Family", "FlightRecord", "FlightSpec", "Gains",
    "TrajectorySpec", "design_gains", "load_family", "make_specs", "run_dask", "run_flight", "run_local",
    "summarize",
]

Plant = Literal["linear", "multirotor"]
#: Controllers a campaign can fly, in table order.
CONTROLLERS = ("rrlqr-closed", "rrlqr-block", "lqr", "lmi", "px4", "feedforward")
#: Metrics of a flight that get statistics, with their units.
METRICS = {"rms_position_m": "m", "max_position_m": "m", "entry_position_m": "m", "rms_velocity_m_s": "m/s",
           "effort_m_s": "m/s", "saturated_fraction": "1"}
_GAIN_CONTROLLERS = ("rrlqr-closed", "rrlqr-block", "lqr", "lmi")
_CRASH_HEIGHT_M = 0.02
_SETTLED_M = 0.02


# -------------------------------------------------------------------------------------------------------
# The family
# -------------------------------------------------------------------------------------------------------
def _range(name: str, value: Any, *, low: float = 0.0) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"family: {name} must be [low, high], got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and low <= lo <= hi):
        raise ValueError(f"family: {name} must be finite with {low:g} <= low <= high, got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class TrajectorySpec:
    """The figure-8 every flight of a campaign follows (NED, around the take-off point).

    Attributes
    ----------
    period_s : float
        Seconds per lap.
    size_x_m, size_y_m : float
        Half-widths along north and east, m.
    altitude_m : float
        Height above the take-off point, m.
    laps : int
    """

    period_s: float = 12.0
    size_x_m: float = 2.0
    size_y_m: float = 1.0
    altitude_m: float = 2.0
    laps: int = 1

    def __post_init__(self) -> None:
        for name in ("period_s", "size_x_m", "size_y_m", "altitude_m"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"family: trajectory.{name} must be a positive number, got {v!r}")
        if not isinstance(self.laps, int) or self.laps < 1:
            raise ValueError(f"family: trajectory.laps must be an integer >= 1, got {self.laps!r}")

    def build(self) -> Figure8:
        """The :class:`trajectories.Figure8`."""
        return Figure8(period_s=self.period_s, amplitude_x_m=self.size_x_m, amplitude_y_m=self.size_y_m,
                       altitude_m=self.altitude_m, laps=self.laps)


@dataclass(frozen=True)
class Family:
    """How the vehicles of a campaign differ, and how the gains are designed.

    Attributes
    ----------
    alpha : {"frozen", "switching", "mixed"}
        Linear plant: alpha frozen at one simplex point per vehicle, switching between points, or each
        vehicle one or the other with probability 1/2.
    dirichlet : float
        Concentration of the simplex points drawn (1: uniform; below 1: near the vertices, where the worst
        cases are).
    switch_interval_s : (low, high)
        Linear plant, switching alpha: time between switches, uniform in this range, s.
    process_noise_m_s : (low, high)
        Linear plant: per-step standard deviation of the velocity process noise, uniform per vehicle, m/s.
    trajectory : TrajectorySpec
    tune : bool
        Each gain controller at its own knobs, chosen by the tuner on the design polytope
        (:func:`design_gains`); ``False``: the settings below and the vehicle's weights.
    mu_closed, mu_block, beta : float
        Design settings of ``rrlqr-closed`` (Theorem 1's mu_bar) and ``rrlqr-block`` (Lemma 3's mu, beta)
        when not tuned.
    max_speed_m_s, max_vertical_speed_m_s, max_yaw_rate_rad_s : float
        Setpoint limits of every controller.
    rate_hz : float
        Control and telemetry rate, Hz.
    min_altitude_m, abort_error_m, saturation_timeout_s, divergence_floor_m : float
        The flight supervisor's limits (:class:`offboard.AbortLimits`; defaults those of ``offboard fly``).
    airframe : str
        Multirotor plant: the airframe every vehicle is scaled from (``px4-sih``, ``hummingbird``,
        ``crazyflie`` or a rotorpy parameter file).
    mass_scale, drag_scale, motor_tau_scale, thrust_scale : (low, high)
        Multirotor plant: the factors on the true mass (payload, battery), drag, motor time constant and
        thrust coefficient (battery sag, propellers), uniform per vehicle; the plant's controller keeps the
        nominal airframe.
    wind_mean_m_s : (low, high)
        Multirotor plant: mean speed of the Dryden wind toward north, uniform per vehicle, m/s.
    excite_signal : {"prbs", "chirp", "steps"}
    excite_amplitude : float
        m/s (rad/s on yaw).
    excite_duration_s : float
        Per axis, s. The design share's excitation flights (``offboard excite``).
    identify_max_order : {1, 2}
    identify_polytope : {"hull", "box"}
    identify_max_vertices : int
        Identification settings (``offboard identify``).
    """

    alpha: Literal["frozen", "switching", "mixed"] = "mixed"
    dirichlet: float = 0.5
    switch_interval_s: tuple[float, float] = (0.5, 3.0)
    process_noise_m_s: tuple[float, float] = (0.0, 0.01)
    trajectory: TrajectorySpec = field(default_factory=TrajectorySpec)
    tune: bool = True
    mu_closed: float = 1.0
    mu_block: float = 1.0
    beta: float = 1.2
    max_speed_m_s: float = 5.0
    max_vertical_speed_m_s: float = 2.0
    max_yaw_rate_rad_s: float = 1.5
    rate_hz: float = 100.0
    min_altitude_m: float = AbortLimits.min_altitude_m
    abort_error_m: float = AbortLimits.abort_error_m
    saturation_timeout_s: float = AbortLimits.saturation_timeout_s
    divergence_floor_m: float = AbortLimits.divergence_floor_m
    airframe: str = "px4-sih"
    mass_scale: tuple[float, float] = (0.8, 1.3)
    drag_scale: tuple[float, float] = (0.5, 2.0)
    motor_tau_scale: tuple[float, float] = (0.7, 1.5)
    thrust_scale: tuple[float, float] = (0.9, 1.1)
    wind_mean_m_s: tuple[float, float] = (0.0, 4.0)
    excite_signal: str = "prbs"
    excite_amplitude: float = 0.5
    excite_duration_s: float = 6.0
    identify_max_order: int = 2
    identify_polytope: str = "hull"
    identify_max_vertices: int = 16

    def __post_init__(self) -> None:
        if self.alpha not in ("frozen", "switching", "mixed"):
            raise ValueError(f"family: alpha must be frozen, switching or mixed, got {self.alpha!r}")
        object.__setattr__(self, "switch_interval_s", _range("switch_interval_s", self.switch_interval_s,
                                                             low=1e-3))
        object.__setattr__(self, "process_noise_m_s", _range("process_noise_m_s", self.process_noise_m_s))
        for name in ("mass_scale", "drag_scale", "motor_tau_scale", "thrust_scale"):
            lo, hi = _range(name, getattr(self, name))
            if lo <= 0:
                raise ValueError(f"family: {name} must be > 0, got {getattr(self, name)!r}")
            object.__setattr__(self, name, (lo, hi))
        object.__setattr__(self, "wind_mean_m_s", _range("wind_mean_m_s", self.wind_mean_m_s))
        if self.excite_signal not in ("prbs", "chirp", "steps"):
            raise ValueError(f"family: excite_signal must be prbs, chirp or steps, got "
                             f"{self.excite_signal!r}")
        if self.identify_max_order not in (1, 2):
            raise ValueError(f"family: identify_max_order must be 1 or 2, got {self.identify_max_order!r}")
        if self.identify_polytope not in ("hull", "box"):
            raise ValueError(f"family: identify_polytope must be hull or box, got {self.identify_polytope!r}")
        least = 2 * self.identify_max_order + 1
        if not isinstance(self.identify_max_vertices, int) or self.identify_max_vertices < least:
            raise ValueError(f"family: identify_max_vertices must be an integer >= {least} (a region of "
                             f"{least - 1} coefficients per axis at identify_max_order "
                             f"{self.identify_max_order})")
        if not isinstance(self.tune, bool):
            raise ValueError(f"family: tune must be true or false, got {self.tune!r}")
        for name in ("dirichlet", "mu_closed", "mu_block", "max_speed_m_s", "max_vertical_speed_m_s",
                     "max_yaw_rate_rad_s", "rate_hz", "min_altitude_m", "abort_error_m",
                     "saturation_timeout_s", "divergence_floor_m", "excite_amplitude",
                     "excite_duration_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"family: {name} must be a positive number, got {v!r}")
        if not (isinstance(self.beta, int | float) and self.beta > 1):
            raise ValueError(f"family: beta must be > 1, got {self.beta!r}")
        if self.rate_hz > 250:
            raise ValueError("family: rate_hz must be at most 250")

    def limits(self) -> SetpointLimits:
        """The setpoint limits of every controller."""
        return SetpointLimits(self.max_speed_m_s, self.max_vertical_speed_m_s, self.max_yaw_rate_rad_s)

    def abort_limits(self) -> AbortLimits:
        """The supervisor's limits of every flight."""
        return AbortLimits(min_altitude_m=self.min_altitude_m, abort_error_m=self.abort_error_m,
                           saturation_timeout_s=self.saturation_timeout_s,
                           divergence_floor_m=self.divergence_floor_m)

    def design_model(self) -> VehicleModel:
        """The linear plant's true polytope (the built-in ``px4`` model), which its gains are designed for."""
        return px4(dt=1.0 / self.rate_hz)


#: Other names of family-file keys, suggested when a file uses them (Theorem 1's mu_bar is the closed form's).
_FAMILY_KEY_ALIASES = {"mu_bar": "mu_closed", "mu": "mu_closed"}


def load_family(path: str | Path | None) -> Family:
    """A :class:`Family` from a JSON or TOML file (keys as its attributes; ``[trajectory]`` a table), or the
    defaults for ``None``.

    Raises
    ------
    ValueError
        Unreadable file, a key that is not a :class:`Family` attribute (with the one it most likely
        means: the rule of every file of settings, :func:`rrlqr.validation.check_keys`), or a value out of
        range.
    """
    if path is None:
        return Family()
    p = Path(path)
    data = dict(read_mapping(p, what="family file"))
    where = f"the family file {p}"
    check_keys(data, [f.name for f in fields(Family)], where=where, aliases=_FAMILY_KEY_ALIASES)
    if "trajectory" in data:
        tr = data["trajectory"]
        if not isinstance(tr, dict):
            raise ValueError(f"{where}: trajectory must be a table with keys "
                             f"{', '.join(f.name for f in fields(TrajectorySpec))}")
        check_keys(tr, [f.name for f in fields(TrajectorySpec)],
                   where=f"the [trajectory] table of the family file {p}")
        data["trajectory"] = TrajectorySpec(**tr)
    for key in ("switch_interval_s", "process_noise_m_s", "mass_scale", "drag_scale", "motor_tau_scale",
                "thrust_scale", "wind_mean_m_s"):
        if key in data:
            data[key] = tuple(data[key]) if isinstance(data[key], list) else data[key]
    return Family(**data)


# -------------------------------------------------------------------------------------------------------
# Vehicles, gains, flight specs
# -------------------------------------------------------------------------------------------------------
def vehicle_seed(campaign_seed: int, index: int) -> int:
    """The mock's seed for vehicle ``index`` of a campaign (an integer in [0, 2^32))."""
    return int(np.random.SeedSequence([campaign_seed, index, 0]).generate_state(1)[0])


@dataclass(frozen=True)
class LinearVehicle:
    """One vehicle of the linear plant: how alpha moves, and the process noise.

    Attributes
    ----------
    index : int
    kind : {"frozen", "switching"}
    times_s : tuple of float
        Breakpoints of the piecewise-constant alpha, s (one entry, 0, when frozen).
    alphas : tuple of tuples
        Simplex point (V weights) from each breakpoint on.
    process_noise_m_s : float
        Per-step standard deviation of the velocity process noise, m/s.
    """

    index: int
    kind: str
    times_s: tuple[float, ...]
    alphas: tuple[tuple[float, ...], ...]
    process_noise_m_s: float

    def describe(self) -> str:
        """One line: frozen alpha or the number of switches, and the noise."""
        if self.kind == "frozen":
            a = ",".join(f"{v:.2f}" for v in self.alphas[0])
            return f"frozen alpha [{a}], noise {self.process_noise_m_s:.4f} m/s"
        return f"switching alpha ({len(self.times_s) - 1} switches), noise {self.process_noise_m_s:.4f} m/s"


def sample_vehicle(family: Family, campaign_seed: int, index: int, *, V: int,
                   horizon_s: float) -> LinearVehicle:
    """Vehicle ``index`` of the family, drawn from ``SeedSequence([campaign_seed, index, 1])`` alone.

    Parameters
    ----------
    family : Family
    campaign_seed, index : int
    V : int
        Number of vertices of the plant's polytope.
    horizon_s : float
        Longest flight, s (switching alpha is drawn that far).
    """
    rng = np.random.default_rng(np.random.SeedSequence([campaign_seed, index, 1]))
    kind = family.alpha if family.alpha != "mixed" else ("frozen" if rng.random() < 0.5 else "switching")
    noise = float(rng.uniform(*family.process_noise_m_s))

    def point() -> tuple[float, ...]:
        return tuple(float(v) for v in rng.dirichlet(np.full(V, family.dirichlet)))

    times, alphas = [0.0], [point()]
    if kind == "switching":
        lo, hi = family.switch_interval_s
        while times[-1] < horizon_s:
            times.append(times[-1] + float(rng.uniform(lo, hi)))
            alphas.append(point())
    return LinearVehicle(index, kind, tuple(times), tuple(alphas), noise)


@dataclass(frozen=True)
class MultirotorVehicle:
    """One vehicle of the multirotor plant: the airframe's scalings and the wind.

    Attributes
    ----------
    index : int
    airframe : str
    mass_scale, drag_scale, motor_tau_scale, thrust_scale : float
    wind_mean_m_s : float
        Mean Dryden wind toward north, m/s (0: no wind).
    """

    index: int
    airframe: str
    mass_scale: float
    drag_scale: float
    motor_tau_scale: float
    thrust_scale: float
    wind_mean_m_s: float

    def plant(self) -> Any:
        """The mock's :class:`sitl_mock.PlantOptions` for this vehicle."""
        from sitl_mock import PlantOptions

        wind = f"dryden:{self.wind_mean_m_s:.6g}" if self.wind_mean_m_s > 0 else "none"
        return PlantOptions(kind="multirotor", airframe=self.airframe, mass_scale=self.mass_scale,
                            drag_scale=self.drag_scale, motor_tau_scale=self.motor_tau_scale,
                            thrust_scale=self.thrust_scale, wind=wind)

    def describe(self) -> str:
        """One line: the scalings and the wind."""
        return (f"{self.airframe} mass x{self.mass_scale:.2f} drag x{self.drag_scale:.2f} "
                f"motor tau x{self.motor_tau_scale:.2f} thrust x{self.thrust_scale:.2f}, "
                f"Dryden wind {self.wind_mean_m_s:.2f} m/s")


def sample_multirotor(family: Family, campaign_seed: int, index: int) -> MultirotorVehicle:
    """Multirotor vehicle ``index``, drawn from ``SeedSequence([campaign_seed, index, 1])`` alone."""
    rng = np.random.default_rng(np.random.SeedSequence([campaign_seed, index, 1]))
    draw = [float(rng.uniform(*getattr(family, k))) for k in ("mass_scale", "drag_scale", "motor_tau_scale",
                                                              "thrust_scale", "wind_mean_m_s")]
    return MultirotorVehicle(index, family.airframe, *draw)


@dataclass(frozen=True)
class Gains:
    """The gains of a campaign, designed once on the design polytope: controller name -> (m, n) gain.

    ``detail`` says how each was designed (one line per controller); ``position_gains`` the position
    feedback of each on the north axis (1/s, :func:`rrlqr.position_gains`); ``tuned`` whether the knobs were
    chosen by the tuner; ``left_out`` the controllers whose design failed (name -> why; not in ``K``, and
    not flown).
    """

    K: dict[str, tuple[tuple[float, ...], ...]]
    detail: dict[str, str]
    position_gains: dict[str, float] = field(default_factory=dict)
    tuned: bool = False
    left_out: dict[str, str] = field(default_factory=dict)


_TUNED_DESIGN = {"rrlqr-closed": "closed", "rrlqr-block": "block", "lqr": "lqr", "lmi": "lmi"}


def design_gains(family: Family, controllers: Sequence[str], vehicle: VehicleModel | None = None, *,
                 progress: Callable[[str], None] | None = None) -> Gains:
    """Design the gains the controllers need on ``vehicle`` (default ``family.design_model()``).

    With ``family.tune`` (the default) each gain controller gets its own knobs from the tuner
    (:func:`rrlqr.tuning.tune`: the worst RMS of the family's figure-8 over the design polytope, under the
    tuning margins, with the family's setpoint limits), so that the comparison is like for like: the robust
    closed and block forms and the nominal LQR (its criterion on the polytope too: it is flown there). The
    LMI design is not tuned here (one SDP per candidate; ``rrlqr tune --design lmi`` does it) and a design
    whose tuning finds no candidate that meets the margins is flown with its untuned settings; the detail
    line says so. Without
    ``family.tune``: the family's ``mu_closed``, ``mu_block``, ``beta`` and the vehicle's weights.

    A design that fails (the LMI infeasible on the design polytope, ...) leaves its controller out of the
    campaign rather than ending it: ``left_out`` and ``detail`` say why.

    Raises
    ------
    rrlqr.validation.MissingExtraError
        ``lmi`` without the ``lmi`` extra (cvxpy).
    """
    vehicle = family.design_model() if vehicle is None else vehicle
    K: dict[str, tuple[tuple[float, ...], ...]] = {}
    detail: dict[str, str] = {}
    left_out: dict[str, str] = {}
    for name in controllers:
        if name not in _GAIN_CONTROLLERS:
            continue
        gain, note = None, ""
        if family.tune and name == "lmi":
            note = ("not tuned: one SDP per candidate is too slow for a campaign (rrlqr tune --design lmi "
                    "tunes it; on the built-in polytope none of its candidates meets the margins)")
        elif family.tune:
            gain, note = _tuned_gain(family, vehicle, name)
        if gain is None:
            try:
                untuned, plain = _untuned_gain(family, vehicle, name)
            except ValueError as exc:
                left_out[name] = str(exc)
                detail[name] = f"LEFT OUT, not flown: {exc}"
                continue
            gain, note = untuned, (f"{plain}; {note}" if note else plain)
        K[name] = tuple(tuple(float(v) for v in row) for row in np.asarray(gain))
        detail[name] = note
        if progress is not None:
            progress(name)
    return Gains(K, detail, _north_gains(K, vehicle), tuned=family.tune, left_out=left_out)


def _tuned_gain(family: Family, vehicle: VehicleModel, name: str) -> tuple[np.ndarray | None, str]:
    """The tuned gain of one controller and its detail line, or ``(None, why)`` when no candidate may fly."""
    from rrlqr import UnsafeGainError
    from rrlqr.tuning import tune

    try:
        r = tune(vehicle, design=_TUNED_DESIGN[name], trajectory=family.trajectory.build(),
                 limits=family.limits())
    except UnsafeGainError as exc:
        return None, f"UNTUNED: no tuned candidate meets the margins ({str(exc).split(';')[0]})"
    m = r.margins
    return r.K, (f"tuned ({r.evaluated} candidates): {r.knobs.describe()}; worst RMS on the design polytope "
                 f"{r.criterion_m:.4f} m, gain margin {m.gain_margin:.2f}, delay margin "
                 f"{m.delay_margin_steps} period(s)")


def _untuned_gain(family: Family, vehicle: VehicleModel, name: str) -> tuple[np.ndarray, str]:
    if name == "rrlqr-closed":
        r = design(vehicle.model, vehicle.weights, form="closed", mu=family.mu_closed, method="doubling")
        return r.K, f"closed form, mu_bar {family.mu_closed:g}, residual {r.residual:.1e}"
    if name == "rrlqr-block":
        r = design(vehicle.model, vehicle.weights, form="block", mu=family.mu_block, beta=family.beta,
                   method="doubling")
        return r.K, f"block form, mu {family.mu_block:g}, beta {family.beta:g}"
    if name == "lqr":
        return nominal_lqr(vehicle.model, vehicle.weights), "nominal model, same Q and R"
    from rrlqr.baselines import extended_lmi

    res = extended_lmi(vehicle.model)
    if res.status != "optimal" or res.K is None:
        raise ValueError(f"the extended LMI design failed on the design polytope: {res.detail}")
    return res.K, f"extended LMI (stabilizing, vertex Lyapunov matrices), {res.detail}"


def _north_gains(K: dict[str, Any], vehicle: VehicleModel) -> dict[str, float]:
    from rrlqr import position_gains

    lay = vehicle.layout
    out = {}
    for name, gain in K.items():
        g = position_gains(np.asarray(gain), lay.states, lay.inputs)
        if "vn" in g:
            out[name] = g["vn"]
    return out


@dataclass(frozen=True)
class FlightSpec:
    """Everything one flight needs (picklable; the task of an executor).

    Attributes
    ----------
    index : int
        Position of the flight in the campaign.
    controller : str
        One of :data:`CONTROLLERS`.
    vehicle : LinearVehicle or MultirotorVehicle
        The vehicle of the family (which also says the plant).
    seed : int
        The mock's seed (process noise, wind).
    family : Family
    K : tuple of tuples or None
        ``(m, n)`` gain for the gain controllers.
    link : {"simulated", "udp"}
        Simulated clock and in-memory MAVLink (default) or real loopback UDP with the lockstep mock.
    design_vehicle : VehicleModel or None
        The model the gain was designed for (its layout forms the state, its nominal gives the
        feed-forward); ``None``: ``family.design_model()``.
    """

    index: int
    controller: str
    vehicle: LinearVehicle | MultirotorVehicle
    seed: int
    family: Family
    K: tuple[tuple[float, ...], ...] | None = None
    link: Literal["simulated", "udp"] = "simulated"
    design_vehicle: VehicleModel | None = None

    @property
    def plant(self) -> str:
        """``"linear"`` or ``"multirotor"``."""
        return "multirotor" if isinstance(self.vehicle, MultirotorVehicle) else "linear"


def family_vehicle(family: Family, plant: str, seed: int, index: int) -> LinearVehicle | MultirotorVehicle:
    """Vehicle ``index`` of the family on ``plant`` (``"linear"`` or ``"multirotor"``)."""
    if plant == "multirotor":
        return sample_multirotor(family, seed, index)
    horizon = family.trajectory.laps * family.trajectory.period_s + 60.0
    return sample_vehicle(family, seed, index, V=family.design_model().model.V, horizon_s=horizon)


def split(flights: int, design_fraction: float) -> int:
    """Number of design vehicles: ``round(design_fraction * flights)``; vehicles ``0 .. n - 1``."""
    return round(design_fraction * flights)


def make_specs(family: Family, gains: Gains, controllers: Sequence[str], *, flights: int,
               design_fraction: float, seed: int, plant: str = "linear",
               link: Literal["simulated", "udp"] = "simulated",
               design_vehicle: VehicleModel | None = None) -> tuple[list[FlightSpec], int]:
    """The flight specs of a campaign: every held-out vehicle with every controller.

    Vehicles ``0 .. n_design - 1`` (:func:`split`) are the design share; the others are held out and flown
    with every controller. On the linear plant the gains come from the known polytope and the design share
    is not flown; on the multirotor plant it is flown with :func:`run_excite` and identified.

    Returns
    -------
    specs : list of FlightSpec
        Ordered by vehicle, then controller.
    n_design : int
    """
    controllers = list(controllers)
    n_design = split(flights, design_fraction)
    specs: list[FlightSpec] = []
    for i in range(n_design, flights):
        vehicle = family_vehicle(family, plant, seed, i)
        for c in controllers:
            specs.append(FlightSpec(len(specs), c, vehicle, vehicle_seed(seed, i), family, gains.K.get(c),
                                    link, design_vehicle if c in _GAIN_CONTROLLERS else None))
    return specs, n_design


@dataclass(frozen=True)
class ExciteSpec:
    """One excitation flight of the design share (picklable): a vehicle, its seed, the family.

    Attributes
    ----------
    index : int
    vehicle : LinearVehicle or MultirotorVehicle
    seed : int
    family : Family
    """

    index: int
    vehicle: LinearVehicle | MultirotorVehicle
    seed: int
    family: Family


def make_excite_specs(family: Family, *, flights: int, design_fraction: float, seed: int,
                      plant: str) -> list[ExciteSpec]:
    """The excitation flights of the design share (vehicles ``0 .. n_design - 1``)."""
    return [ExciteSpec(i, family_vehicle(family, plant, seed, i), vehicle_seed(seed, i), family)
            for i in range(split(flights, design_fraction))]


# -------------------------------------------------------------------------------------------------------
# One flight
# -------------------------------------------------------------------------------------------------------
@dataclass
class FlightRecord:
    """The result of one flight (module documentation for the metrics).

    Attributes
    ----------
    index, vehicle : int
    controller : str
    vehicle_detail : str
    outcome : {"completed", "aborted", "crashed"}
    cause : str
        Why the flight ended ("trajectory flown" when completed).
    rms_position_m : float
        m (NaN when no tracking happened).
    max_position_m : float
        Largest position error after the entry transient (:func:`offboard.flight.split_entry`), m (NaN when
        no tracking happened after it).
    rms_velocity_m_s, effort_m_s : float
        m/s.
    saturated_fraction : float
    tracking_s : float
        Vehicle time spent tracking, s.
    wall_s : float
        Wall time of the flight, s.
    entry_position_m : float
        Largest position error in the entry transient (the take-off hand-over), m (NaN without tracking).
    """

    index: int
    vehicle: int
    controller: str
    vehicle_detail: str
    outcome: str
    cause: str
    rms_position_m: float
    max_position_m: float
    rms_velocity_m_s: float
    effort_m_s: float
    saturated_fraction: float
    tracking_s: float
    wall_s: float
    entry_position_m: float = float("nan")

    def comparable(self) -> dict[str, Any]:
        """Every field but the wall time (what two runs of one spec must agree on exactly)."""
        d = asdict(self)
        d.pop("wall_s")
        return d


def _controller(spec: FlightSpec) -> TrackingController:
    fam = spec.family
    traj, limits = fam.trajectory.build(), fam.limits()
    if spec.controller in _GAIN_CONTROLLERS:
        if spec.K is None:
            raise ValueError(f"controller {spec.controller} needs a gain")
        vehicle = spec.design_vehicle if spec.design_vehicle is not None else fam.design_model()
        return TrackingController(vehicle, np.asarray(spec.K), traj, limits=limits)
    if spec.controller == "px4":
        return PositionTrackingController(fam.design_model(), traj, limits=limits)
    if spec.controller == "feedforward":
        return ReferenceVelocityController(fam.design_model(), traj, limits=limits)
    raise ValueError(f"unknown controller {spec.controller!r}; choose from {', '.join(CONTROLLERS)}")


def _mock_config(vehicle: LinearVehicle | MultirotorVehicle, seed: int, family: Family,
                 limits: SetpointLimits) -> Any:
    """The mock of one flight: the linear plant flies the true polytope with the vehicle's alpha sequence,
    the multirotor plant the vehicle's scaled airframe in its wind."""
    from sitl_mock import Limits, MockConfig, ScriptedAlpha

    d = Limits()
    accept = Limits(max(d.horizontal_m_s, limits.horizontal_speed_m_s),
                    max(d.vertical_m_s, limits.vertical_speed_m_s),
                    max(d.yaw_rate_rad_s, limits.yaw_rate_rad_s))
    common = {"url": "udpin://127.0.0.1:0", "model": family.design_model(), "rate_hz": family.rate_hz,
              "seed": seed, "speed": "fast", "limits": accept, "history_len": 0}
    if isinstance(vehicle, MultirotorVehicle):
        return MockConfig(**common, alpha="fixed", plant=vehicle.plant())
    return MockConfig(**common, alpha=ScriptedAlpha(vehicle.times_s, vehicle.alphas),
                      process_noise_std=vehicle.process_noise_m_s)


async def _fly_controller(controller: Any, vehicle: LinearVehicle | MultirotorVehicle, seed: int,
                          family: Family, log_path: Path,
                          abort: AbortLimits | None = None) -> tuple[str, str, float, bool]:
    """Fly ``controller`` on ``vehicle``; return (outcome, cause, tracking_s, physics_diverged)."""
    from sitl_mock import MockVehicle

    from ..transports._mavlink import PymavlinkTransport

    # tracking starts from a settled hover (within 2 cm of the take-off height), so that the start
    # transient does not depend on how soon the take-off is noticed
    config = FlightConfig(rate_hz=family.rate_hz, takeoff_tolerance_m=_SETTLED_M,
                          abort=family.abort_limits() if abort is None else abort)
    async with MockVehicle(_mock_config(vehicle, seed, family, controller.limits)) as mock:
        flight = Flight(PymavlinkTransport(f"udpout://127.0.0.1:{mock.address[1]}"), controller, config,
                        log_path=log_path)
        try:
            summary = await flight.run()
            outcome, cause = "completed", summary.reason
        except (FlightAborted, CommandError, LinkError) as exc:
            text = flight.summary.reason or str(exc) or type(exc).__name__
            outcome, cause = "aborted", text.splitlines()[0]
        diverged = mock.counters["physics_nonfinite"] > 0
    return outcome, cause, flight.summary.tracking_s, diverged


def _run_on(link: str, rate_hz: float, coro: Any) -> Any:
    # a datagram each way in 0.4 of a period: the lockstep round trip fits in one period, and the simulated
    # loop clock runs at 0.8 of vehicle time (so the flight's waits and timeouts keep their meaning)
    return run_simulated(coro, latency_s=0.4 / rate_hz) if link == "simulated" else asyncio.run(coro)


def _metrics(log_path: Path) -> dict[str, float]:
    from ..flight._report import read_log

    d = read_log(log_path)
    rows = np.isfinite(d["sp_vn_m_s"]) & np.isfinite(d["meas_north_m"])  # rows of a control period
    track = (d["phase"] == "track") & rows
    # heights from the take-off point: the log's positions are the vehicle's local NED (origin at home)
    airborne_check = np.isin(d["phase"], ("track", "hold")) & np.isfinite(d["meas_down_m"])
    lowest = float(np.max(d["meas_down_m"][airborne_check])) if np.any(airborne_check) else -math.inf
    nan = float("nan")
    if not np.any(track):
        return dict.fromkeys(METRICS, nan) | {"lowest_down_m": lowest}
    ep = np.sqrt(sum((d[f"meas_{a}_m"] - d[f"ref_{a}_m"]) ** 2 for a in ("north", "east", "down")))[track]
    ev = np.sqrt(sum((d[f"meas_{a}_m_s"] - d[f"ref_{a}_m_s"]) ** 2 for a in ("vn", "ve", "vd")))[track]
    sp = np.sqrt(sum(d[f"sp_{a}_m_s"] ** 2 for a in ("vn", "ve", "vd")))[track]
    entry = split_entry(d["t_ref_s"][track], ep)
    return {"rms_position_m": float(np.sqrt(np.mean(ep ** 2))), "max_position_m": entry.after_max_m,
            "entry_position_m": entry.entry_max_m,
            "rms_velocity_m_s": float(np.sqrt(np.mean(ev ** 2))),
            "effort_m_s": float(np.sqrt(np.mean(sp ** 2))),
            "saturated_fraction": float(np.mean(d["saturated"][track])), "lowest_down_m": lowest}


def classify(outcome: str, cause: str, *, lowest_down_m: float, diverged: bool) -> tuple[str, str]:
    """The outcome of a flight: ``crashed`` overrides what the flight reported.

    Parameters
    ----------
    outcome, cause : str
        What the flight reported (``completed`` or ``aborted``, and why).
    lowest_down_m : float
        Largest measured ``down`` (m, local NED from the take-off point) while tracking or holding.
    diverged : bool
        The plant's physics went non-finite.

    Returns
    -------
    (outcome, cause)
    """
    if diverged:
        return "crashed", "physics diverged"
    if lowest_down_m >= -_CRASH_HEIGHT_M:
        return "crashed", "touched the ground while tracking or holding"
    return outcome, cause


def run_flight(spec: FlightSpec, *, log_path: str | Path | None = None) -> FlightRecord:
    """Fly one :class:`FlightSpec` and measure it (a pure task: the same spec gives the same record).

    Parameters
    ----------
    spec : FlightSpec
    log_path : path, optional
        Keep the flight log (CSV, :data:`offboard.LOG_COLUMNS`) there; by default it is a temporary file.

    Returns
    -------
    FlightRecord
        Aborted and crashed flights are records too, never exceptions.

    Raises
    ------
    ValueError
        A spec that cannot be flown (unknown controller, missing gain, a trajectory beyond the limits).
    """
    t0 = time.perf_counter()
    with contextlib.ExitStack() as stack:
        if log_path is None:
            tmp = stack.enter_context(tempfile.TemporaryDirectory(prefix="campaign-"))
            path = Path(tmp) / "flight.csv"
        else:
            path = Path(log_path)
        controller = _controller(spec)
        controller.check_limits()
        coro = _fly_controller(controller, spec.vehicle, spec.seed, spec.family, path)
        outcome, cause, tracking_s, diverged = _run_on(spec.link, spec.family.rate_hz, coro)
        m = _metrics(path)
    outcome, cause = classify(outcome, cause, lowest_down_m=m.pop("lowest_down_m"), diverged=diverged)
    return FlightRecord(spec.index, spec.vehicle.index, spec.controller, spec.vehicle.describe(), outcome,
                        cause, m["rms_position_m"], m["max_position_m"], m["rms_velocity_m_s"],
                        m["effort_m_s"], m["saturated_fraction"], float(tracking_s), time.perf_counter() - t0,
                        m["entry_position_m"])


@dataclass
class ExciteRecord:
    """The result of one excitation flight: its outcome and the log, read back for identification.

    Attributes
    ----------
    index : int
    outcome : {"completed", "aborted", "crashed"}
    cause : str
    series : rrlqr.identify.FlightSeries
    wall_s : float
    """

    index: int
    outcome: str
    cause: str
    series: Any
    wall_s: float


#: Axes the design share excites and identifies. Not the yaw rate: on the multirotor plant a yaw-rate
#: excitation drove the yaw rate the wrong way and the vehicle lost height (measured: setpoint -0.5 rad/s,
#: yaw rate +1.1 rad/s, falling at 3 m/s one second later); the figure-8 keeps the heading, and the
#: controllers hold the yaw of an identified model without a yaw axis.
EXCITE_AXES = ("vn", "ve", "vd")
_EXCITE_BOX_M = 2.0


def run_excite(spec: ExciteSpec) -> ExciteRecord:
    """Fly the excitation of ``offboard excite`` on one design vehicle and read its log back (pure task).

    Raises
    ------
    ValueError
        Settings the excitation refuses (an amplitude beyond half a limit).
    """
    from ..identify._excite import ExcitationController
    from ..logs import read_csv_log

    t0 = time.perf_counter()
    fam = spec.family
    controller = ExcitationController(list(EXCITE_AXES), signal=fam.excite_signal,  # type: ignore[arg-type]
                                      amplitude=fam.excite_amplitude, duration_s=fam.excite_duration_s,
                                      box_m=_EXCITE_BOX_M,
                                      altitude_m=fam.trajectory.altitude_m + _EXCITE_BOX_M,
                                      dt=1.0 / fam.rate_hz,
                                      limits=fam.limits(), seed=spec.seed % 65536)
    with tempfile.TemporaryDirectory(prefix="campaign-excite-") as tmp:
        path = Path(tmp) / "excite.csv"
        # the excitation moves the vehicle around the hover point on purpose: the error bound and the
        # divergence test watch the box (twice its half-width), not a trajectory; the altitude floor stays
        abort = dataclasses.replace(fam.abort_limits(), abort_error_m=2.0 * _EXCITE_BOX_M,
                                    divergence_floor_m=_EXCITE_BOX_M)
        coro = _fly_controller(controller, spec.vehicle, spec.seed, fam, path, abort)
        outcome, cause, _, diverged = _run_on("simulated", fam.rate_hz, coro)
        series = read_csv_log(path)
    outcome, cause = classify(outcome, cause, lowest_down_m=-math.inf, diverged=diverged)
    return ExciteRecord(spec.index, outcome, cause, series, time.perf_counter() - t0)


def identify_family(records: Sequence[ExciteRecord], family: Family) -> tuple[VehicleModel, dict[str, Any]]:
    """Identify the velocity loop and its polytope from the design share's excitation logs.

    One estimate per excitation flight (:func:`rrlqr.identify.identify`); the vertices cover the estimates.

    Returns
    -------
    vehicle : VehicleModel
        The identified polytope with its layout (history states when a delay or a second order was
        chosen) and weights, designed with the family's closed-form settings.
    section : dict
        The ``identification`` section of the model file (per-axis order, delay, nominal, ranges, fit).

    Raises
    ------
    ValueError
        No completed excitation flight, or the identification fails.
    """
    from rrlqr.identify import identify

    series = [r.series for r in records if r.outcome == "completed"]
    if not series:
        raise ValueError("no excitation flight of the design share completed: nothing to identify")
    dt = 1.0 / family.rate_hz
    ident = identify(series, dt=dt, axes=list(EXCITE_AXES), max_order=family.identify_max_order,
                     kind=family.identify_polytope, max_vertices=family.identify_max_vertices,
                     name="identified-family")
    vehicle = VehicleModel("identified-family", ident.model, ident.weights, "closed", family.mu_closed, None,
                           "m/s", np.ones(ident.layout.m), f"identified from {len(series)} excitation "
                           "flights of the design share", ident.layout)
    return vehicle, ident.section()


# -------------------------------------------------------------------------------------------------------
# Executors
# -------------------------------------------------------------------------------------------------------
Progress = Callable[[Any], None]


def run_local(specs: Sequence[Any], *, workers: int, progress: Progress | None = None,
              task: Callable[[Any], Any] = run_flight) -> list[Any]:
    """Fly the specs on a local process pool of ``workers`` processes; records in spec order.

    ``task`` is :func:`run_flight` (``FlightSpec`` -> ``FlightRecord``) or :func:`run_excite`.
    """
    import concurrent.futures as cf
    import multiprocessing

    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    out: dict[int, Any] = {}
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = [pool.submit(task, s) for s in specs]
        for fut in cf.as_completed(futures):
            rec = fut.result()
            out[rec.index] = rec
            if progress is not None:
                progress(rec)
    return [out[s.index] for s in specs]


def missing_dask_hint() -> str:
    """The one-line install hint for the ``cluster`` extra."""
    return "Dask needs the 'cluster' extra: pip install 'rrlqr[cluster]'"


def run_dask(specs: Sequence[Any], *, address: str, progress: Progress | None = None, timeout_s: float = 30.0,
             task: Callable[[Any], Any] = run_flight) -> list[Any]:
    """Fly the specs on the Dask cluster whose scheduler is at ``address`` (``tcp://HOST:PORT``).

    ``task`` as for :func:`run_local`; records in spec order.

    Raises
    ------
    rrlqr.validation.MissingExtraError
        ``distributed`` is not installed.
    OSError
        No scheduler at ``address`` within ``timeout_s``.
    """
    try:
        from distributed import Client, as_completed
    except ImportError:
        from rrlqr.validation import MissingExtraError

        raise MissingExtraError(missing_dask_hint()) from None
    out: dict[int, Any] = {}
    kind = getattr(task, "__name__", "task")
    with Client(address, timeout=timeout_s) as client:
        futures = client.map(task, list(specs), key=[f"{kind}-{s.index}-{getattr(s, 'controller', '')}"
                                                     for s in specs], pure=False)
        for fut in as_completed(futures):
            rec = fut.result()
            out[rec.index] = rec
            if progress is not None:
                progress(rec)
        client.cancel(futures)
    return [out[s.index] for s in specs]


def default_workers() -> int:
    """The number of cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


# -------------------------------------------------------------------------------------------------------
# Statistics and output
# -------------------------------------------------------------------------------------------------------
@dataclass
class CampaignResult:
    """A campaign's records with its settings and gains (what the outputs are made from)."""

    plant: str
    seed: int
    flights: int
    n_design: int
    controllers: list[str]
    family: Family
    gains: Gains
    records: list[FlightRecord]
    wall_s: float = 0.0
    executor: str = ""
    design_flights: list[ExciteRecord] = field(default_factory=list)
    identification: dict[str, Any] | None = None


def _stats(values: Iterable[float]) -> dict[str, float | None]:
    a = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
    if a.size == 0:
        return {"median": None, "p95": None, "worst": None}
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "worst": float(a.max())}


#: Relative tolerance of the ratio checks: two gains that coincide fly the same flights, and a ratio of
#: 1.0 (to the digits printed) must not read as "worse".
RATIO_TOLERANCE = 1e-3
#: The campaign's hopes: (other controller, bound on the ratio of worst-case RMS, key, what it tests).
HOPES = (
    ("px4", 0.5, "at_most_half_of_px4",
     "the robust gain tracks at least twice as well as the autopilot's own position loop, worst case"),
    ("lqr", 1.0, "no_worse_than_lqr",
     "robustness costs nothing against the nominal LQR (designed ignoring the uncertainty), worst case"),
)


def summarize(result: CampaignResult) -> dict[str, Any]:
    """Per controller: flights, outcomes, median / p95 / worst of every metric; the best controller per
    metric; and the campaign's checks.

    The checks (the hopes the campaign tests, :data:`HOPES`): the robust regulator's worst-case RMS position
    error at most half that of ``px4``, no worse than ``lqr``'s (ratios within :data:`RATIO_TOLERANCE` of
    the bound hold), and no crash, for each ``rrlqr-*`` flown. A value is ``None`` when a controller it needs
    was not flown. ``best`` names, per metric, the controller with the smallest worst case (ties: the
    smaller median, then table order) and the one with the most completed flights.
    """
    per: dict[str, Any] = {}
    for c in result.controllers:
        recs = [r for r in result.records if r.controller == c]
        outcomes = {k: sum(r.outcome == k for r in recs) for k in ("completed", "aborted", "crashed")}
        per[c] = {"flights": len(recs), "outcomes": outcomes,
                  "metrics": {m: _stats(getattr(r, m) for r in recs) for m in METRICS},
                  "wall_s": _stats(r.wall_s for r in recs)}
    best: dict[str, Any] = {}
    for m in METRICS:
        ranked = [(e["metrics"][m]["worst"], e["metrics"][m]["median"], i, c)
                  for i, (c, e) in enumerate(per.items()) if e["metrics"][m]["worst"] is not None]
        if ranked:
            w, _, _, c = min(ranked)
            best[m] = {"controller": c, "worst": w}
    if per:
        c = max(per, key=lambda k: (per[k]["outcomes"]["completed"] - per[k]["outcomes"]["crashed"],
                                    -list(per).index(k)))
        best["completed"] = {"controller": c, "completed": per[c]["outcomes"]["completed"]}
    checks: dict[str, Any] = {}
    for c in ("rrlqr-closed", "rrlqr-block"):
        if c not in per:
            continue
        worst = per[c]["metrics"]["rms_position_m"]["worst"]
        entry: dict[str, Any] = {"worst_rms_m": worst, "crashes": per[c]["outcomes"]["crashed"],
                                 "no_crash": per[c]["outcomes"]["crashed"] == 0}
        for other, bound, key, _ in HOPES:
            ow = per.get(other, {}).get("metrics", {}).get("rms_position_m", {}).get("worst")
            ratio = None if worst is None or ow in (None, 0.0) else worst / ow
            entry[f"ratio_to_{other}"] = ratio
            entry[f"worst_rms_{other}_m"] = ow
            entry[key] = None if ratio is None else bool(ratio <= bound * (1.0 + RATIO_TOLERANCE))
        checks[c] = entry
    return {"controllers": per, "best": best, "checks": checks}


def to_json(result: CampaignResult) -> dict[str, Any]:
    """The campaign as one JSON-friendly object (settings, gains, summary, every flight)."""
    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    return clean({
        "plant": result.plant, "seed": result.seed, "flights": result.flights,
        "design_vehicles": result.n_design,
        "held_out_vehicles": result.flights - result.n_design, "controllers": result.controllers,
        "executor": result.executor, "wall_s": result.wall_s, "family": asdict(result.family),
        "gains": {"K": result.gains.K, "detail": result.gains.detail},
        "design_flights": [{"vehicle": r.index, "outcome": r.outcome, "cause": r.cause, "wall_s": r.wall_s}
                           for r in result.design_flights],
        "identification": result.identification,
        "summary": summarize(result), "records": [asdict(r) for r in result.records]})


#: The text table's columns: (metric, statistics shown, heading).
_TABLE = (("rms_position_m", ("median", "p95", "worst"), "RMS pos (m)"),
          ("max_position_m", ("p95", "worst"), "max pos (m)"),
          ("rms_velocity_m_s", ("worst",), "RMS vel"),
          ("effort_m_s", ("median",), "effort"),
          ("saturated_fraction", ("worst",), "satur."))
_STAT_LABEL = {"median": "med", "p95": "p95", "worst": "worst"}


def _why(result: CampaignResult, c: str, other: str, holds: bool) -> str:
    """Why a ratio check holds or fails, from the gains' position feedback (when both are gains)."""
    pg = result.gains.position_gains
    mine, theirs = pg.get(c), pg.get(other)
    if other == "px4":
        return ("the autopilot's position loop (P gain 1.0 1/s on the linear plant, PX4's MPC_XY_P on the "
                "multirotor) lags the reference in the turns" if holds else
                "the robust gain does not buy enough tracking over the autopilot's own loop here")
    if mine is None or theirs is None:
        return ""
    if holds:
        return (f"position feedback {mine:.2f} 1/s against {theirs:.2f} 1/s: each tuned for the worst case "
                "of the design polytope" if result.gains.tuned else
                f"position feedback {mine:.2f} 1/s against {theirs:.2f} 1/s")
    return (f"position feedback {mine:.2f} 1/s against {theirs:.2f} 1/s: the robust design gives up feedback "
            "for a polytope the nominal gain tolerates anyway" + ("" if result.gains.tuned else
                                                                  " (knobs not tuned: --no-tune)"))


def to_text(result: CampaignResult) -> str:
    """The table: one row per controller, the main statistics of each metric, outcomes; the best controller
    per metric; then the checks, each with what it tests and why it holds or fails."""
    s = summarize(result)
    held = result.flights - result.n_design
    lines = [f"campaign: {result.plant} plant, {held} held-out vehicles x {len(result.controllers)} "
             f"controllers = {len(result.records)} flights (seed {result.seed}, {result.executor}, "
             f"{result.wall_s:.1f} s)"]
    if result.design_flights:
        ok = sum(r.outcome == "completed" for r in result.design_flights)
        lines.append(f"design share: {len(result.design_flights)} excitation flights ({ok} completed), "
                     "identified:")
    if result.identification is not None:
        for axis, a in result.identification["axes"].items():
            g, tc = a["range"]["gain"], a["range"]["time_constant_s"]
            lines.append(f"  {axis:<9} order {a['order']}, delay {a['delay_steps']} steps, gain "
                         f"{a['nominal']['gain']:.3f} [{g[0]:.3f}, {g[1]:.3f}], time constant "
                         f"{a['nominal']['time_constant_s']:.3f} s [{tc[0]:.3f}, {tc[1]:.3f}], fit "
                         f"{a['fit_percent']:.1f} %")
        poly = result.identification["polytope"]
        covers = poly.get("covers")
        lines.append(f"  polytope: {poly['kind']}, V = {poly['vertices']}, coverage {poly['coverage']}"
                     + (f"; {covers}" if covers else ""))
    for c, note in result.gains.detail.items():
        pg = result.gains.position_gains.get(c)
        lines.append(f"gain {c}: {note}" + (f"; position feedback {pg:.2f} 1/s" if pg is not None else ""))
    groups = [(head, stats) for _, stats, head in _TABLE]
    head = f"{'controller':<13} {'ok':>4} {'abrt':>4} {'crash':>5} " + " ".join(
        f"{h:^{7 * len(st) + len(st) - 1}}" for h, st in groups)
    sub = " " * 29 + " ".join(" ".join(f"{_STAT_LABEL[k]:>7}" for k in st) for _, st in groups)
    lines += [head, sub]

    def f(v: float | None) -> str:
        return f"{v:7.4f}" if v is not None else f"{'-':>7}"

    for c, e in s["controllers"].items():
        o = e["outcomes"]
        cells = " ".join(" ".join(f(e["metrics"][m][k]) for k in st) for m, st, _ in _TABLE)
        lines.append(f"{c:<13} {o['completed']:>4} {o['aborted']:>4} {o['crashed']:>5} {cells}")
    lines.append(f"max pos: after the entry transient ({ENTRY_RULE}); the entry's own maximum is "
                 "entry_position_m in the records and statistics")
    best = s["best"]
    if best:
        parts = [f"{_TABLE_NAMES[m]} {b['controller']} ({b['worst']:.4f}"
                 + (f" {METRICS[m]})" if METRICS[m] != "1" else ")") for m, b in best.items() if m in METRICS]
        if "completed" in best:
            parts.append(f"most completed {best['completed']['controller']} "
                         f"({best['completed']['completed']} of {held})")
        lines.append("best (smallest worst case): " + ", ".join(parts))
    for c, e in s["checks"].items():
        for other, bound, key, what in HOPES:
            r = e[f"ratio_to_{other}"]
            if r is None:
                continue
            verdict = "holds" if e[key] else "FAILS"
            why = _why(result, c, other, bool(e[key]))
            lines.append(f"check {c} vs {other}: worst RMS {e['worst_rms_m']:.4f} m is {r:.3f} x {other}'s "
                         f"{e[f'worst_rms_{other}_m']:.4f} m (hope <= {bound:g}: {what}): {verdict}"
                         + (f"; {why}" if why else ""))
        lines.append(f"check {c} no crash: {e['crashes']} crash(es) in {held} flights: "
                     f"{'holds' if e['no_crash'] else 'FAILS'}")
    causes: dict[str, int] = {}
    for r in result.records:
        if r.outcome != "completed":
            key = f"{r.controller} {r.outcome}: {r.cause}"
            causes[key] = causes.get(key, 0) + 1
    for k, n in sorted(causes.items()):
        lines.append(f"  {n} x {k}")
    return "\n".join(lines) + "\n"


_TABLE_NAMES = {"rms_position_m": "RMS position", "max_position_m": "max position after the entry",
                "entry_position_m": "max position in the entry",
                "rms_velocity_m_s": "RMS velocity", "effort_m_s": "effort", "saturated_fraction": "saturated"}


def write_csv(result: CampaignResult, path: str | Path) -> None:
    """Every flight, one row (the fields of :class:`FlightRecord`).

    Raises
    ------
    ValueError
        The file cannot be written.
    """
    names = [f.name for f in fields(FlightRecord)]
    try:
        with Path(path).open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            for r in result.records:
                w.writerow([getattr(r, n) for n in names])
    except OSError as exc:
        raise ValueError(f"cannot write {path}: {exc.strerror or exc}") from None


def worst_flights(result: CampaignResult, specs: Sequence[FlightSpec]) -> dict[str, FlightSpec]:
    """The spec of the flight with the largest RMS position error, per controller (crashes first)."""
    out: dict[str, FlightSpec] = {}
    for c in result.controllers:
        recs = [r for r in result.records if r.controller == c]
        if not recs:
            continue

        def badness(r: FlightRecord) -> tuple[int, float]:
            rms = r.rms_position_m if math.isfinite(r.rms_position_m) else math.inf
            return ({"crashed": 2, "aborted": 1}.get(r.outcome, 0), rms)

        out[c] = specs[max(recs, key=badness).index]
    return out


def plot_campaign(result: CampaignResult, specs: Sequence[FlightSpec], directory: str | Path) -> list[Path]:
    """Two PNGs in ``directory``: the RMS distribution per controller, and the worst flight of each.

    The worst flights are flown again (deterministic: the same flights) with their logs kept. Needs the
    ``plot`` extra (matplotlib).

    Returns
    -------
    list of Path
        The files written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..flight._report import read_log

    out_dir = Path(directory)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create the plot directory {out_dir}: {exc.strerror or exc}") from None
    cs = [c for c in result.controllers if any(r.controller == c for r in result.records)]
    fig, ax = plt.subplots(figsize=(max(6.0, 1.4 * len(cs) + 2), 4.8))
    data = [[r.rms_position_m for r in result.records
             if r.controller == c and math.isfinite(r.rms_position_m)] for c in cs]
    ax.boxplot([d if d else [np.nan] for d in data], whis=(0, 100), widths=0.5)
    ax.set_xticks(range(1, len(cs) + 1), cs)
    rng = np.random.default_rng(0)
    for i, d in enumerate(data, start=1):
        ax.plot(i + rng.uniform(-0.15, 0.15, len(d)), d, ".", alpha=0.45, ms=4)
    ax.set_yscale("log")
    ax.set_ylabel("RMS position error (m)")
    ax.grid(True, which="both", axis="y", alpha=0.3)
    held = result.flights - result.n_design
    ax.set_title(f"{result.plant} plant: {held} held-out vehicles per controller (whiskers: min to worst)")
    fig.tight_layout()
    files = [out_dir / "rms_distribution.png"]
    fig.savefig(files[0], dpi=110)
    plt.close(fig)

    worst = worst_flights(result, specs)
    n = len(worst)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    # per controller two panels: the path from above, and the position error against time (an along-track
    # lag is invisible in the path)
    fig, axes = plt.subplots(2 * rows, cols, figsize=(5.0 * cols, 6.4 * rows), squeeze=False,
                             gridspec_kw={"height_ratios": [2.2, 1.0] * rows})
    with tempfile.TemporaryDirectory(prefix="campaign-worst-") as tmp:
        for k, (c, spec) in enumerate(worst.items()):
            ax = axes[2 * (k // cols)][k % cols]
            ax_e = axes[2 * (k // cols) + 1][k % cols]
            path = Path(tmp) / f"{c}.csv"
            rec = run_flight(spec, log_path=path)
            d = read_log(path)
            track = d["phase"] == "track"
            ax.plot(d["ref_east_m"][track], d["ref_north_m"][track], "k--", lw=1.2, label="reference")
            ax.plot(d["meas_east_m"][track], d["meas_north_m"][track], lw=1.0, label="flown (tracking)")
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_xlabel("east (m)")
            ax.set_ylabel("north (m)")
            ax.set_title(f"{c}: vehicle {rec.vehicle}, {rec.outcome}\nRMS {rec.rms_position_m:.3f} m, "
                         f"max {rec.max_position_m:.3f} m after the entry ({rec.entry_position_m:.3f} m "
                         "in it)", fontsize=9)
            ax.legend(loc="best", fontsize=7)
            t = d["time_s"][track]
            t = t - t[0] if len(t) else t
            ax_e.plot(t, d["position_error_m"][track], lw=1.0)
            ax_e.set_xlabel("time on the trajectory (s)")
            ax_e.set_ylabel("position error (m)")
            ax_e.grid(True, alpha=0.3)
        for k in range(n, rows * cols):
            axes[2 * (k // cols)][k % cols].set_visible(False)
            axes[2 * (k // cols) + 1][k % cols].set_visible(False)
    fig.suptitle(f"{result.plant} plant: the worst flight of each controller (largest RMS)")
    fig.tight_layout()
    files.append(out_dir / "worst_flights.png")
    fig.savefig(files[1], dpi=110)
    plt.close(fig)
    return files
