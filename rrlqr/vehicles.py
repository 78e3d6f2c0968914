"""Vehicle models: the one place that says what a model's state and input mean on a real vehicle.

A :class:`VehicleModel` couples a :class:`~rrlqr.PolytopicModel` in *absolute* coordinates with the meaning of
its state and input, so that the mock vehicle (which simulates it) and the offboard loop (which designs gains
for it and commands it) agree by construction.

State layout (both built-ins, as in the paper's Example 2), NED frame:

=====  =========================================  ======
index  quantity                                   unit
=====  =========================================  ======
0..2   velocity north, east, down                 m/s
3      yaw rate                                   rad/s
4..6   position north, east, down                 m
7      yaw                                        rad
=====  =========================================  ======

The tracking error is ``x = s - s_ref`` (measured minus reference), so the paper's ``x = [e_v; e_p]`` is
``s - s_ref`` in this layout. The input ``u`` has one entry per axis (north, east, down, yaw). What it means:

* ``"m/s"``: ``u`` is the velocity setpoint itself (m/s, yaw rate in rad/s), as PX4 interprets
  SET_POSITION_TARGET_LOCAL_NED velocity fields.
* ``"normalized"``: ``u`` is the identified model's normalized command (Example 2: ``v_{k+1} = Xi0 v_k +
  0.01 u_k``). It is carried in the setpoint fields as the velocity it would hold in steady state per axis,
  ``setpoint = u / input_gain`` with ``input_gain = (1 - diag(Xi0)) / dt`` (1/s), so that a first-order
  velocity loop fed that setpoint reproduces the model exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from . import examples
from ._model import PolytopicModel, Weights

__all__ = [
    "STATE_LABELS", "VEHICLES", "VehicleModel", "get_vehicle", "px4", "quadrotor", "trajectory_states",
]

#: Names of the 8 states, in order.
STATE_LABELS = ("vn_m_s", "ve_m_s", "vd_m_s", "yaw_rate_rad_s", "north_m", "east_m", "down_m", "yaw_rad")

InputKind = Literal["m/s", "normalized"]


def trajectory_states(trajectory: Any, t: np.ndarray) -> np.ndarray:
    """A NED trajectory sampled into the 8-state layout of :data:`rrlqr.vehicles.STATE_LABELS`.

    Parameters
    ----------
    trajectory : trajectories.Trajectory
        Any object with ``sample(t)`` returning a ``TrajectorySample``; must have ``frame == "ned"``.
    t : (...) array_like
        Times, s.

    Returns
    -------
    (..., 8) ndarray
        ``[v_north, v_east, v_down (m/s), yaw_rate (rad/s), north, east, down (m), yaw (rad)]``.
    """
    if getattr(trajectory, "frame", None) != "ned":
        raise ValueError(f"trajectory must be in the NED frame, got {getattr(trajectory, 'frame', None)!r}")
    smp = trajectory.sample(np.asarray(t, dtype=float))
    return np.concatenate([smp.velocity_m_s, smp.yaw_rate_rad_s[..., None],
                           smp.position_m, smp.yaw_rad[..., None]], axis=-1)


@dataclass(frozen=True, eq=False)
class VehicleModel:
    """A polytopic model of a vehicle with the meaning of its state and input.

    Attributes
    ----------
    name : str
    model : PolytopicModel
        Absolute-coordinate model, state layout :data:`STATE_LABELS` (n = 8, m = 4).
    weights : Weights
        Default design weights for the tracking-error regulator.
    form : {"closed", "block"}
    mu : float
    beta : float or None
        Default design settings.
    input_kind : {"m/s", "normalized"}
        What ``u`` means (see the module documentation).
    input_gain : (4,) ndarray
        ``u = input_gain * setpoint`` (ones for ``"m/s"``).
    description : str
    """

    name: str
    model: PolytopicModel
    weights: Weights
    form: str
    mu: float
    beta: float | None
    input_kind: InputKind
    input_gain: np.ndarray
    description: str

    def __post_init__(self) -> None:
        if (self.model.n, self.model.m) != (8, 4):
            raise ValueError(f"a vehicle model needs n = 8 and m = 4, got {(self.model.n, self.model.m)}")
        gain = np.asarray(self.input_gain, dtype=float).reshape(4)
        if not np.all(np.isfinite(gain)) or np.any(gain <= 0):
            raise ValueError("input_gain must be 4 finite positive numbers")
        gain.flags.writeable = False
        object.__setattr__(self, "input_gain", gain)
        object.__setattr__(self, "_G0_pinv", np.linalg.pinv(self.model.G0))

    @property
    def dt(self) -> float:
        """Sample time of the model, s."""
        return self.model.dt

    def input_from_setpoint(self, setpoint: np.ndarray) -> np.ndarray:
        """Model input ``u (..., 4)`` from a setpoint ``(..., 4)`` = (vn, ve, vd m/s, yaw rate rad/s)."""
        return np.asarray(setpoint, dtype=float) * self.input_gain

    def setpoint_from_input(self, u: np.ndarray) -> np.ndarray:
        """Setpoint ``(..., 4)`` = (vn, ve, vd m/s, yaw rate rad/s) that carries the model input ``u``."""
        return np.asarray(u, dtype=float) / self.input_gain

    def feedforward(self, s_ref: np.ndarray, s_ref_next: np.ndarray) -> np.ndarray:
        """Input that moves the *nominal* model from ``s_ref`` to ``s_ref_next``, least squares, ``(..., 4)``.

        ``u_ff = G0^+ (s_ref_next - F0 s_ref)``: exact on the velocity rows, which is where ``G0`` acts.
        """
        r = np.asarray(s_ref_next, dtype=float) - np.asarray(s_ref, dtype=float) @ self.model.F0.T
        return r @ self._G0_pinv.T  # type: ignore[attr-defined]


def _velocity_position_model(A_v: np.ndarray, B_v: np.ndarray, dA: list[np.ndarray], dB: list[np.ndarray],
                             dt: float, name: str) -> PolytopicModel:
    """``v_{k+1} = A_v v + B_v u``, ``p_{k+1} = p + dt v``, with vertex perturbations on the velocity rows."""
    Z = np.zeros((4, 4))
    F0 = np.block([[A_v, Z], [dt * np.eye(4), np.eye(4)]])
    G0 = np.vstack([B_v, Z])
    F = [np.block([[d, Z], [Z, Z]]) for d in dA]
    G = [np.vstack([d, Z]) for d in dB]
    return PolytopicModel(F0, G0, F, G, dt=dt, name=name)


def quadrotor() -> VehicleModel:
    """The paper's Example 2 quadrotor (normalized commands, dt = 0.01 s) with the paper's weights."""
    ex = examples.quadrotor()
    gain = (1.0 - np.diag(ex.model.F0[:4, :4])) / ex.model.dt
    return VehicleModel("quadrotor", ex.model, ex.weights, ex.form, ex.mu, ex.beta, "normalized", gain,
                        "paper's Example 2: identified quadrotor velocity model, normalized commands")


def px4(*, dt: float = 0.01, tau_s: tuple[float, float, float, float] = (0.30, 0.30, 0.25, 0.20),
        tau_range: tuple[float, float] = (0.6, 1.6),
        gain_range: tuple[float, float] = (0.8, 1.2)) -> VehicleModel:
    """A PX4-like velocity loop: first-order lag per axis with uncertain time constant and gain.

    ``v_{k+1} = (1 - c) v_k + k c u_k``, ``c = dt / tau``, ``u`` = velocity setpoint (m/s, rad/s). The time
    constant ranges over ``tau_range * tau_s`` and the gain over ``gain_range``; with ``c`` as parameter the
    set of ``(1 - c, k c)`` is exactly the quadrilateral spanned by its four corners, so the model's V = 4
    vertices cover it without conservatism (per axis, all axes moving together).

    Parameters
    ----------
    dt : float
        Sample time, s.
    tau_s : 4 floats
        Nominal time constants (north, east, down, yaw), s.
    tau_range : (low, high)
        Multipliers of ``tau_s`` spanned by the polytope.
    gain_range : (low, high)
        Range of the static gain of the velocity loop.
    """
    tau = np.asarray(tau_s, dtype=float)
    if tau.shape != (4,) or np.any(tau <= 0):
        raise ValueError("tau_s must be 4 positive time constants")
    lo, hi = (float(v) for v in tau_range)
    klo, khi = (float(v) for v in gain_range)
    if not (0 < lo <= 1 <= hi) or not (0 < klo <= 1 <= khi):
        raise ValueError("tau_range and gain_range must bracket 1 with positive bounds")
    c0 = dt / tau
    A_v, B_v = np.diag(1.0 - c0), np.diag(c0)
    dA, dB = [], []
    for t_mult in (lo, hi):
        for k in (klo, khi):
            c = dt / (tau * t_mult)
            dA.append(np.diag(1.0 - c) - A_v)
            dB.append(np.diag(k * c) - B_v)
    model = _velocity_position_model(A_v, B_v, dA, dB, dt, "px4")
    weights = Weights(np.diag([1.0] * 4 + [40.0] * 4) * dt, np.eye(4) * dt, np.eye(8))
    return VehicleModel("px4", model, weights, "closed", 1.0, None, "m/s", np.ones(4),
                        "PX4-like first-order velocity loop, uncertain time constant and gain, "
                        "setpoints in m/s")


VEHICLES = {"px4": px4, "quadrotor": quadrotor}


def get_vehicle(name: str) -> VehicleModel:
    """Return the built-in vehicle model ``name`` (one of :data:`VEHICLES`)."""
    if name not in VEHICLES:
        from .validation import unknown_choice

        raise unknown_choice("vehicle model", name, VEHICLES, also="or a model file (.json, .toml)")
    return VEHICLES[name]()
