"""What a campaign flies: its vehicles, drawn from the family, and the flight specs (the executors' tasks).

Vehicle ``i`` of a campaign with seed ``s`` is drawn from ``SeedSequence([s, i, 1])`` alone, so a larger
campaign contains the smaller one; the mock's seed of that vehicle is :func:`vehicle_seed`. Specs are
picklable: any process (a local pool, a Dask worker) flies them the same.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from rrlqr.vehicles import VehicleModel

from ._designs import GAIN_CONTROLLERS, ONLINE, Gains
from ._family import Family

__all__ = ["ExciteSpec", "FlightSpec", "LinearVehicle", "MultirotorVehicle", "family_vehicle",
           "make_excite_specs", "make_specs", "sample_multirotor", "sample_vehicle", "split", "vehicle_seed"]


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
            own = (gains.online_vehicle if c == ONLINE else design_vehicle if c in GAIN_CONTROLLERS
                   else None)
            specs.append(FlightSpec(len(specs), c, vehicle, vehicle_seed(seed, i), family, gains.K.get(c),
                                    link, own))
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
