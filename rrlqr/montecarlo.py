"""Monte Carlo tracking study on the uncertain model: the paper's Table 2 and Figs. 3-5 (Example 2).

:func:`monte_carlo` flies many runs of ``u = u_ff + K x`` on ``x_{k+1} = F(alpha_k) x_k + G(alpha_k) u_k``
at once (``alpha_k`` uniform on the simplex), along a reference built by :func:`reference_states` from a
:mod:`trajectories` trajectory, and returns the metrics of Table 2 per gain (:class:`TrackingMetrics`).
:func:`paper_gains`, :func:`paper_trajectory` and :func:`paper_x0` give the paper's set-up; the conventions
(error = measured minus reference, norms without ``dt``) are documented with :func:`monte_carlo`.
"""

from ._montecarlo import (
    PAPER_TABLE2,
    PAPER_X0,
    GainResult,
    MonteCarloResult,
    Reference,
    TrackingMetrics,
    monte_carlo,
    paper_gains,
    paper_trajectory,
    paper_x0,
    reference_states,
)

__all__ = [
    "PAPER_TABLE2",
    "PAPER_X0",
    "GainResult",
    "MonteCarloResult",
    "Reference",
    "TrackingMetrics",
    "monte_carlo",
    "paper_gains",
    "paper_trajectory",
    "paper_x0",
    "reference_states",
]
