"""The controller at its boundaries: limits exactly at and just past the limit, per axis; angle wrapping."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard import ControlOutput, SetpointLimits, TrackingController, VelocitySetpointNed, wrap_angle
from rrlqr import design
from rrlqr.vehicles import px4
from trajectories import Figure8, Hover, Waypoints

VEHICLE = px4()
K = design(VEHICLE.model, VEHICLE.weights, form="closed", mu=VEHICLE.mu, method="doubling").K
F8 = Figure8(period_s=12.0, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0, laps=1)
LIM = SetpointLimits(horizontal_speed_m_s=1.0, vertical_speed_m_s=0.5, yaw_rate_rad_s=0.2)
EPS = 1e-9


@pytest.mark.parametrize("sp", [[0.6, 0.8, 0.5, 0.2], [-0.6, -0.8, -0.5, -0.2], [1.0, 0.0, 0.0, 0.0],
                                [0.0, 0.0, 0.0, 0.0]])
def test_a_setpoint_exactly_at_the_limits_is_not_changed(sp):
    out, saturated = LIM.apply(np.array(sp))
    np.testing.assert_array_equal(out, sp)
    assert not saturated


@pytest.mark.parametrize(("axis", "value"), [(0, 1.0 + EPS), (1, -1.0 - EPS), (2, 0.5 + EPS), (2, -0.5 - EPS),
                                             (3, 0.2 + EPS), (3, -0.2 - EPS)])
def test_just_past_one_limit_saturates_that_axis_only(axis, value):
    sp = np.zeros(4)
    sp[axis] = value
    out, saturated = LIM.apply(sp)
    assert saturated
    limit = (1.0, 1.0, 0.5, 0.2)[axis]
    assert out[axis] == pytest.approx(math.copysign(limit, value), abs=1e-15)
    others = [i for i in range(4) if i != axis]
    np.testing.assert_array_equal(out[others], 0.0)


def test_horizontal_speed_is_scaled_with_its_direction_kept():
    out, saturated = LIM.apply(np.array([3.0, -4.0, 0.1, -0.1]))
    assert saturated
    np.testing.assert_allclose(out, [0.6, -0.8, 0.1, -0.1])
    assert math.hypot(out[0], out[1]) == pytest.approx(1.0)
    out, saturated = LIM.apply(np.array([0.7, 0.7, 0.0, 0.0]))  # each under 1, the norm 0.99: fine
    assert not saturated and math.hypot(*out[:2]) < 1.0


def test_limits_do_not_modify_their_input():
    sp = np.array([3.0, 4.0, 2.0, 1.0])
    LIM.apply(sp)
    np.testing.assert_array_equal(sp, [3.0, 4.0, 2.0, 1.0])


@pytest.mark.parametrize("name", ["horizontal_speed_m_s", "vertical_speed_m_s", "yaw_rate_rad_s"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.inf])
def test_limits_must_be_positive(name, value):
    with pytest.raises(ValueError, match=name):
        SetpointLimits(**{name: value})


@settings(max_examples=200, deadline=None)
@given(st.floats(-1e6, 1e6, allow_nan=False))
def test_wrap_angle_lands_in_minus_pi_to_pi(a):
    w = float(wrap_angle(a))
    assert -math.pi <= w < math.pi
    turns = (a - w) / (2 * math.pi)
    assert abs(turns - round(turns)) < 1e-6


def test_wrap_angle_at_the_edges():
    assert float(wrap_angle(math.pi)) == pytest.approx(-math.pi)
    assert float(wrap_angle(-math.pi)) == pytest.approx(-math.pi)
    assert float(wrap_angle(0.0)) == 0.0
    assert float(wrap_angle(math.pi - 1e-9)) == pytest.approx(math.pi - 1e-9)
    np.testing.assert_allclose(wrap_angle(np.array([3 * math.pi / 2, -3 * math.pi / 2])),
                               [-math.pi / 2, math.pi / 2])


def test_the_yaw_error_is_wrapped_both_ways():
    c = TrackingController(VEHICLE, K, Hover(position_m=(0, 0, -2.0), duration_s=5.0, yaw_rad=-3.1))
    s = c.reference_state(1.0)
    s[7] = 3.1  # 0.083 rad the other way round
    assert c.update(1.0, s).error[7] == pytest.approx(6.2 - 2 * math.pi, abs=1e-9)


@pytest.mark.parametrize(("index", "option"), [(0, "--max-speed"), (1, "--max-vertical-speed"),
                                             (2, "--max-yaw-rate")])
def test_feedforward_headroom_is_a_sharp_boundary(index, option):
    """A climb with a turn: each peak of the feedforward sits exactly at the headroom, then just past it."""
    climb = Waypoints(points_m=[(0, 0, -1.0), (1.0, 0.5, -2.0)], max_speed_m_s=0.8, yaw_rad=[0.0, 1.0],
                      max_yaw_rate_rad_s=0.5)
    peaks = TrackingController(VEHICLE, K, climb).feedforward_peaks()
    assert all(p > 0 for p in peaks)
    at = [1e3, 1e3, 1e3]
    at[index] = peaks[index] / 0.8  # the default headroom is 80 % of the limit
    TrackingController(VEHICLE, K, climb, limits=SetpointLimits(*at)).check_limits()  # at the boundary: fine
    at[index] *= 1 - 1e-9
    with pytest.raises(ValueError, match=option):
        TrackingController(VEHICLE, K, climb, limits=SetpointLimits(*at)).check_limits()


def test_a_hover_needs_no_feedforward():
    hover = Hover(position_m=(0, 0, -2.0), duration_s=5.0, yaw_rad=0.0)
    c = TrackingController(VEHICLE, K, hover, limits=SetpointLimits(1e-6, 1e-6, 1e-6))
    assert c.feedforward_peaks() == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    c.check_limits()


def test_the_output_is_feedforward_plus_feedback():
    c = TrackingController(VEHICLE, K, F8)
    s = c.reference_state(3.0) + np.array([0.02, -0.04, 0.01, 0.002, 0.06, -0.02, 0.04, 0.01])
    out = c.update(3.0, s)
    ref, ref_next = c.reference_state(3.0), c.reference_state(3.0 + VEHICLE.dt)
    np.testing.assert_allclose(out.error, s - ref, atol=1e-12)
    np.testing.assert_allclose(out.u, VEHICLE.feedforward(ref, ref_next) + K @ (s - ref), atol=1e-12)
    assert isinstance(out, ControlOutput) and out.position_error_m == pytest.approx(
        math.sqrt(0.06**2 + 0.02**2 + 0.04**2))
    assert not out.saturated


def test_the_saturated_flag_follows_the_limits():
    c = TrackingController(VEHICLE, K, F8, limits=LIM)
    s = c.reference_state(2.0)
    s[6] += 5.0  # 5 m low: the vertical command saturates, and only that
    out = c.update(2.0, s)
    assert out.saturated and abs(out.setpoint.down_m_s) == pytest.approx(0.5)


def test_start_time_and_origin_shift_the_reference():
    c = TrackingController(VEHICLE, K, F8, origin_ned_m=np.array([1.0, 2.0, -3.0]))
    c.start_time_s = 2.0
    plain = TrackingController(VEHICLE, K, F8)
    shift = np.r_[0, 0, 0, 0, 1, 2, -3, 0]
    np.testing.assert_allclose(c.reference_state(2.5), plain.reference_state(0.5) + shift, atol=1e-12)


@pytest.mark.parametrize("origin", [np.zeros(2), np.array([0.0, np.nan, 0.0])])
def test_bad_origin_is_refused(origin):
    with pytest.raises(ValueError, match="origin_ned_m"):
        TrackingController(VEHICLE, K, F8, origin_ned_m=origin)


def test_the_origin_is_moved_by_assigning_it_never_in_place():
    """The tabulated reference follows an assigned origin; changing the array in place is refused (the table
    would not know)."""
    c = TrackingController(VEHICLE, K, F8)
    before = c.update(1.0, c.reference_state(1.0)).reference
    with pytest.raises(ValueError, match="read-only"):
        c.origin_ned_m[0] = 5.0
    c.origin_ned_m = [5.0, 0.0, 0.0]
    after = c.update(1.01, c.reference_state(1.01)).reference
    np.testing.assert_allclose(after - c.reference_state(1.01), 0.0, atol=1e-12)
    assert after[4] - before[4] > 4.9
    with pytest.raises(ValueError, match="origin_ned_m"):
        c.origin_ned_m = [0.0, np.inf, 0.0]


def test_non_finite_gain_is_refused():
    bad = K.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        TrackingController(VEHICLE, bad, F8)


def test_velocity_setpoint_helpers():
    sp = VelocitySetpointNed(1.0, -2.0, 0.5, 0.1)
    np.testing.assert_array_equal(sp.as_array(), [1.0, -2.0, 0.5, 0.1])
    assert sp.is_finite()
    for i in range(4):
        values = [0.0] * 4
        values[i] = math.nan
        assert not VelocitySetpointNed(*values).is_finite()
    assert VelocitySetpointNed.zero().as_array().tolist() == [0.0] * 4


class Counting:
    """A trajectory that counts how often it is evaluated (the controller must use its table on the grid)."""

    def __init__(self, inner, duration_s=None):
        self.inner, self.calls, self.frame = inner, 0, inner.frame
        self.duration_s = inner.duration_s if duration_s is None else duration_s

    def sample(self, t):
        self.calls += 1
        return self.inner.sample(t)


def test_on_the_control_grid_the_reference_is_looked_up_to_the_last_step():
    traj = Counting(F8)
    c = TrackingController(VEHICLE, K, traj)
    traj.calls = 0
    n = round(F8.duration_s / VEHICLE.dt)
    for k in (0, 1, n // 2, n - 1, n):  # update() also needs k + 1: the table reaches one step past the end
        c.update(k * VEHICLE.dt, c._table[k])
    assert traj.calls == 0
    c.reference_state(0.5 * VEHICLE.dt)  # off the grid: evaluated
    assert traj.calls == 1


def test_an_endless_trajectory_is_evaluated_directly():
    endless = Counting(F8, duration_s=math.inf)
    c = TrackingController(VEHICLE, K, endless)
    plain = TrackingController(VEHICLE, K, F8)
    t = np.array([1.0, 2.0])
    np.testing.assert_allclose(c.reference_state(t), plain.reference_state(t), atol=1e-12)
    assert endless.calls >= 1
    assert c.feedforward_peaks() == (0.0, 0.0, 0.0)  # documented: nothing to check ahead without an end
    c.check_limits()


def test_library_limits_are_the_command_lines_defaults():
    from offboard.cli import build_parser

    fly = build_parser()._subparsers._group_actions[0].choices["fly"]
    d = {a.dest: a.default for a in fly._actions}
    lim = SetpointLimits()
    assert (lim.horizontal_speed_m_s, lim.vertical_speed_m_s, lim.yaw_rate_rad_s) == (
        d["max_speed"], d["max_vertical_speed"], d["max_yaw_rate"])
