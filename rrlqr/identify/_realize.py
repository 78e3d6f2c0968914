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

__all__ = ["AxisStructure", "coefficients_of", "polytopic_model", "realize", "with_coefficients"]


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


def _entries(st: AxisStructure, j: int, layout: Layout) -> list[tuple[str, int, int]]:
    """Where each coefficient of axis ``st`` (input ``j``) sits, in ``theta``'s order: ``("F" | "G", row,
    column)``."""
    v = layout.index(st.axis)
    where = [("F", v, v)]
    if st.order == 2:
        where.append(("F", v, layout.index(f"{st.axis}[-1]")))
    for jb in range(st.order):
        lag = st.delay_steps + jb
        where.append(("G", v, j) if lag == 0 else ("F", v, layout.index(f"sp_{st.axis}[-{lag}]")))
    return where


def coefficients_of(F: np.ndarray, G: np.ndarray, structures: list[AxisStructure],
                    layout: Layout) -> list[np.ndarray]:
    """Per axis, its coefficients ``theta = [a1, (a2), b1, (b2)]`` read from ``F (n, n)``, ``G (n, m)`` (the
    inverse of :func:`with_coefficients`)."""
    mats = {"F": np.asarray(F, dtype=float), "G": np.asarray(G, dtype=float)}
    return [np.array([mats[k][r, c] for k, r, c in _entries(st, j, layout)])
            for j, st in enumerate(structures)]


def with_coefficients(F: np.ndarray, G: np.ndarray, structures: list[AxisStructure], layout: Layout,
                      thetas: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Copies of ``F (n, n)``, ``G (n, m)`` with each axis's coefficients ``thetas[j]`` written in, every
    other entry (positions, shift registers) kept."""
    mats = {"F": np.array(F, dtype=float), "G": np.array(G, dtype=float)}
    for j, (st, th) in enumerate(zip(structures, thetas, strict=True)):
        for (k, r, c), value in zip(_entries(st, j, layout), th, strict=True):
            mats[k][r, c] = value
    return mats["F"], mats["G"]


def _structure(structures: list[AxisStructure], dt: float, layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """``F (n, n)``, ``G (n, m)`` with the model's fixed entries (history shifts, delay chains, positions
    integrating velocities, ``dt`` in s) and zeros where the coefficients go (:func:`with_coefficients`)."""
    n, m = layout.n, layout.m
    F, G = np.zeros((n, n)), np.zeros((n, m))
    idx = layout.index
    for j, s in enumerate(structures):
        v = idx(s.axis)
        if s.order == 2:
            F[idx(f"{s.axis}[-1]"), v] = 1.0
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


def polytopic_model(F: np.ndarray, G: np.ndarray, structures: list[AxisStructure], layout: Layout,
                    nominal: np.ndarray, vertices: np.ndarray, *, dt: float,
                    name: str = "identified") -> PolytopicModel:
    """The polytopic model whose nominal and vertices are ``F (n, n)``, ``G (n, m)`` with the coefficients
    ``nominal (P,)`` and each row of ``vertices (V, P)`` written in (axes side by side, ``P = sum 2
    order``; :func:`with_coefficients`)."""
    bounds = np.cumsum([0] + [s.n_coefficients for s in structures])

    def split(theta: np.ndarray) -> list[np.ndarray]:
        theta = np.asarray(theta, dtype=float)
        if theta.shape != (bounds[-1],):
            raise ValueError(f"coefficients must have length {bounds[-1]}, got {theta.shape}")
        return [theta[bounds[i]:bounds[i + 1]] for i in range(len(structures))]

    F0, G0 = with_coefficients(F, G, structures, layout, split(nominal))
    Fv, Gv = [], []
    for vert in np.atleast_2d(np.asarray(vertices, dtype=float)):
        Fi, Gi = with_coefficients(F, G, structures, layout, split(vert))
        Fv.append(Fi - F0)
        Gv.append(Gi - G0)
    return PolytopicModel(F0, G0, Fv, Gv, dt=dt, name=name)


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
    model = polytopic_model(*_structure(structures, dt, layout), structures, layout, nominal, vertices,
                            dt=dt, name=name)
    q = np.array([40.0 if p.kind == "position" else 1.0 for p in layout.parsed])
    weights = Weights(np.diag(q) * dt, np.eye(layout.m) * dt, np.eye(layout.n))
    return model, layout, weights
