"""A flight campaign: one trajectory, a family of vehicles, several controllers, statistics.

See :mod:`offboard.campaign._campaign` for the pieces; ``offboard campaign`` is :mod:`offboard.campaign.cli`.
"""

from ._campaign import (
    CONTROLLERS,
    METRICS,
    CampaignResult,
    Family,
    FlightRecord,
    FlightSpec,
    Gains,
    TrajectorySpec,
    design_gains,
    load_family,
    make_specs,
    run_dask,
    run_flight,
    run_local,
    summarize,
)

__all__ = ["CONTROLLERS", "METRICS", "CampaignResult", "Family", "FlightRecord", "FlightSpec", "Gains",
           "TrajectorySpec", "design_gains", "load_family", "make_specs", "run_dask", "run_flight",
           "run_local", "summarize"]
