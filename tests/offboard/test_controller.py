"""The tracking controller alone (no network): convention, feedforward, limits, NaN safety."""

import dataclasses
import math

import numpy as np
import pytest

from offboard import SetpointLimits, TrackingController, VelocitySetpointNed, wrap_angle
from rrlqr import design
from rrlqr.vehicles import px4, quadrotor, trajectory_states
from trajectories import Figure8, Hover

VEHICLE = px4()
K = design(VEHICLE.model, VEHICLE.weights, form="closed", mu=VEHICLE.mu, method="doubling").K
F8 = Figure8(period_s=12.0, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0, laps=1)


def test_on_the_reference_the_command_is_the_feedforward():
    c = TrackingController(VEHICLE, K, F8)
    for t in (0.0, 1.7, 6.3):
        ref = c.reference_state(t)
        out = c.update(t, ref)
        np.testing.assert_allclose(out.error, 0.0, atol=1e-12)
        ff = VEHICLE.feedforward(ref, c.reference_state(t + VEHICLE.dt))
        np.testing.assert_allclose(out.setpoint.as_array(), VEHICLE.setpoint_from_input(ff), atol=1e-12)


def test_nominal_closed_loop_tracks_the_figure8_offline():
    """Simulate the nominal model with the controller: the error decays from an offset and stays small."""
    c = TrackingController(VEHICLE, K, F8)
    s = c.reference_state(0.0) + np.array([0, 0, 0, 0, 0.5, -0.3, 0.2, 0.1])
    errs = []
    for k in range(int(F8.duration_s / VEHICLE.dt)):
        out = c.update(k * VEHICLE.dt, s)
        u = VEHICLE.input_from_setpoint(out.setpoint.as_array())
        s = VEHICLE.model.step(s, u, np.zeros(VEHICLE.model.V))
        errs.append(out.position_error_m)
    assert errs[0] > 0.5
    assert max(errs[-300:]) < 5e-3  # only the position/velocity discretization mismatch of the reference


def test_error_convention_and_yaw_wrap():
    c = TrackingController(VEHICLE, K, Hover(position_m=(0, 0, -2.0), duration_s=5.0, yaw_rad=3.1))
    s = c.reference_state(1.0)
    s[7] = -3.1  # 0.083 rad past +pi: the error must be small, not 2 pi - 0.083
    out = c.update(1.0, s)
    assert math.isclose(out.error[7], 2 * math.pi - 6.2, abs_tol=1e-9)
    assert abs(float(wrap_angle(7.0)) - (7.0 - 2 * math.pi)) < 1e-12
    s = c.reference_state(1.0)
    s[4] += 1.0  # one metre north of the reference: measured minus reference, command points south
    out = c.update(1.0, s)
    assert out.error[4] == pytest.approx(1.0) and out.setpoint.north_m_s < 0


def test_limits_scale_horizontal_and_clip_vertical_and_yaw():
    lim = SetpointLimits(horizontal_speed_m_s=1.0, vertical_speed_m_s=0.5, yaw_rate_rad_s=0.2)
    out, sat = lim.apply(np.array([3.0, 4.0, -2.0, 1.0]))
    np.testing.assert_allclose(out, [0.6, 0.8, -0.5, 0.2])
    assert sat
    c = TrackingController(VEHICLE, K, F8, limits=lim)
    s = c.reference_state(2.0)
    s[4:7] += [30.0, -40.0, 10.0]
    sp = c.update(2.0, s).setpoint
    assert math.hypot(sp.north_m_s, sp.east_m_s) <= 1.0 + 1e-12 and abs(sp.down_m_s) <= 0.5


@pytest.mark.parametrize("bad", [np.full(8, np.nan), np.r_[np.zeros(7), np.inf], np.zeros(7)])
def test_non_finite_or_malformed_measurement_is_refused(bad):
    c = TrackingController(VEHICLE, K, F8)
    with pytest.raises(ValueError):
        c.update(0.0, bad)


def test_bad_construction():
    with pytest.raises(ValueError, match="shape"):
        TrackingController(VEHICLE, np.zeros((4, 7)), F8)
    with pytest.raises(ValueError, match="NED"):
        TrackingController(VEHICLE, K, Figure8(period_s=10.0, frame="enu"))
    with pytest.raises(ValueError):
        SetpointLimits(horizontal_speed_m_s=float("nan"))


def test_normalized_input_model_carries_u_in_the_setpoint():
    v = quadrotor()
    u = np.array([1.0, -2.0, 0.5, 0.1])
    sp = v.setpoint_from_input(u)
    np.testing.assert_allclose(v.input_from_setpoint(sp), u)
    # a first-order velocity loop fed the setpoint reproduces the model's velocity row in steady state
    xi = np.diag(v.model.F0[:4, :4])
    np.testing.assert_allclose(v.model.G0[:4, :4].diagonal() * u / (1 - xi), sp, rtol=1e-12)
    assert VelocitySetpointNed.zero().is_finite()


def test_reference_lookup_on_the_grid_equals_the_analytic_reference():
    c = TrackingController(VEHICLE, K, F8)
    c.origin_ned_m = np.array([1.0, -2.0, 0.0])
    # on the grid, off it, and past the end
    for t in (0.0, 0.37, 5.0, F8.duration_s, F8.duration_s + 1.0, 3.14159):
        expected = trajectory_states(F8, np.array([t, t + VEHICLE.dt])) + np.r_[0, 0, 0, 0, 1.0, -2.0, 0, 0]
        np.testing.assert_allclose(c.reference_state(np.array([t, t + VEHICLE.dt])), expected, atol=1e-12)


def _history_vehicle():
    """A realized model with history states (a delayed second-order north loop, a first-order down loop)."""
    from rrlqr.identify._realize import AxisStructure, realize
    from rrlqr.vehicles import VehicleModel

    th_n, th_d = np.array([1.6, -0.64, 0.02, 0.01]), np.array([0.95, 0.05])
    st = [AxisStructure("vn", 2, 2), AxisStructure("vd", 1, 1)]
    model, layout, weights = realize(st, np.r_[th_n, th_d], np.r_[th_n, th_d][None], dt=0.01)
    return VehicleModel("history", model, weights, "closed", 0.1, None, "m/s", np.ones(model.m), "test",
                        layout)


def _numbers(value) -> np.ndarray:
    return np.array(dataclasses.astuple(value) if dataclasses.is_dataclass(value) else value, dtype=float)


@pytest.mark.parametrize("make", [px4, quadrotor, _history_vehicle], ids=["px4", "quadrotor", "history"])
def test_the_grid_lookup_is_the_evaluation(make):
    """On the control grid the reference terms come from tables built once; off it they are evaluated. Both
    give the same setpoints, whatever the origin (which rebuilds the tables): to rounding (the evaluation
    interpolates the history's feedforward at times a rounding off the grid)."""
    v = make()
    K = design(v.model, v.weights, form="closed", mu=v.mu, method="doubling").K
    traj = Figure8(period_s=6.0, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0, laps=1)
    looked_up, evaluated = TrackingController(v, K, traj), TrackingController(v, K, traj)
    evaluated._grid_terms = lambda t: None  # the evaluation only
    rng = np.random.default_rng(3)
    hits = 0
    for origin in (np.zeros(3), np.array([0.4, -0.3, -0.2])):
        for c in (looked_up, evaluated):
            c.origin_ned_m = origin
        end = len(looked_up._table)  # around the table's end (the rows whose history or preview straddle
        for k in (*range(0, 650, 3), *range(end - 6, end + 6), 5000):  # it are evaluated) and past it
            s = rng.normal(scale=0.2, size=8)
            hits += looked_up._grid_terms(k * v.dt) is not None
            a, b = looked_up.update(k * v.dt, s), evaluated.update(k * v.dt, s)
            for got, want in ((a.setpoint, b.setpoint), (a.reference, b.reference), (a.error, b.error),
                              (a.u, b.u)):
                np.testing.assert_allclose(_numbers(got), _numbers(want), rtol=1e-12, atol=1e-14)
    assert hits > 400  # the look-up served all calls but those before the history fills or at the end
