"""Hover and waypoint segments."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trajectories import Hover, Trajectory, Waypoints, line


def test_hover_holds_everything() -> None:
    h = Hover(position_m=(1.0, 2.0, -3.0), duration_s=5.0, yaw_rad=0.4)
    s = h.sample(np.linspace(-1.0, 7.0, 9))
    np.testing.assert_array_equal(s.position_m, np.tile([1.0, 2.0, -3.0], (9, 1)))
    np.testing.assert_array_equal(s.velocity_m_s, 0.0)
    np.testing.assert_array_equal(s.acceleration_m_s2, 0.0)
    np.testing.assert_array_equal(s.yaw_rad, 0.4)
    assert h.peak_speed_m_s == 0.0 and h.peak_acceleration_m_s2 == 0.0 and isinstance(h, Trajectory)


def test_line_rests_at_both_ends_and_respects_the_speed_limit() -> None:
    ln = line(start_m=(0.0, 0.0, -1.0), end_m=(3.0, 4.0, -1.0), max_speed_m_s=2.0)
    assert ln.duration_s == pytest.approx(1.875 * 5.0 / 2.0)
    s = ln.sample(np.array([0.0, ln.duration_s]))
    np.testing.assert_allclose(s.position_m, [[0, 0, -1], [3, 4, -1]], atol=1e-12)
    np.testing.assert_array_equal(s.velocity_m_s, 0.0)
    t = np.linspace(0.0, ln.duration_s, 20001)
    smp = ln.sample(t)
    speed = np.linalg.norm(smp.velocity_m_s, axis=1)
    assert speed.max() == pytest.approx(2.0, rel=1e-6) == pytest.approx(ln.peak_speed_m_s, rel=1e-6)
    acc = np.linalg.norm(smp.acceleration_m_s2, axis=1)
    assert acc.max() == pytest.approx(ln.peak_acceleration_m_s2, rel=1e-5)
    # straight: every point on the segment between the ends
    d = smp.position_m[:, :2]
    np.testing.assert_allclose(d[:, 1], d[:, 0] * 4.0 / 3.0, atol=1e-12)


def test_waypoints_derivatives_match_finite_differences() -> None:
    w = Waypoints(points_m=[[0, 0, -1], [2, 0, -1], [2, 2, -2], [0, 0, -1]], max_speed_m_s=1.0,
                  yaw_rad=[0.0, 1.0, 2.0, 0.5], max_yaw_rate_rad_s=0.8, hold_s=0.5)
    t = np.linspace(0.01, w.duration_s - 0.01, 1501)
    h = 1e-5
    s = w.sample(t)
    dpos = (w.sample(t + h).position_m - w.sample(t - h).position_m) / (2 * h)
    dvel = (w.sample(t + h).velocity_m_s - w.sample(t - h).velocity_m_s) / (2 * h)
    dyaw = (w.sample(t + h).yaw_rad - w.sample(t - h).yaw_rad) / (2 * h)
    np.testing.assert_allclose(dpos, s.velocity_m_s, atol=1e-6)
    np.testing.assert_allclose(dvel, s.acceleration_m_s2, atol=1e-4)
    np.testing.assert_allclose(dyaw, s.yaw_rate_rad_s, atol=1e-6)


def test_waypoints_visit_each_point_at_rest_and_hold() -> None:
    pts = np.array([[0, 0, -1], [2, 0, -1], [2, 2, -1]], dtype=float)
    w = Waypoints(points_m=pts, max_speed_m_s=1.0, hold_s=1.5)
    T1 = 1.875 * 2.0
    assert w.duration_s == pytest.approx(2 * T1 + 1.5)
    s = w.sample(np.array([0.0, T1, T1 + 0.75, T1 + 1.5, w.duration_s, w.duration_s + 4.0]))
    np.testing.assert_allclose(s.position_m, pts[[0, 1, 1, 1, 2, 2]], atol=1e-12)
    np.testing.assert_allclose(s.velocity_m_s, 0.0, atol=1e-12)


def test_yaw_only_segment_uses_the_yaw_rate_limit() -> None:
    w = Waypoints(points_m=[[0, 0, -1], [0, 0, -1]], yaw_rad=[0.0, math.pi], max_yaw_rate_rad_s=0.5)
    assert w.duration_s == pytest.approx(1.875 * math.pi / 0.5)
    t = np.linspace(0.0, w.duration_s, 10001)
    assert np.abs(w.sample(t).yaw_rate_rad_s).max() == pytest.approx(0.5, rel=1e-6)
    assert w.peak_speed_m_s == 0.0


@pytest.mark.parametrize(("kwargs", "word"), [
    ({"points_m": [[0, 0, 0]]}, "points_m"),
    ({"points_m": [[0, 0], [1, 1]]}, "points_m"),
    ({"points_m": [[0, 0, 0], [1, 0, 0]], "max_speed_m_s": 0.0}, "max_speed_m_s"),
    ({"points_m": [[0, 0, 0], [1, 0, 0]], "yaw_rad": [0.0]}, "yaw_rad"),
    ({"points_m": [[0, 0, 0], [1, 0, 0]], "hold_s": -1.0}, "hold_s"),
    ({"points_m": [[0, 0, 0], [1, 0, np.inf]]}, "points_m"),
])
def test_bad_waypoints_are_rejected(kwargs, word) -> None:
    with pytest.raises(ValueError, match=word):
        Waypoints(**kwargs)


def test_bad_hover_is_rejected() -> None:
    with pytest.raises(ValueError, match="position_m"):
        Hover(position_m=(0.0, 1.0))
    with pytest.raises(ValueError, match="duration_s"):
        Hover(duration_s=-1.0)
