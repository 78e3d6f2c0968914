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

Other layouts (fewer axes, history states for delays and second-order loops) name their states and inputs
(:class:`rrlqr._layout.Layout`, vocabulary in :mod:`rrlqr._layout`): ``VehicleModel.layout``. The input then
has one entry per axis of the layout (``layout.axes``); the axes a model leaves out are flown by position
hold (the controller) or by the built-in ``px4`` nominal loop (the mock, :meth:`VehicleModel.completed`).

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

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from . import examples
from ._layout import (
    AXES,
    DEFAULT_INPUTS,
    DEFAULT_STATES,
    POSITION_OF,
    Layout,
    check_layout_names,
    parse_state,
)
from ._model import PolytopicModel, Weights

__all__ = [
    "AXES", "DEFAULT_INPUTS", "DEFAULT_STATES", "POSITION_OF", "STATE_LABELS", "VEHICLES", "Layout",
    "VehicleModel", "check_layout_names", "get_vehicle", "parse_state", "px4", "quadrotor",
    "trajectory_states",
    "vehicle_from_file",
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
        Absolute-coordinate model in the state layout ``layout`` (default: :data:`STATE_LABELS`, n = 8,
        m = 4).
    weights : Weights
        Default design weights for the tracking-error regulator.
    form : {"closed", "block"}
    mu : float
    beta : float or None
        Default design settings.
    input_kind : {"m/s", "normalized"}
        What ``u`` means (see the module documentation).
    input_gain : (m,) ndarray
        ``u = input_gain * setpoint`` (ones for ``"m/s"``).
    description : str
    layout : Layout
        Names of the states and inputs (default the built-in 8-state layout).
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
    layout: Layout = field(default_factory=Layout.default)

    def __post_init__(self) -> None:
        lay = self.layout
        if (self.model.n, self.model.m) != (lay.n, lay.m):
            raise ValueError(f"model {self.name!r} has n = {self.model.n}, m = {self.model.m}, its layout "
                             f"names {lay.n} states and {lay.m} inputs")
        gain = np.asarray(self.input_gain, dtype=float).reshape(-1)
        if gain.shape != (lay.m,) or not np.all(np.isfinite(gain)) or np.any(gain <= 0):
            raise ValueError(f"input_gain must be {lay.m} finite positive numbers")
        if any(p.kind == "setpoint" for p in lay.parsed) and not np.all(gain == 1.0):
            raise ValueError("a model with setpoint history states takes setpoints in m/s (input_gain 1)")
        gain.flags.writeable = False
        object.__setattr__(self, "input_gain", gain)
        object.__setattr__(self, "_G0_pinv", np.linalg.pinv(self.model.G0))
        # relative degree of each axis's velocity to the inputs, and the decoupling matrix of the inversion
        F0, G0 = self.model.F0, self.model.G0
        rows = lay.velocity_rows()
        degrees, D = [], []
        for r in rows:
            e = np.zeros(lay.n)
            e[r] = 1.0
            deg = 1
            while not np.any(np.abs(d := e @ G0) > 1e-12):
                if deg >= lay.n:
                    raise ValueError(f"model {self.name!r}: no input reaches the velocity "
                                     f"{lay.states[r]!r}")
                e = e @ F0
                deg += 1
            degrees.append(deg)
            D.append(d)
        object.__setattr__(self, "_degrees", np.array(degrees, dtype=int))
        object.__setattr__(self, "_D_pinv", np.linalg.pinv(np.array(D)))
        object.__setattr__(self, "_F0_powers", [np.linalg.matrix_power(F0, int(k)) for k in degrees])

    @property
    def dt(self) -> float:
        """Sample time of the model, s."""
        return self.model.dt

    @property
    def relative_degrees(self) -> np.ndarray:
        """Samples from each input to the first response of its velocity, ``(m,)`` int (1 + delay)."""
        return self._degrees  # type: ignore[attr-defined,no-any-return]

    def input_from_setpoint(self, setpoint: np.ndarray) -> np.ndarray:
        """Model input ``u (..., m)`` from a setpoint ``(..., 4)`` = (vn, ve, vd m/s, yaw rate rad/s)."""
        return np.asarray(setpoint, dtype=float)[..., self.layout.axis_indices] * self.input_gain

    def setpoint_from_input(self, u: np.ndarray) -> np.ndarray:
        """Setpoints ``(..., m)`` on the layout's axes (m/s, rad/s) that carry the model input ``u``."""
        return np.asarray(u, dtype=float) / self.input_gain

    def feedforward(self, s_ref: np.ndarray, s_ref_next: np.ndarray) -> np.ndarray:
        """Input that moves the *nominal* model from ``s_ref`` to ``s_ref_next``, least squares, ``(..., m)``.

        ``u_ff = G0^+ (s_ref_next - F0 s_ref)`` over model states ``(..., n)``: exact on the velocity rows
        of a delay-free first-order model. Models with delays or history states need the preview of
        :meth:`inverse_input`.
        """
        r = np.asarray(s_ref_next, dtype=float) - np.asarray(s_ref, dtype=float) @ self.model.F0.T
        return r @ self._G0_pinv.T  # type: ignore[attr-defined]

    def inverse_input(self, x_ref: np.ndarray, future_velocity: np.ndarray) -> np.ndarray:
        """Input that puts the nominal model's velocities on a reference, with preview.

        Axis ``j``'s velocity first responds to the input ``r_j`` samples later (:attr:`relative_degrees`), so
        ``u = D^+ (v_ref(t + r_j dt) - e_j F0^r_j x_ref)`` with ``D`` the rows ``e_j F0^(r_j - 1) G0``: the
        model inversion. For a delay-free first-order model it equals :meth:`feedforward`.

        Parameters
        ----------
        x_ref : (n,) array_like
            Reference model state now (history entries included).
        future_velocity : (m,) array_like
            ``v_ref`` of each input axis at ``t + r_j dt``.

        Returns
        -------
        (m,) ndarray
        """
        x = np.asarray(x_ref, dtype=float)
        rows = self.layout.velocity_rows()
        free = np.stack([x @ P[r] for P, r in zip(self._F0_powers, rows, strict=True)],  # type: ignore[attr-defined]
                        axis=-1)
        return (np.asarray(future_velocity, dtype=float) - free) @ self._D_pinv.T  # type: ignore[attr-defined]

    def feedforward_table(self, reference: np.ndarray) -> np.ndarray:
        """Feed-forward setpoints along a reference sampled on the control grid (the nominal inversion).

        The one code path of the feed-forward: :class:`offboard.TrackingController` flies it, and
        :func:`rrlqr.tuning.tune` scores gains with it. Row ``k`` is the setpoint to send at ``t = k dt``:
        on the model's axes the input of :meth:`inverse_input` (preview :attr:`relative_degrees`) carried
        as a setpoint (:meth:`setpoint_from_input`), on the axes the model leaves out the reference's own
        velocity. The inversion runs along the nominal model's own simulation (from rest at the reference's
        start), so that the state it predicts from is consistent with the inputs it chose: the recursion is
        then as stable as the model's zeros (a trajectory's velocities with an inconsistent input history
        would excite the model's poles instead).

        Parameters
        ----------
        reference : (N, 8) array_like
            ``s_ref(k dt)`` in the telemetry layout :data:`STATE_LABELS` (:func:`trajectory_states`).

        Returns
        -------
        (N, 4) ndarray
            Setpoints (north, east, down m/s, yaw rate rad/s).
        """
        table = np.asarray(reference, dtype=float)
        if table.ndim != 2 or table.shape[1] != 8:
            raise ValueError(f"reference must have shape (N, 8), got {table.shape}")
        N = len(table)
        sp = np.zeros((N, 4))
        if N == 0:
            return sp
        sp[:] = table[:, :4]
        lay = self.layout
        H, axes, preview = lay.history, lay.axis_indices, self.relative_degrees
        F0, G0 = self.model.F0, self.model.G0
        x = lay.form(np.repeat(table[:1], H + 1, axis=0), np.repeat(sp[:1], H, axis=0))
        for k in range(N):
            u = self.inverse_input(x, table[np.minimum(k + preview, N - 1), axes])
            sp[k, axes] = self.setpoint_from_input(u)
            x = F0 @ x + G0 @ u
        return sp

    def completed(self) -> tuple[VehicleModel, np.ndarray]:
        """This model with every axis it leaves out added as the built-in ``px4`` nominal loop, for a plant.

        Returns
        -------
        vehicle : VehicleModel
            All four axes (its inputs cover vn, ve, vd, yaw_rate; the added axes have no uncertainty).
        output : (8, N) ndarray
            Maps its state to the vehicle layout :data:`STATE_LABELS`.
        """
        lay = self.layout
        missing = [a for a in AXES if a not in lay.axes]
        n, m, k = lay.n, lay.m, len(missing)
        tau = dict(zip(AXES, (0.30, 0.30, 0.25, 0.20), strict=True))
        dt = self.dt

        def grow(F: np.ndarray, G: np.ndarray, nominal: bool) -> tuple[np.ndarray, np.ndarray]:
            Fa, Ga = np.zeros((n + 2 * k, n + 2 * k)), np.zeros((n + 2 * k, m + k))
            Fa[:n, :n], Ga[:n, :m] = F, G
            for i, _axis in enumerate(missing):
                v, p = n + i, n + k + i
                c = dt / tau[_axis]
                if nominal:
                    Fa[v, v], Ga[v, m + i] = 1.0 - c, c
                    Fa[p, p], Fa[p, v] = 1.0, dt
            return Fa, Ga

        F0, G0 = grow(self.model.F0, self.model.G0, True)
        pert = [grow(F, G, False) for F, G in zip(self.model.F, self.model.G, strict=True)]
        model = PolytopicModel(F0, G0, [f for f, _ in pert], [g for _, g in pert], dt=dt, name=self.name)
        layout = Layout(lay.states + tuple(missing) + tuple(POSITION_OF[a] for a in missing),
                        lay.inputs + tuple(f"sp_{a}" for a in missing))
        output = np.zeros((8, layout.n))
        for j, p in enumerate(layout.parsed):
            if p.lag == 0:
                output[p.index + (4 if p.kind == "position" else 0), j] = 1.0
        q = np.diag(np.r_[np.diag(self.weights.Q), np.full(2 * k, dt)])
        weights = Weights(q, np.diag(np.r_[np.diag(self.weights.R), np.full(k, dt)]), np.eye(layout.n))
        vehicle = VehicleModel(self.name, model, weights, self.form, self.mu, self.beta, self.input_kind,
                               np.r_[self.input_gain, np.ones(k)], self.description, layout)
        return vehicle, output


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

    Notes
    -----
    The design settings (Theorem 1, ``Q = diag(0.65 I_4, 82 I_4) dt``, ``R = I_4 dt``, ``mu_bar = 0.062``)
    were chosen by the tuner at its defaults (:func:`rrlqr.tuning.tune`, closed form: gain margin 2, delay
    margin :data:`rrlqr.TUNING_DELAY_S` = 0.15 s, 15 control periods) from the former ``Q = diag(I_4, 40 I_4)
    dt``, ``mu_bar = 1``: it flies the 12 s figure-8 on the 4 vertices and 20 seeded simplex points and
    chose ``mu_bar = 0.075 lambda_max(Q)``, the position weight x2.05 and the velocity weight x0.65 (rounded
    here): worst RMS position error 0.035 m against 0.085 m before and 0.046 m for the nominal LQR with the
    former weights, position gain about 8 1/s (3.3 before), gain margin 10+, delay margin 15+ periods. With
    the 2-period floor as the delay requirement the tuner reaches 116 1/s, which the linear model survives
    (it knows its delay exactly) and the mock's multirotor plant does not; 10 periods (14 1/s) flies the
    multirotor but not a loaded lockstep mock whose vehicle steps on while the controller is descheduled.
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
    weights = Weights(np.diag([0.65] * 4 + [82.0] * 4) * dt, np.eye(4) * dt, np.eye(8))
    return VehicleModel("px4", model, weights, "closed", 0.062, None, "m/s", np.ones(4),
                        "PX4-like first-order velocity loop, uncertain time constant and gain, "
                        "setpoints in m/s")


VEHICLES = {"px4": px4, "quadrotor": quadrotor}


def vehicle_from_file(path: str | Path, *, model_file: Any = None) -> VehicleModel:
    """A vehicle model from a model file (JSON or TOML, :mod:`rrlqr._io`), setpoints in m/s.

    The file's ``states`` and ``inputs`` give the layout (default: the built-in 8-state layout, which then
    needs n = 8, m = 4); its ``form``, ``mu`` and ``beta`` the design settings, with the defaults of
    :meth:`rrlqr.ModelFile.design_settings` for what it leaves out (the rule of ``rrlqr design``).

    Parameters
    ----------
    path : str or Path
        The model file.
    model_file : rrlqr.ModelFile, optional
        The file already read (it is then not read again).

    Raises
    ------
    ValueError
        Unreadable file, bad matrices, or a layout that does not fit the model.
    """
    from ._io import load_model_file
    mf = load_model_file(path) if model_file is None else model_file
    layout = check_layout_names(mf.states, mf.inputs, mf.model.n, mf.model.m)
    form, mu, beta, _ = mf.design_settings()
    return VehicleModel(mf.model.name, mf.model, mf.weights, form, mu, beta, "m/s", np.ones(layout.m),
                        f"model file {Path(path).name}, setpoints in m/s", layout)


def get_vehicle(name: str) -> VehicleModel:
    """Return the built-in vehicle model ``name`` (one of :data:`VEHICLES`)."""
    if name not in VEHICLES:
        from .validation import unknown_choice

        raise unknown_choice("vehicle model", name, VEHICLES, also="or a model file (.json, .toml)")
    return VEHICLES[name]()
