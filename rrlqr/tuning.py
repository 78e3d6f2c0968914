"""Choosing a design's knobs (``mu``, the weights' scales, ``beta``): tracking on the polytope, under margins.

:func:`tune` flies the trajectory (default: the figure-8 ``offboard fly`` flies) with the nominal
feed-forward on the linear model at the vertices and seeded simplex points, scores each candidate by its
worst RMS position error, and keeps only the candidates whose margins meet the requirements
(:class:`rrlqr.MarginRequirements`). The conventions are documented with :func:`tune`; ``rrlqr tune`` is
its command line.

Examples
--------
>>> from rrlqr import vehicles
>>> from rrlqr.tuning import tracking_criterion
>>> from rrlqr import design
>>> v = vehicles.px4()
>>> K = design(v.model, v.weights, form=v.form, mu=v.mu, method="doubling").K
>>> float(tracking_criterion(v, K, samples=0).max()) < 0.05
True
"""

from ._tune import (
    DESIGNS,
    Candidate,
    Knobs,
    SetpointLimits,
    TuneGrid,
    TuneResult,
    default_trajectory,
    polytope_points,
    tracking_criterion,
    tune,
)

__all__ = ["DESIGNS", "Candidate", "Knobs", "SetpointLimits", "TuneGrid", "TuneResult", "default_trajectory",
           "polytope_points", "tracking_criterion", "tune"]
