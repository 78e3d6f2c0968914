"""Realize identified per-axis velocity loops as one state-space model with named states.

Per axis (``AXIS`` its velocity, ``u`` its setpoint, ``d`` the delay, coefficients of :mod:`._fit`)::

    AXIS_{k+1}      = a1 AXIS_k + a2 AXIS[-1]_k + b1 u_{k-d} + b2 u_{k-d-1}     (a2, b2 only for order 2)
    AXIS[-1]_{k+1}  = AXIS_k                                                   (order 2)
    sp_AXIS[-1]_{k+1} = u_k,   sp_AXIS[-j]_{k+1} = sp_AXIS[-(j-1)]_k             (j = 2 .. d + order - 1)
    POS_{k+1}       = POS_k + dt AXIS_k

where ``u_{k-j}`` is the state ``sp_AXIS[-j]`` (``j >= 1``) or the input (``j = 0``). The matrices are affine
in the coefficients, so vertices in coefficient space are vertices of the model.

States are ordered as the built-in layout where it applies: velocities of the axes, their positions, then
history entries per axis. A first-order, delay-free model of all four axes is exactly the built-in layout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._layout import POSITION_OF, Layout
from .._model import PolytopicModel, Weights

__all__ = ["AxisStructure", "realize"]


@dataclass(frozen=True)
class AxisStructure:
    """Order and delay of one axis's model; ``axis`` in {"vn", "ve", "vd", "yaw_rate"}."""

    axis: str
    order: int
    delay_steps: int

    @property
    def n_coefficients(self) -> int:
        """Length of ``theta``: ``2 order``."""
        return 2 * self.order

    def history_states(self) -> list[str]:
        """History entries this axis needs."""
        names = [f"{self.axis}[-1]"] if self.order == 2 else []
        names += [f"sp_{self.axis}[-{j}]" for j in range(1, self.delay_steps + self.order)]
        return names


def layout_of(structures: list[AxisStructure]) -> Layout:
    """The layout of the realization of ``structures`` (in their order)."""
    states = [s.axis for s in structures] + [POSITION_OF[s.axis] for s in structures]
    for s in structures:
        states += s.history_states()
    return Layout(tuple(states), tuple(f"sp_{s.axis}" for s in structures))


def _matrices(structures: list[AxisStructure], thetas: list[np.ndarray], dt: float,
              layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    n, m = layout.n, layout.m
    F, G = np.zeros((n, n)), np.zeros((n, m))
    idx = layout.index
    for j, (s, th) in enumerate(zip(structures, thetas, strict=True)):
        v = idx(s.axis)
        a, b = th[: s.order], th[s.order:]
        F[v, v] = a[0]
        if s.order == 2:
            F[v, idx(f"{s.axis}[-1]")] = a[1]
            F[idx(f"{s.axis}[-1]"), v] = 1.0
        for jb, coef in enumerate(b):
            lag = s.delay_steps + jb
            if lag == 0:
                G[v, j] = coef
            else:
                F[v, idx(f"sp_{s.axis}[-{lag}]")] = coef
        for lag in range(1, s.delay_steps + s.order):
            row = idx(f"sp_{s.axis}[-{lag}]")
            if lag == 1:
                G[row, j] = 1.0
            else:
                F[row, idx(f"sp_{s.axis}[-{lag - 1}]")] = 1.0
        p = idx(POSITION_OF[s.axis])
        F[p, p] = 1.0
        F[p, v] = dt
    return F, G


def realize(structures: list[AxisStructure], nominal: np.ndarray, vertices: np.ndarray, *, dt: float,
            name: str = "identified") -> tuple[PolytopicModel, Layout, Weights]:
    """The polytopic model of identified axes, its layout and default weights.

    Parameters
    ----------
    structures : list of AxisStructure
        One per axis, in input order.
    nominal : (P,) array_like
        Nominal coefficients, axes side by side (``P = sum 2 order``).
    vertices : (V, P) array_like
        Vertex coefficients.
    dt : float
        Sample time, s.
    name : str

    Returns
    -------
    model : PolytopicModel
        ``F0, G0`` at ``nominal``; ``F_i, G_i`` the vertex minus the nominal.
    layout : Layout
    weights : Weights
        ``Q = dt diag(1 velocity and history, 40 position)``, ``R = dt I``, ``P0 = I``: the built-in ``px4``
        model's weights extended to the new states.
    """
    layout = layout_of(structures)
    bounds = np.cumsum([0] + [s.n_coefficients for s in structures])

    def split(theta: np.ndarray) -> list[np.ndarray]:
        theta = np.asarray(theta, dtype=float)
        if theta.shape != (bounds[-1],):
            raise ValueError(f"coefficients must have length {bounds[-1]}, got {theta.shape}")
        return [theta[bounds[i]:bounds[i + 1]] for i in range(len(structures))]

    F0, G0 = _matrices(structures, split(nominal), dt, layout)
    Fv, Gv = [], []
    for vert in np.atleast_2d(np.asarray(vertices, dtype=float)):
        F, G = _matrices(structures, split(vert), dt, layout)
        Fv.append(F - F0)
        Gv.append(G - G0)
    model = PolytopicModel(F0, G0, Fv, Gv, dt=dt, name=name)
    q = np.array([40.0 if p.kind == "position" else 1.0 for p in layout.parsed])
    weights = Weights(np.diag(q) * dt, np.eye(layout.m) * dt, np.eye(layout.n))
    return model, layout, weights
