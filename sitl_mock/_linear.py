"""The linear plant: the uncertain polytopic model itself, the mock's default physics.

``s_{k+1} = F(alpha_k) s_k + G(alpha_k) u_k`` stepped by :meth:`rrlqr.PolytopicModel.step`, behind the
internal modes' position P loop (see :class:`LinearPlant`). A scheduled change (``--change T:alpha=...``)
fixes ``alpha`` from ``T`` s after arming on. The model's state need not be the 8-state
vehicle layout: an ``output`` matrix maps it to the reported state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from rrlqr import PolytopicModel
from rrlqr.vehicles import Layout, VehicleModel

from ._alpha import AlphaSource, parse_alpha
from ._changes import ChangeSchedule, VehicleChange, check_changes
from ._limits import Limits
from ._plant import GROUND_TOLERANCE_M, PlantSetpoint, StepResult, resting_on_ground, wrap_angle

__all__ = ["LinearPlant"]

# Position P loop of the linear plant's internal modes, and its velocity loop's slowest time constant.
_KP_POS = (1.0, 1.0, 1.0)  # 1/s
_KP_YAW = 1.0  # 1/s
_TAU_LOOP_S = 0.3
_STATE_BOUND = 1e9
_GRAVITY_M_S2 = 9.80665


class LinearPlant:
    """The uncertain polytopic model as the plant: today's physics of the mock, exactly.

    One step of the model's ``dt``::

        v_cmd = velocity + Kp (position - p)   on position axes; yaw: rate, or Kp_yaw wrap(yaw - psi)
        v_cmd = clamp(v_cmd), climb limited to max_up_m_s
        sp    = v_cmd on direct axes, ff v_cmd - Kv v on the others (the internal velocity loop)
        u     = vehicle.input_from_setpoint(clamp(sp)); alpha = alpha_source(k, k dt)
        x     = model.step(x, u, alpha) (+ process noise)
        ground contact: down >= 0 clamps down to 0 and downward velocity to <= 0 (all velocities to 0
        when disarmed)

    Disarmed (``setpoint`` None): zero setpoint on the ground, a fall at the vertical limit in the air. The
    internal velocity loop's gains come from the nominal model, so that every axis responds at least as
    fast as a 0.3 s first-order lag with unit gain; for the ``"px4"`` model the loop is the identity.

    Parameters
    ----------
    vehicle : VehicleModel
        The model and the meaning of its input.
    alpha : AlphaSource
        Simplex points, one per step.
    limits : Limits
        Setpoint limits (velocity, yaw rate).
    rng : numpy.random.Generator
        Generator of the process noise.
    model : PolytopicModel or None
        The model stepped, with m = 4 inputs in the vehicle's input convention (default
        ``vehicle.model``). Its state may hold more than the vehicle layout (history states of an
        identified model): then ``output`` says what is reported.
    output : (8, n) array_like or None
        Maps the model state to the vehicle layout, ``s = output @ x``; None (default) for a model whose
        state is the vehicle layout (n = 8, identity), or for a model that names another layout
        (``vehicle.layout``), which is completed first: the axes it leaves out are added as the built-in
        ``px4`` nominal loop (:meth:`rrlqr.vehicles.VehicleModel.completed`) and ``output`` is the layout's.
        With an ``output`` the reported state is ``output @ x``, ground contact clamps the reported state
        only, the internal velocity loop is the identity (the model's input is taken as the velocity
        setpoint), and a diverged step keeps the last state.
    process_noise : (8,) or (n,) ndarray
        Per-state standard deviation of the noise added to the model state after each step; an (8,) one
        for a model with another layout applies to the states it reports (``output.T @ noise``).
    changes : sequence of VehicleChange or str
        Changes in flight (``--change T:alpha=A1,...,AV``; :mod:`sitl_mock._changes`): from ``T`` s after
        the first arming (the plant's steps times ``dt``) the model flies the fixed polytope point given,
        in place of ``alpha``, as ``--alpha fixed:A1,...,AV`` would.

    Attributes
    ----------
    alpha_source : AlphaSource
        Where the simplex points come from now (``alpha``, or the fixed point of the last change applied).
    """

    kind = "linear"

    def __init__(self, vehicle: VehicleModel, alpha: AlphaSource, *, limits: Limits,
                 process_noise: np.ndarray, rng: np.random.Generator, model: PolytopicModel | None = None,
                 output: Any = None, changes: Sequence[VehicleChange | str] = ()) -> None:
        if model is None and output is None and vehicle.layout != Layout.default():
            vehicle, output = vehicle.completed()
            noise = np.asarray(process_noise, dtype=float)
            if noise.shape == (8,):
                process_noise = output.T @ noise
        self.vehicle = vehicle
        self.model = vehicle.model if model is None else model
        if self.model.m != 4 or not math.isclose(self.model.dt, vehicle.dt, rel_tol=1e-9):
            raise ValueError(f"the model must have m = 4 inputs and dt = {vehicle.dt:g} s, got "
                             f"m = {self.model.m}, dt = {self.model.dt:g} s")
        self.dt = float(vehicle.dt)
        self.alpha_source = alpha
        changes = check_changes(changes, self.kind)
        self._schedule = ChangeSchedule(changes)
        self.limits = limits
        self._noise = np.asarray(process_noise, dtype=float)
        self._rng = rng
        n = self.model.n
        if output is None:
            if n != 8:
                raise ValueError(f"a model with n = {n} states needs an output map (8, {n}) to the vehicle "
                                 "layout")
            self._output = None
        else:
            out = np.asarray(output, dtype=float)
            if out.shape != (8, n) or not np.all(np.isfinite(out)):
                raise ValueError(f"output must be a finite (8, {n}) matrix, got shape {out.shape}")
            self._output = out
        if self._noise.shape != (n,):
            raise ValueError(f"process_noise must have shape ({n},), got {self._noise.shape}")
        self._noisy = bool(np.any(self._noise > 0))
        self.k = 0
        self.x = np.zeros(n)
        self.state = np.zeros(8)
        self.accel_ned = np.zeros(3)
        self.alpha = np.full(self.model.V, 1.0 / self.model.V)
        self.applied = np.zeros(4)
        self.u = np.zeros(4)
        ff, kv = self._velocity_loop_gains()
        self._ff, self._kv = ff.tolist(), kv.tolist()
        for change in changes:  # a point of the wrong size is refused now, not in flight
            self._fixed_alpha(change)

    def _fixed_alpha(self, change: VehicleChange) -> AlphaSource:
        """The fixed point ``change`` sets, for this model's vertices."""
        weights = ",".join(repr(float(w)) for w in change.values["alpha"])  # type: ignore[union-attr]
        try:
            return parse_alpha(f"fixed:{weights}", self.model.V)
        except ValueError as exc:
            where = repr(change.spec) if change.spec else f"at {change.time_s:g} s"
            raise ValueError(f"--change {where}: {exc}") from None

    @property
    def applied_changes(self) -> list[tuple[float, dict[str, Any]]]:
        """The changes applied so far: (s after the first arming, at the start of the step it took effect
        in; its values) per change, in order."""
        return self._schedule.applied

    def _velocity_loop_gains(self) -> tuple[np.ndarray, np.ndarray]:
        ff, kv = np.ones(4), np.zeros(4)
        if self._output is not None:
            return ff, kv  # a model with history states: its input is taken as the velocity setpoint
        c_min = min(1.0, self.dt / _TAU_LOOP_S)
        for i in range(4):
            a = float(self.model.F0[i, i])
            b = float(self.model.G0[i, i]) * float(self.vehicle.input_gain[i])
            if b <= 1e-12 or not math.isfinite(a):
                continue
            c = max(c_min, 1.0 - a)
            ff[i], kv[i] = c / b, max(0.0, (a - 1.0 + c) / b)
        return ff, kv

    def command(self, setpoint: PlantSetpoint | None) -> np.ndarray:
        """The velocity setpoint (4,) (vn, ve, vd m/s, yaw rate rad/s) the model gets for ``setpoint``."""
        return np.array(self._command(setpoint))

    def _command(self, setpoint: PlantSetpoint | None) -> list[float]:
        # plain floats, element by element: the same arithmetic as the vector form, a third of the time
        s = self.state
        if setpoint is None:
            touching = s[6] >= -GROUND_TOLERANCE_M
            return [0.0, 0.0, 0.0 if touching else self.limits.vertical_m_s, 0.0]
        sp = setpoint
        rate = sp.yaw_rate_rad_s if math.isnan(sp.yaw_rad) else _KP_YAW * wrap_angle(sp.yaw_rad - float(s[7]))
        v = self.limits.clamp_values([*sp.velocity_toward(s[4:7].tolist(), _KP_POS), rate])
        direct, ff, kv = sp.direct, self._ff, self._kv
        return [v[i] if direct[i] else ff[i] * v[i] - kv[i] * float(s[i]) for i in range(4)]

    def step(self, setpoint: PlantSetpoint | None, dt: float, *, armed: bool) -> StepResult:
        """One model step toward ``setpoint`` (None: disarmed).

        Parameters
        ----------
        setpoint : PlantSetpoint or None
        dt : float
            Must be the model's sample time, s.
        armed : bool
            Disarmed on the ground: all velocities are held at zero. The first armed step starts the clock of
            the scheduled changes (at 0 s); those due at the start of this step are applied before it.

        Returns
        -------
        StepResult
        """
        if not math.isclose(dt, self.dt, rel_tol=1e-9, abs_tol=0.0):
            raise ValueError(f"the linear plant steps at its model's dt = {self.dt:g} s, not {dt:g} s")
        for change in self._schedule.due(armed, self.dt):
            self.alpha_source = self._fixed_alpha(change)
        sp = np.array(self.limits.clamp_values(self._command(setpoint)))
        u = np.asarray(self.vehicle.input_from_setpoint(sp), dtype=float)
        alpha = np.asarray(self.alpha_source(self.k, self.k * self.dt), dtype=float)
        if alpha.shape != (self.model.V,) or not np.isfinite(alpha).all():
            raise ValueError(f"alpha source returned {alpha!r}, expected {self.model.V} finite weights")
        old_x, old = self.x, self.state
        x = self.model.step(old_x, u, alpha)
        if self._noisy:
            x = x + self._rng.normal(0.0, 1.0, self.model.n) * self._noise
        s = x if self._output is None else self._output @ x  # the same array for the vehicle layout
        if s[6] >= 0.0:
            s[6] = 0.0
            s[2] = min(s[2], 0.0)
            if not armed:
                s[0:4] = 0.0
        diverged = not -_STATE_BOUND <= x.min() <= x.max() <= _STATE_BOUND  # NaN compares false: diverged
        if diverged:
            if self._output is None:
                x = s = old.copy()
                s[0:4] = 0.0
            else:  # a model with history states: keep the last good one
                x, s = old_x.copy(), old.copy()
        self.x, self.state = x, s
        self.accel_ned = (s[0:3] - old[0:3]) / self.dt
        self.alpha, self.applied, self.u = alpha, sp, u
        self.k += 1
        return StepResult(diverged)

    def tilt_rad(self, yaw_rad: float) -> tuple[float, float]:
        """Roll and pitch a multicopter needs for the last step's horizontal acceleration at ``yaw_rad``."""
        a = self.accel_ned
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        fwd, right = c * a[0] + s * a[1], -s * a[0] + c * a[1]
        if not (math.isfinite(fwd) and math.isfinite(right)):
            return 0.0, 0.0
        return math.atan2(right, _GRAVITY_M_S2), -math.atan2(fwd, _GRAVITY_M_S2)

    def body_rates_rad_s(self) -> tuple[float, float, float]:
        """(0, 0, yaw rate): the linear model has no roll or pitch dynamics, rad/s."""
        return 0.0, 0.0, float(self.state[3])

    def on_ground(self) -> bool:
        """Down within 2 cm of the ground (``down = 0``), not climbing faster than 5 cm/s."""
        return resting_on_ground(self.state)
