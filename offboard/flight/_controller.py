"""The tracking controller: a pure object, measured state in, velocity setpoint out.

Convention (the paper's Example 2): the telemetry gives ``s = [v_ned (3), yaw_rate, p_ned (3), yaw]`` in the
layout of :data:`rrlqr.vehicles.STATE_LABELS`. The model's state is formed from it and from what was sent
(:meth:`rrlqr._layout.Layout.form`: history entries are past telemetry and past setpoints), the same way
for the measurement and for the reference; the tracking error is ``x = x(s) - x(s_ref)`` (measured minus
reference), heading errors wrapped to [-pi, pi). The model input is

    u = u_ff + K x,     u_ff = D^+ (v_ref(t + r dt) - e F0^r x_ref(t))

the nominal model's inversion with preview ``r`` (1 + the delay; :meth:`VehicleModel.inverse_input`), whose
history of reference setpoints is tabulated once on the control grid. For the built-in layout this is
``u_ff = G0^+ (s_ref(t + dt) - F0 s_ref(t))``. The setpoint that carries ``u`` is
``VehicleModel.setpoint_from_input(u)`` (m/s and rad/s) on the model's axes; an axis the model leaves out is
held on the reference by position hold, ``v_ref + Kp (p_ref - p)`` (``Kp = hold_gain_1_s``). Limits are
applied last: the horizontal speed is scaled down to its limit (direction kept), the vertical speed and the
yaw rate are clipped. Nothing non-finite ever leaves :meth:`TrackingController.update`.
"""

from __future__ import annotations

import functools
import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from rrlqr.tuning import SetpointLimits
from rrlqr.validation import as_positive_scalar
from rrlqr.vehicles import AXES, POSITION_OF, VehicleModel, trajectory_states
from trajectories import Trajectory

from ..transports._setpoints import PositionTargetNed, VelocitySetpointNed, wrap_angle

__all__ = ["ControlOutput", "PositionTrackingController", "ReferenceVelocityController", "SetpointLimits",
           "TrackingController", "describe_control"]


@dataclass(frozen=True)
class ControlOutput:
    """One controller update.

    Attributes
    ----------
    setpoint : VelocitySetpointNed or PositionTargetNed
        What to send (limited, finite).
    reference : (8,) ndarray
        ``s_ref(t)`` in the telemetry layout.
    error : (n,) ndarray
        ``x``, the model's tracking error (headings wrapped); for the built-in layout ``s - s_ref``.
    u : (m,) ndarray
        Model input before limiting.
    saturated : bool
        True when a limit changed the setpoint.
    tracking_error : (8,) ndarray or None
        ``s - s_ref`` in the telemetry layout (yaw wrapped); None: ``error`` is in that layout.
    """

    setpoint: VelocitySetpointNed | PositionTargetNed
    reference: np.ndarray
    error: np.ndarray
    u: np.ndarray
    saturated: bool
    tracking_error: np.ndarray | None = None

    @functools.cached_property
    def position_error_m(self) -> float:
        """Norm of the position error (north, east, down), m (worked out once: the checks, the summary
        and the log all ask for it)."""
        p = (self.error if self.tracking_error is None else self.tracking_error)[4:7]
        return math.sqrt(p.dot(p))  # numpy's 2-norm of a real vector, without its dispatch


class TrackingController:
    """``u = u_ff + K x`` for one vehicle model, gain and trajectory (any layout the telemetry can form).

    Parameters
    ----------
    vehicle : VehicleModel
        The model the gain was designed for (its ``dt`` is the control period).
    K : (m, n) array_like
        Gain, ``u = K x``.
    trajectory : Trajectory
        Reference in NED; the controller evaluates it at ``t - start_time_s``.
    limits : SetpointLimits, optional
    origin_ned_m : (3,) array_like, optional
        Added to the trajectory's positions (fly the 8 around where the vehicle is).
    hold_gain_1_s : float, optional
        Position-hold gain of the axes the model leaves out, 1/s (default 1, PX4's MPC_Z_P).
    """

    def __init__(self, vehicle: VehicleModel, K: np.ndarray, trajectory: Trajectory, *,
                 limits: SetpointLimits | None = None, origin_ned_m: np.ndarray | None = None,
                 hold_gain_1_s: float = 1.0) -> None:
        K = np.asarray(K, dtype=float)
        lay = vehicle.layout
        if K.shape != (lay.m, lay.n):
            raise ValueError(f"K must have shape ({lay.m}, {lay.n}) for vehicle model {vehicle.name!r}, "
                             f"got {K.shape}")
        if not np.all(np.isfinite(K)):
            raise ValueError("K must be finite")
        if getattr(trajectory, "frame", None) != "ned":
            raise ValueError("the trajectory must be in the NED frame")
        self.vehicle = vehicle
        self.layout = lay
        self.K = K
        self.trajectory = trajectory
        self.limits = limits or SetpointLimits()
        self.hold_gain_1_s = as_positive_scalar("hold_gain_1_s", hold_gain_1_s)
        self._grid: tuple[Any, ...] | None = None
        self.origin_ned_m = np.zeros(3) if origin_ned_m is None else origin_ned_m
        self.start_time_s = 0.0
        self._axes = lay.axis_indices
        self._axes_list = [int(i) for i in self._axes]
        self._held_list = [i for i in range(4) if i not in self._axes_list]  # held in position, not modelled
        self._H = lay.history
        self._preview = vehicle.relative_degrees
        self._preview_max = int(self._preview.max(initial=0))
        # The reference on the control grid t = k dt, evaluated once: in lockstep (and whenever the clock
        # falls on the grid) the 100 Hz path looks it up instead of evaluating the trajectory.
        self._dt = float(vehicle.dt)
        duration = float(getattr(trajectory, "duration_s", math.inf))
        steps = math.ceil(duration / self._dt) + 2 if math.isfinite(duration) else 0
        self._table = (trajectory_states(trajectory, np.arange(steps) * self._dt) if 0 < steps <= 10_000_000
                       else np.zeros((0, 8)))
        self._sp_table = vehicle.feedforward_table(self._table)
        self._tel: deque[np.ndarray] = deque(maxlen=self._H + 1)
        self._sent: deque[np.ndarray] = deque(maxlen=max(self._H, 1))
        self._yaw_row_list = [int(r) for r in lay.yaw_rows()]  # the headings of x, wrapped one by one
        # the model state as one gather from [telemetry rows (H + 1, 8); setpoint rows (H, 4)], flattened:
        # the indices of Layout.form's mapping (telemetry j samples ago is row H - j, a setpoint j ago H - j)
        H = self._H
        self._gather = np.array([(H - p.lag) * 8 + 4 + p.index if p.kind == "position" else
                                 (H - p.lag) * 8 + p.index if p.kind == "velocity" else
                                 (H + 1) * 8 + (H - p.lag) * 4 + p.index for p in lay.parsed], dtype=int)

    @property
    def origin_ned_m(self) -> np.ndarray:
        """``(3,)`` m, added to the trajectory's positions (read-only: assign a new one to move the 8)."""
        return self._origin

    @origin_ned_m.setter
    def origin_ned_m(self, value: Any) -> None:
        origin = np.array(value, dtype=float)
        if origin.shape != (3,) or not np.all(np.isfinite(origin)):
            raise ValueError("origin_ned_m must be 3 finite numbers")
        origin.setflags(write=False)
        self._origin = origin
        self._grid = None  # the tabulated reference is worked out again around the new origin

    # -- the reference ------------------------------------------------------------------------------------
    def reference_state(self, t_s: float | np.ndarray) -> np.ndarray:
        """``s_ref`` at time(s) ``t_s`` (controller clock), shape ``(..., 8)``."""
        t = np.asarray(t_s, dtype=float) - self.start_time_s
        k = np.rint(t / self._dt)
        if (t.ndim <= 1 and np.all(np.abs(t - k * self._dt) <= 1e-9)
                and np.all((k >= 0) & (k < len(self._table)))):
            s = self._table[k.astype(int)].copy()
        else:
            s = trajectory_states(self.trajectory, np.maximum(t, 0.0))
        s[..., 4:7] += self.origin_ned_m
        return s

    #: Columns a controller adds to the flight log (:meth:`log_values` gives their values each row).
    log_columns: tuple[str, ...] = ()

    def log_values(self) -> list[float]:
        """The values of :attr:`log_columns` now (none for this controller)."""
        return []

    def after_send(self, fresh: bool = True) -> None:
        """Work of the period that may wait until its setpoint went out (the flight calls it after each
        send; ``fresh``: the period answered a new sample); nothing for this controller."""

    def _evaluated_terms(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(s_ref, x_ref, u_ff)`` at trajectory time ``t`` (s), evaluated: the reference now and at its
        history's lags, the model state of the reference and the feedforward input. One evaluation of the
        trajectory serves the lags and the preview."""
        H, dt, m = self._H, self._dt, len(self._axes)
        lags = t + dt * np.arange(-H, 1)
        start = self.start_time_s
        states = self.reference_state(np.r_[start + lags, start + t + dt * self._preview])
        refs, ref = states[:H + 1], states[H]
        sp_ref = self._feedforward_setpoints(lags[:-1]) if H else np.zeros((0, 4))
        x_ref = self.layout.form(refs, sp_ref)
        u_ff = self._feedforward(x_ref, lambda: states[H + 1 + np.arange(m), self._axes],
                                 lambda: self._feedforward_setpoints(np.array([t]))[0])
        return ref.copy(), x_ref, u_ff

    def _feedforward(self, x_ref: np.ndarray, future: Any, setpoint: Any) -> np.ndarray:
        """``u_ff (..., m)``: the inversion itself without history states (exact at any time) from the
        reference model state ``x_ref (..., n)`` and ``future()``, the previewed velocities ``(..., m)``;
        else the tabulated feedforward setpoint ``setpoint() (..., 4)`` carried into the input."""
        if self._H == 0:
            return self.vehicle.inverse_input(x_ref, future())
        return self.vehicle.input_from_setpoint(setpoint())

    def _grid_terms(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(s_ref, x_ref, u_ff)`` at trajectory time ``t`` on the control grid, or ``None`` off it.

        The same numbers as :meth:`update`'s evaluation at that time (the reference, the model state of the
        reference with its history, the feedforward input), computed for the whole grid at once when first
        asked for and again after ``origin_ned_m`` was set: the 100 Hz path of a vehicle whose samples
        fall on the grid (lockstep, the mock, a vehicle timed at the model's rate) is a look-up.
        """
        H, tab = self._H, self._table
        k = round(t / self._dt)
        if abs(t - k * self._dt) > 1e-9 or k < H or len(tab) == 0:
            return None
        end = len(tab) - 1 - self._preview_max  # the last row whose preview the table holds
        if k > end and k < len(tab) + H:  # the history or the preview straddles the table's end
            return None
        if self._grid is None:
            refs = tab.copy()
            refs[:, 4:7] += self.origin_ned_m
            x_ref = self.layout.form_series(refs, self._sp_table)
            rows = np.minimum(np.arange(len(tab))[:, None] + self._preview, len(tab) - 1)
            u_ff = self._feedforward(x_ref, lambda: tab[rows, self._axes], lambda: self._sp_table)
            # Past the end every lag and preview of the evaluation falls on the end state, which the
            # trajectory holds (the table's last row), and the feedforward on the table's last row: the
            # terms of every later time are the evaluation of that constant reference.
            end_refs = np.repeat(refs[-1:], H + 1, axis=0)
            x_end = self.layout.form(end_refs, np.repeat(self._sp_table[-1:], H, axis=0))
            u_end = self._feedforward(x_end, lambda: refs[-1, self._axes], lambda: self._sp_table[-1])
            held = (refs[-1], x_end, u_end)
            self._grid = (refs, x_ref, u_ff, held)
        refs, x_ref, u_ff, held = self._grid
        if k > end:
            return held[0].copy(), held[1], held[2]
        return refs[k].copy(), x_ref[k], u_ff[k]

    def _feedforward_setpoints(self, t: np.ndarray) -> np.ndarray:
        """Tabulated feedforward setpoints at trajectory times ``t (k,)``, interpolated off the grid."""
        tab = self._sp_table
        if len(tab) == 0:
            return trajectory_states(self.trajectory, np.maximum(t, 0.0))[:, :4]
        pos = np.clip(t / self._dt, 0.0, len(tab) - 1)
        lo = np.floor(pos).astype(int)
        hi = np.minimum(lo + 1, len(tab) - 1)
        w = (pos - lo)[:, None]
        return (1.0 - w) * tab[lo] + w * tab[hi]

    def feedforward_peaks(self) -> tuple[float, float, float]:
        """Largest feedforward setpoint over the trajectory: horizontal speed, |vertical|, |yaw rate|.

        What the vehicle must accept just to follow the reference, before any feedback: on a slow velocity
        loop (or a model with normalized commands) it can be much more than the trajectory's own speed.
        A trajectory without an end (infinite ``duration_s``) is not tabulated, so nothing can be checked
        ahead: its peaks are reported as ``(0, 0, 0)``.
        """
        if len(self._table) < 2:
            return 0.0, 0.0, 0.0
        sp = self._sp_table[:-1]
        return (float(np.hypot(sp[:, 0], sp[:, 1]).max()), float(np.abs(sp[:, 2]).max()),
                float(np.abs(sp[:, 3]).max()))

    def check_limits(self, *, headroom: float = 0.8) -> None:
        """Raise ``ValueError`` if the feedforward alone needs more than ``headroom`` of a setpoint limit.

        A reference that saturates the setpoints cannot be tracked (and high-gain feedback into saturation
        can diverge), so such a flight is refused before take-off.
        """
        lim = self.limits
        names = (("horizontal speed", "m/s", lim.horizontal_speed_m_s, "--max-speed"),
                 ("vertical speed", "m/s", lim.vertical_speed_m_s, "--max-vertical-speed"),
                 ("yaw rate", "rad/s", lim.yaw_rate_rad_s, "--max-yaw-rate"))
        for peak, (what, unit, limit, option) in zip(self.feedforward_peaks(), names, strict=True):
            if peak > headroom * limit:
                raise ValueError(f"following this trajectory on model {self.vehicle.name!r} needs {what} "
                                 f"setpoints up to {peak:.2f} {unit}, more than {headroom:.0%} of the limit "
                                 f"{limit:g} ({option}): fly it slower (--period) or smaller, or raise "
                                 "the limit")

    def update(self, t_s: float, measured: np.ndarray) -> ControlOutput:
        """Setpoint for the measured state ``s (8,)`` at controller time ``t_s`` (s).

        Each call is one control period: the measured state and the setpoint sent are kept as the history
        that the model's history states are formed from.

        Raises
        ------
        ValueError
            If ``measured`` is not 8 finite numbers (the caller then holds instead of tracking).
        """
        s = np.asarray(measured, dtype=float)
        if s.shape != (8,) or not math.isfinite(s @ s):  # a non-finite entry (or one near overflow)
            raise ValueError("measured state must be 8 finite numbers")
        H = self._H
        t = float(t_s) - self.start_time_s
        if not self._tel:  # no history yet: the vehicle has been where it is now
            self._tel.extend([s] * (H + 1))
            self._sent.extend([np.r_[s[:4]]] * max(H, 1))
        else:
            self._tel.append(s)
        grid = self._grid_terms(t)
        ref, x_ref, u_ff = grid if grid is not None else self._evaluated_terms(t)
        history = np.concatenate([*self._tel, *list(self._sent)[-H:]]) if H else s
        x = history[self._gather] - x_ref
        for r in self._yaw_row_list:  # as numbers: numpy's per-call cost is most of the work on one entry
            x[r] = wrap_angle(float(x[r]))
        u = u_ff + self.K @ x
        # the setpoint as four plain numbers: on the 100 Hz path numpy's per-call cost on 4-vectors is most
        # of the work (the same arithmetic, element by element)
        sp = [0.0] * 4
        for axis, v in zip(self._axes_list, self.vehicle.setpoint_from_input(u).tolist(), strict=True):
            sp[axis] = v
        for axis in self._held_list:  # position hold on the axes the model leaves out
            err = float(ref[4 + axis] - s[4 + axis])
            sp[axis] = float(ref[axis]) + self.hold_gain_1_s * (wrap_angle(err) if axis == 3 else err)
        if not all(map(math.isfinite, sp)):  # pragma: no cover - finite inputs give finite outputs
            sp = [0.0] * 4
        limited, saturated = self.limits.limit(*sp)
        self._sent.append(np.array(limited))
        e8 = s - ref
        e8[7] = wrap_angle(float(e8[7]))
        return ControlOutput(VelocitySetpointNed(*limited), ref, x, u, saturated, e8)


class ReferenceVelocityController(TrackingController):
    """Open loop: the reference's own velocity and yaw rate as the setpoint, no feedback.

    The simplest thing a user could stream; the baseline that shows what feedback buys. Same parameters as
    :class:`TrackingController` without the gain.
    """

    def __init__(self, vehicle: VehicleModel, trajectory: Trajectory, *, limits: SetpointLimits | None = None,
                 origin_ned_m: np.ndarray | None = None) -> None:
        super().__init__(vehicle, np.zeros((4, 8)), trajectory, limits=limits, origin_ned_m=origin_ned_m)

    def feedforward_peaks(self) -> tuple[float, float, float]:
        """Largest setpoint over the trajectory: horizontal speed, |vertical|, |yaw rate|."""
        if len(self._table) == 0:
            return 0.0, 0.0, 0.0
        sp = self._table[:, :4]
        return (float(np.hypot(sp[:, 0], sp[:, 1]).max()), float(np.abs(sp[:, 2]).max()),
                float(np.abs(sp[:, 3]).max()))

    def update(self, t_s: float, measured: np.ndarray) -> ControlOutput:
        """The reference velocity at ``t_s`` (s), whatever the measured state ``s (8,)`` (finite, else
        ``ValueError``)."""
        s = np.asarray(measured, dtype=float)
        if s.shape != (8,) or not np.all(np.isfinite(s)):
            raise ValueError("measured state must be 8 finite numbers")
        ref = self.reference_state(t_s)
        x = s - ref
        x[7] = float(wrap_angle(x[7]))
        u = self.vehicle.input_from_setpoint(ref[:4])
        limited, saturated = self.limits.apply(ref[:4])
        return ControlOutput(VelocitySetpointNed(*map(float, limited)), ref, x, u, saturated)


class PositionTrackingController(TrackingController):
    """The autopilot tracks: stream the reference's position, velocity, acceleration and yaw.

    This is what a PX4 user does without a model: SET_POSITION_TARGET_LOCAL_NED with position, velocity and
    acceleration, and PX4's position controller (a P loop on position, MPC_XY_P / MPC_Z_P, feeding its
    velocity PID with the velocity and acceleration as feed-forward) closes the loop on the vehicle. No gain
    is needed; ``vehicle`` only sets the control period. The velocity feed-forward is limited like any
    velocity setpoint (``saturated`` then), the position is not.
    """

    def __init__(self, vehicle: VehicleModel, trajectory: Trajectory, *, limits: SetpointLimits | None = None,
                 origin_ned_m: np.ndarray | None = None) -> None:
        super().__init__(vehicle, np.zeros((4, 8)), trajectory, limits=limits, origin_ned_m=origin_ned_m)
        t = np.arange(len(self._table)) * self._dt
        self._acc_table = (np.asarray(trajectory.sample(t).acceleration_m_s2, dtype=float) if len(t)
                           else np.zeros((0, 3)))

    feedforward_peaks = ReferenceVelocityController.feedforward_peaks

    def _acceleration(self, t_s: float) -> np.ndarray:
        t = float(t_s) - self.start_time_s
        k = round(t / self._dt)
        if abs(t - k * self._dt) <= 1e-9 and 0 <= k < len(self._acc_table):
            return self._acc_table[k]
        return np.asarray(self.trajectory.sample(t).acceleration_m_s2, dtype=float)

    def update(self, t_s: float, measured: np.ndarray) -> ControlOutput:
        """The position target for controller time ``t_s`` (s); ``measured (8,)`` is only checked and logged.

        Raises
        ------
        ValueError
            If ``measured`` is not 8 finite numbers.
        """
        s = np.asarray(measured, dtype=float)
        if s.shape != (8,) or not np.all(np.isfinite(s)):
            raise ValueError("measured state must be 8 finite numbers")
        ref = self.reference_state(t_s)
        x = s - ref
        x[7] = float(wrap_angle(x[7]))
        vel, saturated = self.limits.apply(ref[:4])
        acc = self._acceleration(t_s)
        target = PositionTargetNed(float(ref[4]), float(ref[5]), float(ref[6]), *map(float, vel[:3]),
                                   *map(float, acc), float(wrap_angle(ref[7])), float(vel[3]))
        return ControlOutput(target, ref, x, self.vehicle.input_from_setpoint(vel), saturated)


def describe_control(controller: TrackingController) -> dict[str, Any]:
    """Which setpoint axes the gain flies and which are held, and by what law (the summaries' ``control``).

    Parameters
    ----------
    controller : TrackingController
        The axes of its model's layout are flown by the gain (``u = u_ff + K x``); the others are held on the
        reference by position hold, ``v_ref + k (p_ref - p)`` with ``k = controller.hold_gain_1_s`` (1/s).

    Returns
    -------
    dict
        ``gain_axes`` and ``held_axes`` (lists of ``north``, ``east``, ``down``, ``yaw``),
        ``hold_gain_1_s`` (1/s; ``None`` when no axis is held) and ``text``, the line the summaries print.
    """
    gain = [POSITION_OF[a] for a in controller.layout.axes]
    held = [POSITION_OF[a] for a in AXES if POSITION_OF[a] not in gain]
    k = float(controller.hold_gain_1_s)
    text = f"gain K on {', '.join(gain)} (u = u_ff + K x)"
    if held:
        text += (f"; {', '.join(held)} not in the model: held on the reference by position hold, not by the "
                 f"gain: v_ref + k (p_ref - p), k = {k:g} 1/s")
        if "yaw" in held:
            text += " (yaw: yaw_rate_ref + k (yaw_ref - yaw))"
    else:
        text += "; no axis held"
    return {"gain_axes": gain, "held_axes": held, "hold_gain_1_s": k if held else None, "text": text}
