"""One velocity axis whose setpoint reaches the loop ``delay`` periods late, the delay in the model's state.

``x = [v, p, sp[-1], ..., sp[-delay]]``: ``v+ = (1 - c) v + c sp[-delay]``, ``p+ = p + dt v``,
``c = dt / tau``; the input is the setpoint, shifted through the history states. Shared by the margin
and the tuner tests.
"""

import numpy as np

from rrlqr import PolytopicModel


def delayed_axis(delay: int = 3, dt: float = 0.01, tau: float = 0.3, *, gain_spread: float = 0.0,
                 name: str = "delayed") -> PolytopicModel:
    """The model above; ``gain_spread`` > 0 gives two vertices with the loop's gain x(1 +- gain_spread)."""
    c = dt / tau
    n = 2 + delay
    F0 = np.zeros((n, n))
    F0[0, 0], F0[0, -1] = 1 - c, c
    F0[1, 0], F0[1, 1] = dt, 1.0
    for j in range(3, n):
        F0[j, j - 1] = 1.0
    G0 = np.zeros((n, 1))
    G0[2, 0] = 1.0
    dF = np.zeros((n, n))
    dF[0, -1] = gain_spread * c
    return PolytopicModel(F0, G0, [dF, -dF], [np.zeros((n, 1))] * 2, dt=dt, name=name)
