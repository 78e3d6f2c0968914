"""One flight of a campaign, a pure task: a spec in, a record out; and the design share's excitations.

:func:`run_flight` flies a :class:`~offboard.campaign.FlightSpec` with the same :class:`~offboard.Flight`,
:class:`~offboard.PymavlinkTransport` and :class:`sitl_mock.MockVehicle` code as ``offboard fly --fast``,
on a simulated clock and link (:mod:`offboard.campaign._simnet`), and measures it (:data:`METRICS`); an
aborted or crashed flight is a record too. :func:`run_excite` flies ``offboard excite``'s excitation on a
design vehicle, :func:`identify_family` turns those logs into the identified polytope.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
import tempfile
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rrlqr.vehicles import VehicleModel

from ..flight._controller import (
    PositionTrackingController,
    ReferenceVelocityController,
    SetpointLimits,
    TrackingController,
)
from ..flight._flight import Flight, FlightAborted, FlightConfig, split_entry
from ..flight._supervisor import AbortLimits
from ..transports._transport import CommandError, LinkError
from ._designs import CONTROLLERS, GAIN_CONTROLLERS, ONLINE
from ._family import Family
from ._simnet import run_simulated
from ._specs import ExciteSpec, FlightSpec, LinearVehicle, MultirotorVehicle

__all__ = ["EXCITE_AXES", "METRICS", "ExciteRecord", "FlightRecord", "classify", "identify_family",
           "run_excite", "run_flight"]

#: Metrics of a flight that get statistics, with their units.
METRICS = {"rms_position_m": "m", "max_position_m": "m", "entry_position_m": "m", "rms_velocity_m_s": "m/s",
           "effort_m_s": "m/s", "saturated_fraction": "1"}
_CRASH_HEIGHT_M = 0.02
_SETTLED_M = 0.02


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
    if spec.controller in GAIN_CONTROLLERS:
        if spec.K is None:
            raise ValueError(f"controller {spec.controller} needs a gain")
        vehicle = spec.design_vehicle if spec.design_vehicle is not None else fam.design_model()
        return TrackingController(vehicle, np.asarray(spec.K), traj, limits=limits)
    if spec.controller == ONLINE:
        from rrlqr.online import OnlineDesigner

        from ..flight._online import OnlineTrackingController

        if spec.K is None or spec.design_vehicle is None:
            raise ValueError(f"controller {ONLINE} needs a gain and the model it re-designs with")
        vehicle = spec.design_vehicle
        return OnlineTrackingController(vehicle, np.asarray(spec.K), traj, designer=OnlineDesigner(vehicle),
                                        executor="inline", limits=limits)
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
                          abort=family.abort_limits() if abort is None else abort, lockstep=True)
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

    # every excitation log is read from a file of the same name: each estimate is named by its vehicle
    series = [dataclasses.replace(r.series, source=f"design vehicle {r.index}") for r in records
              if r.outcome == "completed"]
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
