"""The paper's examples, with the weights and penalties the paper uses (Section V).

``paper1``: Example 1 (adapted from [26]), n = 4, m = 1, V = 2. Table 1 uses the block form with
``beta = 1.2`` (found by reproduction: other values of beta do not fit the table), ``P0 = I4``, ``Q = I4``,
``R = 1``; the text quotes ``mu_bar = 1.2e15``.

``quadrotor``: Example 2, the 4-DOF trajectory-tracking error model of a commercial quadrotor, n = 8, m = 4,
V = 2, ``dt = 0.01 s``. State ``x = [e_v; e_p]`` over (x, y, z, yaw): velocity errors (m/s, rad/s) then
position errors (m, rad). Inputs are the *normalized* velocity commands of the identified model
(``v_{k+1} = Xi0 v_k + 0.01 u_k``), not m/s. Closed form, ``mu_bar = 1e10``, ``P0 = 1e12 I8``, ``R = I4``,
``Q = diag(0.5e10 I4, 1e10 I4)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._model import PolytopicModel, Weights

__all__ = ["EXAMPLES", "K_PAPER_QUADROTOR", "K_REF26_QUADROTOR", "QUADROTOR_INPUTS", "QUADROTOR_STATES",
           "Example", "default_labels", "get", "paper1", "quadrotor"]


@dataclass(frozen=True, eq=False)
class Example:
    """A built-in example: model, weights and the paper's default design settings.

    ``states`` and ``inputs`` name the entries of ``x`` and ``u`` in order, with their units as a suffix
    (``e_vx_m_s``: m/s); exported gains carry them.
    """

    name: str
    model: PolytopicModel
    weights: Weights
    form: str
    mu: float
    beta: float | None
    description: str
    states: tuple[str, ...] = ()
    inputs: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "states", tuple(self.states) or default_labels("x", self.model.n))
        object.__setattr__(self, "inputs", tuple(self.inputs) or default_labels("u", self.model.m))


def default_labels(prefix: str, count: int) -> tuple[str, ...]:
    """``(prefix1, ..., prefixN)``: the names of states or inputs whose meaning is not given."""
    return tuple(f"{prefix}{i + 1}" for i in range(count))


def paper1() -> Example:
    """Example 1: the 4-state, 1-input system of [26] with vertices ``(rho F_i, G_i)``, ``F2 = -F1``."""
    F0 = np.array([[0.8, -0.25, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.2, 0.03], [0.0, 0.0, 1.0, 0.0]])
    G0 = np.array([[0.5], [0.0], [0.5], [0.0]])
    F1 = np.zeros((4, 4))
    F1[2] = [0.8, -0.5, 0.0, 1.0]
    G1 = np.array([[-0.5], [0.0], [0.5], [0.0]])
    model = PolytopicModel(F0, G0, [F1, -F1], [G1, -G1], dt=1.0, name="paper1")
    return Example("paper1", model, Weights(np.eye(4), np.eye(1), np.eye(4)), "block", 1.2e15, 1.2,
                   "Example 1 (Table 1): block form, beta = 1.2, mu = 1.2e15, P0 = Q = I4, R = 1")


_XI0 = np.array([[0.9985, 0.0003, 0, 0], [0.0003, 0.9970, 0, 0], [0, 0, 0.9755, 0], [0, 0, 0, 0.9893]])
_XI1 = -np.array([[1.37, 5.99, 0, 0], [4.64, 6.82, 0, 0], [0, 0, 1.29, 0], [0, 0, 0, 3.12]])
_XI2 = np.array([[0.80, 2.66, 0, 0], [3.10, 6.21, 0, 0], [0, 0, 1.04, 0], [0, 0, 0, 5.13]])
_UPS1 = -np.array([[0.1, 0, 0, 0], [1.1, 0.3, 0, 0], [0, 0, 0.1, 0], [0, 0, 0, 2.0]])
_UPS2 = np.array([[6.5, 7.4, 0, 0], [0.8, 4.3, 0, 0], [0, 0, 0.1, 0], [0, 0, 0, 1.9]])

#: The gain K printed in the paper for Example 2 (Theorem 1), shape (4, 8). The paper prints K^T (8 x 4).
K_PAPER_QUADROTOR = np.array([
    [-60.7374, 23.1583, 0, 0],
    [22.3468, -48.7937, 0, 0],
    [0, 0, -99.4591, 0],
    [0, 0, 0, -74.5335],
    [-82.7444, 33.4338, 0, 0],
    [31.64482, -64.1943, 0, 0],
    [0, 0, -140.2319, 0],
    [0, 0, 0, -102.0202],
]).T.copy()
K_PAPER_QUADROTOR.flags.writeable = False

#: The gain K_ref[26] printed in the paper for Example 2 ([26, Theorem 3]), shape (4, 8) (printed as K^T).
K_REF26_QUADROTOR = np.array([
    [-72.3857, 2.6812, 0, 0],
    [25.2426, -78.7751, 0, 0],
    [0, 0, -96.8010, 0],
    [0, 0, 0, -97.2112],
    [-41.1403, 1.7914, 0, 0],
    [13.8486, -43.3649, 0, 0],
    [0, 0, -56.3373, 0],
    [0, 0, 0, -54.8025],
]).T.copy()
K_REF26_QUADROTOR.flags.writeable = False


def quadrotor() -> Example:
    """Example 2: the quadrotor tracking-error model, ``x = [e_v; e_p]``, normalized velocity commands."""
    Z = np.zeros((4, 4))
    F0 = np.block([[_XI0, Z], [0.01 * np.eye(4), np.eye(4)]])
    G0 = np.vstack([0.01 * np.eye(4), Z])
    F = [np.block([[1e-2 * X, Z], [Z, Z]]) for X in (_XI1, _XI2)]
    G = [np.vstack([1e-3 * U, Z]) for U in (_UPS1, _UPS2)]
    model = PolytopicModel(F0, G0, F, G, dt=0.01, name="quadrotor")
    weights = Weights(np.diag([0.5e10] * 4 + [1e10] * 4), np.eye(4), 1e12 * np.eye(8))
    return Example("quadrotor", model, weights, "closed", 1e10, None,
                   "Example 2: closed form, mu_bar = 1e10, P0 = 1e12 I8, Q = diag(0.5e10 I4, 1e10 I4), "
                   "R = I4", QUADROTOR_STATES, QUADROTOR_INPUTS)


#: Example 2's state x = [e_v; e_p] over (x, y, z, yaw): velocity errors, then position errors (unit suffix).
QUADROTOR_STATES = ("e_vx_m_s", "e_vy_m_s", "e_vz_m_s", "e_yaw_rate_rad_s", "e_x_m", "e_y_m", "e_z_m",
                    "e_yaw_rad")
#: Example 2's input: the identified model's normalized velocity commands (no physical unit).
QUADROTOR_INPUTS = ("u_x_normalized", "u_y_normalized", "u_z_normalized", "u_yaw_normalized")


EXAMPLES = {"paper1": paper1, "quadrotor": quadrotor}


def get(name: str) -> Example:
    """Return the built-in example ``name`` (one of :data:`EXAMPLES`)."""
    if name not in EXAMPLES:
        from .validation import unknown_choice

        raise unknown_choice("example", name, EXAMPLES)
    return EXAMPLES[name]()
