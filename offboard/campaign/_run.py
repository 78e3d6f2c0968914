"""A whole campaign, from its family to its result: the design share, the gains, the held-out flights."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

from ._designs import design_gains
from ._executors import Execute
from ._family import Family
from ._flights import identify_family, run_excite, run_flight
from ._specs import FlightSpec, make_excite_specs, make_specs
from ._statistics import CampaignResult

__all__ = ["run_campaign"]


def run_campaign(family: Family, controllers: Sequence[str], *, plant: str, flights: int,
                 design_fraction: float, seed: int, execute: Execute, executor: str = "",
                 designed: Callable[[str], None] | None = None,
                 left_out: Callable[[str, str], None] | None = None,
                 ) -> tuple[CampaignResult, list[FlightSpec]]:
    """Fly a campaign: on the multirotor plant the design share's excitations and their identification
    first, then the gains (:func:`~offboard.campaign.design_gains`), then every held-out vehicle with every
    controller.

    Parameters
    ----------
    family : Family
    controllers : sequence of str
        From :data:`~offboard.campaign.CONTROLLERS`.
    plant : {"linear", "multirotor"}
    flights, seed : int
        Vehicles in the family, and the campaign's seed.
    design_fraction : float
        Share of the vehicles that design the gains (:func:`~offboard.campaign._specs.split`).
    execute : Execute
        Who flies the specs (:func:`~offboard.campaign._executors.executor`).
    executor : str
        How ``execute`` flies them, in words, for the result.
    designed : callable(name), optional
        Told when each gain is designed.
    left_out : callable(name, why), optional
        Told of each controller whose design failed (it is not flown), before the flights.

    Returns
    -------
    result : CampaignResult
    specs : list of FlightSpec
        The held-out flights' specs (to fly one again: the plots' worst flights).

    Raises
    ------
    ValueError
        Every design failed: no controller left to fly.
    """
    t0 = time.perf_counter()
    design_flights: list[Any] = []
    identification = None
    design_vehicle = None
    if plant == "multirotor":
        excite = make_excite_specs(family, flights=flights, design_fraction=design_fraction, seed=seed,
                                   plant=plant)
        design_flights = execute(excite, run_excite, "design flights")
        design_vehicle, identification = identify_family(design_flights, family)
    gains = design_gains(family, controllers, design_vehicle, progress=designed)
    for name, why in gains.left_out.items():
        if left_out is not None:
            left_out(name, why)
    flown = [c for c in controllers if c not in gains.left_out]
    if not flown:
        raise ValueError("no controller left to fly: every design failed (see above)")
    specs, n_design = make_specs(family, gains, flown, flights=flights, design_fraction=design_fraction,
                                 seed=seed, plant=plant, design_vehicle=design_vehicle)
    records = execute(specs, run_flight, "flights")
    result = CampaignResult(plant, seed, flights, n_design, flown, family, gains, records,
                            time.perf_counter() - t0, executor, design_flights, identification)
    return result, specs
